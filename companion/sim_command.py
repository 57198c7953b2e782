"""`companion sim`: fly a scenario in simulation and summarise it.

    companion sim [SCENARIO] [--in-process] [--vehicle NAME|PATH] [--seed N] [--metrics out.json]

SCENARIO is a shipped scenario name (`sitl/scenarios/*.toml`) or a path; the default is
the seed's chapter 3 mission (`seed-ch3`). `--in-process` runs controller and plant in one
loop (no MAVLink).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DEFAULT_SCENARIO = "seed-ch3"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, help=f"scenario name or path (default {DEFAULT_SCENARIO})")
    p.add_argument("--in-process", action="store_true", help="controller and plant in one process, no MAVLink")
    p.add_argument("--vehicle", help="vehicle name or path (overrides the scenario's)")
    p.add_argument("--seed", type=int, help="random seed (overrides the scenario's)")
    p.add_argument("--metrics", type=Path, help="write the flight metrics to this JSON file")
    p.add_argument("--log", type=Path, default=Path("flight.mcap"), help="flight log to write (default flight.mcap)")
    p.add_argument("--no-log", action="store_true", help="do not write a flight log")
    p.add_argument("--quiet", action="store_true", help="no summary on stdout")


def main(args: argparse.Namespace) -> int:
    from companion.scenario import load_scenario
    from companion.vehicle import load_vehicle
    from sitl.inprocess import simulate

    scenario = load_scenario(args.scenario)
    vehicle = load_vehicle(args.vehicle or scenario.vehicle)
    log_path = None if args.no_log else args.log
    result = simulate(scenario, vehicle=vehicle, seed=args.seed, log_path=log_path)
    metrics = result.metrics
    if args.metrics:
        args.metrics.write_text(json.dumps(metrics, indent=2) + "\n")
    if not args.quiet:
        print(summary(metrics, args.metrics, log_path))
    return 0


def summary(m: dict, metrics_path: Path | None = None, log_path: Path | None = None) -> str:
    lines = [
        f"scenario {m['scenario']}  vehicle {m['vehicle']}  seed {m['seed']}",
        f"  flown          {m['duration_s']:.1f} s, {m['ticks']} ticks" + ("   CRASHED at %.2f s" % m["crash_time_s"] if m["crashed"] else ""),
        f"  position error {100 * m['position_rms_m']:.1f} cm RMS, {100 * m['position_max_m']:.1f} cm max (3-D, after 1 s)",
        f"  attitude error {m['attitude_rms_rad'] * 57.29578:.2f} deg RMS",
        f"  speed          {m['realtime_factor']:.0f}x real time ({m['wall_s']:.2f} s wall)",
    ]
    if log_path:
        lines.append(f"  flight log     {log_path}   (companion review {log_path})")
    if metrics_path:
        lines.append(f"  metrics        {metrics_path}")
    return "\n".join(lines)


