"""`sitl serve` end to end: real sockets (or a PTY pair), real MAVLink 2 framing, the
server in a thread (or, for the command line, a subprocess)."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import orjson
import pytest
import serial

from companion.config.vehicle import load_vehicle
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import BridgeState
from sitl.flight_controller import px4
from sitl.scenario import airframe_for, start_state
from sitl.ports.pty_pair import PtyPair
from sitl.sensing.sensors import Sensors
from sitl.plant.vehicle import SimulatedVehicle
from test_sitl_harness import Client, Mocap, hover_with, scenario_from, serving

# Wall-clock flights (real time, or lockstep with a 250 ms answer timeout): one xdist worker
# runs them one after another, so no two of them compete for the cores (pyproject: -n 2).
pytestmark = pytest.mark.xdist_group("wall_clock")

ROOT = Path(__file__).resolve().parent.parent
SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def hover_pwm(vehicle) -> np.ndarray:
    """Whole-us pulses for the vehicle file's hover speed on every rotor."""
    return np.rint(vehicle.esc.pwm(np.full(vehicle.n_rotors, vehicle.hover_speed_rad_s)))


def read_log(path: Path) -> dict[str, list[dict]]:
    from mcap.reader import make_reader

    out: dict[str, list[dict]] = defaultdict(list)
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            out[channel.topic].append(orjson.loads(message.data))
    return out


def enter_companion_control(c: Client) -> None:
    """Arm and select OFFBOARD, forgetting what arrived before the mode's acknowledgement
    (frozen-clock repeats of the t = 0 samples)."""
    assert c.arm() == mavlink.MAV_RESULT_ACCEPTED
    assert c.set_mode(px4.MAIN_OFFBOARD, drop_earlier=True) == mavlink.MAV_RESULT_ACCEPTED


# -- identity and the handshake ---------------------------------------------------------------

@pytest.mark.parametrize(("vehicle", "mav_type"), [("hex550", mavlink.MAV_TYPE_HEXAROTOR),
                                                   ("quad-x", mavlink.MAV_TYPE_QUADROTOR)])
def test_heartbeat_says_px4_and_the_airframe(vehicle: str, mav_type: int):
    with serving("hover", vehicle=vehicle) as (_, c, _mocap):
        hb = c.wait_type("HEARTBEAT", 2.0)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.type == mav_type
        # an airborne start: armed, in the air, the FC holding position in AUTO.LOITER
        assert hb.custom_mode == px4.AUTO_LOITER.custom_mode and hb.base_mode & SAFETY_ARMED
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.system_status == mavlink.MAV_STATE_ACTIVE
        assert c.wait_type("EXTENDED_SYS_STATE", 2.0).landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
        assert c.wait_type("SYS_STATUS", 2.0).voltage_battery > 0
        # lockstep before the flight: the clock is frozen, samples repeat at t = 0
        attitudes = [c.wait_type("ATTITUDE") for _ in range(5)]
        assert {a.time_boot_ms for a in attitudes} == {0}


def test_arming_on_the_ground_autopilot_version_and_acks():
    with serving("mission-ch3", lockstep=False) as (_, c, _mocap):
        hb = c.wait_type("HEARTBEAT", 2.0)
        assert not hb.base_mode & SAFETY_ARMED and hb.system_status == mavlink.MAV_STATE_STANDBY
        assert c.wait_type("EXTENDED_SYS_STATE", 2.0).landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        # Announced at once, not at the next 1 Hz beat: arm just after a scheduled beat, so
        # the next one is a second (100 attitude samples) away on the SITL's clock; the armed
        # HEARTBEAT must come within a few samples of the ack. Counted in samples, not wall
        # time, so it holds however late a loaded machine delivers them.
        c.pending.clear()
        c.wait_type("HEARTBEAT", 2.0)
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, drop_earlier=True) == mavlink.MAV_RESULT_ACCEPTED
        after, deadline = list(c.pending), time.monotonic() + 30.0
        while not any(m.get_type() == "HEARTBEAT" for m in after) and time.monotonic() < deadline:
            after += c.read(0.05)
        at = next(i for i, m in enumerate(after) if m.get_type() == "HEARTBEAT")
        hb, c.pending[:] = after[at], after[at + 1:]
        assert sum(m.get_type() == "ATTITUDE" for m in after[:at]) <= 10  # the next beat: about 100
        assert hb.base_mode & SAFETY_ARMED and hb.system_status == mavlink.MAV_STATE_ACTIVE
        assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        version = c.wait_type("AUTOPILOT_VERSION")
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF) == mavlink.MAV_RESULT_UNSUPPORTED
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavlink.MAV_RESULT_ACCEPTED
        assert not c.wait_type("HEARTBEAT", 0.5).base_mode & SAFETY_ARMED


