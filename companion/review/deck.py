"""Landing on a moving target in a review: the metrics from the log and the figures
(docs/deck-landing.md).

Metrics (`deck_metrics_from_log`): the SITL's `deck_touchdown` event carries the plant's
figures at the first contact with the deck (horizontal offset of the centre of mass from
the deck's centre, vertical and horizontal speed relative to it, tilt); the flight landed
on the deck when that event exists, no ground `touchdown` followed and the last `/deck`
sample has a foot on it. `LIMITS` are the issue's targets (`deck_ok`). `landing_phases`
and `target_samples_rejected` come from the companion's `landing_*` events.

Figures (`section_deck`): the deck's path with the multirotor's (top view), the relative
position and speed in the approach and descent (from the truth when the log has `/deck`,
else from the companion's own estimate `/target` against its mocap), the target estimate
against the truth, and the touchdown figures as a table.
"""

from __future__ import annotations

import math

import numpy as np

LIMITS = {"touchdown_offset_m": 0.05, "touchdown_speed_m_s": 0.3, "touchdown_tilt_deg": 5.0}


def deck_verdict(m: dict) -> bool:
    """Landed on the deck within `LIMITS`."""
    return bool(m.get("landed_on_deck") and all(m.get(k) is not None and abs(m[k]) <= v for k, v in LIMITS.items()))


def deck_metrics_from_log(flight, ev: list[tuple[float, str, dict]]) -> dict:
    """The deck keys of `companion sim --metrics`, from a log with a deck (else {}): the
    plant's touchdown figures ride on `/deck` (in a merged two-process log the SITL's events
    are not on `/event`)."""
    deck = flight.get("/deck")
    touch = _touchdown(deck)
    if touch is None and deck is None:
        return {}
    from companion.review.metrics import touchdown_speed

    on_ground = touchdown_speed(flight, ev) is not None  # the ground's touchdown event, or the truth reaching z = 0
    on_deck_at_end = bool(deck.text("on_deck")[-1]) if deck is not None and len(deck) else touch is not None
    m = {
        "landed_on_deck": touch is not None and not on_ground and on_deck_at_end,
        "touched_ground": on_ground,
        "touchdown_offset_m": touch.get("offset_m") if touch else None,
        "touchdown_speed_m_s": touch.get("speed_m_s") if touch else None,
        "touchdown_horizontal_speed_m_s": touch.get("horizontal_speed_m_s") if touch else None,
        "touchdown_tilt_deg": touch.get("tilt_deg") if touch else None,
        "deck_touchdown_time_s": touch.get("time_s") if touch else None,
    }
    m["deck_ok"] = deck_verdict(m)
    # the manoeuvre's phases and rejected samples from the companion's events, as the
    # in-process runner reports them from its session (times: the log's, not mission time)
    from companion.flight.deck_landing import LandingPhase

    kinds = {f"landing_{p.value}": p.value for p in LandingPhase}
    phases = [[round(t, 3), kinds[k]] for t, k, _ in ev if k in kinds]
    if phases:
        m["landing_phases"] = phases
        m["target_samples_rejected"] = sum(k == "landing_target_jump" for _, k, _ in ev)
    return m


def _touchdown(deck) -> dict | None:
    if deck is None or not len(deck) or not deck.has("touchdown"):
        return None
    last = deck.text("touchdown")[-1]
    return last if isinstance(last, dict) and last else None


def _series(v):
    """(t, multirotor position, deck position, deck velocity, source) on common ticks, or None."""
    from companion.review.metrics import match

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


