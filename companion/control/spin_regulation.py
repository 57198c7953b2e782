"""The static body torque that regulates the spin of a yaw-free mode (rotor-loss recovery,
`companion.control.reduced_attitude`, 6).

A mode that gives yaw up cannot command yaw torque alone: whatever roll/pitch torque and
thrust it asks for comes with a tied yaw torque `c0 u + c_xy . tau_s`. This law makes that
tied torque equal to the demand `J_z SPIN_GAIN (r_goal - r)`, with `r_goal` the spin `r`
clamped to the mode's band around its relaxed-hover rate r* (`spin_target`, `spin_band`):
inside the band nothing is asked. `tau_s` lies along `c_xy`, its size limited to what the
gyroscopic torque balances within `CONE_LIMIT_RAD` at the present spin
(`|J_z - J_xy| r^2 tan`), so it is small while the spin is small. (Feeding the EHGO's yaw
disturbance estimate here as well, to cancel the yaw disturbance, made the static torque
swing with it and doubled the peak deviation under chapter 3: 45/54 recovered against 54/54.)

Parameters (fields of the controller's params record, built by `spin_params`, per model k):
  tied_yaw     (K, 3) c = [c0 (m), c_x, c_y]: the tied yaw torque c . [u, tau_x, tau_y]
  spin_target  (K,) rad/s, the mode's relaxed-hover spin r* (0: no spin asked for)
  spin_band    (K,) rad/s, the free band around it
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel

SPIN_GAIN = 1.0  # rad/s: how fast a spin outside its band is brought back
SPIN_BAND_RAD_S = 6.0  # yaw given up without a relaxed-hover rate: the spin is let free within +-this
SPIN_BAND_FRACTION = 0.2  # with a relaxed-hover rate r*: the band is +-this fraction of |r*|
CONE_LIMIT_RAD = 0.3  # the static torque never tilts the body rates further from b3 than this


def spin_params(configs: list) -> dict:
    """The spin law's fields of the params record from the family's mode configurations
    (`companion.fault.recovery.ModeConfig`: `tied_yaw`, `spin_rate_rad_s`)."""
    return dict(
        tied_yaw=np.array([c.tied_yaw for c in configs]), spin_target=np.array([c.spin_rate_rad_s for c in configs]),
        spin_band=np.array([SPIN_BAND_FRACTION * abs(c.spin_rate_rad_s) if c.spin_rate_rad_s else SPIN_BAND_RAD_S
                            for c in configs]))


@kernel
def spin_torque(tied_yaw: np.ndarray, target: float, band: float, mass: float, inertia: np.ndarray,
                omega: np.ndarray, f_t: np.ndarray) -> np.ndarray:
    """The static body torque (N m, FRD; z component 0) for body rates `omega` (rad/s) and
    the acceleration command `f_t` (m/s^2, NED), with one model's `tied_yaw` (3,), spin
    `target` and `band` (rad/s), `mass` (kg) and diag(J) (kg m^2)."""
    out = np.zeros(3)
    c = tied_yaw
    cxy2 = c[1] * c[1] + c[2] * c[2]
    if cxy2 < 1e-12:
        return out
    r = omega[2]
    goal = min(target + band, max(target - band, r))
    u = mass * math.sqrt(f_t[0] * f_t[0] + f_t[1] * f_t[1] + f_t[2] * f_t[2])
    need = inertia[2] * SPIN_GAIN * (goal - r) - c[0] * u
    out[0] = c[1] * need / cxy2
    out[1] = c[2] * need / cxy2
    size = math.sqrt(out[0] * out[0] + out[1] * out[1])
    limit = math.tan(CONE_LIMIT_RAD) * abs(inertia[2] - 0.5 * (inertia[0] + inertia[1])) * r * r
    if size > limit:
        out[0] *= limit / size
        out[1] *= limit / size
    return out
