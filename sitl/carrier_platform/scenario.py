"""Carrier-platform scenarios (`sitl/scenarios/multibody/*.toml`, `kind = "carrier-platform"`):
the chapter 4 task and the simulated world it is flown in (docs/equations.md §10).

The task is the seed's: a 9th-order rest-to-rest polynomial of the platform pose
`q1 = [xP, yP, alpha]` from `start` to `end` in `duration_s` (derivatives to 4th order zero
at both ends; `companion.flight.trajectory.RestToRest`), and the same back. The world: the
plant's airframe file, its rate, the disturbances `sigma_q`, `sigma_beta` (one sinusoid per
coordinate, times `disturbance.scale`), the measurement noise of the platform position and
of both angles, and the seed of that noise. `[companion] zero_estimates = true` flies the
ablation (the EHGO's disturbance estimates zeroed in the control).

Every task parameter is a field, so campaigns vary end pose, duration, disturbance
amplitude and noise by file (or `dataclasses.replace`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.config.validated_toml import ConfigError, Table, hint_missing_keys, load_toml, resolve_named_file
from companion.flight.trajectory import RestToRest, Sequence

MULTIBODY_SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios" / "multibody"
KIND = "carrier-platform"


@dataclass(frozen=True)
class CarrierPlatformScenario:
    name: str
    source: str
    description: str
    vehicle: str
    airframe: str
    seed: int
    plant_rate_hz: float
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    duration_s: float  # of one leg; the flight is there and back
    dist_amplitude: tuple[float, ...]  # (4,) m/s^2, m/s^2, rad/s^2, rad/s^2 (already scaled)
    dist_frequency: tuple[float, ...]  # (4,) rad/s
    dist_phase: tuple[float, ...]  # (4,) rad
    dist_constant: tuple[float, ...]  # (4,)
    position_noise_m: float
    angle_noise_rad: float
    zero_estimates: bool
    path: Path | None = None

    @property
    def flight_s(self) -> float:
        return 2.0 * self.duration_s

    def trajectory(self) -> Sequence:
        start, end = np.array(self.start), np.array(self.end)
        return Sequence([RestToRest(start, end, self.duration_s), RestToRest(end, start, self.duration_s)])


def find_carrier_platform_scenario(name_or_path: str | Path) -> Path | None:
    """The scenario file if `name_or_path` names a carrier-platform scenario (shipped by
    name, or a file whose `kind` says so), else None."""
    text = str(name_or_path)
    shipped = MULTIBODY_SCENARIO_DIR / f"{text}.toml"
    if shipped.exists():
        return shipped
    path = Path(text)
    if path.suffix == ".toml" and path.exists():
        try:
            if load_toml(path).get("kind") == KIND:
                return path
        except ConfigError:
            return None
    return None


def load_carrier_platform_scenario(name_or_path: str | Path) -> CarrierPlatformScenario:
    path = resolve_named_file(str(name_or_path), MULTIBODY_SCENARIO_DIR, "carrier-platform scenario")
    return parse_carrier_platform_scenario(load_toml(path), path.name, path.resolve())


@hint_missing_keys
def parse_carrier_platform_scenario(data: dict, source: str = "<scenario>", path: Path | None = None) -> CarrierPlatformScenario:
    top = Table(data, source)
    top.string("kind", choices=[KIND])
    name = top.string("name")
    description = top.string("description", "")
    vehicle = top.string("vehicle", "carrier-platform")
    seed = top.integer("seed", 1, lo=0)
    plant = top.table("plant", optional=True)
    airframe = plant.string("airframe", vehicle)
    rate = plant.number("rate_hz", 1000.0, positive=True)
    plant.finish()
    task = top.table("task")
    start = task.vector("start", 3, (0.0, 0.0, 0.0))
    end = task.vector("end", 3)
    duration = task.number("duration_s", positive=True)
    task.finish()
    if max(abs(start[2]), abs(end[2])) >= math.pi / 2:
        raise task.error("end" if abs(end[2]) >= abs(start[2]) else "start",
                         "the platform angle must stay within +-90 deg (the rod would point down)")
    dist = top.table("disturbance", optional=True)
    scale = dist.number("scale", 1.0, nonnegative=True)
    amplitude = dist.vector("amplitude", 4, (0.0, 0.0, 0.0, 0.0))
    frequency = dist.vector("frequency_rad_s", 4, (0.0, 0.0, 0.0, 0.0), nonnegative=True)
    phase = dist.vector("phase_rad", 4, (0.0, 0.0, 0.0, 0.0))
    constant = dist.vector("constant", 4, (0.0, 0.0, 0.0, 0.0))
    dist.finish()
    noise = top.table("noise", optional=True)
    pos_noise = noise.number("position_std_m", 1e-4, nonnegative=True)
    ang_noise = noise.number("angle_std_rad", math.radians(0.1), nonnegative=True)
    noise.finish()
    comp = top.table("companion", optional=True)
    zero = comp.boolean("zero_estimates", False)
    comp.finish()
    top.finish()
    return CarrierPlatformScenario(
        name, source, description, vehicle, airframe, seed, rate, start, end, duration,
        tuple(scale * a for a in amplitude), frequency, phase, tuple(scale * c for c in constant),
        pos_noise, ang_noise, zero, path)
