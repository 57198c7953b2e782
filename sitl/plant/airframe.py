"""The simulated airframe as built: the plant's own description of the vehicle (TOML).

The plant never reads the companion's vehicle file: it integrates the physics of an
airframe file (`sitl/airframes/*.toml`) that lists every rotor where it sits, which way
it spins and which flight-controller output drives it, with the propeller's thrust and
drag-torque coefficients and the ESC's own pulse-to-speed map. A wrong mixer, a
mis-numbered motor or a wrong ESC map in the companion's vehicle file therefore flies
as badly in simulation as it would on the aircraft.

Each rotor j (output j, 1-based in the file's order) sits at `position_m` (FRD, m, from
the centre of mass), pushes along the unit `axis` (FRD; default `[0, 0, -1]`, up) with
force `f_j = c+ w^2` (`-c- w^2` reversed) and turns the body with the drag reaction
`-spin_j q_j axis`, `q_j = k+ w^2` (`-k- w^2` reversed), spin_j = +1 for a propeller
turning counter-clockwise seen from above (its drag pushes the body clockwise: positive
yaw in FRD), -1 for clockwise; PX4's `computeEffectivenessMatrix` writes the same as
`m = ct (r x axis) - ct km axis`. The wrench on the body is the sum over rotors of
`(f_j axis, r_j x f_j axis - spin_j q_j axis)`.

`[landing_gear] feet_m` (optional): the points (FRD, m, from the centre of mass) the
vehicle stands on; the deck contact of `sitl.plant.deck` pushes on them.

Flying a vehicle file on an airframe it does not describe (another ESC kind, rotors
elsewhere or spinning the other way) is refused by name unless asked for
(`require_same_aircraft`; `companion sim --airframe-mismatch-ok` for the studies that mean
it): the simulation would otherwise report on an aircraft nobody has.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.config.validated_toml import ConfigError, Table, hint_missing_keys, load_toml_extending
from companion.config.vehicle import Vehicle

AIRFRAME_DIR = Path(__file__).resolve().parents[1] / "airframes"
POSITION_TOLERANCE_M = 0.01  # a rotor of the vehicle file this far (horizontally) from the airframe's is elsewhere
AXIS_TOLERANCE_RAD = math.radians(1.0)  # a thrust axis tilted more than this is not the vehicle file's (straight up)


@dataclass(frozen=True)
class EscModel:
    """The ESCs as built: pulse -> settled speed, response and reversal."""

    reversible: bool
    time_constant_s: float
    reversal_time_s: float
    pwm_min_us: float
    pwm_max_us: float
    map_fwd: np.ndarray  # (a, b, c): PWM = a w^2 + b w + c, w >= 0
    map_rev: np.ndarray  # same for w < 0 (zeros when not reversible)


@dataclass(frozen=True)
class Airframe:
    name: str
    source: str
    description: str
    mass_kg: float
    inertia: np.ndarray  # (3,) principal moments, FRD (kg m^2)
    positions: np.ndarray = field(repr=False)  # (n, 3) rotor positions, FRD (m)
    axes: np.ndarray = field(repr=False)  # (n, 3) unit thrust directions, FRD
    spins: np.ndarray = field(repr=False)  # (n,) +1 counter-clockwise seen from above, -1 clockwise
    thrust_coeff_fwd: float = 0.0  # c+ (N s^2)
    thrust_coeff_rev: float = 0.0  # c- (N s^2)
    torque_coeff_fwd: float = 0.0  # k+ (N m s^2)
    torque_coeff_rev: float = 0.0  # k- (N m s^2)
    esc: EscModel | None = None
    path: Path | None = None
    feet: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)  # (F, 3) landing-gear points, FRD (m)

    @property
    def n_rotors(self) -> int:
        return int(self.positions.shape[0])

    def wrench_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(B_f, B_q), each (6, n): the body wrench [force; torque] (N, N m; FRD) is
        `B_f f + B_q q` for rotor forces f (N) and drag torques q (N m)."""
        B_f = np.vstack((self.axes.T, np.cross(self.positions, self.axes).T))
        B_q = np.vstack((np.zeros((3, self.n_rotors)), -(self.spins[:, None] * self.axes).T))
        return B_f, B_q


