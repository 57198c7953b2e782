"""`sitl` command line.

    sitl serve [SCENARIO] (--mavlink CONN | --dds [DOMAIN] [--px4 RELEASE] [--mavlink CONN]) --mocap CONN
               [--vehicle NAME|PATH] [--airframe NAME|PATH [--airframe-mismatch-ok]] [--seed N]
               [--lockstep | --realtime] [--log sitl.mcap] [--mocap-rate HZ] [--mocap-latency S]
               [--lockstep-timeout S] [--busy-wait] [--px4-params FILE]

Serves a simulated PX4 flight controller and vehicle (docs/sitl.md). Prints one line,
`sitl ready mavlink=... mocap=... mode=...` (`dds=domain:N px4=R` with --dds), on stdout when it serves, and nothing else
there (warnings go to stderr). SIGINT or SIGTERM stop it cleanly (the log is closed);
the exit code is then 0. Bad arguments or files: exit code 2.

The simulation options every simulated-flight command takes (`--seed`, `--fail-rotor`,
`--fail-at`, `--position-noise`, `--airframe`) are defined here once, for `companion sim`
too (`add_override_arguments`, `with_cli_overrides`).
"""

from __future__ import annotations

import argparse
import signal
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

from sitl.scenario import Failure, Scenario
from companion.config.validated_toml import ConfigError

DEFAULT_SCENARIO = "hover"


def with_cli_overrides(scenario: Scenario, fail_rotor: int | None = None, fail_at: float | None = None,
                       position_noise: float | None = None, seed: int | None = None,
                       airframe: str | None = None) -> Scenario:
    """The scenario with the command line's --fail-rotor/--fail-at/--position-noise/--seed/--airframe."""
    changes: dict = {}
    if (fail_rotor is None) != (fail_at is None):
        raise ConfigError("--fail-rotor and --fail-at go together")
    if fail_rotor is not None:
        if fail_at < 0:
            raise ConfigError(f"--fail-at must be >= 0, got {fail_at:g}")
        if fail_rotor < 1:
            raise ConfigError(f"--fail-rotor must be >= 1, got {fail_rotor}")
        changes["failures"] = (Failure(fail_rotor, fail_at),)
    if position_noise is not None:
        if position_noise < 0:
            raise ConfigError(f"--position-noise must be >= 0, got {position_noise:g}")
        changes["position_noise_m"] = position_noise
    if seed is not None:
        changes["seed"] = seed
    if airframe is not None:
        changes["airframe"] = airframe
    return scenario.with_overrides(**changes) if changes else scenario


# the simulation options every simulated-flight command accepts (and `companion run` refuses)
OVERRIDE_OPTIONS = (
    ("--seed", dict(type=int, help="random seed of the simulated noise (overrides the scenario's)")),
    ("--fail-rotor", dict(type=int, metavar="N", help="lose rotor N (1-based) in flight (with --fail-at)")),
    ("--fail-at", dict(type=float, metavar="T", help="when the rotor is lost: T seconds of simulated time (with --fail-rotor)")),
    ("--position-noise", dict(type=float, metavar="M", help="simulated mocap position noise std (m)")),
    ("--airframe", dict(metavar="NAME|PATH", help="simulated airframe (sitl/airframes; default: the vehicle file's)")),
)


def add_override_arguments(p: argparse.ArgumentParser) -> None:
    for flag, kw in OVERRIDE_OPTIONS:
        p.add_argument(flag, **kw)


SERVE_DESCRIPTION = """\
Serve a simulated PX4 and vehicle flying SCENARIO: MAVLink (--mavlink), PX4's
uXRCE-DDS topics as PX4 with its client and agent (--dds), or both, and the
motion capture (--mocap). In lockstep (the default) it steps with the motor
commands; --realtime runs on the wall clock. It prints one line, `sitl ready
...`, on stdout once it serves. SIGINT or SIGTERM stop it cleanly (exit 0);
bad arguments or files: exit code 2."""


