"""The mocap stream on the flight controller's MAVLink link (`sitl serve --mocap mavlink`).

A motion-capture relay merged onto the companion's MAVLink link (mavlink-router, or a
relay on the same serial line) sends each frame from its own component: the multirotor's
bodies (0, 1) as ATT_POS_MOCAP (time_usec, q, x, y, z), any other body as LANDING_TARGET
(`target_num` the body id, `frame` MAV_FRAME_LOCAL_NED, `position_valid` 1, x, y, z, q).
The companion takes them with `--mocap mavlink` (`MocapInput.accept_mavlink`); the frames
are the same the datagram stream carries (`sitl.sensing.mocap_stream`), only the wire differs, so
a flight over either is the same flight.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from companion.links import mocap_datagram
from companion.links.mavlink import MavlinkLink
from firmware_bridge.protocol import make_mavlink
from sitl.flight_controller import px4

RELAY_COMPONENT = mavlink.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY  # 197: a vision source, not the autopilot


class MavlinkMocapRelay:
    """A `sitl.ports.port.MocapSender`, drop-in for the datagram sender: each datagram goes
    out as its MAVLink message on `link`."""

    def __init__(self, link: MavlinkLink) -> None:
        self.link = link
        self.mav = make_mavlink(srcSystem=px4.SYSTEM_ID, srcComponent=RELAY_COMPONENT)
        self.tx_dropped = 0  # (the link counts its own losses)

    def send(self, datagram: bytes) -> None:
        s = mocap_datagram.decode(datagram)
        x, y, z = (float(v) for v in s.position)
        q = [float(v) for v in s.quaternion] if s.quaternion is not None else [1.0, 0.0, 0.0, 0.0]
        if s.body in mocap_datagram.OWN_BODIES:
            if s.quaternion is None:
                raise ValueError("the multirotor's frame has no attitude: ATT_POS_MOCAP needs one")
            msg = self.mav.att_pos_mocap_encode(s.time_usec, q, x, y, z)
        else:
            msg = self.mav.landing_target_encode(s.time_usec, s.body, mavlink.MAV_FRAME_LOCAL_NED, 0.0, 0.0, 0.0,
                                                 0.0, 0.0, x, y, z, q, mavlink.LANDING_TARGET_TYPE_VISION_OTHER, 1)
        self.link.send(msg, source=self.mav)

    def describe(self) -> str:
        return "mavlink"

    def close(self) -> None:
        pass  # (the link is the port's)
