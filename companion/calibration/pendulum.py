"""Moments of inertia by bifilar pendulum (dissertation A.1.1, eq. A.1).

The airframe hangs from two vertical cables of length L (m) attached at distance r (m) either
side of the centre of mass, with the axis being measured vertical, and swings about that
axis. For small swings the period tau (s) gives

    J = m g r^2 tau^2 / (4 pi^2 L)                                           (A.1)

with m the suspended mass (kg) and g = 9.81 m/s^2 (`companion.config.vehicle.GRAVITY`). The period
comes either from timed swings (a list of periods) or from a timestamped angle or rate trace
(an IMU log of the swing). A trace is fitted with a damped sinusoid

    x(t) = exp(-sigma t) (p cos(w_d t) + q sin(w_d t)) + o

(robust least squares, initial frequency from mean crossings); A.1 wants the undamped
period, tau = 2 pi / sqrt(w_d^2 + sigma^2) (the damping correction is tiny for a pendulum).
The zero-crossing period (least-squares line through the crossing times) is reported
as a cross-check. Cable length and radius are taken as exact: the standard error of J
is that of tau^2 (and of the spread of repeated measurements).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.calibration import CalibrationError
from companion.calibration.robust import DEFAULT_K, Fit, Location, robust_fit, robust_mean, running_median
from companion.config.vehicle import GRAVITY

AXES = ("x", "y", "z")
REJECT_FLOOR = 0.02  # relative: J_i closer than this to the median are never rejected


def inertia_from_period(mass_kg: float, cable_length_m: float, radius_m: float, period_s: float,
                        g: float = GRAVITY) -> float:
    """J (kg m^2) = m g r^2 tau^2 / (4 pi^2 L)  (A.1)."""
    return mass_kg * g * radius_m**2 * period_s**2 / (4.0 * math.pi**2 * cable_length_m)


def period_from_inertia(mass_kg: float, cable_length_m: float, radius_m: float, inertia_kg_m2: float,
                        g: float = GRAVITY) -> float:
    """The swing period (s) that (A.1) predicts for inertia J (kg m^2)."""
    return 2.0 * math.pi * math.sqrt(inertia_kg_m2 * cable_length_m / (mass_kg * g * radius_m**2))


@dataclass(frozen=True)
class OscillationFit:
    """The period of a swing trace. `fit` has parameters (w_d, sigma, p, q, o)."""

    period_s: float  # undamped period 2 pi / sqrt(w_d^2 + sigma^2), used in (A.1)
    period_se: float
    damped_period_s: float  # 2 pi / w_d
    decay_rate_1_s: float  # sigma
    crossing_period_s: float  # from the mean-crossing times (cross-check)
    n_crossings: int
    fit: Fit
    t: np.ndarray  # s, from the first sample
    x: np.ndarray  # rad or rad/s

    def model(self, t: np.ndarray) -> np.ndarray:
        return _damped(self.fit.params, np.asarray(t, float))


def _damped(q: np.ndarray, t: np.ndarray) -> np.ndarray:
    wd, sigma, p, s, o = q
    return np.exp(-sigma * t) * (p * np.cos(wd * t) + s * np.sin(wd * t)) + o


def mean_crossings(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Times (s) at which x crosses its median, linearly interpolated, after a 5-sample
    running median (isolated outliers make no crossing) and with a hysteresis of a tenth of
    the robust amplitude (noise near the mean makes no extra crossing)."""
    xs = running_median(x, 5) - np.median(x)
    h = 0.1 * np.percentile(np.abs(xs), 90)
    times: list[float] = []
    state, last = 0, -1  # side of the mean (+1/-1) and the last sample clearly on that side
    for i, v in enumerate(xs):
        side = 1 if v > h else (-1 if v < -h else 0)
        if side == 0:
            continue
        if state != 0 and side != state:
            seg = np.arange(last, i + 1)
            kk = seg[np.flatnonzero(np.sign(xs[seg]) != state)[0]]
            a, b = xs[kk - 1], xs[kk]
            frac = a / (a - b) if a != b else 0.5
            times.append(float(t[kk - 1] + frac * (t[kk] - t[kk - 1])))
        state, last = side, i
    return np.array(times)


