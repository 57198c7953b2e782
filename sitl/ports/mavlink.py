"""The emulated flight controller's port to the companion: MAVLink (`MavlinkPort`, here) or
PX4's uXRCE-DDS topics (`sitl.dds_port.DdsPort`). `sitl.server.SitlServer` drives either:

    filenos()         file descriptors readable when input is waiting (for select)
    receive()         the input that has arrived, in order
    deliver(item)     hand one input to the simulator; the sample time (us) of the motor
                      command it carried, else None (lockstep waits for that)
    send(message)     one of the simulator's MAVLink outputs, rendered for the link
    flush()           write what send() queued
    describe()        for the ready line: "mavlink=udpin:127.0.0.1:PORT", "dds=domain:N px4=1.16"
    counters()        link counters for the /link log channel
    close()

and, for a port whose input arrives on threads of its own (DDS), optionally

    wait(timeout)     block until input is waiting (lockstep waits for its answer here
                      rather than in select, which would cost a thread hop through a pipe)
"""

from __future__ import annotations

from companion.links.mavlink import MavlinkLink
from companion.links.transport import open_endpoint, parse_connection
from firmware_bridge.protocol import MSG_ID_MOTOR_COMMAND
from sitl.flight_controller import px4
from sitl.simulator import Simulator


class MavlinkPort:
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
