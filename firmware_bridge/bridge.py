"""The flight-controller side of the motor-command bridge, as pure logic.

`MotorBridge` holds no socket and reads no clock: the caller (the SITL flight controller,
or a test) passes every parsed MOTOR_COMMAND, the arming and mode changes, and the time
`now_s` (monotonic seconds, never decreasing) with each call. Times are kept internally
as whole microseconds, so the outcome depends only on the timeline of calls, not on float
rounding. The state machine and its reasons are in docs/bridge-protocol.md; in short:

- A *session* is a stretch during which the vehicle is armed and companion control is
  selected. It starts on the transition into (armed and selected), from either input.
- Commands are accepted only within a session, and each must pass the checks below.
  The first accepted command takes control (COMPANION_CONTROL); until then, the flight
  controller keeps control (ARMED_FC_CONTROL).
- If no command is accepted for more than `stale_timeout_s` (counted from the last
  accepted command, or from the start of the session while none has arrived), the
  bridge hands control back (HANDED_BACK_STALE) and stays handed back for the rest of the
  session: later commands are rejected until the session ends and a new one starts
  (companion control selected again, or disarm and re-arm). A link that flaps therefore
  cannot toggle control between the companion and the flight controller.
- Disarming ends the session and clears the command state (counters are kept: they
  count since the bridge was created).

Checks, in order; a rejected command counts once, under the first that fails:
wrong target (target_system/target_component are not this flight controller's),
malformed (count != n_motors, an undefined flag bit, an unused channel that is not
setpoint NaN / pwm 0), non-finite (a used channel's setpoint is NaN or infinite),
not armed, not in companion control (not selected, or handed back), out of order (seq
not greater than the last accepted seq of the session).

An accepted command's pulse per used channel is its `pwm` when non-zero, else its
setpoint mapped onto the PWM limits (`protocol.pwm_from_setpoint`, rounded to whole us);
then clamped to [pwm_min_us, pwm_max_us], each clamped channel counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real
from typing import NamedTuple

import numpy as np

from firmware_bridge.generated import ehgo_bridge as dialect
from firmware_bridge.protocol import (
    AGE_NONE_MS,
    DEFINED_COMMAND_FLAGS,
    MAX_MOTORS,
    MSG_ID_MOTOR_COMMAND,
    UINT32_MAX,
    BridgeState,
    BridgeStatus,
    MotorCommand,
    output_scale,
)

PWM_LIMIT_RANGE_US = (500, 2500)  # sane range for every configured pulse width (us)
STALE_TIMEOUT_RANGE_S = (0.001, 65.535)  # BRIDGE_STATUS.stale_timeout_ms is a uint16 in ms
UNIDIRECTIONAL_DISARMED_US = 1000  # default disarmed pulse of a unidirectional ESC


def _whole(name: str, value: float, lo: int, hi: int) -> None:
    if (isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value)
            or value != int(value) or not lo <= value <= hi):
        raise ValueError(f"{name} must be a whole number in [{lo}, {hi}], got {value!r}")


@dataclass(frozen=True)
class BridgeConfig:
    """Configuration of one bridge (the flight controller's outputs).

    n_motors: motors driven, 1..12 (channels 0..n_motors-1).
    pwm_min_us, pwm_max_us: output limits (us, whole numbers in [500, 2500], min < max);
        every applied pulse is clamped to them.
    reversible: 3D (bidirectional) ESCs, setpoint 0 = centre = stopped; otherwise
        unidirectional, setpoint 0 = pwm_min_us.
    stale_timeout_s: longest gap between accepted commands before handing back (s,
        1 ms .. 65.535 s; reported rounded to whole ms).
    disarmed_pwm_us: pulse output while disarmed (us). None: 1000 for unidirectional ESCs,
        the centre (pwm_min_us + pwm_max_us) // 2 for reversible ones. A unidirectional
        ESC's must not exceed pwm_min_us (it must not spin the motor); a reversible ESC's
        must lie within the limits.
    system_id, component_id: this flight controller's MAVLink ids; a command whose
        target_system/target_component differ is rejected (no broadcast).
    """

    n_motors: int
    pwm_min_us: int
    pwm_max_us: int
    reversible: bool
    stale_timeout_s: float = 0.1
    disarmed_pwm_us: int | None = None
    system_id: int = 1
    component_id: int = 1

    def __post_init__(self) -> None:
        _whole("n_motors", self.n_motors, 1, MAX_MOTORS)
        _whole("pwm_min_us", self.pwm_min_us, *PWM_LIMIT_RANGE_US)
        _whole("pwm_max_us", self.pwm_max_us, *PWM_LIMIT_RANGE_US)
        if self.pwm_max_us <= self.pwm_min_us:
            raise ValueError(f"pwm_max_us ({self.pwm_max_us}) must exceed pwm_min_us ({self.pwm_min_us})")
        lo, hi = STALE_TIMEOUT_RANGE_S
        if not (isinstance(self.stale_timeout_s, Real) and math.isfinite(self.stale_timeout_s)
                and lo <= self.stale_timeout_s <= hi):
            raise ValueError(f"stale_timeout_s must be in [{lo}, {hi}] s, got {self.stale_timeout_s!r}")
        if self.disarmed_pwm_us is not None:
            _whole("disarmed_pwm_us", self.disarmed_pwm_us, *PWM_LIMIT_RANGE_US)
        d = self.disarmed_us
        if self.reversible and not self.pwm_min_us <= d <= self.pwm_max_us:
            raise ValueError(f"disarmed pulse {d} us of a reversible ESC must lie within "
                             f"[{self.pwm_min_us}, {self.pwm_max_us}] us")
        if not self.reversible and d > self.pwm_min_us:
            hint = "" if self.disarmed_pwm_us is not None else " (the default): give disarmed_pwm_us"
            raise ValueError(f"disarmed pulse {d} us of a unidirectional ESC exceeds pwm_min_us "
                             f"({self.pwm_min_us} us){hint}")
        _whole("system_id", self.system_id, 1, 255)
        _whole("component_id", self.component_id, 1, 255)

    @property
    def disarmed_us(self) -> int:
        """The disarmed pulse (us), with the default resolved."""
        if self.disarmed_pwm_us is not None:
            return int(self.disarmed_pwm_us)
        if self.reversible:
            return (int(self.pwm_min_us) + int(self.pwm_max_us)) // 2
        return UNIDIRECTIONAL_DISARMED_US

    @property
    def stale_timeout_us(self) -> int:
        """`stale_timeout_s` in whole microseconds."""
        return round(self.stale_timeout_s * 1e6)


@dataclass
class _Counters:
    accepted: int = 0
    rejected_wrong_target: int = 0
    rejected_malformed: int = 0
    rejected_nonfinite: int = 0
    rejected_not_armed: int = 0
    rejected_not_in_mode: int = 0
    rejected_out_of_order: int = 0
    clamped: int = 0
    stale_handbacks: int = 0


class _Accepted(NamedTuple):  # a NamedTuple: one is built per accepted command
    """The last accepted command of the session, as applied."""

    seq: int
    time_usec: int  # the command's own timestamp (companion clock)
    flags: int
    received_us: int  # bridge time at acceptance
    pwm: np.ndarray  # (n_motors,) float64, whole us, clamped, read-only


class MotorBridge:
    """Flight-controller-side bridge logic (see the module docstring for the rules)."""

    def __init__(self, config: BridgeConfig) -> None:
        self._config = config
        self._counters = _Counters()
        self._now_us: int | None = None
        self._armed = False
        self._selected = False
        self._session_start_us: int | None = None  # None: no session
        self._handed_back = False
        self._last: _Accepted | None = None
        self._last_now_s: float | None = None  # the last time passed in, already checked
        # pwm = offset + scale * setpoint (protocol.output_scale), on lists in the hot paths
        self._pwm_offset, self._pwm_scale = output_scale(config.reversible, config.pwm_min_us, config.pwm_max_us)
        self._stale_timeout_ms = round(config.stale_timeout_s * 1000)

    @property
    def config(self) -> BridgeConfig:
        return self._config

    # -- inputs -------------------------------------------------------------------

    def set_armed(self, armed: bool, now_s: float) -> None:
        """The flight controller armed (True) or disarmed (False) at `now_s`."""
        self._advance(now_s)
        was = self._in_session
        self._armed = bool(armed)
        self._session_edge(was)

    def set_companion_mode(self, selected: bool, now_s: float) -> None:
        """Companion control was selected (True) or deselected (False) at `now_s` (by the FC/operator)."""
        self._advance(now_s)
        was = self._in_session
        self._selected = bool(selected)
        self._session_edge(was)

    def handle_message(self, msg: dialect.MAVLink_message, now_s: float) -> bool:
        """Process a parsed MOTOR_COMMAND received at `now_s`; True if accepted.

        Any other message type (including pymavlink's BAD_DATA) is a caller error:
        ValueError. Dispatch on `msg.get_msgId() == MSG_ID_MOTOR_COMMAND`.
        """
        if msg.get_msgId() != MSG_ID_MOTOR_COMMAND:
            raise ValueError(f"MotorBridge.handle_message takes MOTOR_COMMAND, got {msg.get_type()}")
        # straight from the parsed fields (lists of Python numbers): at a few channels,
        # building MotorCommand's arrays would cost more than the checks themselves
        return self._handle(msg.target_system, msg.target_component, msg.seq, msg.time_usec, msg.setpoint,
                            msg.pwm, msg.count, msg.flags, now_s)

    def handle_command(self, cmd: MotorCommand, now_s: float) -> bool:
        """Process one command received at `now_s`; True if accepted (and applied from now on)."""
        return self._handle(cmd.target_system, cmd.target_component, cmd.seq, cmd.time_usec, cmd.setpoint.tolist(),
                            cmd.pwm.tolist(), cmd.count, cmd.flags, now_s)

    def _handle(self, target_system: int, target_component: int, seq: int, time_usec: int, setpoint: list[float],
                pwm: list[int], count: int, flags: int, now_s: float) -> bool:
        self._advance(now_s)
        reason = self._rejection(target_system, target_component, seq, setpoint, pwm, count, flags)
        if reason is not None:
            setattr(self._counters, reason, getattr(self._counters, reason) + 1)
            return False
        self._apply(seq, time_usec, flags, setpoint, pwm)
        return True

    # -- outputs ------------------------------------------------------------------

    def outputs(self, now_s: float) -> np.ndarray | None:
        """Pulse widths to drive now (us, (n_motors,) float64 of whole numbers), or None.

        Disarmed: the disarmed pulse on every motor. COMPANION_CONTROL: the last accepted
        command. Otherwise (ARMED_FC_CONTROL, HANDED_BACK_STALE) None: the flight
        controller's own controller drives the motors.
        """
        state = self.state(now_s)
        if state is BridgeState.DISARMED:
            return np.full(self._config.n_motors, float(self._config.disarmed_us))
        if state is BridgeState.COMPANION_CONTROL:
            assert self._last is not None
            return self._last.pwm.copy()
        return None

    def state(self, now_s: float) -> BridgeState:
        """The bridge state at `now_s` (a stale stream is detected here, too)."""
        self._advance(now_s)
        if not self._armed:
            return BridgeState.DISARMED
        if not self._selected:
            return BridgeState.ARMED_FC_CONTROL
        if self._handed_back:
            return BridgeState.HANDED_BACK_STALE
        return BridgeState.ARMED_FC_CONTROL if self._last is None else BridgeState.COMPANION_CONTROL

    def status(self, now_s: float) -> BridgeStatus:
        """Everything BRIDGE_STATUS carries, at `now_s`."""
        cfg = self._config
        state = self.state(now_s)
        assert self._now_us is not None
        n = cfg.n_motors
        # built as lists (20 Hz in every simulated flight: numpy calls on 12 channels cost more)
        pwm, setpoint = [0] * MAX_MOTORS, [math.nan] * MAX_MOTORS
        if state is BridgeState.DISARMED:
            pwm[:n] = [cfg.disarmed_us] * n
        elif state is BridgeState.COMPANION_CONTROL:
            assert self._last is not None
            applied = self._last.pwm.tolist()
            offset, scale = self._pwm_offset, self._pwm_scale
            pwm[:n] = applied
            setpoint[:n] = [(p - offset) / scale for p in applied]
        last = self._last
        if last is None:
            age_ms = AGE_NONE_MS
        else:
            age_ms = min((self._now_us - last.received_us) // 1000, UINT32_MAX - 1)
        applied_pwm, applied_setpoint = np.array(pwm, dtype=np.uint16), np.array(setpoint, dtype=np.float32)
        applied_pwm.setflags(write=False)
        applied_setpoint.setflags(write=False)
        counters = vars(self._counters)
        if max(counters.values()) > UINT32_MAX:
            counters = {name: min(value, UINT32_MAX) for name, value in counters.items()}
        return BridgeStatus(
            time_usec=self._now_us,
            state=state,
            armed=self._armed,
            companion_mode=self._selected,
            applied_pwm=applied_pwm,
            applied_setpoint=applied_setpoint,
            last_seq=0 if last is None else last.seq,
            last_command_time_usec=0 if last is None else last.time_usec,
            last_command_age_ms=age_ms,
            last_command_flags=0 if last is None else last.flags,
            **counters,
            stale_timeout_ms=self._stale_timeout_ms,
            n_motors=n,
            reversible=cfg.reversible,
            pwm_min_us=int(cfg.pwm_min_us),
            pwm_max_us=int(cfg.pwm_max_us),
            disarmed_pwm_us=cfg.disarmed_us,
        )

    def may_enter(self, now_s: float) -> bool:
        """Companion control may be selected now: always (the bridge needs no lead-in)."""
        return True

    def handback_detail(self, now_s: float) -> dict:
        """What a flight controller logs when the bridge hands back."""
        st = self.status(now_s)
        return {"last_command_age_ms": st.last_command_age_ms, "stale_handbacks": st.stale_handbacks}

    def status_message(self, mav: dialect.MAVLink, now_s: float) -> dialect.MAVLink_bridge_status_message:
        """`status(now_s)` as a BRIDGE_STATUS message; send it with `mav.send(msg)`."""
        return self.status(now_s).encode(mav)

    # -- internals ----------------------------------------------------------------

    @property
    def _in_session(self) -> bool:
        return self._armed and self._selected

    def _advance(self, now_s: float) -> None:
        """Move the bridge's time to `now_s` and detect a stale stream."""
        if now_s == self._last_now_s and type(now_s) is float:
            return  # the same instant again (every call of a simulation step): nothing can change
        if not (isinstance(now_s, Real) and math.isfinite(now_s) and now_s >= 0.0):
            raise ValueError(f"now_s must be finite, non-negative seconds, got {now_s!r}")
        now_us = round(now_s * 1e6)
        if self._now_us is not None and now_us < self._now_us:
            raise ValueError(f"time went backwards: now_s {now_s} s after {self._now_us / 1e6} s")
        self._now_us = now_us
        self._last_now_s = float(now_s)
        if self._session_start_us is None or self._handed_back:
            return
        since_us = self._session_start_us if self._last is None else self._last.received_us
        if now_us - since_us > self._config.stale_timeout_us:
            self._handed_back = True
            self._counters.stale_handbacks += 1

    def _session_edge(self, was_in_session: bool) -> None:
        """Start or end the session after an input change (the command state resets either way)."""
        if was_in_session == self._in_session:
            return
        self._session_start_us = self._now_us if self._in_session else None
        self._handed_back = False
        self._last = None

    def _rejection(self, target_system: int, target_component: int, seq: int, setpoint: list[float],
                   pwm: list[int], count: int, flags: int) -> str | None:
        """The counter of the first check a command fails, or None if it is acceptable
        (`setpoint`, `pwm`: all MAX_MOTORS channels as Python numbers)."""
        cfg = self._config
        if target_system != cfg.system_id or target_component != cfg.component_id:
            return "rejected_wrong_target"
        n = cfg.n_motors
        if (count != n or flags & ~DEFINED_COMMAND_FLAGS
                or not all(map(math.isnan, setpoint[n:])) or any(pwm[n:])):
            return "rejected_malformed"
        if not all(map(math.isfinite, setpoint[:n])):
            return "rejected_nonfinite"
        if not self._armed:
            return "rejected_not_armed"
        if not self._selected or self._handed_back:
            return "rejected_not_in_mode"
        if self._last is not None and seq <= self._last.seq:
            return "rejected_out_of_order"
        return None

    def _apply(self, seq: int, time_usec: int, flags: int, setpoint: list[float], pwm: list[int]) -> None:
        cfg = self._config
        lo, hi = float(cfg.pwm_min_us), float(cfg.pwm_max_us)
        applied = []
        clamped = 0
        for u, given in zip(setpoint[:cfg.n_motors], pwm):
            # round() is round-half-even, as np.rint
            wanted = float(given) if given else float(round(self._pwm_offset + u * self._pwm_scale))
            v = min(max(wanted, lo), hi)
            clamped += v != wanted
            applied.append(v)
        self._counters.clamped += clamped
        self._counters.accepted += 1
        out = np.array(applied)
        out.setflags(write=False)
        assert self._now_us is not None
        self._last = _Accepted(seq, time_usec, flags, self._now_us, out)
