"""`companion review` of a carrier-platform flight (spec 10): metrics, figures, an animation.

A log whose `flight` metadata says `vehicle_kind = carrier-platform` (written by
`sitl.carrier_platform.log`) is reviewed here instead of by the multirotor sections:

- metrics: `companion.flight.carrier_platform_metrics`, the simulator's definitions, on the
  log's `/carrier_platform/*` channels (truth pose, reference, commands, estimates);
- figures: the platform pose against its reference and its errors, the carrier angle against
  the inverse map's beta_c, the inputs (sent, demanded, delivered) with their limits, and the
  disturbance estimates against the applied truth;
- an animation of the two bodies: an SVG with SMIL animations (no script, no network)
  driven by the log decimated to 25 frames a second, the reference pose as a ghost.

Frames: vertical plane, y up, angles counter-clockwise from the vertical (beta) and the
horizontal (alpha); q1 = [xP, yP, alpha] (m, m, rad).
"""

from __future__ import annotations

import math

import numpy as np

from companion.flight.carrier_platform_metrics import SETTLE_S, carrier_platform_metrics
from companion.review.figures import Figure, FlightView, Section, _figure, _legend, _line, _png
from companion.review.reader import Channel, FlightData
from companion.review.metrics import match

KIND = "carrier-platform"
TOPICS = ("/carrier_platform/truth", "/carrier_platform/reference", "/carrier_platform/command",
          "/carrier_platform/estimate", "/carrier_platform/measurement")
ANIMATION_FPS = 25.0
POSE_NAMES = ("xP (m)", "yP (m)", "alpha (deg)")


def is_carrier_platform(flight: FlightData) -> bool:
    return flight.flight.get("vehicle_kind") == KIND


def _limits(flight: FlightData) -> tuple[float, float, float, float]:
    try:
        a, b, c, d = (float(x) for x in flight.flight["limits"].split(","))
        return a, b, c, d
    except (KeyError, ValueError):
        return 0.0, math.inf, math.inf, math.inf


class _Series:
    """The channels of one flight matched on their tick times."""

    def __init__(self, flight: FlightData) -> None:
        truth, ref, cmd, est = (flight.get(t) for t in TOPICS[:4])
        self.ok = truth is not None and ref is not None and cmd is not None
        if not self.ok:
            return
        chans: list[Channel] = [truth, ref, cmd] + ([est] if est is not None else [])
        _, idx = match(*(c.t for c in chans))
        it, ir, ic = idx[:3]
        self.t = truth.t[it]
        self.q = truth.num("q")[it]
        self.beta = truth.num("beta")[it]
        self.carrier = truth.num("carrier_position")[it]
        self.sigma_true = truth.num("sigma")[it]
        self.u_delivered = truth.num("u_delivered")[it] if truth.has("u_delivered") else None
        self.q_ref = ref.num("q")[ir]
        self.beta_c = ref.num("beta_c")[ir]
        self.u = cmd.num("u")[ic]
        self.u_demand = cmd.num("u_demand")[ic]
        self.sigma_hat = None
        if est is not None:
            ie = idx[3]
            self.sigma_hat = np.column_stack((est.num("sigma_q")[ie], est.num("sigma_beta")[ie]))


def review_metrics(flight: FlightData) -> dict:
    s = _Series(flight)
    if not s.ok:
        return {"ticks": 0}
    m = carrier_platform_metrics(s.t, s.q, s.q_ref, s.u, s.u_demand, _limits(flight), s.sigma_hat, s.sigma_true,
                                 lost=any(k == "stopped" for k in _event_kinds(flight)))
    m.update({"scenario": flight.flight.get("scenario"), "vehicle": flight.flight.get("vehicle"),
              "seed": flight.flight.get("seed"), "zero_estimates": flight.flight.get("zero_estimates") == "True"})
    return m


def _event_kinds(flight: FlightData) -> list[str]:
    ev = flight.get("/event")
    if ev is None or "kind" not in ev.columns:
        return []
    return [str(k) for k in ev.columns["kind"]]


