"""The report's link section: the link counters at the end, traffic rates and error counts, the
bridge's state and command age.
"""

from __future__ import annotations

import numpy as np

from companion.review.sections.content import Figure, Section, Table, fmt, missing_notes
from companion.review.sections.plotting import decorate_time, legend, new_figure, plot_line, suffix, to_png
from companion.review.views import FlightView


def section_link(views: list[FlightView]) -> Section:
    s = Section("link", "Link and bridge")
    s.notes += missing_notes(views, "/link", "message, drop and error counters")
    s.notes += missing_notes(views, "/bridge_status", "the flight controller bridge's state")
    links = [v for v in views if v.get("/link") is not None]
    bridges = [v for v in views if v.get("/bridge_status") is not None]
    if links:
        keys = []
        for v in links:
            keys += [k for k in v.get("/link").columns if k != "t" and k not in keys]
        rows = []
        for k in keys:
            row = [k]
            for v in views:
                ch = v.get("/link")
                col = ch.columns.get(k) if ch is not None else None
                row.append(fmt(col[-1].item()) if col is not None and col.dtype != object and len(col) else "-")
            rows.append(row)
        s.tables.append(Table("Link counters at the end of the flight (last /link message)", ["counter"] + [v.label for v in views], rows))
    if not links and not bridges:
        return s
    fig, ax = new_figure(4 if bridges else 2, 1, row_height=2.0)
    for v in links:
        ch = v.get("/link")
        t = v.t(ch)
        if ch.has("rx_msgs") and len(t) > 1:
            dt = np.diff(t)
            with np.errstate(divide="ignore", invalid="ignore"):
                rate = np.where(dt > 0, np.diff(ch.num("rx_msgs")) / dt, np.nan)
            plot_line(ax[0, 0], t[1:], rate, color=v.color, lw=1, ls=v.style, label=f"received msgs/s{suffix(views, v)}")
            if ch.has("tx_msgs"):
                with np.errstate(divide="ignore", invalid="ignore"):
                    tx = np.where(dt > 0, np.diff(ch.num("tx_msgs")) / dt, np.nan)
                plot_line(ax[0, 0], t[1:], tx, color=v.color, lw=0.8, ls=":", label=f"sent msgs/s{suffix(views, v)}")
        colors = {"rx_errors": "red", "rx_dropped": "darkorange", "mocap_rejected": "purple", "watchdog_events": "black"}
        for k, c in colors.items():
            if ch.has(k):
                ax[1, 0].step(t, ch.num(k), where="post", color=c, ls=v.style, lw=1, label=f"{k.replace('_', ' ')}{suffix(views, v)}")
    ax[0, 0].set_ylabel("rate (1/s)", fontsize=9)
    ax[1, 0].set_ylabel("count (cumulative)", fontsize=9)
    if bridges:
        for v in bridges:
            ch = v.get("/bridge_status")
            t = v.t(ch)
            if ch.has("state"):
                states = [str(x) for x in ch.text("state")]
                names = list(dict.fromkeys(states))
                code = np.array([names.index(x) for x in states], dtype=float)
                ax[2, 0].step(t, code + 0.05 * v.index, where="post", color=v.color, lw=1.2, label=f"state{suffix(views, v)}")
                ax[2, 0].set_yticks(range(len(names)), [""] * len(names))
                if v.index == 0:  # state names inside the axes (they are too long for tick labels)
                    for i, name in enumerate(names):
                        ax[2, 0].text(0.995, i + 0.08, name, transform=ax[2, 0].get_yaxis_transform(), fontsize=7,
                                      ha="right", va="bottom", color="0.3")
                ax[2, 0].set_ylim(-0.45, len(names) - 0.35)
            if ch.has("armed"):
                ax[2, 0].fill_between(t, -0.3, -0.1, where=ch.flag("armed"), step="post", color="tab:green", alpha=0.5,
                                      label="armed" if v.index == 0 else None)
            if ch.has("last_command_age_ms"):
                age = ch.num("last_command_age_ms").copy()
                age[age > 1e7] = np.nan  # "no command yet" sentinels (a 32-bit maximum)
                plot_line(ax[3, 0], t, age, color=v.color, lw=1, ls=v.style, label=f"last command age{suffix(views, v)}")
        ax[2, 0].set_ylabel("bridge state", fontsize=9)
        ax[3, 0].set_ylabel("command age (ms)", fontsize=9)
    for a in ax[:, 0]:
        legend(a, ncol=3)
    decorate_time(ax, views, label_events=False)
    s.figures.append(Figure("link", "Link traffic and counters; bridge state and command age", to_png(fig)))
    return s
