"""Simulation scenarios: a mission and the world it is flown in (TOML, validated on load).

A scenario names the mission the companion flies (`mission = "NAME"`, a mission file of
`companion/missions/` or a path relative to the scenario) and adds what only a simulation
has: the simulated airframe (`[plant] airframe`, default the vehicle file's `airframe`),
its integration and ESC reversal model, where it starts, disturbances, model mismatch,
injected rotor failures, sensor noise, the simulated motion-capture stream (rate,
latency, losses, dropouts), the emulated flight controller's settings and the random seed.

The companion never sees any of it: over MAVLink it gets only the mission file; the
in-process runner hands the flight session only the mission. The same scenario drives the
in-process simulation (`sitl.inprocess`) and `sitl serve`. Shipped scenarios live in
`sitl/scenarios/`; `load_scenario("seed-ch3")` finds them by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from companion.config.mission import Mission, load_mission
from companion.config.validated_toml import ConfigError, Table, hint_missing_keys, load_toml, resolve_named_file
from companion.config.vehicle import Vehicle
from sitl.plant.airframe import Airframe, load_airframe, require_same_aircraft, shipped_airframes
from sitl.plant.deck import Deck, parse_deck

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
GROUND_Z_M = 0.0  # the simulated world's floor (NED): z = 0 is the motion-capture frame's ground


@dataclass(frozen=True)
class Disturbance:
    """Per axis `sum_k amp_k sin(freq_k t + phase_k) + constant`."""

    amplitude: np.ndarray  # (K, 3)
    frequency: np.ndarray  # (K, 3) rad/s
    phase: np.ndarray  # (K, 3) rad
    constant: np.ndarray  # (3,)
    frame: str = "euler"  # rotation only: "euler" (sigma_xi of docs/equations.md §3), "body" or "inertial" (sigma_I, docs/equations.md §9)


@dataclass(frozen=True)
class Failure:
    rotor: int  # 1-based
    time_s: float


@dataclass(frozen=True)
class Mismatch:
    """Plant parameter = airframe-file value x scale."""

    mass: float = 1.0
    inertia: float = 1.0
    thrust_coeff: float = 1.0
    esc_time_constant: float = 1.0


@dataclass(frozen=True)
class MocapConfig:
    """How the simulated motion-capture stream reaches the companion."""

    rate_hz: float = 100.0
    latency_s: float = 0.0
    loss_probability: float = 0.0
    dropouts: tuple[tuple[float, float], ...] = ()  # (start_s, duration_s) windows with no samples


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str
    description: str
    mission: Mission  # what the companion flies
    vehicle: str  # the companion's vehicle file (default: the mission's)
    airframe: str | Airframe | None  # the simulated airframe (None: the vehicle file's `airframe`)
    seed: int
    plant_rate_hz: float
    ideal_reversal: bool
    start_position: tuple[float, float, float] | None  # None: where the mission starts
    rotation_disturbance: Disturbance
    translation_disturbance: Disturbance
    failures: tuple[Failure, ...]
    position_noise_m: float
    attitude_noise_rad: float
    gyro_noise_rad_s: float
    mismatch: Mismatch
    mocap: MocapConfig = MocapConfig()
    failsafe_land_after_s: float = 5.0  # the emulated PX4's loiter time before its failsafe lands
    path: Path | None = None  # the file it was loaded from (attached to the SITL's log)
    deck: Deck | None = None  # a ground vehicle's deck to land on (sitl.plant.deck)
    start_attitude_deg: tuple[float, float, float] | None = None  # [start] Z-Y-X roll, pitch, yaw; None: level
    start_body_rates: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [start] body rates (rad/s, FRD)
    airframe_mismatch_ok: bool = False  # fly an airframe the vehicle file does not describe (sitl.plant.airframe.mismatches)

    def with_overrides(self, **changes) -> "Scenario":
        return replace(self, **changes)

    def with_mission(self, **changes) -> "Scenario":
        """The scenario with its mission's fields changed (campaigns, tests)."""
        return replace(self, mission=replace(self.mission, **changes))

    # what the simulators read of the mission
    @property
    def duration_s(self) -> float:
        return self.mission.duration_s

    @property
    def on_ground(self) -> bool:
        return self.mission.phases.start_on_ground


def load_scenario(name_or_path: str | Path) -> Scenario:
    path = resolve_named_file(str(name_or_path), SCENARIO_DIR, "scenario")
    return replace(parse_scenario(load_toml(path), source=path.name, directory=path.parent), path=path.resolve())


def shipped_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


