"""Two links to one PX4: attitude from MAVLink, motors over uXRCE-DDS
(`companion run --fc dds[:DOMAIN] --attitude CONN`).

PX4's uXRCE-DDS client sends vehicle_attitude at 100 Hz at most, which caps a DDS-only
control rate at 100 Hz; its MAVLink ATTITUDE stream goes to about 200 Hz. A user who wires
both (TELEM2 to the agent, TELEM1 or USB as MAVLink) gets the faster ticks this way:

    MAVLink (`MavlinkFcLink`)  ATTITUDE at the control rate (the ticks) and the stream request
                               that sets it (PX4's MAVLink module takes SET_MESSAGE_INTERVAL
                               only from MAVLink), text; vision out (VISION_POSITION_ESTIMATE)
                               and mocap in (`--mocap mavlink`)
    DDS (`DdsFcLink`)          vehicle_status (arming, OFFBOARD), the other commands,
                               OffboardControlMode and ActuatorMotors

Acks are taken from both (PX4 acks a command on the link it came in).

The ticks' times are PX4's MAVLink boot clock, not the DDS clock (the agent's, with
UXRCE_DDS_SYNCT = 1), so the DDS side stamps its commands 0 ("on receipt"), and vision goes
over MAVLink, whose times are that boot clock. Each side's events are passed on only for what
that side owns (a MAVLink HEARTBEAT does not set the arming state).

One tick per attitude sample (issue 29): only the MAVLink stream asked for ticks
(`MavlinkFcLink.tick_message_id`; the ATTITUDE_QUATERNION a stock PX4 keeps streaming on that
link is ignored, and its interval is left alone: other clients may use it), its interval
is verified before arming (`verify_streams`), and the DDS side does not subscribe to
vehicle_attitude at all: decoding 100 samples a second only to drop them cost the ticks
several ms of latency on a loaded machine (in real time, 30 ms median from sample to the
SITL applying the motors, against 8 ms without, on 2 cores at load 11)."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavcommon

from companion.config.vehicle import Vehicle
from companion.links.fc.interface import FcEvents, FcLinkStats
from companion.links.fc.mavlink import MavlinkFcLink

ATTITUDE_MSG_IDS = (30, 31)  # ATTITUDE, ATTITUDE_QUATERNION


class _Only:
    """The events of one side: those it owns go through, the rest are dropped."""

    def __init__(self, events: FcEvents, owns: frozenset[str]) -> None:
        self._events, self._owns = events, owns

    def __getattr__(self, name: str):
        if name in self._owns:
            return getattr(self._events, name)
        return lambda *args, **kwargs: None


MAVLINK_OWNS = frozenset({"on_attitude", "on_ack", "on_text", "on_vision", "on_link_fault"})
DDS_OWNS = frozenset({"on_status", "on_ack", "on_link_fault"})


class SplitFcLink:
    def __init__(self, dds_domain: int, attitude_conn: str, vehicle: Vehicle, px4_release: str | None = None,
                 tlog_path: str | Path | None = None) -> None:
        from companion.links.fc.dds import DdsFcLink

        self._dds = DdsFcLink(dds_domain, vehicle, px4_release, foreign_clock=True)
        self._mav = MavlinkFcLink(attitude_conn, vehicle, tlog_path)
        self.conn = f"{self._dds.conn} + attitude from MAVLink {attitude_conn}"

    def start(self, loop: asyncio.AbstractEventLoop, events: FcEvents) -> None:
        self._mav.start(loop, _Only(events, MAVLINK_OWNS))
        self._dds.start(loop, _Only(events, DDS_OWNS))

    def poll(self, wait_s: float = 0.0) -> None:
        self._mav.poll()  # the ticks come from the socket: spin on it, never block in DDS
        self._dds.poll()

    def stream_requests(self, period_s: float) -> list[tuple[int, tuple[float, ...], str]]:
        # only the attitude stream that drives the ticks (ATTITUDE, or ATTITUDE_QUATERNION in the
        # geometric mode): a stock PX4 denies BRIDGE_STATUS (the project's dialect), and turning
        # the other attitude stream off is not ours to do on a MAVLink link others may use
        return [r for r in self._mav.stream_requests(period_s) if r[1][0] in ATTITUDE_MSG_IDS and r[1][1] > 0]

    def send_command(self, command: int, params: tuple[float, ...]) -> None:
        side = self._mav if command == mavcommon.MAV_CMD_SET_MESSAGE_INTERVAL else self._dds
        side.send_command(command, params)

    async def verify_streams(self, period_s: float) -> str | None:
        return await self._mav.verify_streams(period_s)  # the ticks' stream; its other attitude stream is ignored

    async def prepare_companion_control(self) -> None:
        await self._dds.prepare_companion_control()

    def send_motors(self, pwm: np.ndarray, t_us: int, recovery: bool) -> None:
        self._dds.send_motors(pwm, t_us, recovery)

    def keepalive(self) -> None:
        self._mav.keepalive()
        self._dds.keepalive()

    def stop_motors(self) -> None:
        self._dds.stop_motors()

    def send_vision(self, position: np.ndarray, quaternion: np.ndarray | None, t_us: int) -> None:
        self._mav.send_vision(position, quaternion, t_us)

    def stats(self) -> FcLinkStats:
        a, b = self._mav.stats(), self._dds.stats()
        return FcLinkStats(a.rx_msgs + b.rx_msgs, a.rx_bytes + b.rx_bytes, a.rx_errors + b.rx_errors,
                           a.rx_dropped + b.rx_dropped, a.tx_msgs + b.tx_msgs)

    def no_peer_hint(self) -> str:
        return f"attitude over MAVLink: {self._mav.no_peer_hint()} Motors over DDS: {self._dds.no_peer_hint()}"

    def close(self) -> None:
        self._mav.close()
        self._dds.close()
