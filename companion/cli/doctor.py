"""`companion doctor`: the pre-flight check, run before every flight.

    companion doctor --fc CONN --mocap HOST:PORT|mavlink [--vehicle NAME|PATH]
                     [--params FILE] [--log-dir DIR] [--window S] [--no-params]

Checks, one line each (`ok`, `FAIL ...; fix: ...`, or `skip` where there is nothing to
judge): the link to PX4 and its release (AUTOPILOT_VERSION, v1.15 or later), the attitude
stream at the vehicle's control rate and its arrival jitter, the flight controller's
clock (running, TIMESYNC round trip and offset), the mocap stream's rate and age, the
PX4 parameters that matter against the vehicle's expected set (`--params FILE`, by
default `companion px4-params VEHICLE`'s), free disk where the logs go, and the CPU
frequency governor. Exit code 0 when nothing failed, 1 when something did, 2 for bad
arguments or files. The facts are measured over MAVLink (`companion.preflight.mavlink_facts`)
and judged by pure checks (`companion.preflight.checks`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEFAULT_VEHICLE = "hex550"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fc", required=True, help="flight-controller link: udpin:HOST:PORT, udpout:HOST:PORT or DEVICE,BAUD")
    p.add_argument("--mocap", required=True, help="HOST:PORT mocap datagrams arrive on, or 'mavlink'")
    p.add_argument("--vehicle", default=DEFAULT_VEHICLE, help=f"vehicle name or path (default {DEFAULT_VEHICLE})")
    p.add_argument("--params", type=Path, help="the expected PX4 parameters (.params; default: the vehicle's own set)")
    p.add_argument("--no-params", action="store_true", help="do not read and compare the PX4 parameters")
    p.add_argument("--log-dir", type=Path, default=Path("."), help="where flight logs go (free disk; default .)")
    p.add_argument("--window", type=float, default=2.0, help="seconds to watch the streams (default 2)")
    p.add_argument("--px4", default=None, metavar="RELEASE|any",
                   help="the PX4 release the flight's DDS messages are for (default: the vehicle file's [px4] release); "
                        "'any': v1.15 or later (a MAVLink bridge firmware)")


def main(args: argparse.Namespace) -> int:
    from companion.config.px4_params import ParamEntry, read_params, vehicle_params
    from companion.config.validated_toml import ConfigError
    from companion.config.vehicle import load_vehicle
    from companion.preflight import host_facts, mavlink_facts
    from companion.preflight.checks import Expected, Limits, run_checks

    if args.window <= 0.2:
        raise ConfigError("--window must be longer than 0.2 s")
    vehicle = load_vehicle(args.vehicle)
    expected = Expected()
    if not args.no_params:
        if args.params is not None:
            expected = Expected(read_params(args.params), args.params.name)
        else:
            entries = {p.name: ParamEntry(vehicle.px4.sys_id, 1, p.name, p.value, p.type, 0)
                       for p in vehicle_params(vehicle)}
            expected = Expected(entries, f"`companion px4-params {vehicle.name}`")
    facts = mavlink_facts.gather(args.fc, None if args.mocap == "mavlink" else args.mocap,
                                 rate_hz=vehicle.control.rate_hz, window_s=args.window,
                                 param_names=list(expected.params))
    facts.log_dir = str(args.log_dir)
    facts.free_bytes = host_facts.free_bytes(args.log_dir)
    facts.governors = host_facts.governors()
    release = args.px4 or vehicle.px4_release
    results = run_checks(facts, Limits(attitude_rate_hz=vehicle.control.rate_hz,
                                       px4_release=None if release == "any" else release), expected)
    for r in results:
        print(r.line())
    failed = [r for r in results if not r.ok]
    print(f"doctor: {len(failed)} failed, {sum(r.ok and not r.skipped for r in results)} ok"
          + (" - fix the FAIL lines before flying" if failed else " - ready to fly"))
    sys.stdout.flush()
    return 1 if failed else 0
