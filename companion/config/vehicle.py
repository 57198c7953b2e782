"""Vehicle files: an airframe and its tuning, loaded from TOML and validated.

The file format is documented by the shipped files (`companion/vehicles/*.toml`, with
comments) and in `docs/files.md`. Every number the observer and the controller use
comes from here; nothing airframe-specific is a literal in code. (The simulated plant
never reads it: it has its own airframe description, `sitl/airframes/`, which the file's
`airframe` names.)

`load_vehicle("hex550")` finds a shipped file by name; any other argument is a path.
Errors name the file, the field and the reason (`ConfigError`).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.models import esc_map, mixer
from companion.config.validated_toml import ConfigError, Table, hint_missing_keys, load_toml_extending, with_base
from companion.config.px4_settings import Px4Settings, parse_px4_table
from companion.config.landing import LandingParams, parse_vehicle_landing

VEHICLE_DIR = Path(__file__).resolve().parents[1] / "vehicles"
GRAVITY = 9.81  # m/s^2, docs/equations.md §1


@dataclass(frozen=True)
class EscParams:
    reversible: bool
    time_constant_s: float  # tau_m
    reversal_time_s: float  # full reversal from hover speed (brake, dwell, rise), docs/equations.md §2.3
    pwm_min_us: float
    pwm_max_us: float
    map_fwd: np.ndarray  # (a, b, c): PWM = a w^2 + b w + c for w >= 0
    map_rev: np.ndarray  # same for w < 0 (unused, zeros, when not reversible)
    min_speed_rad_s: float  # slowest forward speed the allocator may command (idle)

    def pwm(self, w: np.ndarray) -> np.ndarray:
        return esc_map.pwm_from_speed(np.asarray(w, float), self.map_fwd, self.map_rev, self.reversible,
                                      self.pwm_min_us, self.pwm_max_us)

    def speed(self, pwm: np.ndarray) -> np.ndarray:
        return esc_map.speed_from_pwm(np.asarray(pwm, float), self.map_fwd, self.map_rev, self.reversible,
                                      self.pwm_min_us, self.pwm_max_us)

    @property
    def max_speed(self) -> float:
        """Forward speed at the upper PWM limit (rad/s)."""
        return float(self.speed(np.array([self.pwm_max_us]))[0])

    @property
    def max_reverse_speed(self) -> float:
        """Reverse speed (negative) at the lower PWM limit; 0 when not reversible."""
        return float(self.speed(np.array([self.pwm_min_us]))[0]) if self.reversible else 0.0


@dataclass(frozen=True)
class ChainParams:
    eps: float
    alpha: tuple[float, ...]  # chain gains; len(alpha) is the chain order (3: constant disturbance model)


@dataclass(frozen=True)
class ObserverParams:
    translation: ChainParams  # position block (chi1)
    rotation: ChainParams  # attitude-error block (chi2)
    reference_alpha: tuple[float, ...]  # order-4 reference-system block (docs/equations.md §5.2, chi3)
    position_bound_m: float  # delta_rho of the tanh bound (docs/equations.md §5.3)
    sat_velocity: float  # m/s
    sat_translational_disturbance: float  # m/s^2
    sat_attitude_error: float  # rad
    sat_attitude_rate: float  # rad/s
    sat_rotational_disturbance: float  # rad/s^2
    desired_attitude: ChainParams | None = None  # geometric mode: the Rd observer (2.59); default the observer's eps, alpha
    sat_desired_angular_accel: float = 200.0  # rad/s^2, geometric mode: bound on Omega_bd'^


@dataclass(frozen=True)
class ControlParams:
    rate_hz: float
    beta: tuple[float, float]  # rotation gains (docs/equations.md §4), roll and pitch
    beta_yaw: tuple[float, float]  # rotation gains for yaw (default: beta)
    gamma: tuple[float, float]  # translation gains (docs/equations.md §4)
    max_tilt_rad: float  # reference roll/pitch limit
    thrust_trim_s: float  # time constant of the collective-thrust trim; 0 = off
    model_disturbance_limit: float  # rad/s^2: a rotational disturbance estimate this large, held, means a wrong model
    model_disturbance_window_s: float  # ... averaged over this long
    attitude_law: str = "euler"  # "reduced": thrust direction on S^2 plus a heading loop (docs/fault-tolerance.md)
    attitude: str = "euler"  # "geometric": the attitude flown on SO(3) (docs/geometric-flight.md)
    geometric_gains: tuple[float, float] = (40.0, 20.0)  # kR, kW of Lee's law, roll and pitch (default beta)
    geometric_gains_yaw: tuple[float, float] = (40.0, 20.0)  # ... about body z (default beta_yaw)
    geometric_error: str = "lee"  # "half-angle": attitude error of size 2 sin(theta/2) (companion.control.geometric_attitude)
    flip_recovery_tilt_rad: float = 0.0  # Euler mode: beyond this tilt switch to the geometric mode for good (0: never)
    disturbance_filter_s: float = 0.0  # time scale of the band-limited sigma_rho^ feed-forward (0: the observer's own)
    rotation_disturbance_filter_s: float = 0.0  # ... of varsigma_xi^ in the Euler attitude law (0: the observer's own)
    disturbance_filter_noise_m: tuple[float, float] = (0.0, 0.0)  # both blend in from [0] to [1] of estimated mocap noise
    actuator_lead: float = 1.0  # rotor forces commanded k times past the modelled ones: the ESC lag tau_m seen as tau_m / k (1: off)


@dataclass(frozen=True)
class Vehicle:
    name: str
    source: str
    description: str
    mass_kg: float
    inertia: np.ndarray  # (3,) principal moments, FRD (kg m^2)
    layout: str
    angles_rad: np.ndarray  # (n,) clockwise from the nose
    yaw_signs: np.ndarray  # (n,) +-1
    arm_length_m: float
    drag_ratio_m: float  # b
    thrust_coeff_fwd: float  # c+ (N s^2)
    thrust_coeff_rev: float  # c- (N s^2), 0 when not reversible
    esc: EscParams
    control: ControlParams
    observer: ObserverParams
    attitude_std_rad: float  # expected noise of the flight controller's attitude estimate
    airframe: str  # the physical airframe this file describes (its simulated twin: sitl/airframes)
    mixer: np.ndarray = field(repr=False)  # (4, n), docs/equations.md §2.1
    path: Path | None = None  # the file it was loaded from (logged with every flight)
    px4_release: str = "1.16"  # [px4] release: the PX4 release whose uXRCE-DDS messages it speaks
    px4: Px4Settings = field(default_factory=Px4Settings)  # the PX4 set-up ([px4], companion.config.px4_settings)
    landing: LandingParams = field(default_factory=LandingParams)  # [landing]: on a moving target (companion.config.landing)

    @property
    def n_rotors(self) -> int:
        return int(self.angles_rad.shape[0])

    @property
    def hover_force_n(self) -> float:
        return self.mass_kg * GRAVITY / self.n_rotors

    @property
    def hover_speed_rad_s(self) -> float:
        return math.sqrt(self.hover_force_n / self.thrust_coeff_fwd)

    @property
    def max_force_n(self) -> float:
        return self.thrust_coeff_fwd * self.esc.max_speed ** 2

    @property
    def max_reverse_force_n(self) -> float:
        """Most negative force a reversed rotor gives (N, <= 0)."""
        return -self.thrust_coeff_rev * self.esc.max_reverse_speed ** 2

    @property
    def min_force_n(self) -> float:
        """Smallest forward force the nominal allocation may command (idle)."""
        return self.thrust_coeff_fwd * self.esc.min_speed_rad_s ** 2

    def with_changes(self, **changes) -> "Vehicle":
        """A copy with some fields replaced (mismatch studies, calibration)."""
        from dataclasses import replace

        return replace(self, **changes)


# PX4 releases the DDS link speaks (companion.links.dds.px4_msgs defines their messages)
PX4_RELEASES = ("1.16", "1.17", "1.18")
DEFAULT_PX4_RELEASE = "1.16"


def load_vehicle(name_or_path: str | Path) -> Vehicle:
    """Load and validate a vehicle by shipped name or by path.

    A file may start from another with `extends = "NAME"` (or a path relative to it) and
    give only what differs: its tables are merged key by key over the base's (a tuning of
    an airframe without copying the airframe).
    """
    path, data = load_toml_extending(str(name_or_path), VEHICLE_DIR, "vehicle")
    return parse_vehicle(data, source=path.name).with_changes(path=path.resolve())


def load_vehicle_text(text: str, path: str | Path) -> Vehicle:
    """Load vehicle-file text as `load_vehicle` would if it were the file at `path` (an
    `extends` base resolves relative to it). For checking a file before it is written."""
    path = Path(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path.name}: not valid TOML: {exc}") from None
    return parse_vehicle(with_base(data, path, VEHICLE_DIR, "vehicle"), source=path.name)


def shipped_vehicles() -> list[str]:
    return sorted(p.stem for p in VEHICLE_DIR.glob("*.toml"))


@hint_missing_keys
def parse_vehicle(data: dict, source: str = "<vehicle>") -> Vehicle:
    """A validated `Vehicle` from a vehicle file's merged tables (docs/files.md, "Vehicle
    file"): one reader per table, in the file's order, then the checks across tables."""
    top = Table(data, source)
    name = top.string("name")
    description = top.string("description", "")
    airframe = top.string("airframe", name)
    mass, inertia = _parse_body(top.table("body"))
    rotors = _parse_rotors(top.table("rotors"))
    esc = _parse_esc(top.table("esc"), rotors)
    control = _parse_control(top.table("control"))
    observer = _parse_observer(top.table("observer"))
    px4_table = top.table("px4", optional=True)
    px4_release = px4_table.string("release", DEFAULT_PX4_RELEASE, choices=list(PX4_RELEASES))
    px4 = parse_px4_table(px4_table, reversible=esc.reversible, esc_min_us=esc.pwm_min_us, esc_max_us=esc.pwm_max_us)
    attitude_std = _parse_sensors(top.table("sensors", optional=True))
    landing = parse_vehicle_landing(top.table("landing", optional=True))
    top.finish()

    angles, yaw_signs, M = _rotor_geometry(rotors)
    vehicle = Vehicle(
        name=name,
        source=source,
        description=description,
        mass_kg=mass,
        inertia=inertia,
        layout=rotors.layout,
        angles_rad=angles,
        yaw_signs=yaw_signs,
        arm_length_m=rotors.arm_length_m,
        drag_ratio_m=rotors.drag_ratio_m,
        thrust_coeff_fwd=rotors.thrust_coeff_fwd,
        thrust_coeff_rev=rotors.thrust_coeff_rev if esc.reversible else 0.0,
        esc=esc,
        control=control,
        observer=observer,
        attitude_std_rad=attitude_std,
        airframe=airframe,
        mixer=M,
        px4_release=px4_release,
        px4=px4,
        landing=landing,
    )
    if vehicle.hover_force_n >= vehicle.max_force_n:
        raise ConfigError(
            f"{source}: cannot hover: {vehicle.hover_force_n:.2f} N a rotor needed, "
            f"{vehicle.max_force_n:.2f} N at esc.pwm_max_us (check body.mass_kg, rotors.thrust_coeff_fwd, esc.map_fwd)"
        )
    return vehicle