def _serve_epilog() -> str:
    from sitl.scenario import shipped_scenarios

    names = textwrap.fill("shipped scenarios: " + ", ".join(shipped_scenarios()), 78, subsequent_indent="  ",
                          break_on_hyphens=False)
    return (names + "\n(the carrier-platform scenarios fly in-process only: companion sim carrier-platform)\n"
            "example:\n  sitl serve mission-hover --mavlink udpin:0.0.0.0:14550 --mocap 127.0.0.1:25000 --realtime")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sitl", description="A simulated PX4 flight controller and vehicle, for the "
                                     "companion or any MAVLink or DDS client (docs/sitl.md).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("serve", help="serve a simulated PX4 and vehicle: MAVLink or PX4's DDS topics, and motion capture",
                       formatter_class=argparse.RawDescriptionHelpFormatter, description=SERVE_DESCRIPTION,
                       epilog=_serve_epilog())
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                   help=f"a shipped scenario's name (below) or a scenario file (default {DEFAULT_SCENARIO})")
    p.add_argument("--mavlink", metavar="CONN",
                   help="udpin:HOST:PORT (listen), udpout:HOST:PORT (send to) or a serial device PATH[,BAUD]")
    p.add_argument("--dds", nargs="?", type=int, const=0, metavar="DOMAIN",
                   help="speak PX4's uXRCE-DDS interface (as PX4 with its client and agent) on DDS domain DOMAIN "
                        "(default 0); with --mavlink too, PX4 with both links (motors over DDS, MAVLink streams)")
    p.add_argument("--px4", default=None, metavar="RELEASE",
                   help="with --dds: the PX4 release whose topics and types to speak (1.16, 1.17, 1.18; "
                        "default: the vehicle file's)")
    p.add_argument("--mocap", required=True, metavar="CONN", help="where mocap datagrams go: [udpout:]HOST:PORT, or 'mavlink': on the "
                                                  "MAVLink link as ATT_POS_MOCAP and LANDING_TARGET (sitl.ports.mocap_relay)")
    p.add_argument("--vehicle", metavar="NAME|PATH", help="the vehicle to fly instead of the scenario's")
    add_override_arguments(p)
    p.add_argument("--airframe-mismatch-ok", action="store_true",
                   help="simulate an airframe the vehicle file does not describe (refused otherwise)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                      help="step with the companion's motor commands (default)")
    pace.add_argument("--realtime", dest="lockstep", action="store_false", help="run on the wall clock")
    p.add_argument("--log", type=Path, metavar="FILE", help="write a flight log (MCAP, simulation time) here")
    p.add_argument("--mocap-rate", type=float, metavar="HZ", help="mocap frame rate (overrides the scenario's)")
    p.add_argument("--mocap-latency", type=float, metavar="S", help="mocap latency (overrides the scenario's)")
    p.add_argument("--lockstep-timeout", type=float, metavar="S", default=None,
                   help="wall time to wait for a motor command in lockstep before stepping on (default 0.25)")
    p.add_argument("--busy-wait", action="store_true",
                   help="lockstep: poll for each motor command instead of sleeping (faster; burns a core while "
                        "it waits; only with two or more CPUs)")
    p.add_argument("--px4-params", type=Path, metavar="FILE",
                   help="PX4 parameters (QGroundControl .params, e.g. from `companion px4-params`) for the emulated "
                        "flight controller (default: set up for the vehicle file)")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.command != "serve":
        parser.print_help()
        return 0 if args.command is None else 2
    try:
        server = _server(args)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"sitl serve: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    print(server.ready_line, flush=True)
    server.serve()
    return 0


def _server(args: argparse.Namespace):
    from sitl.scenario import load_scenario
    from companion.config.vehicle import load_vehicle
    from sitl.server import DEFAULT_LOCKSTEP_TIMEOUT_S, ServerConfig, SitlServer

    scenario = with_cli_overrides(load_scenario(args.scenario), args.fail_rotor, args.fail_at, args.position_noise,
                                  args.seed, args.airframe)
    if args.airframe_mismatch_ok:
        scenario = scenario.with_overrides(airframe_mismatch_ok=True)
    mocap = scenario.mocap
    if args.mocap_rate is not None:
        if args.mocap_rate <= 0:
            raise ValueError("--mocap-rate must be positive")
        mocap = replace(mocap, rate_hz=args.mocap_rate)
    if args.mocap_latency is not None:
        if args.mocap_latency < 0:
            raise ValueError("--mocap-latency must not be negative")
        mocap = replace(mocap, latency_s=args.mocap_latency)
    scenario = scenario.with_overrides(mocap=mocap)
    vehicle = load_vehicle(args.vehicle or scenario.vehicle)
    if args.mavlink is None and args.dds is None:
        raise ValueError("give --mavlink CONN, --dds [DOMAIN], or both")
    if args.px4 is not None and args.dds is None:
        raise ValueError("--px4 is for --dds (the MAVLink link does not depend on the PX4 release)")
    timeout = DEFAULT_LOCKSTEP_TIMEOUT_S if args.lockstep_timeout is None else args.lockstep_timeout
    if timeout <= 0:
        raise ValueError("--lockstep-timeout must be positive")
    parameters = None
    if args.px4_params is not None:
        from sitl.flight_controller.parameters import Px4Parameters

        parameters = Px4Parameters.from_file(args.px4_params)
    return SitlServer(ServerConfig(
        scenario=scenario, vehicle=vehicle, mavlink=args.mavlink, mocap=args.mocap,
        seed=scenario.seed, lockstep=args.lockstep,
        log_path=args.log, lockstep_timeout_s=timeout, busy_wait=args.busy_wait, px4_params=parameters,
        dds_domain=args.dds, px4_release=args.px4 or vehicle.px4_release,
    ))


if __name__ == "__main__":
    sys.exit(main())
