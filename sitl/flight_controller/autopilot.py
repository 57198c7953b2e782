"""The emulated PX4 autopilot: arming, flight modes, command handling and acks, telemetry
streams, and the failsafe decisions around the motor-command bridge.

Pure logic: no socket, no clock. Every call takes the simulation time `now_s` (s, never
decreasing) and what the autopilot knows about the vehicle (`VehicleContext`), and
returns `Outputs`: the MAVLink messages to send (in order), flight-log events and text
lines. Message objects are built with a pymavlink `MAVLink` used only as a factory; the
caller packs them for its link.

Rules (docs/interfaces.md, "SITL failsafe"; PX4 behaviour where the doc is silent):

- Arming (MAV_CMD_COMPONENT_ARM_DISARM, param1 1/0) is idempotent. Disarming in the air is
  refused (TEMPORARILY_REJECTED, as PX4's commander) unless param2 = 21196 (forced).
  Arming in AUTO.LAND is refused: select another mode first.
- Flight modes (MAV_CMD_DO_SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED): OFFBOARD
  selects companion control on the bridge; any other selection ends it. POSCTL and
  AUTO.LOITER hold position, AUTO.LAND descends; other PX4 modes are TEMPORARILY_REJECTED.
- When the bridge hands back (stale command stream) the autopilot switches to
  AUTO.LOITER (failsafe), then to AUTO.LAND after `land_after_s`, or at once when the
  horizontal position estimate is lost. In AUTO.LAND it disarms on touchdown.
- A position-holding mode in the air without a horizontal position estimate lands (PX4's
  position-loss failsafe).
- Arming, disarming and mode changes are announced with a STATUSTEXT where PX4 has one,
  and with a HEARTBEAT at once (not only at the next 1 Hz beat).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import NamedTuple

import numpy as np

from firmware_bridge.bridge import MotorBridge
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import MSG_ID_BRIDGE_STATUS, BridgeState, make_mavlink
from sitl.flight_controller import px4
from sitl.flight_controller.offboard import DirectActuatorOffboard
from sitl.flight_controller.streams import StreamSchedule

MSG_ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
MSG_ID_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
MSG_ID_ATTITUDE_QUATERNION = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
MSG_ID_EXTENDED_SYS_STATE = mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
MSG_ID_AUTOPILOT_VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
MSG_ID_MESSAGE_INTERVAL = mavlink.MAVLINK_MSG_ID_MESSAGE_INTERVAL
ATTITUDE_STREAMS = (MSG_ID_ATTITUDE, MSG_ID_ATTITUDE_QUATERNION)

# Streams and their default intervals (us), in the order they go out when due together
# (the quaternion before ATTITUDE: a companion ticking on ATTITUDE then has both).
DEFAULT_STREAM_INTERVALS_US: dict[int, int] = {
    MSG_ID_ATTITUDE_QUATERNION: 10_000,
    MSG_ID_ATTITUDE: 10_000,
    MSG_ID_BRIDGE_STATUS: 50_000,
    MSG_ID_HEARTBEAT: 1_000_000,
    MSG_ID_SYS_STATUS: 1_000_000,
    MSG_ID_EXTENDED_SYS_STATE: 1_000_000,
}
# Messages MAV_CMD_REQUEST_MESSAGE can ask for (besides the attitude streams, which carry a sample).
_REQUESTABLE = (MSG_ID_HEARTBEAT, MSG_ID_SYS_STATUS, MSG_ID_EXTENDED_SYS_STATE, MSG_ID_BRIDGE_STATUS,
                MSG_ID_AUTOPILOT_VERSION)

BATTERY_VOLTAGE_MV = 16_000  # SYS_STATUS.voltage_battery: a 4S pack at nominal voltage
_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)
STATUSTEXT_MAX_CHARS = 50
TIME_EPS_S = 1e-9  # simulation instants are whole microseconds; differences of their floats are not


class FlightTask(Enum):
    """What the autopilot's own controller must do with the motors right now."""

    NONE = "none"  # disarmed, or the companion drives the motors through the bridge
    IDLE = "idle"  # armed on the ground: motors at idle
    HOLD = "hold"  # hold position (and altitude, heading)
    LAND = "land"  # descend to touchdown


