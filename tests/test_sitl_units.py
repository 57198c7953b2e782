"""The SITL's pure pieces, without sockets: connection strings, stream scheduling, the
emulated autopilot's rules, its failsafe controller on the plant, the mocap stream, and
the PTY pair's relay."""

from __future__ import annotations

import math
import os
import select

import numpy as np
import pytest

from sitl.scenario import MocapConfig, airframe_for, load_scenario
from companion.config.vehicle import load_vehicle
from firmware_bridge.bridge import BridgeConfig, MotorBridge
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import BridgeState, make_mavlink
from sitl.flight_controller import px4
from sitl.flight_controller.autopilot import Autopilot, FlightTask, RxCounters, VehicleContext
from companion.links.transport import Endpoint, parse_connection, parse_udp_destination
from sitl.flight_controller.position_control import FailsafeController, Setpoint
from sitl.flight_controller.estimator import FcEstimator
from sitl.sensing.mocap_stream import MocapStream
from sitl.ports.pty_pair import PtyPair
from sitl.sensing.sensors import Sensors
from sitl.plant.vehicle import SimulatedVehicle
from sitl.flight_controller.streams import StreamSchedule

AIR = VehicleContext(landed=False, position_valid=True)
GROUND = VehicleContext(landed=True, position_valid=True)


# -- connection strings ------------------------------------------------------------------

def test_connection_strings():
    assert parse_connection("udpin:0.0.0.0:14550") == Endpoint("udpin", host="0.0.0.0", port=14550)
    assert parse_connection("udp:127.0.0.1:5") == Endpoint("udpin", host="127.0.0.1", port=5)
    assert parse_connection("udpout:127.0.0.1:14540") == Endpoint("udpout", host="127.0.0.1", port=14540)
    assert parse_connection("/dev/pts/5,921600") == Endpoint("serial", path="/dev/pts/5", baud=921600)
    assert parse_connection("/dev/ttyAMA0") == Endpoint("serial", path="/dev/ttyAMA0", baud=921600)
    assert parse_udp_destination("udpout:127.0.0.1:25000") == ("127.0.0.1", 25000)
    assert parse_udp_destination("10.0.0.2:25000") == ("10.0.0.2", 25000)
    for bad in ("tcp:1.2.3.4:5", "udpin:14550", "udpout:host:port", "/dev/ttyS0,fast", "ttyS0"):
        with pytest.raises(ValueError):
            parse_connection(bad)


# -- streams ------------------------------------------------------------------------------

def _count(schedule: StreamSchedule, msg_id: int, until_us: int, grid_us: int) -> list[int]:
    times = []
    for t in range(0, until_us, grid_us):
        if msg_id in schedule.pop_due(t):
            times.append(t)
    return times


def test_stream_intervals_default_off_and_rounding_to_the_grid():
    s = StreamSchedule({30: 10_000, 31: 10_000}, grid_us=1000, min_interval_us=1000)
    assert s.pop_due(0) == [30, 31]  # priority order at the same instant
    s.set_interval(30, 3333, 0)  # 300 Hz on a 1 ms grid: 3 or 4 ms apart, 300 in (0, 1 s]
    times = _count(s, 30, 1_000_001, 1000)
    assert len(times) == 300 and set(np.diff(times)) == {3000, 4000}
    s.set_interval(30, 100, 0)  # faster than the grid: clamped to it
    assert s.interval_us(30) == 1000
    s.set_interval(30, -1, 0)
    assert s.interval_us(30) is None and s.next_due_us((30,)) is None
    s.set_interval(30, 0, 5000)
    assert s.interval_us(30) == 10_000 and s.next_due_us((30,)) == 15_000
    s.restart(7000)
    assert s.next_due_us() == 7000


# -- the autopilot ---------------------------------------------------------------------------

def _autopilot(armed: bool, land_after_s: float = 5.0) -> Autopilot:
    bridge = MotorBridge(BridgeConfig(n_motors=6, pwm_min_us=1000, pwm_max_us=2000, reversible=True))
    return Autopilot(6, bridge, armed=armed, land_after_s=land_after_s, stream_grid_us=1000, min_interval_us=1000,
                     counters=RxCounters())


