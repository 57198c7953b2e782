"""The report's geometric-attitude section (docs/geometric-flight.md): the attitude error Psi,
the attitude and the height, and when Psi settled
(`companion.review.metrics.psi_settled_after`).
"""

from __future__ import annotations

import numpy as np

from companion.review.metrics import psi_settled_after
from companion.review.sections.content import Figure, Section, Table
from companion.review.sections.plotting import decorate_time, legend, new_figure, plot_line, suffix, to_png
from companion.review.views import FlightView


def section_geometric(views: list[FlightView]) -> Section:
    """The geometric attitude mode (docs/geometric-flight.md): the attitude error Psi, the
    attitude and the height, e.g. through a recovery from upside down (`/attitude/geometric`)."""
    s = Section("geometric", "Geometric attitude (SO(3))")
    have = [(v, v.get("/attitude/geometric")) for v in views]
    have = [(v, ch) for v, ch in have if ch is not None and ch.has("psi")]
    if not have:
        s.notes.append("no /attitude/geometric channel: the flight was flown in the Euler attitude mode.")
        return s
    fig, ax = new_figure(3, 1)
    rows = []
    for v, ch in have:
        t = v.t(ch)
        psi = ch.num("psi")
        plot_line(ax[0, 0], t, psi, color=v.color, lw=1, label=f"Psi{suffix(views, v)}")
        src = next((c for c in (v.get("/truth"), v.get("/measurement")) if c is not None and c.has("euler")), None)
        if src is not None:
            e = np.degrees(src.num("euler"))
            for a, name in enumerate(("roll", "pitch", "yaw")):
                plot_line(ax[1, 0], v.t(src), e[:, a], color=v.color, lw=1, ls=("-", "--", ":")[a], label=f"{name}{suffix(views, v)}")
            p = src.num("position")
            plot_line(ax[2, 0], v.t(src), -p[:, 2], color=v.color, lw=1, label=f"height ({src.topic}){suffix(views, v)}")
        settled = psi_settled_after(t, psi)
        recovered = "never" if settled is None else f"{settled:.2f}"
        rows.append([v.label, f"{psi[0]:.3f}", f"{psi.max():.3f}", recovered, f"{psi[-1]:.4f}"])
    ax[0, 0].set_ylabel("Psi", fontsize=9)
    ax[1, 0].set_ylabel("attitude (deg)", fontsize=9)
    ax[2, 0].set_ylabel("up (m)", fontsize=9)
    legend(ax[0, 0], loc="upper right")
    legend(ax[1, 0], loc="upper right")
    decorate_time(ax, views)
    s.figures.append(Figure("geometric", "Attitude error Psi = tr(I - Rd^T R)/2, attitude and height", to_png(fig)))
    s.tables.append(Table("Geometric attitude", ["flight", "Psi start", "Psi max", "below 0.01 for good after (s)",
                                                 "Psi end"], rows))
    return s