class VehicleContext(NamedTuple):  # a NamedTuple: one is built per simulation instant
    """What the autopilot knows about the vehicle when it decides (land detector, EKF)."""

    landed: bool  # on the ground
    position_valid: bool  # the EKF has a horizontal position (fresh vision, or the boot fix)


@dataclass(frozen=True)
class Event:
    """A flight-log /event record."""

    kind: str
    detail: dict


@dataclass
class Outputs:
    """What one autopilot call produced."""

    messages: list = field(default_factory=list)  # MAVLink messages to send, in order
    events: list[Event] = field(default_factory=list)
    texts: list[tuple[int, str]] = field(default_factory=list)  # (MAV_SEVERITY, text) for the /log channel


@dataclass
class RxCounters:
    """Received messages the flight controller dropped, by reason (cumulative)."""

    nonfinite: int = 0  # a field that must be finite is NaN or infinite
    not_for_us: int = 0  # a command addressed to another system or component
    ignored: int = 0  # a valid message the SITL does not act on


# What the autopilot does when companion control is lost (PX4's COM_OBL_RC_ACT, as emulated):
# hold (position, altitude, stabilized, hold: AUTO.LOITER, landing after land_after_s),
# land (also for return: the emulation has no home to return to), terminate (motors off).
LOSS_ACTIONS = {0: "hold", 1: "hold", 2: "hold", 3: "land", 4: "land", 5: "hold", 6: "terminate", 7: "terminate"}


