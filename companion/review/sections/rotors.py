"""The report's rotor section: modelled, true and commanded rotor speeds, the PWM per rotor and
the thrust command, and the ticks the watchdog withheld.
"""

from __future__ import annotations

import matplotlib
import numpy as np

from companion.review.sections.content import Figure, Section, missing_notes
from companion.review.sections.plotting import decorate_time, legend, new_figure, plot_line, suffix, to_png
from companion.review.views import FlightView


def section_rotors(views: list[FlightView]) -> Section:
    s = Section("rotors", "Rotors")
    s.notes += missing_notes(views, "/rotor_speed/model", "modelled rotor speeds")
    s.notes += missing_notes(views, "/command", "PWM and commanded speeds")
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
    fig, ax = new_figure(rows, cols, row_height=2.3)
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
                plot_line(ax.flat[j], v.t(ch), w[:, j], ls=v.style, label=f"{label}{suffix(views, v)}" if j == 0 else None, **kw)
                any_speed = True
    for j, a in enumerate(ax.flat):
        if j < n:
            a.set_title(f"rotor {j + 1}", fontsize=9)
            a.set_ylabel("rad/s", fontsize=8)
        else:
            a.set_visible(False)
    if any_speed:
        legend(ax.flat[0])
        decorate_time(ax, views, label_events=False)
        for a in ax[-1]:
            a.set_xlabel(ax.flat[-1].get_xlabel(), fontsize=9)
        s.figures.append(Figure("speeds", "Rotor speeds: modelled (the companion's), true (simulation) and commanded", to_png(fig)))
    if not any(v.get("/truth") is not None and v.get("/truth").has("rotor_speeds") for v in views):
        s.notes.append("no true rotor speeds (/truth): a real flight, or a simulator that does not log them.")
    cmd = [v for v in views if v.get("/command") is not None and v.get("/command").has("pwm_us")]
    if cmd:
        fig, ax = new_figure(2, 1, row_height=2.6)
        colors = matplotlib.colormaps["tab10"]
        for v in cmd:
            ch = v.get("/command")
            pwm = ch.num("pwm_us")
            t = v.t(ch)
            for j in range(pwm.shape[1]):
                plot_line(ax[0, 0], t, pwm[:, j], color=colors(j % 10), lw=0.9, ls=v.style,
                      label=f"rotor {j + 1}" if v.index == 0 else None)
            if ch.has("thrust_n"):
                plot_line(ax[1, 0], t, ch.num("thrust_n"), color=v.color, lw=1, label=f"thrust command{suffix(views, v)}")
            if ch.has("sent"):
                withheld = ~ch.flag("sent")
                if withheld.any():
                    ax[1, 0].plot(t[withheld], np.zeros(withheld.sum()), "x", color="red", ms=4,
                                  label=f"withheld by the watchdog ({withheld.sum()}){suffix(views, v)}")
        ax[0, 0].set_ylabel("PWM (us)", fontsize=9)
        ax[1, 0].set_ylabel("thrust (N)", fontsize=9)
        legend(ax[0, 0], ncol=min(pwm.shape[1], 8))
        legend(ax[1, 0])
        decorate_time(ax, views, label_events=False)
        s.figures.append(Figure("pwm", "PWM per rotor and the thrust command (/command)", to_png(fig)))
    return s
