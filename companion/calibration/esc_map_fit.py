"""Rotor speed against ESC pulse width, one quadratic per direction (dissertation A.2.3, eq. A.15).

    PWM = a w^2 + b w + c      (w >= 0, forward; w < 0, reverse)                (A.15)

with w the rotor speed (rad/s, negative in reverse) and PWM the pulse width (us): the format
of `esc.map_fwd` / `esc.map_rev` (`companion.models.esc_map`). c is each direction's start pulse;
between the reverse map's c and the forward map's c lies the dead band where the motor
stands still.

The pulse width is set exactly and the speed is what is measured, so each branch is fitted
with residuals in speed: w_i - w(PWM_i; a, b, c), w() the branch's inverse of (A.15) (a
robust nonlinear least squares started from the linear fit of PWM on w^2, w, 1).
Samples with |w| <= the stall speed are "stopped": those inside the dead band (or below a
unidirectional ESC's start pulse) belong to no branch and are not fitted; a stopped sample at
a pulse where the fitted branch turns the motor fast is a tachometer drop-out and is counted as
rejected. Samples outside [pwm_min, pwm_max] are ignored (the ESC clamps there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.calibration import CalibrationError
from companion.calibration.robust import DEFAULT_K, Fit, robust_fit, robust_linear_fit

MIN_BRANCH_POINTS = 6


def speed_on_branch(pwm: np.ndarray, coeffs: np.ndarray, forward: bool) -> np.ndarray:
    """The speed (rad/s) one branch of (A.15) gives at pulse width `pwm` (us).

    Forward: w = 2 (PWM - c) / (b + sqrt(b^2 + 4 a (PWM - c))); reverse (w < 0):
    w = -2 (c - PWM) / (b + sqrt(b^2 - 4 a (c - PWM))): the root through w = 0 at PWM = c,
    continued smoothly past c (negative forward / positive reverse speeds are extrapolation).
    """
    a, b, c = (float(v) for v in coeffs)
    pwm = np.asarray(pwm, float)
    if forward:
        d = pwm - c
        disc = np.maximum(b * b + 4.0 * a * d, 0.0)
        return 2.0 * d / (b + np.sqrt(disc))
    d = c - pwm
    disc = np.maximum(b * b - 4.0 * a * d, 0.0)
    return -2.0 * d / (b + np.sqrt(disc))


def pwm_on_branch(w: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
    """(A.15) itself: PWM (us) = a w^2 + b w + c."""
    a, b, c = coeffs
    w = np.asarray(w, float)
    return (a * w + b) * w + c


@dataclass(frozen=True)
class BranchFit:
    forward: bool
    fit: Fit  # parameters a, b, c; residuals in rad/s
    pwm: np.ndarray  # us, the samples fitted (dropouts included, marked rejected)
    speed: np.ndarray  # rad/s
    limit_pwm: float  # pwm_max (forward) or pwm_min (reverse)
    speed_at_limit: float  # rad/s
    speed_at_limit_se: float
    observed_start: tuple[float, float]  # (last stopped pulse before the branch, first turning pulse) us
    n_dropouts: int  # stopped samples where the branch turns fast (counted in fit.rejected)

    @property
    def coeffs(self) -> np.ndarray:
        return self.fit.params

    @property
    def name(self) -> str:
        return "forward" if self.forward else "reverse"


@dataclass(frozen=True)
class EscMapFit:
    fwd: BranchFit
    rev: BranchFit | None
    pwm_min: float
    pwm_max: float
    n_samples: int
    n_stopped: int  # dead-band / below-start samples, not fitted
    n_outside: int  # outside the PWM limits, ignored
    n_reverse_ignored: int  # reverse samples not fitted (unidirectional)

    @property
    def dead_band(self) -> tuple[float, float] | None:
        return (float(self.rev.coeffs[2]), float(self.fwd.coeffs[2])) if self.rev is not None else None

    def vehicle_updates(self) -> dict[str, list[float]]:
        """Vehicle-file keys this fit sets: esc.map_fwd (and esc.map_rev)."""
        out = {"esc.map_fwd": [float(v) for v in self.fwd.coeffs]}
        if self.rev is not None:
            out["esc.map_rev"] = [float(v) for v in self.rev.coeffs]
        return out


def fit_esc_map(pwm: np.ndarray, speed: np.ndarray, *, reversible: bool, pwm_min: float = 1000.0,
                pwm_max: float = 2000.0, stall_speed: float = 5.0, k: float = DEFAULT_K,
                subject: str = "esc-map") -> EscMapFit:
    """Fit (A.15) to (pulse width us, signed speed rad/s) samples.

    `reversible`: both directions are required (CalibrationError when the reverse branch has
    no samples); otherwise reverse samples are ignored and only map_fwd is fitted.
    """
    pwm = np.asarray(pwm, float)
    speed = np.asarray(speed, float)
    inside = (pwm >= pwm_min) & (pwm <= pwm_max)
    n_outside = int(np.count_nonzero(~inside))
    p, w = pwm[inside], speed[inside]
    moving = np.abs(w) > stall_speed
    fwd_sel = moving & (w > 0)
    rev_sel = moving & (w < 0)
    n_fwd, n_rev = int(np.count_nonzero(fwd_sel)), int(np.count_nonzero(rev_sel))
    if n_fwd == 0:
        raise CalibrationError(f"{subject}: no forward samples (speed > {stall_speed:g} rad/s between "
                               f"{pwm_min:g} and {pwm_max:g} us)")
    if reversible and n_rev == 0:
        raise CalibrationError(f"{subject}: forward samples only, but both directions are required "
                               f"(esc.reversible = true): add reverse samples (speed < 0) or pass --unidirectional")
    for sel, name in ((fwd_sel, "forward"), (rev_sel, "reverse")):
        if (name == "forward" or reversible) and np.count_nonzero(sel) < MIN_BRANCH_POINTS:
            raise CalibrationError(f"{subject}: too few {name} samples ({np.count_nonzero(sel)}); "
                                   f"need at least {MIN_BRANCH_POINTS} pulse widths turning the motor {name}")
    stopped_p = p[~moving]
    if stopped_p.size and n_fwd and n_rev == 0:  # with negative speeds present the data are signed
        centre = float(np.median(stopped_p))
        below = int(np.count_nonzero(p[fwd_sel] < centre))
        if below > max(2, 0.2 * n_fwd) and n_fwd - below > max(2, 0.2 * n_fwd):
            raise CalibrationError(f"{subject}: forward speeds on both sides of the stopped samples (around {centre:.0f} us): "
                                   f"is the speed signed? Reverse speeds must be negative")
    if reversible and np.median(p[fwd_sel]) <= np.median(p[rev_sel]):
        raise CalibrationError(f"{subject}: forward samples lie at lower pulse widths than reverse ones "
                               f"(median {np.median(p[fwd_sel]):.0f} vs {np.median(p[rev_sel]):.0f} us): "
                               f"the speed sign is reversed or the data are not monotonic")

    stopped = ~moving
    fwd, claimed = _fit_branch(p, w, fwd_sel, stopped, True, pwm_max, k, subject)
    rev = None
    if reversible:
        rev, claimed_rev = _fit_branch(p, w, rev_sel, stopped, False, pwm_min, k, subject)
        claimed |= claimed_rev
    # stopped samples a branch claims (drop-outs) are fitted-and-rejected; the rest are the dead band
    n_stopped = int(np.count_nonzero(stopped & ~claimed))
    if rev is not None and rev.coeffs[2] > fwd.coeffs[2]:
        raise CalibrationError(f"{subject}: the reverse start pulse ({rev.coeffs[2]:.1f} us) lies above the forward one "
                               f"({fwd.coeffs[2]:.1f} us): the branches overlap; check the speed signs")
    return EscMapFit(fwd, rev, pwm_min, pwm_max, int(pwm.size), n_stopped, n_outside,
                     0 if reversible else n_rev)


def _fit_branch(p: np.ndarray, w: np.ndarray, sel: np.ndarray, stopped: np.ndarray, forward: bool,
                limit: float, k: float, subject: str) -> tuple[BranchFit, np.ndarray]:
    name = "forward" if forward else "reverse"
    label = f"{subject}: {name} branch"
    ps, ws = p[sel], w[sel]
    # start: PWM as a quadratic in w (linear least squares), then the same in speed residuals
    lin = robust_linear_fit(np.column_stack([ws**2, ws, np.ones_like(ws)]), ps, ("a", "b", "c"), k=k, subject=label)
    x0 = lin.params
    if x0[1] <= 0:
        raise CalibrationError(f"{label}: pulse width does not rise with speed (b = {x0[1]:.3g} us s/rad); "
                               f"the data are not monotonic")
    first = robust_fit(lambda q: ws - speed_on_branch(ps, q, forward), x0, ws, ("a", "b", "c"), k=k, subject=label)
    coeffs = first.params
    # stopped samples where this branch turns the motor clearly: tachometer drop-outs
    model = speed_on_branch(p, coeffs, forward)
    sigma = max(first.rms, 1e-6)
    dropouts = stopped & (np.abs(model) > max(10.0 * sigma, 0.2 * np.max(np.abs(ws))))
    dropouts &= (p > coeffs[2]) if forward else (p < coeffs[2])
    ps_all = np.concatenate([ps, p[dropouts]])
    ws_all = np.concatenate([ws, w[dropouts]])
    pre = np.concatenate([np.zeros(ps.size, bool), np.ones(int(np.count_nonzero(dropouts)), bool)])
    fit = robust_fit(lambda q: ws_all - speed_on_branch(ps_all, q, forward), coeffs, ws_all, ("a", "b", "c"),
                     k=k, subject=label, pre_rejected=pre)
    coeffs = fit.params
    if coeffs[1] <= 0:
        raise CalibrationError(f"{label}: pulse width does not rise with speed (b = {coeffs[1]:.3g}); data not monotonic")
    if not _monotonic_to(coeffs, forward, limit):
        raise CalibrationError(f"{label}: the fitted map turns back before {limit:g} us "
                               f"(a = {coeffs[0]:.3g}, b = {coeffs[1]:.3g}): not monotonic over the PWM range")
    w_lim = float(speed_on_branch(np.array([limit]), coeffs, forward)[0])
    grad = np.array([(float(speed_on_branch(np.array([limit]), coeffs + dq, forward)[0]) - w_lim) / dq[i]
                     for i, dq in enumerate(np.diag(np.maximum(np.abs(coeffs), 1e-12) * 1e-6))])
    w_lim_se = math.sqrt(max(float(grad @ fit.cov @ grad), 0.0))
    # the observed start: last stopped pulse on this side of the dead band, first turning pulse
    kept = ~fit.rejected[: ps.size]
    turning = ps[kept]
    if forward:
        first_turn = float(np.min(turning))
        below = p[stopped & ~dropouts & (p < first_turn)]
        last_stop = float(np.max(below)) if below.size else math.nan
    else:
        first_turn = float(np.max(turning))
        above = p[stopped & ~dropouts & (p > first_turn)]
        last_stop = float(np.min(above)) if above.size else math.nan
    return BranchFit(forward, fit, ps_all, ws_all, limit, w_lim, w_lim_se, (last_stop, first_turn),
                     int(np.count_nonzero(dropouts))), dropouts


def _monotonic_to(coeffs: np.ndarray, forward: bool, limit: float) -> bool:
    """Does the branch's PWM move monotonically away from c until it reaches `limit`?
    (The same test as `companion.config.vehicle._check_esc_maps`.)"""
    a, b, c = coeffs
    if not forward:  # mirror w -> -w: PWM' = -PWM rises with -w
        a, c, limit = -a, -c, -limit
    if b <= 0:
        return False
    if a >= 0:
        return True
    return c - b * b / (4.0 * a) >= limit
