"""One control tick: EHGO family -> feedback linearization -> allocation -> ESC map.

This module composes the pure pieces into the per-tick computation of docs/equations.md §5.2-5.5 and §7
and does no I/O. Each law is a module of its own, with the fields of the params record it
reads built and documented beside it: the observers `ehgo`; the translational law
`position_control` and the rotational one `attitude_control` (Euler) or
`reduced_attitude` (the thrust direction on S^2) with `heading_control` (a heading loop
on top of it), `spin_regulation` and `relaxed_hover_lqr` (a mode that spins), `yaw_tracker`
(the yaw reference of a mode that gives yaw up) and `yaw_excess` (when heading comes
second); `tilt_error`; the noise level of the measurements `noise_level`; the steps from
the wrench to the rotors `actuation` (allocation, whole-microsecond pulses, ESC model)
with `thrust_trim`; the failure-detection signals `detector_signals`.

The observers form a family of K models (K = 1 for the plain controller; K = n + 1 for
failure detection, docs/equations.md §7). Model k assumes failure mode `modes[k]` (0 nominal, j = rotor j
produces no force): its known parts use `M F(i) f(w^)`. Every model runs its observer and
translational law every tick (its rotational observer measures `eta - eta_r^(k)`, so it
needs its own attitude reference); only the active model's attitude law and allocation
produce the command. All models are updated with the input actually applied.

Order within a tick k (measurement at t_k), one step function each:
 1. per model, `_translational_step`: the translational observer corrected with the
    measured position (if a new mocap sample came since the last tick; otherwise it only
    predicts; the active model's innovations feed the noise level), the acceleration
    command f_t and its rate;
 2. per model, `_attitude_reference_step`: the attitude reference eta_r and thrust u_fd,
    the analytic reference rate eta_r'bar; `_rotational_observer_step`: the rotational
    observer corrected with `wrap(eta - eta_r)` (and a yaw-free model's yaw tracker);
    then `_absolute_chain_step` (the absolute-attitude chain and the yaw-excess filter)
    and `detector_signals`;
 3. active model: `_body_rates`, the wrench (`_reduced_attitude_wrench` or
    `_euler_wrench`), then the rotors: `_relaxed_hover_step` (a mode that spins) or
    `allocate_pulses` (allocation, rotor speeds, PWM rounded to whole microseconds as the
    ESC receives it, and the speed the ESC will settle at for that pulse);
 4. `esc_step`: the companion's ESC model advanced over the tick; `trim_step`: the thrust
    trim; `_propagate_observers`: every observer propagated with the mean force over the
    tick (or, with the actuator model off, with the commanded speeds as if the rotors
    followed instantly: Remark 2.1).
Besides, for failure detection (docs/equations.md §7, `companion.fault.detector`): the nominal model's Lyapunov
statistic, an absolute-attitude chain whose disturbance estimate is free of the attitude
reference, each rotor's loss signature, and `|varsigma^(i)|` per model. Failure modes
allocate as `recovery` configures them (WLS with bounds, yaw given up in "yaw-free").

Frames and units: positions m NED, angles rad (Z-Y-X Euler), forces N, torques N m FRD,
rotor speeds rad/s, pulses us.
"""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from companion.control.actuation import (ALLOC_CLIP, ALLOC_WLS, actuation_params, allocate_pulses, allocation_params,
                                         esc_step, pulses, trim_step)
