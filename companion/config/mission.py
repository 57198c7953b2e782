"""Mission files: what the companion flies on a real vehicle (TOML, validated on load).

A mission names the vehicle it was written for, the trajectory and how long to fly it,
how the flight starts and ends (`[phases]`), the control rate and the observer and
failure-handling options. It holds nothing a real flight does not have: disturbances,
sensor noise, model mismatch, injected failures and the simulated motion capture belong to
a simulation scenario (`sitl.scenario`), which names the mission it simulates. A mission
file with one of those tables is refused with a message naming it.

Every flight ends on the ground: a mission that starts on the ground (`start = "ground"`)
takes off from where the vehicle stands, flies the trajectory and lands under its end; one
that starts in the air (`start = "air"`: the companion takes over a vehicle hovering at
the trajectory's start) flies the trajectory and lands under its end at `ground_z_m`
(NED, the motion-capture frame's floor). Shipped missions live in `companion/missions/`;
`load_mission("mission-ch3")` finds them by name, any other argument is a path. A file may
start from another with `extends = "NAME"` and give only what differs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from companion.config.landing import LandingMission, parse_mission_landing
from companion.config.validated_toml import ConfigError, Table, hint_missing_keys, load_toml_extending
from companion.flight import trajectory as traj

MISSION_DIR = Path(__file__).resolve().parents[1] / "missions"

# Tables and keys only a simulation has (sitl.scenario): refused in a mission file.
SIMULATION_ONLY = {
    "disturbance": "disturbances are simulated",
    "noise": "sensor noise is simulated",
    "mismatch": "model mismatch is simulated",
    "failure": "injected rotor failures are simulated",
    "mocap": "the motion-capture stream's rate, latency and losses are simulated",
    "plant": "the simulated vehicle's integration and ESC model are simulated",
    "start": "the simulated vehicle's initial state is simulated",
    "flight_controller": "the emulated flight controller's settings are simulated",
    "seed": "the random seed drives simulated noise",
    "mission": "a simulation scenario names its mission; a mission file is one",
}
RECOVERY_STRATEGIES = ("auto", "yaw-free", "yaw-free-reversed", "seed", "bidirectional", "none")


@dataclass(frozen=True)
class Phases:
    """How the flight starts and ends (see the module docstring)."""

    start_on_ground: bool = True
    takeoff_s: float = 4.0  # climb from where it stands to the trajectory's start (ground start)
    land_s: float = 4.0  # descend from the trajectory's end to the ground
    ground_z_m: float = 0.0  # where the ground is (NED, m) for a start in the air


@dataclass(frozen=True)
class FailureOptions:
    """Rotor-failure detection and recovery (docs/equations.md §7)."""

    detection: bool = True  # run the model family and the detector
    statistic: str = "residual"  # or the seed's "lyapunov"
    adaptive_threshold: bool = True
    a0: float = 2.0
    isolation: str = "signature"  # or the seed's "argmin"
    recovery: str = "auto"  # companion.fault.recovery.STRATEGIES, or "none" (detect only)
    baseline: bool = False  # also run the EKF rotor-health baseline (companion.fault.health_ekf)
    # recovery landing after a confirmed failure (companion.flight.plan.recovery_landing)
    land_hold_s: float = 2.0  # hold over the point where the failure was isolated, to stabilise
    land_speed_m_s: float = 0.6  # peak descent speed (the descent is rest to rest)
    safe_point_m: tuple[float, float] | None = None  # [north, east] to land at instead (NED, m)
    on_stop: str = "terminate"  # a watchdog stop with a rotor out: the FC is told to "terminate" or "land"
    # the detector runs in take-off, track and landing while the estimated height above the
    # ground is at least this (m): below it the feet touch, and contact and ground effect
    # look like the disturbance of a lost rotor
    detect_above_m: float = 0.3


@dataclass(frozen=True)
class ObserverOptions:
    discretisation: str = "exact"
    actuator_model: bool = True
    estimates_in_control: bool = True


@dataclass(frozen=True)
class TrajectorySpec:
    """The trajectory table as written; `build()` makes the Trajectory object."""

    kind: str
    params: dict

    def build(self) -> traj.Trajectory:
        p = self.params
        if self.kind == "hold":
            main = traj.Hold(np.array(p["position"]), p["yaw"])
        elif self.kind == "rest-to-rest":
            points = [np.array(x) for x in p["waypoints"]]
            segs = [traj.RestToRest(a, b, d, p["yaw"], p["yaw"]) for a, b, d in zip(points, points[1:], p["segment_s"])]
            segs.append(traj.Hold(points[-1], p["yaw"]))
            main = traj.Sequence(segs)
        elif self.kind == "circle":
            main = traj.Circle(np.array(p["centre"]), p["radius_m"], p["period_s"], p["phase"], yaw=p["yaw"])
        elif self.kind == "figure-eight":
            main = traj.FigureEight(np.array(p["centre"]), tuple(p["size_m"]), p["period_s"], yaw=p["yaw"],
                                    ramp_s=p["ramp_s"], cruise_s=p["cruise_s"])
        else:  # pragma: no cover - parse_trajectory only builds known kinds
            raise ValueError(self.kind)
        if p["hold_before_s"] > 0:
            start, yaw, _ = main.sample(0.0)
            return traj.Sequence([traj.Hold(start[0], yaw, p["hold_before_s"]), main])
        return main


@dataclass(frozen=True)
class Mission:
    name: str
    source: str
    description: str
    vehicle: str  # the vehicle file it was written for (companion run's default)
    duration_s: float  # how long the trajectory is flown
    trajectory: TrajectorySpec
    phases: Phases
    control_rate_hz: float | None  # None: the vehicle's
    observer: ObserverOptions
    failure: FailureOptions
    path: Path | None = None  # the file it was loaded from (attached to every flight log)
    landing: LandingMission | None = None  # [landing]: land on a moving target instead of under the trajectory's end

    def with_overrides(self, **changes) -> "Mission":
        return replace(self, **changes)


def load_mission(name_or_path: str | Path) -> Mission:
    path, data = load_toml_extending(str(name_or_path), MISSION_DIR, "mission")
    return replace(parse_mission(data, source=path.name), path=path.resolve())


def shipped_missions() -> list[str]:
    return sorted(p.stem for p in MISSION_DIR.glob("*.toml"))


@hint_missing_keys
def parse_mission(data: dict, source: str = "<mission>") -> Mission:
    for key, why in SIMULATION_ONLY.items():
        if key in data:
            raise ConfigError(f"{source}: {key}: simulation only ({why}); a mission file describes what the companion "
                              f"flies on a real vehicle: put it in a scenario for `companion sim` / `sitl serve`")
    top = Table(data, source)
    name = top.string("name")
    description = top.string("description", "")
    vehicle = top.string("vehicle", "hex550")
    duration = top.number("duration_s", positive=True)
    trajectory = parse_trajectory(top.table("trajectory"))

    ph = top.table("phases", optional=True)
    start = ph.string("start", "ground", choices=["ground", "air"])
    phases = Phases(
        start_on_ground=start == "ground",
        takeoff_s=ph.number("takeoff_s", 4.0, positive=True),
        land_s=ph.number("land_s", 4.0, positive=True),
        ground_z_m=ph.number("ground_z_m", 0.0),
    )
    if start == "ground" and ph.has("ground_z_m"):
        raise ph.error("ground_z_m", "only for start = 'air' (a flight from the ground lands where it took off)")
    ph.finish()

    ctl = top.table("control", optional=True)
    control_rate = ctl.number("rate_hz", None, positive=True) if ctl.has("rate_hz") else None
    ctl.finish()

    obs = top.table("observer", optional=True)
    observer = ObserverOptions(
        discretisation=obs.string("discretisation", "exact", choices=["exact", "euler"]),
        actuator_model=obs.boolean("actuator_model", True),
        estimates_in_control=obs.boolean("estimates_in_control", True),
    )
    obs.finish()

    fo = top.table("failure_handling", optional=True)
    failure = FailureOptions(
        detection=fo.boolean("detection", True),
        statistic=fo.string("statistic", "residual", choices=["residual", "lyapunov"]),
        adaptive_threshold=fo.string("threshold", "adaptive", choices=["adaptive", "fixed"]) == "adaptive",
        a0=fo.number("a0", 2.0, positive=True),
        isolation=fo.string("isolation", "signature", choices=["signature", "argmin"]),
        recovery=fo.string("recovery", "auto", choices=RECOVERY_STRATEGIES),
        baseline=fo.boolean("baseline", False),
        land_hold_s=fo.number("land_hold_s", 2.0, nonnegative=True),
        land_speed_m_s=fo.number("land_speed_m_s", 0.6, positive=True),
        safe_point_m=tuple(float(v) for v in fo.vector("safe_point_m", 2)) if fo.has("safe_point_m") else None,
        on_stop=fo.string("on_stop", "terminate", choices=["terminate", "land"]),
        detect_above_m=fo.number("detect_above_m", 0.3, nonnegative=True),
    )
    fo.finish()
    landing = parse_mission_landing(top.table("landing")) if top.has("landing") else None
    top.finish()
    mission = Mission(name=name, source=source, description=description, vehicle=vehicle, duration_s=duration,
                      trajectory=trajectory, phases=phases, control_rate_hz=control_rate, observer=observer,
                      failure=failure, landing=landing)
    _check_above_ground(mission)
    return mission


def _check_above_ground(mission: Mission) -> None:
    """An air start's trajectory must stay above the ground it will land on."""
    if mission.phases.start_on_ground:
        return
    pattern = mission.trajectory.build()
    lowest = max(pattern.sample(t)[0][0][2] for t in np.linspace(0.0, mission.duration_s, 200))
    if lowest >= mission.phases.ground_z_m:
        raise ConfigError(f"{mission.source}: trajectory: reaches z = {lowest:g} m, at or below the ground "
                          f"(phases.ground_z_m = {mission.phases.ground_z_m:g}; NED, z is down)")


