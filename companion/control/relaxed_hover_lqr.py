"""A discrete LQR about the relaxed hover of a multirotor that spins after a rotor loss
(docs/fault-tolerance.md, section 4.3, RH-1..RH-4).

Mueller and D'Andrea (IJRR 35(8), 2016, "Relaxed hover solutions for multicopters"; ICRA 2014
for the quadrocopter) control a vehicle that must spin by linearising its rotational dynamics
about a constant-rate equilibrium in body coordinates and closing an LQR on that linearisation.
This module is that idea for this project's model: the rotors left behind their first-order
ESCs (the lag is a state), no aerodynamic yaw drag (so the spin is held by the rotors' yaw
torque, not by drag). The equation numbers RH-1..RH-4 are ours.

State (body FRD, SI): `n = R^T e3` the NED down direction seen in the body (R body -> NED), the
body rates Omega (rad/s), the running rotors' speeds w (rad/s), the vertical speed v_d (m/s,
down) and its integral zeta (m). With the rotor forces `f = c w^2` and the mixer M (docs/equations.md §2.1:
thrust up and body torque per newton, drag torque included), `[u; tau] = M f`:

    (RH-1)  n' = -Omega x n,   J Omega' = tau(w) - Omega x J Omega,
            w' = (w_cmd - w) / tau_m,   v_d' = g - u(w) n_z / m,   zeta' = v_d

The relaxed hover is an equilibrium with Omega parallel to n (the spin axis vertical):

    (RH-2)  Omega_bar = r n_bar,   tau(w_bar) = Omega_bar x J Omega_bar,   u(w_bar) n_bar,z = m g,
            w_bar,a = w_bar,b  (the two running rotors nearest the stopped one equally fast:
            the one free parameter, fixed by symmetry)

solved for the spin r chosen (`design`). Linearised about it, with the perturbation of n in
the plane normal to n_bar (`n = (n_bar + E dn) / |.|`, E two tangent vectors), the state
`x = [dn (2), dOmega (3), dw (running rotors), v_d, zeta]` and the input `dw_cmd`, and
discretised with the controller's zero-order hold over T (exact, the matrix exponential):

    (RH-3)  x_{k+1} = A x_k + B u_k,   u_k = -K x_k,   K from the discrete Riccati equation
            with Q = diag(Q_N, Q_N, rates, Q_W..., Q_V, Q_Z), R = R_U I

The command is the equilibrium's plus the feedback, clipped to the rotors' range:

    (RH-4)  w_cmd = clip(w_bar - K x, 0, w_max)

A thrust direction other than down is flown by using `n = R^T d` with d the wanted thrust axis
(NED, unit, `-thrust` direction): the LQR then brings the spin axis to d. The equilibrium exists
only above a spin where the cone gets too wide, so the vehicle, which starts at rest, flies a
schedule of designs (`schedule`, `scheduled_design`).

Pure: arrays in, arrays out; `design` is numpy/scipy (once, at set-up), the per-tick functions
are kernels.

Parameters (fields of the controller's params record, built by `relaxed_hover_params`; per
model k of the family and design g of the schedule, zeros for a mode that need not spin):
  rh_on (K,) 0/1, rh_spin (K, G) |r| rad/s of each design, rh_margin (K,) rad/s
  (`scheduled_design`), rh_gain (K, G, n, 7 + n), rh_n_bar (K, G, 3), rh_basis (K, G, 3, 2),
  rh_omega_bar (K, G, 3) rad/s, rh_w_bar (K, G, n) rad/s, rh_running (K, n) 0/1,
  rh_w_max rad/s (the ESC's largest speed)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, solve_discrete_are
from scipy.optimize import least_squares

from companion._kernels.jit import kernel
from companion.config.vehicle import GRAVITY, Vehicle

# LQR weights (RH-3): the down direction in the body most (it is the tilt); the rates normal
# to the spin, the vertical speed and its integral gently, the rotor speeds barely. The spin:
# while it builds (every design of the schedule but the last) spinning up is what turns the
# tumble's axis under the two neighbours' differential. Perfect state, from a hover with 6 deg
# of tilt in the worst of 8 directions, 40 ms detection (the rigid body and LQR of
# benchmarks/quad_rotor_loss_optimum.py, a one-off script over the initial tilt):
# peak tilt 77 deg with 0.5, 67 with 2, 61 with 5, but with 5 the spin axis leaned, the
# vehicle drifted 4-5 m and sank 0.7 m (2: 1.5 m, 0.2 m); 10 and more saturate the rotors.
# At r* the spin is weighted Q_SPIN
Q_N = 400.0
Q_OMEGA_XY = 1.0
Q_SPIN = 0.5
Q_SPIN_CAPTURE = 2.0
Q_W = 1e-6
Q_V = 4.0
Q_Z = 4.0
R_U = 2e-5


@dataclass(frozen=True)
class RelaxedHover:
    """An equilibrium (RH-2) and its LQR gain (RH-3), sized for every rotor (the stopped
    rotors' rows and columns are zero, so one kernel serves every failure mode)."""

    spin: float  # r, rad/s (signed, body z)
    n_bar: np.ndarray  # (3,) NED down in body at equilibrium
    omega_bar: np.ndarray  # (3,) rad/s
    w_bar: np.ndarray  # (n,) rotor speeds, 0 for the stopped rotors
    running: np.ndarray  # (n,) 1 for a running rotor, 0 for a stopped one
    basis: np.ndarray  # (3, 2) E, tangent to n_bar
    gain: np.ndarray  # (n, 7 + n) K on [dn (2), dOmega (3), dw (n), dv_down, zeta]
    w_max: float


def _rhs(x, u, eq, M, c, J, m, g, tau_m):
    """RH-1 in the perturbation coordinates (x, u are perturbations of the running rotors)."""
    alive = eq["alive"]
    na = len(alive)
    n = eq["n_bar"] + eq["E"] @ x[:2]
    n = n / np.linalg.norm(n)
    om = eq["omega_bar"] + x[2:5]
    w = eq["w_bar"].copy()
    w[alive] += x[5:5 + na]
    wc = eq["w_bar"][alive] + u
    wr = M @ (c * w * w)
    n_dot = -np.cross(om, n)
    om_dot = (wr[1:] - np.cross(om, J * om)) / J
    w_dot = (wc - w[alive]) / tau_m
    v_dot = g - wr[0] * n[2] / m
    # n' in the tangent plane: dn' = E^T n' (E orthonormal, normal to n_bar); zeta' = v_d
    return np.concatenate((eq["E"].T @ n_dot, om_dot, w_dot, [v_dot, x[5 + na]]))


def equilibrium(M, running, c, J, m, g, spin, pair):
    """RH-2 for the spin `spin` (rad/s): the rotor speeds (rad/s; 0 where `running` is 0) and
    n_bar. `M` (4, n) thrust up and body torque per newton of each rotor's force."""
    alive = np.flatnonzero(running > 0)
    n_rot = M.shape[1]

    def residual(z):
        w = np.zeros(n_rot)
        w[alive] = z[:len(alive)]
        nx, ny = z[len(alive):]
        n = np.array([nx, ny, math.sqrt(max(1.0 - nx * nx - ny * ny, 1e-9))])
        om = spin * n
        wr = M @ (c * w * w)
        res = list(wr[1:] - np.cross(om, J * om)) + [(wr[0] * n[2] - m * g) / (m * g)]
        res.append((w[pair[0]] - w[pair[1]]) / 100.0)
        return np.array(res)

    w0 = math.sqrt(m * g / len(alive) / c)
    sol = least_squares(residual, np.concatenate((np.full(len(alive), w0), [0.0, 0.0])),
                        bounds=(np.concatenate((np.zeros(len(alive)), [-0.9, -0.9])),
                                np.concatenate((np.full(len(alive), 1e4), [0.9, 0.9]))), xtol=1e-14, ftol=1e-14)
    if np.max(np.abs(sol.fun)) > 1e-6:
        raise ValueError(f"no relaxed hover at spin {spin:.1f} rad/s (residual {np.max(np.abs(sol.fun)):.2g})")
    w = np.zeros(n_rot)
    w[alive] = sol.x[:len(alive)]
    nx, ny = sol.x[len(alive):]
    return w, np.array([nx, ny, math.sqrt(1.0 - nx * nx - ny * ny)])


def design(M: np.ndarray, running: np.ndarray, c: float, J: np.ndarray, m: float, g: float, tau_m: float,
           T: float, w_max: float, spin: float, q_spin: float = Q_SPIN) -> RelaxedHover:
    """The relaxed hover at `spin` (rad/s, signed) of the rotors with `running` (n,) 1 and its
    discrete LQR for the tick T (s). `M` (4, n): thrust up (N) and body torque (N m, FRD) per
    newton of each rotor's force (docs/equations.md §2.1, drag torque included); `c` the thrust coefficient
    (N s^2), `J` (3,) kg m^2, `m` kg, `tau_m` the ESC's time constant (s), `w_max` rad/s.
    The free parameter of RH-2 is fixed by making the two running rotors nearest the stopped
    ones turn equally fast. `q_spin` weights the spin in Q."""
    J = np.asarray(J, float)
    running = np.asarray(running, float)
    stopped = np.flatnonzero(running == 0)
    arm = M[1:3].T  # torque per newton (-y, x): the rotor's position turned by 90 deg
    d = np.min(np.linalg.norm(arm[:, None, :] - arm[None, stopped, :], axis=2), axis=1)
    order = [j for j in np.argsort(d, kind="stable") if running[j] > 0]
    w_bar, n_bar = equilibrium(M, running, c, J, m, g, spin, (int(order[0]), int(order[1])))
    alive = np.flatnonzero(running > 0)
    a = np.array([1.0, 0.0, 0.0]) if abs(n_bar[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = a - n_bar * (n_bar @ a)
    e1 /= np.linalg.norm(e1)
    E = np.column_stack((e1, np.cross(n_bar, e1)))
    eq = {"n_bar": n_bar, "E": E, "omega_bar": spin * n_bar, "w_bar": w_bar, "alive": alive}
    na = len(alive)
    nx = 5 + na + 2
    args = (eq, M, c, J, m, g, tau_m)
    x0, u0 = np.zeros(nx), np.zeros(na)
    f0 = _rhs(x0, u0, *args)
    if np.max(np.abs(f0)) > 1e-5:
        raise ValueError(f"relaxed hover not an equilibrium (residual {np.max(np.abs(f0)):.2g})")
    Ac = np.column_stack([(_rhs(x0 + dx, u0, *args) - _rhs(x0 - dx, u0, *args)) / 2e-6 for dx in 1e-6 * np.eye(nx)])
    Bc = np.column_stack([(_rhs(x0, u0 + du, *args) - _rhs(x0, u0 - du, *args)) / 2e-6 for du in 1e-6 * np.eye(na)])
    big = np.zeros((nx + na, nx + na))
    big[:nx, :nx], big[:nx, nx:] = Ac * T, Bc * T
    Md = expm(big)  # zero-order hold over the tick
    A, B = Md[:nx, :nx], Md[:nx, nx:]
    along = np.outer(n_bar, n_bar)  # the rates split into the spin (along n_bar) and the rest
    Q = np.zeros((nx, nx))
    Q[:2, :2] = Q_N * np.eye(2)
    Q[2:5, 2:5] = Q_OMEGA_XY * (np.eye(3) - along) + q_spin * along
    Q[5:5 + na, 5:5 + na] = Q_W * np.eye(na)
    Q[-2, -2] = Q_V
    Q[-1, -1] = Q_Z
    R = R_U * np.eye(na)
    P = solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    n_rot = M.shape[1]
    gain = np.zeros((n_rot, 7 + n_rot))
    cols = np.concatenate((np.arange(5), 5 + alive, [5 + n_rot, 6 + n_rot]))
    gain[np.ix_(alive, cols)] = K
    return RelaxedHover(float(spin), n_bar, eq["omega_bar"], w_bar, running.copy(), E, gain, float(w_max))


@kernel
def lqr_speeds(K: np.ndarray, n_bar: np.ndarray, E: np.ndarray, omega_bar: np.ndarray, w_bar: np.ndarray,
               running: np.ndarray, w_max: float, down: np.ndarray, omega: np.ndarray, w: np.ndarray,
               v_down: float, zeta: float) -> np.ndarray:
    """RH-4: rotor speed commands (rad/s; 0 for a stopped rotor) from the down direction (or
    the wanted thrust axis) in body coordinates `down`, the body rates `omega` (rad/s), the
    rotor speeds `w` (rad/s), the vertical speed error `v_down` (m/s, down) and its integral
    `zeta` (m)."""
    n = w.shape[0]
    x = np.empty(7 + n)
    # n's deviation in the tangent plane (its component along n_bar is second order)
    for i in range(2):
        x[i] = E[0, i] * down[0] + E[1, i] * down[1] + E[2, i] * down[2]
    for a in range(3):
        x[2 + a] = omega[a] - omega_bar[a]
    for j in range(n):
        x[5 + j] = (w[j] - w_bar[j]) if running[j] > 0.0 else 0.0
    x[5 + n] = v_down
    x[6 + n] = zeta
    out = np.zeros(n)
    for j in range(n):
        if running[j] > 0.0:
            u = w_bar[j]
            for i in range(x.shape[0]):
                u -= K[j, i] * x[i]
            out[j] = min(w_max, max(0.0, u))
    return out


# Gain scheduling on the spin: the vehicle reaches the relaxed hover from rest, and an LQR
# linearised at r* = 29 rad/s let the tilt pass 80 deg 0.8-1.1 s after the failure
# (benchmarks/quad_rotor_loss_optimum.py, table 3); designs at these fractions of r* (the
# lowest, 0.7 r*, near the slowest spin with an equilibrium: quad-x has none at 19 rad/s), each
# flown while the spin is more than SCHEDULE_MARGIN r* below its own, so the one flown always
# asks for more spin
SCHEDULE = (0.7, 0.775, 0.85, 0.925, 1.0)
SCHEDULE_MARGIN = 0.1


def schedule(M: np.ndarray, running: np.ndarray, c: float, J: np.ndarray, m: float, g: float, tau_m: float,
             T: float, w_max: float, spin: float) -> list[RelaxedHover]:
    """`design` at each `SCHEDULE` fraction of `spin` (rad/s, signed), slowest first; the
    spin weighted `Q_SPIN_CAPTURE` below r*, `Q_SPIN` at r*."""
    return [design(M, running, c, J, m, g, tau_m, T, w_max, f * spin, Q_SPIN if f == SCHEDULE[-1] else Q_SPIN_CAPTURE)
            for f in SCHEDULE]


def relaxed_hover_params(vehicle: Vehicle, configs: list, period_s: float, enabled: bool) -> dict:
    """Per mode, the gain-scheduled relaxed-hover LQR (`SCHEDULE` fractions of the mode's
    spin rate) of the modes that must spin (`spin_rate_rad_s` != 0 in `configs`, the
    family's `companion.fault.recovery.ModeConfig`s), from the vehicle file's mixer,
    inertia, thrust coefficient and ESC; zeros (and `rh_on` 0) for the others, and for all
    when not `enabled`."""
    K, n, G = len(configs), vehicle.n_rotors, len(SCHEDULE)
    out = dict(rh_on=np.zeros(K, dtype=np.int64), rh_spin=np.zeros((K, G)), rh_gain=np.zeros((K, G, n, 7 + n)),
               rh_n_bar=np.zeros((K, G, 3)), rh_basis=np.zeros((K, G, 3, 2)), rh_omega_bar=np.zeros((K, G, 3)),
               rh_w_bar=np.zeros((K, G, n)), rh_running=np.zeros((K, n)), rh_w_max=vehicle.esc.max_speed,
               rh_margin=np.zeros(K))
    for k, c in enumerate(configs):
        if not (enabled and c.spin_rate_rad_s):
            continue
        for g, h in enumerate(schedule(
                vehicle.mixer, (c.f_max > 0.0).astype(float), vehicle.thrust_coeff_fwd, vehicle.inertia.astype(float),
                vehicle.mass_kg, GRAVITY, vehicle.esc.time_constant_s, period_s, vehicle.esc.max_speed, c.spin_rate_rad_s)):
            out["rh_spin"][k, g] = abs(h.spin)
            out["rh_gain"][k, g], out["rh_n_bar"][k, g], out["rh_basis"][k, g] = h.gain, h.n_bar, h.basis
            out["rh_omega_bar"][k, g], out["rh_w_bar"][k, g] = h.omega_bar, h.w_bar
            out["rh_running"][k] = h.running
        out["rh_on"][k] = 1
        out["rh_margin"][k] = SCHEDULE_MARGIN * abs(c.spin_rate_rad_s)
    return out


@kernel
def scheduled_design(spins: np.ndarray, r: float, margin: float) -> int:
    """The design to fly at spin `r` (rad/s): the slowest of `spins` (|r| of each design,
    ascending) more than `margin` above |r|; the fastest when none is."""
    for i in range(spins.shape[0]):
        if spins[i] >= abs(r) + margin:
            return i
    return spins.shape[0] - 1


WANTED_AXIS_MAX_TILT_RAD = 0.3  # the wanted thrust axis stays this close to down: the LQR is a linearisation


@kernel
def relaxed_hover_speeds(K: np.ndarray, n_bar: np.ndarray, E: np.ndarray, omega_bar: np.ndarray, w_bar: np.ndarray,
                         running: np.ndarray, w_max: float, R: np.ndarray, omega: np.ndarray, w: np.ndarray,
                         f_t: np.ndarray, v_down_error: float, zeta: float) -> np.ndarray:
    """One tick of the relaxed-hover capture in the controller: the translational law's
    specific-thrust command `f_t` (NED, m/s^2, docs/equations.md §4 [2.17]) gives the wanted thrust axis
    `d = -f_t / |f_t|`, its tilt from down limited to `WANTED_AXIS_MAX_TILT_RAD`; the LQR
    (RH-4) is flown on `n = R^T d` (R body -> NED), the body rates `omega`, the modelled
    rotor speeds `w`, the vertical speed error (m/s, down) and its integral `zeta` (m).
    Returns the rotor speed commands (rad/s)."""
    d = np.empty(3)
    norm = math.sqrt(f_t[0] * f_t[0] + f_t[1] * f_t[1] + f_t[2] * f_t[2])
    for a in range(3):
        d[a] = -f_t[a] / norm
    horiz = math.sqrt(d[0] * d[0] + d[1] * d[1])
    limit = math.sin(WANTED_AXIS_MAX_TILT_RAD)
    if d[2] < math.cos(WANTED_AXIS_MAX_TILT_RAD):
        d[0] *= limit / horiz
        d[1] *= limit / horiz
        d[2] = math.cos(WANTED_AXIS_MAX_TILT_RAD)
    down = np.empty(3)
    for i in range(3):
        down[i] = R[0, i] * d[0] + R[1, i] * d[1] + R[2, i] * d[2]
    return lqr_speeds(K, n_bar, E, omega_bar, w_bar, running, w_max, down, omega, w, v_down_error, zeta)


def command(h: RelaxedHover, down_body: np.ndarray, omega: np.ndarray, w: np.ndarray, v_down: float,
            zeta: float) -> np.ndarray:
    """`lqr_speeds` for a design `h`."""
    return lqr_speeds(h.gain, h.n_bar, h.basis, h.omega_bar, h.w_bar, h.running, h.w_max,
                      np.asarray(down_body, float), np.asarray(omega, float), np.asarray(w, float), float(v_down),
                      float(zeta))


def wanted_axis(accel_ned: np.ndarray, g: float, max_tilt_rad: float) -> np.ndarray:
    """The thrust axis d (NED, unit, the direction the mean thrust pushes *against*) that
    gives the horizontal acceleration `accel_ned[:2]` (m/s^2) at hover thrust:
    `d = (g e3 - a) / |g e3 - a|`, tilted at most `max_tilt_rad` from down."""
    a = np.array([accel_ned[0], accel_ned[1], 0.0])
    lim = g * math.tan(max_tilt_rad)
    s = math.hypot(a[0], a[1])
    if s > lim:
        a *= lim / s
    d = np.array([-a[0], -a[1], g])
    return d / np.linalg.norm(d)


def down_in_body(q: np.ndarray) -> np.ndarray:
    """`n = R^T e3`: the NED down axis in body coordinates, from the attitude quaternion
    (Hamilton, scalar first, body -> NED): the third row of R."""
    qw, qx, qy, qz = q
    return np.array([2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)])


def axis_tilt(q: np.ndarray, omega: np.ndarray) -> float:
    """The angle (rad) between the body rate vector and the vertical: the spin axis's tilt,
    which a relaxed hover holds at 0 while the body axis cones around it."""
    n = down_in_body(q)
    s = np.linalg.norm(omega)
    return math.acos(min(1.0, abs(n @ omega) / s)) if s > 1e-9 else math.acos(min(1.0, n[2]))
