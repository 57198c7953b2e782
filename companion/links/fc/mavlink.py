"""The flight controller over MAVLink 2 with the project's motor-command dialect
(`MavlinkFcLink`, firmware_bridge, docs/bridge-protocol.md): one implementation of
`companion.links.fc.interface.FcLink`.
"""

from __future__ import annotations

import asyncio
import logging
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavcommon

from companion.config.vehicle import Vehicle
from companion.links import px4_modes
from companion.links.fc.interface import (BRIDGE_STATUS_RATE_HZ, FC_COMPID, FC_SYSID, OWN_COMPID, OWN_SYSID, FcEvents,
                                          FcLinkStats)
from companion.links.mavlink import AsyncLink
from companion.links.mocap_input import MOCAP_MESSAGES
from companion.models.rotation import euler_from_quat
from firmware_bridge.protocol import (MSG_ID_BRIDGE_STATUS, BridgeStatus, MotorCommandFlags, motor_command_message,
                                     output_scale)

HEARTBEAT_S = 1.0
VERIFY_TRIES, VERIFY_WAIT_S = 3, 0.5  # asking the tick stream's interval (again only when not acknowledged)
STREAM_TOLERANCE = 0.1  # relative: a reported interval further from the one asked is refused
ATTITUDE_MESSAGES = {"ATTITUDE": mavcommon.MAVLINK_MSG_ID_ATTITUDE,
                     "ATTITUDE_QUATERNION": mavcommon.MAVLINK_MSG_ID_ATTITUDE_QUATERNION}


def stream_problem(msg_id: int, asked_us: int, reported_us: int) -> str | None:
    """What is wrong when PX4 reports stream `msg_id` at `reported_us` (-1 or 0: off) after
    it was asked for every `asked_us` (us); None within STREAM_TOLERANCE."""
    name = next((k for k, v in ATTITUDE_MESSAGES.items() if v == msg_id), f"stream {msg_id}")
    if reported_us <= 0:
        return f"the flight controller does not stream {name}, which the ticks need (asked every {asked_us / 1e3:g} ms)"
    if abs(reported_us - asked_us) > STREAM_TOLERANCE * asked_us:
        return (f"the flight controller streams {name} every {reported_us / 1e3:g} ms, not the {asked_us / 1e3:g} ms "
                f"asked: control at {1e6 / asked_us:.0f} Hz needs it")
    return None


