"""The report's recovery section: after a rotor failure, the spin rate, the reduced-attitude
error and the height (`/recovery`, docs/fault-tolerance.md), with their figures from
`companion.review.metrics.recovery_figures`.
"""

from __future__ import annotations

import numpy as np

from companion.review.metrics import recovery_figures
from companion.review.sections.content import Figure, Section, Table
from companion.review.sections.plotting import decorate_time, legend, new_figure, plot_line, suffix, to_png
from companion.review.views import FlightView


def section_recovery(views: list[FlightView]) -> Section:
    """After a rotor failure: the spin rate, the reduced-attitude error and the landing
    (the `/recovery` channel, docs/fault-tolerance.md)."""
    s = Section("recovery", "Recovery after a rotor failure")
    have = [(v, v.get("/recovery")) for v in views]
    have = [(v, ch) for v, ch in have if ch is not None and ch.has("spin_rate_rad_s")]
    if not have:
        s.notes.append("no /recovery channel: no failure mode was active in this flight.")
        return s
    fig, ax = new_figure(3, 1)
    rows = []
    for v, ch in have:
        t = v.t(ch)
        spin = ch.num("spin_rate_rad_s")
        err = np.degrees(ch.num("tilt_error_rad"))
        plot_line(ax[0, 0], t, spin, color=v.color, lw=1, label=f"spin rate{suffix(views, v)}")
        plot_line(ax[1, 0], t, err, color=v.color, lw=1, label=f"thrust-direction error{suffix(views, v)}")
        src = next((c for c in (v.get("/truth"), v.get("/measurement")) if c is not None and c.has("position")), None)
        if src is not None:
            p = src.num("position")
            plot_line(ax[2, 0], v.t(src), -p[:, 2], color=v.color, lw=1, label=f"height ({src.topic}){suffix(views, v)}")
        r = recovery_figures(ch)
        rows.append([v.label, str(r["rotor_lost"]), {True: "given up", False: "held", None: "?"}[r["yaw_free"]],
                     f"{r['spin_max_rad_s']:.1f}", f"{r['tilt_error_median_deg']:.1f}", f"{r['tilt_error_max_deg']:.1f}"])
    ax[0, 0].set_ylabel("spin (rad/s)", fontsize=9)
    ax[1, 0].set_ylabel("tilt error (deg)", fontsize=9)
    ax[2, 0].set_ylabel("up (m)", fontsize=9)
    legend(ax[0, 0], loc="lower left")
    decorate_time(ax, views)
    s.figures.append(Figure("recovery", "Spin rate, reduced-attitude (thrust-direction) error and height after the failure",
                            to_png(fig)))
    s.tables.append(Table("Recovery", ["flight", "rotor lost", "yaw", "spin max (rad/s)", "tilt error median (deg)",
                                       "tilt error max (deg)"], rows))
    return s
