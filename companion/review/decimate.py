"""Downsampling for display: a long flight's series cut to a few thousand points per line.

Metrics are always computed on the full data; only figures use this. `envelope` keeps the
minimum and the maximum of each bucket (in the order they occur), so a one-sample spike
in an hour at 200 Hz still shows; `stride` keeps every k-th point (for x-y paths, where
an envelope means nothing).
"""

from __future__ import annotations

import warnings

import numpy as np

DISPLAY_POINTS = 4000


def envelope(t: np.ndarray, y: np.ndarray, points: int = DISPLAY_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) with y (n,) or (n, m) reduced to about `points` samples per column: per bucket
    of consecutive samples, its min and max (NaN buckets stay NaN, so gaps stay gaps)."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = len(t)
    buckets = max(points // 2, 1)
    if n <= points:
        return t, y
    k = -(-n // buckets)
    nb = n // k
    m = nb * k
    one = y.ndim == 1
    Y = y[:m].reshape(nb, k, -1)
    T = t[:m].reshape(nb, k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        filled_lo = np.where(np.isnan(Y), np.inf, Y)
        filled_hi = np.where(np.isnan(Y), -np.inf, Y)
        i_lo = filled_lo.argmin(axis=1)
        i_hi = filled_hi.argmax(axis=1)
    lo = np.take_along_axis(Y, i_lo[:, None, :], axis=1)[:, 0, :]
    hi = np.take_along_axis(Y, i_hi[:, None, :], axis=1)[:, 0, :]
    first_lo = i_lo <= i_hi
    a = np.where(first_lo, lo, hi)
    b = np.where(first_lo, hi, lo)
    ta, tb = T[:, 0], T[:, -1]
    out_t = np.empty(2 * nb)
    out_t[0::2], out_t[1::2] = ta, tb
    out_y = np.empty((2 * nb, Y.shape[2]))
    out_y[0::2], out_y[1::2] = a, b
    if m < n:  # the tail that did not fill a bucket
        out_t = np.concatenate([out_t, t[m:]])
        out_y = np.concatenate([out_y, y[m:].reshape(n - m, -1)])
    return out_t, (out_y[:, 0] if one else out_y)


def stride(*arrays: np.ndarray, points: int = DISPLAY_POINTS) -> list[np.ndarray]:
    """Every k-th sample of each array (same k for all), about `points` of them; the last
    sample is kept."""
    n = len(arrays[0])
    if n <= points:
        return list(arrays)
    k = -(-n // points)
    idx = np.r_[np.arange(0, n, k), n - 1]
    return [np.asarray(a)[idx] for a in arrays]