# -- lockstep ----------------------------------------------------------------------------------

def test_lockstep_advances_one_period_per_answer_with_the_inprocess_noise(tmp_path: Path):
    """Mocap at the control rate, no latency or loss: for each t_k the mocap datagram of t_k
    is in before ATTITUDE t_k, nothing more comes until the answer, then exactly t_k + T;
    and the noisy samples are those a fresh `Sensors` with the seed gives on the same plant
    (the in-process simulation's sequence), through a rotor failure injected on the way."""
    scenario = scenario_from(hover_with() + "\n[[failure]]\nrotor = 2\ntime_s = 0.305\n", tmp_path)
    vehicle = load_vehicle(scenario.vehicle)
    seed = 7
    pwm = hover_pwm(vehicle)
    replica = SimulatedVehicle(airframe_for(scenario, vehicle), scenario)
    p0, v0, yaw0, _ = start_state(scenario)
    replica.reset_hover(p0, v0, yaw0)
    sensors = Sensors(scenario.position_noise_m, scenario.attitude_noise_rad, np.random.default_rng(seed))
    T_us = 10_000
    log_path = tmp_path / "sitl.mcap"
    with serving(scenario, seed=seed, log_path=log_path) as (st, c, mocap):
        c.wait_type("HEARTBEAT", 2.0)
        enter_companion_control(c)
        attitude = c.wait(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms == 0)
        for k in range(60):
            t_us = k * T_us
            assert attitude.time_boot_ms * 1000 == t_us
            quaternion = c.wait(lambda m: m.get_type() == "ATTITUDE_QUATERNION" and m.time_boot_ms == t_us // 1000)
            newest = mocap.drain()[-1]
            assert newest.time_usec == t_us
            np.testing.assert_array_equal(newest.position, sensors.position(replica.position))
            q, _ = sensors.attitude(replica.quaternion)
            np.testing.assert_allclose([quaternion.q1, quaternion.q2, quaternion.q3, quaternion.q4], q, atol=1e-7)
            if k < 3:  # the clock waits for us
                time.sleep(0.05)
                assert not [m for m in c.read(0.0) if m.get_type() == "ATTITUDE"]
            c.motor_command(t_us, pwm)
            replica.advance(pwm, T_us / 1e6)
            attitude = c.wait_type("ATTITUDE", 1.0)
            assert not [m for m in c.pending if m.get_type() == "ATTITUDE"]
        assert st.server.sim.autopilot.bridge.state(st.server.sim.now_s) is BridgeState.COMPANION_CONTROL
        assert st.server.handler_errors == 0
    log = read_log(log_path)
    assert [(e["t"], e["detail"]) for e in log["/event"] if e["kind"] == "rotor_failure_injected"] == [
        (pytest.approx(0.305), {"rotor": 2})]
    assert [r["failed_rotor"] for r in log["/truth"][30:32]] == [0, 2]  # at 0.30 s healthy, at 0.31 s failed


def test_handback_loiter_land_and_disarm_without_crashing(tmp_path: Path):
    """Hover at 1 m above a ground plane under companion control, then silence: the bridge
    hands back within 100 ms (+ one period) of simulation time, the FC holds the position
    in AUTO.LOITER on the forwarded vision, lands after `land_after_s` and disarms on
    touchdown; all of it in the log."""
    text = hover_with(flight_controller="land_after_s = 1.0")
    scenario = scenario_from(text, tmp_path)
    vehicle = load_vehicle(scenario.vehicle)
    pwm = hover_pwm(vehicle)
    log_path = tmp_path / "sitl.mcap"
    with serving(scenario, log_path=log_path) as (st, c, mocap):
        c.wait_type("HEARTBEAT", 2.0)
        enter_companion_control(c)
        for _ in range(50):
            attitude = c.wait_type("ATTITUDE", 1.0)
            for sample in mocap.drain():
                c.vision(sample)
            c.motor_command(attitude.time_boot_ms * 1000, pwm)
        last_answer_s = attitude.time_boot_ms / 1000
        hold = None
        positions, modes, texts = [], [], []
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            for m in c.read(0.02):
                if m.get_type() == "HEARTBEAT":
                    if not modes or modes[-1] != (m.custom_mode, bool(m.base_mode & SAFETY_ARMED)):
                        modes.append((m.custom_mode, bool(m.base_mode & SAFETY_ARMED)))
                elif m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
            for sample in mocap.drain():
                c.vision(sample)  # the companion's link is alive; only its controller stopped
                if modes and modes[-1][0] == px4.AUTO_LOITER.custom_mode:
                    hold = sample.position if hold is None else hold
                    positions.append(sample.position)
            if modes and not modes[-1][1]:
                break
        c.read_for(0.2)  # a few more bridge statuses (disarmed) into the log
    assert modes == [(px4.AUTO_LOITER.custom_mode, True), (px4.AUTO_LAND.custom_mode, True),
                     (px4.AUTO_LAND.custom_mode, False)]
    assert any("stream lost" in t for t in texts) and any("Landing detected" in t for t in texts)
    assert len(positions) > 50 and np.max(np.linalg.norm(np.array(positions) - hold, axis=1)) < 0.5

    log = read_log(log_path)
    events = {e["kind"]: e for e in log["/event"]}
    assert {"arming", "mode_change", "handback", "failsafe", "touchdown"} <= set(events)
    handback_after = events["handback"]["t"] - last_answer_s
    assert 0.1 < handback_after <= 0.1 + 0.01 + 1e-9
    assert events["touchdown"]["detail"]["speed_m_s"] < 0.8
    truth = log["/truth"]
    assert max(np.degrees(np.max(np.abs(r["euler"][:2]))) for r in truth) < 5.0
    assert [r["t"] for r in truth[:3]] == pytest.approx([0.0, 0.01, 0.02])
    states = {r["state"] for r in log["/bridge_status"]}
    assert {"COMPANION_CONTROL", "ARMED_FC_CONTROL", "DISARMED"} <= states
    assert log["/link"][-1]["rx_msgs"] > 100 and log["/log"]


# -- robustness ----------------------------------------------------------------------------------

def _frames(mav, msg) -> bytes:
    data = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return bytes(data)


def test_garbage_is_dropped_counted_and_survived():
    rng = np.random.default_rng(2026)
    with serving("mission-ch3", lockstep=False) as (st, c, _mocap):
        c.wait_type("HEARTBEAT", 2.0)

        def still_serving() -> dict[str, int]:
            """A round trip (retried: a flood may overrun the socket buffer, and a companion
            retries too): everything sent before has been handled. The counters then."""
            assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HEARTBEAT, timeout_s=1.0,
                             attempts=10, drop_earlier=True) == mavlink.MAV_RESULT_ACCEPTED
            return st.server.counters()

        garbage = rng.integers(0, 256, 1 << 20, dtype=np.uint8).tobytes()
        for i in range(0, len(garbage), 1024):
            c.write(garbage[i:i + 1024])
        flooded = still_serving()
        assert flooded["rx_bad_data"] > 1000
        arm = bytearray(_frames(c.mav, c.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)))
        arm[-1] ^= 0xFF  # bad CRC: this arm command must not arm
        c.write(bytes(arm))
        c.write(bytes(arm[:20]))  # truncated
        unknown = bytearray(_frames(c.mav, c.mav.heartbeat_encode(0, 0, 0, 0, 0)))
        unknown[7:10] = (50_123).to_bytes(3, "little")  # a message id no dialect has
        c.write(bytes(unknown))
        c.write(_frames(c.mav, c.mav.vision_position_estimate_encode(0, float("nan"), 0.0, -1.0, 0.0, 0.0, 0.0)))
        c.write(_frames(c.mav, c.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                         float("nan"), 0, 0, 0, 0, 0, 0)))
        after = still_serving()
        assert not c.wait_type("HEARTBEAT").base_mode & SAFETY_ARMED  # the requested one: nothing armed the vehicle
    delta = {key: after[key] - flooded[key] for key in after}
    assert (delta["rx_bad_data"], delta["rx_truncated"], delta["rx_unknown_id"], delta["rx_nonfinite"]) == (1, 1, 1, 2)
    assert after["rx_handler_errors"] == 0


