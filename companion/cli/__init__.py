"""`companion` command line: one subcommand per job, each in its own module.

Subcommand modules are imported only when used, so `companion calibrate ...` does not pay
for the flight stack and `companion --help` is instant. A module provides
`add_arguments(parser)` and `main(args) -> int`.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from companion.config.validated_toml import ConfigError

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("companion.cli.sim", "fly a scenario in simulation (SITL + companion, or --in-process)"),
    "run": ("companion.cli.run", "fly: talk to a flight controller over MAVLink"),
    "review": ("companion.review.cli", "turn MCAP flight logs into a report"),
    "log": ("companion.review.log_cli", "flight-log utilities (recover a log cut off by a crash)"),
    "calibrate": ("companion.calibration.cli", "fit vehicle-file parameters from test-stand measurements"),
    "campaign": ("companion.cli.campaign", "run a matrix of simulated flights on all cores"),
    "px4-params": ("companion.cli.px4_params", "write the PX4 parameter file (QGroundControl .params) for a vehicle"),
    "doctor": ("companion.cli.doctor", "pre-flight check of the flight controller, mocap and companion computer"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="companion", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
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