_GCS = make_mavlink(srcSystem=245, srcComponent=190)


def _command(ap: Autopilot, command: int, *params: float, now_s: float = 0.0, ctx=AIR, target=(1, 1)):
    p = list(params) + [0.0] * (7 - len(params))
    msg = _GCS.command_long_encode(*target, command, 0, *p)
    msg.pack(_GCS)  # sets the header (sender ids) as on the wire
    return ap.command(msg, now_s, ctx)


def _ack(out) -> int:
    (ack,) = [m for m in out.messages if m.get_type() == "COMMAND_ACK"]
    assert (ack.target_system, ack.target_component) == (245, 190)
    return ack.result


def test_mode_encoding_is_px4s():
    assert px4.OFFBOARD.custom_mode == 393216
    assert px4.POSCTL.custom_mode == 196608
    assert px4.AUTO_LOITER.custom_mode == 50593792
    assert px4.AUTO_LAND.custom_mode == 100925440
    assert px4.mav_type(4) == mavlink.MAV_TYPE_QUADROTOR
    assert px4.mav_type(6) == mavlink.MAV_TYPE_HEXAROTOR
    assert px4.mav_type(8) == mavlink.MAV_TYPE_OCTOROTOR


def test_arming_is_idempotent_and_disarming_in_the_air_needs_force():
    ap = _autopilot(armed=False)
    ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
    assert _ack(_command(ap, ARM, 1, ctx=GROUND)) == mavlink.MAV_RESULT_ACCEPTED and ap.armed
    assert _ack(_command(ap, ARM, 1, ctx=GROUND)) == mavlink.MAV_RESULT_ACCEPTED and ap.armed
    assert ap.bridge.state(0.0) is BridgeState.ARMED_FC_CONTROL
    refused = _command(ap, ARM, 0, ctx=AIR)
    assert _ack(refused) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and ap.armed
    assert any(m.get_type() == "STATUSTEXT" for m in refused.messages)
    assert _ack(_command(ap, ARM, 0, px4.DISARM_FORCE_MAGIC, ctx=AIR)) == mavlink.MAV_RESULT_ACCEPTED
    assert not ap.armed and ap.bridge.state(0.0) is BridgeState.DISARMED
    assert _ack(_command(ap, ARM, float("nan"))) == mavlink.MAV_RESULT_DENIED and ap.counters.nonfinite == 1


