"""The report's section of a landing on a moving deck (docs/deck-landing.md): the deck's path
with the multirotor's (top view), the relative position and speed in the approach and
descent (from the truth when the log has `/deck`, else from the companion's own estimate
`/target` against its mocap), the target estimate against the truth, and the touchdown
figures (`companion.review.metrics.deck_touchdown`) against `DECK_LIMITS`. Empty for other
flights.
"""

from __future__ import annotations

import numpy as np

from companion.review.metrics import DECK_LIMITS, deck_offset_at_end_m, deck_touchdown, match
from companion.review.sections.content import Figure, Section, Table, fmt
from companion.review.sections.plotting import AXIS_NAMES, decorate_time, legend, new_figure, plot_line, suffix, to_png
from companion.review.views import FlightView


def _series(v: FlightView):
    """(t, multirotor position, deck position, deck velocity, source) on common ticks, or None."""
    deck, truth = v.get("/deck"), v.get("/truth")
    if deck is not None and truth is not None and deck.has("position") and truth.has("position"):
        common, (i, j) = match(deck.t, truth.t)
        if len(common):
            return (common * 1e-9 - v.t0, truth.num("position")[j, :3], deck.num("position")[i, :3],
                    deck.num("velocity")[i, :3], truth.num("velocity")[j, :3], "truth")
    target, meas = v.get("/target"), v.get("/measurement")
    if target is not None and meas is not None and target.has("states") and meas.has("position"):
        common, (i, j) = match(target.t, meas.t)
        if len(common):
            X = np.array([np.asarray(s, float) for s in target.text("states")], float)[i]
            p = meas.num("position")[j, :3]
            vel = np.vstack((np.zeros((1, 3)), np.diff(p, axis=0) / np.diff(common * 1e-9)[:, None]))
            return common * 1e-9 - v.t0, p, X[:, :, 0], X[:, :, 1], vel, "estimate"
    return None


def section_deck(views: list[FlightView]) -> Section:
    """The review section of a flight over a deck (empty for other flights)."""
    s = Section("deck", "Landing on the deck")
    have = [(v, _series(v)) for v in views]
    have = [(v, x) for v, x in have if x is not None]
    if not have:
        return s
    fig, ax = new_figure(1, 1, row_height=5.0, sharex=False)
    for v, (t, p, d, _, _, src) in have:
        ax[0, 0].plot(d[:, 1], d[:, 0], "k--", lw=1, label=f"deck ({src}){suffix(views, v)}")
        ax[0, 0].plot(p[:, 1], p[:, 0], color=v.color, lw=1.2, label=f"multirotor{suffix(views, v)}")
        ax[0, 0].plot(p[:1, 1], p[:1, 0], "o", color=v.color, ms=5)
    ax[0, 0].set(xlabel="East (m)", ylabel="North (m)", title="top view: the deck's path and the multirotor's")
    ax[0, 0].set_aspect("equal", adjustable="datalim")
    legend(ax[0, 0])
    s.figures.append(Figure("paths", "The deck's path and the multirotor's", to_png(fig), "Dot: start."))

    fig, ax = new_figure(4, 1)
    for v, (t, p, d, dv, pv, src) in have:
        rel = p - d
        plot_line(ax[0, 0], t, 100 * np.hypot(rel[:, 0], rel[:, 1]), color=v.color, lw=1, label=f"{src}{suffix(views, v)}")
        plot_line(ax[1, 0], t, -rel[:, 2], color=v.color, lw=1)
        plot_line(ax[2, 0], t, np.hypot(pv[:, 0] - dv[:, 0], pv[:, 1] - dv[:, 1]), color=v.color, lw=1)
        plot_line(ax[3, 0], t, -(pv[:, 2] - dv[:, 2]), color=v.color, lw=1)
    ax[0, 0].set_ylabel("horizontal\noffset (cm)", fontsize=9)
    ax[0, 0].set_yscale("log")
    ax[1, 0].set_ylabel("CoM above\ndeck (m)", fontsize=9)
    ax[2, 0].set_ylabel("horizontal\nrel. speed (m/s)", fontsize=9)
    ax[3, 0].set_ylabel("climb rate\nrel. (m/s)", fontsize=9)
    legend(ax[0, 0])
    decorate_time(ax, views)
    s.figures.append(Figure("relative", "Position and speed relative to the deck", to_png(fig),
                               "Approach, descent and touchdown (phases shaded)."))

    for v in views:
        target, deck = v.get("/target"), v.get("/deck")
        if target is None or deck is None or not target.has("states"):
            if target is None:
                s.notes.append(f"{v.label}: no /target channel (the companion's estimate of the deck).")
            continue
        common, (i, j) = match(target.t, deck.t)
        if not len(common):
            continue
        X = np.array([np.asarray(x, float) for x in target.text("states")], float)[i]
        t = common * 1e-9 - v.t0
        fig, ax = new_figure(2, 1)
        for a, name in enumerate(AXIS_NAMES[:2]):
            plot_line(ax[0, 0], t, 100 * (X[:, a, 0] - deck.num("position")[j, a]), lw=1, label=name)
            plot_line(ax[1, 0], t, X[:, a, 1] - deck.num("velocity")[j, a], lw=1, label=name)
        ax[0, 0].set_ylabel("position\nerror (cm)", fontsize=9)
        ax[1, 0].set_ylabel("velocity\nerror (m/s)", fontsize=9)
        ax[0, 0].set_ylim(-10, 10)
        ax[1, 0].set_ylim(-1, 1)
        legend(ax[0, 0])
        decorate_time(ax, views)
        s.figures.append(Figure(f"estimate{v.index}", f"Target estimate against the truth{suffix(views, v)}",
                                   to_png(fig), "The chain's state (one tick ahead of the samples, and the deck's "
                                   "stream latency behind the truth)."))
    rows = []
    for v in views:
        touch = deck_touchdown(v.get("/deck"))
        if touch is not None:
            rows.append([v.label] + [fmt(touch.get(k)) for k in ("time_s", "offset_m", "speed_m_s",
                                                                    "horizontal_speed_m_s", "tilt_deg")])
    if rows:
        s.tables.append(Table("Touchdown (the plant's figures at the first contact)",
                                 ["flight", "t (s)", "offset from centre (m)", "rel. vertical speed (m/s)",
                                  "rel. horizontal speed (m/s)", "tilt (deg)"], rows,
                                 f"limits: offset {DECK_LIMITS['touchdown_offset_m']} m, vertical speed "
                                 f"{DECK_LIMITS['touchdown_speed_m_s']} m/s, tilt {DECK_LIMITS['touchdown_tilt_deg']} deg"))
    s.lines.append("; ".join(f"{v.label}: {deck_offset_at_end_m(x[1], x[2]) * 100:.1f} cm from the deck's centre "
                             f"at the end" for v, x in have))
    return s
