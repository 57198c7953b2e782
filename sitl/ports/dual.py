"""The emulated PX4 with both links to the companion (`sitl serve --dds [DOMAIN] --mavlink CONN`):
its uXRCE-DDS client (`sitl.ports.dds.DdsPort`: the offboard direct-actuator path, commands,
vehicle_status) and a MAVLink instance (`sitl.ports.mavlink.MavlinkPort`: the streams it is asked
for, ATTITUDE up to 200 Hz; commands; vision), as a PX4 with the agent on TELEM2 and MAVLink
on another port. This is what `companion run --fc dds --attitude CONN` flies
(`companion.links.fc.split`).

Every output goes to MAVLink; the DDS side renders what PX4 bridges (see `DdsPort`). Both
sides' input reaches the one simulator in arrival order per side. A MOTOR_COMMAND over
MAVLink is the project's dialect, which a stock PX4 does not know: counted as ignored.
"""

from __future__ import annotations

from firmware_bridge.protocol import MSG_ID_MOTOR_COMMAND
from sitl.ports.dds import DdsPort
from sitl.ports.mavlink import MavlinkPort
from sitl.simulator import Simulator


class DualPort:  # a WaitingPort (sitl.ports.port)
    def __init__(self, conn: str, domain: int, release: str, sim: Simulator) -> None:
        self.sim = sim
        self.mav = MavlinkPort(conn, sim)
        self.dds = DdsPort(domain, release, sim)

    def filenos(self) -> list[int]:
        return self.mav.filenos() + self.dds.filenos()

    def wait(self, timeout_s: float) -> bool:
        """Lockstep's answer (the motors) comes over DDS: block there (see `DdsPort.wait`)."""
        return self.dds.wait(timeout_s)

    def receive(self) -> list:
        return [(self.mav, m) for m in self.mav.receive()] + [(self.dds, item) for item in self.dds.receive()]

    def deliver(self, item) -> int | None:
        side, msg = item
        if side is self.mav and msg.get_msgId() == MSG_ID_MOTOR_COMMAND:
            self.sim.counters.ignored += 1
            return None
        return side.deliver(msg)

    def send(self, msg) -> None:
        self.mav.send(msg)
        self.dds.send(msg)

    def flush(self) -> None:
        self.mav.flush()

    def describe(self) -> str:
        return f"{self.mav.describe()} {self.dds.describe()}"

    def counters(self) -> dict[str, int]:
        mav, dds = self.mav.counters(), self.dds.counters()
        both = {k: mav[k] + dds[k] for k in ("rx_msgs", "rx_errors", "tx_msgs")}
        return {**mav, **{f"dds_{k}": v for k, v in dds.items()}, **both}

    def close(self) -> None:
        self.mav.close()
        self.dds.close()
