"""The review's sections: figures (matplotlib, Agg), tables and notes, for one flight or two
overlaid.

`build_sections(views)` returns the sections in reading order. Each section says what is
missing when the log lacks its channels instead of disappearing. Time axes show mission
phases (`/mission`) as shaded bands and events (`/event`) as vertical lines. Long series
are reduced for display (`companion.review.decimate`); nothing here computes a metric.

Styles: in a plot of one quantity, each flight has its colour (first flight blue, second
red) and the reference or the truth is black dashed; in a plot of several series
(rotors, models), each series has its colour and the second flight is dashed.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure as MplFigure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from companion.flight.metrics import SETTLE_S  # noqa: E402
from companion.review.decimate import envelope, stride  # noqa: E402
from companion.review.metrics import (  # noqa: E402
    FailureTimeline, Tracking, events, failure_timeline, match, phases, scored_samples, time_origin, tracking,
)
from companion.review.reader import Channel, FlightData  # noqa: E402

FLIGHT_COLORS = ("tab:blue", "tab:red")
FLIGHT_STYLES = ("-", "--")
AXIS_NAMES = ("N", "E", "D")
EULER_NAMES = ("roll", "pitch", "yaw")
PHASE_COLORS = {"preflight": "#d9d9d9", "takeoff": "#c6dbef", "track": "#ffffff", "hold": "#e5f5e0",
                "land": "#fdd0a2", "failsafe": "#fcbba1", "landed": "#bdbdbd", "recovery": "#fde0ef"}
EVENT_COLORS = {"rotor_failure_injected": "red", "failure_detected": "darkorange", "rotor_isolated": "purple",
                "mode_switch": "green", "baseline_failure_declared": "gray", "crash": "black", "stopped": "black",
                "touchdown": "saddlebrown"}
FAILURE_EVENTS = ("rotor_failure_injected", "failure_detected", "rotor_isolated", "mode_switch",
                  "baseline_failure_declared", "crash", "stopped")
DPI = 96
WIDTH_IN = 12.5
MAX_TABLE_ROWS = 400


@dataclass
class Figure:
    """One rendered figure."""

    name: str  # file-name stem (the PNG is <section>-<name>.png)
    title: str
    png: bytes = field(repr=False)
    caption: str = ""
    media_type: str = "image/png"  # or "image/svg+xml" (an animation), embedded the same way


@dataclass
class Table:
    title: str
    header: list[str]
    rows: list[list[str]]
    note: str = ""


@dataclass
class Section:
    id: str
    title: str
    figures: list[Figure] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # what is missing, where data came from
    lines: list[str] = field(default_factory=list)  # a few key numbers

    @property
    def empty(self) -> bool:
        return not self.figures and not self.tables and not self.lines


@dataclass
class FlightView:
    """One flight as the figures see it: data, label, clock origin, matched series."""

    flight: FlightData
    label: str
    index: int
    t0: float
    tracking: Tracking | None
    scoring: tuple[np.ndarray, str] | None  # tracking samples whose errors count, and that window in words
    timeline: FailureTimeline | None
    events: list[tuple[float, str, dict]]
    phases: list[tuple[float, float, str]]
    end: float

    @property
    def color(self) -> str:
        return FLIGHT_COLORS[self.index % 2]

    @property
    def style(self) -> str:
        return FLIGHT_STYLES[self.index % 2]

    def get(self, topic: str) -> Channel | None:
        return self.flight.get(topic)

    def t(self, ch: Channel) -> np.ndarray:
        return ch.t - self.t0


def make_views(flights: list[FlightData]) -> list[FlightView]:
    views = []
    labels = [f.label for f in flights]
    if len(set(labels)) < len(labels):
        labels = [f"{chr(65 + i)}: {lab}" for i, lab in enumerate(labels)]
    for i, (f, label) in enumerate(zip(flights, labels)):
        t0 = time_origin(f)
        ends = [float(ch.t[-1]) - t0 for ch in f.channels.values() if len(ch) and ch.t.dtype != object]
        end = max(ends) if ends else 0.0
        ph = phases(f)
        bands = []
        for j, (a, name) in enumerate(ph):
            b = ph[j + 1][0] if j + 1 < len(ph) else end
            if b > a or j + 1 == len(ph):
                bands.append((a, max(b, a), name))
        tr = tracking(f)
        scoring = scored_samples(ph, tr.t) if tr is not None else None
        views.append(FlightView(f, label, i, t0, tr, scoring, failure_timeline(f), events(f), bands, end))
    return views


# -- drawing helpers ----------------------------------------------------------------

def _adjust(fig: MplFigure, rows: int, cols: int, hspace_in: float, wspace_in: float, top_in: float = 0.3) -> None:
    w, h = fig.get_size_inches()
    left, right, bottom, top = 0.8 / w, 1 - 0.15 / w, 0.5 / h, 1 - top_in / h
    cell_h = (top - bottom) * h / rows
    cell_w = (right - left) * w / cols
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top,
                        hspace=hspace_in / max(cell_h - hspace_in, 0.1), wspace=wspace_in / max(cell_w - wspace_in, 0.1))


def _figure(rows: int, cols: int = 1, row_height: float = 2.1, sharex: bool = True, width: float = WIDTH_IN,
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


def _png(fig: MplFigure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    fig.clf()
    return buf.getvalue()


def _line(ax, t: np.ndarray, y: np.ndarray, **kw) -> None:
    if len(t) == 0:
        return
    tt, yy = envelope(t, y)
    ax.plot(tt, yy, **kw)


def _decorate_time(axes, views: list[FlightView], label_events: bool = True) -> None:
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
        _event_legend(np.ravel(axes)[0], views)


def _event_legend(ax, views: list[FlightView]) -> None:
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


def _legend(ax, **kw) -> None:
    h, lab = ax.get_legend_handles_labels()
    if h:
        ax.legend(fontsize=7, loc=kw.pop("loc", "upper left"), framealpha=0.8, **kw)


def _suffix(views: list[FlightView], v: FlightView) -> str:
    return f" ({v.label})" if len(views) > 1 else ""


def _missing(views: list[FlightView], topic: str, what: str = "") -> list[str]:
    """Notes for the flights whose log lacks `topic`."""
    out = []
    for v in views:
        if v.get(topic) is None:
            who = f"{v.label}: " if len(views) > 1 else ""
            out.append(f"{who}no {topic} channel in this log" + (f" ({what})" if what else "") + ".")
    return out


def _detail(d: dict) -> str:
    """An event's detail, numbers to 4 significant digits."""
    def one(x):
        if isinstance(x, float):
            return f"{x:.4g}"
        if isinstance(x, list):
            return "[" + ", ".join(one(y) for y in x) + "]"
        return str(x)
    return ", ".join(f"{k}={one(v)}" for k, v in d.items())


