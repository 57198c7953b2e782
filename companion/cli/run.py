"""`companion run`: fly a mission with a flight controller over MAVLink.

    companion run --fc CONN --mocap HOST:PORT [--vehicle NAME|PATH] [--mission SCENARIO]
                  [--log flight.mcap] [--tlog flight.tlog] [--metrics out.json]

CONN is `udpin:0.0.0.0:14540`, `udpout:HOST:PORT` or a serial device `/dev/ttyAMA0,921600`.
`--mocap` is where mocap datagrams arrive (`docs/interfaces.md`); `--mocap mavlink` takes
VISION_POSITION_ESTIMATE / ATT_POS_MOCAP from the flight-controller link instead. The
mission is a scenario file's trajectory, observer options and `[mission]` (take off and
land when present); the vehicle file's parameters are the controller's. Exit code 0 when
the mission completed, 3 when the companion stopped commanding (the reason is printed and
logged), 2 for bad arguments or files.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys
from pathlib import Path

from companion.config.scenario import add_override_arguments, with_cli_overrides

DEFAULT_MISSION = "mission-ch3"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fc", required=True, help="flight-controller link: udpin:HOST:PORT, udpout:HOST:PORT or DEVICE,BAUD")
    p.add_argument("--mocap", required=True, help="HOST:PORT to receive mocap datagrams on, or 'mavlink'")
    p.add_argument("--vehicle", default=None, help="vehicle name or path (default: the mission's)")
    p.add_argument("--mission", default=DEFAULT_MISSION, help=f"scenario with the mission (default {DEFAULT_MISSION})")
    p.add_argument("--log", type=Path, default=Path("flight.mcap"), help="MCAP flight log (default flight.mcap)")
    p.add_argument("--tlog", type=Path, default=None, help="raw MAVLink log of received traffic (default: next to --log)")
    p.add_argument("--metrics", type=Path, help="write run statistics to this JSON file")
    p.add_argument("--timeout", type=float, default=600.0, help="give up after this many seconds (default 600)")
    p.add_argument("--progress", action="store_true",
                   help="print 'progress t=... phase=...' lines on stdout twice a second (for companion sim)")
    p.add_argument("--busy-wait", action="store_true",
                   help="lockstep simulation: poll the link for each sample instead of sleeping (burns a core; "
                        "never for a real flight)")
    add_override_arguments(p)
    p.add_argument("-v", "--verbose", action="store_true")


def main(args: argparse.Namespace) -> int:
    from companion.flight.session import controller_options
    from companion.runtime.process import CompanionRuntime
    from companion.config.scenario import load_scenario
    from companion.config.vehicle import load_vehicle

    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(message)s")
    scenario = with_cli_overrides(load_scenario(args.mission), args.fail_rotor, args.fail_at, args.position_noise, args.seed)
    vehicle = load_vehicle(args.vehicle or scenario.vehicle)
    tlog = args.tlog or args.log.with_suffix(".tlog")
    runtime = CompanionRuntime(args.fc, None if args.mocap == "mavlink" else args.mocap, vehicle, scenario,
                               controller_options(scenario, vehicle), args.log, tlog, timeout_s=args.timeout,
                               progress=sys.stdout if args.progress else None, busy_wait=args.busy_wait)
    result = asyncio.run(runtime.run())
    if args.metrics:
        args.metrics.write_text(json.dumps({"phase": result.phase, "reason": result.reason, **result.stats}, indent=2) + "\n")
    if result.exit_code:
        print(f"companion run: stopped in phase {result.phase}: {result.reason}", file=sys.stderr)
    return result.exit_code
