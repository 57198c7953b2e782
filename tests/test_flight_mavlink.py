"""Closed loop over real MAVLink (issue 3): `companion sim` with the SITL and the companion
as two processes, faults injected from outside, logs read back with the real readers."""

import json
import re
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import orjson
import pytest
from mcap.reader import make_reader

from companion.links import mocap_datagram
from companion.cli import main as companion_main
from sitl.scenario import load_scenario
from firmware_bridge.protocol import make_mavlink
from sitl.inprocess import simulate
from test_sitl_harness import free_port, messages

# Wall-clock flights (real time, or lockstep with a 250 ms answer timeout): one xdist worker
# runs them one after another, so no two of them compete for the cores (pyproject: -n 2).
pytestmark = pytest.mark.xdist_group("wall_clock")

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable


def events(path: Path) -> list[tuple[float, str, dict]]:
    """(time s, kind, detail) of every /event record of a log."""
    return [(t * 1e-9, e["kind"], e["detail"]) for _, t, e in messages(path, "/event")]


def scenario_with_dropouts(tmp_path: Path, *dropouts: tuple[float, float]) -> Path:
    """mission-hover with mocap dropouts (start s, duration s)."""
    text = (ROOT / "sitl/scenarios/mission-hover.toml").read_text().replace('name = "mission-hover"', 'name = "dropouts"')
    path = tmp_path / "dropouts.toml"
    path.write_text(text + "\n[mocap]\nrate_hz = 100\n" + "".join(
        f"[[mocap.dropout]]\nstart_s = {start}\nduration_s = {seconds}\n" for start, seconds in dropouts))
    return path


