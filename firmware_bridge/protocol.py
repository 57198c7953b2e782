"""The bridge's MAVLink 2 dialect and typed helpers for its two messages.

The dialect (`ehgo_bridge.xml`, generated into `firmware_bridge.generated.ehgo_bridge`)
includes common.xml, so one `MAVLink` object from `make_mavlink` packs and parses
HEARTBEAT, ATTITUDE, COMMAND_LONG, ... as well as:

- MOTOR_COMMAND (id 53000, companion -> flight controller): `MotorCommand`;
- BRIDGE_STATUS (id 53001, flight controller -> companion): `BridgeStatus`.

Field meanings and units are in the XML and in docs/bridge-protocol.md. Arrays are
always the wire's 12 channels (`MAX_MOTORS`); channels `count`..11 are unused.

Normalized setpoints follow PX4's actuator_motors convention (`pwm_from_setpoint`):
a reversible motor maps [-1, 1] onto [pwm_min, pwm_max] with 0 at the centre; a
unidirectional motor maps [0, 1] onto [pwm_min, pwm_max].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import IO

import numpy as np

from firmware_bridge.generated import ehgo_bridge as dialect

MAX_MOTORS = 12  # channels per message (PX4 actuator_motors NUM_CONTROLS)
MSG_ID_MOTOR_COMMAND: int = dialect.MAVLINK_MSG_ID_MOTOR_COMMAND
MSG_ID_BRIDGE_STATUS: int = dialect.MAVLINK_MSG_ID_BRIDGE_STATUS
UINT16_MAX = 0xFFFF
UINT32_MAX = 0xFFFF_FFFF
UINT64_MAX = 0xFFFF_FFFF_FFFF_FFFF
AGE_NONE_MS = UINT32_MAX  # BRIDGE_STATUS.last_command_age_ms when no command was accepted


class BridgeState(IntEnum):
    """BRIDGE_STATUS.state (enum EHGO_BRIDGE_STATE)."""

    DISARMED = dialect.EHGO_BRIDGE_STATE_DISARMED
    ARMED_FC_CONTROL = dialect.EHGO_BRIDGE_STATE_ARMED_FC_CONTROL
    COMPANION_CONTROL = dialect.EHGO_BRIDGE_STATE_COMPANION_CONTROL
    HANDED_BACK_STALE = dialect.EHGO_BRIDGE_STATE_HANDED_BACK_STALE


class MotorCommandFlags(IntFlag):
    """MOTOR_COMMAND.flags bits (enum EHGO_MOTOR_COMMAND_FLAGS)."""

    FAILURE_RECOVERY = dialect.EHGO_MOTOR_COMMAND_FLAGS_FAILURE_RECOVERY


DEFINED_COMMAND_FLAGS = int(MotorCommandFlags.FAILURE_RECOVERY)  # every bit a bridge accepts


def make_mavlink(file: IO[bytes] | None = None, *, srcSystem: int, srcComponent: int) -> dialect.MAVLink:
    """A MAVLink 2 protocol object of the bridge dialect (all of common.xml plus the bridge messages).

    `file` is what `mav.send(msg)` writes the packed bytes to (anything with `write(bytes)`);
    None when the caller packs with `msg.pack(mav)` and owns the transport. Note that only
    `send` advances `mav.seq`. The parser is set to robust parsing: a frame that fails its
    CRC (or any other check) comes out of `parse_buffer` as a BAD_DATA message
    (`get_msgId() == -1`) instead of raising and dropping the rest of the buffer.
    """
    mav = dialect.MAVLink(file, srcSystem=srcSystem, srcComponent=srcComponent)
    mav.robust_parsing = True
    return mav


def output_scale(reversible: bool, pwm_min_us: float, pwm_max_us: float) -> tuple[float, float]:
    """(offset, scale) of PX4's output mapping, `pwm = offset + scale * u`: a reversible
    motor maps u in [-1, 1] onto [pwm_min, pwm_max] around the centre, a unidirectional one
    u in [0, 1] from pwm_min. The one definition of that mapping: the bridge, the
    companion's commands and its flight log all use it (on lists where numpy would cost
    more than the arithmetic)."""
    if reversible:
        return 0.5 * (pwm_min_us + pwm_max_us), 0.5 * (pwm_max_us - pwm_min_us)
    return float(pwm_min_us), float(pwm_max_us - pwm_min_us)


def pwm_from_setpoint(setpoint: np.ndarray, pwm_min_us: float, pwm_max_us: float, reversible: bool) -> np.ndarray:
    """Pulse widths (us, unrounded, unclamped) for normalized setpoints (`output_scale`).
    Values outside the setpoint range map outside the limits."""
    offset, scale = output_scale(reversible, pwm_min_us, pwm_max_us)
    return offset + np.asarray(setpoint, dtype=np.float64) * scale


def setpoint_from_pwm(pwm_us: np.ndarray, pwm_min_us: float, pwm_max_us: float, reversible: bool) -> np.ndarray:
    """Normalized setpoints for pulse widths (us); the inverse of `pwm_from_setpoint`."""
    offset, scale = output_scale(reversible, pwm_min_us, pwm_max_us)
    return (np.asarray(pwm_us, dtype=np.float64) - offset) / scale


_NAN_PAD = [math.nan] * MAX_MOTORS
_ZERO_PAD = [0] * MAX_MOTORS


def motor_command_message(mav: dialect.MAVLink, target_system: int, target_component: int, seq: int,
                          time_usec: int, pwm_us: list[float], scale: tuple[float, float],
                          flags: int = 0) -> dialect.MAVLink_motor_command_message:
    """MOTOR_COMMAND for whole-microsecond pulses `pwm_us` (one per motor) with their
    normalized setpoints (`scale` = `output_scale(...)`), unused channels NaN / 0: what the
    companion sends every tick (plain lists: no numpy on the command path). The caller has
    checked the pulses (finite, in range)."""
    offset, factor = scale
    n = len(pwm_us)
    setpoint = [(p - offset) / factor for p in pwm_us] + _NAN_PAD[n:]
    pulses = [int(p) for p in pwm_us] + _ZERO_PAD[n:]
    return mav.motor_command_encode(target_system, target_component, seq, time_usec, setpoint, pulses, n, flags)


def _check_int(name: str, value: int, hi: int) -> int:
    if isinstance(value, bool) or int(value) != value or not 0 <= value <= hi:
        raise ValueError(f"{name} must be an integer in [0, {hi}], got {value!r}")
    return int(value)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _expect(msg: dialect.MAVLink_message, msg_id: int, name: str) -> None:
    if msg.get_msgId() != msg_id:
        raise ValueError(f"expected {name} (id {msg_id}), got {msg.get_type()} (id {msg.get_msgId()})")


@dataclass(frozen=True, eq=False)
class MotorCommand:
    """One MOTOR_COMMAND, as on the wire: 12-channel arrays, `count` used.

    `setpoint` is float32 and `pwm` uint16 (read-only arrays), so what a sender builds is
    exactly what the receiver parses. Use `build` to make one from per-motor arrays.
    """

    target_system: int
    target_component: int
    seq: int
    time_usec: int  # us, the companion's timestamp of the attitude sample behind the command
    setpoint: np.ndarray  # (12,) float32, normalized; NaN on unused channels
    pwm: np.ndarray  # (12,) uint16, us; 0 = derive from setpoint / unused channel
    count: int
    flags: int

    @classmethod
    def build(cls, *, target_system: int, target_component: int, seq: int, time_usec: int,
              setpoint: np.ndarray, pwm: np.ndarray | None = None, flags: int = 0) -> "MotorCommand":
        """A command for `len(setpoint)` motors, unused channels padded with NaN / 0.

        `pwm` (us, integers, same length as `setpoint`) is optional: None or 0 on a
        channel means "derive the pulse from the setpoint". The bridge, not this helper,
        judges whether the values are acceptable (finite, in range).
        """
        sp = np.asarray(setpoint, dtype=np.float64).ravel()
        n = sp.shape[0]
        if not 1 <= n <= MAX_MOTORS:
            raise ValueError(f"setpoint must have 1..{MAX_MOTORS} entries, got {n}")
        pw = np.zeros(n) if pwm is None else np.asarray(pwm, dtype=np.float64).ravel()
        if pw.shape[0] != n:
            raise ValueError(f"pwm has {pw.shape[0]} entries, setpoint {n}")
        if not (np.all(np.isfinite(pw)) and np.all(pw == np.rint(pw)) and np.all((pw >= 0) & (pw <= UINT16_MAX))):
            raise ValueError(f"pwm must be whole microseconds in [0, {UINT16_MAX}], got {pw.tolist()}")
        sp12 = np.full(MAX_MOTORS, np.nan, dtype=np.float32)
        sp12[:n] = sp
        pw12 = np.zeros(MAX_MOTORS, dtype=np.uint16)
        pw12[:n] = pw
        return cls(
            target_system=_check_int("target_system", target_system, 0xFF),
            target_component=_check_int("target_component", target_component, 0xFF),
            seq=_check_int("seq", seq, UINT32_MAX),
            time_usec=_check_int("time_usec", time_usec, UINT64_MAX),
            setpoint=_frozen(sp12),
            pwm=_frozen(pw12),
            count=n,
            flags=_check_int("flags", flags, UINT16_MAX),
        )

    @classmethod
    def from_message(cls, msg: dialect.MAVLink_message) -> "MotorCommand":
        """The command carried by a parsed MOTOR_COMMAND (ValueError for any other message)."""
        _expect(msg, MSG_ID_MOTOR_COMMAND, "MOTOR_COMMAND")
        return cls(
            target_system=int(msg.target_system),
            target_component=int(msg.target_component),
            seq=int(msg.seq),
            time_usec=int(msg.time_usec),
            setpoint=_frozen(np.array(msg.setpoint, dtype=np.float32)),
            pwm=_frozen(np.array(msg.pwm, dtype=np.uint16)),
            count=int(msg.count),
            flags=int(msg.flags),
        )

    def encode(self, mav: dialect.MAVLink) -> dialect.MAVLink_motor_command_message:
        """The MOTOR_COMMAND message; send it with `mav.send(msg)` (or pack with `msg.pack(mav)`)."""
        return mav.motor_command_encode(
            self.target_system, self.target_component, self.seq, self.time_usec,
            [float(v) for v in self.setpoint], [int(v) for v in self.pwm], self.count, self.flags,
        )


@dataclass(frozen=True, eq=False)
class BridgeStatus:
    """Everything in BRIDGE_STATUS, field for field (see the XML for each field's meaning).

    Values are already in wire range (counters and the age saturate), so
    `BridgeStatus.from_message(status.encode(mav))`, after framing, gives back the same numbers.
    """

    time_usec: int  # us, flight-controller monotonic time of this status
    state: BridgeState
    armed: bool
    companion_mode: bool
    applied_pwm: np.ndarray  # (12,) uint16, us; 0 = not driven by the bridge
    applied_setpoint: np.ndarray  # (12,) float32; NaN where applied_pwm is the disarmed value or 0
    last_seq: int
    last_command_time_usec: int  # us, companion clock; 0 = none
    last_command_age_ms: int  # ms, AGE_NONE_MS = none
    last_command_flags: int
    accepted: int
    rejected_wrong_target: int
    rejected_malformed: int
    rejected_nonfinite: int
    rejected_not_armed: int
    rejected_not_in_mode: int
    rejected_out_of_order: int
    clamped: int
    stale_handbacks: int
    stale_timeout_ms: int  # ms
    n_motors: int
    reversible: bool
    pwm_min_us: int
    pwm_max_us: int
    disarmed_pwm_us: int

    @classmethod
    def from_message(cls, msg: dialect.MAVLink_message) -> "BridgeStatus":
        """The status carried by a parsed BRIDGE_STATUS (ValueError for any other message)."""
        _expect(msg, MSG_ID_BRIDGE_STATUS, "BRIDGE_STATUS")
        return cls(
            time_usec=int(msg.time_usec),
            state=BridgeState(msg.state),
            armed=bool(msg.armed),
            companion_mode=bool(msg.companion_mode),
            applied_pwm=_frozen(np.array(msg.applied_pwm, dtype=np.uint16)),
            applied_setpoint=_frozen(np.array(msg.applied_setpoint, dtype=np.float32)),
            last_seq=int(msg.last_seq),
            last_command_time_usec=int(msg.last_command_time_usec),
            last_command_age_ms=int(msg.last_command_age_ms),
            last_command_flags=int(msg.last_command_flags),
            accepted=int(msg.accepted),
            rejected_wrong_target=int(msg.rejected_wrong_target),
            rejected_malformed=int(msg.rejected_malformed),
            rejected_nonfinite=int(msg.rejected_nonfinite),
            rejected_not_armed=int(msg.rejected_not_armed),
            rejected_not_in_mode=int(msg.rejected_not_in_mode),
            rejected_out_of_order=int(msg.rejected_out_of_order),
            clamped=int(msg.clamped),
            stale_handbacks=int(msg.stale_handbacks),
            stale_timeout_ms=int(msg.stale_timeout_ms),
            n_motors=int(msg.n_motors),
            reversible=bool(msg.reversible),
            pwm_min_us=int(msg.pwm_min_us),
            pwm_max_us=int(msg.pwm_max_us),
            disarmed_pwm_us=int(msg.disarmed_pwm_us),
        )

    def encode(self, mav: dialect.MAVLink) -> dialect.MAVLink_bridge_status_message:
        """The BRIDGE_STATUS message; send it with `mav.send(msg)` (or pack with `msg.pack(mav)`)."""
        return mav.bridge_status_encode(
            time_usec=self.time_usec,
            state=int(self.state),
            armed=int(self.armed),
            companion_mode=int(self.companion_mode),
            applied_pwm=[int(v) for v in self.applied_pwm],
            applied_setpoint=[float(v) for v in self.applied_setpoint],
            last_seq=self.last_seq,
            last_command_time_usec=self.last_command_time_usec,
            last_command_age_ms=self.last_command_age_ms,
            last_command_flags=self.last_command_flags,
            accepted=self.accepted,
            rejected_wrong_target=self.rejected_wrong_target,
            rejected_malformed=self.rejected_malformed,
            rejected_nonfinite=self.rejected_nonfinite,
            rejected_not_armed=self.rejected_not_armed,
            rejected_not_in_mode=self.rejected_not_in_mode,
            rejected_out_of_order=self.rejected_out_of_order,
            clamped=self.clamped,
            stale_handbacks=self.stale_handbacks,
            stale_timeout_ms=self.stale_timeout_ms,
            n_motors=self.n_motors,
            reversible=int(self.reversible),
            pwm_min_us=self.pwm_min_us,
            pwm_max_us=self.pwm_max_us,
            disarmed_pwm_us=self.disarmed_pwm_us,
        )
