"""What `sitl.server.SitlServer` needs of a port: the flight controller's link to the
companion (`FlightControllerPort`: MAVLink `sitl.ports.mavlink.MavlinkPort`, PX4's
uXRCE-DDS topics `sitl.ports.dds.DdsPort`, both `sitl.ports.dual.DualPort`) and where the
mocap frames go (`MocapSender`: UDP datagrams `companion.links.transport.UdpSender`, or
MAVLink messages on the port's link `sitl.ports.mocap_relay.MavlinkMocapRelay`).

The server owns the timing (docs/sitl.md, "SITL modes"): it selects on `filenos()` (or
blocks in `wait`, see `WaitingPort`), hands what `receive()` returns to the simulator one
item at a time through `deliver`, and sends the simulator's MAVLink outputs through
`send`/`flush`. A port holds no clock and decides nothing about pacing.
"""

from __future__ import annotations

from typing import Protocol


class FlightControllerPort(Protocol):
    """The emulated flight controller's link to the companion."""

    def filenos(self) -> list[int]:
        """File descriptors readable when input is waiting (for select)."""

    def receive(self) -> list:
        """The input that has arrived, in order (items for `deliver`)."""

    def deliver(self, item) -> int | None:
        """Hand one input to the simulator; the sample time (us, simulation clock) of the
        motor command it carried, else None (lockstep waits for that)."""

    def send(self, msg) -> None:
        """One of the simulator's MAVLink outputs, rendered for the link (queued until `flush`)."""

    def flush(self) -> None:
        """Write what `send` queued."""

    def describe(self) -> str:
        """For the ready line: "mavlink=udpin:127.0.0.1:PORT", "dds=domain:N px4=1.16"."""

    def counters(self) -> dict[str, int]:
        """Link counters for the /link log channel (at least rx_msgs, rx_errors, tx_msgs)."""

    def close(self) -> None:
        """Close the link (the port is not used after this)."""


class WaitingPort(FlightControllerPort, Protocol):
    """A port whose input arrives on threads of its own (DDS): lockstep waits for the
    companion's answer in `wait` rather than in select, which would cost a thread hop
    through a pipe."""

    def wait(self, timeout_s: float) -> bool:
        """Block until input is waiting (True) or `timeout_s` (s, wall clock) passes (False)."""


class MocapSender(Protocol):
    """Where the simulated motion-capture frames go (80-byte datagrams,
    `companion.links.mocap_datagram`)."""

    tx_dropped: int  # datagrams the sender could not send (the link's own losses aside)

    def send(self, datagram: bytes) -> None: ...

    def describe(self) -> str:
        """For the ready line's `mocap=`."""

    def close(self) -> None: ...
