"""The heading loop flown on top of the thrust direction (reduced attitude with yaw kept:
`[control] attitude_law = "reduced"`, or the Euler law once a yaw disturbance exceeds what
the rotors answer, `companion.control.yaw_excess`).

About body z, a PD on the heading error with the disturbance estimate cancelled,

    r'_wanted = beta1 wrap(psi_r - psi) + beta2 (psi_r' - r) - sigma_z
    tau_z = J_z r'_wanted + (J_y - J_x) p q                   (N m, FRD; the gyroscopic term)

second in the allocation's priorities (yaw weight below roll and pitch), so a heading the
rotors cannot hold gives way before the thrust direction does.

Gains: the yaw entries of the attitude gains (`beta1[2]`, `beta2[2]`, the vehicle file's
`[control] beta_yaw`, built by `companion.control.attitude_control.attitude_gains`).
"""

from __future__ import annotations

import numpy as np

from companion._kernels.jit import kernel_step
from companion.models.rotation import wrap_angle


@kernel_step
def heading_torque(psi_r: float, psi_r_dot: float, yaw: float, omega: np.ndarray, sigma_z: float,
                   inertia: np.ndarray, beta1: float, beta2: float) -> float:
    """Body yaw torque (N m) for the heading reference `psi_r` (rad), `psi_r_dot` (rad/s),
    from the measured `yaw` (rad), the body rates `omega` (rad/s, FRD), the yaw
    disturbance estimate `sigma_z` (rad/s^2, 0 when the estimates are off) and diag(J)."""
    e_psi = wrap_angle(psi_r - yaw)
    acc_z = beta1 * e_psi + beta2 * (psi_r_dot - omega[2]) - sigma_z
    return inertia[2] * acc_z + (inertia[1] - inertia[0]) * omega[0] * omega[1]
