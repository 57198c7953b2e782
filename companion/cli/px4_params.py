"""`companion px4-params`: the PX4 parameter file for a vehicle.

    companion px4-params VEHICLE [-o vehicle.params] [--arm-without-rc]

VEHICLE is a shipped vehicle name (`companion/vehicles/`) or a path. Writes a
QGroundControl `.params` file (load it in QGC: Vehicle Setup > Parameters > Tools > Load
from file, or `param load` in the PX4 shell) with a comment giving each value's reason
(`companion.config.px4_params`); without `-o` it goes to stdout. The same file loads into
the SITL (`sitl serve --px4-params FILE`) and is what `companion doctor --params FILE`
compares the flight controller against. Exit code 2 when the vehicle file is wrong (the
message names the field).
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    from companion.config.vehicle import shipped_vehicles

    p.description = ("Write the PX4 parameters a vehicle file needs, as a QGroundControl .params file\n"
                     "with a reason for each value. Load it in QGroundControl (Vehicle Setup >\n"
                     "Parameters > Tools > Load from file) and reboot the flight controller;\n"
                     "`companion doctor --params FILE` checks PX4 against it, `companion sim\n"
                     "--px4-params FILE` flies it in simulation first. Exit code 2 when the vehicle\n"
                     "file is wrong (the message names the field).")
    p.epilog = textwrap.fill("shipped vehicles: " + ", ".join(shipped_vehicles()), 78, subsequent_indent="  ",
                             break_on_hyphens=False)
    p.add_argument("vehicle", metavar="VEHICLE", help="the vehicle file, or a shipped vehicle's name (below)")
    p.add_argument("-o", "--output", type=Path, metavar="FILE", help="the .params file to write (default: stdout)")
    p.add_argument("--arm-without-rc", action="store_true",
                   help="let PX4 arm and fly offboard with no RC transmitter (COM_RC_IN_MODE 4, COM_RCL_EXCEPT)")


def main(args: argparse.Namespace) -> int:
    from companion.config.px4_params import format_params, vehicle_params
    from companion.config.vehicle import load_vehicle

    vehicle = load_vehicle(args.vehicle)
    params = vehicle_params(vehicle, arm_without_rc=args.arm_without_rc)
    header = [f"PX4 parameters for vehicle {vehicle.name} ({vehicle.path.name if vehicle.path else vehicle.source}),",
              "written by `companion px4-params`: regenerate after editing the vehicle file.",
              "Load in QGroundControl (Parameters > Tools > Load from file) and reboot the flight controller.",
              ""]
    text = format_params(params, vehicle_id=vehicle.px4.sys_id, header=header)
    if args.output is None:
        sys.stdout.write(text)
    else:
        args.output.write_text(text)
        print(f"companion px4-params: {len(params)} parameters for {vehicle.name} -> {args.output}", file=sys.stderr)
    return 0