def load_airframe(name_or_path: str | Path) -> Airframe:
    path, data = load_toml_extending(str(name_or_path), AIRFRAME_DIR, "airframe")
    return parse_airframe(data, path.name, path.resolve())


def shipped_airframes() -> list[str]:
    return sorted(p.stem for p in AIRFRAME_DIR.glob("*.toml"))


@hint_missing_keys
def parse_airframe(data: dict, source: str = "<airframe>", path: Path | None = None) -> Airframe:
    top = Table(data, source)
    name = top.string("name")
    description = top.string("description", "")
    body = top.table("body")
    mass = body.number("mass_kg", positive=True)
    inertia = np.array(body.vector("inertia_kg_m2", 3, positive=True))
    body.finish()

    prop = top.table("propeller")
    c_fwd = prop.number("thrust_coeff_fwd", positive=True)
    k_fwd = prop.number("torque_coeff_fwd", positive=True)
    c_rev = prop.number("thrust_coeff_rev", 0.0, nonnegative=True)
    k_rev = prop.number("torque_coeff_rev", 0.0, nonnegative=True)
    prop.finish()

    et = top.table("esc")
    reversible = et.boolean("reversible")
    pwm_min = et.number("pwm_min_us", lo=500.0, hi=2500.0)
    pwm_max = et.number("pwm_max_us", lo=500.0, hi=2500.0)
    if pwm_max <= pwm_min:
        raise et.error("pwm_max_us", f"must exceed pwm_min_us ({pwm_min:g}), got {pwm_max:g}")
    esc = EscModel(
        reversible=reversible,
        time_constant_s=et.number("time_constant_s", positive=True),
        reversal_time_s=et.number("reversal_time_s", positive=True) if reversible else et.number("reversal_time_s", 0.0, nonnegative=True),
        pwm_min_us=pwm_min, pwm_max_us=pwm_max,
        map_fwd=np.array(et.vector("map_fwd", 3)),
        map_rev=np.array(et.vector("map_rev", 3)) if reversible else np.zeros(3),
    )
    if not reversible and et.has("map_rev"):
        raise et.error("map_rev", "only for a reversible ESC (esc.reversible = true)")
    et.finish()
    if reversible and (c_rev <= 0.0 or k_rev <= 0.0):
        raise prop.error("thrust_coeff_rev" if c_rev <= 0.0 else "torque_coeff_rev",
                         "must be > 0 for reversible ESCs (esc.reversible = true)")

    positions, axes, spins = [], [], []
    rotors = top.tables("rotor")
    if len(rotors) < 4:
        raise top.error("rotor", f"expected at least 4 [[rotor]] tables, got {len(rotors)}")
    for r in rotors:
        positions.append(r.vector("position_m", 3))
        axis = np.array(r.vector("axis", 3, (0.0, 0.0, -1.0)))
        norm = float(np.linalg.norm(axis))
        if not math.isfinite(norm) or norm < 1e-6:
            raise r.error("axis", "must be a non-zero direction")
        axes.append(axis / norm)
        spins.append(1.0 if r.string("spin", choices=["ccw", "cw"]) == "ccw" else -1.0)
        r.finish()
    gear = top.table("landing_gear", optional=True)
    feet = np.zeros((0, 3))
    if gear.has("feet_m"):
        raw = gear._get("feet_m", None)
        if not isinstance(raw, list) or len(raw) < 3 or not all(
                isinstance(f, list) and len(f) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in f)
                for f in raw):
            raise gear.error("feet_m", "expected an array of at least three [x, y, z] points (FRD, m)")
        feet = np.array(raw, float)
        if np.any(feet[:, 2] <= 0.0):
            raise gear.error("feet_m", "a foot must be below the centre of mass (FRD z > 0)")
    gear.finish()
    top.finish()
    airframe = Airframe(name, source, description, mass, inertia, np.array(positions), np.array(axes),
                        np.array(spins), c_fwd, c_rev, k_fwd, k_rev, esc, path, feet)
    B_f, B_q = airframe.wrench_matrices()
    # thrust, roll, pitch and yaw must be independent (the yaw row from the drag torques)
    effect = np.vstack((B_f[2], B_f[3], B_f[4], B_q[5] * (k_fwd / c_fwd) + B_f[5]))
    if np.linalg.matrix_rank(effect) < 4:
        raise ConfigError(f"{source}: rotor: geometry and spins cannot produce thrust, roll, pitch and yaw independently")
    return airframe


