"""Scenario files: what to fly, in what conditions (TOML, validated on load).

A scenario names the vehicle, the trajectory, the disturbances, failures, measurement
noise, plant/model mismatch, observer options, loop rates and the random seed. The same
file drives the in-process simulation, the MAVLink SITL (plant side: disturbances,
failures, noise, mismatch) and the companion (trajectory, observer options). Shipped
scenarios live in `sitl/scenarios/`; `load_scenario("seed-ch3")` finds them by name.
The format is documented by those files and `docs/scenario-file.md`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from companion.flight import trajectory as traj
from companion.config.validated_toml import ConfigError, Table, load_toml, resolve_named_file

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "sitl" / "scenarios"


@dataclass(frozen=True)
class Disturbance:
    """Per axis `sum_k amp_k sin(freq_k t + phase_k) + constant`."""

    amplitude: np.ndarray  # (K, 3)
    frequency: np.ndarray  # (K, 3) rad/s
    phase: np.ndarray  # (K, 3) rad
    constant: np.ndarray  # (3,)
    frame: str = "euler"  # rotation only: "euler" (sigma_xi of the spec) or "body"

    @staticmethod
    def none() -> "Disturbance":
        return Disturbance(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))

    def __call__(self, t: float) -> np.ndarray:
        return self.constant + np.sum(self.amplitude * np.sin(self.frequency * t + self.phase), axis=0)


@dataclass(frozen=True)
class Failure:
    rotor: int  # 1-based
    time_s: float


@dataclass(frozen=True)
class Mismatch:
    """Plant parameter = vehicle-file value x scale."""

    mass: float = 1.0
    inertia: float = 1.0
    thrust_coeff: float = 1.0
    esc_time_constant: float = 1.0


@dataclass(frozen=True)
class MocapConfig:
    """How the motion-capture stream reaches the companion (SITL side)."""

    rate_hz: float = 100.0
    latency_s: float = 0.0
    loss_probability: float = 0.0
    dropouts: tuple[tuple[float, float], ...] = ()  # (start_s, duration_s) windows with no samples

    def in_dropout(self, t: float) -> bool:
        return any(start <= t < start + dur for start, dur in self.dropouts)


@dataclass(frozen=True)
class MissionSpec:
    """Fly from the ground: climb to the trajectory's start, fly it, land under its end."""

    takeoff_s: float = 4.0
    land_s: float = 4.0


@dataclass(frozen=True)
class FailureOptions:
    """Rotor-failure detection and recovery (spec 7)."""

    detection: bool = True  # run the 7-model family and the detector
    statistic: str = "residual"  # or the seed's "lyapunov"
    adaptive_threshold: bool = True
    a0: float = 2.0
    isolation: str = "signature"  # or the seed's "argmin"
    recovery: str = "yaw-free"  # companion.fault.recovery.STRATEGIES, or "none" (detect only)
    baseline: bool = False  # also run the EKF rotor-health baseline (companion.fault.health_ekf)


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
            main = traj.Circle(np.array(p["centre"]), p["radius_m"], p["period_s"], yaw=p["yaw"])
        elif self.kind == "figure-eight":
            main = traj.FigureEight(np.array(p["centre"]), tuple(p["size_m"]), p["period_s"], yaw=p["yaw"])
        else:  # pragma: no cover - parse_trajectory only builds known kinds
            raise ValueError(self.kind)
        if p["hold_before_s"] > 0:
            start, yaw, _ = main.sample(0.0)
            return traj.Sequence([traj.Hold(start[0], yaw, p["hold_before_s"]), main])
        return main


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str
    description: str
    vehicle: str
    duration_s: float
    seed: int
    control_rate_hz: float | None
    plant_rate_hz: float
    ideal_reversal: bool
    ground: bool
    trajectory: TrajectorySpec
    start_position: tuple[float, float, float] | None  # None: where the trajectory starts
    rotation_disturbance: Disturbance
    translation_disturbance: Disturbance
    failures: tuple[Failure, ...]
    position_noise_m: float
    attitude_noise_rad: float
    mismatch: Mismatch
    observer: ObserverOptions
    mission: MissionSpec | None = None  # None: start hovering at the trajectory's start
    failure: FailureOptions = FailureOptions()
    mocap: MocapConfig = MocapConfig()
    failsafe_land_after_s: float = 5.0
    path: Path | None = None  # the file it was loaded from (logged with every flight)

    def with_overrides(self, **changes) -> "Scenario":
        return replace(self, **changes)


