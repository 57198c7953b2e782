"""The simulated vehicle: 6-DOF rigid body, rotors behind ESCs, disturbances, ground.

State (NED / FRD, SI units): position p, velocity v, attitude quaternion q (Hamilton,
scalar first, body -> NED; renormalised every step so it cannot drift off the unit
sphere), body rates Omega, rotor speeds w. Integrated with classical RK4 at the plant step
h (1 ms by default; `tests/test_plant.py` checks the step against a 20x finer one).

    p' = v
    v' = -(u_f/m) R e3 + g e3 + sigma_rho(t)
    q' = q (x) [0, Omega] / 2
    Omega' = J^-1 (tau - Omega x J Omega) + W(eta) sigma_xi(t)     (sigma_xi in Euler-rate
             coordinates as in the spec, or directly in body axes: `rot_dist_in_body`)
    w' = (w_target - w) / tau_m        (ESC, spec 2.3)

with `[u_f; tau] = M diag(health) f(w)`, `f(w) = c+ w^2` or `-c- w^2` (spec 2.2).

The ESC receives a pulse width, converts it with its own (true) map to a target speed
and follows it in first order. A change of direction is slower (spec 2.3, fig. A.8): the
ESC brakes the motor (first order towards zero) until it stalls below `w_stop`, holds it
stopped for `dwell_s`, then spins up the other way. `dwell_from_reversal_time` derives the
dwell from the vehicle file's reversal time. With `ideal_reversal` the rotor passes
through zero like any other speed change (the seed's idealised simulation).

Failures: `health[j] = 0` removes rotor j's force and torque from that instant.
Ground: optional plane `z = ground_z`; touching it stops the vehicle (level, at rest) and
records the vertical touchdown speed.
"""

from __future__ import annotations

import math
import numpy as np

from companion.models.esc_map import speed_from_pwm
from companion._kernels.jit import kernel
from companion.models.rotation import euler_from_quat, quat_from_euler, tilt_angle

RUN, BRAKE, DWELL = 0, 1, 2


# Kernels take two records (see `companion._kernels.record`):
#  params - mass, inertia (3,), gravity, mixer (4, n), c_fwd, c_rev, tau_m, the ESC's own
#           map_fwd/map_rev/reversible/pwm_min/pwm_max, ideal_reversal, w_stop (below it a
#           braking motor has stopped, rad/s), dwell_s, has_ground, ground_z, and the
#           disturbances as `sum_k amp[k] sin(freq[k] t + phase[k]) + const` per axis:
#           rot_amp/rot_freq/rot_phase (K, 3), rot_const (3,), rot_dist_in_body, and
#           tr_amp/tr_freq/tr_phase/tr_const for translation.
#  state  - x (13,) = p, v, q, Omega; w (n,) rotor speeds; phase (n,) ESC phase RUN /
#           BRAKE / DWELL; timer (n,) dwell left (s); health (n,) 1 healthy, 0 failed;
#           time (s); landed (bool); touchdown_speed (m/s, largest so far).


def dwell_from_reversal_time(reversal_time_s: float, tau_m: float, w_hover: float, w_stop: float) -> float:
    """Dwell that makes a reversal from +w_hover to 90 % of -w_hover take `reversal_time_s`:
    braking takes `tau_m ln(w_hover / w_stop)`, the rise to 90 % `tau_m ln 10`."""
    brake = tau_m * math.log(w_hover / w_stop)
    rise = tau_m * math.log(10.0)
    return max(0.0, reversal_time_s - brake - rise)


@kernel
def disturbance(t: float, amp: np.ndarray, freq: np.ndarray, phase: np.ndarray, const: np.ndarray) -> np.ndarray:
    out = const.copy()
    for k in range(amp.shape[0]):
        for a in range(3):
            out[a] += amp[k, a] * math.sin(freq[k, a] * t + phase[k, a])
    return out