def test_handshake_over_a_pty_pair_at_921600_baud():
    with PtyPair() as pty:
        fc_end, companion_end = pty.paths
        port = serial.Serial(companion_end, 921600, timeout=0)
        try:
            with serving("mission-ch3", lockstep=False, mavlink_conn=f"{fc_end},921600") as (st, _, _mocap):
                c = Client(fd=port.fileno())
                c.heartbeat()
                hb = c.wait_type("HEARTBEAT", 3.0)
                assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.type == mavlink.MAV_TYPE_HEXAROTOR
                assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 5000) == 0
                assert c.arm() == mavlink.MAV_RESULT_ACCEPTED
                assert c.wait_type("HEARTBEAT", 0.5).base_mode & SAFETY_ARMED
                assert c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
                c.wait_type("AUTOPILOT_VERSION")
                assert st.server.counters()["rx_errors"] == 0
        finally:
            port.close()


# -- the command line -------------------------------------------------------------------------------

def _readline(proc: subprocess.Popen, timeout_s: float) -> str:
    """One line of the process's (text) stdout, or a failure after `timeout_s` (a bare
    readline would wait forever on a process that hangs before writing)."""
    import threading

    line: list[str] = []
    reader = threading.Thread(target=lambda: line.append(proc.stdout.readline()), daemon=True)
    reader.start()
    reader.join(timeout_s)
    assert line, f"no line from {proc.args[:4]} within {timeout_s:g} s"
    return line[0]


