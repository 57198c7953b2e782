"""The report's log-contents section: channels, schemas, message counts and rates, metadata,
attachments, and what a cut-off log lost.
"""

from __future__ import annotations

from companion.review.metrics import channel_rate_hz
from companion.review.sections.content import Section, Table
from companion.review.views import FlightView


def section_channels(views: list[FlightView]) -> Section:
    """What the log holds: channels, message counts, rates."""
    s = Section("channels", "Log contents")
    for v in views:
        f = v.flight
        rows = []
        for topic in sorted(f.counts):
            n = f.counts[topic]
            ch = f.channels.get(topic)
            hz = channel_rate_hz(ch) if ch is not None and topic not in ("/event", "/log", "/mission") else None
            rate = f"{hz:.1f}" if hz is not None else "-"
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
