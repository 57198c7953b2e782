"""How noisy a chain's measurement is, from its innovations, and how far to trust a
band-limited feed-forward over the chain's own estimate (docs/deck-landing.md 4).

A pole-matched chain's innovation `y[k] - x^_1[k|k-1]` on white measurement noise of std
sigma is white-ish with std `innovation_gain * sigma` (the noise itself plus the
prediction's share of the past noise: 1.32 for the (4, 6, 4, 1) chain at eps = 0.05 and
T = 0.01 s, 1.15 at eps = 0.1). Its running mean square over `NOISE_WINDOW_S`, divided by
that gain, estimates sigma (m) on board; a slowly varying motion adds next to nothing (the
one-tick prediction error of a cubic model is ~ snap T^4).

The band-limited feed-forwards (`control.disturbance_filter_s`,
`control.rotation_disturbance_filter_s`, `landing.target_feedforward_s`) lag a disturbance
or a deck that varies at 1 rad/s by a few percent of its amplitude, which the seed's case
(chapter 2 winds, 0.1 mm noise) cannot afford, while at 1 mm the raw estimates' noise is
what tilts the vehicle. So the command takes `raw + a (filtered - raw)`, the weight `a`
going from 0 at `noise_m[0]` to 1 at `noise_m[1]` of estimated noise (both 0: a = 1).

Parameters (fields of the controller's params record, built by `noise_params`):
  innovation_gain  the translational chain's `innovation_gain`
  filter_noise     (2,) m, `noise_m`: `[control] disturbance_filter_noise_m`
  noise_rate       T / NOISE_WINDOW_S, per tick, of the running mean square
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel, kernel_step
from companion.estimation.ehgo import ChainDesign

NOISE_WINDOW_S = 1.0  # the innovations' mean square is averaged over about this long


def noise_params(design: ChainDesign, noise_m: tuple[float, float], period_s: float) -> dict:
    """The noise level's fields of the params record for the translational chain `design`,
    the blend band `noise_m` (m) and the tick `period_s` (s)."""
    return dict(innovation_gain=innovation_gain(design), filter_noise=np.array(noise_m, float),
                noise_rate=period_s / NOISE_WINDOW_S)


def innovation_gain(design: ChainDesign) -> float:
    """Std of the chain's innovation per unit std of white measurement noise (steady state)."""
    E = design.error_matrix
    x = -design.Lp.copy()
    total = 1.0
    for _ in range(20000):
        total += float(x[0]) ** 2
        x = E @ x
        if np.abs(x).max() < 1e-14:
            break
    return math.sqrt(total)


@kernel_step
def innovation_mean_square(mean_square: float, measured: np.ndarray, predicted: np.ndarray, rate: float) -> float:
    """The running mean square (m^2, per axis) of the innovations moved by `rate`
    (T / NOISE_WINDOW_S) towards this tick's: `measured` (3,) position against the chain's
    `predicted` (3,) one, before the correction (m)."""
    square = 0.0
    for a in range(3):
        square += (measured[a] - predicted[a]) ** 2
    return mean_square + rate * (square / 3.0 - mean_square)


@kernel
def filter_weight(innovation_ms: float, gain: float, lo: float, hi: float) -> float:
    """The weight in [0, 1] of the band-limited feed-forward for an innovation mean square
    (m^2, per axis) of a chain of `gain`, blended in over `[lo, hi]` (m) of estimated noise."""
    if hi <= lo:
        return 1.0
    sigma = math.sqrt(innovation_ms) / gain
    return min(1.0, max(0.0, (sigma - lo) / (hi - lo)))