def load_scenario(name_or_path: str | Path) -> Scenario:
    path = resolve_named_file(str(name_or_path), SCENARIO_DIR, "scenario")
    return replace(parse_scenario(load_toml(path), source=path.name), path=path.resolve())


def shipped_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def parse_scenario(data: dict, source: str = "<scenario>") -> Scenario:
    top = Table(data, source)
    name = top.string("name")
    description = top.string("description", "")
    vehicle = top.string("vehicle", "hex550")
    duration = top.number("duration_s", positive=True)
    seed = top.integer("seed", 1, lo=0)

    ctl = top.table("control", optional=True)
    control_rate = ctl.number("rate_hz", None, positive=True) if ctl.has("rate_hz") else None
    ctl.finish()

    plant = top.table("plant", optional=True)
    plant_rate = plant.number("rate_hz", 1000.0, positive=True)
    reversal = plant.string("reversal", "realistic", choices=["realistic", "ideal"])
    ground = plant.boolean("ground", False)
    plant.finish()
    obs = top.table("observer", optional=True)
    observer = ObserverOptions(
        discretisation=obs.string("discretisation", "exact", choices=["exact", "euler"]),
        actuator_model=obs.boolean("actuator_model", True),
        estimates_in_control=obs.boolean("estimates_in_control", True),
    )
    obs.finish()

    trajectory = parse_trajectory(top.table("trajectory"))
    start = top.table("start", optional=True)
    start_position = start.vector("position", 3) if start.has("position") else None
    start.finish()

    dist = top.table("disturbance", optional=True)
    rot = parse_disturbance(dist.table("rotation", optional=True), rotation=True)
    trans = parse_disturbance(dist.table("translation", optional=True), rotation=False)
    dist.finish()

    failures = []
    for ft in top.tables("failure"):
        failures.append(Failure(ft.integer("rotor", lo=1, hi=12), ft.number("time_s", nonnegative=True)))
        ft.finish()

    noise = top.table("noise", optional=True)
    pos_noise = noise.number("position_std_m", 1e-4, nonnegative=True)
    att_noise = noise.number("attitude_std_rad", math.radians(0.1), nonnegative=True)
    noise.finish()

    mc = top.table("mocap", optional=True)
    dropouts = []
    for d in mc.tables("dropout"):
        dropouts.append((d.number("start_s", nonnegative=True), d.number("duration_s", positive=True)))
        d.finish()
    mocap = MocapConfig(
        rate_hz=mc.number("rate_hz", 100.0, positive=True),
        latency_s=mc.number("latency_s", 0.0, nonnegative=True),
        loss_probability=mc.number("loss_probability", 0.0, lo=0.0, hi=1.0),
        dropouts=tuple(dropouts),
    )
    mc.finish()
    mission = None
    if top.has("mission"):
        ms = top.table("mission")
        mission = MissionSpec(ms.number("takeoff_s", 4.0, positive=True), ms.number("land_s", 4.0, positive=True))
        ms.finish()
        if not ground:
            raise top.error("mission", "a mission starts and ends on the ground: set [plant] ground = true")
    fo = top.table("failure_handling", optional=True)
    failure = FailureOptions(
        detection=fo.boolean("detection", True),
        statistic=fo.string("statistic", "residual", choices=["residual", "lyapunov"]),
        adaptive_threshold=fo.string("threshold", "adaptive", choices=["adaptive", "fixed"]) == "adaptive",
        a0=fo.number("a0", 2.0, positive=True),
        isolation=fo.string("isolation", "signature", choices=["signature", "argmin"]),
        recovery=fo.string("recovery", "yaw-free", choices=["yaw-free", "yaw-free-reversed", "seed", "bidirectional", "none"]),
        baseline=fo.boolean("baseline", False),
    )
    fo.finish()
    fs = top.table("failsafe", optional=True)
    land_after = fs.number("land_after_s", 5.0, nonnegative=True)
    fs.finish()

    mm = top.table("mismatch", optional=True)
    mismatch = Mismatch(
        mass=mm.number("mass", 1.0, positive=True),
        inertia=mm.number("inertia", 1.0, positive=True),
        thrust_coeff=mm.number("thrust_coeff", 1.0, positive=True),
        esc_time_constant=mm.number("esc_time_constant", 1.0, positive=True),
    )
    mm.finish()
    top.finish()
    return Scenario(
        name=name, source=source, description=description, vehicle=vehicle, duration_s=duration, seed=seed,
        control_rate_hz=control_rate, plant_rate_hz=plant_rate, ideal_reversal=reversal == "ideal", ground=ground,
        trajectory=trajectory, start_position=start_position, rotation_disturbance=rot, translation_disturbance=trans, failures=tuple(failures),
        position_noise_m=pos_noise, attitude_noise_rad=att_noise, mismatch=mismatch, observer=observer,
        mission=mission, failure=failure, mocap=mocap, failsafe_land_after_s=land_after,
    )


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
    elif kind == "figure-eight":
        p["centre"] = t.vector("centre", 3)
        p["size_m"] = t.vector("size_m", 2, positive=True)
        p["period_s"] = t.number("period_s", positive=True)
    t.finish()
    return TrajectorySpec(kind, p)


