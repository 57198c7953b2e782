"""Flight metrics from time series, the same for a simulated and a real flight.

Inputs are what a flight log holds (control-tick times, position and its reference,
attitude and its reference, tilt); the simulator, the SITL run and `companion review`
all call `tracking_metrics`, so their numbers agree by construction.
"""

from __future__ import annotations

import math

import numpy as np

SETTLE_S = 1.0  # errors are scored after the first second (start-up transient)
CRASH_TILT_RAD = math.radians(80.0)
CRASH_POSITION_ERROR_M = 10.0


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def tracking_metrics(
    t: np.ndarray, position: np.ndarray, position_ref: np.ndarray,
    euler: np.ndarray, euler_ref: np.ndarray, tilt: np.ndarray, settle_s: float = SETTLE_S,
    scored: np.ndarray | None = None,
) -> dict:
    """`position_rms_m`, `position_max_m` (3-D error norm), `attitude_rms_rad` (norm of the
    wrapped Euler error), `crashed`, `crash_time_s`. Errors are scored on `scored` samples
    (a mission's track phase), by default on all after the first `settle_s`."""
    err = np.linalg.norm(position - position_ref, axis=1)
    att = np.linalg.norm(wrap(euler - euler_ref), axis=1)
    if scored is None:
        scored = t >= t[0] + settle_s if len(t) else np.zeros(0, bool)
    bad = (tilt > CRASH_TILT_RAD) | (err > CRASH_POSITION_ERROR_M)
    crashed = bool(bad.any())
    return {
        "position_rms_m": float(np.sqrt(np.mean(err[scored] ** 2))) if scored.any() else math.nan,
        "position_max_m": float(err[scored].max()) if scored.any() else math.nan,
        "attitude_rms_rad": float(np.sqrt(np.mean(att[scored] ** 2))) if scored.any() else math.nan,
        "crashed": crashed,
        "crash_time_s": float(t[np.argmax(bad)]) if crashed else None,
    }
