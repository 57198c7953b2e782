"""The plan a flight flies: take off, the mission's trajectory, land (pure logic).

`MissionPlan` builds the whole reference in mission time tau (0 when the companion takes
control): from the ground, a rest-to-rest climb from where the vehicle stands to the
trajectory's start (none when the flight starts in the air), the trajectory for the
mission's duration, a rest-to-rest descent to a point just below the ground under the
trajectory's end (so the vehicle settles on its feet instead of hovering a centimetre
up), and a hold there. Every flight ends on the ground.

`recovery_landing` replaces the plan when a rotor failure is confirmed (docs/fault-tolerance.md):
hold over the point where the vehicle is (or fly to a configured safe point at that height),
then descend rest to rest at a bounded peak speed to just below the ground, and hold there.
The flight then ends as every flight does: landed, idle, disarmed.

`LandedDetector` says when the vehicle is down: during the descent's last part, the
estimated height is within `z_tol` of the ground, not rising faster than `v_tol`, for
`hold_s`. Then the runner commands idle and disarms. Contact ends the flight at once: a
controller that kept flying on the ground would take the ground's reaction (the stop of
the vehicle's horizontal drift, its levelling) for a disturbance, tilt against it and
could lift off again (before: with 0.5 s of "still" asked, 2 of 18 nominal 200 s flights
at 1 mm noise relaunched and crashed at touchdown).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from companion.config.mission import Phases
from companion.flight import trajectory as traj


class Phase(str, Enum):
    PREFLIGHT = "preflight"  # waiting for the flight controller and mocap
    ARMING = "arming"
    ENTERING_CONTROL = "entering_control"
    TAKEOFF = "takeoff"
    TRACK = "track"
    LAND = "land"
    RECOVERY = "recovery"  # a rotor failure confirmed: stabilise, descend, land (recovery_landing)
    APPROACH = "approach"  # landing on a moving target (companion.flight.deck_landing): track above it
    DESCEND = "descend"  # ... descend onto it
    TARGET_LOST = "target_lost"  # ... climb and hold above its last estimate
    LANDED = "landed"  # down: idle and disarm
    DONE = "done"
    FAILSAFE = "failsafe"  # the companion stopped commanding; the flight controller flies

    @property
    def commanding(self) -> bool:
        return self in (Phase.TAKEOFF, Phase.TRACK, Phase.LAND, Phase.RECOVERY, Phase.LANDED, Phase.APPROACH,
                        Phase.DESCEND, Phase.TARGET_LOST)


LAND_BELOW_GROUND_M = 0.05
PEAK_OVER_MEAN_SPEED = 630.0 / 256.0  # the rest-to-rest profile's peak h'(1/2) over its mean speed
MIN_MOVE_S = 1.0


@dataclass(frozen=True)
class MissionPlan:
    reference: traj.Sequence
    takeoff_end_s: float
    track_end_s: float
    land_end_s: float
    ground_z: float

    @staticmethod
    def build(pattern: traj.Trajectory, duration_s: float, position: np.ndarray, phases: Phases) -> "MissionPlan":
        """The plan from `position` (NED, m: where the vehicle is when control begins)."""
        start, yaw0, _ = pattern.sample(0.0)
        end, yaw1, _ = pattern.sample(duration_s)
        position = np.asarray(position, float)
        takeoff_s = phases.takeoff_s if phases.start_on_ground else 0.0
        ground_z = float(position[2]) if phases.start_on_ground else phases.ground_z_m
        touchdown = np.array([end[0][0], end[0][1], ground_z + LAND_BELOW_GROUND_M])
        segments = [
            traj.Clip(pattern, duration_s),
            traj.RestToRest(end[0], touchdown, phases.land_s, yaw1, yaw1),
            traj.Hold(touchdown, yaw1),
        ]
        if phases.start_on_ground:
            segments.insert(0, traj.RestToRest(position, start[0], takeoff_s, yaw0, yaw0))
        return MissionPlan(traj.Sequence(segments), takeoff_s, takeoff_s + duration_s,
                           takeoff_s + duration_s + phases.land_s, ground_z)

    def phase_at(self, tau: float) -> Phase:
        if tau < self.takeoff_end_s:
            return Phase.TAKEOFF
        if tau < self.track_end_s:
            return Phase.TRACK
        return Phase.LAND


def recovery_landing(plan: MissionPlan, tau: float, position: np.ndarray, yaw: float, hold_s: float,
                     speed_m_s: float, safe_point: tuple[float, float] | None = None) -> MissionPlan:
    """The plan after a confirmed rotor failure at mission time `tau` (s), the vehicle at
    `position` (NED, m, its estimate) with heading `yaw` (rad): hold there for `hold_s`
    (or move rest to rest to `safe_point` [north, east] at the same height), then descend
    rest to rest to `LAND_BELOW_GROUND_M` below `plan.ground_z` with a peak vertical speed
    of `speed_m_s` (m/s), and hold. `track_end_s` is `tau` (the tracking scored by the
    metrics ends where the recovery begins, as the logged phases say) and `land_end_s` the
    end of the descent; the landed detector watches the second half of that span."""
    here = np.asarray(position, float).copy()
    segments: list = [traj.Hold(here, yaw, tau)]  # (sampled only from tau on)
    over = here
    if safe_point is not None:
        over = np.array([safe_point[0], safe_point[1], here[2]])
        dist = float(np.linalg.norm(over - here))
        move_s = max(MIN_MOVE_S, PEAK_OVER_MEAN_SPEED * dist / speed_m_s, hold_s)
        segments.append(traj.RestToRest(here, over, move_s, yaw, yaw))
    else:
        segments.append(traj.Hold(here, yaw, hold_s))
    touchdown = np.array([over[0], over[1], plan.ground_z + LAND_BELOW_GROUND_M])
    descent_s = max(MIN_MOVE_S, PEAK_OVER_MEAN_SPEED * abs(touchdown[2] - over[2]) / speed_m_s)
    segments += [traj.RestToRest(over, touchdown, descent_s, yaw, yaw), traj.Hold(touchdown, yaw)]
    reference = traj.Sequence(segments)
    descent_start = float(reference.starts[2])
    return MissionPlan(reference, min(plan.takeoff_end_s, tau), tau, descent_start + descent_s, plan.ground_z)


class LandedDetector:
    def __init__(self, ground_z: float, z_tol: float = 0.01, v_tol: float = 0.1, hold_s: float = 0.05) -> None:
        self.ground_z, self.z_tol, self.v_tol, self.hold_s = ground_z, z_tol, v_tol, hold_s
        self._since: float | None = None

    def update(self, tau: float, z: float, vz: float) -> bool:
        """Feed the estimated height z (m, NED, down positive) and vertical speed at tau."""
        down = z > self.ground_z - self.z_tol and vz > -self.v_tol
        if not down:
            self._since = None
            return False
        if self._since is None:
            self._since = tau
        return tau - self._since >= self.hold_s