from companion.control.attitude_control import attitude_gains, torque_command
from companion.control.detector_signals import detector_params, detector_signals
from companion.control.heading_control import heading_torque
from companion.control.position_control import (
    acceleration_command,
    acceleration_command_rate,
    attitude_reference,
    attitude_reference_rate,
    limit_tilt,
    translational_gains,
    MIN_THRUST_FRACTION,
)
from companion.control.reduced_attitude import reduced_attitude_command
from companion.control.relaxed_hover_lqr import relaxed_hover_params, relaxed_hover_speeds, scheduled_design
from companion.control.spin_regulation import spin_params, spin_torque
from companion.control.thrust_trim import delivered_thrust, trim_params
from companion.control.tilt_error import tilt_error
from companion.control.yaw_excess import filtered_yaw_excess, yaw_excess_params
from companion.control.yaw_tracker import track_yaw, yaw_tracker_params
from companion.estimation import ehgo
from companion.estimation.noise_level import filter_weight, innovation_mean_square, noise_params
from companion.estimation.spin_rates import rotation_log_rate, update_spin_rates
from companion.fault.recovery import mode_config
from companion.models.dynamics import rotational_known_part, translational_known_part
from companion.models.rotation import body_rate_matrix, matvec3, rotation_from_euler, thrust_axis, wrap_angle
from companion.models.rotor import force_from_speed
from companion._kernels.jit import kernel, kernel_step
from companion._kernels.record import Record
from companion.config.vehicle import Vehicle

__all__ = ["ALLOC_CLIP", "ALLOC_WLS", "ControllerOptions", "FlightController", "control_tick"]

SPIN_RATE_GAIN = 0.3  # SR-3's correction gain (companion.estimation.spin_rates)
DISTURBANCE_FILTER_ALPHA = (2.0, 1.0)  # the band-limited disturbance chains: (s + 1/tau)^2, control.*disturbance_filter_s


# The tick's arguments are three records (see `companion._kernels.record`): `params`,
# everything fixed between ticks, whose fields each law's module builds and documents
# (module docstring) and this module's `_observer_params`, `_family_params`,
# `_tick_params`; `state`, what a tick updates, and `output`, what a tick produced, both
# built and documented in `FlightController.__init__`.


def _observer_params(vehicle: Vehicle, trans: ehgo.ChainDesign, rot: ehgo.ChainDesign, dist: ehgo.ChainDesign,
                     rdist: ehgo.ChainDesign) -> dict:
    """The observers' fields of the params record:
      Phi_t, Gamma_t, Lc_t   the translational chains' design (rho_t states per axis)
      Phi_r, Gamma_r, Lc_r   the rotational (and absolute-attitude) chains' (rho_r)
      sat_t (rho_t,), sat_r (rho_r,)  saturation bounds of the estimates (docs/equations.md §5.3; 1e9:
                             none), position_bound (m) of the tanh bound on the position
      dist_filter, Phi_ff, Gamma_ff, Lc_ff   the band-limited sigma_rho^ feed-forward
                             (`[control] disturbance_filter_s`; 0 = off, the design unused)
      rot_filter, Phi_rd, Gamma_rd, Lc_rd    the same for varsigma_xi^
                             (`rotation_disturbance_filter_s`)"""
    obs = vehicle.observer
    sat_t = np.full(len(obs.translation.alpha), 1e9)
    sat_t[1] = obs.sat_velocity
    sat_t[2:] = obs.sat_translational_disturbance
    sat_r = np.full(len(obs.rotation.alpha), 1e9)
    sat_r[0] = obs.sat_attitude_error
    sat_r[1] = obs.sat_attitude_rate
    sat_r[2:] = obs.sat_rotational_disturbance
    c = vehicle.control
    return dict(
        Phi_t=trans.Phi, Gamma_t=trans.Gamma, Lc_t=trans.Lc, Phi_r=rot.Phi, Gamma_r=rot.Gamma, Lc_r=rot.Lc,
        sat_t=sat_t, sat_r=sat_r, position_bound=obs.position_bound_m,
        dist_filter=c.disturbance_filter_s > 0, Phi_ff=dist.Phi, Gamma_ff=dist.Gamma, Lc_ff=dist.Lc,
        rot_filter=c.rotation_disturbance_filter_s > 0, Phi_rd=rdist.Phi, Gamma_rd=rdist.Gamma, Lc_rd=rdist.Lc)


