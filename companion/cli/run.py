"""`companion run`: fly a mission with a flight controller over MAVLink or PX4's uXRCE-DDS.

    companion run --fc CONN --mocap HOST:PORT [--px4 RELEASE] [--attitude CONN] [--vehicle NAME|PATH]
                  [--mission MISSION] [--log flight.mcap] [--tlog flight.tlog] [--metrics out.json]

CONN is `udpin:0.0.0.0:14540`, `udpout:HOST:PORT` or a serial device `/dev/ttyAMA0,921600`
(MAVLink with the project's motor-command dialect), or `dds` / `dds:DOMAIN` (a stock PX4
v1.16+ through the Micro XRCE-DDS Agent on this computer; `--px4` or the vehicle file's
`[px4] release` names the release, and a PX4 of another release is refused). With
`--fc dds --attitude CONN` the ticks come from PX4's MAVLink ATTITUDE on CONN (up to about
200 Hz; DDS gives 100 Hz) and the motors go over DDS (`companion.links.fc.split`).
`--mocap` is where mocap datagrams arrive (`docs/interfaces.md`); `--mocap mavlink` takes
VISION_POSITION_ESTIMATE / ATT_POS_MOCAP from the flight-controller link instead. The
mission file (`companion/missions/`, `companion.config.mission`) says what to fly; the
vehicle file's parameters are the controller's. A real flight has no simulated
disturbances, noise or failures: the simulation options (`--fail-rotor`, `--position-noise`,
...) and a mission file with simulation-only tables are refused, naming them. Exit code 0
when the mission completed (landed and disarmed), 3 when the companion stopped commanding
(the reason is printed and logged), 2 for bad arguments or files.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
import textwrap
from pathlib import Path

from companion.config.validated_toml import ConfigError
from companion.review.strict_json import write_json

DEFAULT_MISSION = "mission-ch3"
# options of `companion sim` / `sitl serve` that describe the simulated world
SIMULATION_OPTIONS = ("--seed", "--fail-rotor", "--fail-at", "--position-noise", "--airframe")


DESCRIPTION = """\
Fly a mission on a vehicle through its flight controller: a stock PX4 (1.16,
1.17, 1.18) over its uXRCE-DDS topics (--fc dds, the Micro XRCE-DDS Agent on
this computer), or a PX4 with the project's MAVLink motor commands (--fc
DEVICE,BAUD or udpin:/udpout:). It waits for the flight controller and the
motion capture, arms, takes control (OFFBOARD), flies the mission, lands and
disarms, and writes a flight log.

