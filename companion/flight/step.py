"""One companion step: what every runner does with an attitude sample (pure; no clock, no
sockets, no logging).

The asyncio runtime (`companion.runtime.process`, a real flight or the two-process SITL)
and the in-process simulator (`sitl.inprocess`) each take the flight controller's
attitude sample and the newest motion-capture samples and call `CompanionStep.on_attitude`;
it runs the flight session's tick and says what the runner must do:

1. send `pwm` to the motors now (None: send nothing; `stopped`: the session has stopped
   commanding for good, `reason` says why; otherwise a dropped sample, `reason` too);
2. call `finish()` once the command is out (failure detection and the next reference:
   work that does not shape this command); it returns the phase to log;
3. forward vision to the flight controller when `vision_due` (`VISION_RATE_HZ` on the
   sample clock);
4. log the landing manoeuvre's `events`, the phase, and `log` (`FlightRecorder.record`).

The runner keeps what is its own: the wall clock (latency, compute time), the links, the
flight controller's modes, a simulator's truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.flight.plan import Phase
from companion.flight.session import FlightSession

VISION_RATE_HZ = 40.0  # mocap forwarded to the flight controller's own estimator (VISION_POSITION_ESTIMATE)


def vision_due(t: float, next_due: float | None) -> tuple[bool, float | None]:
    """Whether the attitude sample at t (s, sample clock) forwards vision, and when the next
    one is due: at VISION_RATE_HZ of the sample clock, in lockstep as in real time, on a
    1 / VISION_RATE_HZ grid restarted after a gap (so 100 Hz samples give 40 Hz, not
    every third sample's 33 Hz)."""
    if next_due is not None and t < next_due - 1e-9:
        return False, next_due
    late = next_due is None or t - next_due >= 1.0 / VISION_RATE_HZ
    return True, (t if late else next_due) + 1.0 / VISION_RATE_HZ


@dataclass
class TickRecord:
    """What the flight log records of a commanded tick (`FlightRecorder.record`)."""

    t: float  # sample time (s, flight-controller clock)
    position: np.ndarray  # the mocap position used (this tick's new sample, else the newest), NED m
    euler: np.ndarray  # the attitude sample (rad)
    quaternion: np.ndarray | None  # the same as w, x, y, z, when the flight controller sent it
    ref: np.ndarray  # (5, 3) the reference flown
    yaw: float  # its yaw (rad)
    mocap_age_s: float  # age of the newest mocap sample on the sample clock
    target: dict | None = None  # the `/target` message of a landing on a moving target


@dataclass
class StepResult:
    pwm: np.ndarray | None  # pulses (us) to send now; None: send nothing
    phase: Phase  # the session's phase after the tick (`CompanionStep.finish` may change it)
    recovery: bool = False  # the pulses are a failure mode's (the MOTOR_COMMAND recovery flag)
    vision_due: bool = False  # forward the newest mocap sample to the flight controller now
    reason: str | None = None  # why nothing is sent, when that is new this tick
    stopped: bool = False  # the session stopped commanding this tick, for good (phase FAILSAFE)
    events: list[tuple[float, str, dict]] = field(default_factory=list)  # (t s, kind, detail): the landing's steps
    log: TickRecord | None = None  # None when nothing is sent


class CompanionStep:
    """The per-sample work of the companion around its `FlightSession` (module docstring)."""

    def __init__(self, session: FlightSession) -> None:
        self.session = session
        self.t_ticked: float | None = None  # the newest sample time ticked (s)
        self._vision_t: float | None = None  # the sample time the next vision forwarding is due

    def begin(self, t: float, position: np.ndarray) -> None:
        """Take control at sample time t with the vehicle at `position` (NED, m)."""
        self.session.begin(t, position)

    def wants(self, t: float) -> bool:
        """Whether a sample at t (s) is ticked: newer than the last one ticked. (A runner asks
        before it takes the mocap samples, which a repeated sample must leave for the next.)"""
        return self.t_ticked is None or t > self.t_ticked

    def on_attitude(self, t: float, eta: np.ndarray, quaternion: np.ndarray | None, mocap: np.ndarray | None,
                    mocap_age_s: float, newest: np.ndarray | None = None, target: np.ndarray | None = None,
                    target_age_s: float = math.inf) -> StepResult | None:
        """One attitude sample at t (s, flight-controller clock): Euler angles `eta` (rad) and,
        when sent, the quaternion (w, x, y, z). `mocap`: the position (NED, m) of a mocap
        sample new since the last tick, or None; `mocap_age_s`: the age of the newest on
        the sample clock; `newest`: that sample's position (logged when there is no new
        one). `target`, `target_age_s`: the same for the body a landing lands on.

        None: nothing to do (a sample time that is not finite, or not newer than the last
        one ticked: a frozen SITL clock repeats its sample)."""
        session = self.session
        if not math.isfinite(t):
            session.dropped_samples += 1  # never a tick, never the clock
            return None
        if not self.wants(t):
            return None
        res = session.tick(t, mocap, eta, mocap_age_s, quaternion, target=target, target_age_s=target_age_s)
        self.t_ticked = t
        t0 = session.t_start
        events = [(t0 + tau, kind, detail) for tau, kind, detail in session.events]
        session.events.clear()
        due, self._vision_t = vision_due(t, self._vision_t)
        result = StepResult(res.pwm, session.phase, recovery=session.controller.mode != 0, vision_due=due,
                            reason=res.reason, stopped=res.pwm is None and not session.phase.commanding,
                            events=events)
        if res.pwm is not None:
            position = mocap if mocap is not None else newest
            result.log = TickRecord(t, position, eta, quaternion, res.ref, res.yaw, mocap_age_s,
                                    session.landing.log_message(t) if session.landing is not None else None)
        return result

    def finish(self) -> Phase:
        """The work of the tick that does not shape its command (`FlightSession.finish_tick`):
        call it once the command is out. Returns the session's phase after it (a confirmed
        rotor failure begins the recovery landing here)."""
        self.session.finish_tick()
        return self.session.phase