def _family_params(options: ControllerOptions, configs: list) -> dict:
    """Which attitude law each model flies (0/1 integers: numba records hold no boolean
    arrays):
      yaw_free (K,)          the mode gives yaw up (rotor-loss recovery)
      reduced_heading (K,)   the mode keeps yaw but flies the thrust direction plus the
                             heading loop (`heading_law = "reduced"`)
      reduced_attitude       a yaw-free mode flies the thrust direction on S^2
      hold_thrust_max (K,)   N, relaxed hover: thrust kept along a tilted axis up to this"""
    return dict(
        yaw_free=np.array([c.yaw_free for c in configs], dtype=np.int64),
        reduced_heading=np.array([int(options.heading_law == "reduced" and not c.yaw_free) for c in configs],
                                 dtype=np.int64),
        reduced_attitude=options.reduced_attitude, hold_thrust_max=np.array([c.hold_thrust_max_n for c in configs]))


def _tick_params(options: ControllerOptions, period_s: float) -> dict:
    """period (s) of the tick; use_disturbance (the estimates enter the laws);
    spin_rate_gain (`companion.estimation.spin_rates`, SR-3)."""
    return dict(period=period_s, use_disturbance=options.use_disturbance_estimates, spin_rate_gain=SPIN_RATE_GAIN)


@kernel
def _saturated_block(X: np.ndarray, bounds: np.ndarray, position_bound: float, use_position_bound: bool):
    """Saturated copies of the first three states of a (3, rho) block (docs/equations.md §5.3)."""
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


@kernel_step
def reference_error_block(P, X: np.ndarray, ref: np.ndarray):
    """`rho1, rho2, sigma_rho, sigma_rho'`: the saturated estimates of a translational
    chain X (3, rho_t) relative to the reference sample `ref` (position, velocity rows).
    Shared by the Euler and the geometric ticks."""
    rel = X.copy()
    for a in range(3):
        rel[a, 0] -= ref[0, a]
        rel[a, 1] -= ref[1, a]
    return _saturated_block(rel, P.sat_t, P.position_bound, True)


@kernel_step
def _translational_step(P, S, O, k: int, active: int, p_meas: np.ndarray, has_position: bool, eta: np.ndarray,
                        ref: np.ndarray, f_now: np.ndarray, ff_weight: float, dist: float):
    """Step 1 for model k: observer correction, `f_t` (tilt-limited) and `f_t'` (written
    to `O.f_t[k]`, `O.f_t_dot[k]` and returned)."""
    if has_position:  # no new mocap sample this tick: the observer only predicts
        if k == active and (P.dist_filter or P.rot_filter):
            S.innovation_ms = innovation_mean_square(S.innovation_ms, p_meas, S.Xt[k, :, 0], P.noise_rate)
        ehgo.correct(S.Xt[k], p_meas, P.Lc_t)
    rho1, rho2, sig, sig_rate = reference_error_block(P, S.Xt[k], ref)
    if P.dist_filter:
        # the feed-forward takes sigma_rho^ through a slower ramp-tracking chain: the
        # observer's bandwidth is there for the state; a disturbance is slow, and at 1 mm
        # mocap noise the raw estimate swings the thrust direction by degrees (docs/equations.md §5.6)
        ehgo.correct(S.sig_f[k], sig, P.Lc_ff)
        sig = sig + ff_weight * (S.sig_f[k, :, 0] - sig)
        sig_rate = sig_rate + ff_weight * (S.sig_f[k, :, 1] - sig_rate)
    f_t = acceleration_command(rho1, rho2, dist * sig, ref[2], P.gamma1, P.gamma2, P.gravity)
    f_t = limit_tilt(f_t, P.max_tilt, P.gravity)
    thrust_now = delivered_thrust(P.effectiveness[k], f_now)
    acc_model = translational_known_part(thrust_now, P.mass, eta, P.gravity) + dist * sig
    f_t_dot = acceleration_command_rate(rho2, acc_model, ref[2], ref[3], dist * sig_rate, P.gamma1, P.gamma2)
    O.f_t[k] = f_t
    O.f_t_dot[k] = f_t_dot
    return f_t, f_t_dot


