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
    p.add_argument("--fail-rotor", type=int, metavar="N", help="lose rotor N (1-based) in flight (with --fail-at)")
    p.add_argument("--fail-at", type=float, metavar="T", help="... at T seconds")
    p.add_argument("--position-noise", type=float, metavar="M", help="mocap position noise std (m)")
    p.add_argument("--log", type=Path, default=Path("flight.mcap"), help="flight log to write (default flight.mcap)")
    p.add_argument("--no-log", action="store_true", help="do not write a flight log")
    p.add_argument("--quiet", action="store_true", help="no summary on stdout")


def main(args: argparse.Namespace) -> int:
    from companion.scenario import load_scenario
    from companion.vehicle import load_vehicle
    from sitl.inprocess import simulate

    scenario = apply_overrides(load_scenario(args.scenario), args)
    vehicle = load_vehicle(args.vehicle or scenario.vehicle)
    log_path = None if args.no_log else args.log
    result = simulate(scenario, vehicle=vehicle, log_path=log_path)
    metrics = result.metrics
    if args.metrics:
        args.metrics.write_text(json.dumps(metrics, indent=2) + "\n")
    if not args.quiet:
        print(summary(metrics, args.metrics, log_path))
    return 0


def apply_overrides(scenario, args: argparse.Namespace):
    """The scenario with the command line's --fail-rotor/--fail-at/--position-noise/--seed."""
    from companion.scenario import Failure
    from companion.validated_toml import ConfigError

    changes = {}
    if (args.fail_rotor is None) != (args.fail_at is None):
        raise ConfigError("--fail-rotor and --fail-at go together")
    if args.fail_rotor is not None:
        if args.fail_at < 0:
            raise ConfigError(f"--fail-at must be >= 0, got {args.fail_at:g}")
        changes["failures"] = (Failure(args.fail_rotor, args.fail_at),)
    if args.position_noise is not None:
        if args.position_noise < 0:
            raise ConfigError(f"--position-noise must be >= 0, got {args.position_noise:g}")
        changes["position_noise_m"] = args.position_noise
    if args.seed is not None:
        changes["seed"] = args.seed
    return scenario.with_overrides(**changes) if changes else scenario


def summary(m: dict, metrics_path: Path | None = None, log_path: Path | None = None) -> str:
    lines = [
        f"scenario {m['scenario']}  vehicle {m['vehicle']}  seed {m['seed']}",
        f"  flown          {m['duration_s']:.1f} s, {m['ticks']} ticks" + ("   CRASHED at %.2f s" % m["crash_time_s"] if m["crashed"] else ""),
        f"  position error {100 * m['position_rms_m']:.1f} cm RMS, {100 * m['position_max_m']:.1f} cm max (3-D, after 1 s)",
        f"  attitude error {m['attitude_rms_rad'] * 57.29578:.2f} deg RMS",
        f"  speed          {m['realtime_factor']:.0f}x real time ({m['wall_s']:.2f} s wall)",
    ]
    if m.get("failure_time_s") is not None:
        delay = m.get("detection_delay_s")
        lines.append(f"  rotor failure  at {m['failure_time_s']:.2f} s: " + (
            f"detected after {1e3 * delay:.0f} ms, rotor {m['isolated_rotor']} isolated after "
            f"{1e3 * m['isolation_delay_s']:.0f} ms" if delay is not None else "NOT detected"))
        lines.append(f"  recovery       {'recovered' if m['recovered'] else 'NOT recovered'}, peak deviation "
                     f"{m['max_deviation_after_failure_m']:.2f} m")
    if m.get("false_alarms"):
        lines.append(f"  FALSE ALARM    failure declared at {m['failure_detected_at_s']:.2f} s")
    if log_path:
        lines.append(f"  flight log     {log_path}   (companion review {log_path})")
    if metrics_path:
        lines.append(f"  metrics        {metrics_path}")
    return "\n".join(lines)


