"""The report's failure-detector section: the failure events, the detection and isolation
latency (`companion.review.metrics.detection_latencies`), the detection statistics against
their thresholds, each model's disturbance norm and the mode (docs/fault-tolerance.md).
"""

from __future__ import annotations

import matplotlib
import numpy as np

from companion.review.decimate import envelope, stride
from companion.review.metrics import detection_latencies
from companion.review.sections.content import Figure, Section, Table, event_detail, missing_notes
from companion.review.sections.plotting import decorate_time, legend, new_figure, plot_line, suffix, to_png
from companion.review.views import FlightView


FAILURE_EVENTS = ("rotor_failure_injected", "failure_detected", "rotor_isolated", "mode_switch",
                  "baseline_failure_declared", "crash", "stopped")


def section_detector(views: list[FlightView]) -> Section:
    s = Section("detector", "Failure detector")
    rows = []
    for v in views:
        for t, kind, detail in v.events:
            if kind in FAILURE_EVENTS:
                rows.append(([v.label] if len(views) > 1 else []) + [f"{t:.3f}", kind, event_detail(detail)])
    if rows:
        s.tables.append(Table("Failure events", (["flight"] if len(views) > 1 else []) + ["t (s)", "event", "detail"], rows))
    for v in views:
        tl = v.timeline
        who = "" if len(views) == 1 else f"{v.label}: "
        if tl is None:
            continue
        lat = detection_latencies(tl)
        parts = []
        if tl.injected_at is not None:
            parts.append(f"rotor {tl.injected_rotor} failed at {tl.injected_at:.3f} s")
        if lat.detected_at is not None:
            d = f" (+{1e3 * lat.detection_s:.0f} ms)" if lat.detection_s is not None else ""
            parts.append(f"detected at {lat.detected_at:.3f} s{d}")
        elif tl.injected_at is not None:
            parts.append("not detected" if tl.detector_logged else "detection not logged")
        if lat.isolated_at is not None:
            d = f" (+{1e3 * lat.isolation_s:.0f} ms)" if lat.isolation_s is not None else ""
            parts.append(f"rotor {lat.isolated_rotor} isolated at {lat.isolated_at:.3f} s{d}")
        for t, kind, detail in v.events:
            if kind == "failure_detected" and detail.get("argmin_rotor"):
                parts.append(f"the seed's argmin named rotor {detail['argmin_rotor']}")
            if kind == "baseline_failure_declared":
                parts.append(f"EKF baseline declared rotor {detail.get('rotor')} at {t:.3f} s")
        if parts:
            s.lines.append(who + "; ".join(parts))
    s.notes += missing_notes(views, "/detector", "the detector's statistics, thresholds and per-model norms")
    have = [v for v in views if v.get("/detector") is not None]
    if not have:
        return s
    def pair(stat: str, thr: str) -> bool:
        return any(v.get("/detector").has(stat) for v in have)
    rows = []
    if pair("residual", "residual_threshold"):
        rows.append(("residual", "residual_threshold", "residual (rad/s^2)", "linear", "absolute-attitude residual"))
    if pair("lyapunov", "lyapunov_threshold"):
        rows.append(("lyapunov", "lyapunov_threshold", "Vdot + |xi|^2 (symlog)", "symlog", "Lyapunov statistic"))
    elif pair("vdot", "threshold"):
        rows.append(("vdot", "threshold", "Vdot (symlog)", "symlog", "Vdot estimate"))
    fig, ax = new_figure(len(rows) + 2, 1, row_height=2.3)
    colors = matplotlib.colormaps["tab10"]
    for v in have:
        ch = v.get("/detector")
        t = v.t(ch)
        first = None
        if ch.has("detected"):
            det = ch.flag("detected")
            first = t[np.argmax(det)] if det.any() else None
        for r, (stat, thr, _, _, label) in enumerate(rows):
            if ch.has(stat):
                plot_line(ax[r, 0], t, ch.num(stat), color=v.color, lw=0.9, label=f"{label}{suffix(views, v)}")
            if ch.has(thr):
                plot_line(ax[r, 0], t, ch.num(thr), color="k", ls="--", lw=1, label="threshold" if v.index == 0 else None)
            if first is not None:
                ax[r, 0].axvline(first, color="darkorange", lw=1.5, ls=v.style)
        r = len(rows)
        if ch.has("sigma_norms") and ch.columns["sigma_norms"].ndim == 2:
            norms = ch.num("sigma_norms")
            for j in range(norms.shape[1]):
                plot_line(ax[r, 0], t, norms[:, j], color=colors(j % 10), lw=0.9, ls=v.style,
                      label=("nominal" if j == 0 else f"rotor {j} failed") if v.index == 0 else None)
        if ch.has("argmin_rotor"):
            tt, y = stride(t, ch.num("argmin_rotor"), points=6000)
            ax[r + 1, 0].plot(tt, y, ".", color="gray", ms=2, alpha=0.5, label=f"seed's argmin (3.16){suffix(views, v)}")
        for fld, label, kw in (("mode", "active mode", dict(color=v.color, lw=1.6)),
                               ("isolated_rotor", "isolated rotor", dict(color="purple", lw=1.2, ls=":"))):
            if ch.has(fld):
                tt, y = envelope(t, ch.num(fld))
                ax[r + 1, 0].step(tt, y, where="post", label=f"{label}{suffix(views, v)}", **kw)
    for r, (_, _, ylabel, scale, _) in enumerate(rows):
        ax[r, 0].set_ylabel(ylabel, fontsize=9)
        if scale == "symlog":
            ax[r, 0].set_yscale("symlog", linthresh=1.0)
    ax[len(rows), 0].set_yscale("log")
    ax[len(rows), 0].set_ylabel("|varsigma_xi^(i)| (rad/s^2)", fontsize=9)
    ax[len(rows) + 1, 0].set_ylabel("mode / rotor", fontsize=9)
    for a in ax[:, 0]:
        legend(a, ncol=4)
    decorate_time(ax, views, label_events=False)
    s.figures.append(Figure("detector", "Detection statistics against their thresholds (orange: detection), each "
                            "model's disturbance norm, and the mode", to_png(fig),
                            "The seed isolates the model with the smallest norm (argmin); the signature isolation "
                            "names the rotor whose torque signature matches the change."))
    return s