def summary_lines(v: FlightView, m: dict) -> list[str]:
    f = v.flight
    meta = f.flight
    lines = [f"{f.path.name}  {meta.get('vehicle', '?')} / {meta.get('scenario', '?')}  (carrier-platform, "
             f"{meta.get('runner', '')}, seed {meta.get('seed', '?')})" + ("  EHGO estimates zeroed" if m.get("zero_estimates") else "")]
    if not m.get("ticks"):
        lines.append("  tracking       not computable (needs /carrier_platform/truth, /reference and /command)")
        return lines
    lost = "   LOST CONTROL" if m.get("lost_control") else ""
    lines.append(f"  flown          {m['duration_s']:.1f} s, {m['ticks']} ticks{lost}")
    lines.append(f"  platform       position {100 * m['position_rms_m']:.2f} cm RMS ({100 * m['position_max_m']:.2f} max), "
                 f"angle {m['angle_rms_deg']:.3f} deg RMS ({m['angle_max_deg']:.3f} max), after {SETTLE_S:g} s")
    lines.append(f"  input peaks    u1 {m['u1_peak_n']:.1f} N, u2 {m['u2_peak_nm']:.2f} N m, u3 {m['u3_peak_n']:.2f} N; "
                 + ("within limits" if m["inputs_within_limits"] else f"demand over a limit in {m['demand_over_limits_ticks']} ticks"))
    if m.get("sigma_q_error_rms") is not None:
        lines.append(f"  disturbance    sigma_q^ error {m['sigma_q_error_rms']:.3f} RMS")
    return lines


# -- sections -------------------------------------------------------------------------

def build_sections(views: list[FlightView]) -> list[Section]:
    series = [_Series(v.flight) for v in views]
    return [_animation(views, series), _pose(views, series), _carrier(views, series), _inputs(views, series),
            _disturbances(views, series)]


def _missing(views, series, sid: str, title: str) -> Section | None:
    if all(s.ok for s in series):
        return None
    sec = Section(sid, title)
    sec.notes.append("this log lacks /carrier_platform/truth, /reference or /command: "
                     + ", ".join(v.label for v, s in zip(views, series) if not s.ok))
    return sec


def _pose(views, series) -> Section:
    sec = _missing(views, series, "cp-pose", "Platform pose") or Section("cp-pose", "Platform pose")
    if sec.notes:
        return sec
    fig, axes = _figure(3, 2, sharex=True)
    for v, s in zip(views, series):
        t = s.t - v.t0
        for i in range(3):
            scale = 180.0 / math.pi if i == 2 else 1.0
            _line(axes[i, 0], t, s.q[:, i] * scale, color=v.color, ls=v.style, lw=1.2, label=f"{v.label} truth")
            _line(axes[i, 1], t, (s.q[:, i] - s.q_ref[:, i]) * (scale if i == 2 else 100.0), color=v.color, ls=v.style,
                  lw=1.0, label=v.label)
        if v.index == 0:
            for i in range(3):
                scale = 180.0 / math.pi if i == 2 else 1.0
                _line(axes[i, 0], t, s.q_ref[:, i] * scale, color="black", ls="--", lw=1.0, label="reference")
    for i, name in enumerate(POSE_NAMES):
        axes[i, 0].set_ylabel(name, fontsize=9)
        axes[i, 1].set_ylabel("error " + ("(deg)" if i == 2 else "(cm)"), fontsize=9)
    axes[0, 0].set_title("platform pose q1 and its reference", fontsize=10)
    axes[0, 1].set_title("pose error q1 - q_d", fontsize=10)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)", fontsize=9)
    _legend(axes[0, 0])
    sec.figures.append(Figure("pose", "Platform pose", _png(fig), f"errors scored after the first {SETTLE_S:g} s"))
    return sec


def _carrier(views, series) -> Section:
    sec = _missing(views, series, "cp-carrier", "Carrier angle") or Section("cp-carrier", "Carrier angle")
    if sec.notes:
        return sec
    fig, axes = _figure(2, 1)
    for v, s in zip(views, series):
        t = s.t - v.t0
        _line(axes[0, 0], t, np.degrees(s.beta), color=v.color, ls=v.style, lw=1.2, label=f"beta {v.label}")
        _line(axes[0, 0], t, np.degrees(s.beta_c), color="black" if v.index == 0 else "gray", ls="--", lw=0.9,
              label=f"beta_c {v.label}")
        _line(axes[1, 0], t, np.degrees(s.beta - s.beta_c), color=v.color, ls=v.style, lw=1.0, label=v.label)
    axes[0, 0].set_ylabel("carrier angle (deg)", fontsize=9)
    axes[1, 0].set_ylabel("beta - beta_c (deg)", fontsize=9)
    axes[1, 0].set_xlabel("time (s)", fontsize=9)
    _legend(axes[0, 0])
    sec.figures.append(Figure("beta", "Carrier angle", _png(fig), "beta_c from the inverse map each tick; the carrier "
                              "follows it through the command filter and its attitude loop"))
    return sec