def mismatches(airframe: Airframe, vehicle: Vehicle, position_tolerance_m: float = POSITION_TOLERANCE_M,
               axis_tolerance_rad: float = AXIS_TOLERANCE_RAD) -> list[str]:
    """Where the companion's vehicle file and the simulated airframe describe different
    aircraft, one phrase each (empty: the same aircraft): the rotor count, the ESC kind
    (reversible or one-way), and per output j (1-based) the rotor's horizontal position
    (the vehicle file's `arm_length_m` at `angles_deg[j]` clockwise from the nose, FRD, m),
    its spin (`yaw_signs[j]` +1 = ccw seen from above, the airframe's `spin`) and its thrust
    axis (the vehicle file's mixer assumes straight up, FRD [0, 0, -1]). Mass, inertia,
    coefficients and maps may differ: that is model error, which the simulation is for."""
    if airframe.n_rotors != vehicle.n_rotors:
        return [f"{vehicle.n_rotors} rotors in the vehicle file, {airframe.n_rotors} on the airframe"]
    out = []
    if airframe.esc.reversible != vehicle.esc.reversible:
        kind = {True: "reversible", False: "one-way"}
        out.append(f"ESCs {kind[vehicle.esc.reversible]} in the vehicle file (esc.reversible = "
                   f"{str(vehicle.esc.reversible).lower()}), {kind[airframe.esc.reversible]} on the airframe")
    believed = vehicle.arm_length_m * np.column_stack((np.cos(vehicle.angles_rad), np.sin(vehicle.angles_rad)))
    spin = {1.0: "ccw", -1.0: "cw"}
    for j in range(vehicle.n_rotors):
        apart = float(np.linalg.norm(believed[j] - airframe.positions[j, :2]))
        if apart > position_tolerance_m:
            out.append(f"rotor {j + 1} at ({believed[j][0]:.3f}, {believed[j][1]:.3f}) m in the vehicle file, "
                       f"({airframe.positions[j, 0]:.3f}, {airframe.positions[j, 1]:.3f}) m on the airframe "
                       f"({apart:.3f} m apart)")
        if vehicle.yaw_signs[j] != airframe.spins[j]:
            out.append(f"rotor {j + 1} spins {spin[float(vehicle.yaw_signs[j])]} in the vehicle file, "
                       f"{spin[float(airframe.spins[j])]} on the airframe")
        tilt = math.acos(min(1.0, max(-1.0, -float(airframe.axes[j, 2]))))
        if tilt > axis_tolerance_rad:
            out.append(f"rotor {j + 1} is tilted {math.degrees(tilt):.1f} deg on the airframe, straight up in the vehicle file")
    return out


def require_same_aircraft(airframe: Airframe, vehicle: Vehicle, mismatch_ok: bool = False) -> None:
    """ConfigError naming both files and every `mismatches` unless `mismatch_ok` (a
    deliberate study: a wrongly numbered vehicle file flown on the aircraft as built)."""
    found = mismatches(airframe, vehicle)
    if found and not mismatch_ok:
        raise ConfigError(
            f"vehicle {vehicle.name} does not describe airframe {airframe.name}: {'; '.join(found)}. Fix the vehicle "
            f"file's `airframe` (or --airframe) to name the aircraft it describes, or fly the mismatch on purpose "
            f"with --airframe-mismatch-ok")