def parse_trajectory(t: Table) -> TrajectorySpec:
    kind = t.string("type", choices=["hold", "rest-to-rest", "circle", "figure-eight"])
    p: dict = {"yaw": math.radians(t.number("yaw_deg", 0.0)), "hold_before_s": t.number("hold_before_s", 0.0, nonnegative=True)}
    if kind == "hold":
        p["position"] = t.vector("position", 3)
    elif kind == "rest-to-rest":
        wps = t._get("waypoints", None)
        if not isinstance(wps, list) or len(wps) < 2:
            raise t.error("waypoints", "expected an array of at least two [north, east, down] points")
        points = []
        for i, wp in enumerate(wps):
            if not isinstance(wp, list) or len(wp) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in wp):
                raise t.error("waypoints", f"point {i}: expected [north, east, down] in m")
            points.append([float(v) for v in wp])
        p["waypoints"] = points
        segs = t.vector("segment_s", len(points) - 1, positive=True)
        p["segment_s"] = segs
    elif kind == "circle":
        p["centre"] = t.vector("centre", 3)
        p["radius_m"] = t.number("radius_m", positive=True)
        p["period_s"] = t.number("period_s", positive=True)
        p["phase"] = math.radians(t.number("phase_deg", 0.0))  # where on the circle it starts (0: north of centre)
    elif kind == "figure-eight":
        p["centre"] = t.vector("centre", 3)
        p["size_m"] = t.vector("size_m", 2, positive=True)
        p["period_s"] = t.number("period_s", positive=True)
        p["ramp_s"] = t.number("ramp_s", 0.0, nonnegative=True)  # its speed rises smoothly from 0 over this long
        p["cruise_s"] = t.number("cruise_s", math.inf, positive=True) if t.has("cruise_s") else math.inf
        if t.has("cruise_s") and not p["ramp_s"]:
            raise t.error("cruise_s", "only with ramp_s (the figure slows down to rest over ramp_s after cruise_s)")
    t.finish()
    return TrajectorySpec(kind, p)
