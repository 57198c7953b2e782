"""PNG figures of the calibration fits: data, fit and residuals (matplotlib, Agg canvas).

Figures are drawn on `matplotlib.figure.Figure` with an explicit `FigureCanvasAgg`, so
nothing here touches pyplot's global state or needs a display. Rejected outliers are drawn
as red crosses, samples not fitted (stopped motor, dead band) in grey.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from companion.calibration.esc_dynamics import Reversal, TimeConstantResult
from companion.calibration.esc_map_fit import EscMapFit, speed_on_branch
from companion.calibration.pendulum import AxisInertia, OscillationFit
from companion.calibration.thrust_fit import ThrustFit

KEPT = dict(s=10, color="tab:blue", label="data", zorder=2)
REJECTED = dict(s=28, color="tab:red", marker="x", label="rejected", zorder=3)


def _figure(rows: int, cols: int = 1, size=(8.0, 6.0)):
    fig = Figure(figsize=size, dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, gridspec_kw={"height_ratios": [3, 1] if rows == 2 else None})
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def _scatter(ax, x, y, rejected) -> None:
    ax.scatter(x[~rejected], y[~rejected], **KEPT)
    if np.any(rejected):
        ax.scatter(x[rejected], y[rejected], **REJECTED)


def plot_esc_map(result: EscMapFit, path: Path, pwm: np.ndarray, speed: np.ndarray) -> Path:
    """Speed against pulse width with both branches of (A.15); residuals (rad/s) below."""
    fig, ax = _figure(2)
    top, bottom = ax[0, 0], ax[1, 0]
    top.scatter(pwm, speed, s=8, color="0.7", label="all samples", zorder=1)
    for branch in (result.fwd, result.rev):
        if branch is None:
            continue
        _scatter(top, branch.pwm, branch.speed, branch.fit.rejected)
        a, b, c = branch.coeffs
        grid = np.linspace(c, branch.limit_pwm, 200)
        top.plot(grid, speed_on_branch(grid, branch.coeffs, branch.forward), color="k", lw=1.2,
                 label=f"{branch.name}: PWM = {a:.4g} w^2 + {b:.4g} w + {c:.1f}")
        _scatter(bottom, branch.pwm, branch.fit.residuals, branch.fit.rejected)
    if result.dead_band is not None:
        lo, hi = result.dead_band
        top.axvspan(lo, hi, color="tab:orange", alpha=0.2, label=f"dead band {lo:.0f}-{hi:.0f} us")
    _dedupe_legend(top)
    top.set_ylabel("rotor speed (rad/s)")
    top.set_title("ESC map (A.15)")
    bottom.axhline(0.0, color="k", lw=0.8)
    bottom.set_xlabel("pulse width (us)")
    bottom.set_ylabel("residual (rad/s)")
    return _save(fig, path)


def plot_thrust(result: ThrustFit, path: Path) -> Path:
    """Force against speed per direction (A.16), and torque against force when measured."""
    cols = 2 if result.drag is not None else 1
    fig, ax = _figure(2, cols, size=(8.0 * cols * 0.75 + 2, 6.0))
    top, bottom = ax[0, 0], ax[1, 0]
    for d in (result.fwd, result.rev):
        if d is None:
            continue
        _scatter(top, d.speed, d.force, d.fit.rejected)
        grid = np.linspace(0.0, np.max(np.abs(d.speed)), 200) * (1 if d.forward else -1)
        sign = 1.0 if d.forward else -1.0
        top.plot(grid, sign * d.coeff * grid**2, color="k", lw=1.2,
                 label=f"{'c+' if d.forward else 'c-'} = {d.coeff:.5g} N s^2")
        _scatter(bottom, d.speed, d.fit.residuals, d.fit.rejected)
    _dedupe_legend(top)
    top.set_title("Thrust (A.16)")
    top.set_ylabel("force (N)")
    bottom.axhline(0.0, color="k", lw=0.8)
    bottom.set_xlabel("rotor speed (rad/s)")
    bottom.set_ylabel("residual (N)")
    if result.drag is not None:
        dr = result.drag
        t2, b2 = ax[0, 1], ax[1, 1]
        _scatter(t2, dr.force, dr.torque, dr.fit.rejected)
        grid = np.linspace(np.min(dr.force), np.max(dr.force), 50)
        t2.plot(grid, dr.fit.value("b") * grid, color="k", lw=1.2, label=f"b = {dr.ratio:.4g} m")
        _dedupe_legend(t2)
        t2.set_title("Yaw torque = b f")
        t2.set_ylabel("torque (N m)")
        _scatter(b2, dr.force, dr.fit.residuals, dr.fit.rejected)
        b2.axhline(0.0, color="k", lw=0.8)
        b2.set_xlabel("force (N)")
        b2.set_ylabel("residual (N m)")
    return _save(fig, path)


def plot_steps(result: TimeConstantResult, path: Path) -> Path:
    """Every step's samples against time from its command with the fitted response (A.10)."""
    chosen = result.chosen
    fig, ax = _figure(2)
    top, bottom = ax[0, 0], ax[1, 0]
    offset = 0
    for k, step in enumerate(chosen.steps):
        n = step.t.size
        rej = chosen.fit.rejected[offset: offset + n]
        res = chosen.fit.residuals[offset: offset + n]
        s = step.t - step.t0
        _scatter(top, s, step.w, rej)
        top.plot(s, chosen.model(k, step.t), color="k", lw=1.0, label="fit")
        _scatter(bottom, s, res, rej)
        offset += n
    label = f"tau_m = {chosen.tau * 1e3:.1f} ms" + (f", delay {chosen.delay_s * 1e3:.1f} ms" if chosen.delay else "")
    top.set_title(f"Step responses: {label}")
    _dedupe_legend(top)
    top.set_ylabel("rotor speed (rad/s)")
    bottom.axhline(0.0, color="k", lw=0.8)
    bottom.set_xlabel("time from the command (s)")
    bottom.set_ylabel("residual (rad/s)")
    return _save(fig, path)


