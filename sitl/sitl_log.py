"""What `sitl serve --log` records: an MCAP flight log on the simulation epoch.

Channels (schemas in `companion.flightlog.schema`):

- `/truth`: the true vehicle state at every attitude sample (the control period), the
  fields of `sitl.inprocess.log_truth`;
- `/bridge_status`: the bridge's status at its stream rate, as the companion logs it;
- `/event`: arming, mode changes, handback, failsafe actions, touchdown, injected rotor
  failures (`rotor_failure_injected`, detail `{"rotor": n}`);
- `/log`: the STATUSTEXT lines and the SITL's own notices;
- `/link`: the link counters (received, rejected by reason, sent), about once a second.

`/truth` and `/bridge_status` records are taken when they happen (a copy of the state)
and written later by `write_pending`, in the order taken: in real time once a step's
outputs have gone out; in lockstep one record at a time while the server waits for the
companion's command, so the writing fills the wait instead of sitting between the
command's arrival and its handling (`sitl.server`).
The file is flushed at least once a second of wall time (`tick`) and closed cleanly by
`close` (pending records first), so a terminated SITL leaves a readable log.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from pathlib import Path


from companion.flightlog.writer import FlightLog
from companion.flightlog.recorder import bridge_status_message
from companion.config.scenario import Scenario
from companion.config.vehicle import Vehicle
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import BridgeStatus
from sitl.inprocess import open_sim_log, truth_message
from sitl.plant.vehicle import SimulatedVehicle

FLUSH_INTERVAL_S = 1.0
LOG_NAME = "sitl"


def _level(severity: int) -> int:
    """MAV_SEVERITY -> `logging` level."""
    if severity <= mavlink.MAV_SEVERITY_CRITICAL:
        return logging.CRITICAL
    if severity == mavlink.MAV_SEVERITY_ERROR:
        return logging.ERROR
    if severity == mavlink.MAV_SEVERITY_WARNING:
        return logging.WARNING
    return logging.DEBUG if severity == mavlink.MAV_SEVERITY_DEBUG else logging.INFO


class SitlLog:
    def __init__(self, path: str | Path, scenario: Scenario, vehicle: Vehicle, seed: int) -> None:
        self._log: FlightLog = open_sim_log(path, scenario, vehicle, seed, runner="sitl")
        self._flushed_at = time.monotonic()
        self._pending: deque[tuple] = deque()  # (topic, t_us, what to write it from)

    def truth(self, t_us: int, plant: SimulatedVehicle) -> None:
        """The true state of `plant` now (t_us), written by a later `write_pending`."""
        self._pending.append(("/truth", t_us, (plant, plant.state.x.copy(), plant.rotor_speeds.copy(), plant.failed_rotor)))

    def bridge_status(self, t_us: int, msg: mavlink.MAVLink_bridge_status_message) -> None:
        """A BRIDGE_STATUS sent at t_us, written by a later `write_pending`."""
        self._pending.append(("/bridge_status", t_us, msg))

    @property
    def pending(self) -> int:
        """Records taken and not yet written."""
        return len(self._pending)

    def write_pending(self, limit: int | None = None) -> None:
        """Write the records taken and not yet written, oldest first (at most `limit`)."""
        pending = self._pending
        for _ in range(len(pending) if limit is None else min(limit, len(pending))):
            topic, t_us, source = pending.popleft()
            if topic == "/truth":
                message = truth_message(source[0], t_us / 1e6, *source[1:])
            else:
                message = bridge_status_message(t_us / 1e6, BridgeStatus.from_message(source))
            self._log.write(topic, t_us * 1000, message)

    def event(self, t_us: int, kind: str, detail: dict) -> None:
        self._log.event(t_us * 1000, kind, **detail)

    def text(self, t_us: int, severity: int, text: str) -> None:
        """A line on /log; `severity` is a MAV_SEVERITY."""
        self._log.text(t_us * 1000, _level(severity), text, name=LOG_NAME)

    def link(self, t_us: int, counters: dict[str, int]) -> None:
        self._log.write("/link", t_us * 1000, {"t": t_us / 1e6, **counters})

    def tick(self) -> None:
        """Flush if a second of wall time has passed since the last flush."""
        now = time.monotonic()
        if now - self._flushed_at >= FLUSH_INTERVAL_S:
            self._log.flush()
            self._flushed_at = now

    def close(self) -> None:
        self.write_pending()
        self._log.close()
