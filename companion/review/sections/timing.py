"""The report's loop-timing section: tick period, latency and compute time (percentiles from
`companion.review.metrics.percentile`), their histograms and the period over the flight.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure as MplFigure

from companion.review.metrics import percentile, tick_periods
from companion.review.sections.content import Figure, Section, Table
from companion.review.sections.plotting import DPI, WIDTH_IN, decorate_time, legend, plot_line, suffix, to_png
from companion.review.views import FlightView


def section_timing(views: list[FlightView]) -> Section:
    s = Section("timing", "Loop timing")
    hist, rows = [], []
    for v in views:
        ch = v.get("/timing")
        who = "" if len(views) == 1 else f"{v.label}: "
        if ch is not None and ch.has("period_s"):
            per = ch.num("period_s")
            entry = {"period": per, "t": v.t(ch)}
            if ch.has("latency_s"):
                entry["latency"] = ch.num("latency_s")
            if ch.has("compute_s"):
                entry["compute"] = ch.num("compute_s")
            over = ch.flag("overrun") if ch.has("overrun") else np.zeros(len(per), bool)
            entry["overrun"] = over
            hist.append((v, entry))
        else:
            src = next((c for c in (v.get("/command"), v.get("/measurement")) if c is not None), None)
            if src is None:
                s.notes.append(f"{who}no /timing channel and no tick times to derive a period from.")
                continue
            s.notes.append(f"{who}no /timing channel in this log: tick period from the {src.topic} sample times "
                           "(no latency or compute time; the in-process simulator does not log them).")
            t = v.t(src)
            period = tick_periods(src.t)
            hist.append((v, {"period": period, "t": t[1:], "overrun": np.zeros(len(period), bool)}))
    if not hist:
        return s
    for v, e in hist:
        per = e["period"] * 1e3
        row = [v.label, f"{percentile(per, 50):.3f}", f"{percentile(per, 99):.3f}", f"{np.nanmax(per) if len(per) else math.nan:.3f}"]
        for key in ("latency", "compute"):
            x = e.get(key)
            row += [f"{percentile(x * 1e3, 50):.3f}", f"{percentile(x * 1e3, 99):.3f}"] if x is not None else ["-", "-"]
        row.append(str(int(e["overrun"].sum())))
        rows.append(row)
    s.tables.append(Table("Tick timing (ms)", ["flight", "period p50", "period p99", "period max", "latency p50", "latency p99",
                                               "compute p50", "compute p99", "overruns"], rows))
    fig = MplFigure(figsize=(WIDTH_IN, 5.8), dpi=DPI)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(2, 3, left=0.8 / WIDTH_IN, right=1 - 0.15 / WIDTH_IN, bottom=0.5 / 5.8, top=1 - 0.35 / 5.8,
                          hspace=0.45, wspace=0.18)
    axh = [fig.add_subplot(gs[0, i]) for i in range(3)]
    axt = fig.add_subplot(gs[1, :])
    for a in axh + [axt]:
        a.grid(True, alpha=0.3)
        a.tick_params(labelsize=8)
    for v, e in hist:
        for a, key, title in zip(axh, ("period", "latency", "compute"), ("tick period", "latency (sample -> command)", "compute")):
            x = e.get(key)
            if x is None:
                continue
            x = x[np.isfinite(x)] * 1e3
            if len(x) == 0:
                continue
            lo, hi = np.percentile(x, [0.01, 99.99])
            med = float(np.median(x))
            if hi - lo < 0.02 * abs(med) or hi - lo < 1e-3:  # (nearly) constant: show it centred in +-10 %
                lo, hi = med - max(0.1 * abs(med), 1e-3), med + max(0.1 * abs(med), 1e-3)
            a.hist(np.clip(x, lo, hi), bins=120, range=(lo, hi), histtype="step", color=v.color, ls=v.style, lw=1.2,
                   label=v.label if len(views) > 1 else None)
            a.set_yscale("log")
            a.set_title(title, fontsize=9)
            a.set_xlabel("ms (clipped to 0.01-99.99 %)", fontsize=8)
        plot_line(axt, e["t"], e["period"] * 1e3, color=v.color, lw=0.8, label=f"tick period{suffix(views, v)}")
        over = e["overrun"]
        if over.any():
            axt.plot(e["t"][over], e["period"][over] * 1e3, "x", color="red", ms=4, label=f"overruns ({over.sum()}){suffix(views, v)}")
    for a, key in zip(axh, ("period", "latency", "compute")):
        if not any(e.get(key) is not None for _, e in hist):
            a.text(0.5, 0.5, f"no {key} in this log", ha="center", va="center", transform=a.transAxes, color="gray")
            a.set_xticks([])
            a.set_yticks([])
    axt.set_ylabel("period (ms)", fontsize=9)
    axt.ticklabel_format(axis="y", useOffset=False)
    top = max(float(np.nanmax(e["period"])) * 1e3 for _, e in hist if len(e["period"]))
    axt.set_ylim(0, top * 1.1 if top > 0 else 1)
    legend(axt)
    if len(views) > 1:
        legend(axh[0])
    decorate_time([axt], views, label_events=False)
    s.figures.append(Figure("timing", "Tick period, latency and compute time; the period over the flight", to_png(fig)))
    return s