@kernel_step
def _attitude_reference_step(P, S, O, k: int, eta: np.ndarray, f_t: np.ndarray, f_t_dot: np.ndarray, psi_r: float,
                             psi_r_dot: float) -> None:
    """Step 2 for model k: `O.eta_r[k]`, `O.eta_r_dot[k]` and `O.thrust_ref[k]` from `f_t`."""
    if P.yaw_free[k]:
        # Yaw is given up (recovery): the attitude reference is built around the actual
        # heading, and the yaw "reference" only follows the measured yaw smoothly
        # (`yaw_tracker`) so the yaw chain keeps estimating the yaw rate.
        psi_k, psi_dot_k = S.yaw_track[k, 0], S.yaw_track[k, 1]
        heading, heading_rate = eta[2], S.Xr[k, 2, 1] + psi_dot_k
    else:
        psi_k, psi_dot_k = psi_r, psi_r_dot
        heading, heading_rate = psi_r, psi_r_dot
    att = attitude_reference(f_t, heading, P.mass)
    rates = attitude_reference_rate(f_t, f_t_dot, heading, heading_rate)
    rates[2] = psi_dot_k
    O.eta_r[k, 0] = att[0]
    O.eta_r[k, 1] = att[1]
    O.eta_r[k, 2] = psi_k
    O.thrust_ref[k] = att[2]
    O.eta_r_dot[k] = rates


@kernel_step
def _rotational_observer_step(P, S, O, k: int, eta: np.ndarray) -> None:
    """Step 2 for model k: the rotational chain corrected with `wrap(eta - eta_r)`,
    `O.sigma_norms[k]`, and a yaw-free model's yaw tracker advanced."""
    xi_meas = np.empty(3)
    for a in range(3):
        xi_meas[a] = wrap_angle(eta[a] - O.eta_r[k, a])
    ehgo.correct(S.Xr[k], xi_meas, P.Lc_r)
    O.sigma_norms[k] = np.sqrt(np.sum(S.Xr[k, :, 2] ** 2))
    if P.yaw_free[k]:
        track_yaw(S.yaw_track[k], eta[2], P.yaw_track_frequency, P.period)


@kernel_step
def _absolute_chain_step(P, S, O, eta: np.ndarray) -> None:
    """Step 2, nominal model: the absolute-attitude chain (failure detection) measures eta
    itself, so its disturbance estimate is free of the attitude reference and of position
    noise; its yaw disturbance feeds the yaw-excess filter."""
    innov = np.empty(3)
    for a in range(3):
        innov[a] = S.Xa[a, 0] + wrap_angle(eta[a] - S.Xa[a, 0])
    ehgo.correct(S.Xa, innov, P.Lc_r)
    S.Xa[2, 0] = wrap_angle(S.Xa[2, 0])
    if P.yaw_excess_limit > 0.0 and not S.heading_reduced:
        # beyond what the rotors answer even with none lost, heading comes second (`yaw_excess`)
        S.yaw_excess = filtered_yaw_excess(S.yaw_excess, S.Xa[2, 2], P.yaw_excess_rate)
        if S.yaw_excess > P.yaw_excess_limit:
            S.heading_reduced = True
    O.sigma_abs[:] = S.Xa[:, 2]


@kernel_step
def _body_rates(P, S, O, active: int, eta: np.ndarray, R: np.ndarray):
    """Step 3: `(omega^, W)`, the body rates (rad/s) the active model's law flies on and the
    Euler-rate -> body-rate matrix W at eta: from the absolute chain (Omega = W eta'), or
    for a mode that spins from the rates on SO(3) (`companion.estimation.spin_rates`),
    which are updated every tick so they have converged when such a mode takes over."""
    Wb = body_rate_matrix(eta[0], eta[1])
    omega_hat = matvec3(Wb, S.Xa[:, 1])
    if S.rates_valid:
        update_spin_rates(S.omega_sr, rotation_log_rate(S.R_prev, R, P.period), S.tau_known, P.inertia, P.period,
                          P.spin_rate_gain)
    else:
        S.omega_sr[:] = omega_hat
        S.rates_valid = True
    S.R_prev[:] = R
    if P.spin_target[active] != 0.0:
        omega_hat = S.omega_sr.copy()
    O.spin_rate = omega_hat[2]
    return omega_hat, Wb


