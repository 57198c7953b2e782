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
from typing import NamedTuple

import numpy as np

from companion.esc_map import speed_from_pwm
from companion.jit import kernel
from companion.rotation import body_rate_matrix, cross, euler_from_quat, matvec3, quat_from_euler, quat_multiply
from companion.rotor import force_from_speed

RUN, BRAKE, DWELL = 0, 1, 2


class PlantParams(NamedTuple):
    mass: float
    inertia: np.ndarray  # (3,)
    gravity: float
    mixer: np.ndarray  # (4, n)
    c_fwd: float
    c_rev: float
    tau_m: float
    map_fwd: np.ndarray
    map_rev: np.ndarray
    reversible: bool
    pwm_min: float
    pwm_max: float
    ideal_reversal: bool
    w_stop: float  # rad/s: below this a braking motor has stopped
    dwell_s: float
    has_ground: bool
    ground_z: float
    # disturbances: sum_k amp[k] sin(freq[k] t + phase[k]) + const, per axis
    rot_amp: np.ndarray  # (K, 3)
    rot_freq: np.ndarray
    rot_phase: np.ndarray
    rot_const: np.ndarray  # (3,)
    rot_dist_in_body: bool
    tr_amp: np.ndarray
    tr_freq: np.ndarray
    tr_phase: np.ndarray
    tr_const: np.ndarray


class PlantState(NamedTuple):
    x: np.ndarray  # (13,) p, v, q, Omega
    w: np.ndarray  # (n,) rotor speeds (rad/s)
    phase: np.ndarray  # (n,) int64 ESC phase RUN / BRAKE / DWELL
    timer: np.ndarray  # (n,) dwell time left (s)
    health: np.ndarray  # (n,) 1 healthy, 0 failed
    info: np.ndarray  # (4,) [time (s), landed flag, max touchdown speed (m/s), 0]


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
def _derivative(P: PlantParams, t: float, x: np.ndarray, w: np.ndarray, target: np.ndarray,
                frozen: np.ndarray, health: np.ndarray) -> np.ndarray:
    n = w.shape[0]
    dx = np.empty(13 + n)
    f = force_from_speed(w, P.c_fwd, P.c_rev) * health
    u = np.zeros(4)
    for i in range(4):
        for j in range(n):
            u[i] += P.mixer[i, j] * f[j]
    q = x[6:10]
    # third column of R(q): the body z axis in NED
    r3x = 2.0 * (q[1] * q[3] + q[0] * q[2])
    r3y = 2.0 * (q[2] * q[3] - q[0] * q[1])
    r3z = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
    sr = disturbance(t, P.tr_amp, P.tr_freq, P.tr_phase, P.tr_const)
    dx[0:3] = x[3:6]
    dx[3] = -u[0] / P.mass * r3x + sr[0]
    dx[4] = -u[0] / P.mass * r3y + sr[1]
    dx[5] = -u[0] / P.mass * r3z + P.gravity + sr[2]
    omega = x[10:13]
    qw = np.empty(4)
    qw[0] = 0.0
    qw[1:] = omega
    dx[6:10] = 0.5 * quat_multiply(q, qw)
    sx = disturbance(t, P.rot_amp, P.rot_freq, P.rot_phase, P.rot_const)
    if not P.rot_dist_in_body:
        eta = euler_from_quat(q)
        sx = matvec3(body_rate_matrix(eta[0], eta[1]), sx)
    dx[10:13] = (u[1:] - cross(omega, P.inertia * omega)) / P.inertia + sx
    for j in range(n):
        dx[13 + j] = 0.0 if frozen[j] else (target[j] - w[j]) / P.tau_m
    return dx


@kernel
def _esc_targets(P: PlantParams, S: PlantState, w_cmd: np.ndarray, h: float, target: np.ndarray, frozen: np.ndarray) -> None:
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
def advance(P: PlantParams, S: PlantState, pwm: np.ndarray, duration: float, h: float) -> None:
    """Integrate the plant over `duration` (s) in RK4 steps of `h` with pulses `pwm` held."""
    n = S.w.shape[0]
    w_cmd = speed_from_pwm(pwm, P.map_fwd, P.map_rev, P.reversible, P.pwm_min, P.pwm_max)
    steps = int(round(duration / h))
    target = np.empty(n)
    frozen = np.empty(n, dtype=np.bool_)
    y = np.empty(13 + n)
    for _ in range(steps):
        t = S.info[0]
        _esc_targets(P, S, w_cmd, h, target, frozen)
        y[:13] = S.x
        y[13:] = S.w
        k1 = _derivative(P, t, y[:13], y[13:], target, frozen, S.health)
        y2 = y + 0.5 * h * k1
        k2 = _derivative(P, t + 0.5 * h, y2[:13], y2[13:], target, frozen, S.health)
        y3 = y + 0.5 * h * k2
        k3 = _derivative(P, t + 0.5 * h, y3[:13], y3[13:], target, frozen, S.health)
        y4 = y + h * k3
        k4 = _derivative(P, t + h, y4[:13], y4[13:], target, frozen, S.health)
        y += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        q = y[6:10]
        y[6:10] = q / math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
        S.x[:] = y[:13]
        S.w[:] = y[13:]
        S.info[0] = t + h
        if P.has_ground and S.x[2] >= P.ground_z:
            _ground_contact(P, S)
        else:
            S.info[1] = 0.0


@kernel
def _ground_contact(P: PlantParams, S: PlantState) -> None:
    if S.info[1] == 0.0:
        S.info[2] = max(S.info[2], S.x[5])  # touchdown: vertical speed (m/s, down positive)
    S.info[1] = 1.0
    S.x[2] = P.ground_z
    S.x[3:6] = 0.0
    S.x[10:13] = 0.0
    eta = euler_from_quat(S.x[6:10])
    S.x[6:10] = quat_from_euler(0.0, 0.0, eta[2])