def _parse_body(body: Table) -> tuple[float, np.ndarray]:
    """`[body]`: mass (kg) and the principal moments of inertia (kg m^2, FRD)."""
    mass = body.number("mass_kg", positive=True)
    inertia = np.array(body.vector("inertia_kg_m2", 3, positive=True))
    body.finish()
    jx, jy, jz = inertia
    if jx + jy < jz or jy + jz < jx or jx + jz < jy:
        raise body.error("inertia_kg_m2", "violates the triangle inequality of a rigid body's principal moments")
    return mass, inertia


@dataclass(frozen=True)
class _Rotors:
    """`[rotors]` as read, with its table: the ESC table and the rank check name its keys."""

    table: Table
    layout: str
    angles_deg: tuple[float, ...]  # clockwise from the nose
    yaw_signs: tuple[float, ...]
    arm_length_m: float
    drag_ratio_m: float
    thrust_coeff_fwd: float  # N s^2
    thrust_coeff_rev: float  # N s^2 (0 when not given)
    thrust_coeff_rev_given: bool


def _parse_rotors(rotors: Table) -> _Rotors:
    layout = rotors.string("layout", choices=[*mixer.LAYOUTS, "custom"])
    if layout == "custom":
        angles_deg = rotors.vector("angles_deg", min_length=4)
        signs = rotors.vector("yaw_signs", len(angles_deg))
        if any(s not in (-1.0, 1.0) for s in signs):
            raise rotors.error("yaw_signs", "each yaw sign must be +1 or -1")
    else:
        angles_deg, signs = mixer.LAYOUTS[layout]
        for key in ("angles_deg", "yaw_signs"):
            if rotors.has(key):
                raise rotors.error(key, f"only for layout = 'custom' (layout '{layout}' fixes it)")
    arm = rotors.number("arm_length_m", positive=True)
    drag = rotors.number("drag_ratio_m", positive=True)
    c_fwd = rotors.number("thrust_coeff_fwd", positive=True)
    c_rev_given = rotors.has("thrust_coeff_rev")
    c_rev = rotors.number("thrust_coeff_rev", 0.0, positive=c_rev_given)
    rotors.finish()
    return _Rotors(table=rotors, layout=layout, angles_deg=angles_deg, yaw_signs=signs, arm_length_m=arm,
                   drag_ratio_m=drag, thrust_coeff_fwd=c_fwd, thrust_coeff_rev=c_rev, thrust_coeff_rev_given=c_rev_given)