def test_default_mission_over_udp_lockstep_matches_in_process(tmp_path, capsys):
    log, out = tmp_path / "flight.mcap", tmp_path / "m.json"
    assert companion_main(["sim", "--log", str(log), "--metrics", str(out), "--timeout", "120"]) == 0
    m = json.loads(out.read_text())
    scenario = load_scenario("mission-ch3")
    ref = simulate(scenario).metrics
    assert m["landed"] and not m["crashed"] and ref["landed"]
    # the same flight in-process, with the scenario's mocap latency and losses in both (issue 11)
    assert scenario.mocap.latency_s > 0 and scenario.mocap.loss_probability > 0 and m["mocap_lost"] > 0
    assert abs(m["position_rms_m"] / ref["position_rms_m"] - 1) < 0.02
    for key in ("link_rx_msgs", "link_rx_errors", "commands_sent", "watchdog_events"):
        assert key in m
    assert m["commands_sent"] > 3700 and m["watchdog_events"] == 0 and m["link_rx_errors"] == 0
    # every channel of the merged log has a jsonschema and parses; truth came from the SITL
    with open(log, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert all(s.encoding == "jsonschema" and s.data for s in summary.schemas.values())
        topics = {c.topic for c in summary.channels.values()}
        for _, channel, message in reader.iter_messages():
            orjson.loads(message.data)
    assert {"/truth", "/command", "/estimate/rotation", "/timing", "/link", "/sitl/event"} <= topics
    # pymavlink's own tool reads the raw log of received traffic
    dump = subprocess.run([PY, str(Path(PY).parent / "mavlogdump.py"), "--types", "ATTITUDE", str(log.with_suffix(".tlog"))],
                          capture_output=True, text=True, timeout=120)
    assert dump.returncode == 0 and dump.stdout.count("ATTITUDE") > 3000
    assert "landed and disarmed" in capsys.readouterr().out


def test_short_mocap_dropout_is_flown_through_and_a_long_one_hands_over(tmp_path):
    # one flight: 0.3 s without mocap at t = 3 s (flown through on the observer), then 1 s
    # from t = 6 s (the 300 ms staleness limit stops the companion, the FC lands)
    out, log = tmp_path / "m.json", tmp_path / "l.mcap"
    assert companion_main(["sim", str(scenario_with_dropouts(tmp_path, (3.0, 0.3), (6.0, 1.0))), "--log", str(log),
                           "--metrics", str(out), "--quiet", "--timeout", "120"]) == 3
    m = json.loads(out.read_text())
    assert m["watchdog_events"] == 1 and "mocap stale" in m["stop_reason"] and not m["crashed"]
    log_events = [(topic, t * 1e-9, e["kind"], e["detail"]) for topic, t, e in messages(log, "/event", "/sitl/event")]
    stop = next(t for topic, t, kind, _ in log_events if kind == "watchdog")
    commands = np.array([t * 1e-9 for _, t, _ in messages(log, "/command")])
    during_short = commands[(commands > 3.0) & (commands < 3.4)]
    assert len(during_short) >= 38  # commanded on through the short dropout, every tick
    handback = next((t, d) for topic, t, kind, d in log_events if kind == "handback")
    assert 6.27 <= stop <= 6.33  # the newest sample got older than 300 ms (ages are good to one period)
    assert handback[0] - stop <= 0.15 and handback[1]["last_command_age_ms"] <= 150
    kinds = [kind for _, _, kind, _ in log_events]
    assert "failsafe" in kinds and "touchdown" in kinds  # the SITL's own failsafe landed it


class Lines:
    """The stdout lines of a process, read by a thread, so a wait for a line has a timeout
    even when the process hangs without writing (a bare readline would block forever)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.queue: queue.Queue = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        for raw in iter(self.proc.stdout.readline, b""):
            self.queue.put(raw.decode(errors="replace"))
        self.queue.put(None)  # end of output

    def wait_for(self, text: str | tuple[str, ...], timeout: float = 120.0) -> str:
        texts = (text,) if isinstance(text, str) else text
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.queue.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                raise AssertionError(f"{text!r} never came: the process ended (exit {self.proc.poll()})")
            if any(t in line for t in texts):
                return line
        raise AssertionError(f"{text!r} did not come within {timeout:g} s")


def _serve(tmp_path, scenario, mavlink, mocap_port, *extra):
    sitl = subprocess.Popen([PY, "-m", "sitl.cli", "serve", scenario, "--mavlink", mavlink, "--mocap",
                             f"127.0.0.1:{mocap_port}", "--log", str(tmp_path / "sitl.mcap"), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        ready = Lines(sitl).wait_for("sitl ready", timeout=300)
    except AssertionError:
        sitl.kill()
        raise
    return sitl, ready


@pytest.mark.exclusive
def test_killed_companion_hands_back_within_150ms_and_its_log_recovers(tmp_path):
    mocap = free_port()
    sitl, ready = _serve(tmp_path, "mission-hover", "udpin:127.0.0.1:0", mocap, "--realtime")
    port = ready.split("mavlink=")[1].split()[0].rsplit(":", 1)[1]
    clog = tmp_path / "companion.mcap"
    companion = subprocess.Popen([PY, "-m", "companion", "run", "--fc", f"udpout:127.0.0.1:{port}", "--mocap",
                                  f"127.0.0.1:{mocap}", "--mission", "mission-hover", "--log", str(clog), "--progress",
                                  "--timeout", "120"],
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        Lines(companion).wait_for("phase=track")
        time.sleep(1.5)
        companion.send_signal(signal.SIGKILL)
        companion.wait(timeout=10)
        time.sleep(1.0)
    finally:
        if companion.poll() is None:
            companion.kill()
        sitl.send_signal(signal.SIGTERM)
        sitl.wait(timeout=30)
    handback = next((t, d) for t, kind, d in events(tmp_path / "sitl.mcap") if kind == "handback")
    assert handback[1]["last_command_age_ms"] <= 150
    bridge = messages(tmp_path / "sitl.mcap", "/bridge_status")
    last_cmd_t = max(t for _, t, b in bridge if b["state"] == "COMPANION_CONTROL") * 1e-9
    assert handback[0] - last_cmd_t <= 0.15 + 0.05  # status is sampled at 20 Hz
    # the killed companion's log did not get its footer; the shipped command recovers it
    fixed = tmp_path / "fixed.mcap"
    assert companion_main(["log", "recover", str(clog), "-o", str(fixed)]) == 0
    last_tick = max(t for _, t, _ in messages(fixed, "/command")) * 1e-9
    last_sent = handback[0] - handback[1]["last_command_age_ms"] * 1e-3  # the last command the bridge accepted
    assert last_sent - last_tick <= 1.0


def _flood(targets, megabytes, over_s, until):
    """Random bytes, corrupt, truncated and unknown-id frames and valid frames with NaN
    fields, round-robin to the targets, `megabytes` spread evenly over `over_s` seconds
    (a babbling device on the network, not a denial of service), or fewer if `until()`
    comes true first; the bytes the kernel took (sendto's count), not the bytes tried."""
    rng = np.random.default_rng(5)
    mav = make_mavlink(srcSystem=1, srcComponent=1)
    good = [mav.attitude_encode(1, np.nan, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav),
            mav.vision_position_estimate_encode(1, np.nan, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav),
            mav.motor_command_encode(1, 1, 99, 0, [np.nan] * 12, [1500] * 12, 6, 0).pack(mav),
            mocap_datagram.encode(7, 0, [np.nan, 0.0, 0.0])]
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tried = accepted = 0
    i = 0
    start = time.monotonic()
    rate = megabytes * 1e6 / over_s
    while accepted < megabytes * 1e6 and not until():
        kind = i % 5
        if kind == 0:
            blob = rng.bytes(1400)
        elif kind == 1:
            frame = bytearray(good[i % 3])
            frame[-1] ^= 0xFF  # bad CRC
            blob = bytes(frame) * 10
        elif kind == 2:
            blob = good[i % 3][: len(good[i % 3]) // 2]  # truncated
        elif kind == 3:
            frame = bytearray(mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav))
            frame[7] = 0xEE  # an id nobody knows
            blob = bytes(frame)
        else:
            blob = good[i % 4]  # NaN inside a valid frame
        try:
            accepted += tx.sendto(blob, targets[i % len(targets)])  # what the kernel took
        except OSError:
            pass  # not sent (a full buffer): not counted
        tried += len(blob)
        i += 1
        ahead = tried / rate - (time.monotonic() - start)
        if ahead > 0.002:
            time.sleep(ahead)
    tx.close()
    return accepted


def test_garbage_into_both_ends_is_rejected_and_counted_and_the_flight_lands(tmp_path):
    # In lockstep with a SITL that waits for every motor command (no stepping on after
    # 250 ms), so the flight is the same however loaded the machine is: the test is what
    # the flood does to the flight (nothing), not how fast a loaded machine reads it.
    mocap, sitl_port = free_port(), free_port()
    scenario, mission = short_ch3(tmp_path, 20.0, on_time=False)
    sitl, _ = _serve(tmp_path, scenario, f"udpin:127.0.0.1:{sitl_port}", mocap, "--lockstep-timeout", "30")
    metrics = tmp_path / "run.json"
    companion = subprocess.Popen([PY, "-m", "companion", "run", "--fc", f"udpout:127.0.0.1:{sitl_port}", "--mocap",
                                  f"127.0.0.1:{mocap}", "--mission", mission, "--log", str(tmp_path / "c.mcap"),
                                  "--metrics", str(metrics), "--progress", "--timeout", "600"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        # flying (a quiet machine can be past the take-off by the first progress line, 0.5 s in)
        Lines(companion).wait_for(("phase=takeoff", "phase=track"), timeout=300)
        companion_port = _udp_port_of(companion.pid, exclude=mocap)
        # up to 10 MB at 2 MB a second, round-robin to the three ends, for as long as the flight
        # lasts: a quiet machine flies this lockstep flight in about 1.3 s of wall time
        accepted = _flood([("127.0.0.1", sitl_port), ("127.0.0.1", mocap), ("127.0.0.1", companion_port)], 10, 5.0,
                          until=lambda: companion.poll() is not None)
        assert accepted >= 1e6  # the flood went on for seconds of the flight
        assert companion.wait(timeout=600) == 0  # landed and disarmed despite the flood
    finally:
        if companion.poll() is None:
            companion.kill()
        sitl.send_signal(signal.SIGTERM)
        sitl.wait(timeout=30)
    run = json.loads(metrics.read_text())
    assert run["phase"] == "done" and run["link_rx_errors"] > 1000 and run["mocap_rejected"] > 1000
    assert run["handler_errors"] == 0 and run["watchdog_events"] == 0
    link = messages(tmp_path / "sitl.mcap", "/link")[-1][2]
    assert link["rx_errors"] > 1000 and link.get("rx_handler_errors", 0) == 0


@pytest.mark.exclusive
def test_a_companion_stalled_in_flight_pairs_its_backlog_right_and_raises_no_false_alarm(tmp_path):
    # The companion stopped (SIGSTOP) for 40 ms, six times, while it tracks the chapter 3
    # trajectory in real time: on resuming it reads four attitude samples and four mocap
    # frames at once. Paired by read time, a tick got a frame from 30 ms later, the
    # observer's kick tripped the rotor-failure detector (a healthy rotor isolated, the
    # mission lost) and the mocap clock offset went 30 ms negative; paired by the kernel's
    # arrival stamps, each tick gets the frame that arrived before its sample.
    code, log = _fly_with_stalls(tmp_path, *short_ch3(tmp_path, 8.0), count=6, stall_s=0.04, every_s=1.0)
    assert code == 0  # landed and disarmed
    kinds = [kind for _, kind, _ in events(log)]
    assert "failure_detected" not in kinds and "rotor_isolated" not in kinds
    ages = np.array([d["mocap_age_s"] for _, _, d in messages(log, "/measurement")])
    assert ages.max() <= 0.011  # the frame of the tick's own instant, at worst one period old
    timing = [d for _, _, d in messages(log, "/timing")]
    assert max(d["latency_s"] for d in timing) >= 0.03  # the stalls did happen


@pytest.mark.exclusive
def test_a_companion_stalled_past_the_handback_stops_commanding_and_says_why(tmp_path):
    # Stopped for 200 ms, the companion misses the bridge's 100 ms staleness limit: the
    # flight controller's failsafe takes the vehicle (loiter, then land) and its bridge
    # reports ARMED_FC_CONTROL at once. The companion must notice on resuming, stop
    # commanding and say why, not fly on and call the mission complete.
    code, log = _fly_with_stalls(tmp_path, "mission-hover", "mission-hover", count=1, stall_s=0.2, first_after_s=1.0)
    assert code == 3  # the flight controller flew the rest and disarmed
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["phase"] == "failsafe" and "left companion control" in run["reason"]  # bridge or heartbeat
    companion_events = events(log)
    stop = next(t for t, kind, _ in companion_events if kind == "watchdog")
    handback = next(t for t, kind, _ in events(tmp_path / "sitl.mcap") if kind == "handback")
    # the handback comes 100 ms into the 200 ms stall; the companion notices on resuming
    # (its stamp is the FC clock extrapolated to then), with slack for a slow wake-up
    assert 0.0 <= stop - handback <= 0.25
    assert "mission_complete" not in [kind for _, kind, _ in companion_events]


def short_ch3(tmp_path: Path, duration_s: float, on_time: bool = True) -> tuple[str, str]:
    """(scenario, mission) paths: mission-ch3's scenario flying its trajectory for `duration_s`;
    `on_time`: with motion capture on time and complete (each tick has the frame of its own
    instant), else with the scenario's latency and losses."""
    mission = tmp_path / "ch3-short.toml"
    mission.write_text(f'extends = "mission-ch3"\nname = "ch3-short"\nduration_s = {duration_s}\n')
    text = (ROOT / "sitl/scenarios/mission-ch3.toml").read_text().replace('mission = "mission-ch3"', f'mission = "{mission}"')
    if on_time:
        text = re.sub(r"latency_s = [0-9.]+", "latency_s = 0.0", re.sub(r"loss_probability = [0-9.]+", "loss_probability = 0.0", text))
    scenario = tmp_path / "ch3-short-scenario.toml"
    scenario.write_text(text)
    return str(scenario), str(mission)


def _fly_with_stalls(tmp_path: Path, scenario: str, mission: str, count: int, stall_s: float,
                     first_after_s: float = 1.5, every_s: float = 1.5) -> tuple[int, Path]:
    """Fly `mission` (simulated by `scenario`) in real time with the companion stopped
    (SIGSTOP) for `stall_s`, `count` times, the first `first_after_s` into the track phase;
    (exit code, its log)."""
    mocap = free_port()
    sitl, ready = _serve(tmp_path, scenario, "udpin:127.0.0.1:0", mocap, "--realtime")
    port = ready.split("mavlink=")[1].split()[0].rsplit(":", 1)[1]
    log = tmp_path / "c.mcap"
    companion = subprocess.Popen([PY, "-m", "companion", "run", "--fc", f"udpout:127.0.0.1:{port}", "--mocap",
                                  f"127.0.0.1:{mocap}", "--mission", mission, "--log", str(log),
                                  "--metrics", str(tmp_path / "run.json"), "--progress", "--timeout", "120"],
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        Lines(companion).wait_for("phase=track")
        for i in range(count):
            time.sleep(first_after_s if i == 0 else every_s)
            companion.send_signal(signal.SIGSTOP)
            time.sleep(stall_s)
            companion.send_signal(signal.SIGCONT)
        return companion.wait(timeout=120), log  # the Lines thread drains its output
    finally:
        if companion.poll() is None:
            companion.kill()
        sitl.send_signal(signal.SIGTERM)
        sitl.wait(timeout=30)


def _udp_port_of(pid: int, exclude: int) -> int:
    """The local port of the IPv4 UDP socket process `pid` owns besides the one on `exclude`."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        target = os.readlink(f"/proc/{pid}/fd/{fd}")
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = []
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[9] in inodes:
            ports.append(int(fields[1].split(":")[1], 16))
    (port,) = [p for p in ports if p != exclude]
    return port


def test_serial_pty_answers_every_attitude_sample_at_100hz(tmp_path):
    # The behaviour: over the pseudo-terminal pair (921600 baud) every attitude sample of the
    # flight gets its command, at the stream's 100 Hz, and nothing is lost or garbled on the
    # line. In lockstep, so it holds on a loaded machine; how fast it answers in real time
    # (the sample-to-command latency, p99 about 1 ms on a quiet machine, a bound of this
    # test until issue 23) is a figure: `benchmarks/bench_mavlink.py --only "PTY 921600, real"`.
    log, out = tmp_path / "flight.mcap", tmp_path / "m.json"
    assert companion_main(["sim", "mission-hover", "--serial", "--log", str(log), "--metrics", str(out),
                           "--quiet", "--timeout", "300"]) == 0
    m = json.loads(out.read_text())
    assert m["landed"] and m["transport"] == "serial" and m["pacing"] == "lockstep"
    assert m["link_rx_errors"] == 0 and m["watchdog_events"] == 0
    timing = [d for _, _, d in messages(log, "/timing")]
    period = np.array([d["period_s"] for d in timing[10:]])  # on the samples' own clock
    assert abs(np.median(period) - 0.01) < 1e-4 and not any(d["overrun"] for d in timing[10:])
    assert m["commands_sent"] == len(timing) == m["ticks"]  # one command per tick, none skipped


def test_rotor_failure_flown_over_mavlink_is_detected_isolated_and_recovered_as_in_process(tmp_path):
    """Rotor 4 lost at 14 s (`companion sim rotor-failure`, two processes, lockstep): the
    companion detects it from the MAVLink samples, isolates rotor 4, flies on yaw-free and
    lands on its own; detection, isolation and tracking as in the in-process run."""
    out = tmp_path / "m.json"
    assert companion_main(["sim", "rotor-failure", "--log", str(tmp_path / "f.mcap"), "--metrics", str(out),
                           "--quiet", "--timeout", "120"]) == 0
    m = json.loads(out.read_text())
    ref = simulate(load_scenario("rotor-failure")).metrics
    assert m["runner"] == "two-process" and m["landed"] and not m["crashed"] and m["watchdog_events"] == 0
    assert m["failure_time_s"] == pytest.approx(14.0, abs=0.011)
    assert m["isolated_rotor"] == ref["isolated_rotor"] == 4 and m["false_alarms"] == 0
    assert 0 < m["detection_delay_s"] <= 0.1 and m["isolation_delay_s"] <= 0.15
    assert abs(m["detection_delay_s"] - ref["detection_delay_s"]) <= 0.021  # two ticks
    assert m["recovered"] and ref["recovered"]
    assert abs(m["position_rms_m"] / ref["position_rms_m"] - 1) < 0.05
