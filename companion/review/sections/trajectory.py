"""The report's trajectory section: the path flown against the reference (top and side views),
position per axis and the 3-D error with its scoring window; without a reference, the path
flown.
"""

from __future__ import annotations

from companion.review.decimate import stride
from companion.review.sections.content import Figure, Section
from companion.review.sections.plotting import decorate_time, legend, new_figure, plot_line, suffix, to_png
from companion.review.views import FlightView


def section_trajectory(views: list[FlightView]) -> Section:
    s = Section("trajectory", "Trajectory")
    have = [v for v in views if v.tracking is not None]
    for v in views:
        if v.tracking is None:
            who = f"{v.label}: " if len(views) > 1 else ""
            lacks = [t for t in ("/reference", "/measurement") if v.get(t) is None]
            s.notes.append(f"{who}no position/reference pair to compare"
                           + (f" (missing {', '.join(lacks)})" if lacks else " (fields missing or no common tick times)") + ".")
        elif v.tracking.position_source != "/truth":
            who = f"{v.label}: " if len(views) > 1 else ""
            s.notes.append(f"{who}no /truth channel in this log (a real flight): position from {v.tracking.position_source}.")
    if not have:  # no reference to compare with: show the path flown
        paths = []
        for v in views:
            ch = next((c for c in (v.get("/truth"), v.get("/measurement")) if c is not None and c.has("position")), None)
            if ch is not None:
                paths.append((v, ch))
        if not paths:
            return s
        fig, ax = new_figure(1, 2, row_height=5.0, sharex=False)
        for v, ch in paths:
            p = ch.num("position")
            n, e, up = stride(p[:, 0], p[:, 1], -p[:, 2])
            ax[0, 0].plot(e, n, color=v.color, lw=1.2, label=f"{ch.topic}{suffix(views, v)}")
            ax[0, 1].plot(n, up, color=v.color, lw=1.2)
        ax[0, 0].set(xlabel="East (m)", ylabel="North (m)", title="top view")
        ax[0, 1].set(xlabel="North (m)", ylabel="up (m)", title="side view (from the east)")
        legend(ax[0, 0])
        s.figures.append(Figure("views", "Top and side views of the path flown (no reference in the log)", to_png(fig)))
        fig, ax = new_figure(3, 1)
        for v, ch in paths:
            p = ch.num("position")
            for i in range(3):
                plot_line(ax[i, 0], v.t(ch), -p[:, i] if i == 2 else p[:, i], color=v.color, lw=1,
                      label=f"{ch.topic}{suffix(views, v)}")
                ax[i, 0].set_ylabel(("N", "E", "up")[i] + " (m)", fontsize=9)
        legend(ax[0, 0], loc="lower left")
        decorate_time(ax, views)
        s.figures.append(Figure("position", "Position (no reference in the log)", to_png(fig)))
        return s
    # top and side views
    fig, ax = new_figure(1, 2, row_height=5.0, sharex=False)
    for v in have:
        tr = v.tracking
        n, e, up, rn, re, rup = stride(tr.position[:, 0], tr.position[:, 1], -tr.position[:, 2],
                                       tr.position_ref[:, 0], tr.position_ref[:, 1], -tr.position_ref[:, 2])
        ax[0, 0].plot(re, rn, "k--", lw=1, label=f"reference{suffix(views, v)}")
        ax[0, 0].plot(e, n, color=v.color, lw=1.2, label=f"flown{suffix(views, v)}")
        ax[0, 0].plot(e[:1], n[:1], "o", color=v.color, ms=5)
        ax[0, 1].plot(rn, rup, "k--", lw=1)
        ax[0, 1].plot(n, up, color=v.color, lw=1.2)
        ax[0, 1].plot(n[:1], up[:1], "o", color=v.color, ms=5)
    ax[0, 0].set(xlabel="East (m)", ylabel="North (m)", title="top view")
    ax[0, 1].set(xlabel="North (m)", ylabel="up (m)", title="side view (from the east)")
    ax[0, 0].set_aspect("equal", adjustable="datalim")
    ax[0, 1].set_aspect("equal", adjustable="datalim")
    legend(ax[0, 0])
    s.figures.append(Figure("views", "Top and side views", to_png(fig), "Flown path (dot: start) against the reference."))
    # per-axis and 3-D error
    fig, ax = new_figure(4, 1)
    for v in have:
        tr = v.tracking
        for i in range(3):
            sign = -1.0 if i == 2 else 1.0
            plot_line(ax[i, 0], tr.t, sign * tr.position_ref[:, i], color="k", ls="--", lw=1, label="reference" if v.index == 0 else None)
            plot_line(ax[i, 0], tr.t, sign * tr.position[:, i], color=v.color, lw=1, label=f"{tr.position_source}{suffix(views, v)}")
            ax[i, 0].set_ylabel(("N", "E", "up")[i] + " (m)", fontsize=9)
        plot_line(ax[3, 0], tr.t, 100 * tr.error, color=v.color, lw=1, label=f"|p - p_ref|{suffix(views, v)}")
    ax[3, 0].set_ylabel("3-D error (cm)", fontsize=9)
    scored, scored_over = have[0].scoring
    if scored.any():
        t_scored = have[0].tracking.t[scored]
        for edge in (t_scored[0], t_scored[-1]):
            ax[3, 0].axvline(edge, color="gray", ls=":", lw=1)
    legend(ax[1, 0])
    legend(ax[3, 0])
    decorate_time(ax, views)
    s.figures.append(Figure("position", "Position against reference, and the 3-D error", to_png(fig),
                            f"Error scored between the dotted lines ({scored_over})."))
    return s
