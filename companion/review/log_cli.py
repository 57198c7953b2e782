"""`companion log`: flight-log utilities.

    companion log recover BROKEN.mcap -o FIXED.mcap [--force]
    companion log info FLIGHT.mcap

`recover` rewrites a log cut off by a crash or power loss (no footer, a half-written last
chunk) into a finished file with every complete chunk, and prints how much was recovered
per channel, the time of the last recovered message and how many bytes were lost.
`info` lists what a log holds (metadata, attachments, channels with message counts and
rates) and whether it is finished.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from companion.review.records import LogError


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="log_command", metavar="ACTION", required=True)
    r = sub.add_parser("recover", help="rewrite a cut-off log with every complete chunk",
                       description="rewrite a log cut off by a crash or power loss with every complete chunk")
    r.add_argument("log", type=Path, metavar="BROKEN.mcap")
    r.add_argument("-o", "--output", type=Path, metavar="FIXED.mcap",
                   help="where to write the recovered log (default: BROKEN.recovered.mcap)")
    r.add_argument("--force", action="store_true", help="overwrite the output if it exists")
    i = sub.add_parser("info", help="what a log holds, and whether it is finished")
    i.add_argument("log", type=Path, metavar="FLIGHT.mcap")


def main(args: argparse.Namespace) -> int:
    try:
        if args.log_command == "recover":
            return _recover(args)
        return _info(args)
    except LogError as exc:
        print(f"companion log {args.log_command}: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"companion log {args.log_command}: {exc}", file=sys.stderr)
        return 1


def _recover(args: argparse.Namespace) -> int:
    from companion.review.recover import recover

    out = args.output or args.log.with_name(args.log.stem + ".recovered.mcap")
    if out.exists() and not args.force:
        print(f"companion log recover: {out} exists (--force overwrites it)", file=sys.stderr)
        return 1
    result = recover(args.log, out)
    print(result.report())
    return 0


def _info(args: argparse.Namespace) -> int:
    from companion.review.reader import read_flight

    f = read_flight(args.log, fields={})
    print(f"{f.path}  {f.size / 1e6:.1f} MB  " + ("finished" if f.finished else f"CUT OFF: {f.cut_off} "
          f"({f.bytes_unread} bytes unreadable; companion log recover {f.path} -o FIXED.mcap)"))
    for name, meta in f.metadata.items():
        print(f"  metadata {name}: " + ", ".join(f"{k}={v}" for k, v in meta.items()))
    for a in f.attachments:
        print(f"  attachment {a.name} ({a.media_type}, {len(a.data)} bytes)")
    width = max((len(t) for t in f.counts), default=0)
    for topic in sorted(f.counts):
        print(f"  {topic:<{width}}  {f.counts[topic]:>9}  {f.schemas.get(topic, '')}")
    for w in f.warnings:
        print(f"  warning: {w}")
    return 0
