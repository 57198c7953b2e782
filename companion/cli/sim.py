"""`companion sim`: fly a scenario in simulation and summarise it.

    companion sim [SCENARIO] [--in-process] [--realtime] [--serial] [--mocap-mavlink] [--vehicle NAME|PATH]
                  [--airframe NAME|PATH [--airframe-mismatch-ok]] [--seed N] [--fail-rotor N --fail-at T]
                  [--position-noise M] [--log flight.mcap] [--metrics out.json]

SCENARIO (`sitl/scenarios/`, `sitl.scenario`) names the mission the companion flies and
the simulated world around it; the companion gets only the mission file and its vehicle
file, the SITL the scenario (and the airframe it simulates, `--airframe`, by default the
vehicle file's). By default it starts the SITL (`sitl serve`) and the companion
(`companion run`) as two processes talking MAVLink over UDP (`--serial`: over a pseudo-terminal pair at 921600
baud) in lockstep (`--realtime`: on the wall clock; `--mocap-mavlink`: the mocap stream
on that link, as a relay's ATT_POS_MOCAP and LANDING_TARGET, `companion run --mocap
mavlink`, instead of UDP datagrams), flies SCENARIO (default
`mission-ch3`: take off, the chapter 3 trajectory with its disturbances, land), merges
both flight logs into `flight.mcap` (the SITL's ground truth included) next to
`flight.tlog` (the raw MAVLink the companion received), computes the metrics from that
log, and prints a one-screen summary. `--in-process` flies the same scenario with the
controller and the plant in one loop (no MAVLink).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path

from companion.config.validated_toml import ConfigError
from companion.review.strict_json import write_json
from sitl.cli import add_override_arguments, with_cli_overrides

DEFAULT_SCENARIO = "mission-ch3"
READY_TIMEOUT_S = 300.0  # a hung SITL (one that died ends the wait at once); a loaded machine starts one slowly


DESCRIPTION = """\
Fly a scenario in simulation and print a summary. A scenario names the mission
the companion flies and the simulated world around it (disturbances, noise,
motion-capture latency and loss, rotor failures).

