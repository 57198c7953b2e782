"""The companion runtime (companion/runtime/process.py, the real `CompanionRuntime` with its
real UDP link) against a small scripted flight controller on a real socket: a PX4 that
streams ATTITUDE and HEARTBEAT but no BRIDGE_STATUS, holds the vehicle still and does what
each test scripts. What is checked is what the companion does: when it stops commanding,
what it says, how often it forwards vision."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import pytest

from companion.config.mission import load_mission
from companion.config.vehicle import load_vehicle
from companion.flight.session import controller_options
from companion.links import mocap_datagram
from companion.flight.step import VISION_RATE_HZ
from companion.runtime.process import CompanionRuntime
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import make_mavlink

# Wall-clock flights (real time, or lockstep with a 250 ms answer timeout): one xdist worker
# runs them one after another, so no two of them compete for the cores (pyproject: -n 2).
pytestmark = pytest.mark.xdist_group("wall_clock")

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
OFFBOARD = 6 << 16  # PX4 custom mode: main mode in bits 16..23, sub mode in 24..31
LOITER = (4 << 16) | (3 << 24)  # AUTO.LOITER
HOVER = (0.0, 0.0, -1.0)


@dataclass
class ScriptedFc:
    """A flight controller in a thread: ATTITUDE at 100 Hz of its own clock (level, still),
    HEARTBEAT at 1 Hz and at once on a change, acks every command (arming, OFFBOARD, message
    intervals), and the vehicle's mocap sample at 100 Hz either over its own link
    (VISION_POSITION_ESTIMATE, for `--mocap mavlink`) or as datagrams to `mocap_port`.
    `script(fc, t)` runs every period and may change what it does."""

    script: callable
    mocap_port: int | None = None
    armed: bool = False
    custom_mode: int = 0
    attitude: bool = True
    commands: list = field(default_factory=list)  # FC time of each MOTOR_COMMAND
    command_samples: list = field(default_factory=list)  # the attitude sample time (s) each one answers
    vision: list = field(default_factory=list)  # (FC time, usec) of each VISION_POSITION_ESTIMATE received
    control_at: float | None = None  # FC time OFFBOARD was selected
    changed_at: float | None = None  # wall time of the change the script made (see leave())
    changed_sample: float | None = None  # the time of the last attitude sample sent before it
    last_sample: float | None = None  # the time of the last attitude sample sent
    attitude_stopped_at: float | None = None

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.002)
        self.port = self.sock.getsockname()[1]
        self.mav = make_mavlink(srcSystem=1, srcComponent=1)
        self.peer = None
        self.stop = threading.Event()
        self.mocap_tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.t0 = time.monotonic()
        self.thread.start()

    def now(self) -> float:
        return time.monotonic() - self.t0

    def send(self, msg) -> None:
        if self.peer is not None:
            self.sock.sendto(msg.pack(self.mav), self.peer)

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                            ARMED if self.armed else mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                            self.custom_mode, mavlink.MAV_STATE_ACTIVE))

    def leave(self, *, mode: int | None = None, disarm: bool = False) -> None:
        """Leave companion control (a pilot's switch, a failsafe) and announce it at once."""
        if mode is not None:
            self.custom_mode = mode
        if disarm:
            self.armed = False
        self.changed_at = time.monotonic()
        self.changed_sample = self.last_sample
        self.heartbeat()

    def _on(self, msg) -> None:
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = msg.param1 == 1
            elif msg.command == mavlink.MAV_CMD_DO_SET_MODE:
                self.custom_mode = int(msg.param2) << 16 | int(msg.param3) << 24
                self.control_at = self.now()
            self.send(self.mav.command_ack_encode(msg.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 1, 191))
            if msg.command in (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE):
                self.heartbeat()
        elif kind == "MOTOR_COMMAND":
            self.commands.append(self.now())
            self.command_samples.append(msg.time_usec * 1e-6)
        elif kind == "VISION_POSITION_ESTIMATE":
            self.vision.append((self.now(), msg.usec))

    def _run(self) -> None:
        k, next_beat = 0, 0.0
        while not self.stop.is_set():
            t_k = k * 0.01
            while (t := self.now()) < t_k:  # receive until the next sample is due
                try:
                    data, addr = self.sock.recvfrom(65535)
                except (socket.timeout, BlockingIOError):
                    continue
                self.peer = addr
                for msg in self.mav.parse_buffer(data) or ():
                    self._on(msg)
            k += 1
            if self.peer is None:
                continue
            if t >= next_beat:
                next_beat = t + 1.0
                self.heartbeat()
            usec = round(t_k * 1e6)
            if self.mocap_port is None:
                self.send(self.mav.vision_position_estimate_encode(usec, *HOVER, 0.0, 0.0, 0.0))
            else:
                self.mocap_tx.sendto(mocap_datagram.encode(k, usec, list(HOVER)), ("127.0.0.1", self.mocap_port))
            if self.attitude:
                self.send(self.mav.attitude_encode(round(t_k * 1e3), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                self.last_sample = t_k
            elif self.attitude_stopped_at is None:
                self.attitude_stopped_at = t_k
            self.script(self, t)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)
        self.sock.close()
        self.mocap_tx.close()


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fly(script, *, mocap: str, log_path=None):
    """Run the companion (mission `hover`, hex550) against a ScriptedFc; (result, fc)."""
    mocap_port = None if mocap == "mavlink" else _free_port()
    fc = ScriptedFc(script, mocap_port=mocap_port)
    vehicle, mission = load_vehicle("hex550"), load_mission("hover")
    runtime = CompanionRuntime(fc=f"udpout:127.0.0.1:{fc.port}",
                               mocap=None if mocap_port is None else f"127.0.0.1:{mocap_port}", vehicle=vehicle,
                               mission=mission, options=controller_options(mission, vehicle), log_path=log_path,
                               timeout_s=20.0)
    try:
        result = asyncio.run(asyncio.wait_for(runtime.run(), 30.0))
    finally:
        fc.close()
    return result, fc


def _after_control(seconds: float, action):
    """A script: `action(fc)` once, `seconds` of FC time after OFFBOARD was selected."""
    def script(fc: ScriptedFc, t: float) -> None:
        if fc.control_at is not None and fc.changed_at is None and t - fc.control_at >= seconds:
            action(fc)
        if fc.changed_at is not None and fc.armed and time.monotonic() - fc.changed_at > 0.5:
            fc.leave(disarm=True)  # the FC's failsafe lands and disarms; the run then ends
    return script


@pytest.fixture(scope="module")
def mavlink_mocap_flight():
    """Mocap over the FC link (`--mocap mavlink`); after 2 s of control the FC leaves
    OFFBOARD for AUTO.LOITER, which only its HEARTBEAT says (no BRIDGE_STATUS)."""
    return fly(_after_control(2.0, lambda fc: fc.leave(mode=LOITER)), mocap="mavlink")


def test_heartbeat_out_of_offboard_stops_the_commands(mavlink_mocap_flight):
    result, fc = mavlink_mocap_flight
    assert result.exit_code == 3 and result.phase == "failsafe"
    assert "left companion control (HEARTBEAT" in result.reason and f"0x{LOITER:08x}" in result.reason
    assert result.stats["watchdog_events"] == 1
    changed = fc.changed_at - fc.t0
    assert sum(1 for t in fc.commands if t < changed) > 150  # it flew on mocap from the FC link
    # and stopped at once: no sample sent after the HEARTBEAT got a command (on the samples'
    # clock, so it holds however late a loaded machine delivers them)
    assert max(fc.command_samples) <= fc.changed_sample


def test_mocap_over_the_fc_link_is_used_and_vision_is_forwarded_at_40hz(mavlink_mocap_flight):
    result, fc = mavlink_mocap_flight
    assert result.stats["mocap_rx"] > 200 and result.stats["mocap_rejected"] == 0
    start, end = fc.control_at + 0.2, fc.changed_at - fc.t0 - 0.05
    window = [(t, usec) for t, usec in fc.vision if start <= t <= end]
    assert len(window) > 50
    # the rate on the sample clock the companion forwards on (each message carries its sample's
    # time). The scripted FC shares this process's interpreter with the companion, so its
    # 100 Hz stream has the odd gap, after which the 25 ms grid restarts: 10 % tolerance
    # (every third sample, the old bug, is 33 Hz)
    span_s = (window[-1][1] - window[0][1]) * 1e-6
    rate = (len(window) - 1) / span_s
    assert rate == pytest.approx(VISION_RATE_HZ, rel=0.1), rate
    # each a newer mocap sample than the last, at most one per 10 ms sample period
    stamps = np.diff([usec for _, usec in window])
    assert stamps.min() >= 10_000


def test_heartbeat_disarmed_in_offboard_stops_the_commands():
    result, fc = fly(_after_control(1.0, lambda fc: fc.leave(disarm=True)), mocap="udp")
    assert result.exit_code == 3 and "left companion control (HEARTBEAT: disarmed)" in result.reason
    changed = fc.changed_at - fc.t0
    assert sum(1 for t in fc.commands if t < changed) > 70
    assert max(fc.command_samples) <= fc.changed_sample  # none for a sample sent after the HEARTBEAT


def test_attitude_stream_lost_for_a_second_stops_and_says_why(tmp_path):
    """The FC stops streaming ATTITUDE (HEARTBEAT and mocap go on): no command goes out,
    a warning at once, and after 1 s the companion stops for good, saying why, before the
    FC's failsafe disarms (2 s after the loss; that would end it for another reason)."""
    def script(fc: ScriptedFc, t: float) -> None:
        if fc.control_at is not None and fc.attitude and t - fc.control_at >= 1.0:
            fc.attitude = False
        if fc.attitude_stopped_at is not None and fc.armed and t - fc.attitude_stopped_at >= 2.0:
            fc.leave(disarm=True)

    from companion.review.reader import read_flight
    from companion.review.metrics import events

    log = tmp_path / "c.mcap"
    result, fc = fly(script, mocap="udp", log_path=log)
    assert result.exit_code == 3 and result.phase == "failsafe"
    assert result.reason.startswith("attitude stream lost for 1.")
    assert max(fc.command_samples) < fc.attitude_stopped_at  # none without a sample to answer
    ev = events(read_flight(log))
    warned = next(t for t, kind, _ in ev if kind == "attitude_stream_lost")
    stopped = next(t for t, kind, d in ev if kind == "watchdog")
    last = fc.attitude_stopped_at - 0.01  # the last sample's time
    assert 0.1 <= warned - last <= 0.25
    assert 1.0 <= stopped - last <= 1.3
