"""The simulated vehicle's dynamics: 6-DOF rigid body, rotors behind ESCs, disturbances, ground.

State (NED / FRD, SI units): position p, velocity v, attitude quaternion q (Hamilton,
scalar first, body -> NED; renormalised every step so it cannot drift off the unit
sphere), body rates Omega, rotor speeds w. Integrated with classical RK4 at the plant step
h (1 ms by default; `tests/test_plant.py` checks the step against a 20x finer one).

    p' = v
    v' = R F_b / m + g e3 + sigma_rho(t)
    q' = q (x) [0, Omega] / 2
    Omega' = J^-1 (tau_b - Omega x J Omega) + W(eta) sigma_xi(t)   (sigma_xi in Euler-rate
             coordinates as in docs/equations.md §3, or directly in body axes: `rot_dist_in_body`, or as
             the inertial angular acceleration sigma_I of docs/equations.md §9: `rot_dist_inertial`, W = R^T)
    w' = (w_target - w) / tau_m        (ESC, docs/equations.md §2.3)

with the body wrench `[F_b; tau_b] = B_f diag(health) f(w) + B_q diag(health) q(w)` built
from the airframe's own rotor positions, thrust axes and spins (`sitl.plant.airframe`),
never from the companion's mixer: `f = c+ w^2` (`-c- w^2` reversed) and the drag torque
`q = k+ w^2` (`-k- w^2`), the same law (`companion.models.rotor.rotor_force`).

The ESC receives a pulse width, converts it with its own (true) map to a target speed
and follows it in first order. A change of direction is slower (docs/equations.md §2.3, fig. A.8): the
ESC brakes the motor (first order towards zero) until it stalls below `w_stop`, holds it
stopped for `dwell_s`, then spins up the other way. `dwell_from_reversal_time` derives the
dwell from the airframe's reversal time. With `ideal_reversal` the rotor passes through
zero like any other speed change (the seed's idealised simulation).

Failures: `health[j] = 0` removes rotor j's force and torque from that instant.
Ground: the plane `z = ground_z`; touching it stops the vehicle (level, at rest) and
records the vertical touchdown speed.
Deck (scenarios with a `[deck]` only, `has_deck`): the feet's spring-damper contact with
a moving platform (`sitl.plant.deck`) adds its force and torque to the derivative at each
RK4 stage's time; the first contact records the touchdown on the deck (time, horizontal
offset of the centre of mass from the deck's centre, vertical and horizontal speed
relative to the deck, tilt), and `on_deck` says whether a foot touches now.
"""

from __future__ import annotations

import math
import numpy as np

from companion._kernels.jit import kernel
from companion._kernels.record import Record
from companion.models.esc_map import speed_from_pwm
from companion.models.rotation import body_rate_matrix, euler_from_quat, quat_from_euler, rotation_from_quat, tilt_angle
from companion.models.rotor import rotor_force
from sitl.plant.deck import contact_wrench, deck_at
from sitl.plant.disturbance import disturbance_sum

RUN, BRAKE, DWELL = 0, 1, 2