def _fmt(x, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, float) and math.isnan(x):
        return "-"
    if isinstance(x, float):
        if x.is_integer() and abs(x) < 1e15:
            return str(int(x))
        return f"{x:.{digits}g}" if abs(x) < 1e-3 or abs(x) >= 1e5 else f"{x:.{digits}f}"
    return str(x)


# -- sections -------------------------------------------------------------------------

def section_channels(views: list[FlightView]) -> Section:
    """What the log holds: channels, message counts, rates."""
    s = Section("channels", "Log contents")
    for v in views:
        f = v.flight
        rows = []
        for topic in sorted(f.counts):
            n = f.counts[topic]
            ch = f.channels.get(topic)
            rate = "-"
            if ch is not None and len(ch) >= 10 and topic not in ("/event", "/log", "/mission"):
                span = float(ch.t[-1] - ch.t[0])
                rate = f"{(len(ch) - 1) / span:.1f}" if span > 0 else "-"
            rows.append([topic, f.schemas.get(topic, ""), str(n), rate])
        meta = ", ".join(f"{k}={val}" for k, val in f.flight.items())
        note = f"metadata: {meta}" if meta else "no `flight` metadata record"
        if f.attachments:
            note += "; attachments: " + ", ".join(a.name for a in f.attachments)
        s.tables.append(Table(f"{v.label} ({f.path.name}, {f.size / 1e6:.1f} MB)", ["channel", "schema", "messages", "rate (Hz)"], rows, note))
        if f.cut_off:
            s.notes.append(f"{v.label}: the log is cut off ({f.cut_off}); {f.bytes_unread} bytes at its end could not "
                           f"be read. Shown: every complete chunk. `companion log recover {f.path.name} -o FIXED.mcap` "
                           f"rewrites it as a finished file.")
        for w in f.warnings:
            s.notes.append(f"{v.label}: {w}")
    return s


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
        fig, ax = _figure(1, 2, row_height=5.0, sharex=False)
        for v, ch in paths:
            p = ch.num("position")
            n, e, up = stride(p[:, 0], p[:, 1], -p[:, 2])
            ax[0, 0].plot(e, n, color=v.color, lw=1.2, label=f"{ch.topic}{_suffix(views, v)}")
            ax[0, 1].plot(n, up, color=v.color, lw=1.2)
        ax[0, 0].set(xlabel="East (m)", ylabel="North (m)", title="top view")
        ax[0, 1].set(xlabel="North (m)", ylabel="up (m)", title="side view (from the east)")
        _legend(ax[0, 0])
        s.figures.append(Figure("views", "Top and side views of the path flown (no reference in the log)", _png(fig)))
        fig, ax = _figure(3, 1)
        for v, ch in paths:
            p = ch.num("position")
            for i in range(3):
                _line(ax[i, 0], v.t(ch), -p[:, i] if i == 2 else p[:, i], color=v.color, lw=1,
                      label=f"{ch.topic}{_suffix(views, v)}")
                ax[i, 0].set_ylabel(("N", "E", "up")[i] + " (m)", fontsize=9)
        _legend(ax[0, 0], loc="lower left")
        _decorate_time(ax, views)
        s.figures.append(Figure("position", "Position (no reference in the log)", _png(fig)))
        return s
    # top and side views
    fig, ax = _figure(1, 2, row_height=5.0, sharex=False)
    for v in have:
        tr = v.tracking
        n, e, up, rn, re, rup = stride(tr.position[:, 0], tr.position[:, 1], -tr.position[:, 2],
                                       tr.position_ref[:, 0], tr.position_ref[:, 1], -tr.position_ref[:, 2])
        ax[0, 0].plot(re, rn, "k--", lw=1, label=f"reference{_suffix(views, v)}")
        ax[0, 0].plot(e, n, color=v.color, lw=1.2, label=f"flown{_suffix(views, v)}")
        ax[0, 0].plot(e[:1], n[:1], "o", color=v.color, ms=5)
        ax[0, 1].plot(rn, rup, "k--", lw=1)
        ax[0, 1].plot(n, up, color=v.color, lw=1.2)
        ax[0, 1].plot(n[:1], up[:1], "o", color=v.color, ms=5)
    ax[0, 0].set(xlabel="East (m)", ylabel="North (m)", title="top view")
    ax[0, 1].set(xlabel="North (m)", ylabel="up (m)", title="side view (from the east)")
    ax[0, 0].set_aspect("equal", adjustable="datalim")
    ax[0, 1].set_aspect("equal", adjustable="datalim")
    _legend(ax[0, 0])
    s.figures.append(Figure("views", "Top and side views", _png(fig), "Flown path (dot: start) against the reference."))
    # per-axis and 3-D error
    fig, ax = _figure(4, 1)
    for v in have:
        tr = v.tracking
        for i in range(3):
            sign = -1.0 if i == 2 else 1.0
            _line(ax[i, 0], tr.t, sign * tr.position_ref[:, i], color="k", ls="--", lw=1, label="reference" if v.index == 0 else None)
            _line(ax[i, 0], tr.t, sign * tr.position[:, i], color=v.color, lw=1, label=f"{tr.position_source}{_suffix(views, v)}")
            ax[i, 0].set_ylabel(("N", "E", "up")[i] + " (m)", fontsize=9)
        _line(ax[3, 0], tr.t, 100 * tr.error, color=v.color, lw=1, label=f"|p - p_ref|{_suffix(views, v)}")
    ax[3, 0].set_ylabel("3-D error (cm)", fontsize=9)
    scored, scored_over = have[0].scoring
    if scored.any():
        t_scored = have[0].tracking.t[scored]
        for edge in (t_scored[0], t_scored[-1]):
            ax[3, 0].axvline(edge, color="gray", ls=":", lw=1)
    _legend(ax[1, 0])
    _legend(ax[3, 0])
    _decorate_time(ax, views)
    s.figures.append(Figure("position", "Position against reference, and the 3-D error", _png(fig),
                            f"Error scored between the dotted lines ({scored_over})."))
    return s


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
            fig, ax = _figure(3, 1)
            for v, ch in atts:
                e = ch.num("euler")
                for i in range(3):
                    y = np.unwrap(e[:, i]) if i == 2 else e[:, i]
                    _line(ax[i, 0], v.t(ch), np.degrees(y), color=v.color, lw=1, label=f"{ch.topic}{_suffix(views, v)}")
                    ax[i, 0].set_ylabel(f"{EULER_NAMES[i]} (deg)", fontsize=9)
            _legend(ax[1, 0])
            _decorate_time(ax, views)
            s.figures.append(Figure("euler", "Roll, pitch, yaw (no attitude reference in the log)", _png(fig)))
        return s
    fig, ax = _figure(4, 1)
    for v in have:
        tr = v.tracking
        for i in range(3):
            ref, act = tr.euler_ref[:, i], tr.euler[:, i]
            if i == 2:  # yaw unwrapped, so a vehicle that gives up yaw shows it turning, not jumping
                ref, act = np.unwrap(ref), np.unwrap(act)
            _line(ax[i, 0], tr.t, np.degrees(ref), color="k", ls="--", lw=1,
                  label="reference (eta_r)" if v.index == 0 else None)
            _line(ax[i, 0], tr.t, np.degrees(act), color=v.color, lw=1, label=f"{tr.attitude_source}{_suffix(views, v)}")
            ax[i, 0].set_ylabel(f"{EULER_NAMES[i]} (deg)", fontsize=9)
        err = np.linalg.norm((tr.euler - tr.euler_ref + np.pi) % (2 * np.pi) - np.pi, axis=1)
        _line(ax[3, 0], tr.t, np.degrees(err), color=v.color, lw=1, label=f"|eta - eta_r|{_suffix(views, v)}")
    ax[3, 0].set_ylabel("error (deg)", fontsize=9)
    _legend(ax[1, 0])
    _legend(ax[3, 0])
    _decorate_time(ax, views)
    s.figures.append(Figure("euler", "Roll, pitch, yaw against the attitude reference", _png(fig)))
    return s


