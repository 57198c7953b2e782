"""The flight controller over MAVLink 2 with the project's motor-command dialect
(`MavlinkFcLink`, firmware_bridge, docs/bridge-protocol.md): one implementation of
`companion.links.fc.interface.FcLink`.
"""

from __future__ import annotations

import asyncio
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

    def _on_message(self, msg, rx_wall: float) -> None:
        ev = self._events
        kind = msg.get_type()
        from_fc = msg.get_srcSystem() == FC_SYSID and msg.get_srcComponent() == FC_COMPID
        if kind == "ATTITUDE":
            if from_fc:
                ev.on_attitude(msg.time_boot_ms * 1e-3, np.array([msg.roll, msg.pitch, msg.yaw], float), rx_wall)
        elif kind == "ATTITUDE_QUATERNION":
            if from_fc:
                q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], float)
                ev.on_attitude(msg.time_boot_ms * 1e-3, euler_from_quat(q), rx_wall, q)
        elif kind == "HEARTBEAT":
            if from_fc:
                armed = bool(msg.base_mode & mavcommon.MAV_MODE_FLAG_SAFETY_ARMED)
                offboard = px4_modes.main_mode(msg.custom_mode) == px4_modes.MAIN_OFFBOARD
                ev.on_status(armed, offboard, f"HEARTBEAT: custom mode 0x{msg.custom_mode:08x}", rx_wall)
        elif kind == "COMMAND_ACK":
            ev.on_ack(msg.command, msg.result)
        elif msg.get_msgId() == MSG_ID_BRIDGE_STATUS:
            ev.on_bridge_status(BridgeStatus.from_message(msg), msg)
        elif kind in MOCAP_MESSAGES and msg.get_srcComponent() != OWN_COMPID:
            ev.on_vision(msg)
        elif kind == "STATUSTEXT":
            ev.on_text(msg.severity, msg.text)

