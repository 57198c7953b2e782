"""The tick's steps from a wrench to the rotors, shared by the Euler tick
(`companion.control.controller`) and the geometric one (`geometric_controller`).

- `allocate_pulses`: the wrench `u` = [thrust N, torque N m FRD] of model k allocated to
  rotor forces (docs/equations.md §6: the clipped pseudo-inverse, or the active-set WLS with bounds and
  warm start), optionally led past the modelled forces (`actuator_lead`), then `pulses`;
- `pulses`: rotor speeds -> pulses in whole microseconds (as the ESC receives them) -> the
  speeds the ESC settles at for those pulses;
- `esc_step`: the companion's ESC model over the tick (docs/equations.md §2.3), returning the mean rotor
  force over it that the observers are propagated with (with the actuator model off, the
  force of the settled speeds, as if the rotors followed at once: Remark 2.1);
- `trim_step`: the collective-thrust trim (`companion.control.thrust_trim`) on what the
  ESC model delivered.

Parameters (fields of the controller's params record).
`actuation_params`, from the vehicle file's rotors and ESC:
  c_fwd, c_rev      N s^2, thrust coefficients (c_rev at least 1e-12: no division by 0)
  esc_decay, esc_k1, esc_k2   the ESC model's per-tick constants (`EscDiscretisation`)
  map_fwd, map_rev  (3,) the ESC maps' quadratic coefficients (us in rad/s), `reversible`
  pwm_min, pwm_max  us, the pulse limits
  actuator_model    the observers see the modelled response to the pulses (Remark 2.1)
  actuator_lead     k of the lead `f^ + k (f - f^)` (1: off; docs/deck-landing.md 4)
`allocation_params`, per model k of the family (failure mode `modes[k]`):
  effectiveness (K, 4, n) M F(mode), pinv (K, n, 4), hessian (K, n, n) of the WLS problem,
  f_min, f_max (K, n) N, alloc_method (K,) ALLOC_CLIP / ALLOC_WLS, wls_weights (K, 4)
  on thrust, roll, pitch, yaw, wls_lambda.
"""

from __future__ import annotations

import numpy as np

from companion._kernels.jit import kernel, kernel_step
from companion.config.vehicle import Vehicle
from companion.control import allocation
from companion.control.thrust_trim import delivered_thrust, updated_trim
from companion.models.esc_map import speed_from_pwm, whole_pulses
from companion.models.esc_model import EscDiscretisation, advance, mean_force
from companion.models.rotor import force_from_speed, speed_from_force

ALLOC_CLIP, ALLOC_WLS = 0, 1  # as in companion.fault.recovery
WLS_MAX_ITERATIONS = 50


def actuation_params(vehicle: Vehicle, period_s: float, actuator_model: bool) -> dict:
    """The rotor, ESC and pulse fields of the params record for a tick of `period_s`."""
    esc = EscDiscretisation(period_s, vehicle.esc.time_constant_s)
    return dict(
        c_fwd=vehicle.thrust_coeff_fwd, c_rev=max(vehicle.thrust_coeff_rev, 1e-12),
        esc_decay=esc.decay, esc_k1=esc.k1, esc_k2=esc.k2,
        map_fwd=vehicle.esc.map_fwd, map_rev=vehicle.esc.map_rev, reversible=vehicle.esc.reversible,
        pwm_min=vehicle.esc.pwm_min_us, pwm_max=vehicle.esc.pwm_max_us,
        actuator_model=actuator_model, actuator_lead=vehicle.control.actuator_lead)


def allocation_params(vehicle: Vehicle, modes: tuple[int, ...], configs: list, wls_lambda: float) -> dict:
    """The allocation fields of the params record for the family `modes`, reconfigured as
    `configs` (`companion.fault.recovery.ModeConfig`, one per mode)."""
    effectiveness = np.array([allocation.mode_effectiveness(vehicle.mixer, m) for m in modes])
    weights = np.array([c.weights for c in configs])
    return dict(
        effectiveness=effectiveness, pinv=np.array([allocation.mode_inverse(vehicle.mixer, m) for m in modes]),
        hessian=np.array([allocation.wls_problem(B, wv, wls_lambda) for B, wv in zip(effectiveness, weights)]),
        f_min=np.array([c.f_min for c in configs]), f_max=np.array([c.f_max for c in configs]),
        alloc_method=np.array([c.method for c in configs], dtype=np.int64), wls_weights=weights,
        wls_lambda=wls_lambda)


@kernel_step
def pulses(P, O, speeds: np.ndarray) -> None:
    """Write the commanded `speeds` (rad/s) to `O.w_cmd`, their pulses rounded to whole
    microseconds to `O.pwm` and the speeds the ESC settles at for those pulses to
    `O.w_applied`."""
    O.w_cmd[:] = speeds
    pwm = whole_pulses(O.w_cmd, P.map_fwd, P.map_rev, P.reversible, P.pwm_min, P.pwm_max)
    O.pwm[:] = pwm
    O.w_applied[:] = speed_from_pwm(pwm, P.map_fwd, P.map_rev, P.reversible, P.pwm_min, P.pwm_max)


@kernel
def allocate_pulses(P, S, O, u: np.ndarray, active: int, wls: bool, hessian: np.ndarray, weights: np.ndarray) -> None:
    """The forces of model `active` for wrench `u` (WLS with `hessian` and `weights` when
    `wls`, warm-started from `S.f_alloc`; else the clipped pseudo-inverse) to `O.forces`,
    then the rotor speeds and `pulses`."""
    n = S.f_alloc.shape[0]
    iterations = 0
    if wls:
        iterations = allocation.wls_allocate(hessian, P.effectiveness[active], weights, P.wls_lambda, u,
                                             np.zeros(n), P.f_min[active], P.f_max[active], S.f_alloc, S.working,
                                             WLS_MAX_ITERATIONS)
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
    pulses(P, O, speed_from_force(O.forces, P.c_fwd, P.c_rev))


@kernel_step
def esc_step(P, S, O) -> np.ndarray:
    """Advance the ESC model `S.w_model` over the tick under the settled speeds
    `O.w_applied`; return the rotor forces (N) to propagate the observers with."""
    if P.actuator_model:
        f_bar = mean_force(S.w_model, O.w_applied, P.esc_k1, P.esc_k2, P.c_fwd, P.c_rev)
    else:
        f_bar = force_from_speed(O.w_applied, P.c_fwd, P.c_rev)
    S.w_model[:] = advance(S.w_model, O.w_applied, P.esc_decay)
    return f_bar


@kernel_step
def trim_step(P, S, O, f_bar: np.ndarray, k: int) -> None:
    """The thrust trim `S.trim` after a tick in which model k asked for `O.thrust_ref[k]`
    and the rotors delivered `f_bar` (N)."""
    if P.trim_gain > 0.0:
        delivered = delivered_thrust(P.effectiveness[k], f_bar)
        S.trim = updated_trim(S.trim, O.thrust_ref[k], delivered, P.trim_gain, P.trim_limit)
