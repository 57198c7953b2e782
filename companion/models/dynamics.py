"""The multirotor model in the form the observer and controller use (docs/equations.md §3).

Translation (NED, m/s^2):  `p'' = -(u_f/m) R3(eta) + g e3 + sigma_rho`.
Rotation (Euler Z-Y-X, rad/s^2):  `eta'' = f0(eta, eta') + Psi(eta) J^-1 tau + sigma_xi`,
with `f0 = Psi' Omega - Psi J^-1 (Omega x J Omega)` and `Omega = W eta'`.

`Psi' Omega` is evaluated as `-Psi W' eta'` (from `Psi W = I`), which needs only W', so the
known part is `Psi (J^-1 (tau - Omega x J Omega) - W' eta')`: the body angular
acceleration mapped to Euler rates, minus the term from the changing map itself.
"""

from __future__ import annotations

import numpy as np

from companion._kernels.jit import kernel
from companion.models.rotation import (
    body_rate_matrix,
    body_rate_matrix_dot,
    cross,
    euler_rate_matrix,
    matvec3,
    thrust_axis,
)


@kernel
def translational_known_part(thrust: float, mass: float, eta: np.ndarray, gravity: float) -> np.ndarray:
    """`g e3 - (u_f/m) R3(eta)` (m/s^2, NED): p'' without the disturbance."""
    r3 = thrust_axis(eta[0], eta[1], eta[2])
    out = -(thrust / mass) * r3
    out[2] += gravity
    return out


@kernel
def rotational_known_part(eta: np.ndarray, eta_dot: np.ndarray, torque: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """`f0(eta, eta') + Psi J^-1 tau` (rad/s^2): eta'' without the disturbance.

    `inertia` is the diagonal of J (kg m^2, FRD principal axes), `torque` in N m (FRD).
    """
    W = body_rate_matrix(eta[0], eta[1])
    Wd = body_rate_matrix_dot(eta[0], eta[1], eta_dot[0], eta_dot[1])
    omega = matvec3(W, eta_dot)
    J_omega = inertia * omega
    gyro = cross(omega, J_omega)
    body_acc = (torque - gyro) / inertia - matvec3(Wd, eta_dot)
    return matvec3(euler_rate_matrix(eta[0], eta[1]), body_acc)