def _rotor_geometry(rotors: _Rotors) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(angles (rad), yaw signs, mixer (4, n), docs/equations.md §2.1); the mixer must have rank 4."""
    angles = np.radians(np.array(rotors.angles_deg, float))
    yaw_signs = np.array(rotors.yaw_signs, float)
    M = mixer.mixer_matrix(angles, rotors.arm_length_m, yaw_signs, rotors.drag_ratio_m)
    if np.linalg.matrix_rank(M) < 4:
        raise rotors.table.error("layout", "rotor geometry cannot produce thrust, roll, pitch and yaw independently "
                                           "(rank < 4)")
    return angles, yaw_signs, M


def _parse_esc(esc_t: Table, rotors: _Rotors) -> EscParams:
    """`[esc]`; a reversible ESC also needs `rotors.thrust_coeff_rev`."""
    reversible = esc_t.boolean("reversible")
    tau_m = esc_t.number("time_constant_s", positive=True)
    pwm_min = esc_t.number("pwm_min_us", lo=500.0, hi=2500.0)
    pwm_max = esc_t.number("pwm_max_us", lo=500.0, hi=2500.0)
    if pwm_max <= pwm_min:
        raise esc_t.error("pwm_max_us", f"must exceed pwm_min_us ({pwm_min:g}), got {pwm_max:g}")
    map_fwd = np.array(esc_t.vector("map_fwd", 3))
    if reversible:
        map_rev = np.array(esc_t.vector("map_rev", 3))
        reversal = esc_t.number("reversal_time_s", positive=True)
        if not rotors.thrust_coeff_rev_given:
            raise rotors.table.error("thrust_coeff_rev", "missing (required when esc.reversible = true)")
    else:
        if esc_t.has("map_rev"):
            raise esc_t.error("map_rev", "only for a reversible ESC (esc.reversible = true)")
        map_rev = np.zeros(3)
        reversal = esc_t.number("reversal_time_s", 0.0, nonnegative=True)
    min_speed = esc_t.number("min_speed_rad_s", 0.0, nonnegative=True)
    esc_t.finish()
    _check_esc_maps(esc_t, map_fwd, map_rev, reversible, pwm_min, pwm_max)
    return EscParams(reversible=reversible, time_constant_s=tau_m, reversal_time_s=reversal, pwm_min_us=pwm_min,
                     pwm_max_us=pwm_max, map_fwd=map_fwd, map_rev=map_rev, min_speed_rad_s=min_speed)


def _parse_control(ctl: Table) -> ControlParams:
    """`[control]`: rate, gains and the attitude mode, with the checks between them."""
    rate = ctl.number("rate_hz", positive=True)
    beta = ctl.vector("beta", 2, positive=True)
    beta_yaw = ctl.vector("beta_yaw", 2, beta, positive=True)
    gamma = ctl.vector("gamma", 2, positive=True)
    max_tilt = math.radians(ctl.number("max_tilt_deg", 45.0, lo=5.0, hi=80.0))
    thrust_trim = ctl.number("thrust_trim_s", 0.0, nonnegative=True)
    model_limit = ctl.number("model_disturbance_limit_rad_s2", 40.0, positive=True)
    model_window = ctl.number("model_disturbance_window_s", 1.0, positive=True)
    attitude_law = ctl.string("attitude_law", "euler", choices=["euler", "reduced"])
    attitude = ctl.string("attitude", "euler", choices=["euler", "geometric"])
    geo_gains = ctl.vector("geometric_gains", 2, beta, positive=True)
    geo_gains_yaw = ctl.vector("geometric_gains_yaw", 2, beta_yaw, positive=True)
    geo_error = ctl.string("geometric_error", "lee", choices=["lee", "half-angle"])
    flip_tilt = math.radians(ctl.number("flip_recovery_tilt_deg", 0.0, lo=0.0, hi=170.0))
    dist_filter = ctl.number("disturbance_filter_s", 0.0, lo=0.0, hi=2.0)
    rot_filter = ctl.number("rotation_disturbance_filter_s", 0.0, lo=0.0, hi=2.0)
    filter_noise = ctl.vector("disturbance_filter_noise_m", 2, (0.0, 0.0), nonnegative=True)
    actuator_lead = ctl.number("actuator_lead", 1.0, lo=1.0, hi=10.0)
    if filter_noise[1] < filter_noise[0]:
        raise ctl.error("disturbance_filter_noise_m", f"[from, to]: to must not be below from, got {list(filter_noise)}")
    if flip_tilt and attitude != "euler":
        raise ctl.error("flip_recovery_tilt_deg", "only for attitude = \"euler\" (the geometric mode flies every attitude)")
    if flip_tilt and flip_tilt <= max_tilt:
        raise ctl.error("flip_recovery_tilt_deg", f"must exceed max_tilt_deg ({math.degrees(max_tilt):g}): "
                                                  "the Euler mode's own references reach that tilt")
    if attitude == "geometric" and attitude_law != "euler":
        raise ctl.error("attitude", f"'geometric' flies every attitude on SO(3); attitude_law = '{attitude_law}' "
                                    "is an Euler-mode law (leave it 'euler')")
    ctl.finish()
    return ControlParams(
        rate_hz=rate, beta=beta, beta_yaw=beta_yaw, gamma=gamma, max_tilt_rad=max_tilt, thrust_trim_s=thrust_trim,
        model_disturbance_limit=model_limit, model_disturbance_window_s=model_window, attitude_law=attitude_law,
        attitude=attitude, geometric_gains=geo_gains, geometric_gains_yaw=geo_gains_yaw, geometric_error=geo_error,
        flip_recovery_tilt_rad=flip_tilt, disturbance_filter_s=dist_filter, rotation_disturbance_filter_s=rot_filter,
        disturbance_filter_noise_m=filter_noise, actuator_lead=actuator_lead,
    )


def _parse_observer(obs: Table) -> ObserverParams:
    """`[observer]`: the EHGO's eps and chain gains (Hurwitz), per block where given, and
    its `[observer.saturation]` (docs/equations.md §5.1-5.3)."""
    eps = obs.number("eps", positive=True)
    alpha = obs.vector("alpha", min_length=3, positive=True)
    _check_hurwitz(obs, "alpha", alpha)
    blocks = {}
    for block in ("translation", "rotation", "desired_attitude"):
        bt = obs.table(block, optional=True)
        b_alpha = bt.vector("alpha", None, alpha, min_length=3, positive=True)
        _check_hurwitz(bt, "alpha", b_alpha)
        blocks[block] = ChainParams(eps=bt.number("eps", eps, positive=True), alpha=b_alpha)
        bt.finish()
    ref_alpha = obs.vector("reference_alpha", 4, (4.0, 6.0, 4.0, 1.0), positive=True)
    _check_hurwitz(obs, "reference_alpha", ref_alpha)
    bound = obs.number("position_bound_m", positive=True)
    sat = obs.table("saturation")
    observer = ObserverParams(
        translation=blocks["translation"],
        rotation=blocks["rotation"],
        reference_alpha=ref_alpha,
        position_bound_m=bound,
        sat_velocity=sat.number("velocity_m_s", positive=True),
        sat_translational_disturbance=sat.number("translational_disturbance_m_s2", positive=True),
        sat_attitude_error=sat.number("attitude_error_rad", positive=True),
        sat_attitude_rate=sat.number("attitude_rate_rad_s", positive=True),
        sat_rotational_disturbance=sat.number("rotational_disturbance_rad_s2", positive=True),
        desired_attitude=blocks["desired_attitude"],
        sat_desired_angular_accel=sat.number("desired_angular_accel_rad_s2", 200.0, positive=True),
    )
    sat.finish()
    obs.finish()
    return observer


def _parse_sensors(sensors: Table) -> float:
    """`[sensors]`: the expected noise of the flight controller's attitude estimate (rad)."""
    attitude_std = math.radians(sensors.number("attitude_std_deg", 0.1, positive=True))
    sensors.finish()
    return attitude_std