@kernel
def _derivative(P, t: float, y: np.ndarray, target: np.ndarray, frozen: np.ndarray,
                health: np.ndarray, dy: np.ndarray) -> None:
    """dy = f(t, y) for y = [p, v, q, Omega, w] (written out in scalars: this is the
    innermost loop of every simulation)."""
    n = target.shape[0]
    thrust = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for j in range(n):
        w = y[13 + j]
        f = (P.c_fwd * w * w if w >= 0.0 else -P.c_rev * w * w) * health[j]
        thrust += P.mixer[0, j] * f
        tx += P.mixer[1, j] * f
        ty += P.mixer[2, j] * f
        tz += P.mixer[3, j] * f
        dy[13 + j] = 0.0 if frozen[j] else (target[j] - w) / P.tau_m
    qw, qx, qy, qz = y[6], y[7], y[8], y[9]
    # third column of R(q): the body z axis in NED
    r3x = 2.0 * (qx * qz + qw * qy)
    r3y = 2.0 * (qy * qz - qw * qx)
    r3z = 1.0 - 2.0 * (qx * qx + qy * qy)
    sr0, sr1, sr2 = P.tr_const[0], P.tr_const[1], P.tr_const[2]
    for k in range(P.tr_amp.shape[0]):
        sr0 += P.tr_amp[k, 0] * math.sin(P.tr_freq[k, 0] * t + P.tr_phase[k, 0])
        sr1 += P.tr_amp[k, 1] * math.sin(P.tr_freq[k, 1] * t + P.tr_phase[k, 1])
        sr2 += P.tr_amp[k, 2] * math.sin(P.tr_freq[k, 2] * t + P.tr_phase[k, 2])
    a = -thrust / P.mass
    dy[0] = y[3]
    dy[1] = y[4]
    dy[2] = y[5]
    dy[3] = a * r3x + sr0
    dy[4] = a * r3y + sr1
    dy[5] = a * r3z + P.gravity + sr2
    ox, oy, oz = y[10], y[11], y[12]
    dy[6] = 0.5 * (-qx * ox - qy * oy - qz * oz)
    dy[7] = 0.5 * (qw * ox + qy * oz - qz * oy)
    dy[8] = 0.5 * (qw * oy - qx * oz + qz * ox)
    dy[9] = 0.5 * (qw * oz + qx * oy - qy * ox)
    sx0, sx1, sx2 = P.rot_const[0], P.rot_const[1], P.rot_const[2]
    for k in range(P.rot_amp.shape[0]):
        sx0 += P.rot_amp[k, 0] * math.sin(P.rot_freq[k, 0] * t + P.rot_phase[k, 0])
        sx1 += P.rot_amp[k, 1] * math.sin(P.rot_freq[k, 1] * t + P.rot_phase[k, 1])
        sx2 += P.rot_amp[k, 2] * math.sin(P.rot_freq[k, 2] * t + P.rot_phase[k, 2])
    if not P.rot_dist_in_body:
        # Euler-rate disturbance -> body angular acceleration: W(eta) sigma_xi
        sphi = 2.0 * (qw * qx + qy * qz)
        cphi_cth = 1.0 - 2.0 * (qx * qx + qy * qy)
        sth = min(1.0, max(-1.0, 2.0 * (qw * qy - qz * qx)))
        phi = math.atan2(sphi, cphi_cth)
        cf, sf = math.cos(phi), math.sin(phi)
        cth = math.sqrt(1.0 - sth * sth)
        b0 = sx0 - sth * sx2
        b1 = cf * sx1 + sf * cth * sx2
        b2 = -sf * sx1 + cf * cth * sx2
        sx0, sx1, sx2 = b0, b1, b2
    jx, jy, jz = P.inertia[0], P.inertia[1], P.inertia[2]
    dy[10] = (tx - (oy * jz * oz - oz * jy * oy)) / jx + sx0
    dy[11] = (ty - (oz * jx * ox - ox * jz * oz)) / jy + sx1
    dy[12] = (tz - (ox * jy * oy - oy * jx * ox)) / jz + sx2