# Kernels take three records (see `companion._kernels.record`):
#  params - mass, inertia (3,), gravity, B_f/B_q (6, n) the airframe's wrench per unit rotor
#           force and drag torque, c_fwd/c_rev thrust and k_fwd/k_rev drag-torque
#           coefficients, tau_m, the ESC's own map_fwd/map_rev/reversible/pwm_min/pwm_max,
#           ideal_reversal, w_stop (below it a braking motor has stopped, rad/s), dwell_s,
#           ground_z, and the disturbances as `sum_k amp[k] sin(freq[k] t + phase[k]) + const`
#           per axis: rot_amp/rot_freq/rot_phase (K, 3), rot_const (3,), rot_dist_in_body,
#           and tr_amp/tr_freq/tr_phase/tr_const for translation; has_deck and the deck's
#           deck_dt (its path table's step), deck_z (surface), deck_half_n/_e, deck_k, deck_c,
#           deck_mu, deck_slip (sitl.plant.deck.contact_wrench); feet (F, 3) the landing-gear
#           points (FRD, m), read only with a deck.
#  state  - x (13,) = p, v, q, Omega; w (n,) rotor speeds; phase (n,) ESC phase RUN /
#           BRAKE / DWELL; timer (n,) dwell left (s); health (n,) 1 healthy, 0 failed;
#           time (s); landed (bool); touchdown_speed (m/s, the largest so far; NaN before one);
#           on_deck (a foot on the deck now) and the first deck contact's deck_touch_time,
#           deck_offset, deck_speed_v, deck_speed_h, deck_tilt (NaN before it).
#  work   - what one step hands the derivative (`work_record`): target (n,) the ESCs' speed
#           targets, frozen (n,) 1: rotor held stopped (DWELL; numba's records hold no bool
#           arrays), W (3, 3) the rotational
#           disturbance's map to body axes, sig (3, 2, 3) the (rotation, translation)
#           disturbances at t, t + h/2, t + h, cf/ct (3,) the deck's contact force and torque.
#           No state: each step writes a field before it reads it.


def dwell_from_reversal_time(reversal_time_s: float, tau_m: float, w_hover: float, w_stop: float) -> float:
    """Dwell that makes a reversal from +w_hover to 90 % of -w_hover take `reversal_time_s`:
    braking takes `tau_m ln(w_hover / w_stop)`, the rise to 90 % `tau_m ln 10`."""
    brake = tau_m * math.log(w_hover / w_stop)
    rise = tau_m * math.log(10.0)
    return max(0.0, reversal_time_s - brake - rise)


def work_record(n_rotors: int) -> Record:
    """The `work` record of a plant with `n_rotors` rotors (made once per plant)."""
    return Record(target=np.zeros(n_rotors), frozen=np.zeros(n_rotors, dtype=np.uint8), W=np.eye(3),
                  sig=np.zeros((3, 2, 3)), cf=np.zeros(3), ct=np.zeros(3))


