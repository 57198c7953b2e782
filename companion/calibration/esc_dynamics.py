"""ESC/motor time constant and direction-reversal time (dissertation A.2.2, eq. A.10; fig. A.8).

    tau_m w' = w_des - w                                                       (A.10)

A step of the command at t0 from a steady speed w0 to w_des gives
w(t) = w_f + (w0 - w_f) exp(-(t - t0 - d)/tau_m) for t >= t0 + d (w0 before), where d is a
transport delay (d = 0 for the pure first-order model of A.10). All same-direction steps of
all traces are fitted together: one tau_m (and d), with each step's start and final speed as
free parameters, so an imperfect ESC map does not bias tau_m. Both models (without and with
delay) are fitted; the delay is kept when an F-test on the common inliers says it improves
the fit (p < 0.001) and it exceeds half a sample interval.

Reversal (fig. A.8): a command from forward (hover) speed to a reverse speed makes the ESC
brake the motor to a stop, dwell, restart it backwards and run up. The vehicle file's
`esc.reversal_time_s` is the time from the reverse command to 90 % of the final reverse
speed; it is measured on each forward-to-reverse step, model-free: the final speed is the
median of the segment's last fifth, and the 90 % crossing time comes from a robust line
through the samples (5-sample running median, no outliers) nearest the crossing.

Steps are found where the command column changes (`command_rad_s`, or `pwm_us`: only the
instants matter, not the values). Steps that start or end at standstill (|w| <= the stall
speed) include the motor's start-up and are not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import special

from companion.calibration import CalibrationError
from companion.calibration.robust import (DEFAULT_K, Fit, Location, mad_sigma, robust_fit, robust_linear_fit,
                                          robust_mean, running_median)

MIN_SEGMENT = 10  # samples in a step's segment
TAIL = 0.2  # fraction of a segment taken as settled


@dataclass(frozen=True)
class Step:
    """One command change and the samples until the next one."""

    kind: str  # "step" | "reversal" (forward -> reverse) | "unreversal" | "start-stop" | "short"
    source: str  # "file: line N" of the command change
    t0: float  # s, the command change (first sample with the new command)
    t: np.ndarray  # s, samples from t0 to the next change
    w: np.ndarray  # rad/s
    w_before: float  # rad/s, settled speed before the change
    w_after: float  # rad/s, settled speed at the end of the segment


def find_steps(t: np.ndarray, command: np.ndarray, speed: np.ndarray, *, stall_speed: float = 5.0,
               source: str = "trace", lines: np.ndarray | None = None, signed_command: bool = True) -> list[Step]:
    """Split a trace at its command changes and classify each step.

    `signed_command`: the command is a signed speed (command_rad_s), so a sign change of the
    command with no sign change of the speed means an unsigned speed column (an error).
    Pass False for a pulse-width command."""
    t = np.asarray(t, float)
    command = np.asarray(command, float)
    w = np.asarray(speed, float)
    lines = np.arange(2, t.size + 2) if lines is None else lines
    scale = float(np.max(np.abs(command))) if command.size else 0.0
    # a change of more than 2 % of the command's range is a step; less is jitter of a logged command
    threshold = max(1e-9 * (scale + 1.0), 0.02 * float(np.ptp(command)) if command.size else 0.0)
    change = np.flatnonzero(np.abs(np.diff(command)) > threshold) + 1
    # a command that moves over a few consecutive samples is one step, starting at the first
    starts: list[int] = []
    for i in change:
        if starts and i - starts[-1] < 3:
            continue
        starts.append(int(i))
    bounds = [0, *starts, t.size]
    steps = []
    for j, i0 in enumerate(starts):
        prev = slice(bounds[j], i0)
        seg = slice(i0, bounds[j + 2])
        ws = w[seg]
        where = f"{source}: line {int(lines[i0])}"
        if ws.size < MIN_SEGMENT or (i0 - bounds[j]) < 3:
            steps.append(Step("short", where, float(t[i0]), t[seg], ws, math.nan, math.nan))
            continue
        w_before = _tail_median(w[prev])
        w_after = _tail_median(ws)
        if abs(w_before) <= stall_speed or abs(w_after) <= stall_speed:
            kind = "start-stop"
        elif w_before > 0 > w_after:
            kind = "reversal"
        elif w_before < 0 < w_after:
            kind = "unreversal"
        else:
            kind = "step"
            c0, c1 = float(np.median(command[prev])), float(command[i0])
            if signed_command and c0 * c1 < 0:
                raise CalibrationError(f"{where}: the command reverses ({c0:.0f} -> {c1:.0f} rad/s) but the speed keeps "
                                       f"its sign ({w_before:.0f} -> {w_after:.0f} rad/s): the speed column must be "
                                       f"signed (negative in reverse)")
        steps.append(Step(kind, where, float(t[i0]), t[seg], ws, w_before, w_after))
    return steps


def _tail_median(x: np.ndarray) -> float:
    n = max(3, int(math.ceil(TAIL * x.size)))
    return float(np.median(x[-n:]))


# -- first-order fit -------------------------------------------------------------------------------

@dataclass(frozen=True)
class FirstOrderFit:
    """Joint fit of all steps: parameters tau_s, [delay_s], then w0_k, wf_k per step."""

    fit: Fit
    delay: bool
    steps: tuple[Step, ...]

    @property
    def tau(self) -> float:
        return self.fit.value("tau_s")

    @property
    def tau_se(self) -> float:
        return self.fit.se("tau_s")

    @property
    def delay_s(self) -> float:
        return self.fit.value("delay_s") if self.delay else 0.0

    @property
    def delay_se(self) -> float:
        return self.fit.se("delay_s") if self.delay else 0.0

    def model(self, k: int, t: np.ndarray) -> np.ndarray:
        """The fitted response of step k at times t (s)."""
        q = self.fit.params
        base = 2 if self.delay else 1
        return _response(np.asarray(t, float) - self.steps[k].t0 - self.delay_s, self.tau, q[base + 2 * k], q[base + 2 * k + 1])


@dataclass(frozen=True)
class TimeConstantResult:
    chosen: FirstOrderFit
    without_delay: FirstOrderFit
    with_delay: FirstOrderFit | None
    p_value: float  # F-test of the delay (NaN when not fitted)
    per_step_tau: tuple[tuple[float, float], ...]  # (tau, se) of each step alone, delay as chosen

    @property
    def delay_significant(self) -> bool:
        return self.chosen.delay


def _response(s: np.ndarray, tau: float, w0: float, wf: float) -> np.ndarray:
    e = np.exp(-np.clip(s, 0.0, None) / tau)
    return np.where(s < 0.0, w0, wf + (w0 - wf) * e)


def _fit_steps(steps: list[Step], delay: bool, x0_tau: float, k: float, subject: str,
               delay_fixed: float | None = None, pre_rejected: np.ndarray | None = None) -> FirstOrderFit:
    t = np.concatenate([s.t for s in steps])
    w = np.concatenate([s.w for s in steps])
    which = np.concatenate([np.full(s.t.size, i) for i, s in enumerate(steps)])
    t0 = np.array([s.t0 for s in steps])[which]
    base = 2 if delay else 1
    names = ["tau_s"] + (["delay_s"] if delay else [])
    x0 = [x0_tau] + ([0.5 * _dt(steps)] if delay else [])
    for i, s in enumerate(steps):
        names += [f"w0_{i + 1}", f"wf_{i + 1}"]
        x0 += [s.w_before, s.w_after]
    fixed_d = 0.0 if delay_fixed is None else delay_fixed
    n = len(names)

    def parts(q):
        d = q[1] if delay else fixed_d
        s = t - t0 - d
        e = np.exp(-np.clip(s, 0.0, None) / q[0])
        w0 = q[base + 2 * which]
        wf = q[base + 2 * which + 1]
        return s, e, w0, wf

    def resid(q):
        s, e, w0, wf = parts(q)
        return w - np.where(s < 0.0, w0, wf + (w0 - wf) * e)

    def jac(q):
        s, e, w0, wf = parts(q)
        on = s >= 0.0
        J = np.zeros((t.size, n))
        J[:, 0] = np.where(on, (w0 - wf) * e * s / q[0] ** 2, 0.0)
        if delay:
            J[:, 1] = np.where(on, (w0 - wf) * e / q[0], 0.0)
        rows = np.arange(t.size)
        J[rows, base + 2 * which] = np.where(on, e, 1.0)
        J[rows, base + 2 * which + 1] = np.where(on, 1.0 - e, 0.0)
        return -J

    lo = [1e-4] + ([0.0] if delay else []) + [-np.inf] * (2 * len(steps))
    hi = [10.0] + ([0.25] if delay else []) + [np.inf] * (2 * len(steps))
    fit = robust_fit(resid, x0, w, names, jac=jac, bounds=(lo, hi), k=k, subject=subject, pre_rejected=pre_rejected)
    return FirstOrderFit(fit, delay, tuple(steps))


def fit_time_constant(steps: list[Step], *, allow_delay: bool = True, k: float = DEFAULT_K,
                      subject: str = "esc-dynamics") -> TimeConstantResult:
    """tau_m (A.10) from same-direction steps, with and without a transport delay."""
    use = [s for s in steps if s.kind == "step"]
    if not use:
        raise CalibrationError(f"{subject}: no usable steps (same-direction steps between two turning speeds)")
    x0 = float(np.median([_tau_guess(s) for s in use]))
    without = _fit_steps(use, False, x0, k, f"{subject}: first-order fit")
    with_d, p_value, chosen = None, math.nan, without
    if allow_delay:
        with_d = _fit_steps(use, True, without.tau, k, f"{subject}: first-order fit with delay")
        # compare on the general model's inliers: the samples right after each step, which the
        # delay explains, are the ones the no-delay fit would otherwise reject as "outliers"
        kept = ~with_d.fit.rejected
        nested = _fit_steps(use, False, without.tau, np.inf, f"{subject}: first-order fit",
                            pre_rejected=with_d.fit.rejected)
        rss0 = float(np.sum(nested.fit.residuals[kept] ** 2))
        rss1 = float(np.sum(with_d.fit.residuals[kept] ** 2))
        dof = int(np.count_nonzero(kept)) - len(with_d.fit.names)
        if rss1 > 0 and dof > 0:
            F = max(rss0 - rss1, 0.0) / (rss1 / dof)
            p_value = float(special.fdtrc(1, dof, F))
        if p_value < 1e-3 and with_d.delay_s > 0.5 * _dt(use):
            chosen = with_d
    per_step = []
    for s in use:
        try:
            one = _fit_steps([s], False, chosen.tau, k, f"{s.source}: step", delay_fixed=chosen.delay_s)
            per_step.append((one.tau, one.tau_se))
        except CalibrationError:
            per_step.append((math.nan, math.nan))
    return TimeConstantResult(chosen, without, with_d, p_value, tuple(per_step))


def _tau_guess(s: Step) -> float:
    """Time to 63 % of the step (s), a start point for the fit."""
    frac = (s.w - s.w_before) / (s.w_after - s.w_before) if s.w_after != s.w_before else np.zeros_like(s.w)
    hit = np.flatnonzero(running_median(frac, 5) >= 1.0 - math.exp(-1.0))
    return float(max(s.t[hit[0]] - s.t0, _dt([s]))) if hit.size else 0.05


def _dt(steps: list[Step]) -> float:
    return float(np.median(np.concatenate([np.diff(s.t) for s in steps if s.t.size > 1])))


# -- reversal -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Reversal:
    """Timing of one direction reversal (all times from the command, s)."""

    step: Step
    time_s: float  # to 90 % of the final speed
    se: float
    stop_s: float  # |w| first at or below the stall speed (braked to a stop)
    restart_s: float  # first turning the new way (beyond the stall speed)
    w_final: float  # rad/s
    smooth: np.ndarray = field(repr=False)  # 5-sample running median of the segment

    @property
    def forward_to_reverse(self) -> bool:
        return self.step.kind == "reversal"


def reversal_timing(step: Step, *, stall_speed: float = 5.0, k: float = DEFAULT_K) -> Reversal:
    """Time from the reverse command to 90 % of the final reverse speed (the vehicle file's
    esc.reversal_time_s); works the same way for reverse-to-forward steps."""
    t, w = step.t, step.w
    ws = running_median(w, 5)
    wf = step.w_after
    target = 0.9 * wf
    beyond = (ws <= target) if wf < 0 else (ws >= target)
    hit = np.flatnonzero(beyond)
    if not hit.size:
        raise CalibrationError(f"{step.source}: the reversal never reaches 90 % of its final speed {wf:.0f} rad/s")
    j = int(hit[0])
    if j >= int((1.0 - TAIL) * t.size):
        raise CalibrationError(f"{step.source}: the reversal does not settle before the next command "
                               f"(90 % of the final speed only at {t[j] - step.t0:.3f} s of {t[-1] - step.t0:.3f} s); "
                               f"hold the reverse command longer")
    stop = np.flatnonzero(np.abs(ws) <= stall_speed)
    stop_s = float(t[stop[0]] - step.t0) if stop.size else math.nan
    turning = np.flatnonzero((ws < -stall_speed) if wf < 0 else (ws > stall_speed))
    turning = turning[turning > (stop[0] if stop.size else 0)]
    restart_s = float(t[turning[0]] - step.t0) if turning.size else math.nan
    # robust line through the samples around the crossing: t90 and its standard error
    lo, hi = max(j - 3, 0), min(j + 4, t.size)
    tt, wwin = t[lo:hi] - t[j], w[lo:hi]
    t90 = math.nan
    se = math.nan
    if tt.size >= 5:
        try:
            line = robust_linear_fit(np.column_stack([np.ones_like(tt), tt]), wwin, ("w", "slope"), k=k,
                                     subject=f"{step.source}: reversal crossing")
            c0, c1 = line.params
            if c1 != 0.0 and (c1 < 0) == (wf < 0):
                dtc = (target - c0) / c1
                if abs(dtc) <= (tt[-1] - tt[0]):
                    g = np.array([-1.0 / c1, -dtc / c1])
                    t90 = float(t[j] + dtc - step.t0)
                    se = math.sqrt(max(float(g @ line.cov @ g), 0.0))
        except CalibrationError:
            pass
    if not math.isfinite(t90):  # fall back on interpolating the smoothed trace
        a, b = ws[j - 1] if j > 0 else ws[j], ws[j]
        frac = (target - a) / (b - a) if b != a else 1.0
        t0 = t[j - 1] if j > 0 else t[j]
        t90 = float(t0 + frac * (t[j] - t0) - step.t0)
        slope = (b - a) / (t[j] - t0) if j > 0 and t[j] > t0 else math.nan
        se = mad_sigma(w - ws) / abs(slope) if slope and math.isfinite(slope) else math.nan
    dt = float(np.median(np.diff(t)))
    se = math.hypot(se if math.isfinite(se) else 0.0, dt / math.sqrt(12.0))  # plus the sampling resolution
    return Reversal(step, t90, se, stop_s, restart_s, wf, ws)


def combine_reversals(reversals: list[Reversal], *, k: float = DEFAULT_K) -> tuple[float, float, Location]:
    """Mean reversal time (s) and its standard error over several reversals."""
    loc = robust_mean([r.time_s for r in reversals], k=k)
    kept = [r for r, bad in zip(reversals, loc.rejected) if not bad]
    own = math.sqrt(sum(r.se**2 for r in kept)) / len(kept)
    se = own if len(kept) == 1 else max(loc.se, own)
    return loc.value, se, loc

