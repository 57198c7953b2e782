"""The sections of a carrier-platform review (the chapter 4 vehicle,
`companion.review.carrier_platform`): the platform pose against its reference, the carrier
angle against the inverse map's beta_c, the inputs with their limits, the disturbance
estimates against the truth, and an animation of the two bodies: an SVG with SMIL animations
(no script, no network) driven by the log decimated to 25 frames a second, the reference
pose as a ghost.

Frames: vertical plane, y up, angles counter-clockwise from the vertical (beta) and the
horizontal (alpha); q1 = [xP, yP, alpha] (m, m, rad).
"""

from __future__ import annotations

import math

import numpy as np

from companion.flight.carrier_platform_metrics import SETTLE_S
from companion.review.carrier_platform import ANIMATION_FPS, POSE_NAMES, CarrierSeries, input_limits
from companion.review.sections.content import Figure, Section
from companion.review.sections.plotting import legend, new_figure, plot_line, to_png
from companion.review.views import FlightView


def build_sections(views: list[FlightView]) -> list[Section]:
    series = [CarrierSeries(v.flight) for v in views]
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
    fig, axes = new_figure(3, 2, sharex=True)
    for v, s in zip(views, series):
        t = s.t - v.t0
        for i in range(3):
            scale = 180.0 / math.pi if i == 2 else 1.0
            plot_line(axes[i, 0], t, s.q[:, i] * scale, color=v.color, ls=v.style, lw=1.2, label=f"{v.label} truth")
            plot_line(axes[i, 1], t, (s.q[:, i] - s.q_ref[:, i]) * (scale if i == 2 else 100.0), color=v.color, ls=v.style,
                  lw=1.0, label=v.label)
        if v.index == 0:
            for i in range(3):
                scale = 180.0 / math.pi if i == 2 else 1.0
                plot_line(axes[i, 0], t, s.q_ref[:, i] * scale, color="black", ls="--", lw=1.0, label="reference")
    for i, name in enumerate(POSE_NAMES):
        axes[i, 0].set_ylabel(name, fontsize=9)
        axes[i, 1].set_ylabel("error " + ("(deg)" if i == 2 else "(cm)"), fontsize=9)
    axes[0, 0].set_title("platform pose q1 and its reference", fontsize=10)
    axes[0, 1].set_title("pose error q1 - q_d", fontsize=10)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)", fontsize=9)
    legend(axes[0, 0])
    sec.figures.append(Figure("pose", "Platform pose", to_png(fig), f"errors scored after the first {SETTLE_S:g} s"))
    return sec


def _carrier(views, series) -> Section:
    sec = _missing(views, series, "cp-carrier", "Carrier angle") or Section("cp-carrier", "Carrier angle")
    if sec.notes:
        return sec
    fig, axes = new_figure(2, 1)
    for v, s in zip(views, series):
        t = s.t - v.t0
        plot_line(axes[0, 0], t, np.degrees(s.beta), color=v.color, ls=v.style, lw=1.2, label=f"beta {v.label}")
        plot_line(axes[0, 0], t, np.degrees(s.beta_c), color="black" if v.index == 0 else "gray", ls="--", lw=0.9,
              label=f"beta_c {v.label}")
        plot_line(axes[1, 0], t, np.degrees(s.beta - s.beta_c), color=v.color, ls=v.style, lw=1.0, label=v.label)
    axes[0, 0].set_ylabel("carrier angle (deg)", fontsize=9)
    axes[1, 0].set_ylabel("beta - beta_c (deg)", fontsize=9)
    axes[1, 0].set_xlabel("time (s)", fontsize=9)
    legend(axes[0, 0])
    sec.figures.append(Figure("beta", "Carrier angle", to_png(fig), "beta_c from the inverse map each tick; the carrier "
                              "follows it through the command filter and its attitude loop"))
    return sec


def _inputs(views, series) -> Section:
    sec = _missing(views, series, "cp-inputs", "Inputs") or Section("cp-inputs", "Inputs")
    if sec.notes:
        return sec
    fig, axes = new_figure(3, 1)
    names = ("u1 carrier thrust (N)", "u2 carrier torque (N m)", "u3 platform thrust (N)")
    lim = input_limits(views[0].flight)
    bounds = ((lim[0], lim[1]), (-lim[2], lim[2]), (-lim[3], lim[3]))
    for v, s in zip(views, series):
        t = s.t - v.t0
        for i in range(3):
            plot_line(axes[i, 0], t, s.u_demand[:, i], color="0.6", ls=v.style, lw=0.7, label=f"demand {v.label}")
            plot_line(axes[i, 0], t, s.u[:, i], color=v.color, ls=v.style, lw=1.1, label=f"sent {v.label}")
            if s.u_delivered is not None:
                plot_line(axes[i, 0], t, s.u_delivered[:, i], color="tab:green", ls=v.style, lw=0.8,
                      label=f"delivered {v.label}")
    for i, name in enumerate(names):
        axes[i, 0].set_ylabel(name, fontsize=9)
        for b in bounds[i]:
            if math.isfinite(b):
                axes[i, 0].axhline(b, color="red", ls=":", lw=0.9)
    axes[-1, 0].set_xlabel("time (s)", fontsize=9)
    legend(axes[0, 0])
    sec.figures.append(Figure("inputs", "Inputs", to_png(fig), "red dotted: the vehicle file's limits"))
    return sec


def _disturbances(views, series) -> Section:
    sec = _missing(views, series, "cp-disturbances", "Disturbance estimates") or Section("cp-disturbances", "Disturbance estimates")
    if sec.notes:
        return sec
    if all(s.sigma_hat is None for s in series):
        sec.notes.append("no /carrier_platform/estimate in this log")
        return sec
    fig, axes = new_figure(4, 1)
    names = ("sigma_xP (m/s^2)", "sigma_yP (m/s^2)", "sigma_alpha (rad/s^2)", "sigma_beta (rad/s^2)")
    for v, s in zip(views, series):
        t = s.t - v.t0
        for i in range(4):
            if s.sigma_hat is not None:
                plot_line(axes[i, 0], t, s.sigma_hat[:, i], color=v.color, ls=v.style, lw=1.0, label=f"estimate {v.label}")
            if v.index == 0:
                plot_line(axes[i, 0], t, s.sigma_true[:, i], color="black", ls="--", lw=1.0, label="applied")
    for i, name in enumerate(names):
        axes[i, 0].set_ylabel(name, fontsize=9)
    axes[-1, 0].set_xlabel("time (s)", fontsize=9)
    legend(axes[0, 0])
    sec.figures.append(Figure("sigma", "Disturbance estimates against the truth", to_png(fig),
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
