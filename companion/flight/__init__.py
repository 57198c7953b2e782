"""One flight, pure logic: trajectories, the mission plan and phases, the flight session and its watchdogs, flight metrics."""