def parse_disturbance(t: Table, rotation: bool) -> Disturbance:
    frame = t.string("frame", "euler", choices=["euler", "body"]) if rotation else "euler"
    const = np.array(t.vector("constant", 3, (0.0, 0.0, 0.0)))
    amps, freqs, phases = [], [], []
    for s in t.tables("sinusoid"):
        amps.append(s.vector("amplitude", 3))
        freqs.append(s.vector("frequency_rad_s", 3, nonnegative=True))
        phases.append(s.vector("phase_rad", 3, (0.0, 0.0, 0.0)))
        s.finish()
    t.finish()
    shape = (len(amps), 3)
    return Disturbance(
        np.array(amps, float).reshape(shape), np.array(freqs, float).reshape(shape),
        np.array(phases, float).reshape(shape), const, frame,
    )


def check_rates(scenario: Scenario, control_rate_hz: float) -> None:
    """The plant must step a whole number of times per control tick."""
    ratio = scenario.plant_rate_hz / control_rate_hz
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ConfigError(
            f"{scenario.source}: plant.rate_hz ({scenario.plant_rate_hz:g}) must be a whole multiple "
            f"of the control rate ({control_rate_hz:g} Hz)"
        )


def with_cli_overrides(scenario: Scenario, fail_rotor: int | None = None, fail_at: float | None = None,
                       position_noise: float | None = None, seed: int | None = None) -> Scenario:
    """The scenario with the command line's --fail-rotor/--fail-at/--position-noise/--seed."""
    changes: dict = {}
    if (fail_rotor is None) != (fail_at is None):
        raise ConfigError("--fail-rotor and --fail-at go together")
    if fail_rotor is not None:
        if fail_at < 0:
            raise ConfigError(f"--fail-at must be >= 0, got {fail_at:g}")
        if fail_rotor < 1:
            raise ConfigError(f"--fail-rotor must be >= 1, got {fail_rotor}")
        changes["failures"] = (Failure(fail_rotor, fail_at),)
    if position_noise is not None:
        if position_noise < 0:
            raise ConfigError(f"--position-noise must be >= 0, got {position_noise:g}")
        changes["position_noise_m"] = position_noise
    if seed is not None:
        changes["seed"] = seed
    return scenario.with_overrides(**changes) if changes else scenario


def add_override_arguments(p) -> None:
    """The scenario overrides every simulated-flight command accepts."""
    p.add_argument("--seed", type=int, help="random seed (overrides the scenario's)")
    p.add_argument("--fail-rotor", type=int, metavar="N", help="lose rotor N (1-based) in flight (with --fail-at)")
    p.add_argument("--fail-at", type=float, metavar="T", help="... at T seconds")
    p.add_argument("--position-noise", type=float, metavar="M", help="mocap position noise std (m)")
