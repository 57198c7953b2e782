"""`companion doctor`: the pre-flight check, run before every flight.

    companion doctor --fc CONN --mocap HOST:PORT|mavlink [--vehicle NAME|PATH]
                     [--params FILE] [--log-dir DIR] [--window S] [--no-params]
                     [--target-body N | --mission NAME|PATH]
    companion doctor --fc dds[:DOMAIN] [--attitude CONN] --mocap HOST:PORT [--px4 RELEASE] ...

Checks, one line each (`ok`, `FAIL ...; fix: ...`, or `skip` where there is nothing to
judge): the link to PX4 and its release (AUTOPILOT_VERSION, v1.15 or later), the attitude
stream at the vehicle's control rate and its arrival jitter, the flight controller's
clock (running, TIMESYNC round trip and offset), the mocap stream's rate and age (and, for
a landing on a deck, the deck's body: `--target-body`, or the `--mission`'s [landing]), the
PX4 parameters that matter against the vehicle's expected set (`--params FILE`, by
default `companion px4-params VEHICLE`'s), free disk where the logs go, and the CPU
frequency governor. Exit code 0 when nothing failed, 1 when something did, 2 for bad
arguments or files. The facts are measured over MAVLink (`companion.preflight.mavlink_facts`)
or PX4's uXRCE-DDS topics (`companion.preflight.dds_facts`: vehicle_status of the release,
another release named, vehicle_attitude; no parameters over DDS: `--attitude CONN` measures
the attitude, version and parameters on a MAVLink link beside it, as `companion run --attitude`
flies) and judged by pure checks (`companion.preflight.checks`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

DEFAULT_VEHICLE = "hex550"


DESCRIPTION = """\
Check, before every flight, what the flight depends on, one line each (`ok`,
`FAIL ...; fix: ...`, or `skip`): the link to PX4 and its release, the attitude
stream at the vehicle's control rate and its jitter, PX4's clock, the motion
capture's rate and age (and a landing deck's), PX4's parameters against the
vehicle's (`companion px4-params`), free disk for the logs and the CPU governor.
Give it the --fc, --mocap and --vehicle the flight will use. Exit code 0 when
nothing failed, 1 when something did, 2 for bad arguments or files."""

EPILOG = """\
examples:
  companion doctor --fc /dev/ttyACM0,921600 --mocap 0.0.0.0:25000 --vehicle my-hex.toml --params my-hex.params
  companion doctor --fc dds --attitude /dev/ttyACM0,921600 --mocap 0.0.0.0:25000 --vehicle my-hex.toml
over DDS alone PX4's parameters cannot be read: add --attitude CONN, or --no-params."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description, p.epilog = DESCRIPTION, EPILOG
    p.add_argument("--fc", required=True, metavar="CONN",
                   help="the flight controller, as `companion run --fc`: dds or dds:DOMAIN (PX4's uXRCE-DDS), "
                        "DEVICE,BAUD, udpin:HOST:PORT or udpout:HOST:PORT (MAVLink)")
    p.add_argument("--attitude", default=None, metavar="CONN",
                   help="with --fc dds: PX4's MAVLink link the flight takes its attitude from (companion run --attitude); "
                        "also reads the parameters")
    p.add_argument("--mocap", required=True, metavar="HOST:PORT|mavlink",
                   help="where the motion-capture datagrams arrive, or 'mavlink' (as `companion run --mocap`)")
    p.add_argument("--vehicle", default=None, metavar="NAME|PATH",
                   help=f"the vehicle file, or a shipped vehicle's name (default: the mission's, else {DEFAULT_VEHICLE})")
    p.add_argument("--params", type=Path, metavar="FILE",
                   help="the PX4 parameters expected (.params, `companion px4-params`; default: the vehicle's own set)")
    p.add_argument("--no-params", action="store_true", help="do not read and compare PX4's parameters")
    p.add_argument("--log-dir", type=Path, default=Path("."), metavar="DIR",
                   help="where the flight logs will go: its free disk is checked (default .)")
    p.add_argument("--window", type=float, default=2.0, metavar="S", help="watch the streams for S seconds (default 2)")
    p.add_argument("--target-body", type=int, default=None, metavar="N",
                   help="also check the stream of mocap body N, the deck a landing mission lands on")
    p.add_argument("--mission", default=None, metavar="NAME|PATH",
                   help="the mission to be flown: its vehicle (unless --vehicle) and, with [landing], its deck's body")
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
    target_body = args.target_body
    mission = None
    if args.mission is not None:
        from companion.config.mission import load_mission

        mission = load_mission(args.mission)
        if mission.landing is not None:
            if target_body is not None and target_body != mission.landing.target_body:
                raise ConfigError(f"--target-body {target_body}: the mission {mission.name} lands on body "
                                  f"{mission.landing.target_body}")
            target_body = mission.landing.target_body
    if target_body is not None and target_body < 2:
        raise ConfigError(f"--target-body {target_body}: bodies 0 and 1 are the multirotor's own; a deck is 2 or more")
    vehicle = load_vehicle(args.vehicle or (mission.vehicle if mission is not None else DEFAULT_VEHICLE))
    expected = Expected()
    if not args.no_params:
        if args.params is not None:
            expected = Expected(read_params(args.params), args.params.name)
        else:
            entries = {p.name: ParamEntry(vehicle.px4.sys_id, 1, p.name, p.value, p.type, 0)
                       for p in vehicle_params(vehicle)}
            expected = Expected(entries, f"`companion px4-params {vehicle.name}`")
    mocap = None if args.mocap == "mavlink" else args.mocap
    release = args.px4 or vehicle.px4_release
    if args.fc == "dds" or args.fc.startswith("dds:"):
        from companion.preflight import dds_facts

        domain = args.fc.partition(":")[2]
        if domain and not domain.isdigit():
            raise ConfigError(f"--fc {args.fc}: the DDS domain must be a number (dds:0)")
        if release == "any":
            raise ConfigError("--px4 any is for a MAVLink link; over DDS name the release (1.16, 1.17, 1.18)")
        if mocap is None and args.attitude is None:
            raise ConfigError("--mocap mavlink needs a MAVLink link to PX4; with --fc dds give HOST:PORT (or --attitude)")
        facts = dds_facts.gather(int(domain or 0), mocap, release=release, rate_hz=vehicle.control.rate_hz,
                                 window_s=args.window, attitude_conn=args.attitude,
                                 param_names=list(expected.params) if args.attitude else None,
                                 target_body=target_body)
    else:
        if args.attitude is not None:
            raise ConfigError("--attitude is for --fc dds: a MAVLink link carries the attitude itself")
        facts = mavlink_facts.gather(args.fc, mocap, rate_hz=vehicle.control.rate_hz, window_s=args.window,
                                     param_names=list(expected.params), target_body=target_body)
    facts.log_dir = str(args.log_dir)
    facts.free_bytes = host_facts.free_bytes(args.log_dir)
    facts.governors = host_facts.governors()
    results = run_checks(facts, Limits(attitude_rate_hz=vehicle.control.rate_hz,
                                       px4_release=None if release == "any" else release), expected)
    for r in results:
        print(r.line())
    failed = [r for r in results if not r.ok]
    print(f"doctor: {len(failed)} failed, {sum(r.ok and not r.skipped for r in results)} ok"
          + (" - fix the FAIL lines before flying" if failed else " - ready to fly"))
    sys.stdout.flush()
    return 1 if failed else 0
