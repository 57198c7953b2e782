"""Rotational feedback linearization in Euler angles (docs/equations.md §4 [2.12], §5.5 [2.25]).

With tracking errors `xi1 = eta - eta_r`, `xi2 = eta' - eta_r'` and the lumped disturbance
`varsigma_xi`, the law `G tau = -beta1 xi1 - beta2 xi2 - varsigma_xi - f(xi, eta, eta_r'bar)`
gives `xi'' = -beta1 xi1 - beta2 xi2`. Since `G = Psi J^-1` and
`f = Psi (J^-1 (-Omega x J Omega) - W' eta')` (see `dynamics`), solving for tau gives

    tau = J (W v + W' eta2) + Omega x J Omega,   v = -beta1 xi1 - beta2 xi2 - varsigma_xi,

with `eta2 = xi2 + eta_r'bar` the Euler-rate estimate and `Omega = W eta2`: the desired body
angular acceleration `W eta'' + W' eta'` times J, plus the gyroscopic term. No matrix
inverse is needed (W is Psi's inverse in closed form).

Gains (fields of the controller's params record, built by `attitude_gains`):
  inertia (3,) diag(J) kg m^2; beta1, beta2 (3,) per Euler axis: roll and pitch
  `[control] beta`, yaw `beta_yaw` (also the heading loop's, `heading_control`)
"""

from __future__ import annotations

import numpy as np

from companion._kernels.jit import kernel
from companion.config.vehicle import Vehicle
from companion.models.rotation import body_rate_matrix, body_rate_matrix_dot, cross, matvec3


def attitude_gains(vehicle: Vehicle) -> dict:
    """The rotational law's fields of the params record, from the vehicle file."""
    c = vehicle.control
    return dict(inertia=vehicle.inertia.astype(float), beta1=np.array([c.beta[0], c.beta[0], c.beta_yaw[0]]),
                beta2=np.array([c.beta[1], c.beta[1], c.beta_yaw[1]]))


@kernel
def torque_command(
    xi1: np.ndarray, xi2: np.ndarray, varsigma: np.ndarray, eta: np.ndarray, eta_r_dot: np.ndarray,
    inertia: np.ndarray, beta1: np.ndarray, beta2: np.ndarray,
) -> np.ndarray:
    """Body torque (N m, FRD) from (saturated) estimates; `inertia` is diag(J) (kg m^2),
    `beta1`, `beta2` the gains per Euler axis (yaw is usually softer)."""
    v = -beta1 * xi1 - beta2 * xi2 - varsigma
    eta2 = xi2 + eta_r_dot
    W = body_rate_matrix(eta[0], eta[1])
    Wd = body_rate_matrix_dot(eta[0], eta[1], eta2[0], eta2[1])
    omega = matvec3(W, eta2)
    return inertia * (matvec3(W, v) + matvec3(Wd, eta2)) + cross(omega, inertia * omega)