def disturbances(P, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(rotational, translational) disturbance the plant applies at t (its own sums)."""
    rot, tr = np.empty(3), np.empty(3)
    disturbance_sum(t, P.rot_amp, P.rot_freq, P.rot_phase, P.rot_const, rot)
    disturbance_sum(t, P.tr_amp, P.tr_freq, P.tr_phase, P.tr_const, tr)
    return rot, tr


@kernel
def _derivative(P, S, K, y: np.ndarray, dy: np.ndarray, t: float, stage: int, deck: np.ndarray) -> None:
    """dy = f(t, y) for y = [p, v, q, Omega, w] (the innermost loop of every simulation).
    The step's ESC targets, its disturbance map `W` (taken at the step's start: within a
    1 ms step the attitude moves by mrad) and the disturbances at t (`K.sig[stage]`,
    `advance` evaluates them once per RK4 stage time) are in the work record K; the health
    is the state's. With a deck (path table `deck`), its contact wrench at stage time t
    (K.cf, K.ct). Array fields are taken out of the records once per call (a record's
    array field is a new view at each access)."""
    Bf, Bq, inertia, health = P.B_f, P.B_q, P.inertia, S.health
    target, frozen, W, cf, ct = K.target, K.frozen, K.W, K.cf, K.ct
    sig_r, sig_t = K.sig[stage, 0], K.sig[stage, 1]
    n = target.shape[0]
    fx = fy = fz = tx = ty = tz = 0.0
    for j in range(n):
        w = y[13 + j]
        f = rotor_force(w, P.c_fwd, P.c_rev) * health[j]
        q = rotor_force(w, P.k_fwd, P.k_rev) * health[j]
        fx += Bf[0, j] * f
        fy += Bf[1, j] * f
        fz += Bf[2, j] * f
        tx += Bf[3, j] * f + Bq[3, j] * q
        ty += Bf[4, j] * f + Bq[4, j] * q
        tz += Bf[5, j] * f + Bq[5, j] * q
        dy[13 + j] = 0.0 if frozen[j] else (target[j] - w) / P.tau_m
    cf[:] = 0.0
    if P.has_deck and contact_wrench(P, deck, P.feet, y, t, cf, ct) > 0:
        tx += ct[0]
        ty += ct[1]
        tz += ct[2]
    qw, qx, qy, qz = y[6], y[7], y[8], y[9]
    # R F_b / m: the body force in NED
    m = P.mass
    dy[0] = y[3]
    dy[1] = y[4]
    dy[2] = y[5]
    dy[3] = ((1.0 - 2.0 * (qy * qy + qz * qz)) * fx + 2.0 * (qx * qy - qw * qz) * fy
             + 2.0 * (qx * qz + qw * qy) * fz + cf[0]) / m + sig_t[0]
    dy[4] = (2.0 * (qx * qy + qw * qz) * fx + (1.0 - 2.0 * (qx * qx + qz * qz)) * fy
             + 2.0 * (qy * qz - qw * qx) * fz + cf[1]) / m + sig_t[1]
    dy[5] = (2.0 * (qx * qz - qw * qy) * fx + 2.0 * (qy * qz + qw * qx) * fy
             + (1.0 - 2.0 * (qx * qx + qy * qy)) * fz + cf[2]) / m + P.gravity + sig_t[2]
    ox, oy, oz = y[10], y[11], y[12]
    dy[6] = 0.5 * (-qx * ox - qy * oy - qz * oz)
    dy[7] = 0.5 * (qw * ox + qy * oz - qz * oy)
    dy[8] = 0.5 * (qw * oy - qx * oz + qz * ox)
    dy[9] = 0.5 * (qw * oz + qx * oy - qy * ox)
    sx0, sx1, sx2 = sig_r[0], sig_r[1], sig_r[2]
    if not P.rot_dist_in_body:
        # Euler-rate disturbance -> body angular acceleration: W(eta) sigma_xi
        sx0 = W[0, 0] * sig_r[0] + W[0, 1] * sig_r[1] + W[0, 2] * sig_r[2]
        sx1 = W[1, 0] * sig_r[0] + W[1, 1] * sig_r[1] + W[1, 2] * sig_r[2]
        sx2 = W[2, 0] * sig_r[0] + W[2, 1] * sig_r[1] + W[2, 2] * sig_r[2]
    jx, jy, jz = inertia[0], inertia[1], inertia[2]
    dy[10] = (tx - (oy * jz * oz - oz * jy * oy)) / jx + sx0
    dy[11] = (ty - (oz * jx * ox - ox * jz * oz)) / jy + sx1
    dy[12] = (tz - (ox * jy * oy - oy * jx * ox)) / jz + sx2


@kernel
def _esc_targets(P, S, K, w_cmd: np.ndarray, h: float) -> None:
    """Advance each ESC's reversal state machine by one step; set its speed target (K.target,
    K.frozen)."""
    target, frozen = K.target, K.frozen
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
def advance(params: np.ndarray, state: np.ndarray, work: np.ndarray, pwm: np.ndarray, duration: float, h: float,
            deck: np.ndarray) -> None:
    """Integrate the plant over `duration` (s) in RK4 steps of `h` with pulses `pwm` held;
    `deck` is the deck's path table (`sitl.plant.deck`), read only when `has_deck`."""
    P, S, K = params[0], state[0], work[0]
    n = S.w.shape[0]
    w_cmd = speed_from_pwm(pwm, P.map_fwd, P.map_rev, P.reversible, P.pwm_min, P.pwm_max)
    steps = int(round(duration / h))
    y = np.empty(13 + n)
    k1 = np.empty(13 + n)
    k2 = np.empty(13 + n)
    k3 = np.empty(13 + n)
    k4 = np.empty(13 + n)
    yt = np.empty(13 + n)
    sig, W = K.sig, K.W
    ra, rf, rp, rc, ta, tf, tp, tc = P.rot_amp, P.rot_freq, P.rot_phase, P.rot_const, P.tr_amp, P.tr_freq, P.tr_phase, P.tr_const
    for _ in range(steps):
        t = S.time
        _esc_targets(P, S, K, w_cmd, h)
        if P.rot_dist_inertial:  # sigma_I (NED angular acceleration, docs/equations.md §9): R^T to body axes
            W[:, :] = rotation_from_quat(S.x[6:10]).T
        elif not P.rot_dist_in_body:
            eta = euler_from_quat(S.x[6:10])
            W[:, :] = body_rate_matrix(eta[0], eta[1])
        for s in range(3):
            disturbance_sum(t + 0.5 * s * h, ra, rf, rp, rc, sig[s, 0])
            disturbance_sum(t + 0.5 * s * h, ta, tf, tp, tc, sig[s, 1])
        y[:13] = S.x
        y[13:] = S.w
        _derivative(P, S, K, y, k1, t, 0, deck)
        for i in range(y.shape[0]):
            yt[i] = y[i] + 0.5 * h * k1[i]
        _derivative(P, S, K, yt, k2, t + 0.5 * h, 1, deck)
        for i in range(y.shape[0]):
            yt[i] = y[i] + 0.5 * h * k2[i]
        _derivative(P, S, K, yt, k3, t + 0.5 * h, 1, deck)
        for i in range(y.shape[0]):
            yt[i] = y[i] + h * k3[i]
        _derivative(P, S, K, yt, k4, t + h, 2, deck)
        for i in range(y.shape[0]):
            y[i] += (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        norm = math.sqrt(y[6] ** 2 + y[7] ** 2 + y[8] ** 2 + y[9] ** 2)
        for i in range(6, 10):
            y[i] /= norm
        S.x[:] = y[:13]
        S.w[:] = y[13:]
        S.time = t + h
        if P.has_deck:
            _deck_touch(P, S, K, y, t + h, deck)
        if S.x[2] >= P.ground_z:
            _ground_contact(P, S)
        else:
            S.landed = False


@kernel
def euler_and_tilt(x: np.ndarray):
    """Z-Y-X Euler angles and tilt (rad) of the attitude in state vector x."""
    return euler_from_quat(x[6:10]), tilt_angle(x[6:10])


@kernel
def _deck_touch(P, S, K, y: np.ndarray, t: float, deck: np.ndarray) -> None:
    """After a step: is a foot on the deck, and if this is the first contact, the touchdown figures."""
    S.on_deck = contact_wrench(P, deck, P.feet, y, t, K.cf, K.ct) > 0
    if S.on_deck and math.isnan(S.deck_touch_time):
        dn, de, dvn, dve = deck_at(deck, P.deck_dt, t)
        S.deck_touch_time = t
        S.deck_offset = math.sqrt((y[0] - dn) ** 2 + (y[1] - de) ** 2)
        S.deck_speed_v = y[5]
        S.deck_speed_h = math.sqrt((y[3] - dvn) ** 2 + (y[4] - dve) ** 2)
        S.deck_tilt = tilt_angle(y[6:10])


@kernel
def _ground_contact(P, S) -> None:
    if not S.landed:
        v = S.x[5]  # vertical speed (m/s, down positive)
        S.touchdown_speed = v if math.isnan(S.touchdown_speed) else max(S.touchdown_speed, v)
    S.landed = True
    S.x[2] = P.ground_z
    S.x[3:6] = 0.0
    S.x[10:13] = 0.0
    eta = euler_from_quat(S.x[6:10])
    S.x[6:10] = quat_from_euler(0.0, 0.0, eta[2])