def _estimate_figure(views, s: Section, topic: str, field_: str, truth_field: str, names, unit: str, title: str,
                     name: str, label: str) -> None:
    have = [v for v in views if v.get(topic) is not None and v.get(topic).has(field_)]
    s.notes += _missing(views, topic)
    if not have:
        return
    fig, ax = _figure(3, 1)
    rows = []
    for v in have:
        ch = v.get(topic)
        est = ch.num(field_)
        t = v.t(ch)
        truth = v.get("/truth")
        true_vals = None
        if truth is not None and truth.has(truth_field):
            _, (ie, it) = match(ch.t, truth.t)
            true_vals = (ie, truth.num(truth_field)[it])
            for i in range(3):
                _line(ax[i, 0], t[ie], true_vals[1][:, i], color="k", ls="--", lw=1, label="applied (truth)" if v.index == 0 else None)
        for i in range(3):
            _line(ax[i, 0], t, est[:, i], color=v.color, lw=1, label=f"{label}{_suffix(views, v)}")
            ax[i, 0].set_ylabel(f"{names[i]} ({unit})", fontsize=9)
        if true_vals is not None:
            ie, tv = true_vals
            scored = t[ie] >= t[0] + SETTLE_S
            if scored.any():
                d = est[ie][scored] - tv[scored]
                rms = np.sqrt(np.nanmean(d ** 2, axis=0))
                rows.append([v.label] + [f"{x:.3g}" for x in rms])
        elif v.get("/truth") is None:
            s.notes.append(("" if len(views) == 1 else f"{v.label}: ") + "no /truth: no applied disturbance to compare against.")
    _legend(ax[0, 0])
    _decorate_time(ax, views)
    s.figures.append(Figure(name, title, _png(fig)))
    if rows:
        s.tables.append(Table(f"{label}: RMS error against the applied disturbance (after {SETTLE_S:g} s, {unit})",
                              ["flight"] + list(names), rows,
                              "The estimate is the lumped disturbance: it also carries model error, so it differs from the "
                              "applied disturbance by what the model gets wrong." if "rotation" in topic else ""))


