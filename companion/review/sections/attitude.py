"""The report's attitude section: roll, pitch, yaw against the attitude reference and the
error norm; without a reference, the attitude alone.
"""

from __future__ import annotations

import numpy as np

from companion.review.sections.content import Figure, Section
from companion.review.sections.plotting import EULER_NAMES, decorate_time, legend, new_figure, plot_line, suffix, to_png
from companion.review.views import FlightView


def section_attitude(views: list[FlightView]) -> Section:
    s = Section("attitude", "Attitude")
    have = [v for v in views if v.tracking is not None]
    for v in views:
        if v.tracking is None:
            s.notes.append(("" if len(views) == 1 else f"{v.label}: ") + "no attitude/reference pair (needs /truth or "
                           "/measurement euler, and /reference euler).")
        elif v.tracking.attitude_source != "/truth":
            s.notes.append(("" if len(views) == 1 else f"{v.label}: ") + f"attitude from {v.tracking.attitude_source}.")
    if not have:  # attitude without its reference
        atts = []
        for v in views:
            ch = next((c for c in (v.get("/truth"), v.get("/measurement")) if c is not None and c.has("euler")), None)
            if ch is not None:
                atts.append((v, ch))
        if atts:
            fig, ax = new_figure(3, 1)
            for v, ch in atts:
                e = ch.num("euler")
                for i in range(3):
                    y = np.unwrap(e[:, i]) if i == 2 else e[:, i]
                    plot_line(ax[i, 0], v.t(ch), np.degrees(y), color=v.color, lw=1, label=f"{ch.topic}{suffix(views, v)}")
                    ax[i, 0].set_ylabel(f"{EULER_NAMES[i]} (deg)", fontsize=9)
            legend(ax[1, 0])
            decorate_time(ax, views)
            s.figures.append(Figure("euler", "Roll, pitch, yaw (no attitude reference in the log)", to_png(fig)))
        return s
    fig, ax = new_figure(4, 1)
    for v in have:
        tr = v.tracking
        for i in range(3):
            ref, act = tr.euler_ref[:, i], tr.euler[:, i]
            if i == 2:  # yaw unwrapped, so a vehicle that gives up yaw shows it turning, not jumping
                ref, act = np.unwrap(ref), np.unwrap(act)
            plot_line(ax[i, 0], tr.t, np.degrees(ref), color="k", ls="--", lw=1,
                  label="reference (eta_r)" if v.index == 0 else None)
            plot_line(ax[i, 0], tr.t, np.degrees(act), color=v.color, lw=1, label=f"{tr.attitude_source}{suffix(views, v)}")
            ax[i, 0].set_ylabel(f"{EULER_NAMES[i]} (deg)", fontsize=9)
        err = np.linalg.norm((tr.euler - tr.euler_ref + np.pi) % (2 * np.pi) - np.pi, axis=1)
        plot_line(ax[3, 0], tr.t, np.degrees(err), color=v.color, lw=1, label=f"|eta - eta_r|{suffix(views, v)}")
    ax[3, 0].set_ylabel("error (deg)", fontsize=9)
    legend(ax[1, 0])
    legend(ax[3, 0])
    decorate_time(ax, views)
    s.figures.append(Figure("euler", "Roll, pitch, yaw against the attitude reference", to_png(fig)))
    return s
