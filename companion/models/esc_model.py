"""The companion's model of the ESC/motor: first order, discretised exactly (docs/equations.md §2.3).

`tau_m w' = w_des - w` with `w_des` held over a tick of length T gives
`w[k+1] = w[k] + (1 - exp(-T/tau_m)) (w_des - w[k])` and, along the way,
`w(t) = w_des + (w[k] - w_des) exp(-t/tau_m)`.

The observer needs the force over the tick, not at its ends: `mean_force` returns the
exact average of `c w(t)^2` over the tick, so the known part held over the tick carries the
impulse the rotor really delivers (first order in T better than either end point). The
slow direction reversal is the plant's business (`sitl.plant.dynamics`); the controller never relies
on a reversal completing within a tick.
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel


class EscDiscretisation:
    """Per-tick constants of the first-order ESC model for tick T (s) and tau_m (s)."""

    def __init__(self, period_s: float, tau_m: float) -> None:
        r = period_s / tau_m
        self.decay = math.exp(-r)
        # k1 = mean of exp(-t/tau), k2 = mean of exp(-2t/tau) over the tick
        self.k1 = (1.0 - math.exp(-r)) / r
        self.k2 = (1.0 - math.exp(-2.0 * r)) / (2.0 * r)

    def as_array(self) -> np.ndarray:
        return np.array([self.decay, self.k1, self.k2])


@kernel
def advance(w: np.ndarray, w_des: np.ndarray, decay: float) -> np.ndarray:
    """Speeds one tick later under a held command."""
    return w_des + (w - w_des) * decay


@kernel
def mean_force(w: np.ndarray, w_des: np.ndarray, k1: float, k2: float, c_fwd: float, c_rev: float) -> np.ndarray:
    """Mean rotor force (N) over a tick starting at speeds `w` under command `w_des`.

    Exact for the first-order model while a rotor keeps its direction; a commanded
    reversal is charged at the new direction's coefficient (the companion's model does
    not brake, so this is the model's own consistent answer).
    """
    out = np.empty(w.shape[0])
    for j in range(w.shape[0]):
        d = w[j] - w_des[j]
        ms = w_des[j] * w_des[j] + 2.0 * w_des[j] * d * k1 + d * d * k2
        s = w_des[j] if w_des[j] != 0.0 else w[j]
        out[j] = c_fwd * ms if s >= 0.0 else -c_rev * ms
    return out
