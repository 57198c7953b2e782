"""PX4's offboard direct-actuator path, as the emulated autopilot's motor-command source on
the uXRCE-DDS link (docs/interfaces.md, "uXRCE-DDS semantics"); the MAVLink dialect's counterpart is
`firmware_bridge.bridge.MotorBridge`, and the autopilot drives either through the same
calls (`set_armed`, `set_companion_mode`, `state`, `outputs`, `handback_detail`).

PX4's rules, as this emulation keeps them:
- Freshness comes from OffboardControlMode only: the stream is alive while its newest
  sample is at most COM_OF_LOSS_T old (`loss_timeout_s`). A sample whose first true flag is
  not `direct_actuator` selects another offboard mode, which this emulation does not fly:
  counted (`other_modes`) and not a heartbeat.
- OFFBOARD may be entered only once the stream has been alive for `lead_s` (about 1 s).
- There is no staleness timeout on ActuatorMotors: a stalled motor stream with a live
  heartbeat holds the last command.
- Values: `control[i]` in [-1, 1]; NaN = motor off (the disarmed pulse). A motor whose bit
  is clear in `reversible_flags` takes values < 0 as NaN and maps [0, 1] onto
  [PWM_MAIN_MIN, PWM_MAIN_MAX]; a reversible one maps [-1, 1] linearly onto that range
  (`firmware_bridge.protocol.output_scale`). Pulses are clamped to the range.
- PX4 trusts its DDS bus: a value outside [-1, 1] is clamped, as PX4's output stage does
  (and counted, `out_of_range`); only a sample with fewer controls than motors is dropped
  (`rejected`). Guarding what goes out is the companion's job (its session watchdog).
Pure logic: every call takes the simulation time `now_s`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_bridge.protocol import BridgeState, output_scale

OFFBOARD_FLAGS = ("position", "velocity", "acceleration", "attitude", "body_rate", "thrust_and_torque",
                  "direct_actuator")


@dataclass(frozen=True)
class OutputRange:
    """PX4's output configuration of the motors (PWM_MAIN_MINn / MAXn / DISn, CA_R_REV)."""

    n_motors: int
    pwm_min_us: float
    pwm_max_us: float
    disarmed_us: float
    reversible: bool  # every motor's bit set in CA_R_REV (3D ESCs)


@dataclass
class OffboardCounters:
    heartbeats: int = 0
    other_modes: int = 0  # OffboardControlMode selecting another offboard mode
    motor_samples: int = 0
    rejected: int = 0  # malformed ActuatorMotors (fewer controls than motors)
    out_of_range: int = 0  # samples with a value outside [-1, 1] (clamped)
    reversible_mismatch: int = 0  # reversible_flags differing from CA_R_REV


