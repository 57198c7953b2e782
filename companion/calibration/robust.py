"""Robust least squares and the statistics every calibration fit reports.

Test-stand data has outliers (a photo-tachometer counting a blade twice, a load cell
knocked, a logger dropping a byte). Every fit here runs in three stages:

1. ordinary least squares from the caller's start point;
2. a soft-L1 fit (`scipy.optimize.least_squares`, `f_scale` = the robust residual scale),
   which a few gross outliers cannot drag far;
3. iterative rejection: samples with |residual| > k * sigma, sigma = 1.4826 * median|residual|
   (the MAD scale, consistent with a Gaussian standard deviation), are dropped and the
   remaining samples refitted by ordinary least squares until the set stops changing.

The reported parameters are the ordinary least-squares fit to the kept samples, so their
standard errors are the textbook ones: cov = s^2 (J^T J)^-1 with s^2 = RSS / (n - p),
confidence intervals from Student's t with n - p degrees of freedom. R^2 is
1 - RSS/TSS over the kept samples (TSS about their mean, also for fits through the origin,
which makes it the stricter of the two conventions).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy import optimize, special

from companion.calibration import CalibrationError, FitQualityError

MAD_TO_SIGMA = 1.482602218505602  # 1 / Phi^-1(3/4): MAD -> standard deviation for Gaussian noise
DEFAULT_K = 4.0  # rejection threshold in robust standard deviations


@dataclass(frozen=True)
class Fit:
    """A fitted model: parameters with covariance, residuals and the outliers rejected.

    `residuals` is data - model for every sample, rejected ones included (data units);
    `rejected[i]` is True where sample i was dropped as an outlier.
    """

    names: tuple[str, ...]
    params: np.ndarray
    cov: np.ndarray
    residuals: np.ndarray
    rejected: np.ndarray
    r_squared: float

    @property
    def std_errors(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))

    @property
    def n(self) -> int:
        return int(self.residuals.shape[0])

    @property
    def n_rejected(self) -> int:
        return int(np.count_nonzero(self.rejected))

    @property
    def n_used(self) -> int:
        return self.n - self.n_rejected

    @property
    def dof(self) -> int:
        return max(self.n_used - len(self.names), 1)

    @property
    def rms(self) -> float:
        """RMS of the kept samples' residuals (data units)."""
        kept = self.residuals[~self.rejected]
        return float(np.sqrt(np.mean(kept**2))) if kept.size else float("nan")

    def index(self, name: str) -> int:
        return self.names.index(name)

    def value(self, name: str) -> float:
        return float(self.params[self.index(name)])

    def se(self, name: str) -> float:
        return float(self.std_errors[self.index(name)])

    def ci(self, name: str, level: float = 0.95) -> tuple[float, float]:
        half = t_factor(self.dof, level) * self.se(name)
        v = self.value(name)
        return v - half, v + half


def t_factor(dof: int, level: float = 0.95) -> float:
    """Two-sided Student-t quantile: CI = value +- t_factor * std error."""
    return float(special.stdtrit(max(dof, 1), 0.5 + 0.5 * level))


def mad_sigma(r: np.ndarray) -> float:
    """Robust standard deviation of zero-centred residuals: 1.4826 * median |r|."""
    r = np.asarray(r, float)
    return float(MAD_TO_SIGMA * np.median(np.abs(r))) if r.size else 0.0


def running_median(x: np.ndarray, width: int = 5) -> np.ndarray:
    """Centred running median (edges padded with the end values): removes isolated outliers."""
    x = np.asarray(x, float)
    if x.size < width:
        return x.copy()
    pad = width // 2
    xp = np.pad(x, pad, mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(xp, width), axis=1)


def robust_fit(
    residual_fn: Callable[[np.ndarray], np.ndarray],
    x0: Sequence[float],
    y: np.ndarray,
    names: Sequence[str],
    *,
    jac: Callable[[np.ndarray], np.ndarray] | None = None,
    bounds: tuple = (-np.inf, np.inf),
    k: float = DEFAULT_K,
    max_rounds: int = 12,
    subject: str = "fit",
    pre_rejected: np.ndarray | None = None,
) -> Fit:
    """Robust least squares of `residual_fn(p) = y - model(p)` (all samples, data units).

    `y` are the measured values (for R^2). `pre_rejected` marks samples known to be bad before
    fitting (counted as rejected, never used). Raises CalibrationError when too few samples
    are left for the number of parameters.
    """
    y = np.asarray(y, float)
    n, p = y.shape[0], len(names)
    floor = 1e-9 * (float(np.max(np.abs(y))) + 1e-300) if n else 0.0
    mask = np.ones(n, bool) if pre_rejected is None else ~np.asarray(pre_rejected, bool)
    if np.count_nonzero(mask) < p + 2:
        raise CalibrationError(f"{subject}: too few points ({np.count_nonzero(mask)}) to fit {p} parameter(s); need at least {p + 2}")

    def solve(x: np.ndarray, use: np.ndarray, loss: str = "linear", f_scale: float = 1.0):
        fun = lambda q: residual_fn(q)[use]  # noqa: E731
        j = (lambda q: jac(q)[use]) if jac is not None else "2-point"  # noqa: E731
        with np.errstate(all="ignore"):
            return optimize.least_squares(fun, x, jac=j, bounds=bounds, loss=loss, f_scale=f_scale,
                                          x_scale="jac", method="trf")

    x = _inside(np.asarray(x0, float), bounds)
    x = solve(x, mask).x
    s = max(mad_sigma(residual_fn(x)[mask]), floor)
    x = solve(x, mask, "soft_l1", s).x
    base = mask.copy()
    for _ in range(max_rounds):
        r = residual_fn(x)
        s = max(mad_sigma(r[base]), floor)
        new = base & (np.abs(r) <= k * s)
        if np.count_nonzero(new) < p + 2:
            raise CalibrationError(f"{subject}: only {np.count_nonzero(new)} of {n} points survive outlier rejection; "
                                   f"the data do not follow the model")
        changed = not np.array_equal(new, mask)
        mask = new
        x = solve(x, mask).x
        if not changed:
            break
    res = solve(x, mask)
    x = res.x
    r = residual_fn(x)
    if not np.all(np.isfinite(r[mask])):
        raise CalibrationError(f"{subject}: the fit did not converge (non-finite residuals)")
    rss = float(np.sum(r[mask] ** 2))
    dof = max(int(np.count_nonzero(mask)) - p, 1)
    J = np.atleast_2d(res.jac)
    cov = np.linalg.pinv(J.T @ J) * (rss / dof)
    ym = y[mask]
    tss = float(np.sum((ym - ym.mean()) ** 2))
    r2 = 1.0 - rss / tss if tss > 0 else float("nan")
    return Fit(tuple(names), x, cov, r, ~mask, r2)