def section_disturbances(views: list[FlightView]) -> Section:
    s = Section("disturbances", "Disturbance estimates")
    _estimate_figure(views, s, "/estimate/translation", "sigma_rho", "disturbance_translation", AXIS_NAMES, "m/s^2",
                     "Translational disturbance: estimate sigma_rho against the applied one", "translation", "sigma_rho estimate")
    _estimate_figure(views, s, "/estimate/rotation", "varsigma_xi", "disturbance_rotation", EULER_NAMES, "rad/s^2",
                     "Rotational disturbance: estimate varsigma_xi against the applied sigma_xi", "rotation", "varsigma_xi estimate")
    return s


def section_rotors(views: list[FlightView]) -> Section:
    s = Section("rotors", "Rotors")
    s.notes += _missing(views, "/rotor_speed/model", "modelled rotor speeds")
    s.notes += _missing(views, "/command", "PWM and commanded speeds")
    n = 0
    for v in views:
        for topic, fld in (("/rotor_speed/model", "rad_s"), ("/truth", "rotor_speeds"), ("/command", "pwm_us")):
            ch = v.get(topic)
            if ch is not None and ch.has(fld) and ch.columns[fld].ndim == 2:
                n = max(n, ch.columns[fld].shape[1])
    if n == 0:
        return s
    cols = 3 if n > 4 else 2
    rows = -(-n // cols)
    fig, ax = _figure(rows, cols, row_height=2.3)
    any_speed = False
    for v in views:
        for topic, fld, label, kw in (("/command", "rotor_speed_cmd", "commanded", dict(color="tab:gray", lw=0.7, alpha=0.6)),
                                      ("/rotor_speed/model", "rad_s", "modelled", dict(color=v.color, lw=1.2)),
                                      ("/truth", "rotor_speeds", "true", dict(color="k", lw=0.8, alpha=0.9))):
            ch = v.get(topic)
            if ch is None or not ch.has(fld) or ch.columns[fld].ndim != 2:
                continue
            w = ch.num(fld)
            for j in range(min(n, w.shape[1])):
                _line(ax.flat[j], v.t(ch), w[:, j], ls=v.style, label=f"{label}{_suffix(views, v)}" if j == 0 else None, **kw)
                any_speed = True
    for j, a in enumerate(ax.flat):
        if j < n:
            a.set_title(f"rotor {j + 1}", fontsize=9)
            a.set_ylabel("rad/s", fontsize=8)
        else:
            a.set_visible(False)
    if any_speed:
        _legend(ax.flat[0])
        _decorate_time(ax, views, label_events=False)
        for a in ax[-1]:
            a.set_xlabel(ax.flat[-1].get_xlabel(), fontsize=9)
        s.figures.append(Figure("speeds", "Rotor speeds: modelled (the companion's), true (simulation) and commanded", _png(fig)))
    if not any(v.get("/truth") is not None and v.get("/truth").has("rotor_speeds") for v in views):
        s.notes.append("no true rotor speeds (/truth): a real flight, or a simulator that does not log them.")
    cmd = [v for v in views if v.get("/command") is not None and v.get("/command").has("pwm_us")]
    if cmd:
        fig, ax = _figure(2, 1, row_height=2.6)
        colors = matplotlib.colormaps["tab10"]
        for v in cmd:
            ch = v.get("/command")
            pwm = ch.num("pwm_us")
            t = v.t(ch)
            for j in range(pwm.shape[1]):
                _line(ax[0, 0], t, pwm[:, j], color=colors(j % 10), lw=0.9, ls=v.style,
                      label=f"rotor {j + 1}" if v.index == 0 else None)
            if ch.has("thrust_n"):
                _line(ax[1, 0], t, ch.num("thrust_n"), color=v.color, lw=1, label=f"thrust command{_suffix(views, v)}")
            if ch.has("sent"):
                withheld = ~ch.flag("sent")
                if withheld.any():
                    ax[1, 0].plot(t[withheld], np.zeros(withheld.sum()), "x", color="red", ms=4,
                                  label=f"withheld by the watchdog ({withheld.sum()}){_suffix(views, v)}")
        ax[0, 0].set_ylabel("PWM (us)", fontsize=9)
        ax[1, 0].set_ylabel("thrust (N)", fontsize=9)
        _legend(ax[0, 0], ncol=min(pwm.shape[1], 8))
        _legend(ax[1, 0])
        _decorate_time(ax, views, label_events=False)
        s.figures.append(Figure("pwm", "PWM per rotor and the thrust command (/command)", _png(fig)))
    return s


def section_detector(views: list[FlightView]) -> Section:
    s = Section("detector", "Failure detector")
    rows = []
    for v in views:
        for t, kind, detail in v.events:
            if kind in FAILURE_EVENTS:
                rows.append(([v.label] if len(views) > 1 else []) + [f"{t:.3f}", kind, _detail(detail)])
    if rows:
        s.tables.append(Table("Failure events", (["flight"] if len(views) > 1 else []) + ["t (s)", "event", "detail"], rows))
    for v in views:
        tl = v.timeline
        who = "" if len(views) == 1 else f"{v.label}: "
        if tl is None:
            continue
        parts = []
        if tl.injected_at is not None:
            parts.append(f"rotor {tl.injected_rotor} failed at {tl.injected_at:.3f} s")
        after = [t for t in tl.detections if tl.injected_at is None or t >= tl.injected_at - 1e-9]
        if after:
            d = f" (+{1e3 * (after[0] - tl.injected_at):.0f} ms)" if tl.injected_at is not None else ""
            parts.append(f"detected at {after[0]:.3f} s{d}")
        elif tl.injected_at is not None:
            parts.append("not detected" if tl.detector_logged else "detection not logged")
        if tl.isolations:
            ti, r = tl.isolations[0]
            d = f" (+{1e3 * (ti - tl.injected_at):.0f} ms)" if tl.injected_at is not None else ""
            parts.append(f"rotor {r} isolated at {ti:.3f} s{d}")
        for t, kind, detail in v.events:
            if kind == "failure_detected" and detail.get("argmin_rotor"):
                parts.append(f"the seed's argmin named rotor {detail['argmin_rotor']}")
            if kind == "baseline_failure_declared":
                parts.append(f"EKF baseline declared rotor {detail.get('rotor')} at {t:.3f} s")
        if parts:
            s.lines.append(who + "; ".join(parts))
    s.notes += _missing(views, "/detector", "the detector's statistics, thresholds and per-model norms")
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
    fig, ax = _figure(len(rows) + 2, 1, row_height=2.3)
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
                _line(ax[r, 0], t, ch.num(stat), color=v.color, lw=0.9, label=f"{label}{_suffix(views, v)}")
            if ch.has(thr):
                _line(ax[r, 0], t, ch.num(thr), color="k", ls="--", lw=1, label="threshold" if v.index == 0 else None)
            if first is not None:
                ax[r, 0].axvline(first, color="darkorange", lw=1.5, ls=v.style)
        r = len(rows)
        if ch.has("sigma_norms") and ch.columns["sigma_norms"].ndim == 2:
            norms = ch.num("sigma_norms")
            for j in range(norms.shape[1]):
                _line(ax[r, 0], t, norms[:, j], color=colors(j % 10), lw=0.9, ls=v.style,
                      label=("nominal" if j == 0 else f"rotor {j} failed") if v.index == 0 else None)
        if ch.has("argmin_rotor"):
            tt, y = stride(t, ch.num("argmin_rotor"), points=6000)
            ax[r + 1, 0].plot(tt, y, ".", color="gray", ms=2, alpha=0.5, label=f"seed's argmin (3.16){_suffix(views, v)}")
        for fld, label, kw in (("mode", "active mode", dict(color=v.color, lw=1.6)),
                               ("isolated_rotor", "isolated rotor", dict(color="purple", lw=1.2, ls=":"))):
            if ch.has(fld):
                tt, y = envelope(t, ch.num(fld))
                ax[r + 1, 0].step(tt, y, where="post", label=f"{label}{_suffix(views, v)}", **kw)
    for r, (_, _, ylabel, scale, _) in enumerate(rows):
        ax[r, 0].set_ylabel(ylabel, fontsize=9)
        if scale == "symlog":
            ax[r, 0].set_yscale("symlog", linthresh=1.0)
    ax[len(rows), 0].set_yscale("log")
    ax[len(rows), 0].set_ylabel("|varsigma_xi^(i)| (rad/s^2)", fontsize=9)
    ax[len(rows) + 1, 0].set_ylabel("mode / rotor", fontsize=9)
    for a in ax[:, 0]:
        _legend(a, ncol=4)
    _decorate_time(ax, views, label_events=False)
    s.figures.append(Figure("detector", "Detection statistics against their thresholds (orange: detection), each "
                            "model's disturbance norm, and the mode", _png(fig),
                            "The seed isolates the model with the smallest norm (argmin); the signature isolation "
                            "names the rotor whose torque signature matches the change."))
    return s


def _pct(x: np.ndarray, q: float) -> float:
    return float(np.nanpercentile(x, q)) if len(x) else math.nan


def section_recovery(views: list[FlightView]) -> Section:
    """After a rotor failure: the spin rate, the reduced-attitude error and the landing
    (the `/recovery` channel, docs/fault-tolerance.md)."""
    s = Section("recovery", "Recovery after a rotor failure")
    have = [(v, v.get("/recovery")) for v in views]
    have = [(v, ch) for v, ch in have if ch is not None and ch.has("spin_rate_rad_s")]
    if not have:
        s.notes.append("no /recovery channel: no failure mode was active in this flight.")
        return s
    fig, ax = _figure(3, 1)
    rows = []
    for v, ch in have:
        t = v.t(ch)
        spin = ch.num("spin_rate_rad_s")
        err = np.degrees(ch.num("tilt_error_rad"))
        _line(ax[0, 0], t, spin, color=v.color, lw=1, label=f"spin rate{_suffix(views, v)}")
        _line(ax[1, 0], t, err, color=v.color, lw=1, label=f"thrust-direction error{_suffix(views, v)}")
        src = next((c for c in (v.get("/truth"), v.get("/measurement")) if c is not None and c.has("position")), None)
        if src is not None:
            p = src.num("position")
            _line(ax[2, 0], v.t(src), -p[:, 2], color=v.color, lw=1, label=f"height ({src.topic}){_suffix(views, v)}")
        yaw_free = bool(ch.flag("yaw_free")[-1]) if ch.has("yaw_free") else None
        rows.append([v.label, str(int(ch.num("mode")[0])), {True: "given up", False: "held", None: "?"}[yaw_free],
                     f"{np.max(np.abs(spin)):.1f}", f"{np.percentile(err, 50):.1f}", f"{np.max(err):.1f}"])
    ax[0, 0].set_ylabel("spin (rad/s)", fontsize=9)
    ax[1, 0].set_ylabel("tilt error (deg)", fontsize=9)
    ax[2, 0].set_ylabel("up (m)", fontsize=9)
    _legend(ax[0, 0], loc="lower left")
    _decorate_time(ax, views)
    s.figures.append(Figure("recovery", "Spin rate, reduced-attitude (thrust-direction) error and height after the failure",
                            _png(fig)))
    s.tables.append(Table("Recovery", ["flight", "rotor lost", "yaw", "spin max (rad/s)", "tilt error median (deg)",
                                       "tilt error max (deg)"], rows))
    return s


def section_geometric(views: list[FlightView]) -> Section:
    """The geometric attitude mode (docs/geometric-flight.md): the attitude error Psi, the
    attitude and the height, e.g. through a recovery from upside down (`/attitude/geometric`)."""
    s = Section("geometric", "Geometric attitude (SO(3))")
    have = [(v, v.get("/attitude/geometric")) for v in views]
    have = [(v, ch) for v, ch in have if ch is not None and ch.has("psi")]
    if not have:
        s.notes.append("no /attitude/geometric channel: the flight was flown in the Euler attitude mode.")
        return s
    fig, ax = _figure(3, 1)
    rows = []
    for v, ch in have:
        t = v.t(ch)
        psi = ch.num("psi")
        _line(ax[0, 0], t, psi, color=v.color, lw=1, label=f"Psi{_suffix(views, v)}")
        src = next((c for c in (v.get("/truth"), v.get("/measurement")) if c is not None and c.has("euler")), None)
        if src is not None:
            e = np.degrees(src.num("euler"))
            for a, name in enumerate(("roll", "pitch", "yaw")):
                _line(ax[1, 0], v.t(src), e[:, a], color=v.color, lw=1, ls=("-", "--", ":")[a], label=f"{name}{_suffix(views, v)}")
            p = src.num("position")
            _line(ax[2, 0], v.t(src), -p[:, 2], color=v.color, lw=1, label=f"height ({src.topic}){_suffix(views, v)}")
        below = np.flatnonzero(psi >= 0.01)
        recovered = "never" if len(below) and below[-1] == len(psi) - 1 else \
            f"{(t[below[-1] + 1] if len(below) else t[0]) - t[0]:.2f}"
        rows.append([v.label, f"{psi[0]:.3f}", f"{psi.max():.3f}", recovered, f"{psi[-1]:.4f}"])
    ax[0, 0].set_ylabel("Psi", fontsize=9)
    ax[1, 0].set_ylabel("attitude (deg)", fontsize=9)
    ax[2, 0].set_ylabel("up (m)", fontsize=9)
    _legend(ax[0, 0], loc="upper right")
    _legend(ax[1, 0], loc="upper right")
    _decorate_time(ax, views)
    s.figures.append(Figure("geometric", "Attitude error Psi = tr(I - Rd^T R)/2, attitude and height", _png(fig)))
    s.tables.append(Table("Geometric attitude", ["flight", "Psi start", "Psi max", "below 0.01 for good after (s)",
                                                 "Psi end"], rows))
    return s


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
            period = np.round(np.diff(src.t), 7)  # sample times are exact to well under 0.1 us
            hist.append((v, {"period": period, "t": t[1:], "overrun": np.zeros(len(period), bool)}))
    if not hist:
        return s
    for v, e in hist:
        per = e["period"] * 1e3
        row = [v.label, f"{_pct(per, 50):.3f}", f"{_pct(per, 99):.3f}", f"{np.nanmax(per) if len(per) else math.nan:.3f}"]
        for key in ("latency", "compute"):
            x = e.get(key)
            row += [f"{_pct(x * 1e3, 50):.3f}", f"{_pct(x * 1e3, 99):.3f}"] if x is not None else ["-", "-"]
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
        _line(axt, e["t"], e["period"] * 1e3, color=v.color, lw=0.8, label=f"tick period{_suffix(views, v)}")
        over = e["overrun"]
        if over.any():
            axt.plot(e["t"][over], e["period"][over] * 1e3, "x", color="red", ms=4, label=f"overruns ({over.sum()}){_suffix(views, v)}")
    for a, key in zip(axh, ("period", "latency", "compute")):
        if not any(e.get(key) is not None for _, e in hist):
            a.text(0.5, 0.5, f"no {key} in this log", ha="center", va="center", transform=a.transAxes, color="gray")
            a.set_xticks([])
            a.set_yticks([])
    axt.set_ylabel("period (ms)", fontsize=9)
    axt.ticklabel_format(axis="y", useOffset=False)
    top = max(float(np.nanmax(e["period"])) * 1e3 for _, e in hist if len(e["period"]))
    axt.set_ylim(0, top * 1.1 if top > 0 else 1)
    _legend(axt)
    if len(views) > 1:
        _legend(axh[0])
    _decorate_time([axt], views, label_events=False)
    s.figures.append(Figure("timing", "Tick period, latency and compute time; the period over the flight", _png(fig)))
    return s


def section_link(views: list[FlightView]) -> Section:
    s = Section("link", "Link and bridge")
    s.notes += _missing(views, "/link", "message, drop and error counters")
    s.notes += _missing(views, "/bridge_status", "the flight controller bridge's state")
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
                row.append(_fmt(col[-1].item()) if col is not None and col.dtype != object and len(col) else "-")
            rows.append(row)
        s.tables.append(Table("Link counters at the end of the flight (last /link message)", ["counter"] + [v.label for v in views], rows))
    if not links and not bridges:
        return s
    fig, ax = _figure(4 if bridges else 2, 1, row_height=2.0)
    for v in links:
        ch = v.get("/link")
        t = v.t(ch)
        if ch.has("rx_msgs") and len(t) > 1:
            dt = np.diff(t)
            with np.errstate(divide="ignore", invalid="ignore"):
                rate = np.where(dt > 0, np.diff(ch.num("rx_msgs")) / dt, np.nan)
            _line(ax[0, 0], t[1:], rate, color=v.color, lw=1, ls=v.style, label=f"received msgs/s{_suffix(views, v)}")
            if ch.has("tx_msgs"):
                with np.errstate(divide="ignore", invalid="ignore"):
                    tx = np.where(dt > 0, np.diff(ch.num("tx_msgs")) / dt, np.nan)
                _line(ax[0, 0], t[1:], tx, color=v.color, lw=0.8, ls=":", label=f"sent msgs/s{_suffix(views, v)}")
        colors = {"rx_errors": "red", "rx_dropped": "darkorange", "mocap_rejected": "purple", "watchdog_events": "black"}
        for k, c in colors.items():
            if ch.has(k):
                ax[1, 0].step(t, ch.num(k), where="post", color=c, ls=v.style, lw=1, label=f"{k.replace('_', ' ')}{_suffix(views, v)}")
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
                ax[2, 0].step(t, code + 0.05 * v.index, where="post", color=v.color, lw=1.2, label=f"state{_suffix(views, v)}")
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
                _line(ax[3, 0], t, age, color=v.color, lw=1, ls=v.style, label=f"last command age{_suffix(views, v)}")
        ax[2, 0].set_ylabel("bridge state", fontsize=9)
        ax[3, 0].set_ylabel("command age (ms)", fontsize=9)
    for a in ax[:, 0]:
        _legend(a, ncol=3)
    _decorate_time(ax, views, label_events=False)
    s.figures.append(Figure("link", "Link traffic and counters; bridge state and command age", _png(fig)))
    return s


def section_events(views: list[FlightView]) -> Section:
    s = Section("events", "Events and log messages")
    for v in views:
        who = "" if len(views) == 1 else f" ({v.label})"
        if v.phases:
            s.tables.append(Table(f"Mission phases{who}", ["from (s)", "to (s)", "phase"],
                                  [[f"{a:.2f}", f"{b:.2f}", name] for a, b, name in v.phases]))
        else:
            s.notes.append(f"no /mission channel{who}: no flight phases.")
        if v.events:
            rows = [[f"{t:.3f}", k, _detail(d)] for t, k, d in v.events]
            s.tables.append(_limited(Table(f"Events{who}", ["t (s)", "event", "detail"], rows)))
        else:
            s.notes.append(f"no events (/event){who}.")
        log = v.get("/log")
        if log is not None:
            levels = {1: "debug", 2: "info", 3: "warning", 4: "error", 5: "fatal"}
            stamps = log.text("timestamp")
            times = []
            for st, lt in zip(stamps, log.log_time_ns):
                if isinstance(st, dict) and "sec" in st:
                    times.append(st.get("sec", 0) + st.get("nsec", 0) * 1e-9 - v.t0)
                else:
                    times.append(lt * 1e-9 - v.t0)
            lv = log.columns.get("level")
            rows = [[f"{t:.3f}", levels.get(int(l), str(l)) if l == l else "-", str(name), str(msg)]
                    for t, l, name, msg in zip(times, lv if lv is not None else [math.nan] * len(log),
                                               log.text("name"), log.text("message"))]
            s.tables.append(_limited(Table(f"Text log (/log){who}", ["t (s)", "level", "source", "message"], rows)))
        else:
            s.notes.append(f"no text log (/log){who}.")
    return s


def _limited(table: Table) -> Table:
    if len(table.rows) > MAX_TABLE_ROWS:
        n = len(table.rows)
        keep = MAX_TABLE_ROWS // 2
        table.rows = table.rows[:keep] + [["..."] * len(table.header)] + table.rows[-keep:]
        table.note = (table.note + " " if table.note else "") + f"{n} rows; the first and last {keep} shown."
    return table


def section_deck(views: list[FlightView]) -> Section:
    """Landing on a moving deck (companion.review.deck)."""
    from companion.review.deck import section_deck as build
    return build(views)


SECTIONS = (section_trajectory, section_deck, section_attitude, section_disturbances, section_rotors, section_detector,
            section_recovery, section_geometric, section_timing, section_link, section_events, section_channels)


def build_sections(views: list[FlightView]) -> list[Section]:
    """Every section, in reading order."""
    return [build(views) for build in SECTIONS]
