"""`companion campaign`: run a matrix of simulated flights on all cores.

    companion campaign CAMPAIGN [--jobs N] [--out results] [--quiet]

CAMPAIGN is a shipped campaign (`sitl/campaigns/*.toml`, listed by `--help`) or a path. Writes
`OUT.csv` and `OUT.json` (one row per flight) and `OUT-summary.json`, and prints a summary
table per disturbance set / noise / strategy.
"""

from __future__ import annotations

import argparse
import csv
import sys
import textwrap
from pathlib import Path

from companion.review.strict_json import write_json

COLUMNS = [
    ("vehicle", "vehicle", "{}"), ("scenario", "scenario", "{}"), ("noise", "position_noise_m", "{:g}"), ("strategy", "recovery", "{}"),
    ("eps", "eps", "{}"), ("switch", "switching", "{}"),
    ("runs", "runs", "{}"), ("detected", "detected", "{}"), ("delay med/max ms", ("delay_median_ms", "delay_max_ms"), "{}/{}"),
    ("isolated", "isolated_right", "{}"), ("seed argmin", "seed_argmin_right", "{}"), ("recovered", "recovered", "{}"),
    ("crashed", "crashed", "{}"), ("dev med/max m", ("deviation_median_m", "deviation_max_m"), "{}/{}"),
    ("recovery med/max s", ("recovery_median_s", "recovery_max_s"), "{}/{}"), ("false alarms", "false_alarms", "{}"),
    ("EKF false alarms", "baseline_false_alarms", "{}"), ("EKF right", "baseline_right", "{}"),
    ("landed", "landed", "{}"), ("recovered+landed", "recovered_and_landed", "{}"),
    ("touchdown med/max m/s", ("touchdown_median_m_s", "touchdown_max_m_s"), "{}/{}"),
    ("landing from failure max m", "landing_distance_max_m", "{}"), ("yaw dev max deg", "yaw_deviation_max_deg", "{}"),
    ("spin max rad/s", "spin_max_rad_s", "{}"), ("ended on own", "ended_on_own", "{}"),
]


def add_arguments(p: argparse.ArgumentParser) -> None:
    from sitl.campaign import CAMPAIGN_DIR

    p.description = ("Fly a matrix of simulated flights (in-process) on all cores. Writes one row per\n"
                     "flight to OUT.csv and OUT.json, a summary to OUT-summary.json, and prints a\n"
                     "table per disturbance set, noise and strategy. Exit code 1 when a flight failed\n"
                     "to run, 2 for bad arguments or files.")
    p.epilog = textwrap.fill("shipped campaigns: " + ", ".join(sorted(f.stem for f in CAMPAIGN_DIR.glob("*.toml"))), 78,
                             subsequent_indent="  ", break_on_hyphens=False)
    p.add_argument("campaign", metavar="CAMPAIGN", help="a shipped campaign's name (below) or a campaign file")
    p.add_argument("--jobs", type=int, default=None, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--out", type=Path, default=None, metavar="STEM",
                   help="where the results go, without the suffix (default: the campaign's name)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    from sitl.campaign import execute, load_campaign, summarise

    campaign = load_campaign(args.campaign)
    out = args.out or Path(campaign.name)
    print(f"campaign {campaign.name}: {len(campaign.runs)} flights", file=sys.stderr)
    rows = execute(campaign, args.jobs, progress=None if args.quiet else sys.stderr)
    keys = sorted({k for r in rows for k in r}, key=lambda k: (k not in rows[0], k))
    with open(out.with_suffix(".csv"), "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    write_json(out.with_suffix(".json"), rows, indent=1)
    summary = summarise(rows)
    write_json(Path(f"{out}-summary.json"), summary, indent=1)
    print(format_table(summary))
    print(f"\nrows: {out.with_suffix('.csv')}, {out.with_suffix('.json')}; summary: {out}-summary.json")
    return 1 if any(s["errors"] for s in summary) else 0


def format_table(summary: list[dict]) -> str:
    used = [c for c in COLUMNS if any(_value(s, c) not in ("None", "None/None") for s in summary)]
    cells = [[c[0] for c in used]] + [[_value(s, c) for c in used] for s in summary]
    widths = [max(len(row[i]) for row in cells) for i in range(len(used))]
    return "\n".join("  ".join(v.ljust(w) for v, w in zip(row, widths)) for row in cells)


def _value(s: dict, column) -> str:
    _, key, fmt = column
    keys = key if isinstance(key, tuple) else (key,)
    vals = [s.get(k) for k in keys]
    vals = [round(v, 3) if isinstance(v, float) and k != "position_noise_m" else v for k, v in zip(keys, vals)]
    return fmt.format(*vals) if all(v is not None for v in vals) or len(vals) > 1 else "None"
