"""The flight-controller link's interface: what a link reports to the runtime (`FcEvents`),
what the runtime asks of it (`FcLink`), its counters (`FcLinkStats`), and the MAVLink ids and
rates every implementation and the SITL share.

The runtime (`companion.runtime.process`) sees only what every flight controller gives:
attitude samples on the flight controller's clock, its arming state and whether it is in
companion control (PX4 OFFBOARD), command acknowledgements and text; and asks only what
every one takes: commands (PX4's command ids and MAV_RESULT codes are the same on both
links), the motor pulses of a tick, a keep-alive, vision, and "stop commanding". How a
link spells these (HEARTBEAT or VehicleStatus, MOTOR_COMMAND or ActuatorMotors with
OffboardControlMode) stays inside it (`companion.links.fc.mavlink`, `companion.links.fc.dds`,
`companion.links.fc.split`).
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from firmware_bridge.protocol import BridgeStatus

FC_SYSID, FC_COMPID = 1, 1
OWN_SYSID, OWN_COMPID = 1, 191  # MAV_COMP_ID_ONBOARD_COMPUTER
BRIDGE_STATUS_RATE_HZ = 20.0  # BRIDGE_STATUS: the rate the runtime asks for and the SITL bridge sends


class FcEvents(Protocol):
    """What a link reports to the runtime, on the event-loop thread, in arrival order."""

    def on_attitude(self, t_s: float, eta: np.ndarray, rx_wall: float, quaternion: np.ndarray | None = None) -> None:
        """An attitude sample taken at `t_s` (flight-controller clock, s): Z-Y-X Euler angles
        roll, pitch, yaw (rad, FRD body to NED), received at `rx_wall` (Unix s), and the
        quaternion (w, x, y, z) when the link carries it (the geometric attitude mode)."""

    def on_status(self, armed: bool, companion_control: bool, mode: str, rx_wall: float) -> None:
        """The flight controller's arming state and whether it is in companion control
        (OFFBOARD); `mode` describes its mode for messages."""

    def on_ack(self, command: int, result: int) -> None:
        """A command acknowledgement: PX4's command id and MAV_RESULT / vehicle_command_ack result."""

    def on_bridge_status(self, status: BridgeStatus, msg: object) -> None:
        """MAVLink dialect only: the motor-command bridge's BRIDGE_STATUS."""

    def on_text(self, severity: int, text: str) -> None:
        """A text the flight controller sent (STATUSTEXT)."""

    def on_vision(self, msg: object) -> None:
        """MAVLink only: VISION_POSITION_ESTIMATE / ATT_POS_MOCAP (the multirotor) or LANDING_TARGET
        (another mocap body) from another sender (`--mocap mavlink`)."""

    def on_link_fault(self, reason: str) -> None:
        """The link cannot fly with this peer (for example a PX4 of another release): nothing more goes out."""


@dataclass
class FcLinkStats:
    rx_msgs: int = 0  # usable messages (samples) received
    rx_bytes: int = 0
    rx_errors: int = 0  # received and unusable: bad frames, unknown ids, wrong-layout or non-finite samples
    rx_dropped: int = 0  # known lost on the way (sequence gaps)
    tx_msgs: int = 0


class FcLink(Protocol):
    conn: str

    def start(self, loop: asyncio.AbstractEventLoop, events: FcEvents) -> None: ...

    def poll(self, wait_s: float = 0.0) -> None:
        """Dispatch everything that has arrived (busy-wait polling); a link whose input is
        moved by threads of its own (DDS) may first block up to `wait_s` for it."""

    def stream_requests(self, period_s: float) -> list[tuple[int, tuple[float, ...], str]]:
        """The commands that set the telemetry the runtime needs (attitude every `period_s`),
        as (command, params, what); raises ValueError when the link cannot give that rate."""

    def send_command(self, command: int, params: tuple[float, ...]) -> None: ...

    async def verify_streams(self, period_s: float) -> str | None:
        """After `stream_requests` were accepted: what is wrong with the attitude stream the
        flight controller reports (None: the ticks come every `period_s`, or it cannot say)."""

    async def prepare_companion_control(self) -> None:
        """Return when the flight controller may be asked for companion control (OFFBOARD)."""

    def send_motors(self, pwm: np.ndarray, t_us: int, recovery: bool) -> None:
        """The pulses (us, per motor) of the tick of the sample taken at `t_us` (FC clock)."""

    def keepalive(self) -> None:
        """Call often (every housekeeping pass); the link sends its keep-alive when due."""

    def stop_motors(self) -> None:
        """Stop commanding for good: nothing that keeps companion control alive goes out after this."""

    def send_vision(self, position: np.ndarray, quaternion: np.ndarray | None, t_us: int) -> None:
        """A mocap sample (NED m, quaternion w,x,y,z body to NED) captured at `t_us` (FC clock)."""

    def stats(self) -> FcLinkStats: ...

    def no_peer_hint(self) -> str:
        """What to check when nothing has been heard from the flight controller."""

    def close(self) -> None: ...
