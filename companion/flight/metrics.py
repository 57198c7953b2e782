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
CRASH_TOUCHDOWN_SPEED_M_S = 3.0  # a harder touchdown (a drop from ~0.5 m) breaks the landing gear


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def tracking_metrics(
    t: np.ndarray, position: np.ndarray, position_ref: np.ndarray,
    euler: np.ndarray, euler_ref: np.ndarray, tilt: np.ndarray, settle_s: float = SETTLE_S,
    scored: np.ndarray | None = None, crash_tilt_rad: float = CRASH_TILT_RAD,
) -> dict:
    """`position_rms_m`, `position_max_m` (3-D error norm), `attitude_rms_rad` (norm of the
    wrapped Euler error), `crashed`, `crash_time_s`. Errors are scored on `scored` samples
    (a mission's track phase), by default on all after the first `settle_s`. A tilt beyond
    `crash_tilt_rad` counts as a crash (the geometric mode flies any tilt: pi + 1)."""
    err = np.linalg.norm(position - position_ref, axis=1)
    att = np.linalg.norm(wrap(euler - euler_ref), axis=1)
    if scored is None:
        scored = t >= t[0] + settle_s if len(t) else np.zeros(0, bool)
    bad = (tilt > crash_tilt_rad) | (err > CRASH_POSITION_ERROR_M)
    crashed = bool(bad.any())
    return {
        "position_rms_m": float(np.sqrt(np.mean(err[scored] ** 2))) if scored.any() else math.nan,
        "position_max_m": float(err[scored].max()) if scored.any() else math.nan,
        "attitude_rms_rad": float(np.sqrt(np.mean(att[scored] ** 2))) if scored.any() else math.nan,
        "crashed": crashed,
        "crash_time_s": float(t[np.argmax(bad)]) if crashed else None,
    }


LANDING_START_WINDOW_S = 2.0  # of a landing on a target: the start offset is the largest error in this window


def landing_error_limit_m(start_error_m: float) -> float:
    """The position-error crash limit (m) of a landing on a moving target (mission
    [landing]): `CRASH_POSITION_ERROR_M` on top of `start_error_m`, the largest error to the
    reference in the flight's first `LANDING_START_WINDOW_S` (what the start adds: a
    reference that jumps to the deck there, or the capture's start transient; the approach's
    reference starts where the vehicle is, docs/deck-landing.md). The distance to the deck
    is not a tracking error and is not added: on top of the seed's 10 m start it would let
    a vehicle 20 m off its reference pass for flying."""
    return CRASH_POSITION_ERROR_M + start_error_m


def landing_crash(t: np.ndarray, error: np.ndarray, tilt: np.ndarray, crash_tilt_rad: float = CRASH_TILT_RAD) -> dict:
    """`crashed` and `crash_time_s` of a landing on a moving target from its tick times
    `t` (s), position error norms `error` (m) and tilts (rad): a tilt beyond
    `crash_tilt_rad` or an error beyond `landing_error_limit_m`. (Within the start window
    no error exceeds the limit: it includes that error; a runner checking tick by tick with
    the running largest error decides the same.)"""
    if not len(t):
        return {"crashed": False, "crash_time_s": None}
    limit = landing_error_limit_m(float(error[t <= t[0] + LANDING_START_WINDOW_S].max()))
    bad = (tilt > crash_tilt_rad) | (error > limit)
    crashed = bool(bad.any())
    return {"crashed": crashed, "crash_time_s": float(t[np.argmax(bad)]) if crashed else None}


def score_touchdown(metrics: dict) -> None:
    """A touchdown faster than CRASH_TOUCHDOWN_SPEED_M_S (vertical, m/s) is a crash, not a
    landing: the simulated ground stops any impact and levels the vehicle, so without this a
    vehicle that fell out of the sky could score as landed. Updates `crashed` and `landed`."""
    v = metrics.get("touchdown_speed_m_s")
    if v is not None and math.isfinite(v) and v > CRASH_TOUCHDOWN_SPEED_M_S:
        metrics["crashed"] = True
        metrics["landed"] = False


RECOVERY_BOUND_M = 0.6  # "back within 0.6 m of the trajectory"


def failure_metrics(
    t: np.ndarray, error: np.ndarray, failure_time_s: float | None, detected_at_s: float | None,
    isolated_at_s: float | None, isolated_rotor: int, crashed: bool, bound_m: float = RECOVERY_BOUND_M,
    position: np.ndarray | None = None, yaw: np.ndarray | None = None, yaw_ref: np.ndarray | None = None,
) -> dict:
    """Detection, isolation and recovery figures of one flight (docs/equations.md §7, issue 4).

    `error` is the 3-D position error at times `t`. A detection before the failure (or
    in a flight without one) is a false alarm. `recovered`: no crash and, from some time
    after the failure on, the error stays under `bound_m` to the end of the flight;
    `recovery_time_s` is when that starts (0 when the bound was never exceeded).
    With the true `position` (NED, m), yaw and the trajectory's yaw reference (rad) also:
    `landing_distance_from_failure_m` (horizontal, from where the vehicle was when the
    rotor failed to where the flight ended), `yaw_deviation_after_failure_deg` (largest
    |yaw - yaw_ref|: small where yaw is held) and `spin_rate_max_rad_s` (largest |yaw rate|,
    from the yaw's finite differences: large where yaw is given up).
    """
    out: dict = {
        "failure_time_s": failure_time_s,
        "failure_detected_at_s": detected_at_s,
        "detection_delay_s": None,
        "isolated_rotor": isolated_rotor or None,
        "isolation_delay_s": None,
        "false_alarms": 0,
        "recovered": None,
        "max_deviation_after_failure_m": None,
        "recovery_time_s": None,
    }
    if detected_at_s is not None and (failure_time_s is None or detected_at_s < failure_time_s):
        out["false_alarms"] = 1
    if failure_time_s is None:
        return out
    if detected_at_s is not None and detected_at_s >= failure_time_s:
        out["detection_delay_s"] = detected_at_s - failure_time_s
        if isolated_at_s is not None:
            out["isolation_delay_s"] = isolated_at_s - failure_time_s
    after = t >= failure_time_s
    if not after.any():
        return out
    e, ta = error[after], t[after]
    out["max_deviation_after_failure_m"] = float(e.max())
    if position is not None:
        k = int(np.argmax(after))
        out["landing_distance_from_failure_m"] = float(np.linalg.norm(position[-1, :2] - position[k, :2]))
    if yaw is not None and yaw_ref is not None:
        out["yaw_deviation_after_failure_deg"] = float(np.degrees(np.abs(wrap(yaw[after] - yaw_ref[after])).max()))
        if after.sum() > 1:
            rate = np.diff(np.unwrap(yaw[after])) / np.maximum(np.diff(ta), 1e-9)
            out["spin_rate_max_rad_s"] = float(np.abs(rate).max())
    outside = np.nonzero(e >= bound_m)[0]
    if crashed:
        out["recovered"] = False
    elif outside.size == 0:
        out["recovered"], out["recovery_time_s"] = True, 0.0
    elif outside[-1] + 1 < e.size:
        out["recovered"], out["recovery_time_s"] = True, float(ta[outside[-1] + 1] - failure_time_s)
    else:
        out["recovered"] = False
    return out
