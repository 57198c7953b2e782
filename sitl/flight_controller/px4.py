"""What identifies a PX4 flight controller on MAVLink: ids, vehicle type, the flight modes
the SITL emulates, base-mode flags, version and capabilities.

The custom-mode encoding is `companion.links.px4_modes` (the companion decodes the same);
`base_mode` carries MAV_MODE_FLAG_CUSTOM_MODE_ENABLED always,
SAFETY_ARMED when armed, and the AUTO/GUIDED/STABILIZE/MANUAL_INPUT flags PX4's mavlink
module derives from the navigation state (`get_mavlink_navigation_mode`). The SITL emulates
the modes in `EMULATED_MODES`; docs/interfaces.md lists the encoding.
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.links.px4_modes import (MAIN_AUTO, MAIN_MANUAL, MAIN_OFFBOARD, MAIN_POSCTL,  # noqa: F401 (used as px4.*)
                                       NAV_STATE_AUTO_LAND, NAV_STATE_AUTO_LOITER, NAV_STATE_OFFBOARD,
                                       NAV_STATE_POSCTL, SUB_AUTO_LAND, SUB_AUTO_LOITER, custom_mode)
from firmware_bridge.generated import ehgo_bridge as mavlink

SYSTEM_ID = 1
COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1

_AUTO_FLAGS = (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
               | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED)
_MANUAL_POSITION_FLAGS = (mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
                          | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED)


@dataclass(frozen=True)
class Px4Mode:
    """A PX4 flight mode: main mode and (for AUTO) sub mode."""

    main: int
    sub: int
    name: str
    base_flags: int  # MAV_MODE_FLAGs besides CUSTOM_MODE_ENABLED and SAFETY_ARMED
    nav_state: int  # vehicle_status.nav_state (uORB / DDS)

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode in PX4's encoding."""
        return custom_mode(self.main, self.sub)


POSCTL = Px4Mode(MAIN_POSCTL, 0, "POSCTL", _MANUAL_POSITION_FLAGS, NAV_STATE_POSCTL)
OFFBOARD = Px4Mode(MAIN_OFFBOARD, 0, "OFFBOARD", _AUTO_FLAGS, NAV_STATE_OFFBOARD)
AUTO_LOITER = Px4Mode(MAIN_AUTO, SUB_AUTO_LOITER, "AUTO.LOITER", _AUTO_FLAGS, NAV_STATE_AUTO_LOITER)
AUTO_LAND = Px4Mode(MAIN_AUTO, SUB_AUTO_LAND, "AUTO.LAND", _AUTO_FLAGS, NAV_STATE_AUTO_LAND)

EMULATED_MODES: dict[tuple[int, int], Px4Mode] = {(m.main, m.sub): m for m in (POSCTL, OFFBOARD, AUTO_LOITER, AUTO_LAND)}


def base_mode(mode: Px4Mode, armed: bool) -> int:
    """HEARTBEAT.base_mode for `mode`."""
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mode.base_flags
    return flags | mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else flags


_MAV_TYPE_BY_ROTORS = {4: mavlink.MAV_TYPE_QUADROTOR, 6: mavlink.MAV_TYPE_HEXAROTOR, 8: mavlink.MAV_TYPE_OCTOROTOR}


def mav_type(n_rotors: int) -> int:
    """HEARTBEAT.type for a multirotor with `n_rotors` rotors (GENERIC for counts MAVLink has no type for)."""
    return _MAV_TYPE_BY_ROTORS.get(n_rotors, mavlink.MAV_TYPE_GENERIC)


# AUTOPILOT_VERSION: the capability bits PX4 reports, except FTP (the SITL has no MAVLink
# FTP server, and a client seeing the bit would wait for component metadata over it).
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
# the MAVLink bridge firmware's (reported as an official release, PX4's (major, minor, patch,
# type) packing); a SITL emulating a release's DDS interface reports that release
FIRMWARE_VERSION = (1, 15, 4)


def firmware_version(release: str | None) -> tuple[int, int, int]:
    """The version reported for `release` ("1.16": 1.16.0), or the bridge firmware's."""
    if release is None:
        return FIRMWARE_VERSION
    major, minor = (int(x) for x in release.split("."))
    return major, minor, 0


def flight_sw_version(version: tuple[int, int, int] = FIRMWARE_VERSION) -> int:
    """AUTOPILOT_VERSION.flight_sw_version: major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE."""
    major, minor, patch = version
    return (major << 24) | (minor << 16) | (patch << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL


DISARM_FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm in the air
