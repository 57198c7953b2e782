"""One self-contained HTML report: inline CSS, figures as base64 PNG, no script, no network.

It opens offline from a file, mails as one attachment, and prints. Layout: title and
flights, the text summary, the metrics (side by side for two flights), a contents list,
then one section per topic (figures, tables, and a note for what the log lacks), then the
vehicle and scenario files the flight was logged with.
"""

from __future__ import annotations

import base64
import html
import math
import re
from datetime import datetime, timezone

from companion.review.sections.content import Section, Table
from companion.review.views import FlightView

_URL = re.compile(r"(?i)\b(https?|ftp|wss?):")

CSS = """
body { font-family: -apple-system, "Segoe UI", "DejaVu Sans", Helvetica, Arial, sans-serif; margin: 0; color: #222;
       background: #fafafa; }
main { max-width: 1240px; margin: 0 auto; padding: 16px 24px 48px; background: #fff; }
h1 { font-size: 22px; margin: 8px 0 4px; } h2 { font-size: 18px; border-bottom: 2px solid #ddd; padding-bottom: 4px;
     margin-top: 36px; } h3 { font-size: 14px; margin: 18px 0 6px; }
.sub { color: #666; font-size: 13px; }
pre.summary { background: #f4f6f8; border: 1px solid #dde3e8; padding: 10px 12px; font-size: 12.5px;
              white-space: pre-wrap; line-height: 1.45; }
.kvgrid { display: grid; grid-template-columns: repeat(3, minmax(0, 1fr)); gap: 0 18px; font-size: 12.5px; margin: 6px 0 12px; }
.kvgrid div { display: flex; justify-content: space-between; border-bottom: 1px solid #eee; padding: 2px 4px; }
.kvgrid span.k { font-weight: 600; color: #333; } .kvgrid span.v { font-variant-numeric: tabular-nums; }
table { border-collapse: collapse; font-size: 12.5px; margin: 6px 0 12px; }
th, td { border: 1px solid #ddd; padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: #f0f2f4; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.diff-bad td.d { color: #b00; } tr.diff-good td.d { color: #070; }
.note { background: #fff8e1; border-left: 4px solid #f0b400; padding: 6px 10px; margin: 6px 0; font-size: 13px; }
.cut { background: #fdecea; border-left: 4px solid #d93025; padding: 8px 12px; margin: 10px 0; font-size: 14px; }
.lines { font-size: 13.5px; margin: 6px 0; } .lines li { margin: 2px 0; }
figure { margin: 10px 0 18px; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 12.5px; color: #444; margin-top: 2px; }
nav ol { columns: 3; font-size: 13px; } nav a { text-decoration: none; }
details { margin: 6px 0; font-size: 13px; } details pre { background: #f7f7f7; padding: 8px; overflow-x: auto; font-size: 12px; }
.muted { color: #888; }
"""


def _e(x) -> str:
    """Escaped text. A URL in a log message or an attached file stays readable but is not a
    reference ("http&#58;//" renders as "http://"), so the file never points at the network."""
    return _URL.sub(r"\1&#58;", html.escape(str(x), quote=True))


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and not (isinstance(x, float) and math.isnan(x))


def _val(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if math.isnan(x):
            return "-"
        return f"{x:.6g}"
    return str(x)


def metrics_table(views: list[FlightView], metrics: list[dict]) -> str:
    """One flight: a compact grid of key/value pairs; two: a table with the difference."""
    keys = list(dict.fromkeys(k for m in metrics for k in m))
    if len(metrics) == 1:
        cells = "".join(f'<div><span class="k">{_e(k)}</span><span class="v">{_e(_val(metrics[0][k]))}</span></div>'
                        for k in keys)
        return f'<div class="kvgrid metrics">{cells}</div>'

    two = len(metrics) == 2
    head = "".join(f"<th>{_e(v.label)}</th>" for v in views) + ("<th>B - A</th>" if two else "")
    rows = []
    lower_better = ("position_rms_m", "position_max_m", "attitude_rms_rad", "detection_delay_s", "isolation_delay_s",
                    "false_alarms", "max_deviation_after_failure_m", "recovery_time_s", "link_rx_errors", "watchdog_events")
    for k in keys:
        vals = [m.get(k) for m in metrics]
        cells = "".join(f'<td class="{"num" if _is_num(x) else ""}">{_e(_val(x))}</td>' for x in vals)
        cls = ""
        if two:
            a, b = vals
            if _is_num(a) and _is_num(b):
                d = b - a
                rel = f" ({100 * d / abs(a):+.1f} %)" if a else ""
                cells += f'<td class="num d">{_e(_val(d))}{_e(rel)}</td>'
                if k in lower_better and d != 0:
                    cls = ' class="diff-good"' if d < 0 else ' class="diff-bad"'
            else:
                cells += '<td class="d">' + ("" if a == b else "differs") + "</td>"
        rows.append(f"<tr{cls}><th>{_e(k)}</th>{cells}</tr>")
    return f'<table class="metrics"><tr><th>metric</th>{head}</tr>{"".join(rows)}</table>'


def table_html(t: Table) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in t.header)
    body = []
    for r in t.rows:
        cells = []
        for c in r:
            num = c.replace(".", "", 1).replace("-", "", 1).replace("e", "", 1).isdigit() if isinstance(c, str) else False
            cells.append(f'<td class="{"num" if num else ""}">{_e(c)}</td>')
        body.append("<tr>" + "".join(cells) + "</tr>")
    note = f'<div class="sub">{_e(t.note)}</div>' if t.note else ""
    return f"<h3>{_e(t.title)}</h3><table><tr>{head}</tr>{''.join(body)}</table>{note}"