@kernel_step
def _reduced_attitude_wrench(P, S, O, active: int, eta: np.ndarray, R: np.ndarray, Wb: np.ndarray,
                             omega_hat: np.ndarray, psi_r: float, psi_r_dot: float, dist: float) -> np.ndarray:
    """Step 3, yaw given up or second: the wrench [u N, tau N m] of the thrust direction on
    S^2 (`reduced_attitude`) from R and the absolute chain's rates and disturbance,
    sigma_b = W sigma_eta, with the heading loop on top where yaw is kept."""
    sig_eta = np.empty(3)
    for a in range(3):
        sig_eta[a] = ehgo.saturate(S.Xa[a, 2], P.sat_r[2])
    sigma_b = matvec3(Wb, sig_eta)
    if P.spin_target[active] != 0.0:
        sigma_b[:] = 0.0
    tau_s = spin_torque(P.tied_yaw[active], P.spin_target[active], P.spin_band[active], P.mass, P.inertia, omega_hat,
                        O.f_t[active])
    ra = reduced_attitude_command(R, omega_hat, O.f_t[active], O.f_t_dot[active], dist * sigma_b,
                                  P.inertia, P.mass, P.beta1[0] / P.beta2[0], P.beta2[0],
                                  MIN_THRUST_FRACTION * P.mass * P.gravity, tau_s, P.hold_thrust_max[active])
    u = np.empty(4)
    u[1:] = ra[:3]
    if not P.yaw_free[active]:
        u[3] = heading_torque(psi_r, psi_r_dot, eta[2], omega_hat, dist * sigma_b[2], P.inertia, P.beta1[2],
                              P.beta2[2])
    O.tilt_error = ra[4]
    u[0] = ra[3] + S.trim
    O.thrust_ref[active] = ra[3]
    return u


@kernel_step
def _euler_wrench(P, S, O, active: int, eta: np.ndarray, ff_weight: float, dist: float) -> np.ndarray:
    """Step 3, the Euler law: the wrench [u N, tau N m] of model `active` from its
    rotational chain (`attitude_control`)."""
    xi1, xi2, vs, _ = _saturated_block(S.Xr[active], P.sat_r, 0.0, False)
    if P.rot_filter:
        # the same for varsigma_xi^: it holds -eta_r'' differentiated from a reference that
        # carries the position noise, and cancelled at the chain's bandwidth it made the
        # body chase that noise (3x the reference's jitter at 1 mm, docs/deck-landing.md 4)
        ehgo.correct(S.vs_f, vs, P.Lc_rd)
        vs = vs + ff_weight * (S.vs_f[:, 0] - vs)
        ehgo.propagate(S.vs_f, np.zeros(3), P.Phi_rd, P.Gamma_rd)
    if P.yaw_free[active]:
        # No yaw demand: the yaw acceleration is whatever the tied yaw torque makes it, and
        # a fictitious demand would leak into roll and pitch through W (by sin(theta) ...).
        xi1[2] = xi2[2] = vs[2] = 0.0
    u = np.empty(4)
    u[1:] = torque_command(xi1, xi2, dist * vs, eta, O.eta_r_dot[active], P.inertia, P.beta1, P.beta2)
    O.tilt_error = tilt_error(O.f_t[active], thrust_axis(eta[0], eta[1], eta[2]))
    u[0] = O.thrust_ref[active] + S.trim
    return u


@kernel_step
def _relaxed_hover_step(P, S, O, active: int, R: np.ndarray, omega_hat: np.ndarray) -> None:
    """Step 3, a mode that must spin: the LQR about its relaxed hover commands the rotor
    speeds (`relaxed_hover_lqr`, RH-4), then `pulses`. Its vertical speed error is the
    translational law's vertical demand, -(f_t,z + g) / gamma2 = e_v + (gamma1 / gamma2) e_z
    + sigma_z / gamma2 (disturbance estimate included), and its integral takes out what the
    linearisation gets wrong off the design spin (without it: hovering 1 cm over the ground)."""
    v_err = -(O.f_t[active, 2] + P.gravity) / P.gamma2
    S.rh_zeta += P.period * v_err
    g = scheduled_design(P.rh_spin[active], omega_hat[2], P.rh_margin[active])
    speeds = relaxed_hover_speeds(P.rh_gain[active, g], P.rh_n_bar[active, g], P.rh_basis[active, g],
                                  P.rh_omega_bar[active, g], P.rh_w_bar[active, g], P.rh_running[active], P.rh_w_max,
                                  R, omega_hat, S.w_model, O.f_t[active], v_err, S.rh_zeta)
    O.forces[:] = force_from_speed(speeds, P.c_fwd, P.c_rev)
    S.f_alloc[:] = O.forces
    O.wls_iterations = 0
    pulses(P, O, speeds)


