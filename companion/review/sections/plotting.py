"""The review's figure style and drawing helpers (matplotlib, Agg): one figure size and
resolution, time axes with the mission phases as bands and the events as lines, long series
reduced for display (`companion.review.decimate`).

Styles: in a plot of one quantity, each flight has its colour (first flight blue, second
red) and the reference or the truth is black dashed; in a plot of several series
(rotors, models), each series has its colour and the second flight is dashed.
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure as MplFigure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from companion.review.decimate import envelope  # noqa: E402
from companion.review.views import FlightView  # noqa: E402

AXIS_NAMES = ("N", "E", "D")
EULER_NAMES = ("roll", "pitch", "yaw")
PHASE_COLORS = {"preflight": "#d9d9d9", "takeoff": "#c6dbef", "track": "#ffffff", "hold": "#e5f5e0",
                "land": "#fdd0a2", "failsafe": "#fcbba1", "landed": "#bdbdbd", "recovery": "#fde0ef"}
EVENT_COLORS = {"rotor_failure_injected": "red", "failure_detected": "darkorange", "rotor_isolated": "purple",
                "mode_switch": "green", "baseline_failure_declared": "gray", "crash": "black", "stopped": "black",
                "touchdown": "saddlebrown"}
DPI = 96
WIDTH_IN = 12.5


def _adjust(fig: MplFigure, rows: int, cols: int, hspace_in: float, wspace_in: float, top_in: float = 0.3) -> None:
    w, h = fig.get_size_inches()
    left, right, bottom, top = 0.8 / w, 1 - 0.15 / w, 0.5 / h, 1 - top_in / h
    cell_h = (top - bottom) * h / rows
    cell_w = (right - left) * w / cols
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top,
                        hspace=hspace_in / max(cell_h - hspace_in, 0.1), wspace=wspace_in / max(cell_w - wspace_in, 0.1))


def new_figure(rows: int, cols: int = 1, row_height: float = 2.1, sharex: bool = True, width: float = WIDTH_IN,
            hspace_in: float | None = None, **kw) -> tuple[MplFigure, np.ndarray]:
    fig = MplFigure(figsize=(width, max(2.6, row_height * rows + 0.7)), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False, **kw)
    titled = cols > 1 or not sharex
    _adjust(fig, rows, cols, hspace_in if hspace_in is not None else (0.55 if titled else 0.15), 0.8 if cols > 1 else 0.0,
            top_in=0.45 if titled or sharex else 0.2)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
    return fig, axes


def to_png(fig: MplFigure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    fig.clf()
    return buf.getvalue()


def plot_line(ax, t: np.ndarray, y: np.ndarray, **kw) -> None:
    if len(t) == 0:
        return
    tt, yy = envelope(t, y)
    ax.plot(tt, yy, **kw)


def decorate_time(axes, views: list[FlightView], label_events: bool = True) -> None:
    """Phases of the first flight as bands, every flight's events as vertical lines."""
    v0 = views[0]
    for ax in np.ravel(axes):
        for a, b, name in v0.phases:
            color = PHASE_COLORS.get(name, "#f0e6ff")
            if color != "#ffffff":
                ax.axvspan(a, b, color=color, alpha=0.45, lw=0, zorder=0)
        for v in views:
            for t, kind, _ in v.events:
                ax.axvline(t, color=EVENT_COLORS.get(kind, "gray"), lw=0.9, ls=v.style, alpha=0.8, zorder=1)
    ax = np.ravel(axes)[-1]
    ax.set_xlabel("time (s)" if v0.flight.epoch == "sim" else "time since the first tick (s)", fontsize=9)
    if label_events:
        event_legend(np.ravel(axes)[0], views)


def event_legend(ax, views: list[FlightView]) -> None:
    handles = []
    kinds = dict.fromkeys(k for v in views for _, k, _ in v.events)
    for kind in kinds:
        handles.append(Line2D([], [], color=EVENT_COLORS.get(kind, "gray"), lw=1, label=kind.replace("_", " ")))
    for name in dict.fromkeys(n for _, _, n in views[0].phases):
        color = PHASE_COLORS.get(name, "#f0e6ff")
        if color != "#ffffff":
            handles.append(Patch(color=color, alpha=0.6, label=f"phase: {name}"))
    if handles:  # above the first axes, clear of the data
        leg = ax.legend(handles=handles, fontsize=7, loc="lower right", bbox_to_anchor=(1.0, 1.0),
                        ncol=min(len(handles), 6), framealpha=0.9, borderaxespad=0.2)
        ax.add_artist(leg)


def legend(ax, **kw) -> None:
    h, lab = ax.get_legend_handles_labels()
    if h:
        ax.legend(fontsize=7, loc=kw.pop("loc", "upper left"), framealpha=0.8, **kw)


def suffix(views: list[FlightView], v: FlightView) -> str:
    return f" ({v.label})" if len(views) > 1 else ""