def _inputs(views, series) -> Section:
    sec = _missing(views, series, "cp-inputs", "Inputs") or Section("cp-inputs", "Inputs")
    if sec.notes:
        return sec
    fig, axes = _figure(3, 1)
    names = ("u1 carrier thrust (N)", "u2 carrier torque (N m)", "u3 platform thrust (N)")
    lim = _limits(views[0].flight)
    bounds = ((lim[0], lim[1]), (-lim[2], lim[2]), (-lim[3], lim[3]))
    for v, s in zip(views, series):
        t = s.t - v.t0
        for i in range(3):
            _line(axes[i, 0], t, s.u_demand[:, i], color="0.6", ls=v.style, lw=0.7, label=f"demand {v.label}")
            _line(axes[i, 0], t, s.u[:, i], color=v.color, ls=v.style, lw=1.1, label=f"sent {v.label}")
            if s.u_delivered is not None:
                _line(axes[i, 0], t, s.u_delivered[:, i], color="tab:green", ls=v.style, lw=0.8,
                      label=f"delivered {v.label}")
    for i, name in enumerate(names):
        axes[i, 0].set_ylabel(name, fontsize=9)
        for b in bounds[i]:
            if math.isfinite(b):
                axes[i, 0].axhline(b, color="red", ls=":", lw=0.9)
    axes[-1, 0].set_xlabel("time (s)", fontsize=9)
    _legend(axes[0, 0])
    sec.figures.append(Figure("inputs", "Inputs", _png(fig), "red dotted: the vehicle file's limits"))
    return sec


def _disturbances(views, series) -> Section:
    sec = _missing(views, series, "cp-disturbances", "Disturbance estimates") or Section("cp-disturbances", "Disturbance estimates")
    if sec.notes:
        return sec
    if all(s.sigma_hat is None for s in series):
        sec.notes.append("no /carrier_platform/estimate in this log")
        return sec
    fig, axes = _figure(4, 1)
    names = ("sigma_xP (m/s^2)", "sigma_yP (m/s^2)", "sigma_alpha (rad/s^2)", "sigma_beta (rad/s^2)")
    for v, s in zip(views, series):
        t = s.t - v.t0
        for i in range(4):
            if s.sigma_hat is not None:
                _line(axes[i, 0], t, s.sigma_hat[:, i], color=v.color, ls=v.style, lw=1.0, label=f"estimate {v.label}")
            if v.index == 0:
                _line(axes[i, 0], t, s.sigma_true[:, i], color="black", ls="--", lw=1.0, label="applied")
    for i, name in enumerate(names):
        axes[i, 0].set_ylabel(name, fontsize=9)
    axes[-1, 0].set_xlabel("time (s)", fontsize=9)
    _legend(axes[0, 0])
    sec.figures.append(Figure("sigma", "Disturbance estimates against the truth", _png(fig),
                              "the estimates also hold what the model misses (actuator lag, the carrier's lag behind beta_c)"))
    return sec


def _animation(views, series) -> Section:
    sec = _missing(views, series, "cp-animation", "Animation") or Section("cp-animation", "Animation")
    if sec.notes:
        return sec
    v, s = views[0], series[0]
    L = float(v.flight.flight.get("rod_length_m", np.hypot(*(s.carrier[0] - s.q[0, :2]))))
    svg = animation_svg(s.t - v.t0, s.q, s.beta, s.carrier, s.q_ref, L)
    sec.figures.append(Figure("animation", f"The two bodies ({v.label})", svg.encode(),
                              "the platform (blue) on its rod below the carrier (dark); the reference pose dashed; "
                              f"{ANIMATION_FPS:g} frames a second, looping", media_type="image/svg+xml"))
    return sec