By default the simulator (`sitl serve`: a simulated PX4 and vehicle) and the
companion (`companion run`) fly as two processes talking MAVLink over UDP, in
lockstep (deterministic); --in-process flies the same scenario in one loop,
several times faster. It writes flight.mcap (with the simulator's ground truth)
and, over MAVLink, flight.tlog. Exit code 0 when the flight completed, 3 when
the companion stopped commanding, 2 for bad arguments or files."""


def _names(names: list[str]) -> str:
    return textwrap.fill(", ".join(names), 78, initial_indent="  ", subsequent_indent="  ", break_on_hyphens=False)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from companion.config.carrier_platform import MULTIBODY_VEHICLE_DIR
    from companion.config.vehicle import shipped_vehicles
    from sitl.carrier_platform.scenario import MULTIBODY_SCENARIO_DIR
    from sitl.scenario import shipped_scenarios

    carrier = sorted(f.stem for f in MULTIBODY_SCENARIO_DIR.glob("*.toml"))
    carrier_vehicles = sorted(f.stem for f in MULTIBODY_VEHICLE_DIR.glob("*.toml"))
    p.description = DESCRIPTION
    p.epilog = "\n".join([
        "shipped scenarios:", _names(shipped_scenarios()),
        "  and the carrier-platform vehicle's (in-process only):", _names(carrier),
        "shipped vehicles (--vehicle):", _names(shipped_vehicles()),
        "  and the carrier-platform scenarios' own:", _names(carrier_vehicles),
        "examples:",
        "  companion sim                                  mission-ch3, two processes",
        "  companion sim rotor-failure --in-process       rotor 4 lost at 14 s",
        "  companion sim land-moving-deck --in-process    land on a moving deck",
        "  companion sim carrier-platform                 chapter 4's vehicle (in-process)"])
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                   help=f"a shipped scenario's name (below) or a scenario file (default {DEFAULT_SCENARIO})")
    p.add_argument("--in-process", action="store_true",
                   help="simulator and companion in one loop, no link between them: the same flight, faster")
    p.add_argument("--realtime", action="store_true", help="fly on the wall clock instead of in lockstep")
    p.add_argument("--serial", action="store_true",
                   help="MAVLink over a pseudo-terminal pair at 921600 baud instead of UDP")
    p.add_argument("--mocap-mavlink", action="store_true",
                   help="motion capture on the MAVLink link (ATT_POS_MOCAP, LANDING_TARGET) instead of UDP datagrams")
    p.add_argument("--link", choices=("mavlink", "dds", "dds+mavlink"), default="mavlink",
                   help="the flight-controller link: MAVLink (default), PX4's uXRCE-DDS topics, or both "
                        "(motors over DDS, attitude from MAVLink ATTITUDE: control above 100 Hz)")
    p.add_argument("--px4", default=None, metavar="RELEASE",
                   help="with --link dds: the PX4 release to emulate (1.16, 1.17, 1.18; default: the vehicle file's)")
    p.add_argument("--vehicle", metavar="NAME|PATH", help="the vehicle to fly instead of the scenario's")
    add_override_arguments(p)
    p.add_argument("--airframe-mismatch-ok", action="store_true",
                   help="fly an airframe the vehicle file does not describe (other ESCs, rotors elsewhere or spinning "
                        "the other way; refused otherwise): a deliberate mismatch study")
    p.add_argument("--log", type=Path, default=Path("flight.mcap"), metavar="FILE",
                   help="the flight log to write (default flight.mcap)")
    p.add_argument("--no-log", action="store_true", help="with --in-process: write no flight log")
    p.add_argument("--metrics", type=Path, metavar="FILE",
                   help="write the tracking, failure and link figures to this JSON file")
    p.add_argument("--no-busy-wait", action="store_true",
                   help="lockstep: both processes sleep between messages instead of polling (slower; frees the cores)")
    p.add_argument("--timeout", type=float, default=600.0, metavar="S",
                   help="give up after S seconds of wall time (default 600)")
    p.add_argument("--quiet", action="store_true", help="no progress and no summary on stdout")
    p.add_argument("--px4-params", type=Path, metavar="FILE",
                   help="fly the simulated PX4 with these parameters (.params, `companion px4-params`) "
                        "instead of the ones set up for the vehicle file")


def main(args: argparse.Namespace) -> int:
    from companion.config.vehicle import load_vehicle
    from sitl.carrier_platform.scenario import find_carrier_platform_scenario
    from sitl.scenario import airframe_for, load_scenario

    carrier_platform = find_carrier_platform_scenario(args.scenario)
    if carrier_platform is not None:  # the chapter 4 vehicle: a kind of its own, in-process only
        from companion.cli.sim_carrier_platform import main as carrier_platform_main

        return carrier_platform_main(args, carrier_platform)

    scenario = with_cli_overrides(load_scenario(args.scenario), args.fail_rotor, args.fail_at, args.position_noise,
                                  args.seed, args.airframe)
    if args.airframe_mismatch_ok:
        scenario = scenario.with_overrides(airframe_mismatch_ok=True)
    vehicle = load_vehicle(args.vehicle or scenario.vehicle)
    airframe_for(scenario, vehicle)  # a vehicle file flown on an airframe it does not describe: refused here, by name
    if args.mocap_mavlink and (args.link != "mavlink" or args.in_process):
        raise ConfigError("--mocap-mavlink is for the two processes over MAVLink (--link mavlink, not --in-process)")
    if args.link != "mavlink" and (args.serial or args.in_process):
        raise ConfigError(f"--link {args.link} is a two-process link of its own: not with --serial or --in-process")
    if args.px4 is not None and args.link == "mavlink":
        raise ConfigError("--px4 is for --link dds")
    if args.in_process:
        metrics, log_path = _in_process(scenario, vehicle, args)
    else:
        if args.no_log:
            raise ConfigError("--no-log is for --in-process: a two-process flight is always logged")
        metrics, log_path = _two_process(scenario, vehicle, args)
    if args.metrics:
        write_json(args.metrics, metrics)
    if not args.quiet:
        print(summary(metrics, args.metrics, log_path))
    if metrics.get("stop_reason"):  # the companion stopped commanding (watchdog), in either runner
        return 3
    return 0


def _in_process(scenario, vehicle, args):
    from sitl.inprocess import simulate

    log_path = None if args.no_log else args.log
    parameters = None
    if args.px4_params is not None:
        from sitl.flight_controller.parameters import Px4Parameters

        parameters = Px4Parameters.from_file(args.px4_params)
    metrics = simulate(scenario, vehicle=vehicle, log_path=log_path, parameters=parameters).metrics
    metrics["runner"] = "in-process"
    return metrics, log_path


# -- two processes ---------------------------------------------------------------------

def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _override_args(args: argparse.Namespace) -> list[str]:
    out: list[str] = []
    for flag, value in (("--seed", args.seed), ("--fail-rotor", args.fail_rotor), ("--fail-at", args.fail_at),
                        ("--position-noise", args.position_noise), ("--airframe", args.airframe)):
        if value is not None:
            out += [flag, str(value)]
    return out


def _two_process(scenario, vehicle, args):
    from companion.flightlog.merge import merge_logs
    from companion.review.metrics import review_metrics
    from companion.review.reader import read_flight

    scenario_arg = str(scenario.path) if scenario.path else args.scenario
    vehicle_arg = str(vehicle.path) if vehicle.path else vehicle.name
    log_path: Path = args.log
    dds = args.link != "mavlink"
    split = args.link == "dds+mavlink"  # motors over DDS, attitude over MAVLink UDP
    tlog_path = log_path.with_suffix(".tlog") if split or not dds else None
    parts = Path(tempfile.mkdtemp(prefix="companion-sim-", dir=log_path.parent if log_path.parent.exists() else None))
    sitl_log, companion_log, run_json = parts / "sitl.mcap", parts / "companion.mcap", parts / "run.json"
    mocap_port = _free_udp_port()
    overrides = _override_args(args) + (["--airframe-mismatch-ok"] if args.airframe_mismatch_ok else [])
    if args.px4_params is not None:
        overrides += ["--px4-params", str(args.px4_params)]
    with contextlib.ExitStack() as stack:
        release = ["--px4", args.px4] if args.px4 else []
        attitude = []
        if dds:
            domain = _private_dds_domain()
            sitl_fc, companion_fc = ["--dds", str(domain), *release], f"dds:{domain}"
            if split:
                port = _free_udp_port()
                sitl_fc += ["--mavlink", f"udpin:127.0.0.1:{port}"]
                attitude = ["--attitude", f"udpout:127.0.0.1:{port}"]
        elif args.serial:
            from sitl.ports.pty_pair import PtyPair

            fc_end, companion_end = stack.enter_context(PtyPair()).paths
            sitl_fc, companion_fc = ["--mavlink", f"{fc_end},921600"], f"{companion_end},921600"
        else:  # the port is chosen here so both processes can start at once
            port = _free_udp_port()
            sitl_fc, companion_fc = ["--mavlink", f"udpin:127.0.0.1:{port}"], f"udpout:127.0.0.1:{port}"
        mocap = "mavlink" if args.mocap_mavlink else f"127.0.0.1:{mocap_port}"
        sitl_cmd = [sys.executable, "-m", "sitl.cli", "serve", scenario_arg, "--vehicle", vehicle_arg,
                    *sitl_fc, "--mocap", mocap, "--log", str(sitl_log), *overrides]
        busy_wait = [] if args.realtime or args.no_busy_wait else ["--busy-wait"]
        sitl_cmd += ["--realtime"] if args.realtime else busy_wait
        sitl = stack.enter_context(_process(sitl_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE))
        started = time.perf_counter()
        mission = scenario.mission
        mission_arg = str(mission.path) if mission.path else mission.name
        companion_cmd = [sys.executable, "-m", "companion", "run", "--fc", companion_fc, "--mocap", mocap,
                         "--mission", mission_arg, "--vehicle", vehicle_arg, "--log", str(companion_log), *attitude,
                         *(["--tlog", str(tlog_path)] if tlog_path else []), *(release if dds else []),
                         "--metrics", str(run_json),
                         "--timeout", str(args.timeout), "--progress", *busy_wait]
        # both start at once (each loads its kernels in about a second); the companion waits
        # for the flight controller's first message, which comes once the SITL serves
        companion = stack.enter_context(_process(companion_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE))
        _ready_line(sitl)
        errors = _drain(companion.stderr)
        _show_progress(companion, quiet=args.quiet, label="lockstep" if not args.realtime else "real time")
        code = companion.wait()
        wall = time.perf_counter() - started
        sitl.terminate()
        sitl_errors = sitl.communicate(timeout=30)[1] or b""
        if code not in (0, 3) or not companion_log.exists():
            tail = "".join(errors[-15:]) + sitl_errors.decode(errors="replace")[-2000:]
            raise ConfigError(f"the companion failed (exit {code}):\n{tail}")
    merge_logs(companion_log, sitl_log, log_path)
    run = json.loads(run_json.read_text())
    metrics = review_metrics(read_flight(log_path))
    metrics.update({
        "scenario": scenario.name, "vehicle": vehicle.name, "seed": scenario.seed, "runner": "two-process",
        "transport": args.link if dds else "serial" if args.serial else "udp", "pacing": "real time" if args.realtime else "lockstep",
        "wall_s": wall, "flight_wall_s": run.get("flight_wall_s"), "realtime_factor": run.get("realtime_factor"),
        "link_rx_msgs": run["link_rx_msgs"], "link_rx_errors": run["link_rx_errors"],
        "commands_sent": run["commands_sent"], "watchdog_events": run["watchdog_events"],
        "mocap_rx": run["mocap_rx"], "mocap_lost": run["mocap_lost"],
        "tlog": str(tlog_path) if tlog_path else None,
        "mocap_transport": "mavlink" if args.mocap_mavlink else "udp",
    })
    if run.get("phase") != "done":
        metrics["stop_reason"] = run.get("reason") or run.get("phase")
    for f in (sitl_log, companion_log, run_json):
        f.unlink(missing_ok=True)
    parts.rmdir()
    return metrics, log_path


@contextlib.contextmanager
def _process(cmd: list[str], **kw):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, env=env, **kw)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


def _private_dds_domain() -> int:
    """A DDS domain for one simulated flight: the SITL and the companion find each other by
    domain, so two flights on one machine (parallel tests, campaigns) must not share one."""
    return 1 + os.getpid() % 200


def _ready_line(sitl: subprocess.Popen) -> str:
    line: list[bytes] = []
    reader = threading.Thread(target=lambda: line.append(sitl.stdout.readline()), daemon=True)
    reader.start()
    reader.join(READY_TIMEOUT_S)
    text = line[0].decode().strip() if line else ""
    if not text.startswith("sitl ready"):
        err = sitl.stderr.read().decode(errors="replace") if sitl.poll() is not None else "no ready line"
        raise ConfigError(f"the SITL did not start: {err.strip()[-2000:]}")
    return text


def _drain(stream) -> list[str]:
    """Collect a child's stderr in the background (it must never block on a full pipe)."""
    lines: list[str] = []

    def run():
        for raw in iter(stream.readline, b""):
            lines.append(raw.decode(errors="replace"))

    threading.Thread(target=run, daemon=True).start()
    return lines


def _show_progress(companion: subprocess.Popen, quiet: bool, label: str) -> None:
    tty = sys.stderr.isatty()
    last_print = 0.0
    started = time.monotonic()
    for raw in iter(companion.stdout.readline, b""):
        text = raw.decode(errors="replace").strip()
        if quiet or not text.startswith("progress"):
            continue
        fields = dict(kv.split("=", 1) for kv in text.split()[1:] if "=" in kv)
        t = float(fields.get("t", 0.0))
        elapsed = time.monotonic() - started
        line = f"  {label}: t = {t:6.1f} s  phase {fields.get('phase', '?'):16s} ({elapsed:5.1f} s wall)"
        if tty:
            sys.stderr.write("\r" + line)
            sys.stderr.flush()
        elif elapsed - last_print >= 5.0:
            last_print = elapsed
            print(line, file=sys.stderr)
    if tty and not quiet:
        sys.stderr.write("\n")


# -- the summary --------------------------------------------------------------------------

def summary(m: dict, metrics_path: Path | None = None, log_path: Path | None = None) -> str:
    how = m.get("runner", "")
    if how == "two-process":
        how = f"two processes over {m['transport'].upper()}, {m['pacing']}"
        if m.get("mocap_transport") == "mavlink":
            how += ", mocap on the MAVLink link"
    lines = [f"scenario {m['scenario']}  vehicle {m['vehicle']}  seed {m['seed']}  ({how})"]
    crash = f"   CRASHED at {m['crash_time_s']:.2f} s" if m.get("crashed") else ""
    lines.append(f"  flown          {m['duration_s']:.1f} s, {m['ticks']} ticks" + crash)
    if m.get("landed") is not None:
        lines.append(f"  mission        {'landed and disarmed' if m['landed'] else 'NOT landed'}"
                     + (f", touchdown {m['touchdown_speed_m_s']:.2f} m/s" if m.get("touchdown_speed_m_s") is not None else ""))
    if m.get("landed_on_deck") is not None:
        lines.append(f"  deck           {'landed on the deck' if m['landed_on_deck'] else 'NOT on the deck'}"
                     + (f": {100 * m['touchdown_offset_m']:.1f} cm from its centre, {m['touchdown_speed_m_s']:.2f} m/s "
                        f"down, tilted {m['touchdown_tilt_deg']:.1f} deg" if m.get("touchdown_offset_m") is not None else ""))
    scored = "track phase" if m.get("landed") is not None else "after 1 s"
    if math.isfinite(m.get("position_rms_m", math.nan)):
        lines.append(f"  position error {100 * m['position_rms_m']:.1f} cm RMS, {100 * m['position_max_m']:.1f} cm max "
                     f"(3-D, {scored})")
    else:  # a mission without a track phase (a deck landing) has no tracking error to score
        lines.append("  position error not scored (no track phase)")
    if math.isfinite(m.get("attitude_rms_rad", math.nan)):
        lines.append(f"  attitude error {m['attitude_rms_rad'] * 57.29578:.2f} deg RMS")
    if m.get("failure_time_s") is not None:
        delay = m.get("detection_delay_s")
        lines.append(f"  rotor failure  at {m['failure_time_s']:.2f} s: " + (
            f"detected after {1e3 * delay:.0f} ms, rotor {m['isolated_rotor']} isolated after "
            f"{1e3 * m['isolation_delay_s']:.0f} ms" if delay is not None else "NOT detected"))
        if m.get("recovered") is not None:
            lines.append(f"  recovery       {'recovered' if m['recovered'] else 'NOT recovered'}, peak deviation "
                         f"{m['max_deviation_after_failure_m']:.2f} m")
    if m.get("false_alarms"):
        lines.append(f"  FALSE ALARM    failure declared at {m['failure_detected_at_s']:.2f} s")
    if m.get("stop_reason"):
        lines.append(f"  STOPPED        {m['stop_reason']}")
    if m.get("commands_sent") is not None:
        lines.append(f"  link           {m['link_rx_msgs']} messages in, {m['link_rx_errors']} errors, "
                     f"{m['commands_sent']} commands out, {m['watchdog_events']} watchdog events")
    rtf = m.get("realtime_factor")
    if rtf:
        lines.append(f"  speed          {rtf:.0f}x real time" + (f" ({m['wall_s']:.1f} s wall in all)" if m.get("wall_s") else ""))
    if log_path:
        lines.append(f"  flight log     {log_path}   (companion review {log_path})")
    if m.get("tlog"):
        lines.append(f"  raw MAVLink    {m['tlog']}   (mavlogdump.py {m['tlog']})")
    if metrics_path:
        lines.append(f"  metrics        {metrics_path}")
    return "\n".join(lines)
