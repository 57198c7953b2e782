"""The report's events section: mission phases, events and the text log, long tables cut to
their first and last rows.
"""

from __future__ import annotations

import math

from companion.review.sections.content import Section, Table, event_detail, limited
from companion.review.views import FlightView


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
            rows = [[f"{t:.3f}", k, event_detail(d)] for t, k, d in v.events]
            s.tables.append(limited(Table(f"Events{who}", ["t (s)", "event", "detail"], rows)))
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
            s.tables.append(limited(Table(f"Text log (/log){who}", ["t (s)", "level", "source", "message"], rows)))
        else:
            s.notes.append(f"no text log (/log){who}.")
    return s
