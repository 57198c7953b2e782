"""Body rates of a spinning vehicle from successive attitude samples (docs/fault-tolerance.md,
"Rates of a spinning vehicle", SR-1..SR-3).

The absolute EHGO chain estimates the rates in Euler coordinates with a bandwidth of about
1/eps (quad-x: 1/0.06 s = 17 rad/s), chosen so that 0.1 deg of attitude noise does not reach
the rotors. A vehicle in relaxed hover spins at 29 rad/s with its body axis on a cone, so
its roll and pitch angles swing at the spin frequency: beyond that bandwidth. Its rates are
estimated here on SO(3) instead, from two successive samples and the model:

    (SR-1)  Omega_meas = vee(log(R_{k-1}^T R_k)) / T          (the mean body rate over the tick)
    (SR-2)  Omega_pred = Omega^ + T J^-1 (tau_known - Omega^ x J Omega^)   (Euler's equations)
    (SR-3)  Omega^+ = Omega_pred + g (Omega_meas - Omega_pred)

`tau_known` is the body torque of the forces applied over the tick under the active model
(the same known part the EHGO chains propagate with). The gyroscopic coupling, which turns the
rate vector at (J_z - J_xy) / J_xy times the spin in the body, is in the prediction, so the
estimate does not lag the spin; the gain g trades the measurement's noise (about
sqrt(2) sigma_eta / T per axis) against model error. Pure; frames FRD, units rad/s, N m.
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel
from companion.models.rotation import cross


@kernel
def rotation_log_rate(R_prev: np.ndarray, R: np.ndarray, T: float) -> np.ndarray:
    """(SR-1): the constant body rate (rad/s) that turns `R_prev` into `R` in `T` seconds
    (both body -> NED), the axis-angle of `R_prev^T R` divided by T."""
    D = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            D[i, j] = R_prev[0, i] * R[0, j] + R_prev[1, i] * R[1, j] + R_prev[2, i] * R[2, j]
    c = min(1.0, max(-1.0, 0.5 * (D[0, 0] + D[1, 1] + D[2, 2] - 1.0)))
    angle = math.acos(c)
    s = math.sin(angle)
    scale = 0.5 if s < 1e-9 else 0.5 * angle / s
    out = np.empty(3)
    out[0] = scale * (D[2, 1] - D[1, 2]) / T
    out[1] = scale * (D[0, 2] - D[2, 0]) / T
    out[2] = scale * (D[1, 0] - D[0, 1]) / T
    return out


@kernel
def update_spin_rates(omega: np.ndarray, measured: np.ndarray, torque: np.ndarray, inertia: np.ndarray,
                      T: float, gain: float) -> None:
    """(SR-2, SR-3) in place on `omega` (body rad/s): predict with Euler's equations under
    the known body torque `torque` (N m), then correct towards the measured mean rate."""
    gyro = cross(omega, inertia * omega)
    for a in range(3):
        pred = omega[a] + T * (torque[a] - gyro[a]) / inertia[a]
        omega[a] = pred + gain * (measured[a] - pred)