def fit_oscillation(t: np.ndarray, x: np.ndarray, *, k: float = DEFAULT_K, subject: str = "trace") -> OscillationFit:
    """Period of a swing trace (time in s, angle in rad or rate in rad/s)."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    t = t - t[0]
    cross = mean_crossings(t, x)
    if cross.size < 7:
        raise CalibrationError(f"{subject}: fewer than 3 full swings in the trace ({cross.size} mean crossings); "
                               f"record at least 3 periods")
    idx = np.arange(cross.size)
    half = np.polyfit(idx, cross, 1)[0]  # least-squares half period through the crossing times
    crossing_period = 2.0 * half
    wd0 = math.pi / half
    o0 = float(np.median(x))
    C, S = np.cos(wd0 * t), np.sin(wd0 * t)
    pq = np.linalg.lstsq(np.column_stack([C, S]), x - o0, rcond=None)[0]
    x0 = np.array([wd0, 0.0, pq[0], pq[1], o0])
    fit = robust_fit(lambda q: x - _damped(q, t), x0, x, ("w_d", "sigma", "p", "q", "offset"),
                     bounds=([0.5 * wd0, -5.0, -np.inf, -np.inf, -np.inf], [2.0 * wd0, 5.0, np.inf, np.inf, np.inf]),
                     k=k, subject=subject)
    wd, sigma = fit.params[0], fit.params[1]
    wn = math.hypot(wd, sigma)
    period = 2.0 * math.pi / wn
    # d tau / d(w_d, sigma) for the standard error
    grad = -2.0 * math.pi / wn**3 * np.array([wd, sigma])
    var = float(grad @ fit.cov[:2, :2] @ grad)
    return OscillationFit(period, math.sqrt(max(var, 0.0)), 2.0 * math.pi / wd, float(sigma), crossing_period,
                          int(cross.size), fit, t, x)


@dataclass(frozen=True)
class PendulumMeasurement:
    """One row of the pendulum set-up file: geometry and a period (timed, or fitted from a trace)."""

    axis: str
    mass_kg: float
    cable_length_m: float
    radius_m: float
    period_s: float
    period_se: float = float("nan")  # from a trace fit; NaN for a timed period
    where: str = ""
    trace: OscillationFit | None = None
    cable_length_sd_m: float = 0.0  # measurement uncertainty of L and r (tape measure), optional
    radius_sd_m: float = 0.0

    @property
    def inertia(self) -> float:
        return inertia_from_period(self.mass_kg, self.cable_length_m, self.radius_m, self.period_s)

    @property
    def geometry_rel_se(self) -> float:
        """Relative uncertainty of J from L and r: sqrt((2 sd_r / r)^2 + (sd_L / L)^2)."""
        return math.hypot(2.0 * self.radius_sd_m / self.radius_m, self.cable_length_sd_m / self.cable_length_m)


@dataclass(frozen=True)
class AxisInertia:
    axis: str
    inertia: float  # kg m^2
    se: float
    measurements: tuple[PendulumMeasurement, ...]
    location: Location  # over the per-measurement inertias

    @property
    def n_rejected(self) -> int:
        return int(np.count_nonzero(self.location.rejected))


def axis_inertia(axis: str, measurements: list[PendulumMeasurement], *, k: float = DEFAULT_K) -> AxisInertia:
    """Combine the measurements of one axis into J with a standard error.

    Each measurement gives J_i by (A.1); J is their robust mean (from five measurements on,
    J_i further than max(k * 1.4826 MAD, 2 %) from the median are rejected: 2 % in J is 1 %
    in the period, far above stopwatch error and far below a miscounted swing). The standard error is the spread of the J_i / sqrt(n); with a single
    trace it is the trace fit's: se(J) = 2 J se(tau) / tau. A single timed period has no
    standard error and is refused. Given uncertainties of r and L (optional) add
    J sqrt((2 sd_r / r)^2 + (sd_L / L)^2) in quadrature, as a systematic term.
    """
    if not measurements:
        raise CalibrationError(f"axis {axis}: no measurements")
    loc = robust_mean([m.inertia for m in measurements], k=k, rel_floor=REJECT_FLOOR)
    kept = [m for m, r in zip(measurements, loc.rejected) if not r]
    se = loc.se
    trace_se = [2.0 * m.inertia * m.period_se / m.period_s for m in kept if m.trace is not None]
    if len(kept) == 1:
        if not trace_se:
            raise CalibrationError(f"{kept[0].where}: axis {axis}: one timed period gives no standard error; "
                                   f"time the swing at least twice (or give a trace_file)")
        se = trace_se[0]
    elif trace_se:
        # never report less than the fits' own uncertainty of the mean
        se = max(se, math.sqrt(sum(s * s for s in trace_se)) / len(kept))
    # the geometry is measured once and shared by the repeats: a systematic error, not averaged down
    geometry = loc.value * float(np.mean([m.geometry_rel_se for m in kept]))
    se = math.hypot(se, geometry)
    return AxisInertia(axis, loc.value, se, tuple(measurements), loc)

