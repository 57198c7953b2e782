"""How far the body's thrust axis is from the thrust direction the translational law asks
for: the angle (rad) between `-b3` (body z up, in NED) and the acceleration command `f_t`
(m/s^2, NED; docs/equations.md §4 [2.17]). Logged and shown in the review; no law feeds on it.

Shared by the Euler tick (`b3` from the measured Euler angles) and the geometric tick
(`b3` the third column of the measured R).
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel_step


@kernel_step
def tilt_error(f_t: np.ndarray, b3: np.ndarray) -> float:
    """The angle (rad, in [0, pi]) between `-b3` and `f_t` (both NED; `f_t` nonzero: the
    tilt limit keeps its vertical part)."""
    nf = math.sqrt(f_t[0] * f_t[0] + f_t[1] * f_t[1] + f_t[2] * f_t[2])
    return math.acos(min(1.0, max(-1.0, -(f_t[0] * b3[0] + f_t[1] * b3[1] + f_t[2] * b3[2]) / nf)))