def plot_reversals(reversals: Sequence[Reversal], path: Path) -> Path:
    """Each reversal against time from its command, the 90 % level and the reversal time."""
    fig, ax = _figure(1, size=(8.0, 4.5))
    top = ax[0, 0]
    for i, r in enumerate(reversals):
        s = r.step.t - r.step.t0
        line, = top.plot(s, r.step.w, lw=0.8, alpha=0.6)
        top.plot(s, r.smooth, lw=1.4, color=line.get_color())
        top.axvline(r.time_s, color=line.get_color(), ls="--", lw=1.0)
        top.axhline(0.9 * r.w_final, color=line.get_color(), ls=":", lw=1.0)
        top.annotate(f"{r.time_s:.3f} s", (r.time_s, 0.9 * r.w_final), textcoords="offset points",
                     xytext=(5, 5 + 12 * i), color=line.get_color())
    top.axhline(0.0, color="k", lw=0.6)
    top.set_title("Direction reversal: command at t = 0 -> 90 % of the final speed")
    top.set_xlabel("time from the command (s)")
    top.set_ylabel("rotor speed (rad/s)")
    return _save(fig, path)


def plot_oscillation(osc: OscillationFit, path: Path, title: str) -> Path:
    """A swing trace with its damped-sinusoid fit and residuals."""
    fig, ax = _figure(2)
    top, bottom = ax[0, 0], ax[1, 0]
    _scatter(top, osc.t, osc.x, osc.fit.rejected)
    grid = np.linspace(osc.t[0], osc.t[-1], 4000)
    top.plot(grid, osc.model(grid), color="k", lw=1.0, label=f"fit: period {osc.period_s:.4f} s")
    _dedupe_legend(top)
    top.set_title(title)
    top.set_ylabel("angle (rad) or rate (rad/s)")
    _scatter(bottom, osc.t, osc.fit.residuals, osc.fit.rejected)
    bottom.axhline(0.0, color="k", lw=0.8)
    bottom.set_xlabel("time (s)")
    bottom.set_ylabel("residual")
    return _save(fig, path)


def plot_inertia(results: Sequence[AxisInertia], path: Path) -> Path:
    """Each measurement's J by (A.1) per axis, with the mean and its 95 % band."""
    fig, ax = _figure(1, len(results), size=(3.2 * len(results) + 1, 4.0))
    for i, res in enumerate(results):
        a = ax[0, i]
        J = res.location.values
        x = np.arange(J.size)
        _scatter(a, x, J, res.location.rejected)
        a.axhline(res.inertia, color="k", lw=1.0)
        a.axhspan(res.inertia - 1.96 * res.se, res.inertia + 1.96 * res.se, color="tab:blue", alpha=0.15)
        a.set_title(f"J{res.axis} = {res.inertia:.5g} kg m^2")
        a.set_xlabel("measurement")
        if i == 0:
            a.set_ylabel("J (kg m^2), (A.1)")
    return _save(fig, path)


def _dedupe_legend(ax) -> None:
    handles, labels = ax.get_legend_handles_labels()
    seen: dict[str, object] = {}
    for h, lab in zip(handles, labels):
        seen.setdefault(lab, h)
    ax.legend(list(seen.values()), list(seen.keys()), fontsize=8, loc="best")