def test_every_command_for_us_is_acknowledged_and_others_are_not():
    ap = _autopilot(armed=True)
    assert _ack(_command(ap, mavlink.MAV_CMD_NAV_TAKEOFF)) == mavlink.MAV_RESULT_UNSUPPORTED
    assert _ack(_command(ap, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 1000)) == mavlink.MAV_RESULT_FAILED
    assert _ack(_command(ap, mavlink.MAV_CMD_REQUEST_MESSAGE, 12345)) == mavlink.MAV_RESULT_DENIED
    out = _command(ap, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert _ack(out) == mavlink.MAV_RESULT_ACCEPTED
    assert [m.get_type() for m in out.messages] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert out.messages[1].capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert out.messages[1].flight_sw_version >> 24 == 1  # PX4 v1.x
    assert _command(ap, mavlink.MAV_CMD_NAV_TAKEOFF, target=(2, 1)).messages == []
    assert _command(ap, mavlink.MAV_CMD_NAV_TAKEOFF, target=(1, 191)).messages == []
    assert ap.counters.not_for_us == 2
    assert _ack(_command(ap, mavlink.MAV_CMD_NAV_TAKEOFF, target=(0, 0))) == mavlink.MAV_RESULT_UNSUPPORTED


def test_command_int_is_handled_like_command_long():
    ap = _autopilot(armed=False)
    msg = _GCS.command_int_encode(1, 1, 0, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 1, 0, 0, 0, 0, 0, 0)
    msg.pack(_GCS)
    assert _ack(ap.command(msg, 0.0, GROUND)) == mavlink.MAV_RESULT_ACCEPTED and ap.armed


def test_offboard_selects_companion_control_and_other_modes_end_it():
    ap = _autopilot(armed=True)
    SET_MODE, FLAG = mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    out = _command(ap, SET_MODE, FLAG, px4.MAIN_OFFBOARD)
    assert _ack(out) == mavlink.MAV_RESULT_ACCEPTED and ap.mode is px4.OFFBOARD
    heartbeat = [m for m in out.messages if m.get_type() == "HEARTBEAT"][-1]  # announced at once
    assert heartbeat.custom_mode == px4.OFFBOARD.custom_mode and heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert ap.companion_session(0.0) and ap.bridge.status(0.0).companion_mode
    assert _ack(_command(ap, SET_MODE, FLAG, px4.MAIN_AUTO, px4.SUB_AUTO_LOITER, now_s=0.05)) == mavlink.MAV_RESULT_ACCEPTED
    assert not ap.bridge.status(0.05).companion_mode and not ap.companion_session(0.05)
    assert _ack(_command(ap, SET_MODE, FLAG, px4.MAIN_MANUAL)) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert _ack(_command(ap, SET_MODE, 0, px4.MAIN_OFFBOARD)) == mavlink.MAV_RESULT_DENIED
    assert ap.mode is px4.AUTO_LOITER


def test_handback_loiter_then_land_then_disarm_on_touchdown():
    ap = _autopilot(armed=True, land_after_s=2.0)
    _command(ap, mavlink.MAV_CMD_DO_SET_MODE, 1, px4.MAIN_OFFBOARD, now_s=1.0)
    assert ap.flight_task(1.0, AIR) is FlightTask.HOLD  # selected, no command yet: the FC holds
    assert ap.update(1.1, AIR).events == []  # exactly the stale timeout: not yet
    out = ap.update(1.1001, AIR)
    assert ap.mode is px4.AUTO_LOITER and not ap.bridge.status(1.1001).companion_mode
    assert [e.kind for e in out.events] == ["handback", "mode_change", "failsafe"]
    assert any("stream lost" in text for _, text in out.texts)
    ap.update(3.0, AIR)
    assert ap.mode is px4.AUTO_LOITER
    out = ap.update(3.1001, AIR)
    assert ap.mode is px4.AUTO_LAND and ap.flight_task(3.2, AIR) is FlightTask.LAND
    ap.update(4.0, AIR)
    assert ap.armed
    out = ap.update(5.0, GROUND)
    assert not ap.armed and out.events[-1].detail == {"armed": False, "reason": "touchdown"}
    arm = _command(ap, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, ctx=GROUND)
    assert _ack(arm) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # leave Land mode first


def test_losing_the_position_in_a_hold_lands_at_once():
    ap = _autopilot(armed=True)
    ap.update(0.0, VehicleContext(landed=True, position_valid=False))
    assert ap.mode is px4.AUTO_LOITER  # on the ground it needs no position
    out = ap.update(0.01, VehicleContext(landed=False, position_valid=False))
    assert ap.mode is px4.AUTO_LAND and out.events[-1].detail["reason"] == "no position estimate"


# -- the failsafe controller on the plant ----------------------------------------------------

@pytest.mark.parametrize("vehicle_name", ["hex550", "quad-x"])
def test_failsafe_controller_recovers_a_hover_and_lands(vehicle_name: str):
    """From 10 deg of roll and 0.6 m/s, the hold stays within 0.35 m and settles within
    5 cm in 6 s; then it lands at about the landing speed, level."""
    vehicle = load_vehicle(vehicle_name)
    scenario = load_scenario("hover")
    plant = SimulatedVehicle(airframe_for(scenario, vehicle), scenario)
    hold = np.array([0.0, 0.0, -1.0])
    plant.reset_hover(hold, np.array([0.5, 0.3, 0.2]), 0.3)
    plant.state.x[6:10] = [math.cos(0.0873), math.sin(0.0873), 0.0, 0.0]  # 10 deg roll (yaw 0: the hold turns back)
    est = FcEstimator(np.random.default_rng(0))
    ctl = FailsafeController(vehicle)
    dt, worst = 0.004, 0.0
    sp = Setpoint(hold, 0.0)
    for k in range(1500):
        e = est.estimate(k * dt, plant.position, plant.velocity, plant.quaternion, plant.body_rates)
        plant.advance(ctl.update(dt, e, sp), dt)
        worst = max(worst, float(np.linalg.norm(plant.position - hold)))
    assert worst < 0.35 and np.linalg.norm(plant.position - hold) < 0.05 and abs(plant.euler[2]) < 0.01
    sp = Setpoint(hold, 0.0, descend_m_s=0.5)
    for k in range(1500):
        e = est.estimate(6.0 + k * dt, plant.position, plant.velocity, plant.quaternion, plant.body_rates)
        plant.advance(ctl.update(dt, e, sp), dt)
        if plant.landed:
            break
    assert plant.landed and 0.4 < plant.touchdown_speed < 0.7
    assert np.linalg.norm(plant.position[:2] - hold[:2]) < 0.05


# -- the mocap stream --------------------------------------------------------------------------

def _mocap(config: MocapConfig, seed: int = 3) -> MocapStream:
    rng = np.random.default_rng(seed)
    return MocapStream(config, Sensors(1e-3, 0.0, rng), Sensors(0.0, 1e-3, np.random.default_rng(99)),
                       np.random.default_rng(7), grid_us=1000)


def _run(stream: MocapStream, until_us: int) -> list[tuple[int, object]]:
    from companion.links import mocap_datagram

    out = []
    q = np.array([1.0, 0.0, 0.0, 0.0])
    t = 0
    while t <= until_us:
        out += [(t, mocap_datagram.decode(d)) for d in stream.take_due(t, np.zeros(3), q)]
        t = stream.next_event_us()
    return out


def test_mocap_rate_latency_and_noise_drawn_per_frame():
    frames = _run(_mocap(MocapConfig(rate_hz=50.0, latency_s=0.02)), 1_000_000)
    sent_at = [t for t, _ in frames]
    stamps = [s.time_usec for _, s in frames]
    assert stamps == list(range(0, 981_000, 20_000))  # 50 Hz; the last one is still in flight
    assert all(t == s + 20_000 for t, s in zip(sent_at, stamps))
    assert [s.seq for _, s in frames] == list(range(len(frames)))
    reference = Sensors(1e-3, 0.0, np.random.default_rng(3))
    for _, s in frames:
        np.testing.assert_array_equal(s.position, reference.position(np.zeros(3)))
        assert s.quaternion is not None


def test_mocap_loss_and_dropout_leave_the_noise_sequence_alone():
    clean = [s for _, s in _run(_mocap(MocapConfig(rate_hz=100.0)), 500_000)]
    lossy = [s for _, s in _run(_mocap(MocapConfig(rate_hz=100.0, loss_probability=0.3)), 500_000)]
    assert 20 < len(lossy) < 45
    by_seq = {s.seq: s for s in clean}
    for s in lossy:  # surviving frames are the clean run's frames, seq gaps where frames were lost
        np.testing.assert_array_equal(s.position, by_seq[s.seq].position)
    gappy = [s for _, s in _run(_mocap(MocapConfig(rate_hz=100.0, dropouts=((0.1, 0.2),))), 500_000)]
    times = [s.time_usec for s in gappy]
    assert not any(100_000 <= t < 300_000 for t in times) and len(gappy) == len(clean) - 20
    for a, b in zip(gappy, clean):  # no frame taken, no noise drawn: the sequence carries on
        np.testing.assert_array_equal(a.position, b.position)


# -- the PTY pair ----------------------------------------------------------------------------------

def test_pty_pair_relays_raw_bytes_both_ways():
    payload = bytes(range(256)) * 64  # every byte value, control characters included (16 kB)
    with PtyPair() as pty:
        a, b = (os.open(p, os.O_RDWR | os.O_NOCTTY) for p in pty.paths)
        try:
            for src, dst in ((a, b), (b, a)):
                os.write(src, payload)
                got = bytearray()
                while len(got) < len(payload):
                    r, _, _ = select.select([dst], [], [], 2.0)
                    assert r, f"relay stalled after {len(got)} bytes"
                    got += os.read(dst, 65536)
                assert bytes(got) == payload
        finally:
            os.close(a)
            os.close(b)
