"""The failure-detection signals the control tick computes for the nominal model (docs/equations.md §7,
[3.14, 3.15]; read by `companion.fault.detector`).

- The Lyapunov statistic `s = Vdot^ + |xi^|^2`, with `V = xi^T P_xi xi` over the
  rotational chain's error estimates [xi1, xi2] per axis and `Vdot^ = 2 xi^T P_xi xi^'`
  (xi^' by finite difference of the corrected estimates over the tick).
- Each rotor's loss signature `-G tau_j = -Psi J^-1 M_j f_j` (rad/s^2, Euler rates): the
  change its failure would make to the nominal model's disturbance estimate.

Parameters (fields of the controller's params record, built by `detector_params`):
  p11, p12, p22  (3,) per Euler axis, the 2 x 2 block of P_xi for that axis's gains
                 (`companion.fault.detector.lyapunov_blocks`; yaw with `beta_yaw`)
"""

from __future__ import annotations

import numpy as np

from companion._kernels.jit import kernel
from companion.config.vehicle import Vehicle
from companion.fault.detector import lyapunov_blocks
from companion.models.rotation import euler_rate_matrix, matvec3


def detector_params(vehicle: Vehicle) -> dict:
    """The P_xi blocks of roll, pitch (`[control] beta`) and yaw (`beta_yaw`)."""
    c = vehicle.control
    blocks = [lyapunov_blocks(b1, b2) for b1, b2 in ((c.beta[0], c.beta[1]),) * 2 + ((c.beta_yaw[0], c.beta_yaw[1]),)]
    return dict(p11=np.array([p[0] for p in blocks]), p12=np.array([p[1] for p in blocks]),
                p22=np.array([p[2] for p in blocks]))


@kernel
def detector_signals(P, S, O, eta: np.ndarray, f_now: np.ndarray, T: float) -> None:
    """Write `O.vdot`, `O.xi_norm_sq`, `O.detector_stat` (from `S.Xr[0]`, remembering it in
    `S.xi_prev`) and `O.signatures` (n, 3) for attitude `eta` (rad), the modelled rotor
    forces `f_now` (N) and the tick `T` (s)."""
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
