"""One flight as the review sees it (`FlightView`): the log, its label and colour, the clock
origin and what `companion.review.metrics` matched and found in it (tracking, scoring window,
failure timeline, events, mission phases)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.review.metrics import (FailureTimeline, Tracking, events, failure_timeline, phases, scored_samples,
                                      time_origin, tracking)
from companion.review.reader import Channel, FlightData

FLIGHT_COLORS = ("tab:blue", "tab:red")
FLIGHT_STYLES = ("-", "--")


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
    """One view per flight, labelled apart (A:, B:) when two flights carry the same label."""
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