def section_deck(views):
    """The review section of a flight over a deck (empty for other flights)."""
    from companion.review import figures as fg

    s = fg.Section("deck", "Landing on the deck")
    have = [(v, _series(v)) for v in views]
    have = [(v, x) for v, x in have if x is not None]
    if not have:
        return s
    fig, ax = fg._figure(1, 1, row_height=5.0, sharex=False)
    for v, (t, p, d, _, _, src) in have:
        ax[0, 0].plot(d[:, 1], d[:, 0], "k--", lw=1, label=f"deck ({src}){fg._suffix(views, v)}")
        ax[0, 0].plot(p[:, 1], p[:, 0], color=v.color, lw=1.2, label=f"multirotor{fg._suffix(views, v)}")
        ax[0, 0].plot(p[:1, 1], p[:1, 0], "o", color=v.color, ms=5)
    ax[0, 0].set(xlabel="East (m)", ylabel="North (m)", title="top view: the deck's path and the multirotor's")
    ax[0, 0].set_aspect("equal", adjustable="datalim")
    fg._legend(ax[0, 0])
    s.figures.append(fg.Figure("paths", "The deck's path and the multirotor's", fg._png(fig), "Dot: start."))

    fig, ax = fg._figure(4, 1)
    for v, (t, p, d, dv, pv, src) in have:
        rel = p - d
        fg._line(ax[0, 0], t, 100 * np.hypot(rel[:, 0], rel[:, 1]), color=v.color, lw=1, label=f"{src}{fg._suffix(views, v)}")
        fg._line(ax[1, 0], t, -rel[:, 2], color=v.color, lw=1)
        fg._line(ax[2, 0], t, np.hypot(pv[:, 0] - dv[:, 0], pv[:, 1] - dv[:, 1]), color=v.color, lw=1)
        fg._line(ax[3, 0], t, -(pv[:, 2] - dv[:, 2]), color=v.color, lw=1)
    ax[0, 0].set_ylabel("horizontal\noffset (cm)", fontsize=9)
    ax[0, 0].set_yscale("log")
    ax[1, 0].set_ylabel("CoM above\ndeck (m)", fontsize=9)
    ax[2, 0].set_ylabel("horizontal\nrel. speed (m/s)", fontsize=9)
    ax[3, 0].set_ylabel("climb rate\nrel. (m/s)", fontsize=9)
    fg._legend(ax[0, 0])
    fg._decorate_time(ax, views)
    s.figures.append(fg.Figure("relative", "Position and speed relative to the deck", fg._png(fig),
                               "Approach, descent and touchdown (phases shaded)."))

    for v in views:
        target, deck = v.get("/target"), v.get("/deck")
        if target is None or deck is None or not target.has("states"):
            if target is None:
                s.notes.append(f"{v.label}: no /target channel (the companion's estimate of the deck).")
            continue
        from companion.review.metrics import match

        common, (i, j) = match(target.t, deck.t)
        if not len(common):
            continue
        X = np.array([np.asarray(x, float) for x in target.text("states")], float)[i]
        t = common * 1e-9 - v.t0
        fig, ax = fg._figure(2, 1)
        for a, name in enumerate(fg.AXIS_NAMES[:2]):
            fg._line(ax[0, 0], t, 100 * (X[:, a, 0] - deck.num("position")[j, a]), lw=1, label=name)
            fg._line(ax[1, 0], t, X[:, a, 1] - deck.num("velocity")[j, a], lw=1, label=name)
        ax[0, 0].set_ylabel("position\nerror (cm)", fontsize=9)
        ax[1, 0].set_ylabel("velocity\nerror (m/s)", fontsize=9)
        ax[0, 0].set_ylim(-10, 10)
        ax[1, 0].set_ylim(-1, 1)
        fg._legend(ax[0, 0])
        fg._decorate_time(ax, views)
        s.figures.append(fg.Figure(f"estimate{v.index}", f"Target estimate against the truth{fg._suffix(views, v)}",
                                   fg._png(fig), "The chain's state (one tick ahead of the samples, and the deck's "
                                   "stream latency behind the truth)."))
    rows = []
    for v in views:
        touch = _touchdown(v.get("/deck"))
        if touch is not None:
            rows.append([v.label] + [fg._fmt(touch.get(k)) for k in ("time_s", "offset_m", "speed_m_s",
                                                                    "horizontal_speed_m_s", "tilt_deg")])
    if rows:
        s.tables.append(fg.Table("Touchdown (the plant's figures at the first contact)",
                                 ["flight", "t (s)", "offset from centre (m)", "rel. vertical speed (m/s)",
                                  "rel. horizontal speed (m/s)", "tilt (deg)"], rows,
                                 f"limits: offset {LIMITS['touchdown_offset_m']} m, vertical speed "
                                 f"{LIMITS['touchdown_speed_m_s']} m/s, tilt {LIMITS['touchdown_tilt_deg']} deg"))
    s.lines.append("; ".join(f"{v.label}: {math.hypot(*(x[1][-1, :2] - x[2][-1, :2])) * 100:.1f} cm from the deck's centre "
                             f"at the end" for v, x in have))
    return s
