"""One control tick: EHGO family -> feedback linearization -> allocation -> ESC map.

This module only composes the pure pieces (`ehgo`, `dynamics`, `position_control`,
`attitude_control`, `allocation`, `rotor`, `esc_model`, `esc_map`) into the per-tick
computation of spec 5.2-5.5 and 7; it owns no maths of its own and does no I/O.

The observers form a family of K models (K = 1 for the plain controller; K = n + 1 for
failure detection, spec 7). Model k assumes failure mode `modes[k]` (0 nominal, j = rotor j
produces no force): its known parts use `M F(i) f(w^)`. Every model runs its observer and
translational law every tick (its rotational observer measures `eta - eta_r^(k)`, so it
needs its own attitude reference); only the active model's attitude law and allocation
produce the command. All models are updated with the input actually applied.

Order within a tick k (measurement at t_k):
 1. translational observers corrected with the measured position (if a new mocap sample
    came since the last tick; otherwise they only predict);
 2. per model: acceleration command f_t, attitude reference eta_r and thrust u_fd, the
    analytic reference rate eta_r'bar, then the rotational observer corrected with
    `wrap(eta - eta_r)`;
 3. active model: torque, allocation, rotor speeds, PWM (rounded to whole microseconds, as
    the ESC receives it) and the speed the ESC will settle at for that pulse;
 4. the companion's ESC model is advanced over the tick and every observer propagated with
    the mean force over the tick (or, with the actuator model off, with the commanded
    speeds as if the rotors followed instantly: Remark 2.1).
Besides, for failure detection (spec 7, `companion.fault.detector`): the nominal model's Lyapunov
statistic, an absolute-attitude chain whose disturbance estimate is free of the attitude
reference, each rotor's loss signature, and `|varsigma^(i)|` per model. Failure modes
allocate as `recovery` configures them (WLS with bounds, yaw given up in "yaw-free").

Frames and units: positions m NED, angles rad (Z-Y-X Euler), forces N, torques N m FRD,
rotor speeds rad/s, pulses us.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
import numpy as np

from companion.control import allocation
from companion.estimation import ehgo
from companion.control.attitude_control import torque_command
from companion.models.dynamics import rotational_known_part, translational_known_part
from companion.models.esc_map import pwm_from_speed, speed_from_pwm
from companion.models.esc_model import EscDiscretisation, advance, mean_force
from companion._kernels.jit import kernel
from companion._kernels.record import Record
from companion.control.position_control import (
    acceleration_command,
    acceleration_command_rate,
    attitude_reference,
    attitude_reference_rate,
    limit_tilt,
    MIN_THRUST_FRACTION,
)
from companion.models.rotation import (body_rate_matrix, euler_rate_matrix, matvec3, rotation_from_euler, thrust_axis,
                                      wrap_angle)
from companion.control.reduced_attitude import reduced_attitude_command
from companion.control import relaxed_hover_lqr
from companion.control.relaxed_hover_lqr import relaxed_hover_speeds, scheduled_design
from companion.estimation.noise_level import NOISE_WINDOW_S, filter_weight, innovation_gain
from companion.estimation.spin_rates import rotation_log_rate, update_spin_rates
from companion.fault.detector import lyapunov_blocks
from companion.fault.reconfiguration import yaw_range
from companion.fault.recovery import YAW_PRIORITY, mode_config
from companion.models.rotor import force_from_speed, speed_from_force
from companion.config.vehicle import GRAVITY, Vehicle

ALLOC_CLIP, ALLOC_WLS = 0, 1  # as in companion.fault.recovery


# The tick's arguments are three records (see `companion._kernels.record`):
#  params  - everything fixed between ticks: mass, gravity, inertia (3,), beta1/beta2 (3,)
#            per axis, gamma1/gamma2, max_tilt; chain matrices Phi_t, Gamma_t, Lc_t and
#            Phi_r, Gamma_r, Lc_r; saturation bounds sat_t (rho_t,), sat_r (rho_r,) and
#            position_bound; per model k: effectiveness (K, 4, n) = M F(mode_k), pinv
#            (K, n, 4), hessian (K, n, n) of the WLS problem, f_min/f_max (K, n),
#            alloc_method (K,); wls_weights (4,), wls_lambda; rotor and ESC constants
#            c_fwd, c_rev, esc_decay, esc_k1, esc_k2, map_fwd, map_rev, reversible,
#            pwm_min, pwm_max; switches actuator_model (observers fed modelled speeds, not
#            commands: Remark 2.1) and use_disturbance (estimates enter the laws);
#            trim_gain (T / tau of the collective-thrust trim, 0 = off), trim_limit (N).
#  state   - what a tick updates: Xt (K, 3, rho_t) translational chains on position
#            [p, p', sigma_rho, ...]; Xr (K, 3, rho_r) rotational chains on
#            xi1 = eta - eta_r [xi1, xi2, varsigma_xi, ...]; w_model (n,) modelled rotor
#            speeds; f_alloc (n,) and working (n,) the WLS warm start; trim (N).
#  output  - what a tick produced: eta_r, eta_r_dot (K, 3) and thrust_ref (K,) per model;
#            torque (3,), forces (n,), w_cmd (n,), pwm (n,) whole microseconds, w_applied
#            (n,) the speeds the ESC settles at for those pulses; wls_iterations.


@kernel
def _saturated_block(X: np.ndarray, bounds: np.ndarray, position_bound: float, use_position_bound: bool):
    """Saturated copies of the first three states of a (3, rho) block (spec 5.3)."""
    s0 = np.empty(3)
    s1 = np.empty(3)
    s2 = np.empty(3)
    s3 = np.zeros(3)
    for a in range(3):
        if use_position_bound:
            s0[a] = ehgo.position_bound(X[a, 0], position_bound)
        else:
            s0[a] = ehgo.saturate(X[a, 0], bounds[0])
        s1[a] = ehgo.saturate(X[a, 1], bounds[1])
        s2[a] = ehgo.saturate(X[a, 2], bounds[2])
        if X.shape[1] > 3:
            s3[a] = ehgo.saturate(X[a, 3], bounds[3])
    return s0, s1, s2, s3


@kernel
def _detector_signals(P, S, O, eta: np.ndarray, f_now: np.ndarray, T: float) -> None:
    """Failure-detection signals of the nominal model (spec 7, [3.14, 3.15]):
    `s = Vdot^ + |xi^|^2` with `Vdot^ = 2 xi^T P_xi xi^'` (xi^' by finite difference of
    the corrected estimates), and each rotor's loss signature `-G tau_j = -Psi J^-1 M_j f_j`,
    the change its failure would make to the nominal disturbance estimate."""
    X = S.Xr[0]
    s = 0.0
    sq = 0.0
    for a in range(3):
        x1, x2 = X[a, 0], X[a, 1]
        d1, d2 = (x1 - S.xi_prev[a, 0]) / T, (x2 - S.xi_prev[a, 1]) / T
        s += 2.0 * (x1 * (P.p11[a] * d1 + P.p12[a] * d2) + x2 * (P.p12[a] * d1 + P.p22[a] * d2))
        sq += x1 * x1 + x2 * x2
        S.xi_prev[a, 0], S.xi_prev[a, 1] = x1, x2
    O.vdot = s
    O.xi_norm_sq = sq
    O.detector_stat = s + sq
    Psi = euler_rate_matrix(eta[0], eta[1])
    for j in range(f_now.shape[0]):
        body = np.empty(3)
        for a in range(3):
            body[a] = -P.effectiveness[0, 1 + a, j] * f_now[j] / P.inertia[a]
        O.signatures[j] = matvec3(Psi, body)


YAW_EXCESS_FRACTION = 0.8  # the yaw disturbance, of what every rotor together can answer at hover, that gives up heading first
YAW_EXCESS_TAU_S = 0.1  # the yaw disturbance estimate is averaged over about this long before it is compared
SPIN_RATE_GAIN = 0.3  # SR-3's correction gain (companion.estimation.spin_rates)
DISTURBANCE_FILTER_ALPHA = (2.0, 1.0)  # the band-limited disturbance chains: (s + 1/tau)^2, control.*disturbance_filter_s
@kernel
def allocate_pulses(P, S, O, u: np.ndarray, active: int, wls: bool, hessian: np.ndarray, weights: np.ndarray) -> None:
    """Step 3 of a tick for wrench `u` = [thrust N, torque N m FRD] (spec 6): the forces of
    model `active` (WLS with bounds and warm start, else the clipped pseudo-inverse), the
    rotor speeds, the pulses rounded to whole microseconds as the ESC receives them, and the
    speeds the ESC settles at for those pulses. Shared by the Euler and the geometric ticks."""
    n = S.f_alloc.shape[0]
    iterations = 0
    if wls:
        iterations = allocation.wls_allocate(hessian, P.effectiveness[active], weights, P.wls_lambda, u,
                                             np.zeros(n), P.f_min[active], P.f_max[active], S.f_alloc, S.working, 50)
        O.forces[:] = S.f_alloc
    else:
        O.forces[:] = allocation.clip_allocate(P.pinv[active], u, P.f_min[active], P.f_max[active])
        S.f_alloc[:] = O.forces
    O.wls_iterations = iterations
    if P.actuator_lead != 1.0:
        # The laws treat the wrench as applied at once, but the rotors follow their speed
        # targets with the ESC's lag tau_m (59 ms on the seed hexrotor): under beta = [40, 20]
        # the attitude loop's poles are those of tau_m s^3 + s^2 + beta2 s + beta1, a pair at
        # 2.9 Hz damped 0.4, which noise excites and the translational loop destabilises
        # (gamma2 >= 5). Commanding past the modelled force, f^ + k (f - f^), makes the
        # first-order lag look like tau_m / k; the observers still see the modelled response
        # to the pulses actually sent (docs/deck-landing.md 4).
        f_model = force_from_speed(S.w_model, P.c_fwd, P.c_rev)
        for j in range(n):
            lead = f_model[j] + P.actuator_lead * (O.forces[j] - f_model[j])
            O.forces[j] = min(P.f_max[active, j], max(P.f_min[active, j], lead))
    O.w_cmd[:] = speed_from_force(O.forces, P.c_fwd, P.c_rev)
    pwm = np.round(pwm_from_speed(O.w_cmd, P.map_fwd, P.map_rev, P.reversible, P.pwm_min, P.pwm_max))
    O.pwm[:] = pwm
    O.w_applied[:] = speed_from_pwm(pwm, P.map_fwd, P.map_rev, P.reversible, P.pwm_min, P.pwm_max)


SPIN_GAIN = 1.0  # rad/s: how fast a spin outside its band is brought back
SPIN_BAND_RAD_S = 6.0  # yaw given up without a relaxed-hover rate: the spin is let free within +-this
CONE_LIMIT_RAD = 0.3  # the static torque never tilts the body rates further from b3 than this


@kernel
def _relaxed_torque(P, active: int, omega: np.ndarray, f_t: np.ndarray) -> np.ndarray:
    """The static body torque (N m) that regulates the spin of a yaw-free mode
    (companion.control.reduced_attitude, 6). The tied yaw torque `c0 u + c_xy . tau_s` is
    made equal to the demand `J_z SPIN_GAIN (r_goal - r)`, with `r_goal` the spin clamped
    to the mode's band around its relaxed-hover rate r* (`spin_target`, `spin_band`): inside
    the band nothing is asked. (Feeding the EHGO's yaw disturbance estimate here as well,
    to cancel the yaw disturbance, made the static torque swing with it and doubled the
    peak deviation under chapter 3: 45/54 recovered against 54/54.) `tau_s` lies along
    `c_xy`, its size limited to what the gyroscopic torque balances within
    `CONE_LIMIT_RAD` at the present spin (`|J_z - J_xy| r^2 tan`), so it is small while
    the spin is small."""
    out = np.zeros(3)
    c = P.tied_yaw[active]
    cxy2 = c[1] * c[1] + c[2] * c[2]
    if cxy2 < 1e-12:
        return out
    r = omega[2]
    target, band = P.spin_target[active], P.spin_band[active]
    goal = min(target + band, max(target - band, r))
    u = P.mass * math.sqrt(f_t[0] * f_t[0] + f_t[1] * f_t[1] + f_t[2] * f_t[2])
    need = P.inertia[2] * SPIN_GAIN * (goal - r) - c[0] * u
    out[0] = c[1] * need / cxy2
    out[1] = c[2] * need / cxy2
    size = math.sqrt(out[0] * out[0] + out[1] * out[1])
    limit = math.tan(CONE_LIMIT_RAD) * abs(P.inertia[2] - 0.5 * (P.inertia[0] + P.inertia[1])) * r * r
    if size > limit:
        out[0] *= limit / size
        out[1] *= limit / size
    return out


@kernel
def control_tick(
    params: np.ndarray, state: np.ndarray, output: np.ndarray, active: int,
    p_meas: np.ndarray, has_position: bool, eta: np.ndarray, ref: np.ndarray, psi_r: float, psi_r_dot: float,
) -> None:
    P, S, O = params[0], state[0], output[0]
    K = S.Xt.shape[0]
    n = S.w_model.shape[0]
    f_now = force_from_speed(S.w_model, P.c_fwd, P.c_rev)
    dist = 1.0 if P.use_disturbance else 0.0
    T = P.period
    w_filter = filter_weight(S.innovation_ms, P.innovation_gain, P.filter_noise[0], P.filter_noise[1])

    # 1-2: every model's translational observer, law and rotational observer
    for k in range(K):
        if has_position:  # no new mocap sample this tick: the observer only predicts
            if k == active and (P.dist_filter or P.rot_filter):
                ms = 0.0
                for a in range(3):
                    ms += (p_meas[a] - S.Xt[k, a, 0]) ** 2
                S.innovation_ms += P.noise_rate * (ms / 3.0 - S.innovation_ms)
            ehgo.correct(S.Xt[k], p_meas, P.Lc_t)
        rel = S.Xt[k].copy()
        for a in range(3):
            rel[a, 0] -= ref[0, a]
            rel[a, 1] -= ref[1, a]
        rho1, rho2, sig, sig_rate = _saturated_block(rel, P.sat_t, P.position_bound, True)
        if P.dist_filter:
            # the feed-forward takes sigma_rho^ through a slower ramp-tracking chain: the
            # observer's bandwidth is there for the state; a disturbance is slow, and at 1 mm
            # mocap noise the raw estimate swings the thrust direction by degrees (spec 5.6)
            ehgo.correct(S.sig_f[k], sig, P.Lc_ff)
            sig = sig + w_filter * (S.sig_f[k, :, 0] - sig)
            sig_rate = sig_rate + w_filter * (S.sig_f[k, :, 1] - sig_rate)
        f_t = acceleration_command(rho1, rho2, dist * sig, ref[2], P.gamma1, P.gamma2, P.gravity)
        f_t = limit_tilt(f_t, P.max_tilt, P.gravity)
        if P.yaw_free[k]:
            # Yaw is given up (recovery): the attitude reference is built around the actual
            # heading, and the yaw "reference" only follows the measured yaw smoothly (second
            # order, yaw_track_w) so the yaw chain keeps estimating the yaw rate.
            psi_k, psi_dot_k = S.yaw_track[k, 0], S.yaw_track[k, 1]
            heading, heading_rate = eta[2], S.Xr[k, 2, 1] + psi_dot_k
        else:
            psi_k, psi_dot_k = psi_r, psi_r_dot
            heading, heading_rate = psi_r, psi_r_dot
        att = attitude_reference(f_t, heading, P.mass)
        thrust_now = 0.0
        for j in range(n):
            thrust_now += P.effectiveness[k, 0, j] * f_now[j]
        acc_model = translational_known_part(thrust_now, P.mass, eta, P.gravity) + dist * sig
        f_t_dot = acceleration_command_rate(rho2, acc_model, ref[2], ref[3], dist * sig_rate, P.gamma1, P.gamma2)
        O.f_t[k] = f_t
        O.f_t_dot[k] = f_t_dot
        rates = attitude_reference_rate(f_t, f_t_dot, heading, heading_rate)
        rates[2] = psi_dot_k
        O.eta_r[k, 0] = att[0]
        O.eta_r[k, 1] = att[1]
        O.eta_r[k, 2] = psi_k
        O.thrust_ref[k] = att[2]
        O.eta_r_dot[k] = rates
        xi_meas = np.empty(3)
        for a in range(3):
            xi_meas[a] = wrap_angle(eta[a] - O.eta_r[k, a])
        ehgo.correct(S.Xr[k], xi_meas, P.Lc_r)
        O.sigma_norms[k] = np.sqrt(np.sum(S.Xr[k, :, 2] ** 2))
        if P.yaw_free[k]:
            w = P.yaw_track_w
            e = wrap_angle(eta[2] - S.yaw_track[k, 0])
            S.yaw_track[k, 1] += T * (w * w * e - 2.0 * w * S.yaw_track[k, 1])
            S.yaw_track[k, 0] = wrap_angle(S.yaw_track[k, 0] + T * S.yaw_track[k, 1])

    # absolute-attitude chain of the nominal model (failure detection): measures eta itself,
    # so its disturbance estimate is free of the attitude reference and of position noise
    innov = np.empty(3)
    for a in range(3):
        innov[a] = S.Xa[a, 0] + wrap_angle(eta[a] - S.Xa[a, 0])
    ehgo.correct(S.Xa, innov, P.Lc_r)
    S.Xa[2, 0] = wrap_angle(S.Xa[2, 0])
    if P.yaw_excess_limit > 0.0 and not S.heading_reduced:
        # A yaw disturbance beyond what the rotors can answer even with none lost: the Euler law
        # and the clipped pseudo-inverse would give roll and pitch away to it, so from here
        # heading comes second (the reduced-attitude heading law, yaw last in the allocation)
        S.yaw_excess += (T / YAW_EXCESS_TAU_S) * (abs(S.Xa[2, 2]) - S.yaw_excess)
        if S.yaw_excess > P.yaw_excess_limit:
            S.heading_reduced = True
    O.sigma_abs[:] = S.Xa[:, 2]
    _detector_signals(P, S, O, eta, f_now, T)

    # 3: the active model's attitude law and allocation
    u = np.empty(4)
    Wb = body_rate_matrix(eta[0], eta[1])
    omega_hat = matvec3(Wb, S.Xa[:, 1])  # body rates from the absolute chain (Omega = W eta')
    R = rotation_from_euler(eta[0], eta[1], eta[2])
    relaxed = P.spin_target[active] != 0.0
    # updated every tick, so it has converged when a relaxed-hover mode takes over
    if S.rates_valid:
        update_spin_rates(S.omega_sr, rotation_log_rate(S.R_prev, R, T), S.tau_known, P.inertia, T, P.spin_rate_gain)
    else:
        S.omega_sr[:] = omega_hat
        S.rates_valid = True
    S.R_prev[:] = R
    if relaxed:  # a spinning vehicle: rates on SO(3) (companion.estimation.spin_rates), not the Euler chain's
        omega_hat = S.omega_sr.copy()
    O.spin_rate = omega_hat[2]
    if (P.yaw_free[active] or P.reduced_heading[active] or S.heading_reduced) and P.reduced_attitude:
        # Yaw given up: the thrust direction on S^2 (companion.control.reduced_attitude),
        # from R and the absolute chain's rates and disturbance, sigma_b = W sigma_eta.
        sig_eta = np.empty(3)
        for a in range(3):
            sig_eta[a] = ehgo.saturate(S.Xa[a, 2], P.sat_r[2])
        sigma_b = matvec3(Wb, sig_eta)
        if relaxed:
            sigma_b[:] = 0.0
        tau_s = _relaxed_torque(P, active, omega_hat, O.f_t[active])
        ra = reduced_attitude_command(R, omega_hat, O.f_t[active], O.f_t_dot[active], dist * sigma_b,
                                      P.inertia, P.mass, P.beta1[0] / P.beta2[0], P.beta2[0],
                                      MIN_THRUST_FRACTION * P.mass * P.gravity, tau_s, P.hold_thrust_max[active])
        tau = ra[:3].copy()
        if not P.yaw_free[active]:
            # yaw kept on top of the thrust direction: a heading loop about body z, second in
            # the allocation's priorities (yaw weight below roll and pitch)
            e_psi = wrap_angle(psi_r - eta[2])
            acc_z = P.beta1[2] * e_psi + P.beta2[2] * (psi_r_dot - omega_hat[2]) - dist * sigma_b[2]
            tau[2] = P.inertia[2] * acc_z + (P.inertia[1] - P.inertia[0]) * omega_hat[0] * omega_hat[1]
        O.tilt_error = ra[4]
        u[0] = ra[3] + S.trim
        O.thrust_ref[active] = ra[3]
    else:
        xi1, xi2, vs, _ = _saturated_block(S.Xr[active], P.sat_r, 0.0, False)
        if P.rot_filter:
            # the same for varsigma_xi^: it holds -eta_r'' differentiated from a reference that
            # carries the position noise, and cancelled at the chain's bandwidth it made the
            # body chase that noise (3x the reference's jitter at 1 mm, docs/deck-landing.md 4)
            ehgo.correct(S.vs_f, vs, P.Lc_rd)
            vs = vs + w_filter * (S.vs_f[:, 0] - vs)
            ehgo.propagate(S.vs_f, np.zeros(3), P.Phi_rd, P.Gamma_rd)
        if P.yaw_free[active]:
            # No yaw demand: the yaw acceleration is whatever the tied yaw torque makes it, and
            # a fictitious demand would leak into roll and pitch through W (by sin(theta) ...).
            xi1[2] = xi2[2] = vs[2] = 0.0
        tau = torque_command(xi1, xi2, dist * vs, eta, O.eta_r_dot[active], P.inertia, P.beta1, P.beta2)
        b3 = thrust_axis(eta[0], eta[1], eta[2])
        ft = O.f_t[active]
        nf = math.sqrt(ft[0] * ft[0] + ft[1] * ft[1] + ft[2] * ft[2])
        O.tilt_error = math.acos(min(1.0, max(-1.0, -(ft[0] * b3[0] + ft[1] * b3[1] + ft[2] * b3[2]) / nf)))
        u[0] = O.thrust_ref[active] + S.trim
    O.torque[:] = tau
    u[1:] = tau
    if P.rh_on[active]:
        # a mode that must spin: the LQR about its relaxed hover commands the rotor speeds
        # (companion.control.relaxed_hover_lqr, RH-4). Its vertical speed error is the
        # translational law's vertical demand, -(f_t,z + g) / gamma2 = e_v + (gamma1 / gamma2) e_z
        # + sigma_z / gamma2 (disturbance estimate included), and its integral takes out what the
        # linearisation gets wrong off the design spin (without it: hovering 1 cm over the ground)
        v_err = -(O.f_t[active, 2] + P.gravity) / P.gamma2
        S.rh_zeta += T * v_err
        g = scheduled_design(P.rh_spin[active], omega_hat[2], P.rh_margin[active])
        w_cmd = relaxed_hover_speeds(P.rh_gain[active, g], P.rh_n_bar[active, g], P.rh_basis[active, g],
                                     P.rh_omega_bar[active, g], P.rh_w_bar[active, g], P.rh_running[active], P.rh_w_max,
                                     R, omega_hat, S.w_model, O.f_t[active], v_err, S.rh_zeta)
        O.forces[:] = force_from_speed(w_cmd, P.c_fwd, P.c_rev)
        S.f_alloc[:] = O.forces
        O.wls_iterations = 0
        O.w_cmd[:] = w_cmd
        pwm = np.round(pwm_from_speed(w_cmd, P.map_fwd, P.map_rev, P.reversible, P.pwm_min, P.pwm_max))
        O.pwm[:] = pwm
        O.w_applied[:] = speed_from_pwm(pwm, P.map_fwd, P.map_rev, P.reversible, P.pwm_min, P.pwm_max)
    elif S.heading_reduced and P.alloc_method[active] == ALLOC_CLIP:  # yaw last: the nominal mode's WLS
        allocate_pulses(P, S, O, u, active, True, P.hessian_prio, P.wls_weights_prio)
    else:
        allocate_pulses(P, S, O, u, active, P.alloc_method[active] == ALLOC_WLS, P.hessian[active], P.wls_weights[active])

    # 4: ESC model and observer propagation with the input the vehicle receives
    if P.actuator_model:
        f_bar = mean_force(S.w_model, O.w_applied, P.esc_k1, P.esc_k2, P.c_fwd, P.c_rev)
    else:
        f_bar = force_from_speed(O.w_applied, P.c_fwd, P.c_rev)
    S.w_model[:] = advance(S.w_model, O.w_applied, P.esc_decay)
    if P.trim_gain > 0.0:
        # The ESC low-passes rotor speed while force goes with its square, so a noisy
        # command delivers less mean thrust than it asks for (the hover "sags"). The model
        # knows what it delivers: integrate the shortfall slowly and ask for it back.
        delivered = 0.0
        for j in range(n):
            delivered += P.effectiveness[active, 0, j] * f_bar[j]
        trim = S.trim + P.trim_gain * (O.thrust_ref[active] - delivered)
        S.trim = min(P.trim_limit, max(-P.trim_limit, trim))
    for k in range(K):
        u_bar = np.zeros(4)
        for i in range(4):
            for j in range(n):
                u_bar[i] += P.effectiveness[k, i, j] * f_bar[j]
        phi_t = translational_known_part(u_bar[0], P.mass, eta, P.gravity)
        eta2 = S.Xr[k, :, 1] + O.eta_r_dot[k]
        phi_r = rotational_known_part(eta, eta2, u_bar[1:], P.inertia)
        ehgo.propagate(S.Xt[k], phi_t, P.Phi_t, P.Gamma_t)
        if P.dist_filter:
            ehgo.propagate(S.sig_f[k], np.zeros(3), P.Phi_ff, P.Gamma_ff)
        ehgo.propagate(S.Xr[k], phi_r, P.Phi_r, P.Gamma_r)
        if k == active:  # the absolute chain runs on the active model's known part
            S.tau_known[:] = u_bar[1:]
            phi_a = rotational_known_part(eta, S.Xa[:, 1].copy(), u_bar[1:], P.inertia)
            ehgo.propagate(S.Xa, phi_a, P.Phi_r, P.Gamma_r)


def _relaxed_hover_designs(vehicle: Vehicle, configs: list, period_s: float, enabled: bool) -> dict:
    """Per mode, the gain-scheduled relaxed-hover LQR (companion.control.relaxed_hover_lqr,
    `SCHEDULE` fractions of the mode's spin rate) of the modes that must spin
    (`spin_rate_rad_s` != 0), from the vehicle file's mixer, inertia, thrust coefficient and
    ESC; zeros (and `rh_on` 0) for the others."""
    K, n, G = len(configs), vehicle.n_rotors, len(relaxed_hover_lqr.SCHEDULE)
    out = dict(rh_on=np.zeros(K, dtype=np.int64), rh_spin=np.zeros((K, G)), rh_gain=np.zeros((K, G, n, 7 + n)),
               rh_n_bar=np.zeros((K, G, 3)), rh_basis=np.zeros((K, G, 3, 2)), rh_omega_bar=np.zeros((K, G, 3)),
               rh_w_bar=np.zeros((K, G, n)), rh_running=np.zeros((K, n)), rh_w_max=vehicle.esc.max_speed,
               rh_margin=np.zeros(K))
    for k, c in enumerate(configs):
        if not (enabled and c.spin_rate_rad_s):
            continue
        for g, h in enumerate(relaxed_hover_lqr.schedule(
                vehicle.mixer, (c.f_max > 0.0).astype(float), vehicle.thrust_coeff_fwd, vehicle.inertia.astype(float),
                vehicle.mass_kg, GRAVITY, vehicle.esc.time_constant_s, period_s, vehicle.esc.max_speed, c.spin_rate_rad_s)):
            out["rh_spin"][k, g] = abs(h.spin)
            out["rh_gain"][k, g], out["rh_n_bar"][k, g], out["rh_basis"][k, g] = h.gain, h.n_bar, h.basis
            out["rh_omega_bar"][k, g], out["rh_w_bar"][k, g] = h.omega_bar, h.w_bar
            out["rh_running"][k] = h.running
        out["rh_on"][k] = 1
        out["rh_margin"][k] = relaxed_hover_lqr.SCHEDULE_MARGIN * abs(c.spin_rate_rad_s)
    return out


@dataclass(frozen=True)
class ControllerOptions:
    """Choices a scenario or a user makes on top of the vehicle file."""

    discretisation: ehgo.Discretisation = "exact"
    actuator_model: bool = True  # Remark 2.1 switch
    use_disturbance_estimates: bool = True
    rate_hz: float | None = None  # default: the vehicle's control rate
    modes: tuple[int, ...] = (0,)  # failure modes of the family; (0,) = single model
    recovery: str = "auto"  # reconfiguration of the failure modes (companion.fault.recovery)
    wls_lambda: float = 1.0e4
    yaw_track_w: float = 4.0  # rad/s: how fast a yaw-free mode's yaw reference follows the yaw
    reduced_attitude: bool = True  # a yaw-free mode flies the thrust direction on S^2 (reduced_attitude)
    heading_law: str = "euler"  # "reduced": modes that keep yaw fly the thrust direction plus a heading loop
    attitude: str = "euler"  # "geometric": the attitude on SO(3) (companion.control.geometric_controller)
    relaxed_hover_lqr: bool = True  # a mode that must spin flies the LQR about its relaxed hover (relaxed_hover_lqr)


class FlightController:
    """The pure controller with its state: arrays in, arrays out, no clock, no I/O.

    `step()` runs one tick; the caller supplies the measurement, the reference sample
    and (implicitly, by calling once a period) the clock.
    """

    def __init__(self, vehicle: Vehicle, options: ControllerOptions = ControllerOptions()) -> None:
        self.vehicle = vehicle
        self.options = options
        rate = options.rate_hz or vehicle.control.rate_hz
        self.period_s = 1.0 / rate
        obs = vehicle.observer
        tr, rt = obs.translation, obs.rotation
        self.trans_design = ehgo.design_chain(tr.alpha, tr.eps, self.period_s, 2, options.discretisation)
        self.rot_design = ehgo.design_chain(rt.alpha, rt.eps, self.period_s, 2, options.discretisation)
        # sigma_rho^ -> [sigma_f, sigma_f'] and varsigma_xi^ -> [varsigma_f, .]: s^2 + 2 s / tau + 1 / tau^2
        # (critically damped, exact on a ramp); tau 0 = off (the designs are then unused)
        dist_filter_s = vehicle.control.disturbance_filter_s
        rot_filter_s = vehicle.control.rotation_disturbance_filter_s
        self.dist_design = ehgo.design_chain(DISTURBANCE_FILTER_ALPHA, dist_filter_s or 1.0, self.period_s, 1,
                                             options.discretisation)
        self.rdist_design = ehgo.design_chain(DISTURBANCE_FILTER_ALPHA, rot_filter_s or 1.0, self.period_s, 1,
                                              options.discretisation)
        rho_t, rho_r = len(tr.alpha), len(rt.alpha)
        n = vehicle.n_rotors
        modes = tuple(options.modes)
        K = len(modes)
        effectiveness = np.array([allocation.mode_effectiveness(vehicle.mixer, m) for m in modes])
        pinv = np.array([allocation.mode_inverse(vehicle.mixer, m) for m in modes])
        configs = [mode_config(vehicle, m, options.recovery, options.heading_law == "reduced") for m in modes]
        w_v = np.array([c.weights for c in configs])
        hessian = np.array([allocation.wls_problem(B, w, options.wls_lambda) for B, w in zip(effectiveness, w_v)])
        P_xi = [lyapunov_blocks(b1, b2) for b1, b2 in ((vehicle.control.beta[0], vehicle.control.beta[1]),) * 2
                + ((vehicle.control.beta_yaw[0], vehicle.control.beta_yaw[1]),)]
        esc = EscDiscretisation(self.period_s, vehicle.esc.time_constant_s)
        sat_t = np.full(rho_t, 1e9)
        sat_t[1] = obs.sat_velocity
        sat_t[2:] = obs.sat_translational_disturbance
        sat_r = np.full(rho_r, 1e9)
        sat_r[0] = obs.sat_attitude_error
        sat_r[1] = obs.sat_attitude_rate
        sat_r[2:] = obs.sat_rotational_disturbance
        c = vehicle.control
        # the nominal mode's allocation once heading comes second (the kernel's yaw_excess switch)
        w_prio = np.array([1.0, 1.0, 1.0, YAW_PRIORITY * vehicle.arm_length_m / vehicle.drag_ratio_m])
        yaw_all = yaw_range(vehicle.mixer, np.full(n, vehicle.min_force_n), np.full(n, vehicle.max_force_n),
                            vehicle.mass_kg * GRAVITY)
        yaw_excess_limit = 0.0
        if options.heading_law == "euler" and yaw_all.feasible:
            yaw_excess_limit = YAW_EXCESS_FRACTION * min(-yaw_all.tau_min, yaw_all.tau_max) / vehicle.inertia[2]
        rh = _relaxed_hover_designs(vehicle, configs, self.period_s, options.relaxed_hover_lqr)
        self.modes = modes
        self.params = Record(
            mass=vehicle.mass_kg, gravity=GRAVITY, inertia=vehicle.inertia.astype(float),
            beta1=np.array([c.beta[0], c.beta[0], c.beta_yaw[0]]), beta2=np.array([c.beta[1], c.beta[1], c.beta_yaw[1]]),
            gamma1=c.gamma[0], gamma2=c.gamma[1], max_tilt=c.max_tilt_rad,
            Phi_t=self.trans_design.Phi, Gamma_t=self.trans_design.Gamma, Lc_t=self.trans_design.Lc,
            Phi_r=self.rot_design.Phi, Gamma_r=self.rot_design.Gamma, Lc_r=self.rot_design.Lc,
            sat_t=sat_t, sat_r=sat_r, position_bound=obs.position_bound_m,
            effectiveness=effectiveness, pinv=pinv, hessian=hessian,
            f_min=np.array([c.f_min for c in configs]), f_max=np.array([c.f_max for c in configs]),
            alloc_method=np.array([c.method for c in configs], dtype=np.int64), wls_weights=w_v,
            # (numba records cannot hold boolean arrays: 0/1 integers)
            wls_lambda=options.wls_lambda, yaw_free=np.array([c.yaw_free for c in configs], dtype=np.int64),
            yaw_track_w=options.yaw_track_w, period=self.period_s, reduced_attitude=options.reduced_attitude,
            reduced_heading=np.array([int(options.heading_law == "reduced" and not c.yaw_free) for c in configs], dtype=np.int64),
            tied_yaw=np.array([c.tied_yaw for c in configs]), spin_target=np.array([c.spin_rate_rad_s for c in configs]),
            spin_rate_gain=SPIN_RATE_GAIN, yaw_excess_limit=yaw_excess_limit,
            hessian_prio=allocation.wls_problem(effectiveness[0], w_prio, options.wls_lambda), wls_weights_prio=w_prio,
            hold_thrust_max=np.array([c.hold_thrust_max_n for c in configs]),
            spin_band=np.array([0.2 * abs(c.spin_rate_rad_s) if c.spin_rate_rad_s else SPIN_BAND_RAD_S for c in configs]),
            p11=np.array([p[0] for p in P_xi]), p12=np.array([p[1] for p in P_xi]), p22=np.array([p[2] for p in P_xi]),
            c_fwd=vehicle.thrust_coeff_fwd, c_rev=max(vehicle.thrust_coeff_rev, 1e-12),
            esc_decay=esc.decay, esc_k1=esc.k1, esc_k2=esc.k2,
            map_fwd=vehicle.esc.map_fwd, map_rev=vehicle.esc.map_rev, reversible=vehicle.esc.reversible,
            pwm_min=vehicle.esc.pwm_min_us, pwm_max=vehicle.esc.pwm_max_us,
            actuator_model=options.actuator_model, use_disturbance=options.use_disturbance_estimates,
            trim_gain=self.period_s / c.thrust_trim_s if c.thrust_trim_s > 0 else 0.0,
            trim_limit=0.1 * vehicle.mass_kg * GRAVITY,
            dist_filter=dist_filter_s > 0, Phi_ff=self.dist_design.Phi, Gamma_ff=self.dist_design.Gamma,
            Lc_ff=self.dist_design.Lc,
            rot_filter=rot_filter_s > 0, Phi_rd=self.rdist_design.Phi, Gamma_rd=self.rdist_design.Gamma,
            Lc_rd=self.rdist_design.Lc, innovation_gain=innovation_gain(self.trans_design),
            filter_noise=np.array(vehicle.control.disturbance_filter_noise_m, float), noise_rate=self.period_s / NOISE_WINDOW_S,
            actuator_lead=vehicle.control.actuator_lead,
            **rh,
        )
        self.state = Record(
            Xt=np.zeros((K, 3, rho_t)), Xr=np.zeros((K, 3, rho_r)), w_model=np.zeros(n),
            f_alloc=np.zeros(n), working=np.zeros(n, dtype=np.int64), trim=0.0,
            yaw_track=np.zeros((K, 2)), xi_prev=np.zeros((3, 2)), Xa=np.zeros((3, rho_r)),
            R_prev=np.eye(3), omega_sr=np.zeros(3), tau_known=np.zeros(3), rates_valid=False,
            yaw_excess=0.0, heading_reduced=False, rh_zeta=0.0,
            sig_f=np.zeros((K, 3, 2)), vs_f=np.zeros((3, 2)), innovation_ms=0.0,
        )
        self.output = Record(
            eta_r=np.zeros((K, 3)), eta_r_dot=np.zeros((K, 3)), thrust_ref=np.zeros(K), torque=np.zeros(3),
            f_t=np.zeros((K, 3)), f_t_dot=np.zeros((K, 3)), spin_rate=0.0, tilt_error=0.0,
            forces=np.zeros(n), w_cmd=np.zeros(n), pwm=np.zeros(n), w_applied=np.zeros(n), wls_iterations=0,
            detector_stat=0.0, vdot=0.0, xi_norm_sq=0.0, sigma_abs=np.zeros(3), sigma_norms=np.zeros(K), signatures=np.zeros((n, 3)),
        )
        self.active = 0
        self._no_position = np.zeros(3)

    def reset(self, position: np.ndarray, velocity: np.ndarray, rotor_speeds: np.ndarray, yaw: float = 0.0) -> None:
        """Start the observers at a known state (e.g. hover) and the ESC model at the speeds
        the rotors actually have (spec 5.4: not at 0 when starting in flight)."""
        S = self.state
        self.active = 0
        S.yaw_track[:, 0] = yaw
        S.yaw_track[:, 1] = 0.0
        S.xi_prev[:] = 0.0
        S.Xa[:] = 0.0
        S.Xa[2, 0] = yaw
        self.state.set("rates_valid", False)
        self.state.set("yaw_excess", 0.0)
        self.state.set("heading_reduced", False)
        self.state.set("rh_zeta", 0.0)
        S.Xt[:] = 0.0
        S.Xt[:, :, 0] = position
        S.Xt[:, :, 1] = velocity
        S.Xr[:] = 0.0
        S.sig_f[:] = 0.0
        S.vs_f[:] = 0.0
        self.state.set("innovation_ms", 0.0)
        S.w_model[:] = rotor_speeds
        S.f_alloc[:] = force_from_speed(np.asarray(rotor_speeds, float), self.params.c_fwd, self.params.c_rev)
        S.working[:] = 0
        self.state.set("trim", 0.0)

    def set_tilt_limit(self, tilt_rad: float | None) -> None:
        """Bound the reference tilt from the next tick on (rad; None: the vehicle file's
        `max_tilt_deg` again). `limit_tilt` shortens the horizontal part of f_t and keeps the
        vertical part: a landing's final descent flies level enough to touch down flat."""
        limit = self.vehicle.control.max_tilt_rad if tilt_rad is None else min(tilt_rad, self.vehicle.control.max_tilt_rad)
        if limit != self.params.max_tilt:
            self.params.set("max_tilt", limit)

    def switch_to(self, mode: int) -> None:
        """Make the controller of failure mode `mode` the active one (no switching back:
        assumption 3.2). Its observers have run on the applied input all along."""
        self.active = self.modes.index(mode)
        self.state.working[:] = 0
        self.state.f_alloc[:] = np.clip(self.output.forces, self.params.f_min[self.active], self.params.f_max[self.active])

    @property
    def heading_reduced(self) -> bool:
        """Heading comes second: the vehicle file's `attitude_law = "reduced"`, or a yaw
        disturbance beyond what every rotor together answers (`YAW_EXCESS_FRACTION`)."""
        return self.options.heading_law == "reduced" or bool(self.state.heading_reduced)

    @property
    def mode(self) -> int:
        return self.modes[self.active]

    def step(self, position: np.ndarray | None, eta: np.ndarray, ref: np.ndarray, psi_r: float, psi_r_dot: float,
             quaternion: np.ndarray | None = None) -> Record:
        """One tick. `position` is this tick's new mocap sample, or None when there is none
        (the translational observers then only predict); `ref` is the (5, 3) reference
        sample; `quaternion` is for the geometric mode (unused here). Returns the (reused)
        output record."""
        has_position = position is not None
        control_tick(self.params.array, self.state.array, self.output.array, self.active,
                     position if has_position else self._no_position, has_position, eta, ref, psi_r, psi_r_dot)
        return self.output

    # -- accessors (companion.control.interface.Controller) ------------------------------
    @property
    def position_estimate(self) -> np.ndarray:
        return self.state.Xt[self.active, :, 0].copy()

    @property
    def velocity_estimate(self) -> np.ndarray:
        return self.state.Xt[self.active, :, 1].copy()

    @property
    def translational_states(self) -> np.ndarray:
        return self.state.Xt[self.active].copy()

    @property
    def rotational_states(self) -> np.ndarray:
        return self.state.Xr[self.active].copy()

    @property
    def translational_disturbance(self) -> np.ndarray:
        return self.state.Xt[self.active, :, 2].copy()

    @property
    def rotational_disturbance(self) -> np.ndarray:
        return self.state.Xr[self.active, :, 2].copy()

    @property
    def flown_rotational_disturbance(self) -> np.ndarray:
        # with heading second (the reduced law, or a yaw excess) yaw may be far from its
        # reference: the absolute attitude chain's estimate, not the error chain's
        return self.state.Xa[:, 2].copy() if self.heading_reduced else self.rotational_disturbance

    @property
    def acceleration_command(self) -> tuple[np.ndarray, np.ndarray]:
        return self.output.f_t[self.active].copy(), self.output.f_t_dot[self.active].copy()

    @property
    def attitude_reference(self) -> tuple[np.ndarray, np.ndarray]:
        return self.output.eta_r[self.active].copy(), self.output.eta_r_dot[self.active].copy()

    @property
    def thrust_reference(self) -> float:
        return float(self.output.thrust_ref[self.active])

    @property
    def thrust_command(self) -> float:
        return float(self.output.thrust_ref[self.active] + self.state.trim)

    @property
    def yaw_free(self) -> bool:
        return bool(self.params.yaw_free[self.active])

    @property
    def rotor_speeds_model(self) -> np.ndarray:
        return self.state.w_model.copy()

    @property
    def rotor_forces_model(self) -> np.ndarray:
        return force_from_speed(self.state.w_model.copy(), self.params.c_fwd, self.params.c_rev)

    def take_over_from(self, other: "FlightController") -> None:
        """Continue from `other`'s translational estimates (of its active model, in every
        model here), modelled rotor speeds, allocated forces and thrust trim."""
        S, O = self.state, other.state
        S.Xt[:] = O.Xt[other.active]
        S.w_model[:] = O.w_model
        S.f_alloc[:] = O.f_alloc
        S.set("trim", float(O.trim))