def _frames(t: np.ndarray, *arrays: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """The samples nearest to a 1/ANIMATION_FPS grid."""
    grid = np.arange(t[0], t[-1] + 1e-9, 1.0 / ANIMATION_FPS)
    idx = np.clip(np.searchsorted(t, grid), 0, len(t) - 1)
    return grid, [a[idx] for a in arrays]


def _values(xy: np.ndarray) -> str:
    return ";".join(f"{x:.4f},{y:.4f}" for x, y in xy)


def _scalars(x: np.ndarray) -> str:
    return ";".join(f"{a:.3f}" for a in x)


def animation_svg(t: np.ndarray, q: np.ndarray, beta: np.ndarray, carrier: np.ndarray, q_ref: np.ndarray,
                  rod_length_m: float) -> str:
    """A looping SVG (SMIL, no script) of the platform, the rod and the carrier (world
    coordinates in metres, y up), with the reference platform pose as a dashed ghost."""
    grid, (qf, bf, cf, rf) = _frames(t, q, beta, carrier, q_ref)
    dur = max(grid[-1] - grid[0], 1.0 / ANIMATION_FPS)
    ref_carrier = rf[:, :2] + rod_length_m * np.column_stack((-np.sin(rf[:, 2]), np.cos(rf[:, 2])))
    pts = np.vstack((qf[:, :2], cf, rf[:, :2], ref_carrier))
    lo, hi = pts.min(axis=0) - 0.4, pts.max(axis=0) + 0.4
    w, h = hi - lo
    common = f'dur="{dur:.3f}s" repeatCount="indefinite" calcMode="linear"'

    def body(xy, angle_rad, inner: str) -> str:
        deg = np.degrees(angle_rad)  # the first frame as the static attribute (print, renderers without SMIL)
        return (f'<g transform="translate({xy[0, 0]:.4f},{xy[0, 1]:.4f})"><animateTransform attributeName="transform" '
                f'type="translate" values="{_values(xy)}" {common}/>'
                f'<g transform="rotate({deg[0]:.3f})"><animateTransform attributeName="transform" type="rotate" '
                f'values="{_scalars(deg)}" {common}/>{inner}</g></g>')

    def rod(a, b, style: str) -> str:
        anims = "".join(f'<animate attributeName="{n}" values="{_scalars(col)}" {common}/>'
                        for n, col in (("x1", a[:, 0]), ("y1", a[:, 1]), ("x2", b[:, 0]), ("y2", b[:, 1])))
        return f'<line x1="{a[0, 0]:.4f}" y1="{a[0, 1]:.4f}" x2="{b[0, 0]:.4f}" y2="{b[0, 1]:.4f}" {style}>{anims}</line>'

    platform = ('<rect x="-0.06" y="-0.09" width="0.12" height="0.18" fill="#6baed6" stroke="#08519c" stroke-width="0.01"/>'
                '<rect x="0.06" y="-0.08" width="0.02" height="0.16" fill="#08519c"/>')  # rotors on the thrust side
    ghost = ('<rect x="-0.06" y="-0.09" width="0.12" height="0.18" fill="none" stroke="#555" stroke-width="0.008" '
             'stroke-dasharray="0.02,0.015"/>')
    carrier_body = ('<rect x="-0.225" y="-0.02" width="0.45" height="0.04" fill="#444"/>'
                    '<rect x="-0.26" y="0.02" width="0.1" height="0.015" fill="#999"/>'
                    '<rect x="0.16" y="0.02" width="0.1" height="0.015" fill="#999"/>')
    path = " ".join(f"{x:.3f},{y:.3f}" for x, y in rf[:, :2])
    bar = (f'<rect x="{lo[0]:.3f}" y="{lo[1]:.3f}" height="{0.015 * h:.4f}" width="0" fill="#e6550d">'
           f'<animate attributeName="width" values="0;{w:.3f}" {common}/></rect>')
    px = 720
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{px}" height="{px * h / w:.0f}" '
            f'viewBox="0 0 {w:.4f} {h:.4f}">'
            f'<rect width="{w:.4f}" height="{h:.4f}" fill="#fcfcfc"/>'
            f'<g transform="translate({-lo[0]:.4f},{hi[1]:.4f}) scale(1,-1)">'
            f'<polyline points="{path}" fill="none" stroke="#bbb" stroke-width="0.008"/>'
            + rod(rf[:, :2], ref_carrier, 'stroke="#999" stroke-width="0.006" stroke-dasharray="0.02,0.015"')
            + body(rf[:, :2], rf[:, 2], ghost)
            + rod(qf[:, :2], cf, 'stroke="#8c6d31" stroke-width="0.015"')
            + body(qf[:, :2], qf[:, 2], platform)
            + body(cf, bf, carrier_body)
            + bar + "</g></svg>")
