"""The emulated flight controller's port to the companion over MAVLink (`MavlinkPort`, a
`sitl.ports.port.FlightControllerPort`; PX4's uXRCE-DDS topics are `sitl.ports.dds.DdsPort`).
The link's messages reach the simulator as they are; a MOTOR_COMMAND's `time_usec` is the
sample time lockstep waits for.
"""

from __future__ import annotations

from companion.links.mavlink import MavlinkLink
from companion.links.transport import open_endpoint, parse_connection
from firmware_bridge.protocol import MSG_ID_MOTOR_COMMAND
from sitl.flight_controller import px4
from sitl.simulator import Simulator


class MavlinkPort:  # a FlightControllerPort (sitl.ports.port)
    def __init__(self, conn: str, sim: Simulator) -> None:
        self.link = MavlinkLink(open_endpoint(parse_connection(conn)), px4.SYSTEM_ID, px4.COMPONENT_ID)
        self.sim = sim

    def filenos(self) -> list[int]:
        return [self.link.fileno()]

    def receive(self) -> list:
        return self.link.receive()

    def deliver(self, msg) -> int | None:
        self.sim.handle(msg)
        return msg.time_usec if msg.get_msgId() == MSG_ID_MOTOR_COMMAND else None

    def send(self, msg) -> None:
        self.link.send(msg)

    def flush(self) -> None:
        self.link.flush()

    def describe(self) -> str:
        return f"mavlink={self.link.transport.describe()}"

    def counters(self) -> dict[str, int]:
        c = self.link.counters
        return {"rx_msgs": c.rx_msgs, "rx_bytes": c.rx_bytes,
                "rx_errors": c.rx_bad_data + c.rx_unknown_id + c.rx_truncated,
                "rx_bad_data": c.rx_bad_data, "rx_unknown_id": c.rx_unknown_id, "rx_truncated": c.rx_truncated,
                "tx_msgs": c.tx_msgs, "tx_bytes": c.tx_bytes, "tx_dropped": self.link.transport.tx_dropped}

    def close(self) -> None:
        self.link.transport.close()
