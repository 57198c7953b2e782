"""Lyapunov-derivative failure detection (spec 7, [3.14, 3.15]).

The rotational error dynamics under state feedback are `xi' = A xi` with
`A = [[0, I3], [-beta1 I3, -beta2 I3]]`; `V = xi^T P xi` with `P A + A^T P = -I6` is their
Lyapunov function. While the nominal model is right, the estimated derivative
`Vdot^ = 2 xi^T P xi'^` stays below `a0 - |xi|^2`; a failed rotor breaks that.
"""

from __future__ import annotations

import numpy as np


def lyapunov_matrix(beta1: float, beta2: float) -> np.ndarray:
    """`P_xi` in closed form (6 x 6) for the error ordering `[xi1 (3), xi2 (3)]`:
    `[[(b1^2 + b1 + b2^2)/(2 b1 b2) I, 1/(2 b1) I], [1/(2 b1) I, (b1 + 1)/(2 b1 b2) I]]`."""
    I3 = np.eye(3)
    p11 = (beta1 ** 2 + beta1 + beta2 ** 2) / (2 * beta1 * beta2)
    p12 = 1.0 / (2 * beta1)
    p22 = (beta1 + 1.0) / (2 * beta1 * beta2)
    return np.block([[p11 * I3, p12 * I3], [p12 * I3, p22 * I3]])