class Autopilot:
    def __init__(self, n_rotors: int, bridge: MotorBridge | DirectActuatorOffboard, *, armed: bool,
                 land_after_s: float, stream_grid_us: int, min_interval_us: int, counters: RxCounters,
                 stream_intervals_us: dict[int, int] | None = None, loss_action: str = "hold",
                 firmware_version: tuple[int, int, int] = px4.FIRMWARE_VERSION) -> None:
        """`bridge`: where companion commands come from (the MAVLink dialect's bridge, or PX4's
        DDS offboard path). `armed`: the state at boot (an airborne start is armed, flying in
        AUTO.LOITER). `stream_grid_us`, `min_interval_us`: see `StreamSchedule`
        (`stream_intervals_us`: the streams and their default intervals). `counters` is shared
        with the message router, which counts what never reaches the autopilot. `loss_action`:
        one of LOSS_ACTIONS' values. `firmware_version`: what AUTOPILOT_VERSION reports."""
        if loss_action not in set(LOSS_ACTIONS.values()):
            raise ValueError(f"loss_action must be one of {sorted(set(LOSS_ACTIONS.values()))}, not {loss_action!r}")
        self._mav = make_mavlink(srcSystem=px4.SYSTEM_ID, srcComponent=px4.COMPONENT_ID)
        self._n_rotors = n_rotors
        self.bridge = bridge
        self.armed = armed
        self.mode = px4.AUTO_LOITER
        self.land_after_s = land_after_s
        self.streams = StreamSchedule(stream_intervals_us or DEFAULT_STREAM_INTERVALS_US, stream_grid_us,
                                      min_interval_us)
        self.loss_action = loss_action
        self.firmware_version = firmware_version
        self.counters = counters
        self.mode_selected = False  # a client has selected a flight mode since boot
        self._failsafe_since_s: float | None = None  # failsafe loiter started (s)
        bridge.set_armed(armed, 0.0)

    # -- state ------------------------------------------------------------------------

    def companion_session(self, now_s: float) -> bool:
        """Armed in OFFBOARD with the bridge not handed back: the companion has (or is about to take) the motors."""
        return (self.armed and self.mode is px4.OFFBOARD
                and self.bridge.state(now_s) is not BridgeState.HANDED_BACK_STALE)

    def flight_task(self, now_s: float, ctx: VehicleContext) -> FlightTask:
        """What the autopilot's own controller must do at `now_s`."""
        if self.bridge.state(now_s) in (BridgeState.DISARMED, BridgeState.COMPANION_CONTROL):
            return FlightTask.NONE
        if self.mode is px4.AUTO_LAND:
            return FlightTask.LAND
        return FlightTask.IDLE if ctx.landed else FlightTask.HOLD

    # -- inputs -------------------------------------------------------------------------

    def command(self, msg: mavlink.MAVLink_message, now_s: float, ctx: VehicleContext) -> Outputs:
        """Handle a COMMAND_LONG or COMMAND_INT: every command addressed to us gets a COMMAND_ACK."""
        return self.vehicle_command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4),
                                    msg.target_system, msg.target_component, msg.get_srcSystem(),
                                    msg.get_srcComponent(), now_s, ctx)

    def vehicle_command(self, command: int, params: tuple[float, float, float, float], target_system: int,
                        target_component: int, source_system: int, source_component: int, now_s: float,
                        ctx: VehicleContext) -> Outputs:
        """A command as PX4 takes it on any link (MAVLink COMMAND_LONG, DDS vehicle_command):
        every command addressed to us gets an acknowledgement (a COMMAND_ACK, first in
        `messages`), its result MAV_RESULT (= vehicle_command_ack's)."""
        out = Outputs()
        if target_system not in (0, px4.SYSTEM_ID) or target_component not in (0, px4.COMPONENT_ID):
            self.counters.not_for_us += 1
            return out
        handler = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink.MAV_CMD_DO_SET_MODE: self._set_mode_command,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
        }.get(command)
        follow_up: list = []
        before = (self.armed, self.mode)
        if handler is None:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        else:
            result = handler(params, now_s, ctx, out, follow_up)
        out.messages.insert(0, self._mav.command_ack_encode(command, result, 0, 0, source_system, source_component))
        out.messages += follow_up
        self._announce_change(before, now_s, ctx, out)
        return out

    def update(self, now_s: float, ctx: VehicleContext) -> Outputs:
        """Failsafe decisions at `now_s`; call at every simulation step boundary."""
        out = Outputs()
        if self.armed and self.mode is px4.OFFBOARD and self.bridge.state(now_s) is not BridgeState.HANDED_BACK_STALE:
            return out  # the companion flies and its stream is fresh: nothing to decide (every lockstep step)
        before = (self.armed, self.mode)
        if self.armed and self.mode is px4.OFFBOARD and self.bridge.state(now_s) is BridgeState.HANDED_BACK_STALE:
            out.events.append(Event("handback", self.bridge.handback_detail(now_s)))
            if self.loss_action == "terminate":
                self._select(px4.AUTO_LOITER, now_s, "failsafe", out)
                self._disarm(now_s, "termination", out)
                self._say(out, mavlink.MAV_SEVERITY_EMERGENCY, "Failsafe: companion stream lost, terminating")
                out.events.append(Event("failsafe", {"action": "terminate", "reason": "command stream lost"}))
            elif self.loss_action == "land":
                self._failsafe_land(now_s, "command stream lost", "Failsafe: companion stream lost, landing", out)
            else:
                self._select(px4.AUTO_LOITER, now_s, "failsafe", out)
                self._failsafe_since_s = now_s
                self._say(out, mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: companion stream lost, holding position")
                out.events.append(Event("failsafe", {"action": "loiter", "reason": "command stream lost"}))
        if self.armed and self.mode in (px4.AUTO_LOITER, px4.POSCTL) and not ctx.position_valid and not ctx.landed:
            self._failsafe_land(now_s, "no position estimate", "Failsafe: no vision position, landing", out)
        elif (self.armed and self.mode is px4.AUTO_LOITER and self._failsafe_since_s is not None
              and now_s - self._failsafe_since_s >= self.land_after_s - TIME_EPS_S):
            self._failsafe_land(now_s, "loiter time-out", "Failsafe: position hold time-out, landing", out)
        if self.armed and self.mode is px4.AUTO_LAND and ctx.landed:
            self._disarm(now_s, "touchdown", out)
            self._say(out, mavlink.MAV_SEVERITY_INFO, "Landing detected, disarmed")
        self._announce_change(before, now_s, ctx, out)
        return out

    # -- telemetry ------------------------------------------------------------------------

    def telemetry(self, msg_id: int, now_s: float, ctx: VehicleContext) -> mavlink.MAVLink_message:
        """The current HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, BRIDGE_STATUS or AUTOPILOT_VERSION."""
        m = self._mav
        if msg_id == MSG_ID_HEARTBEAT:
            status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
            return m.heartbeat_encode(px4.mav_type(self._n_rotors), mavlink.MAV_AUTOPILOT_PX4,
                                      px4.base_mode(self.mode, self.armed), self.mode.custom_mode, status)
        if msg_id == MSG_ID_SYS_STATUS:
            return m.sys_status_encode(_SENSORS, _SENSORS, _SENSORS, 0, BATTERY_VOLTAGE_MV, -1, -1, 0, 0, 0, 0, 0, 0)
        if msg_id == MSG_ID_EXTENDED_SYS_STATE:
            landed = mavlink.MAV_LANDED_STATE_ON_GROUND if ctx.landed else mavlink.MAV_LANDED_STATE_IN_AIR
            return m.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)
        if msg_id == MSG_ID_BRIDGE_STATUS:
            return self.bridge.status_message(m, now_s)
        if msg_id == MSG_ID_AUTOPILOT_VERSION:
            version = px4.flight_sw_version(self.firmware_version)
            return m.autopilot_version_encode(px4.CAPABILITIES, version, version, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                              0, 0, 0)
        raise ValueError(f"no telemetry message {msg_id}")

    def attitude_message(self, msg_id: int, t_us: int, quaternion: np.ndarray, euler: np.ndarray,
                         body_rates: np.ndarray) -> mavlink.MAVLink_message:
        """ATTITUDE or ATTITUDE_QUATERNION of one attitude sample taken at `t_us` (whole ms).

        `quaternion` w, x, y, z body -> NED; `euler` Z-Y-X roll, pitch, yaw (rad);
        `body_rates` FRD (rad/s)."""
        rates = body_rates.tolist()
        if msg_id == MSG_ID_ATTITUDE:
            return self._mav.attitude_encode(t_us // 1000, *euler.tolist(), *rates)
        return self._mav.attitude_quaternion_encode(t_us // 1000, *quaternion.tolist(), *rates)

    # -- commands -------------------------------------------------------------------------

    def _arm_disarm(self, params, now_s: float, ctx: VehicleContext, out: Outputs, follow_up: list) -> int:
        if not math.isfinite(params[0]):  # param2 may be NaN (unused: not forced), as MAVSDK sends it
            self.counters.nonfinite += 1
            return mavlink.MAV_RESULT_DENIED
        arm = round(params[0])
        if arm == 1:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            if self.mode is px4.AUTO_LAND:
                self._say(out, mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: switch out of Land mode first")
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self.armed = True
            self.bridge.set_armed(True, now_s)
            out.events.append(Event("arming", {"armed": True, "reason": "command"}))
            self._say(out, mavlink.MAV_SEVERITY_INFO, "Armed by external command")
            return mavlink.MAV_RESULT_ACCEPTED
        if arm != 0:
            return mavlink.MAV_RESULT_DENIED
        if not self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        forced = math.isfinite(params[1]) and round(params[1]) == px4.DISARM_FORCE_MAGIC
        if not ctx.landed and not forced:
            self._say(out, mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        self._disarm(now_s, "forced" if forced and not ctx.landed else "command", out)
        self._say(out, mavlink.MAV_SEVERITY_INFO, "Disarmed by external command")
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_mode_command(self, params, now_s: float, ctx: VehicleContext, out: Outputs, follow_up: list) -> int:
        if not math.isfinite(params[0]) or not math.isfinite(params[1]):
            self.counters.nonfinite += 1
            return mavlink.MAV_RESULT_DENIED
        if not round(params[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_DENIED
        main = round(params[1])
        sub = round(params[2]) if main == px4.MAIN_AUTO and math.isfinite(params[2]) else 0
        mode = px4.EMULATED_MODES.get((main, sub))
        if mode is None:
            self._say(out, mavlink.MAV_SEVERITY_WARNING, f"Mode {main}.{sub} not available in this SITL")
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if mode is px4.OFFBOARD and not self.bridge.may_enter(now_s):
            self._say(out, mavlink.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        self._failsafe_since_s = None  # an operator's selection ends the failsafe
        self.mode_selected = True
        if mode is not self.mode:
            self._select(mode, now_s, "command", out)
        return mavlink.MAV_RESULT_ACCEPTED

    def _set_message_interval(self, params, now_s: float, ctx: VehicleContext, out: Outputs, follow_up: list) -> int:
        if not math.isfinite(params[0]) or not math.isfinite(params[1]):
            self.counters.nonfinite += 1
            return mavlink.MAV_RESULT_DENIED
        msg_id, interval = round(params[0]), round(params[1])
        if msg_id not in self.streams or interval < -1:
            return mavlink.MAV_RESULT_FAILED
        self.streams.set_interval(msg_id, interval, round(now_s * 1e6))
        return mavlink.MAV_RESULT_ACCEPTED

    def _request_message(self, params, now_s: float, ctx: VehicleContext, out: Outputs, follow_up: list) -> int:
        if not math.isfinite(params[0]):
            self.counters.nonfinite += 1
            return mavlink.MAV_RESULT_DENIED
        msg_id = round(params[0])
        if msg_id == MSG_ID_MESSAGE_INTERVAL and math.isfinite(params[1]):
            asked = round(params[1])
            interval = (self.streams.interval_us(asked) or -1) if asked in self.streams else 0
            follow_up.append(self._mav.message_interval_encode(asked, interval))
            return mavlink.MAV_RESULT_ACCEPTED
        if msg_id not in _REQUESTABLE:
            return mavlink.MAV_RESULT_DENIED
        follow_up.append(self.telemetry(msg_id, now_s, ctx))
        return mavlink.MAV_RESULT_ACCEPTED

    # -- transitions ------------------------------------------------------------------------

    def _select(self, mode: px4.Px4Mode, now_s: float, reason: str, out: Outputs) -> None:
        self.mode = mode
        self.bridge.set_companion_mode(mode is px4.OFFBOARD, now_s)
        out.events.append(Event("mode_change", {"mode": mode.name, "custom_mode": mode.custom_mode, "reason": reason}))

    def _failsafe_land(self, now_s: float, reason: str, text: str, out: Outputs) -> None:
        self._select(px4.AUTO_LAND, now_s, "failsafe", out)
        self._failsafe_since_s = None
        self._say(out, mavlink.MAV_SEVERITY_CRITICAL, text)
        out.events.append(Event("failsafe", {"action": "land", "reason": reason}))

    def _disarm(self, now_s: float, reason: str, out: Outputs) -> None:
        self.armed = False
        self.bridge.set_armed(False, now_s)
        self._failsafe_since_s = None
        out.events.append(Event("arming", {"armed": False, "reason": reason}))

    def _announce_change(self, before: tuple[bool, px4.Px4Mode], now_s: float, ctx: VehicleContext,
                         out: Outputs) -> None:
        """A HEARTBEAT at once after arming or a mode change, so clients need not wait up
        to a second for the 1 Hz stream to show it."""
        if (self.armed, self.mode) != before:
            out.messages.append(self.telemetry(MSG_ID_HEARTBEAT, now_s, ctx))

    def _say(self, out: Outputs, severity: int, text: str) -> None:
        """A STATUSTEXT (truncated to MAVLink's 50 characters) and the same line for the log."""
        out.messages.append(self._mav.statustext_encode(severity, text[:STATUSTEXT_MAX_CHARS].encode()))
        out.texts.append((severity, text))