@hint_missing_keys
def parse_scenario(data: dict, source: str = "<scenario>", directory: Path | None = None) -> Scenario:
    """Parse a scenario table. `mission` names a mission file (shipped name, or a path
    relative to `directory`), or is a Mission object already (tests)."""
    top = Table(data, source)
    name = top.string("name")
    description = top.string("description", "")
    mission_ref = top._get("mission", None)
    if isinstance(mission_ref, Mission):
        mission = mission_ref
    elif isinstance(mission_ref, str):
        relative = directory / mission_ref if directory is not None else None
        mission = load_mission(relative if relative is not None and relative.suffix == ".toml" and relative.exists()
                               else mission_ref)
    else:
        raise top.error("mission", "missing: the name of a mission file (companion/missions) or a path to one")
    vehicle = top.string("vehicle", mission.vehicle)
    seed = top.integer("seed", 1, lo=0)

    plant = top.table("plant", optional=True)
    plant_rate = plant.number("rate_hz", 1000.0, positive=True)
    reversal = plant.string("reversal", "realistic", choices=["realistic", "ideal"])
    airframe = plant.string("airframe", None) if plant.has("airframe") else None
    plant.finish()

    start = top.table("start", optional=True)
    start_position = start.vector("position", 3) if start.has("position") else None
    start_attitude = start.vector("attitude_deg", 3) if start.has("attitude_deg") else None
    start_rates = start.vector("body_rates_rad_s", 3, (0.0, 0.0, 0.0))
    start.finish()
    if mission.phases.start_on_ground:
        for key in ("attitude_deg", "body_rates_rad_s"):
            if start.has(key):
                raise start.error(key, f"mission '{mission.name}' starts on the ground (level, at rest): "
                                       "only a start in the air ([phases] start = \"air\") may give it")
    if start_position is not None and mission.phases.start_on_ground and start_position[2] != GROUND_Z_M:
        raise start.error("position", f"mission '{mission.name}' starts on the ground: z must be {GROUND_Z_M:g}")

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
    gyro_noise = noise.number("gyro_std_rad_s", 5e-3, nonnegative=True)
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

    fc = top.table("flight_controller", optional=True)
    land_after = fc.number("land_after_s", 5.0, nonnegative=True)
    fc.finish()

    mm = top.table("mismatch", optional=True)
    mismatch = Mismatch(
        mass=mm.number("mass", 1.0, positive=True),
        inertia=mm.number("inertia", 1.0, positive=True),
        thrust_coeff=mm.number("thrust_coeff", 1.0, positive=True),
        esc_time_constant=mm.number("esc_time_constant", 1.0, positive=True),
    )
    mm.finish()
    deck = parse_deck(top.table("deck")) if top.has("deck") else None
    top.finish()
    if not mission.phases.start_on_ground and mission.phases.ground_z_m != GROUND_Z_M:
        raise ConfigError(f"{source}: mission '{mission.name}' lands at phases.ground_z_m = "
                          f"{mission.phases.ground_z_m:g}, but the simulated ground is at z = {GROUND_Z_M:g}")
    return Scenario(
        name=name, source=source, description=description, mission=mission, vehicle=vehicle, airframe=airframe,
        seed=seed, plant_rate_hz=plant_rate, ideal_reversal=reversal == "ideal", start_position=start_position,
        rotation_disturbance=rot, translation_disturbance=trans, failures=tuple(failures),
        position_noise_m=pos_noise, attitude_noise_rad=att_noise, gyro_noise_rad_s=gyro_noise, mismatch=mismatch,
        mocap=mocap, failsafe_land_after_s=land_after, deck=deck,
        start_attitude_deg=start_attitude, start_body_rates=start_rates,
    )


def parse_disturbance(t: Table, rotation: bool) -> Disturbance:
    frame = t.string("frame", "euler", choices=["euler", "body", "inertial"]) if rotation else "euler"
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


def start_state(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """(position, velocity, yaw, on_ground) the simulated vehicle starts in: on the ground
    under the trajectory's start for a mission that starts there, else hovering (at rest:
    the companion takes over a hovering vehicle) at the trajectory's start, or at
    `[start] position` when given."""
    ref0, yaw0, _ = scenario.mission.trajectory.build().sample(0.0)
    p0 = np.array(scenario.start_position, float) if scenario.start_position is not None else ref0[0].copy()
    if scenario.on_ground:
        p0[2] = GROUND_Z_M
    return p0, np.zeros(3), yaw0, scenario.on_ground


def airframe_for(scenario: Scenario, vehicle: Vehicle) -> Airframe:
    """The airframe the plant simulates: the scenario's (`[plant] airframe`, `--airframe`),
    else the one the companion's vehicle file says it describes (`airframe`, default its
    name). It must have as many rotors as the vehicle file drives outputs and, unless the
    scenario's `airframe_mismatch_ok`, be the aircraft the vehicle file describes."""
    choice = scenario.airframe if scenario.airframe is not None else vehicle.airframe
    if isinstance(choice, Airframe):
        airframe = choice
    else:
        try:
            airframe = load_airframe(choice)
        except ConfigError as exc:
            raise ConfigError(f"{exc}\n  (the simulated airframe for vehicle '{vehicle.name}': set `airframe` in the "
                              f"vehicle file, [plant] airframe in the scenario or --airframe; shipped: "
                              f"{', '.join(shipped_airframes())})") from None
    if airframe.n_rotors != vehicle.n_rotors:
        raise ConfigError(f"airframe {airframe.name} has {airframe.n_rotors} rotors, vehicle {vehicle.name} drives "
                          f"{vehicle.n_rotors} outputs")
    require_same_aircraft(airframe, vehicle, scenario.airframe_mismatch_ok)
    return airframe


def check_rates(scenario: Scenario, control_rate_hz: float) -> None:
    """The plant must step a whole number of times per control tick."""
    ratio = scenario.plant_rate_hz / control_rate_hz
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ConfigError(
            f"{scenario.source}: plant.rate_hz ({scenario.plant_rate_hz:g}) must be a whole multiple "
            f"of the control rate ({control_rate_hz:g} Hz)"
        )