def _check_hurwitz(table: Table, key: str, coeffs: tuple[float, ...]) -> None:
    roots = np.roots([1.0, *coeffs])
    if np.any(roots.real >= 0.0):
        raise table.error(
            key,
            f"s^{len(coeffs)} + ... with coefficients {list(coeffs)} is not Hurwitz "
            f"(roots {np.array2string(roots, precision=3)})",
        )


def _check_esc_maps(table: Table, fwd, rev, reversible, pwm_min, pwm_max) -> None:
    """Each direction's map must be monotonic from its start pulse to its PWM limit."""
    a, b, c = fwd
    if not pwm_min <= c < pwm_max:
        raise table.error("map_fwd", f"start pulse c = {c:g} us lies outside [pwm_min_us, pwm_max_us)")
    if not _monotonic_to(a, b, c, pwm_max):
        raise table.error("map_fwd", f"pulse width must increase with speed from {c:g} us up to pwm_max_us")
    if reversible:
        ar, br, cr = rev
        if not pwm_min < cr <= c:
            raise table.error("map_rev", f"reverse start pulse c = {cr:g} us must lie in (pwm_min_us, {c:g}]")
        # mirror the reverse branch (w -> -w) so the same test applies: PWM falls to pwm_min
        if not _monotonic_to(-ar, br, -cr, -pwm_min):
            raise table.error("map_rev", f"pulse width must fall with reverse speed from {cr:g} us down to pwm_min_us")


def _monotonic_to(a: float, b: float, c: float, target: float) -> bool:
    """Does `a w^2 + b w + c` rise monotonically over w >= 0 until it reaches `target`?"""
    if b <= 0.0:
        return False
    if a >= 0.0:
        return True
    return c - b * b / (4.0 * a) >= target  # the vertex lies at or above the target