class MavlinkFcLink:
    """The flight controller over MAVLink 2 (UDP or serial), motor commands in the
    project's dialect (firmware_bridge, docs/bridge-protocol.md)."""

    def __init__(self, conn: str, vehicle: Vehicle, tlog_path: str | Path | None = None) -> None:
        self.conn = conn
        self._link = AsyncLink(conn, OWN_SYSID, OWN_COMPID, self._on_message, tlog_path)
        self.mav = self._link.mav
        self._events: FcEvents | None = None
        esc = vehicle.esc
        self._setpoint_scale = output_scale(esc.reversible, esc.pwm_min_us, esc.pwm_max_us)
        self._seq = 0
        self._last_heartbeat = -HEARTBEAT_S
        # the geometric attitude mode (also as the flip recovery's) flies on the quaternion:
        # ATTITUDE_QUATERNION drives the ticks
        self._quaternion = vehicle.control.attitude == "geometric" or vehicle.control.flip_recovery_tilt_rad > 0
        self.ignored_attitude = 0  # samples of the attitude message that does not drive the ticks
        self.intervals_us: dict[int, int] = {}  # MESSAGE_INTERVAL replies: message id -> interval (us, -1 off)
        self._acks: dict[int, int] = {}  # the last COMMAND_ACK result per command (verify_streams)

    def start(self, loop: asyncio.AbstractEventLoop, events: FcEvents) -> None:
        self._events = events
        self._link.start(loop)

    def poll(self, wait_s: float = 0.0) -> None:
        self._link.poll()  # a socket: spinning on it is the fastest (nothing else must move the bytes)

    def stream_requests(self, period_s: float) -> list[tuple[int, tuple[float, ...], str]]:
        # ATTITUDE drives the ticks; ATTITUDE_QUATERNION would only repeat it (-1: off), except
        # in the geometric attitude mode, where it drives them instead
        rate_us = round(period_s * 1e6)
        bridge_us = round(1e6 / BRIDGE_STATUS_RATE_HZ)
        interval = mavcommon.MAV_CMD_SET_MESSAGE_INTERVAL
        euler_us, quat_us = (-1, rate_us) if self._quaternion else (rate_us, -1)
        return [(interval, (30, euler_us), "stream 30 (ATTITUDE)"), (interval, (31, quat_us), "stream 31 (ATTITUDE_QUATERNION)"),
                (interval, (MSG_ID_BRIDGE_STATUS, bridge_us), f"stream {MSG_ID_BRIDGE_STATUS} (BRIDGE_STATUS)")]

    async def verify_streams(self, period_s: float) -> str | None:
        """Ask PX4 the interval of the stream that drives the ticks (MAV_CMD_REQUEST_MESSAGE
        for MESSAGE_INTERVAL, which PX4 answers with the interval it streams at) and compare
        it with the one asked. A flight controller that never answers is let through with a
        warning (an older PX4, or a peer that does not implement it)."""
        tick = self.tick_message_id
        request = mavcommon.MAV_CMD_REQUEST_MESSAGE
        for _ in range(VERIFY_TRIES):
            self.intervals_us.pop(tick, None)
            self._acks.pop(request, None)
            self.send_command(request, (mavcommon.MAVLINK_MSG_ID_MESSAGE_INTERVAL, tick))
            deadline = time.monotonic() + VERIFY_WAIT_S
            while time.monotonic() < deadline and not self._refused(request):
                if tick in self.intervals_us:
                    return stream_problem(tick, round(period_s * 1e6), self.intervals_us[tick])
                await asyncio.sleep(0.005)
            if request in self._acks:
                break  # it answered the request (and sent no interval, or refused): asking again will not help
        logging.getLogger("companion").warning("the flight controller did not report the interval of stream %d: "
                                               "its rate is not verified", tick)
        return None

    def _refused(self, command: int) -> bool:
        """The last COMMAND_ACK of `command` said no (no ack yet: not refused)."""
        return self._acks.get(command, mavcommon.MAV_RESULT_ACCEPTED) != mavcommon.MAV_RESULT_ACCEPTED

    async def prepare_companion_control(self) -> None:
        """Nothing to prepare: the bridge takes OFFBOARD at once."""

    def send_command(self, command: int, params: tuple[float, ...]) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self._link.send(self.mav.command_long_encode(FC_SYSID, FC_COMPID, command, 0, *p))

    def send_motors(self, pwm: np.ndarray, t_us: int, recovery: bool) -> None:
        """MOTOR_COMMAND with the pulses (whole us) and their normalized setpoints."""
        self._seq += 1
        flags = int(MotorCommandFlags.FAILURE_RECOVERY) if recovery else 0
        self._link.send(motor_command_message(self.mav, FC_SYSID, FC_COMPID, self._seq, t_us, pwm.tolist(),
                                              self._setpoint_scale, flags))

    def keepalive(self) -> None:
        """HEARTBEAT at 1 Hz (a GCS-style presence; the bridge judges the motor stream itself)."""
        now = time.monotonic()
        if now - self._last_heartbeat >= HEARTBEAT_S:
            self._last_heartbeat = now
            self._link.send(self.mav.heartbeat_encode(mavcommon.MAV_TYPE_ONBOARD_CONTROLLER,
                                                      mavcommon.MAV_AUTOPILOT_INVALID, 0, 0, mavcommon.MAV_STATE_ACTIVE))

    def stop_motors(self) -> None:
        """Nothing to send: the bridge hands back when MOTOR_COMMAND stops."""

    def send_vision(self, position: np.ndarray, quaternion: np.ndarray | None, t_us: int) -> None:
        eta = euler_from_quat(np.asarray(quaternion, float)).tolist() if quaternion is not None else [0.0, 0.0, 0.0]
        self._link.send(self.mav.vision_position_estimate_encode(t_us, *np.asarray(position).tolist(), *eta))

    def stats(self) -> FcLinkStats:
        s = self._link.stats
        return FcLinkStats(s.rx_msgs, s.rx_bytes, self._link.rx_errors, s.rx_lost, s.tx_msgs)

    def no_peer_hint(self) -> str:
        return ("is the flight controller powered, and the connection right (port; for serial the device and baud, "
                "and MAV_x_CONFIG on PX4)?")

    def close(self) -> None:
        self._link.close()

    @property
    def tick_message_id(self) -> int:
        """The attitude message whose samples are the ticks: ATTITUDE_QUATERNION in the
        geometric mode, else ATTITUDE."""
        return ATTITUDE_MESSAGES["ATTITUDE_QUATERNION" if self._quaternion else "ATTITUDE"]

    def _on_attitude_message(self, msg, rx_wall: float) -> None:
        """One tick per attitude sample: only the stream asked for drives the ticks. PX4 may
        stream the other one too (a stock MAVLink instance does, at its own rate and phase,
        and the link is not ours to reconfigure); its samples are other instants of the same
        estimate, and ticking on both gave irregular 2 ms / 8 ms periods the observers and
        the failure detector take for a fault (issue 29)."""
        if msg.get_msgId() != self.tick_message_id:
            self.ignored_attitude += 1
            return
        if msg.get_msgId() == mavcommon.MAVLINK_MSG_ID_ATTITUDE:
            self._events.on_attitude(msg.time_boot_ms * 1e-3, np.array([msg.roll, msg.pitch, msg.yaw], float), rx_wall)
        else:
            q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], float)
            self._events.on_attitude(msg.time_boot_ms * 1e-3, euler_from_quat(q), rx_wall, q)

    def _on_message(self, msg, rx_wall: float) -> None:
        ev = self._events
        kind = msg.get_type()
        from_fc = msg.get_srcSystem() == FC_SYSID and msg.get_srcComponent() == FC_COMPID
        if kind in ATTITUDE_MESSAGES:
            if from_fc:
                self._on_attitude_message(msg, rx_wall)
        elif kind == "MESSAGE_INTERVAL":
            if from_fc:
                self.intervals_us[msg.message_id] = msg.interval_us
        elif kind == "HEARTBEAT":
            if from_fc:
                armed = bool(msg.base_mode & mavcommon.MAV_MODE_FLAG_SAFETY_ARMED)
                offboard = px4_modes.main_mode(msg.custom_mode) == px4_modes.MAIN_OFFBOARD
                ev.on_status(armed, offboard, f"HEARTBEAT: custom mode 0x{msg.custom_mode:08x}", rx_wall)
        elif kind == "COMMAND_ACK":
            self._acks[msg.command] = msg.result
            ev.on_ack(msg.command, msg.result)
        elif msg.get_msgId() == MSG_ID_BRIDGE_STATUS:
            ev.on_bridge_status(BridgeStatus.from_message(msg), msg)
        elif kind in MOCAP_MESSAGES and msg.get_srcComponent() != OWN_COMPID:
            ev.on_vision(msg)
        elif kind == "STATUSTEXT":
            ev.on_text(msg.severity, msg.text)