class DirectActuatorOffboard:
    def __init__(self, outputs: OutputRange, loss_timeout_s: float = 1.0, lead_s: float = 1.0) -> None:
        self._range = outputs
        self.loss_timeout_s = loss_timeout_s
        self.lead_s = lead_s
        self._offset, self._scale = output_scale(outputs.reversible, outputs.pwm_min_us, outputs.pwm_max_us)
        self._armed = False
        self._selected = False
        self._last_heartbeat_s: float | None = None
        # the lead-in before OFFBOARD, on the lead clock (see offboard_control_mode)
        self._run_since: float | None = None  # the heartbeat's current unbroken run began
        self._run_last: float | None = None
        self._lead_ok = False
        self._pwm: np.ndarray | None = None  # the pulses of the newest ActuatorMotors
        self._handed_back = False
        self.stale_handbacks = 0
        self.counters = OffboardCounters()

    # -- inputs -----------------------------------------------------------------------------
    def offboard_control_mode(self, flags: dict[str, bool], now_s: float, lead_clock_s: float | None = None) -> None:
        """An OffboardControlMode sample received at `now_s`. The lead-in before OFFBOARD is
        timed on `lead_clock_s` when given (a lockstep simulator's wall clock while its
        simulation clock is frozen before the flight), else on `now_s`."""
        first = next((name for name in OFFBOARD_FLAGS if flags.get(name)), None)
        if first != "direct_actuator":
            self.counters.other_modes += 1
            return
        self.counters.heartbeats += 1
        clock = now_s if lead_clock_s is None else lead_clock_s
        if self._run_last is None or clock - self._run_last > self.loss_timeout_s + 1e-9:
            self._run_since = clock
        self._run_last = clock
        self._lead_ok = clock - self._run_since >= self.lead_s - 1e-9
        self._last_heartbeat_s = now_s

    def restart_lead_clock(self, now_s: float) -> None:
        """The lead clock becomes the simulation clock at `now_s` (a frozen simulator was released)."""
        if self._run_last is not None:
            self._run_since = now_s - (self._run_last - self._run_since)
            self._run_last = now_s

    def actuator_motors(self, control: list[float], reversible_flags: int, now_s: float) -> bool:
        """An ActuatorMotors sample received at `now_s`; False when rejected."""
        n = self._range.n_motors
        values = np.asarray(control[:n], dtype=np.float64)
        if len(control) < n:
            self.counters.rejected += 1
            return False
        finite = values[np.isfinite(values)]
        if finite.size and (finite.min() < -1.0 - 1e-6 or finite.max() > 1.0 + 1e-6):
            self.counters.out_of_range += 1
            values = np.where(np.isfinite(values), np.clip(values, -1.0, 1.0), values)
        own_mask = (1 << n) - 1 if self._range.reversible else 0
        if (reversible_flags & ((1 << n) - 1)) != own_mask:
            self.counters.reversible_mismatch += 1
        reversible = np.array([(reversible_flags >> i) & 1 for i in range(n)], bool)
        off = ~np.isfinite(values) | (~reversible & (values < 0.0))
        r = self._range
        # the mapping is PX4's for its own CA_R_REV: a motor the companion calls reversible on a
        # unidirectional output still maps [0, 1] from the minimum (the ESC decides the direction)
        pwm = np.clip(self._offset + np.where(off, 0.0, values) * self._scale, r.pwm_min_us, r.pwm_max_us)
        self._pwm = np.where(off, r.disarmed_us, pwm)
        self.counters.motor_samples += 1
        return True

    def set_armed(self, armed: bool, now_s: float) -> None:
        self._armed = armed
        if not armed:
            self._pwm = None

    def set_companion_mode(self, selected: bool, now_s: float) -> None:
        self._selected = selected
        self._handed_back = False
        if not selected:
            self._pwm = None

    # -- state ------------------------------------------------------------------------------
    def may_enter(self, now_s: float) -> bool:
        """OFFBOARD can be selected: the heartbeat is alive and has been for `lead_s`."""
        return self._alive(now_s) and self._lead_ok

    def state(self, now_s: float) -> BridgeState:
        if not self._armed:
            return BridgeState.DISARMED
        if not self._selected:
            return BridgeState.ARMED_FC_CONTROL
        if self._handed_back or not self._alive(now_s):
            if not self._handed_back:
                self._handed_back = True
                self.stale_handbacks += 1
            return BridgeState.HANDED_BACK_STALE
        return BridgeState.COMPANION_CONTROL

    def outputs(self, now_s: float) -> np.ndarray | None:
        """Pulses (us, per motor) to drive now, or None while the autopilot's own controller flies."""
        state = self.state(now_s)
        if state is BridgeState.DISARMED:
            return np.full(self._range.n_motors, float(self._range.disarmed_us))
        if state is BridgeState.COMPANION_CONTROL:
            # direct_actuator turns PX4's allocator off: until the first ActuatorMotors the motors are off
            return self._pwm.copy() if self._pwm is not None else np.full(self._range.n_motors,
                                                                           float(self._range.disarmed_us))
        return None

    def handback_detail(self, now_s: float) -> dict:
        """For the autopilot's `handback` event."""
        age = now_s - self._last_heartbeat_s if self._last_heartbeat_s is not None else math.inf
        return {"last_heartbeat_age_ms": round(1e3 * age) if math.isfinite(age) else None,
                "stale_handbacks": self.stale_handbacks}

    def _alive(self, now_s: float) -> bool:
        return self._last_heartbeat_s is not None and now_s - self._last_heartbeat_s <= self.loss_timeout_s + 1e-9
