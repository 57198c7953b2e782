"""`companion review`: flight logs -> a report a person reads in a minute, and metrics.

    companion review FLIGHT.mcap [B.mcap] [-o report.html] [--metrics out.json] [--png DIR]
                     [--no-report] [--quiet]

One log: a self-contained HTML report (default: next to the log, FLIGHT.html) and a short
text summary on stdout. Two logs: the same report with both flights overlaid and their
metrics side by side. `--metrics` writes the simulator's metric keys computed from the log
(two logs: {log path: metrics}); `--png` writes every figure as a PNG too.

A log cut off by a crash is reviewed up to its last complete chunk, with a warning (and
`companion log recover` rewrites it). A file that is not a readable flight log gives one
line on stderr and exit status 1, never a traceback (set COMPANION_DEBUG=1 to get one).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from companion.review.records import LogError
from companion.review.strict_json import write_json

# What the review decodes; other fields (and other channels) are skipped.
REVIEW_FIELDS: dict[str, tuple[str, ...] | None] = {
    "/measurement": ("position", "euler"),
    "/estimate/translation": ("model", "sigma_rho"),
    "/estimate/rotation": ("model", "varsigma_xi"),
    "/reference": ("position", "euler", "yaw"),
    "/command": ("seq", "mode", "thrust_n", "rotor_speed_cmd", "pwm_us", "sent"),
    "/rotor_speed/model": ("rad_s",),
    "/truth": ("position", "velocity", "quaternion", "euler", "rotor_speeds", "disturbance_rotation", "disturbance_translation",
               "failed_rotor"),
    "/timing": None, "/link": None, "/bridge_status": None, "/detector": None, "/recovery": None,
    "/attitude/geometric": ("psi",),
    "/deck": ("position", "velocity", "on_deck", "touchdown"), "/target": ("states",),  # a landing on a deck
    "/mission": None, "/event": None, "/log": None,
}
REVIEW_FIELDS.update({  # the carrier-platform vehicle's (companion.review.carrier_platform)
    "/carrier_platform/truth": ("q", "beta", "carrier_position", "sigma", "u_delivered"),
    "/carrier_platform/reference": ("q", "beta_c"), "/carrier_platform/command": ("u", "u_demand"),
    "/carrier_platform/estimate": ("sigma_q", "sigma_beta"), "/carrier_platform/measurement": ("q", "beta"),
})


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", type=Path, metavar="FLIGHT.mcap", help="one flight log, or two to compare")
    p.add_argument("-o", "--output", type=Path, help="HTML report to write (default: next to the first log, .html)")
    p.add_argument("--metrics", type=Path, help="write the metrics to this JSON file")
    p.add_argument("--png", type=Path, metavar="DIR", help="also write every figure as a PNG into DIR")
    p.add_argument("--no-report", action="store_true", help="no HTML report (metrics and summary only)")
    p.add_argument("--quiet", action="store_true", help="no summary on stdout")


def default_output(logs: list[Path]) -> Path:
    if len(logs) == 1:
        return logs[0].with_suffix(".html")
    return logs[0].parent / f"{logs[0].stem}-vs-{logs[1].stem}.html"


def read_logs(paths: list[Path]):
    """Read every log (LogError for one that is not a readable flight log)."""
    from companion.review.reader import read_flight

    flights = []
    for p in paths:
        f = read_flight(p, REVIEW_FIELDS)
        if not any(len(ch) for ch in f.channels.values()):
            why = f" ({f.cut_off})" if f.cut_off else ""
            raise LogError(f"{p}: no flight data in this log{why}")
        flights.append(f)
    return flights


def review_files(paths: list[Path], html: Path | None = None, metrics: Path | None = None, png: Path | None = None,
                 quiet: bool = False, out=None, err=None) -> dict[str, float]:
    """Review `paths` (one or two logs); returns the seconds each stage took.
    Raises LogError for a log that cannot be read. `out`/`err`: default stdout/stderr."""
    out = out or sys.stdout
    err = err or sys.stderr
    from companion.review import carrier_platform, summary
    from companion.review.html import render
    from companion.review.metrics import review_metrics
    from companion.review.sections import build_sections as multirotor_sections
    from companion.review.sections import carrier_platform as carrier_platform_sections
    from companion.review.views import make_views

    stages: dict[str, float] = {}
    t0 = time.perf_counter()
    flights = read_logs(paths)
    stages["read"] = time.perf_counter() - t0
    for f in flights:
        if f.cut_off:
            print(f"companion review: warning: {f.path} is cut off ({f.cut_off}); reviewing its complete chunks "
                  f"({f.bytes_unread} bytes unreadable). `companion log recover {f.path} -o FIXED.mcap` rewrites it.",
                  file=err)
        for w in f.warnings:
            print(f"companion review: warning: {f.path}: {w}", file=err)
    metrics_of, build_sections, summary_lines = review_metrics, multirotor_sections, summary.summary_lines
    if any(carrier_platform.is_carrier_platform(f) for f in flights):  # the chapter 4 vehicle: its own review
        if not all(carrier_platform.is_carrier_platform(f) for f in flights):
            raise LogError("a carrier-platform log compares only with another carrier-platform log")
        metrics_of, build_sections, summary_lines = (carrier_platform.review_metrics, carrier_platform_sections.build_sections,
                                                     carrier_platform.summary_lines)
    t0 = time.perf_counter()
    all_metrics = [metrics_of(f) for f in flights]
    stages["metrics"] = time.perf_counter() - t0
    views = make_views(flights)
    lines = [summary_lines(v, m) for v, m in zip(views, all_metrics)]
    if metrics is not None:
        data = all_metrics[0] if len(flights) == 1 else {str(f.path): m for f, m in zip(flights, all_metrics)}
        metrics.parent.mkdir(parents=True, exist_ok=True)
        write_json(metrics, data)
    if html is not None or png is not None:
        t0 = time.perf_counter()
        sections = build_sections(views)
        stages["figures"] = time.perf_counter() - t0
        if png is not None:
            png.mkdir(parents=True, exist_ok=True)
            for s in sections:
                for fig in s.figures:
                    suffix = ".svg" if fig.media_type == "image/svg+xml" else ".png"
                    (png / f"{s.id}-{fig.name}{suffix}").write_bytes(fig.png)
        if html is not None:
            t0 = time.perf_counter()
            html.parent.mkdir(parents=True, exist_ok=True)
            html.write_text(render(views, all_metrics, sections, lines), encoding="utf-8")
            stages["html"] = time.perf_counter() - t0
    if not quiet:
        for block in lines:
            print("\n".join(block), file=out)
        if html is not None:
            print(f"  report         {html} ({html.stat().st_size / 1e6:.1f} MB)", file=out)
        if metrics is not None:
            print(f"  metrics        {metrics}", file=out)
        if png is not None:
            print(f"  figures        {png}/", file=out)
    return stages


def main(args: argparse.Namespace) -> int:
    if len(args.logs) > 2:
        print("companion review: give one log, or two to compare", file=sys.stderr)
        return 2
    html = None if args.no_report else (args.output or default_output(args.logs))
    try:
        review_files(args.logs, html=html, metrics=args.metrics, png=args.png, quiet=args.quiet)
    except LogError as exc:
        print(f"companion review: {exc}", file=sys.stderr)
        return 1
    except MemoryError:
        print("companion review: out of memory reading the log", file=sys.stderr)
        return 1
    except Exception as exc:  # a log this reader did not foresee: one line, not a traceback
        if os.environ.get("COMPANION_DEBUG"):
            raise
        print(f"companion review: cannot review {' '.join(map(str, args.logs))}: {type(exc).__name__}: {exc} "
              "(COMPANION_DEBUG=1 shows where)", file=sys.stderr)
        return 1
    return 0
