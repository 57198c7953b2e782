"""`companion sim carrier-platform --in-process`: the chapter 4 vehicle (docs/equations.md §10).

`companion sim` hands a scenario of this kind (`sitl/scenarios/multibody/`, or a file with
`kind = "carrier-platform"`) here. It flies in-process only: there is no flight controller
of this vehicle kind to talk to, so without `--in-process` it flies in-process all the
same and says so in one line on stderr.
`--seed`, `--position-noise`, `--vehicle`, `--airframe`, `--log`, `--no-log`, `--metrics`
and `--quiet` mean what they mean for a multirotor; options that only make sense for one
(rotor failures, links, PX4 parameters) are refused.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from companion.config.validated_toml import ConfigError
from companion.review.strict_json import write_json

REFUSED = (("fail_rotor", "--fail-rotor"), ("fail_at", "--fail-at"), ("px4_params", "--px4-params"),
           ("px4", "--px4"), ("realtime", "--realtime"), ("serial", "--serial"))


def main(args: argparse.Namespace, scenario_path: Path) -> int:
    from companion.config.carrier_platform import load_carrier_platform_vehicle
    from sitl.carrier_platform.scenario import load_carrier_platform_scenario
    from sitl.carrier_platform.simulation import simulate_carrier_platform
    from sitl.plant.carrier_platform import load_carrier_platform_airframe

    for attr, flag in REFUSED:
        if getattr(args, attr, None):
            raise ConfigError(f"{flag} does not apply to the carrier-platform vehicle")
    if getattr(args, "link", "mavlink") != "mavlink":
        raise ConfigError("--link does not apply to the carrier-platform vehicle (in-process only)")
    if not args.in_process:
        print(f"companion sim: {scenario_path.stem} flies in-process (no flight controller of the carrier-platform "
              "kind to talk to)", file=sys.stderr)
    scenario = load_carrier_platform_scenario(scenario_path)
    changes: dict = {}
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.position_noise is not None:
        if args.position_noise < 0:
            raise ConfigError(f"--position-noise must be >= 0, got {args.position_noise:g}")
        changes["position_noise_m"] = args.position_noise
    scenario = dataclasses.replace(scenario, **changes)
    vehicle = load_carrier_platform_vehicle(args.vehicle or scenario.vehicle)
    airframe = load_carrier_platform_airframe(args.airframe or scenario.airframe)
    log_path = None if args.no_log else args.log
    metrics = simulate_carrier_platform(scenario, vehicle, airframe, log_path=log_path).metrics
    metrics["runner"] = "in-process"
    if args.metrics:
        write_json(args.metrics, metrics)
    if not args.quiet:
        print(summary(metrics, args.metrics, log_path))
    return 3 if metrics.get("lost_control") else 0


def summary(m: dict, metrics_path: Path | None = None, log_path: Path | None = None) -> str:
    lines = [f"scenario {m['scenario']}  vehicle {m['vehicle']} (carrier-platform)  seed {m['seed']}  (in-process)"
             + ("  EHGO estimates zeroed" if m.get("zero_estimates") else "")]
    lost = f"   LOST CONTROL ({m['stop_reason']})" if m.get("lost_control") else ""
    lines.append(f"  flown          {m['duration_s']:.1f} s, {m['ticks']} ticks{lost}")
    lines.append(f"  platform       position {100 * m['position_rms_m']:.2f} cm RMS ({100 * m['position_max_m']:.2f} max), "
                 f"angle {m['angle_rms_deg']:.3f} deg RMS ({m['angle_max_deg']:.3f} max), after 0.5 s")
    lines.append(f"  input peaks    u1 {m['u1_peak_n']:.1f} N, u2 {m['u2_peak_nm']:.2f} N m, u3 {m['u3_peak_n']:.2f} N; "
                 + ("within limits" if m["inputs_within_limits"] else f"demand over a limit in {m['demand_over_limits_ticks']} ticks"))
    lines.append(f"  speed          {m['realtime_factor']:.0f}x real time")
    if log_path:
        lines.append(f"  flight log     {log_path}   (companion review {log_path})")
    if metrics_path:
        lines.append(f"  metrics        {metrics_path}")
    return "\n".join(lines)