def section_html(s: Section) -> str:
    parts = [f'<section id="{_e(s.id)}"><h2>{_e(s.title)}</h2>']
    for n in s.notes:
        parts.append(f'<div class="note">{_e(n)}</div>')
    if s.lines:
        parts.append('<ul class="lines">' + "".join(f"<li>{_e(x)}</li>" for x in s.lines) + "</ul>")
    for f in s.figures:
        b64 = base64.b64encode(f.png).decode("ascii")
        cap = _e(f.title) + (f" &mdash; {_e(f.caption)}" if f.caption else "")
        parts.append(f'<figure id="{_e(s.id)}-{_e(f.name)}"><img alt="{_e(f.title)}" src="data:{f.media_type};base64,{b64}">'
                     f"<figcaption>{cap}</figcaption></figure>")
    for t in s.tables:
        parts.append(table_html(t))
    if s.empty and not s.notes:
        parts.append('<div class="note">nothing to show</div>')
    parts.append("</section>")
    return "".join(parts)


def attachments_html(views: list[FlightView]) -> str:
    parts = []
    for v in views:
        for a in v.flight.attachments:
            try:
                text = a.data.decode("utf-8")
            except UnicodeDecodeError:
                parts.append(f"<details><summary>{_e(v.label)}: {_e(a.name)} ({len(a.data)} bytes, binary)</summary></details>")
                continue
            parts.append(f"<details><summary>{_e(v.label)}: {_e(a.name)} ({_e(a.media_type)}, {len(a.data)} bytes)</summary>"
                         f"<pre>{_e(text)}</pre></details>")
    if not parts:
        return '<div class="note">no files attached to the log.</div>'
    return "".join(parts)


def render(views: list[FlightView], metrics: list[dict], sections: list[Section], summary: list[list[str]]) -> str:
    """The whole report as one HTML string."""
    title = " vs ".join(v.label for v in views)
    flights = "".join(f"<li>{_e(v.label)}: <code>{_e(v.flight.path)}</code></li>" for v in views)
    cut = "".join(f'<div class="cut">{_e(v.label)}: this log is cut off ({_e(v.flight.cut_off)}); the report shows every '
                  f"complete chunk. <code>companion log recover {_e(v.flight.path.name)} -o FIXED.mcap</code> rewrites it."
                  "</div>" for v in views if v.flight.cut_off)
    nav = "".join(f'<li><a href="#{_e(s.id)}">{_e(s.title)}</a></li>' for s in sections)
    nav = '<li><a href="#metrics">Metrics</a></li>' + nav + '<li><a href="#files">Vehicle and scenario files</a></li>'
    made = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    body = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>Flight review: {_e(title)}</title><style>{CSS}</style></head><body><main>",
        f"<h1>Flight review: {_e(title)}</h1>",
        f'<div class="sub">companion review, {made}</div><ul class="sub">{flights}</ul>',
        cut,
        '<pre class="summary">' + _e("\n\n".join("\n".join(lines) for lines in summary)) + "</pre>",
        f"<nav><ol>{nav}</ol></nav>",
        '<section id="metrics"><h2>Metrics</h2>',
        '<div class="sub">The simulator\'s metric keys, computed from the log alone (companion.flight.metrics). '
        "Position from /truth when present, else /measurement; errors scored over a mission's track phase, else after the first second.</div>",
        metrics_table(views, metrics),
        "</section>",
    ]
    body += [section_html(s) for s in sections]
    body += ['<section id="files"><h2>Vehicle and scenario files</h2>', attachments_html(views), "</section>",
             "</main></body></html>"]
    return "\n".join(body)
