"""The `companion` command line.

Subcommand modules are imported only when used, so `companion calibrate ...` does not pay
for the flight stack and `companion --help` is instant. A module provides
`add_arguments(parser)` (which may set the parser's `description` and `epilog`: what a
user reads under `companion COMMAND --help`) and `main(args) -> int`.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from companion.config.validated_toml import ConfigError

DESCRIPTION = """\
Fly a multirotor from a companion computer beside its PX4 flight controller:
extended high-gain observers, feedback-linearizing control, rotor-failure
recovery; a simulator to fly it against; a flight log (MCAP) of every flight."""

EPILOG = """\
start here:
  companion sim                    a simulated flight: a summary, flight.mcap
  companion review flight.mcap     that flight as an HTML report
a real vehicle:
  companion px4-params VEHICLE -o vehicle.params    load it into PX4
  companion doctor --fc CONN --mocap HOST:PORT ...  before every flight
  companion run --fc CONN --mocap HOST:PORT ...     the flight
`companion COMMAND --help` says more; docs/cli.md lists every option."""

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("companion.cli.sim", "fly a scenario in simulation and print a summary"),
    "run": ("companion.cli.run", "fly a vehicle through its flight controller, over MAVLink or PX4's uXRCE-DDS"),
    "review": ("companion.review.cli", "turn flight logs (MCAP) into an HTML report and a summary"),
    "log": ("companion.review.log_cli", "recover a flight log cut off by a crash; say what a log holds"),
    "calibrate": ("companion.calibration.cli", "fit vehicle-file values from test-stand and pendulum measurements"),
    "campaign": ("companion.cli.campaign", "fly a matrix of simulated flights on all cores and print a table"),
    "px4-params": ("companion.cli.px4_params", "write the PX4 parameters (QGroundControl .params) a vehicle needs"),
    "doctor": ("companion.cli.doctor", "check the flight controller, motion capture and this computer before a flight"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="companion", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text[0].upper() + help_text[1:] + ".",
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        if only == name:
            module = importlib.import_module(module_name)
            module.add_arguments(p)
            p.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    command = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    try:
        parser = build_parser(command)
    except ModuleNotFoundError as exc:
        print(f"companion {command}: not available in this build ({exc.name})", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    if command is None:
        parser.print_help()
        return 0 if not argv else 2
    try:
        return int(args._module.main(args) or 0)
    except ConfigError as exc:
        print(f"companion {command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"companion {command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
