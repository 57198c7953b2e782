"""Extended high-gain observer chains and their discretisation (docs/equations.md §5.1, §5.3, §5.4).

A measured signal y with relative degree r (here 2: position, attitude error) whose r-th
derivative is `phi(known) + sigma` is observed by a chain of order rho = len(alpha):

    x_1' = x_2 + (a_1/eps) (y - x_1)
    ...
    x_r' = x_{r+1} + phi + (a_r/eps^r) (y - x_1)          (phi enters the r-th state)
    ...
    x_rho' =          (a_rho/eps^rho) (y - x_1)

so states r+1..rho model the disturbance as a polynomial in time: rho = r + 1 (the seed's
third-order chains) models it as constant, rho = r + 2 as a ramp (its rate is estimated
too and the estimate no longer lags a slowly varying disturbance by ~eps a_2/a_3).

Discrete time (the control runs at a fixed period T). Two designs share one structure,
a correction with the new measurement followed by a prediction over the tick:

    x^[k|k]   = x^[k|k-1] + Lc (y[k] - x^_1[k|k-1])
    x^[k+1|k] = Phi x^[k|k] + Gamma phi[k]

- "exact" (default): Phi = expm(A T) and Gamma its input vector for phi held over the
  tick (the chain's exact discrete model), and the gain placed by pole matching: the error
  poles `eig(Phi - Phi Lc C)` sit at `exp(lambda_i T / eps)`, the images of the continuous
  poles. Unbiased and stable for every eps (docs/equations.md §5.4).
- "euler": forward Euler of the continuous observer, Phi = I + A T, Gamma = T e_r,
  predictor gain T H. Stable only for T/eps below about 1.2 with alpha = (3, 3, 0.6).

Both expose the corrected estimate x^[k|k] to the controller (for "euler" this is the
seed's estimate plus the correction it would apply next tick; the error dynamics, and so
stability, are those of forward Euler).

Saturation against peaking (docs/equations.md §5.3, App. C) is applied to what the controller sees, never
to the observer state: `saturate` per component, `position_bound` the smooth tanh bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from companion._kernels.jit import kernel

Discretisation = Literal["exact", "euler"]


@dataclass(frozen=True)
class ChainDesign:
    """A designed chain: all per-tick matrices for order `order`, relative degree `rel_degree`."""

    order: int
    rel_degree: int
    period_s: float
    eps: float
    alpha: tuple[float, ...]
    method: Discretisation
    Phi: np.ndarray  # (order, order)
    Gamma: np.ndarray  # (order,)
    Lc: np.ndarray  # (order,) correction gain on the innovation
    Lp: np.ndarray  # (order,) equivalent predictor gain, Phi @ Lc

    @property
    def error_matrix(self) -> np.ndarray:
        """`Phi - Lp C`: the prediction error's transition matrix."""
        C = np.zeros(self.order)
        C[0] = 1.0
        return self.Phi - np.outer(self.Lp, C)

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.error_matrix))))


def continuous_poles(alpha: tuple[float, ...], eps: float) -> np.ndarray:
    """Roots of `s^rho + a_1 s^(rho-1) + ... + a_rho`, scaled by 1/eps."""
    return np.roots([1.0, *alpha]) / eps


