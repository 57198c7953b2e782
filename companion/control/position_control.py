"""Translational feedback linearization and the attitude reference it induces (docs/equations.md §4, §5.5).

Desired acceleration command [2.17]:
    f_t = -gamma1 rho1 - gamma2 rho2 - sigma_rho + p_r'' - g e3            (m/s^2, NED)
and the thrust and attitude that realise it, `-(u_fd/m) R3(phi_r, theta_r, psi_r) = f_t`,
for any yaw reference: with `f' = Rz(psi_r)^T f_t`,
    u_fd = m |f_t|,  phi_r = atan2(f'_y, sqrt(f'_x^2 + f'_z^2)),  theta_r = atan2(-f'_x, -f'_z).

Sign note: the dissertation prints `phi_r = atan(-f_y / ...)` [2.17, 3.2.2]. In NED with its
own R3 that sign inverts the lateral loop (a y step diverges; see
tests/test_control_laws.py). Expanding `-(u/m) Ry(theta) Rx(phi) e3 = f'` gives
`f'_y = (u/m) sin(phi)`, hence +f_y.

Reference rates [2.19, 2.20] for any yaw: with `f'' = Rz^T f_t' + psi_r' [f'_y, -f'_x, 0]`,
    phi_r'   = (f''_y b - f'_y b') / (f'_y^2 + b^2),  b = sqrt(f'_x^2 + f'_z^2), b' = (f'_x f''_x + f'_z f''_z)/b
    theta_r' = (f''_x f'_z - f'_x f''_z) / (f'_x^2 + f'_z^2),
and `f_t' = -gamma1 rho2 - gamma2 (a^ - p_r'') - sigma_rho' + p_r'''` with `a^` the
acceleration the model predicts from the modelled thrust. `sigma_rho'` is zero for a
third-order chain and the chain's own estimate for a higher one.

Gains (fields of the controller's params record, built by `translational_gains`):
  mass (kg), gravity (m/s^2), gamma1, gamma2 (`[control] gamma`), max_tilt (rad, the
  reference roll/pitch limit; `FlightController.set_tilt_limit` lowers it in flight)
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel
from companion.config.vehicle import GRAVITY, Vehicle

MIN_THRUST_FRACTION = 0.2  # never command less than 0.2 g of upward specific thrust


def translational_gains(vehicle: Vehicle) -> dict:
    """The translational law's fields of the params record, from the vehicle file."""
    c = vehicle.control
    return dict(mass=vehicle.mass_kg, gravity=GRAVITY, gamma1=c.gamma[0], gamma2=c.gamma[1], max_tilt=c.max_tilt_rad)


@kernel
def acceleration_command(
    rho1: np.ndarray, rho2: np.ndarray, sigma: np.ndarray, acc_ref: np.ndarray,
    gamma1: float, gamma2: float, gravity: float,
) -> np.ndarray:
    """`f_t` (m/s^2, NED) from (saturated) error and disturbance estimates."""
    f = -gamma1 * rho1 - gamma2 * rho2 - sigma + acc_ref
    f[2] -= gravity
    return f


@kernel
def limit_tilt(f: np.ndarray, max_tilt: float, gravity: float) -> np.ndarray:
    """Keep the commanded specific thrust pointing up within `max_tilt` of vertical.

    The vertical part is kept (altitude first), the horizontal part shortened.
    """
    out = f.copy()
    out[2] = min(out[2], -MIN_THRUST_FRACTION * gravity)
    horiz = math.sqrt(out[0] * out[0] + out[1] * out[1])
    limit = -out[2] * math.tan(max_tilt)
    if horiz > limit:
        s = limit / horiz
        out[0] *= s
        out[1] *= s
    return out


@kernel
def attitude_reference(f: np.ndarray, psi_r: float, mass: float) -> np.ndarray:
    """`[phi_r, theta_r, u_fd]` realising `f_t` at heading `psi_r` (rad, rad, N)."""
    c, s = math.cos(psi_r), math.sin(psi_r)
    fx = c * f[0] + s * f[1]
    fy = -s * f[0] + c * f[1]
    fz = f[2]
    out = np.empty(3)
    out[0] = math.atan2(fy, math.sqrt(fx * fx + fz * fz))
    out[1] = math.atan2(-fx, -fz)
    out[2] = mass * math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    return out


@kernel
def acceleration_command_rate(
    rho2: np.ndarray, acc_model: np.ndarray, acc_ref: np.ndarray, jerk_ref: np.ndarray,
    sigma_rate: np.ndarray, gamma1: float, gamma2: float,
) -> np.ndarray:
    """`f_t'` (m/s^3): `-gamma1 rho2 - gamma2 (a^ - p_r'') - sigma_rho' + p_r'''`."""
    return -gamma1 * rho2 - gamma2 * (acc_model - acc_ref) - sigma_rate + jerk_ref


@kernel
def attitude_reference_rate(f: np.ndarray, f_dot: np.ndarray, psi_r: float, psi_r_dot: float) -> np.ndarray:
    """`[phi_r', theta_r', psi_r']` (rad/s), the analytic rates of `attitude_reference`."""
    c, s = math.cos(psi_r), math.sin(psi_r)
    fx = c * f[0] + s * f[1]
    fy = -s * f[0] + c * f[1]
    fz = f[2]
    dx = c * f_dot[0] + s * f_dot[1] + psi_r_dot * fy
    dy = -s * f_dot[0] + c * f_dot[1] - psi_r_dot * fx
    dz = f_dot[2]
    b2 = fx * fx + fz * fz
    b = math.sqrt(b2)
    b_dot = (fx * dx + fz * dz) / b
    out = np.empty(3)
    out[0] = (dy * b - fy * b_dot) / (fy * fy + b2)
    out[1] = (dx * fz - fx * dz) / b2
    out[2] = psi_r_dot
    return out