def test_command_line_realtime_500hz_attitude_and_clean_sigterm(tmp_path: Path):
    mocap = Mocap()
    log_path = tmp_path / "sitl.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "serve", "hover", "--realtime", "--mavlink", "udpin:127.0.0.1:0",
         "--mocap", f"udpout:{mocap.address}", "--log", str(log_path), "--seed", "3"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready = _readline(proc, 30.0)
        m = re.fullmatch(r"sitl ready mavlink=udpin:127\.0\.0\.1:(\d+) mocap=(\S+) mode=realtime .*\n", ready)
        assert m, ready
        c = Client(udp_port=int(m.group(1)))
        c.heartbeat()
        c.wait_type("HEARTBEAT", 2.0)
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 2000) == 0
        c.read_for(0.2)  # settle at the new rate
        c.pending.clear()
        mocap.drain()
        # 500 samples: one second of simulation time, however long a loaded machine takes
        # to serve it in "real time" (how close to the wall clock it keeps is a figure)
        stamps, deadline = [], time.monotonic() + 60.0
        while len(stamps) < 500 and time.monotonic() < deadline:
            stamps += [a.time_boot_ms for a in c.read(0.05) if a.get_type() == "ATTITUDE"]
        assert len(stamps) >= 500
        assert set(np.diff(stamps)) == {2}  # every 2 ms of simulation time, none skipped
        assert len(mocap.drain()) > 80  # 100 Hz mocap alongside
        c.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
        mocap.close()
    assert proc.returncode == 0, err
    assert out == ""  # nothing on stdout but the ready line
    log = read_log(log_path)
    assert len(log["/truth"]) > 400 and log["/link"]
