"""Which reconfiguration a failure calls for, from the remaining rotors' attainable wrench
(docs/equations.md §6 and §7; docs/fault-tolerance.md, "Choosing the reconfiguration").

Pure: geometry and limits in, a decision out. Nothing here is a table of airframes; the
same computation runs for a quad, a hex, an octo or a custom layout.

With rotor i lost, the rotors left produce `[u_f; tau] = M F(i) f` with each force in
`[f_min_j, f_max_j]` (N). Reversal is not counted on: a real ESC needs about 450 ms to
reverse (docs/equations.md §2.3), so a rotor's lower bound here is its forward idle force, never a
reverse force. At hover the vehicle needs `u_f = m g` and zero roll and pitch torque;
the yaw torques it can then make form an interval

    [tau_z_min, tau_z_max] = min / max  M[3] f   s.t.  M[0] f = m g,  M[1:3] f = 0,
                                                       f_min <= f <= f_max,  f_i = 0

(two linear programmes). Yaw is **kept** when both ends reach the required yaw authority
`YAW_AUTHORITY_RAD_S2 * J_z` (N m): the rotors can push the heading back either way. It
is **given up** otherwise. Then the best one can do is hover with as little yaw torque
as possible, so that the vehicle spins slowly (or not at all). Among the sets of
additionally stopped rotors (none, or one more), the choice is the one whose remaining
rotors still span thrust, roll and pitch (rank 3) and whose level-hover allocation leaves
the smallest yaw acceleration `|tau_z| / J_z` (between equals, the lowest peak rotor
force: the most thrust margin). For the hexrotor that stops the rotor opposite
the failed one: `tau_z = (b / r)(tau_x - sqrt3 tau_y)`, zero at level hover (docs/equations.md §7). For
a quadrotor no choice gives zero: with rotor i out, level hover needs the diagonal partner at 0 and
the other two at `m g / 2`, so `|tau_z| = b m g`; the vehicle must spin (the
reduced-attitude mode, `companion.control.reduced_attitude`).

Units: forces N, torques N m, accelerations rad/s^2, rotors 1-based.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from companion.config.vehicle import GRAVITY, Vehicle

YAW_AUTHORITY_RAD_S2 = 3.0  # yaw acceleration both ways at hover needed to keep yaw (rad/s^2)
RELAXED_HOVER_MIN_RAD_S2 = 1.0  # a level hover leaving more yaw acceleration than this must spin (relaxed hover)
CONE_ANGLE_RAD = 0.15  # design angle between the spin axis and the thrust axis in relaxed hover
HOVER_TOL = 1e-7


@dataclass(frozen=True)
class YawRange:
    """Yaw torques (N m) the given rotors can make at level hover; `feasible` False when
    they cannot hover level at all (then both ends are nan)."""

    feasible: bool
    tau_min: float
    tau_max: float


@dataclass(frozen=True)
class Reconfiguration:
    failed_rotor: int  # 1-based
    keep_yaw: bool
    stopped: tuple[int, ...]  # 1-based rotors held at 0 N (the failed one included)
    yaw_range: YawRange  # of every rotor but the failed one
    hover_yaw_accel_rad_s2: float  # |tau_z| / J_z of the chosen level-hover allocation (0 when yaw is kept)
    reason: str
    tied_yaw: tuple[float, float, float] = (0.0, 0.0, 0.0)  # yaw given up: tau_z = c . [u_f, tau_x, tau_y]
    spin_rate_rad_s: float = 0.0  # relaxed hover: the spin rate flown (signed, body z); 0: no spin sought
    level_thrust_max_n: float = 0.0  # relaxed hover: the most thrust the rotors left make without roll or pitch torque

    def describe(self) -> str:
        return self.reason


def yaw_range(M: np.ndarray, f_min: np.ndarray, f_max: np.ndarray, thrust_n: float) -> YawRange:
    """The interval of yaw torque at level hover (`u_f = thrust_n`, `tau_x = tau_y = 0`)
    for rotors bounded by `f_min <= f <= f_max` (a stopped rotor has both bounds 0)."""
    A_eq = M[:3]
    b_eq = np.array([thrust_n, 0.0, 0.0])
    bounds = list(zip(f_min.tolist(), f_max.tolist()))
    ends = []
    for sign in (1.0, -1.0):
        res = linprog(sign * M[3], A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
        if res.status != 0:
            return YawRange(False, float("nan"), float("nan"))
        ends.append(float(M[3] @ res.x))
    return YawRange(True, ends[0], ends[1])


def level_hover(M: np.ndarray, f_max: np.ndarray, thrust_n: float) -> np.ndarray | None:
    """The rotor forces (N) of the level hover the yaw-free allocation flies with the rotors
    whose `f_max > 0`: the minimum-norm forces for `[u_f, tau_x, tau_y] = [thrust_n, 0, 0]`
    (the WLS allocation with yaw weight 0, docs/equations.md §6). None when those rotors do not span
    thrust, roll and pitch (rank 3) or the forces leave `[0, f_max]`."""
    active = f_max > 0.0
    A = M[:3, active]
    if np.linalg.matrix_rank(A) < 3:
        return None
    f = np.zeros(M.shape[1])
    f[active] = np.linalg.pinv(A) @ np.array([thrust_n, 0.0, 0.0])
    if (f < -HOVER_TOL).any() or (f > f_max + HOVER_TOL).any():
        return None
    return f


def level_thrust_max(M: np.ndarray, f_max: np.ndarray) -> float:
    """The largest collective thrust (N) the rotors bounded by `0 <= f <= f_max` make with
    zero roll and pitch torque (a linear programme: max M[0] f s.t. M[1:3] f = 0)."""
    res = linprog(-M[0], A_eq=M[1:3], b_eq=np.zeros(2), bounds=list(zip([0.0] * len(f_max), f_max.tolist())),
                  method="highs")
    return float(M[0] @ res.x) if res.status == 0 else 0.0


def relaxed_hover_spin(c: np.ndarray, thrust_n: float, inertia_xy: float, inertia_z: float,
                       cone_rad: float = CONE_ANGLE_RAD) -> float:
    """The spin rate (rad/s, signed) of a relaxed hover without yaw torque (Mueller and
    D'Andrea's relaxed hover, with no aerodynamic yaw drag; docs/fault-tolerance.md, RH): the tied yaw torque
    `c0 u + c_xy . tau_xy` is zero for a static body torque `|tau_s| = |c0| u / |c_xy|`,
    which the gyroscopic torque balances, `Omega x J Omega = tau_s`, with the body rates
    tilted from the body z axis by `cone_rad`: `|tau_s| = |J_z - J_xy| r^2 tan(cone)`. The
    spin has the sign the level-hover yaw torque `c0 u` gives it."""
    cxy = float(np.hypot(c[1], c[2]))
    dj = abs(inertia_z - inertia_xy)
    if cxy < 1e-12 or dj < 1e-9:
        return 0.0
    tau_s = abs(c[0]) * thrust_n / cxy
    return float(np.sign(c[0]) * np.sqrt(tau_s / (dj * np.tan(cone_rad))))


def choose(M: np.ndarray, inertia_z: float, mass_kg: float, f_min: np.ndarray, f_max: np.ndarray,
           failed_rotor: int, yaw_authority_rad_s2: float = YAW_AUTHORITY_RAD_S2,
           inertia_xy: float | None = None) -> Reconfiguration:
    """The reconfiguration for losing `failed_rotor` (1-based) of mixer `M` (4 x n), rotors
    bounded by `f_min`, `f_max` (forward only, N), body yaw inertia `inertia_z` (kg m^2)."""
    n = M.shape[1]
    inertia_xy = inertia_z / 2.0 if inertia_xy is None else inertia_xy
    i = failed_rotor - 1
    lo, hi = np.array(f_min, float), np.array(f_max, float)
    lo[i] = hi[i] = 0.0
    thrust = mass_kg * GRAVITY
    full = yaw_range(M, lo, hi, thrust)
    need = yaw_authority_rad_s2 * inertia_z
    if full.feasible and full.tau_min <= -need and full.tau_max >= need:
        return Reconfiguration(failed_rotor, True, (failed_rotor,), full, 0.0,
                               f"rotor {failed_rotor} lost: yaw kept (yaw torque at hover "
                               f"{full.tau_min:+.3f} .. {full.tau_max:+.3f} N m, "
                               f"+-{need:.3f} N m needed)")
    best: tuple[float, float, tuple[int, ...]] | None = None
    for extra in itertools.chain([()], ((j,) for j in range(n) if j != i)):
        h2 = hi.copy()
        for j in extra:
            h2[j] = 0.0
        f = level_hover(M, h2, thrust)
        if f is None:
            continue
        accel = abs(float(M[3] @ f)) / inertia_z
        peak = float(f.max())  # between equal yaw accelerations: the most thrust margin
        if best is None or accel < best[0] - 1e-6 or (accel < best[0] + 1e-6 and peak < best[1] - 1e-6):
            best = (accel, peak, tuple(sorted((failed_rotor,) + tuple(j + 1 for j in extra))))
    if best is None:
        return Reconfiguration(failed_rotor, False, (failed_rotor,), full, float("inf"),
                               f"rotor {failed_rotor} lost: the rest cannot hover level; yaw given up")
    accel, _, stopped = best
    active = np.ones(n, bool)
    active[[j - 1 for j in stopped]] = False
    c = M[3, active] @ np.linalg.pinv(M[:3, active])  # the yaw torque the yaw-free allocation makes
    spin = thrust_max = 0.0
    if accel > RELAXED_HOVER_MIN_RAD_S2:
        spin = relaxed_hover_spin(c, thrust, inertia_xy, inertia_z)
        h2 = hi.copy()
        h2[[j - 1 for j in stopped]] = 0.0
        thrust_max = level_thrust_max(M, h2)
    why = ("cannot hover" if not full.feasible else
           f"yaw torque at hover only {full.tau_min:+.3f} .. {full.tau_max:+.3f} N m, +-{need:.3f} N m needed")
    return Reconfiguration(failed_rotor, False, stopped, full, accel,
                           f"rotor {failed_rotor} lost: yaw given up ({why}); rotors "
                           f"{', '.join(map(str, stopped))} stopped, level hover leaves "
                           f"{accel:.2f} rad/s^2 of yaw acceleration"
                           + (f"; relaxed hover spinning at {spin:+.1f} rad/s" if spin else ""),
                           tuple(float(x) for x in c), spin, thrust_max)


def for_vehicle(vehicle: Vehicle, failed_rotor: int, yaw_authority_rad_s2: float = YAW_AUTHORITY_RAD_S2) -> Reconfiguration:
    """`choose` for a vehicle file: its mixer, yaw inertia, mass and forward force limits
    (idle `min_force_n` to `max_force_n`; reversal not counted on)."""
    n = vehicle.n_rotors
    return choose(vehicle.mixer, float(vehicle.inertia[2]), vehicle.mass_kg,
                  np.full(n, vehicle.min_force_n), np.full(n, vehicle.max_force_n), failed_rotor,
                  yaw_authority_rad_s2, float(np.mean(vehicle.inertia[:2])))