@kernel
def _esc_targets(P, S, w_cmd: np.ndarray, h: float, target: np.ndarray, frozen: np.ndarray) -> None:
    """Advance each ESC's reversal state machine by one step; set its speed target."""
    for j in range(S.w.shape[0]):
        frozen[j] = False
        target[j] = w_cmd[j]
        if P.ideal_reversal:
            continue
        if S.phase[j] == RUN and S.w[j] * w_cmd[j] < 0.0:
            S.phase[j] = BRAKE
        if S.phase[j] == BRAKE:
            if S.w[j] * w_cmd[j] > 0.0:
                S.phase[j] = RUN  # command back to the spinning direction before the stop
            elif abs(S.w[j]) <= P.w_stop:
                S.w[j] = 0.0
                S.phase[j] = DWELL
                S.timer[j] = P.dwell_s
            else:
                target[j] = 0.0
        if S.phase[j] == DWELL:
            S.timer[j] -= h
            if S.timer[j] <= 0.0:
                S.phase[j] = RUN
            else:
                frozen[j] = True
                target[j] = 0.0


@kernel
def advance(params: np.ndarray, state: np.ndarray, pwm: np.ndarray, duration: float, h: float) -> None:
    """Integrate the plant over `duration` (s) in RK4 steps of `h` with pulses `pwm` held."""
    P, S = params[0], state[0]
    n = S.w.shape[0]
    w_cmd = speed_from_pwm(pwm, P.map_fwd, P.map_rev, P.reversible, P.pwm_min, P.pwm_max)
    steps = int(round(duration / h))
    target = np.empty(n)
    frozen = np.empty(n, dtype=np.bool_)
    y = np.empty(13 + n)
    k1 = np.empty(13 + n)
    k2 = np.empty(13 + n)
    k3 = np.empty(13 + n)
    k4 = np.empty(13 + n)
    yt = np.empty(13 + n)
    for _ in range(steps):
        t = S.time
        _esc_targets(P, S, w_cmd, h, target, frozen)
        y[:13] = S.x
        y[13:] = S.w
        _derivative(P, t, y, target, frozen, S.health, k1)
        for i in range(y.shape[0]):
            yt[i] = y[i] + 0.5 * h * k1[i]
        _derivative(P, t + 0.5 * h, yt, target, frozen, S.health, k2)
        for i in range(y.shape[0]):
            yt[i] = y[i] + 0.5 * h * k2[i]
        _derivative(P, t + 0.5 * h, yt, target, frozen, S.health, k3)
        for i in range(y.shape[0]):
            yt[i] = y[i] + h * k3[i]
        _derivative(P, t + h, yt, target, frozen, S.health, k4)
        for i in range(y.shape[0]):
            y[i] += (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        norm = math.sqrt(y[6] ** 2 + y[7] ** 2 + y[8] ** 2 + y[9] ** 2)
        for i in range(6, 10):
            y[i] /= norm
        S.x[:] = y[:13]
        S.w[:] = y[13:]
        S.time = t + h
        if P.has_ground and S.x[2] >= P.ground_z:
            _ground_contact(P, S)
        else:
            S.landed = False


@kernel
def euler_and_tilt(x: np.ndarray):
    """Z-Y-X Euler angles and tilt (rad) of the attitude in state vector x."""
    return euler_from_quat(x[6:10]), tilt_angle(x[6:10])


@kernel
def _ground_contact(P, S) -> None:
    if not S.landed:
        S.touchdown_speed = max(S.touchdown_speed, S.x[5])  # vertical speed (m/s, down positive)
    S.landed = True
    S.x[2] = P.ground_z
    S.x[3:6] = 0.0
    S.x[10:13] = 0.0
    eta = euler_from_quat(S.x[6:10])
    S.x[6:10] = quat_from_euler(0.0, 0.0, eta[2])
