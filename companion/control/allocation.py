"""Control allocation: from `u = [u_f; tau]` to rotor forces (docs/equations.md §6, [2.27, 3.11, 3.6]).

Two solvers, both pure:

- `clip_allocate`: the minimum-energy pseudo-inverse `f = M^+ u` of the mode's
  effectiveness `M F(i)` (which gives the failed rotor zero), clipped to the force bounds.
  Exact whenever no bound binds; the seed's nominal allocation.
- `wls_allocate`: the constrained weighted least-squares problem

      minimise  |f - f_pref|^2 + lam |diag(wrench_weights) (B f - u)|^2   s.t.  f_min <= f <= f_max

  (`wrench_weights` (4,): how much each of thrust, roll, pitch and yaw counts; the
  dissertation's w_v [3.6])

  solved by a primal active-set method (Härkegård 2002, "Efficient active set algorithms
  for solving constrained least squares problems in aircraft control allocation"): each
  iteration solves the unconstrained problem on the free rotors (a <= 8 x 8 Cholesky) and
  either steps to the first bound it would cross or releases the bound with the most
  negative multiplier. Warm-started from the previous tick's working set it typically
  converges in 1-3 iterations. The same problem as `scipy.optimize.lsq_linear(...,
  method='bvls')` on the stacked system (the tests check that).

Forces are signed (N, positive = lift): a bidirectional rotor's bound may be negative, and
`rotor.speed_from_force` is the signed inverse.
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel
from companion.models.mixer import failure_matrix, min_energy_inverse


def mode_effectiveness(M: np.ndarray, mode: int) -> np.ndarray:
    """`M F(i)`: the failed rotor's column zeroed (docs/equations.md §2.5). Mode 0 is nominal."""
    return M @ failure_matrix(M.shape[1], mode)


def mode_inverse(M: np.ndarray, mode: int) -> np.ndarray:
    """`(M F(i))^+`, which allocates nothing to the failed rotor."""
    return min_energy_inverse(mode_effectiveness(M, mode))


@kernel
def clip_allocate(M_pinv: np.ndarray, u: np.ndarray, f_min: np.ndarray, f_max: np.ndarray) -> np.ndarray:
    n = M_pinv.shape[0]
    f = np.empty(n)
    for j in range(n):
        acc = 0.0
        for i in range(4):
            acc += M_pinv[j, i] * u[i]
        f[j] = min(f_max[j], max(f_min[j], acc))
    return f


def wls_problem(B: np.ndarray, wrench_weights: np.ndarray, lam: float) -> np.ndarray:
    """The Hessian `H = I + lam B^T diag(wrench_weights^2) B` of the WLS cost (n x n), fixed per mode."""
    return np.eye(B.shape[1]) + lam * B.T @ np.diag(np.asarray(wrench_weights, float) ** 2) @ B


@kernel
def _cholesky_solve(H: np.ndarray, free: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve `H[free, free] x = rhs[free]` (H symmetric positive definite)."""
    idx = np.nonzero(free)[0]
    m = idx.shape[0]
    L = np.zeros((m, m))
    for a in range(m):
        for b in range(a + 1):
            s = H[idx[a], idx[b]]
            for k in range(b):
                s -= L[a, k] * L[b, k]
            if a == b:
                L[a, a] = math.sqrt(s)
            else:
                L[a, b] = s / L[b, b]
    z = np.empty(m)
    for a in range(m):
        s = rhs[idx[a]]
        for k in range(a):
            s -= L[a, k] * z[k]
        z[a] = s / L[a, a]
    x = np.empty(m)
    for a in range(m - 1, -1, -1):
        s = z[a]
        for k in range(a + 1, m):
            s -= L[k, a] * x[k]
        x[a] = s / L[a, a]
    out = np.zeros(H.shape[0])
    for a in range(m):
        out[idx[a]] = x[a]
    return out


@kernel
def wls_allocate(
    H: np.ndarray, B: np.ndarray, wrench_weights: np.ndarray, lam: float, u: np.ndarray,
    f_pref: np.ndarray, f_min: np.ndarray, f_max: np.ndarray,
    f_start: np.ndarray, working: np.ndarray, max_iter: int,
) -> int:
    """Active-set WLS allocation. Writes the solution into `f_start` and the final working
    set into `working` (-1 at lower bound, +1 at upper, 0 free), both warm starts for the
    next call. Returns the iterations used (max_iter + 1 if it did not converge, in which
    case `f_start` holds the best feasible point reached).
    """
    n = H.shape[0]
    # gradient of the cost is H f - g, with g = f_pref + lam B^T diag(wrench_weights^2) u
    g = f_pref.copy()
    for j in range(n):
        acc = 0.0
        for i in range(B.shape[0]):
            acc += B[i, j] * wrench_weights[i] * wrench_weights[i] * u[i]
        g[j] += lam * acc
    f = f_start
    for j in range(n):
        if working[j] < 0:
            f[j] = f_min[j]
        elif working[j] > 0:
            f[j] = f_max[j]
        else:
            f[j] = min(f_max[j], max(f_min[j], f[j]))
    free = np.empty(n, dtype=np.bool_)
    grad = np.empty(n)
    for it in range(max_iter):
        for j in range(n):
            free[j] = working[j] == 0
            acc = -g[j]
            for k in range(n):
                acc += H[j, k] * f[k]
            grad[j] = acc
        step = _cholesky_solve(H, free, -grad) if free.any() else np.zeros(n)
        # largest feasible fraction of the step
        frac = 1.0
        blocking = -1
        side = 0
        for j in range(n):
            if not free[j] or step[j] == 0.0:
                continue
            target = f[j] + step[j]
            if target < f_min[j]:
                a = (f_min[j] - f[j]) / step[j]
                if a < frac:
                    frac, blocking, side = a, j, -1
            elif target > f_max[j]:
                a = (f_max[j] - f[j]) / step[j]
                if a < frac:
                    frac, blocking, side = a, j, 1
        for j in range(n):
            f[j] += frac * step[j]
        if blocking >= 0:
            f[blocking] = f_min[blocking] if side < 0 else f_max[blocking]
            working[blocking] = side
            continue
        # full step taken: optimal on the free set; check the multipliers of the bounds
        worst = -1e-9 * (1.0 + lam)
        release = -1
        for j in range(n):
            if working[j] == 0:
                continue
            acc = -g[j]
            for k in range(n):
                acc += H[j, k] * f[k]
            mu = -working[j] * acc  # >= 0 when pushing against the bound is right
            if mu < worst:
                worst, release = mu, j
        if release < 0:
            return it + 1
        working[release] = 0
    return max_iter + 1
