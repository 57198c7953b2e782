"""Rotor force from signed rotor speed and back (docs/equations.md §2.2, [2.1.4, 3.4, A.16]).

`f = c+ w^2` for `w >= 0` and `f = -c- w^2` for `w < 0` (w in rad/s, f in N along -b3).
A reversed rotor's yaw torque flips with its force (it is `s_j b f_j`, see `mixer`), so
forces are all the mixer needs. Unidirectional airframes never produce `w < 0`.
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel


@kernel
def rotor_force(w: float, c_fwd: float, c_rev: float) -> float:
    """`c+ w^2` for `w >= 0`, `-c- w^2` for `w < 0`: a rotor's force (N) at speed w (rad/s).
    The same quadratic law, with the drag-torque coefficients, gives its drag torque (the
    plant, `sitl.plant.dynamics`, uses it for both)."""
    return c_fwd * w * w if w >= 0.0 else -c_rev * w * w


@kernel
def force_from_speed(w: np.ndarray, c_fwd: float, c_rev: float) -> np.ndarray:
    out = np.empty(w.shape[0])
    for j in range(w.shape[0]):
        out[j] = rotor_force(w[j], c_fwd, c_rev)
    return out


@kernel
def speed_from_force(f: np.ndarray, c_fwd: float, c_rev: float) -> np.ndarray:
    """Signed inverse of `force_from_speed`."""
    out = np.empty(f.shape[0])
    for j in range(f.shape[0]):
        out[j] = math.sqrt(f[j] / c_fwd) if f[j] >= 0.0 else -math.sqrt(-f[j] / c_rev)
    return out


def force_bounds(w_min: np.ndarray | float, w_max: np.ndarray | float, c_fwd: float, c_rev: float):
    """Forces at the given speed limits, as (f_min, f_max) arrays."""
    lo = force_from_speed(np.atleast_1d(np.asarray(w_min, float)), c_fwd, c_rev)
    hi = force_from_speed(np.atleast_1d(np.asarray(w_max, float)), c_fwd, c_rev)
    return lo, hi
