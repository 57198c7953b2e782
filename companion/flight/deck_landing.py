"""The landing manoeuvre on a moving target (spec 8; docs/deck-landing.md): pure logic,
one call a control tick, no clock and no I/O.

Phases (`LandingPhase`), every change an event:

- approach: track the point `offset_m` above the deck (the feet `offset_m` over its
  estimated surface: the reference of the centre of mass is the target's estimate
  `- (gear_height_m + offset_m) e3`) with the target chain's velocity, acceleration and
  jerk as its derivatives (`companion.estimation.target`);
- descend: once the estimated horizontal error has stayed under `descend_error_m` for
  `descend_dwell_s` (vehicle file), the offset goes rest to rest (peak vertical speed
  `descent_speed_m_s`) to `flare_height_m` above the surface, the horizontal reference
  still the deck's. There it waits for a level moment: to stay over an accelerating deck
  in a varying wind the vehicle must tilt (the seed's case needs up to 19 deg), and a
  touchdown tilted more than a few degrees puts one foot down first. When the reference
  tilt (the controller's own command) is under `touchdown_tilt_deg` and falling, or after
  `flare_wait_s`, and with the horizontal error under `descend_error_m`, the feet go down at `final_descent_speed_m_s` (a constant speed: the
  contact speed is that speed, not a point on a profile) to at most `press_m` below the
  surface. Touchdown when the estimated feet are within `touchdown_height_m` of the
  deck's estimated surface and the vertical speed relative to it is under
  `touchdown_speed_m_s` for `touchdown_hold_s` (on hardware the companion sees no
  contact: these are its own estimates of both bodies);
- target_lost: the deck's newest sample is older than `lost_after_s`, or its samples
  jump (rejected by the chain) that long: climb rest to rest to the approach height
  above the last estimate and hold there; the target is back after `reacquire_s` of
  fresh, consistent samples (the chain restarts at the first of them) and the approach
  resumes (with a new dwell); after `lost_timeout_s` the manoeuvre aborts;
- touchdown / abort: final; the flight session cuts the motors and disarms, or lands on
  the ground.

Events (`events`, drained by the session into the flight log): `landing_<phase>` at every
change, `landing_final_descent` when the feet go down from the flare, and
`landing_target_jump` for a rejected sample.

Frames and units: NED, m, s. `own` is the multirotor's estimate `[position, velocity]`
(3, 2) from its translational observer.
"""

from __future__ import annotations

import math
from enum import Enum

import numpy as np

from companion.config.landing import LandingMission, LandingParams
from companion.estimation.target import TargetEstimator
from companion.flight import trajectory as traj

PEAK_OVER_MEAN_SPEED = 630.0 / 256.0  # the rest-to-rest profile's peak h'(1/2) over its mean speed
MIN_MOVE_S = 1.0


class LandingPhase(str, Enum):
    APPROACH = "approach"
    DESCEND = "descend"
    TARGET_LOST = "target_lost"
    TOUCHDOWN = "touchdown"
    ABORT = "abort"


