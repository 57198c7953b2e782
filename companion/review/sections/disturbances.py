"""The report's disturbance section: the EHGO's lumped disturbance estimates (translational
sigma_rho, rotational varsigma_xi) against the applied ones when the log has the truth, and
their RMS error (`companion.review.metrics.estimate_error_rms`).
"""

from __future__ import annotations

from companion.flight.metrics import SETTLE_S
from companion.review.metrics import estimate_error_rms, match
from companion.review.sections.content import Figure, Section, Table, missing_notes
from companion.review.sections.plotting import (AXIS_NAMES, EULER_NAMES, decorate_time, legend, new_figure,
    plot_line, suffix, to_png)
from companion.review.views import FlightView


def _estimate_figure(views, s: Section, topic: str, field_: str, truth_field: str, names, unit: str, title: str,
                     name: str, label: str) -> None:
    have = [v for v in views if v.get(topic) is not None and v.get(topic).has(field_)]
    s.notes += missing_notes(views, topic)
    if not have:
        return
    fig, ax = new_figure(3, 1)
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
                plot_line(ax[i, 0], t[ie], true_vals[1][:, i], color="k", ls="--", lw=1, label="applied (truth)" if v.index == 0 else None)
        for i in range(3):
            plot_line(ax[i, 0], t, est[:, i], color=v.color, lw=1, label=f"{label}{suffix(views, v)}")
            ax[i, 0].set_ylabel(f"{names[i]} ({unit})", fontsize=9)
        if true_vals is not None:
            rms = estimate_error_rms(t, est, *true_vals)
            if rms is not None:
                rows.append([v.label] + [f"{x:.3g}" for x in rms])
        elif v.get("/truth") is None:
            s.notes.append(("" if len(views) == 1 else f"{v.label}: ") + "no /truth: no applied disturbance to compare against.")
    legend(ax[0, 0])
    decorate_time(ax, views)
    s.figures.append(Figure(name, title, to_png(fig)))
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
