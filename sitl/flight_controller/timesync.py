"""The emulated PX4's answer to MAVLink TIMESYNC (PX4's `MavlinkTimesync`).

A request has `tc1 = 0` and the sender's time in `ts1`; the answer carries the flight
controller's clock in `tc1` (ns; simulation time here) and echoes `ts1`, so the sender
gets the round-trip time and the offset between the two clocks. An answer (tc1 != 0) is
someone else's: nothing to do. Pure: the caller passes the time.
"""

from __future__ import annotations

from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import make_mavlink
from sitl.flight_controller import px4

_FACTORY = make_mavlink(srcSystem=px4.SYSTEM_ID, srcComponent=px4.COMPONENT_ID)  # builds messages, never sends


def timesync_answer(msg: mavlink.MAVLink_message, now_us: int) -> mavlink.MAVLink_timesync_message | None:
    """The TIMESYNC answer to `msg` at flight-controller time `now_us` (us), or None."""
    if msg.tc1 != 0:
        return None
    return _FACTORY.timesync_encode(now_us * 1000, msg.ts1)
