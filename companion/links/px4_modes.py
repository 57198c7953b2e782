"""PX4's flight modes as MAVLink carries them (`px4_custom_mode.h`) and as vehicle_status
carries them (`nav_state`, uORB and DDS): the one encoding the companion and the SITL's PX4
emulation share.

HEARTBEAT.custom_mode packs the main mode in bits 16-23 and, for AUTO, the sub mode in
bits 24-31; MAV_CMD_DO_SET_MODE takes them as param2 (main) and param3 (sub) with
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in param1.
"""

from __future__ import annotations

# main modes: MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
# AUTO sub modes: TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6
SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION, SUB_AUTO_RTL, SUB_AUTO_LAND = 2, 3, 4, 5, 6


# vehicle_status.nav_state (VehicleStatus.msg NAVIGATION_STATE_*)
NAV_STATE_POSCTL, NAV_STATE_AUTO_LOITER, NAV_STATE_TERMINATION, NAV_STATE_OFFBOARD, NAV_STATE_AUTO_LAND = 2, 4, 13, 14, 18
_NAV_STATE_NAMES = {NAV_STATE_POSCTL: "POSCTL", NAV_STATE_AUTO_LOITER: "AUTO.LOITER",
                    NAV_STATE_TERMINATION: "TERMINATION", NAV_STATE_OFFBOARD: "OFFBOARD", NAV_STATE_AUTO_LAND: "AUTO.LAND"}


# PX4's uxrce_dds_client publishes every out topic (vehicle_attitude among them) at 100 Hz at most
DDS_OUT_TOPIC_MAX_HZ = 100.0


def nav_state_name(nav_state: int) -> str:
    """PX4's name of a vehicle_status.nav_state."""
    return _NAV_STATE_NAMES.get(nav_state, f"nav_state {nav_state}")


def custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of a main mode and (for AUTO) sub mode."""
    return (main << 16) | (sub << 24)


def main_mode(custom: int) -> int:
    """The main mode of a HEARTBEAT.custom_mode."""
    return (custom >> 16) & 0xFF


def sub_mode(custom: int) -> int:
    """The sub mode of a HEARTBEAT.custom_mode (0 outside AUTO)."""
    return (custom >> 24) & 0xFF