def robust_linear_fit(X: np.ndarray, y: np.ndarray, names: Sequence[str], *, k: float = DEFAULT_K,
                      subject: str = "fit", pre_rejected: np.ndarray | None = None) -> Fit:
    """Robust fit of the linear model y = X p (X: n x p design matrix)."""
    X = np.atleast_2d(np.asarray(X, float))
    if X.shape[0] != len(y):
        X = X.T
    y = np.asarray(y, float)
    use = np.ones(len(y), bool) if pre_rejected is None else ~pre_rejected
    x0 = np.linalg.lstsq(X[use], y[use], rcond=None)[0] if np.count_nonzero(use) >= X.shape[1] else np.zeros(X.shape[1])
    return robust_fit(lambda q: y - X @ q, x0, y, names, jac=lambda q: -X, k=k, subject=subject,
                      pre_rejected=pre_rejected)


@dataclass(frozen=True)
class Location:
    """A robust mean of repeated measurements of one quantity."""

    value: float
    se: float
    rejected: np.ndarray
    values: np.ndarray

    @property
    def n_used(self) -> int:
        return int(np.count_nonzero(~self.rejected))

    @property
    def std(self) -> float:
        kept = self.values[~self.rejected]
        return float(np.std(kept, ddof=1)) if kept.size > 1 else float("nan")


def robust_mean(values: Sequence[float], *, k: float = DEFAULT_K, min_for_rejection: int = 5,
                rel_floor: float = 0.0) -> Location:
    """Mean of the values within max(k robust standard deviations, rel_floor * |median|) of
    the median.

    Rejection needs at least `min_for_rejection` values (the MAD of fewer is meaningless); the
    relative floor keeps a small sample whose values happen to agree closely (tiny MAD) from
    rejecting good values. The standard error is the sample standard deviation / sqrt(n)
    (NaN for one value).
    """
    v = np.asarray(values, float)
    rejected = np.zeros(v.shape, bool)
    if v.size >= min_for_rejection:
        med = np.median(v)
        limit = max(k * mad_sigma(v - med), rel_floor * abs(med))
        if limit > 0:
            rejected = np.abs(v - med) > limit
    kept = v[~rejected]
    se = float(np.std(kept, ddof=1) / np.sqrt(kept.size)) if kept.size > 1 else float("nan")
    return Location(float(np.mean(kept)), se, rejected, v)


@dataclass(frozen=True)
class Quality:
    """Acceptance thresholds applied to every fit before its values may be written."""

    min_r_squared: float = 0.98
    max_rel_se: float = 0.05
    max_rejected_fraction: float = 0.2


def check_fit(fit: Fit, quality: Quality, subject: str, key: str | None = None,
              value: float | None = None, se: float | None = None) -> None:
    """Raise FitQualityError when `fit` fails R^2, rejected fraction or the relative standard
    error of `key` (or of the derived `value` +- `se`)."""
    if np.isfinite(fit.r_squared) and fit.r_squared < quality.min_r_squared:
        raise FitQualityError(f"{subject}: poor fit, R^2 = {fit.r_squared:.4f} < {quality.min_r_squared:g} "
                              f"(RMS residual {fit.rms:.4g}); check the data and the plot (--png)")
    frac = fit.n_rejected / max(fit.n, 1)
    if frac > quality.max_rejected_fraction:
        raise FitQualityError(f"{subject}: {fit.n_rejected} of {fit.n} points rejected as outliers "
                              f"({100 * frac:.0f} % > {100 * quality.max_rejected_fraction:.0f} %); the data do not follow the model")
    if key is not None:
        value, se = fit.value(key), fit.se(key)
    if value is not None and se is not None:
        check_rel_se(value, se, quality, subject)


def check_rel_se(value: float, se: float, quality: Quality, subject: str) -> None:
    if not np.isfinite(se) or not np.isfinite(value) or value == 0.0:
        raise FitQualityError(f"{subject}: no standard error could be computed (value {value:.4g}, se {se:.3g})")
    rel = abs(se / value)
    if rel > quality.max_rel_se:
        raise FitQualityError(f"{subject}: relative standard error {100 * rel:.2g} % > {100 * quality.max_rel_se:g} % "
                              f"({value:.4g} +- {se:.2g}); take more or cleaner measurements")


def _inside(x: np.ndarray, bounds: tuple) -> np.ndarray:
    lo, hi = (np.broadcast_to(np.asarray(b, float), x.shape) for b in bounds)
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    return np.clip(x, lo + 1e-9 * span, hi - 1e-9 * span)