@kernel_step
def _propagate_observers(P, S, O, active: int, eta: np.ndarray, f_bar: np.ndarray) -> None:
    """Step 4: every model's chains propagated over the tick with its known parts under
    the mean rotor forces `f_bar` (N); the absolute chain on the active model's."""
    n = f_bar.shape[0]
    for k in range(S.Xt.shape[0]):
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
        if k == active:
            S.tau_known[:] = u_bar[1:]
            phi_a = rotational_known_part(eta, S.Xa[:, 1].copy(), u_bar[1:], P.inertia)
            ehgo.propagate(S.Xa, phi_a, P.Phi_r, P.Gamma_r)


@kernel
def control_tick(
    params: np.ndarray, state: np.ndarray, output: np.ndarray, active: int,
    p_meas: np.ndarray, has_position: bool, eta: np.ndarray, ref: np.ndarray, psi_r: float, psi_r_dot: float,
) -> None:
    """One tick of the family on the records' buffers: the numbered steps of the module
    docstring. `p_meas` (m, NED) is used only when `has_position`; `eta` (rad) the measured
    attitude; `ref` the (5, 3) reference sample; `psi_r`, `psi_r_dot` the yaw reference."""
    P, S, O = params[0], state[0], output[0]
    f_now = force_from_speed(S.w_model, P.c_fwd, P.c_rev)
    dist = 1.0 if P.use_disturbance else 0.0
    ff_weight = filter_weight(S.innovation_ms, P.innovation_gain, P.filter_noise[0], P.filter_noise[1])
    # 1-2: every model's translational observer and law, attitude reference, rotational observer
    for k in range(S.Xt.shape[0]):
        f_t, f_t_dot = _translational_step(P, S, O, k, active, p_meas, has_position, eta, ref, f_now, ff_weight, dist)
        _attitude_reference_step(P, S, O, k, eta, f_t, f_t_dot, psi_r, psi_r_dot)
        _rotational_observer_step(P, S, O, k, eta)
    _absolute_chain_step(P, S, O, eta)
    detector_signals(P, S, O, eta, f_now, P.period)
    # 3: the active model's attitude law, then the rotors
    R = rotation_from_euler(eta[0], eta[1], eta[2])
    omega_hat, Wb = _body_rates(P, S, O, active, eta, R)
    if (P.yaw_free[active] or P.reduced_heading[active] or S.heading_reduced) and P.reduced_attitude:
        u = _reduced_attitude_wrench(P, S, O, active, eta, R, Wb, omega_hat, psi_r, psi_r_dot, dist)
    else:
        u = _euler_wrench(P, S, O, active, eta, ff_weight, dist)
    O.torque[:] = u[1:]
    if P.rh_on[active]:
        _relaxed_hover_step(P, S, O, active, R, omega_hat)
    elif S.heading_reduced and P.alloc_method[active] == ALLOC_CLIP:  # yaw last: the nominal mode's WLS
        allocate_pulses(P, S, O, u, active, True, P.hessian_prio, P.wls_weights_prio)
    else:
        allocate_pulses(P, S, O, u, active, P.alloc_method[active] == ALLOC_WLS, P.hessian[active], P.wls_weights[active])
    # 4: ESC model, trim and observer propagation with the input the vehicle receives
    f_bar = esc_step(P, S, O)
    trim_step(P, S, O, f_bar, active)
    _propagate_observers(P, S, O, active, eta, f_bar)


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
    yaw_track_frequency: float = 4.0  # rad/s: how fast a yaw-free mode's yaw reference follows the yaw (yaw_tracker)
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
        self.dist_design = ehgo.design_chain(DISTURBANCE_FILTER_ALPHA, vehicle.control.disturbance_filter_s or 1.0,
                                             self.period_s, 1, options.discretisation)
        self.rdist_design = ehgo.design_chain(DISTURBANCE_FILTER_ALPHA,
                                              vehicle.control.rotation_disturbance_filter_s or 1.0, self.period_s, 1,
                                              options.discretisation)
        rho_t, rho_r = len(tr.alpha), len(rt.alpha)
        n = vehicle.n_rotors
        modes = tuple(options.modes)
        K = len(modes)
        configs = [mode_config(vehicle, m, options.recovery, options.heading_law == "reduced") for m in modes]
        alloc = allocation_params(vehicle, modes, configs, options.wls_lambda)
        self.modes = modes
        self.params = Record(
            **_tick_params(options, self.period_s), **translational_gains(vehicle), **attitude_gains(vehicle),
            **_observer_params(vehicle, self.trans_design, self.rot_design, self.dist_design, self.rdist_design),
            **noise_params(self.trans_design, vehicle.control.disturbance_filter_noise_m, self.period_s),
            **alloc, **_family_params(options, configs), **spin_params(configs),
            **yaw_tracker_params(options.yaw_track_frequency),
            **yaw_excess_params(vehicle, options.heading_law, alloc["effectiveness"][0], options.wls_lambda,
                                self.period_s),
            **detector_params(vehicle), **actuation_params(vehicle, self.period_s, options.actuator_model),
            **trim_params(vehicle, self.period_s),
            **relaxed_hover_params(vehicle, configs, self.period_s, options.relaxed_hover_lqr),
        )
        # state: what a tick updates. Xt (K, 3, rho_t) translational chains on position
        # [p, p', sigma_rho, ...]; Xr (K, 3, rho_r) rotational chains on xi1 = eta - eta_r
        # [xi1, xi2, varsigma_xi, ...]; Xa (3, rho_r) the absolute-attitude chain on eta;
        # w_model (n,) modelled rotor speeds (rad/s); f_alloc (n,) and working (n,) the WLS
        # warm start; trim (N); yaw_track (K, 2) yaw-free yaw references [psi, psi'];
        # xi_prev (3, 2) the detector's last [xi1, xi2]; R_prev, omega_sr, tau_known,
        # rates_valid the rates on SO(3); yaw_excess (rad/s^2) and heading_reduced;
        # rh_zeta (m) the relaxed hover's integral; sig_f (K, 3, 2), vs_f (3, 2) the
        # band-limited disturbance chains; innovation_ms (m^2) the noise level.
        self.state = Record(
            Xt=np.zeros((K, 3, rho_t)), Xr=np.zeros((K, 3, rho_r)), w_model=np.zeros(n),
            f_alloc=np.zeros(n), working=np.zeros(n, dtype=np.int64), trim=0.0,
            yaw_track=np.zeros((K, 2)), xi_prev=np.zeros((3, 2)), Xa=np.zeros((3, rho_r)),
            R_prev=np.eye(3), omega_sr=np.zeros(3), tau_known=np.zeros(3), rates_valid=False,
            yaw_excess=0.0, heading_reduced=False, rh_zeta=0.0,
            sig_f=np.zeros((K, 3, 2)), vs_f=np.zeros((3, 2)), innovation_ms=0.0,
        )
        # output: what a tick produced. Per model: eta_r, eta_r_dot (K, 3), thrust_ref (K,),
        # f_t, f_t_dot (K, 3), sigma_norms (K,); the active model's torque (3,), forces
        # (n,), w_cmd (n,), pwm (n,) whole microseconds, w_applied (n,) the speeds the ESC
        # settles at for those pulses, wls_iterations, spin_rate, tilt_error; the
        # detector's detector_stat, vdot, xi_norm_sq, sigma_abs (3,), signatures (n, 3).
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
        the rotors actually have (docs/equations.md §5.4: not at 0 when starting in flight)."""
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