Exit code 0 when the mission completed (landed and disarmed); 3 when the
companion stopped commanding (the reason is printed and logged; the flight
controller's failsafe flies on) or never armed; 2 for bad arguments or files."""

EPILOG = """\
examples:
  companion run --fc dds --mocap 0.0.0.0:25000 --vehicle my-hex.toml --mission my-mission.toml
  companion run --fc /dev/ttyAMA0,921600 --mocap 0.0.0.0:25000 --vehicle my-hex.toml --mission my-mission.toml
check first: companion doctor (same --fc, --mocap, --vehicle)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from companion.config.mission import shipped_missions

    p.description = DESCRIPTION
    p.epilog = EPILOG + "\n" + textwrap.fill("shipped missions: " + ", ".join(shipped_missions()), 78,
                                              subsequent_indent="  ", break_on_hyphens=False)
    p.add_argument("--fc", metavar="CONN",
                   help="the flight controller: dds or dds:DOMAIN (PX4's uXRCE-DDS), DEVICE,BAUD, udpin:HOST:PORT or "
                        "udpout:HOST:PORT (MAVLink with the motor-command dialect); required")
    p.add_argument("--px4", default=None, metavar="RELEASE",
                   help="with --fc dds: the PX4 release (1.16, 1.17, 1.18; default: the vehicle file's [px4] release)")
    p.add_argument("--attitude", default=None, metavar="CONN",
                   help="with --fc dds: take the attitude from PX4's MAVLink on CONN (udpin:/udpout:/DEVICE,BAUD; "
                        "ATTITUDE up to about 200 Hz, where DDS gives 100 Hz); motors, commands and status stay on DDS")
    p.add_argument("--mocap", metavar="HOST:PORT|mavlink",
                   help="where the motion-capture datagrams arrive (docs/interfaces.md), or 'mavlink': "
                        "VISION_POSITION_ESTIMATE / ATT_POS_MOCAP on the flight-controller link; required")
    p.add_argument("--vehicle", default=None, metavar="NAME|PATH",
                   help="the vehicle file, or a shipped vehicle's name (default: the mission's)")
    p.add_argument("--mission", default=DEFAULT_MISSION, metavar="NAME|PATH",
                   help=f"the mission file, or a shipped mission's name (default {DEFAULT_MISSION})")
    p.add_argument("--log", type=Path, default=Path("flight.mcap"), metavar="FILE",
                   help="the flight log (MCAP, default flight.mcap)")
    p.add_argument("--tlog", type=Path, default=None, metavar="FILE",
                   help="the raw MAVLink received (default: next to --log, .tlog)")
    p.add_argument("--metrics", type=Path, metavar="FILE", help="write the run's statistics to this JSON file")
    p.add_argument("--timeout", type=float, default=600.0, metavar="S",
                   help="stop commanding after S seconds (default 600)")
    p.add_argument("--progress", action="store_true",
                   help="print 'progress t=... phase=...' lines on stdout twice a second (companion sim reads them)")
    p.add_argument("--busy-wait", action="store_true",
                   help="against a lockstep simulator: poll the link for each sample instead of sleeping "
                        "(burns a core; never for a real flight)")
    for flag in SIMULATION_OPTIONS:  # accepted only to be refused with a reason (see main)
        p.add_argument(flag, dest=f"sim_{flag[2:].replace('-', '_')}", default=None, help=argparse.SUPPRESS)
    p.add_argument("-v", "--verbose", action="store_true", help="log debug messages on stderr too")


def main(args: argparse.Namespace) -> int:
    from companion.config.mission import load_mission
    from companion.config.vehicle import load_vehicle
    from companion.flight.session import controller_options
    from companion.runtime.process import CompanionRuntime

    for flag in SIMULATION_OPTIONS:
        if getattr(args, f"sim_{flag[2:].replace('-', '_')}") is not None:
            raise ConfigError(f"{flag} is a simulation option (companion sim, sitl serve): a real flight has no "
                              "simulated world; give it to `companion sim` with a scenario")
    for flag in ("fc", "mocap"):  # required; checked here so a simulation option is named first
        if getattr(args, flag) is None:
            raise ConfigError(f"--{flag} is required")
    mission = load_mission(args.mission)
    vehicle = load_vehicle(args.vehicle or mission.vehicle)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(message)s")
    dds = args.fc == "dds" or args.fc.startswith("dds:")
    if args.px4 is not None and not dds:
        raise ConfigError("--px4 is for --fc dds (the MAVLink link does not depend on the PX4 release)")
    if args.px4 is not None:
        from companion.config.vehicle import PX4_RELEASES

        if args.px4 not in PX4_RELEASES:
            raise ConfigError(f"--px4 {args.px4}: the DDS link speaks PX4 {', '.join(PX4_RELEASES)}")
    if args.attitude is not None and not dds:
        raise ConfigError("--attitude is for --fc dds: a MAVLink flight-controller link carries the attitude itself")
    mavlink = not dds or args.attitude is not None
    if not mavlink and args.mocap == "mavlink":
        raise ConfigError("--mocap mavlink needs a MAVLink link to PX4; with --fc dds give HOST:PORT (or --attitude)")
    tlog = args.tlog or args.log.with_suffix(".tlog") if mavlink else None
    runtime = CompanionRuntime(fc=args.fc, mocap=None if args.mocap == "mavlink" else args.mocap, vehicle=vehicle,
                               mission=mission, options=controller_options(mission, vehicle), log_path=args.log,
                               tlog_path=tlog, timeout_s=args.timeout, progress=sys.stdout if args.progress else None,
                               busy_wait=args.busy_wait, px4_release=args.px4, attitude_conn=args.attitude)
    result = asyncio.run(runtime.run())
    if args.metrics:
        write_json(args.metrics, {"phase": result.phase, "reason": result.reason, **result.stats})
    if result.exit_code:
        print(f"companion run: stopped in phase {result.phase}: {result.reason}", file=sys.stderr)
    return result.exit_code