class DeckLanding:
    def __init__(self, params: LandingParams, mission: LandingMission, reference_alpha: tuple[float, ...],
                 period_s: float, discretisation: str = "exact") -> None:
        self.p, self.m = params, mission
        self.estimator = TargetEstimator(period_s, params.target_eps, reference_alpha,
                                         (params.target_velocity_m_s, params.target_acceleration_m_s2,
                                          params.target_jerk_m_s3), discretisation)
        self.phase = LandingPhase.APPROACH
        self.events: list[tuple[float, str, dict]] = []  # (tau, kind, detail), drained by the session
        self.rejected_samples = 0
        self._approach = np.array([0.0, 0.0, -(params.gear_height_m + mission.offset_m)])
        self._descent: traj.RestToRest | None = None
        self._descent_start = 0.0
        self._hold: traj.RestToRest | None = None
        self._lost_at = 0.0
        self._lag = 0.0  # age of the deck's samples when used (s): the chain runs that far behind
        self._last_used: float | None = None
        self._below_since: float | None = None
        self._down_since: float | None = None
        self._drop_at: float | None = None  # tau of the final descent from the flare
        self._tilt_before = math.inf
        self._consistent_since: float | None = None
        self._started = 0.0
        self._duration = math.inf

    def start(self, tau: float, duration_s: float) -> None:
        """Begin the approach at mission time tau; abort if not down `duration_s` later."""
        self._started, self._duration = tau, duration_s
        self._set(tau, LandingPhase.APPROACH, {})

    @property
    def finished(self) -> bool:
        return self.phase in (LandingPhase.TOUCHDOWN, LandingPhase.ABORT)

    def step(self, tau: float, sample: np.ndarray | None, sample_age_s: float, own: np.ndarray,
             reference_tilt_rad: float = 0.0) -> np.ndarray:
        """One tick: feed the deck's new sample (NED, m; None: none), its age on the control
        clock (s), the multirotor's estimate and the tilt of the controller's last attitude
        reference (rad); returns the (5, 3) reference."""
        est = self.estimator
        used = False
        if sample is not None:
            if self.phase == LandingPhase.TARGET_LOST:
                used = self._reacquire(tau, sample)
            else:
                used = est.update(sample, self.m.jump_m)
                if not used:
                    self.rejected_samples += 1
                    self.events.append((tau, "landing_target_jump", {"innovation_m": est.innovation(sample)}))
        if used:
            self._last_used, self._lag = tau, min(sample_age_s, self.m.lost_after_s)
        stale = self._last_used is None or tau - self._last_used > self.m.lost_after_s \
            or sample_age_s > self.m.lost_after_s
        if self.phase in (LandingPhase.APPROACH, LandingPhase.DESCEND):
            if stale:
                self._lose(tau, own, "stale" if sample_age_s > self.m.lost_after_s else "jumping")
            elif tau - self._started > self._duration:
                self._set(tau, LandingPhase.ABORT, {"reason": f"not down {self._duration:g} s after the start"})
        ref = self._reference(tau)
        if self.phase == LandingPhase.APPROACH:
            self._check_descend(tau, own, ref)
        elif self.phase == LandingPhase.DESCEND:
            if self._drop_at is None:
                self._check_flare(tau, reference_tilt_rad, own, ref)
            self._check_touchdown(tau, own)  # (also before the final descent: a gust may put it down early)
        elif self.phase == LandingPhase.TARGET_LOST and tau - self._lost_at > self.m.lost_timeout_s:
            self._set(tau, LandingPhase.ABORT, {"reason": f"target lost for {self.m.lost_timeout_s:g} s"})
        est.propagate()
        return ref

    # -- phases ------------------------------------------------------------------------
    def _reference(self, tau: float) -> np.ndarray:
        est = self.estimator
        if self.phase == LandingPhase.TARGET_LOST or (self.phase == LandingPhase.ABORT and self._hold is not None):
            return self._hold.sample(tau - self._lost_at)[0]
        if self.phase == LandingPhase.DESCEND or (self.phase == LandingPhase.TOUCHDOWN and self._descent is not None):
            ref = est.reference(np.zeros(3), self._lag)
            if self._drop_at is None:
                ref += self._descent.sample(tau - self._descent_start)[0]  # vertical offset and derivatives
            else:
                v = self.p.final_descent_speed_m_s
                start = -(self.p.gear_height_m + self.p.flare_height_m)
                end = -self.p.gear_height_m + self.m.press_m
                offset = start + v * (tau - self._drop_at)
                ref[0, 2] += min(offset, end)
                ref[1, 2] += v if offset < end else 0.0
            return ref
        return est.reference(self._approach, self._lag)

    def _check_descend(self, tau: float, own: np.ndarray, ref: np.ndarray) -> None:
        error = math.hypot(own[0, 0] - ref[0, 0], own[1, 0] - ref[0, 1])
        if error >= self.p.descend_error_m:
            self._below_since = None
            return
        if self._below_since is None:
            self._below_since = tau
        if tau - self._below_since >= self.p.descend_dwell_s:
            start = np.array([0.0, 0.0, self._approach[2]])
            end = np.array([0.0, 0.0, -(self.p.gear_height_m + self.p.flare_height_m)])
            duration = max(MIN_MOVE_S, PEAK_OVER_MEAN_SPEED * abs(end[2] - start[2]) / self.m.descent_speed_m_s)
            self._descent = traj.RestToRest(start, end, duration, 0.0, 0.0)
            self._descent_start = tau
            self._set(tau, LandingPhase.DESCEND, {"horizontal_error_m": error, "descent_s": duration})

    def _check_flare(self, tau: float, tilt: float, own: np.ndarray, ref: np.ndarray) -> None:
        """At the flare height: start the final descent at a level moment over the deck."""
        at_flare = tau - self._descent_start >= self._descent.duration_s
        falling, self._tilt_before = tilt < self._tilt_before, tilt
        if not at_flare:
            return
        waited = tau - self._descent_start - self._descent.duration_s
        over = math.hypot(own[0, 0] - ref[0, 0], own[1, 0] - ref[0, 1]) < self.p.descend_error_m
        if over and ((falling and tilt < math.radians(self.p.touchdown_tilt_deg)) or waited >= self.p.flare_wait_s):
            self._drop_at = tau
            self.events.append((tau, "landing_final_descent", {"reference_tilt_deg": math.degrees(tilt), "waited_s": waited}))

    def _check_touchdown(self, tau: float, own: np.ndarray) -> None:
        X = self.estimator.X
        height = (X[2, 0] - self.p.gear_height_m) - own[2, 0]  # feet above the deck's surface (m)
        closing = own[2, 1] - X[2, 1]  # vertical speed towards it (m/s)
        if height > self.p.touchdown_height_m or abs(closing) > self.p.touchdown_speed_m_s:
            self._down_since = None
            return
        if self._down_since is None:
            self._down_since = tau
        if tau - self._down_since >= self.p.touchdown_hold_s:
            error = math.hypot(own[0, 0] - X[0, 0], own[1, 0] - X[1, 0])
            self._set(tau, LandingPhase.TOUCHDOWN, {"height_m": height, "closing_m_s": closing,
                                                    "horizontal_error_m": error})

    def _lose(self, tau: float, own: np.ndarray, why: str) -> None:
        X = self.estimator.X
        here = own[:, 0].copy()
        # above the last estimate; where it is, if the target was never seen
        hold = np.array([X[0, 0], X[1, 0], X[2, 0] + self._approach[2]]) if self.estimator.started else here.copy()
        duration = max(MIN_MOVE_S, PEAK_OVER_MEAN_SPEED * float(np.linalg.norm(hold - here)) / self.m.climb_speed_m_s)
        self._hold = traj.RestToRest(here, hold, duration, 0.0, 0.0)
        self._lost_at = tau
        self._consistent_since = None
        self._drop_at = None
        self._below_since = self._down_since = None
        self._set(tau, LandingPhase.TARGET_LOST, {"reason": why, "hold": hold.tolist()})

    def _reacquire(self, tau: float, sample: np.ndarray) -> bool:
        """While lost: restart the chain at the first fresh sample, and come back once the
        samples have stayed consistent with it for `reacquire_s`."""
        est = self.estimator
        if self._consistent_since is None or not est.update(sample, self.m.jump_m):
            est.reset(sample)
            self._consistent_since = tau
        if tau - self._consistent_since >= self.m.reacquire_s:
            self._set(tau, LandingPhase.APPROACH, {"after_s": tau - self._lost_at})
        return True

    def log_message(self, t: float) -> dict:
        """The `/target` message: the chain's state and the phase, at t (s, log epoch)."""
        return {"t": t, "states": self.estimator.X.copy(), "phase": self.phase.value}

    def _set(self, tau: float, phase: LandingPhase, detail: dict) -> None:
        self.phase = phase
        self.events.append((tau, f"landing_{phase.value}", detail))