def chain_model(order: int, rel_degree: int, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discrete model of the integrator chain: `Phi = expm(A T)`, and `Gamma` for an
    input entering state `rel_degree` (1-based) held over the tick."""
    T = period_s
    Phi = np.zeros((order, order))
    for i in range(order):
        for j in range(i, order):
            Phi[i, j] = T ** (j - i) / math.factorial(j - i)
    Gamma = np.zeros(order)
    for i in range(rel_degree):
        Gamma[i] = T ** (rel_degree - i) / math.factorial(rel_degree - i)
    return Phi, Gamma


def pole_matched_gain(Phi: np.ndarray, poles_z: np.ndarray) -> np.ndarray:
    """Predictor gain L with `eig(Phi - L C) = poles_z` (Ackermann's formula, C = e_1^T)."""
    n = Phi.shape[0]
    C = np.zeros(n)
    C[0] = 1.0
    rows = [C]
    for _ in range(n - 1):
        rows.append(rows[-1] @ Phi)
    O = np.array(rows)
    coeffs = np.real(np.poly(poles_z))  # conjugate pairs: real polynomial
    pPhi = np.zeros_like(Phi)
    for c in coeffs:
        pPhi = pPhi @ Phi + c * np.eye(n)
    e_last = np.zeros(n)
    e_last[-1] = 1.0
    return pPhi @ np.linalg.solve(O, e_last)


def design_chain(
    alpha: tuple[float, ...],
    eps: float,
    period_s: float,
    rel_degree: int = 2,
    method: Discretisation = "exact",
) -> ChainDesign:
    """Design one chain; see the module docstring for the two methods."""
    order = len(alpha)
    if not 1 <= rel_degree < order:
        raise ValueError(f"relative degree {rel_degree} needs a chain of order > {rel_degree}, got {order}")
    if method == "exact":
        Phi, Gamma = chain_model(order, rel_degree, period_s)
        Lp = pole_matched_gain(Phi, np.exp(continuous_poles(alpha, eps) * period_s))
    elif method == "euler":
        A = np.eye(order, k=1)
        Phi = np.eye(order) + period_s * A
        Gamma = np.zeros(order)
        Gamma[rel_degree - 1] = period_s
        Lp = period_s * np.array([a / eps ** (i + 1) for i, a in enumerate(alpha)])
    else:
        raise ValueError(f"unknown discretisation '{method}' (exact or euler)")
    Lc = np.linalg.solve(Phi, Lp)
    return ChainDesign(order, rel_degree, period_s, eps, tuple(alpha), method, Phi, Gamma, Lc, Lp)


def noise_gain(design: ChainDesign, state: int) -> float:
    """White-noise gain from y to the corrected estimate of `state` (0-based):
    std of the estimate per unit std of white measurement noise (steady state)."""
    E = design.error_matrix
    n = design.order
    # estimate error e[k|k] = (I - Lc C) e[k|k-1] + Lc v ; e[k+1|k] = E e[k|k-1] - Lp v
    C = np.zeros(n)
    C[0] = 1.0
    out_row = (np.eye(n) - np.outer(design.Lc, C))[state]
    total = design.Lc[state] ** 2
    x = -design.Lp.copy()
    for _ in range(20000):
        total += float(out_row @ x) ** 2
        x = E @ x
        if np.abs(x).max() < 1e-14:
            break
    return math.sqrt(total)


# --- per-tick kernels ---------------------------------------------------------------


@kernel
def correct(X: np.ndarray, y: np.ndarray, Lc: np.ndarray) -> None:
    """In place: `X[m] += Lc (y[m] - X[m, 0])` for every chain m of a block (X is (m, rho))."""
    for m in range(X.shape[0]):
        innov = y[m] - X[m, 0]
        for i in range(X.shape[1]):
            X[m, i] += Lc[i] * innov


@kernel
def propagate(X: np.ndarray, phi: np.ndarray, Phi: np.ndarray, Gamma: np.ndarray) -> None:
    """In place: `X[m] = Phi X[m] + Gamma phi[m]` (Phi upper triangular)."""
    rho = X.shape[1]
    for m in range(X.shape[0]):
        for i in range(rho):
            acc = Gamma[i] * phi[m]
            for j in range(i, rho):
                acc += Phi[i, j] * X[m, j]
            X[m, i] = acc


@kernel
def saturate(x: float, k: float) -> float:
    """`k sat(x / k)` (docs/equations.md §5.3, [2.24])."""
    return min(k, max(-k, x))


@kernel
def position_bound(x: float, delta: float) -> float:
    """`delta tanh(x / delta)`: smooth bound on a large position error (docs/equations.md §5.3, [2.43])."""
    return delta * math.tanh(x / delta)
