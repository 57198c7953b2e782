"""Motor-command bridge between the companion computer and the flight controller.

PX4 has no stock MAVLink path for per-motor commands (docs/interfaces.md, "Motor paths"), so a small
flight-controller-side component accepts the companion's MOTOR_COMMAND messages and
applies them, handing control back to the flight controller when the stream goes stale.

- `firmware_bridge.protocol`: the MAVLink dialect (`ehgo_bridge.xml`, which includes
  common.xml) and typed helpers for MOTOR_COMMAND and BRIDGE_STATUS.
- `firmware_bridge.bridge`: the flight-controller-side logic (`MotorBridge`), pure: the
  caller passes the time and the messages.
- `firmware_bridge.generate`: regenerates `generated/ehgo_bridge.py` from the XML.

This package is a leaf: it imports nothing from `companion` or `sitl`. The protocol is
documented in docs/bridge-protocol.md.
"""

import os

# Before anything imports pymavlink (docs/interfaces.md, "MAVLINK20 before pymavlink"): without it pymavlink's mavutil builds
# MAVLink 1 parsers without the signing state.
os.environ.setdefault("MAVLINK20", "1")
