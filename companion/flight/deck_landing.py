"""The landing manoeuvre on a moving target (docs/equations.md §8; docs/deck-landing.md): pure logic,
one call a control tick, no clock and no I/O.

Phases (`LandingPhase`), every change an event:

- approach: track the point `offset_m` above the deck (the feet `offset_m` over its
  estimated surface: the reference of the centre of mass is the target's estimate
  `- (gear_height_m + offset_m) e3`) with the target chain's velocity, acceleration and
  jerk as its derivatives (`companion.estimation.target`). The vehicle holds where it is
  until the chain has settled (`SETTLE_EPS` of its time scales after the first sample);
  then the reference starts where the vehicle is and as fast as it goes: the offset
  `(dp + dv t)(1 - h(t / T))` (h the rest-to-rest profile, so every derivative of the
  offset vanishes at T) decays onto that point (the capture, T from the peak speed
  `approach_speed_m_s` relative to the deck and the peak acceleration `approach_accel_m_s2`:
  `capture_duration`). A reference that jumps 10 m
  (the seed's start) is bounded by the controller's tanh (docs/equations.md §5.3), but the attitude
  reference then steps to the tilt limit and the rotational chain peaks: at 13 m and
  1.5 m/s of deck speed its disturbance estimate tripped the model watchdog;
- descend: once the estimated horizontal error has stayed under `descend_error_m` for
  `descend_dwell_s` (vehicle file), the offset goes rest to rest (peak vertical speed
  `descent_speed_m_s`) to `flare_height_m` above the surface, the horizontal reference
  still the deck's. There it waits for a level moment: to stay over an accelerating deck
  in a varying wind the vehicle must tilt (the seed's case needs up to 19 deg), and a
  touchdown tilted more than a few degrees puts one foot down first. When the tilt the
  controller will command until the feet reach the deck stays under `touchdown_tilt_deg`
  (predicted from its acceleration command f_t and that command's rate f_t', docs/equations.md §4:
  the thrust direction of `f_t + f_t' s` for s from now to the contact, `flare_height_m /
  final_descent_speed_m_s` plus `CONTACT_LAG_S`) and the horizontal error under
  `descend_error_m` (twice that after `flare_wait_s`; after twice `flare_wait_s` at any
  tilt: `_check_flare`) (while it waits, a tilt theta lowers the lowest
  foot by `gear_radius_m sin(theta)`: the flare holds higher, by enough to keep that foot
  `flare_clearance_m` above the deck, by all of it at high noise: `flare_lift`), the feet go down at
  `final_descent_speed_m_s`
  (a constant speed: the contact speed is that speed, not a point on a profile) to at
  most `press_m` below the surface. Touchdown (looked for once that reference has reached
  the surface) when the estimated feet are within `touchdown_height_m` of the deck's
  estimated surface and the vertical speed relative to it is under
  `touchdown_speed_m_s` for `touchdown_hold_s`, or within that height for that long once
  the reference is `press_m` below the surface (on hardware the companion sees no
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
CONTACT_LAG_S = 0.1  # the vertical loop's lag behind the final descent's speed step (measured: ~0.1 s)
SETTLE_EPS = 10.0  # the target chain has settled this many time scales after its first sample


# the rest-to-rest profile h(s) on [0, 1]: h' and h'' (per unit duration), for the capture's peak acceleration
_S = np.linspace(0.0, 1.0, 201)
_H1, _H2 = np.array([traj.RestToRest(np.zeros(1), np.ones(1), 1.0).sample(s)[0][1:3, 0] for s in _S]).T


def capture_duration(delta: np.ndarray, speed_m_s: float, accel_m_s2: float) -> float:
    """Duration T (s) of the capture `(dp + dv t)(1 - h(t / T))` of an offset `delta` = [dp; dv]
    (2, 3: m, m/s) onto the approach point: long enough for a peak speed `speed_m_s` over
    `|dp| + |dv| MIN_MOVE_S`, at least MIN_MOVE_S, and, from there, lengthened in 5 % steps
    until the offset's peak acceleration `|dp h''(s) / T^2 + dv (s h''(s) + 2 h'(s)) / T|`
    (sampled over s) is under `accel_m_s2`. The speed alone lets a short capture be violent:
    0.8 m in the 1 s floor peaks at 7 m/s^2, which saturated the rotors and tumbled a vehicle
    starting 0.7 m from the approach point; far starts (the seed's 10 m) are bound by speed."""
    dp, dv = np.asarray(delta[0], float), np.asarray(delta[1], float)
    distance = float(np.linalg.norm(dp)) + float(np.linalg.norm(dv)) * MIN_MOVE_S
    duration = max(MIN_MOVE_S, PEAK_OVER_MEAN_SPEED * distance / speed_m_s)
    u, v = np.outer(-_H2, dp), np.outer(-(_S * _H2 + 2.0 * _H1), dv)
    while float(np.max(np.linalg.norm(u / duration ** 2 + v / duration, axis=1))) > accel_m_s2:
        duration *= 1.05  # (the peak falls as 1/T for large T: this ends)
    return duration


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
                                          params.target_jerk_m_s3), discretisation, params.target_feedforward_s,
                                         params.target_feedforward_noise_m)
        self.phase = LandingPhase.APPROACH
        self.events: list[tuple[float, str, dict]] = []  # (tau, kind, detail), drained by the session
        self.history: list[tuple[float, str]] = []  # (tau, phase) of every change, kept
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
        self._drop_tilt = 0.0  # the tilt (rad) predicted then, if it was the wait's end (not a level moment)
        self._lift = 0.0  # the descent's lift for the tilt's lowest foot (m), as at the final descent
        self._consistent_since: float | None = None
        self._started = 0.0
        self._duration = math.inf
        self._wait: traj.Hold | None = None  # where it holds until the target is first seen
        self._seen_at: float | None = None  # tau of the target's first sample
        self._capture: tuple[float, np.ndarray, traj.RestToRest] | None = None  # (tau, [dp; dv], profile h)

    def start(self, tau: float, duration_s: float) -> None:
        """Begin the approach at mission time tau; abort if not down `duration_s` later."""
        self._started, self._duration = tau, duration_s
        self._set(tau, LandingPhase.APPROACH, {})

    @property
    def tilt_limit_rad(self) -> float | None:
        """The bound on the reference tilt in the final descent (`final_descent_tilt_deg`),
        None otherwise. The level moment is chosen from a prediction; over the 0.3-0.4 s to
        the contact a deck's acceleration moves on by up to 0.8 m/s^2 (its jerk: 2 m/s^3),
        and the command with it and with the mocap noise: bounded, the vehicle touches down
        flat and lets the deck's remaining acceleration drift it by a centimetre or two."""
        if self.phase == LandingPhase.DESCEND and self._drop_at is not None and self.p.final_descent_tilt_deg > 0:
            # a drop after twice the wait is not level: the deck asks for that tilt, and bounded
            # below it the vehicle fell behind the deck (0.57 m/s at the contact, over the seed's
            # path with 100 ms of deck latency: it tripped over)
            return max(math.radians(self.p.final_descent_tilt_deg), self._drop_tilt)
        return None

    @property
    def finished(self) -> bool:
        return self.phase in (LandingPhase.TOUCHDOWN, LandingPhase.ABORT)

    def step(self, tau: float, sample: np.ndarray | None, sample_age_s: float, own: np.ndarray,
             f_t: np.ndarray | None = None, f_t_dot: np.ndarray | None = None) -> np.ndarray:
        """One tick: feed the deck's new sample (NED, m; None: none), its age on the control
        clock (s), the multirotor's estimate, and the controller's last acceleration command
        and its rate (m/s^2, m/s^3, NED; None: level); returns the (5, 3) reference."""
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
        if used and self._seen_at is None:
            self._seen_at = tau
        if self._seen_at is None or tau - self._seen_at < SETTLE_EPS * self.p.target_eps:
            # not seen yet, or the chain still settling: hold where the manoeuvre began
            if self._wait is None:
                self._wait = traj.Hold(own[:, 0].copy())
            if self._seen_at is None and tau - self._started > self.m.lost_timeout_s and not self.finished:
                self._set(tau, LandingPhase.ABORT, {"reason": f"target not seen in {self.m.lost_timeout_s:g} s"})
            est.propagate()
            return self._wait.sample(0.0)[0]
        stale = tau - self._last_used > self.m.lost_after_s or sample_age_s > self.m.lost_after_s
        if self.phase in (LandingPhase.APPROACH, LandingPhase.DESCEND):
            if stale:
                self._lose(tau, own, "stale" if sample_age_s > self.m.lost_after_s else "jumping")
            elif tau - self._started > self._duration:
                self._set(tau, LandingPhase.ABORT, {"reason": f"not down {self._duration:g} s after the start"})
        tilt = self._tilt_ahead(f_t, f_t_dot) if self.phase == LandingPhase.DESCEND and self._drop_at is None else 0.0
        ref = self._reference(tau, own, tilt)
        if self.phase == LandingPhase.APPROACH:
            self._check_descend(tau, own, ref)
        elif self.phase == LandingPhase.DESCEND:
            if self._drop_at is None:
                self._check_flare(tau, tilt, own, ref)
            elif tau - self._drop_at >= (self.p.flare_height_m + self._lift) / self.p.final_descent_speed_m_s:
                # the reference is at the surface or below it: a vehicle that has stopped there stands on it
                # (earlier, a vehicle hovering just over the flare point would pass for one that is down)
                self._check_touchdown(tau, own)
        elif self.phase == LandingPhase.TARGET_LOST and tau - self._lost_at > self.m.lost_timeout_s:
            self._set(tau, LandingPhase.ABORT, {"reason": f"target lost for {self.m.lost_timeout_s:g} s"})
        est.propagate()
        return ref

    # -- phases ------------------------------------------------------------------------
    def _reference(self, tau: float, own: np.ndarray, tilt: float = 0.0) -> np.ndarray:
        est = self.estimator
        if self.phase == LandingPhase.TARGET_LOST or (self.phase == LandingPhase.ABORT and self._hold is not None):
            return self._hold.sample(tau - self._lost_at)[0]
        if self.phase == LandingPhase.DESCEND or (self.phase == LandingPhase.TOUCHDOWN and self._descent is not None):
            ref = est.reference(np.zeros(3), self._lag)
            if self._drop_at is None:
                ref += self._descent.sample(tau - self._descent_start)[0]  # vertical offset and derivatives
                self._lift = self.flare_lift(tilt, est.noise_weight)
                ref[0, 2] -= self._lift
            else:
                v = self.p.final_descent_speed_m_s
                start = -(self.p.gear_height_m + self.p.flare_height_m + self._lift)
                end = -self.p.gear_height_m + self.m.press_m
                offset = start + v * (tau - self._drop_at)
                ref[0, 2] += min(offset, end)
                ref[1, 2] += v if offset < end else 0.0
            return ref
        ref = est.reference(self._approach, self._lag)
        if self._capture is None:  # (first sight, or back after a loss)
            delta = (own[:, :2] - ref[:2].T).T  # [dp; dv]
            duration = capture_duration(delta, self.m.approach_speed_m_s, self.m.approach_accel_m_s2)
            self._capture = (tau, delta, traj.RestToRest(np.zeros(3), np.ones(3), duration))
        return ref + self._capture_offset(tau)

    def flare_lift(self, tilt: float, noise_weight: float) -> float:
        """How much higher (m) the flare holds a vehicle whose tilt until the contact is
        predicted to be `tilt` (rad): its lowest foot hangs `gear_radius_m sin(tilt)` below
        the others. Where noise makes the tilt jitter (weight 1 at 1 mm), all of that; and
        always enough to keep that foot `flare_clearance_m` above the deck. (At 0.1 mm the
        whole lift only delayed the contact past the level moment: the seed case's tilt
        3.4-4.5 deg became 4.1-5.8 deg; without any, a vehicle waiting at the 3 cm flare
        tilted 12 deg to follow the deck in the seed's winds put a foot on it, dragged it
        for 9 s and the model watchdog stopped the flight.)"""
        drop = self.p.gear_radius_m * math.sin(tilt)
        return max(drop * noise_weight, drop - (self.p.flare_height_m - self.p.flare_clearance_m), 0.0)

    def _capture_offset(self, tau: float) -> np.ndarray:
        """`(dp + dv t)(1 - h(t/T))` and its first four derivatives (5, 3) at t = tau - start."""
        t0, (dp, dv), profile = self._capture
        t = tau - t0
        h = profile.sample(t)[0]  # rows: h, h', ... (the same for each axis)
        w = -h
        w[0] = 1.0 - h[0]
        c = dp + dv * t
        out = np.empty((5, 3))
        out[0] = c * w[0]
        for n in range(1, 5):  # Leibniz: c'' = 0
            out[n] = c * w[n] + n * dv * w[n - 1]
        return out

    def _check_descend(self, tau: float, own: np.ndarray, ref: np.ndarray) -> None:
        if tau - self._capture[0] < self._capture[2].duration_s:
            return  # still closing in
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

    def _tilt_ahead(self, f_t: np.ndarray | None, f_t_dot: np.ndarray | None) -> float:
        """The largest tilt (rad) of the thrust direction `f_t + f_t' s` from now to the
        expected contact (the acceleration command points along -thrust)."""
        if f_t is None:
            return 0.0
        reach = self.p.flare_height_m / self.p.final_descent_speed_m_s + CONTACT_LAG_S
        worst = 0.0
        for s in (0.0, 0.5 * reach, reach):
            f = f_t + s * f_t_dot
            worst = max(worst, math.atan2(math.hypot(f[0], f[1]), max(-f[2], 1e-9)))
        return worst

    def _check_flare(self, tau: float, tilt: float, own: np.ndarray, ref: np.ndarray) -> None:
        """At the flare height: start the final descent at a level moment (the tilt predicted
        to the contact under `touchdown_tilt_deg`) over the deck (the horizontal error under
        `descend_error_m`). After `flare_wait_s`, a level moment with up to twice that error
        will do: with 50 ms of latency on the deck's stream the error over the seed's path is
        largest (4-5 cm) just when the deck stops accelerating, and no level moment came
        within 4 cm. After twice `flare_wait_s` (a deck on a circle asks for a constant tilt)
        the feet go down at the predicted tilt, and the final descent's tilt bound is raised
        to it (`tilt_limit_rad`)."""
        if tau - self._descent_start < self._descent.duration_s:
            return
        waited = tau - self._descent_start - self._descent.duration_s
        error = math.hypot(own[0, 0] - ref[0, 0], own[1, 0] - ref[0, 1])
        level = tilt < math.radians(self.p.touchdown_tilt_deg)
        late = waited >= self.p.flare_wait_s
        if level and error < self.p.descend_error_m * (2.0 if late else 1.0):
            self._drop_tilt = 0.0
        elif waited >= 2.0 * self.p.flare_wait_s and error < self.p.descend_error_m:
            self._drop_tilt = tilt
        else:
            return
        self._drop_at = tau
        self.events.append((tau, "landing_final_descent", {"predicted_tilt_deg": math.degrees(tilt), "waited_s": waited,
                                                           "horizontal_error_m": error}))

    def _check_touchdown(self, tau: float, own: np.ndarray) -> None:
        X = self.estimator.X
        height = (X[2, 0] - self.p.gear_height_m) - own[2, 0]  # feet above the deck's surface (m)
        closing = own[2, 1] - X[2, 1]  # vertical speed towards it (m/s)
        # at 1 mm mocap noise the speed estimates are too noisy to settle: once the reference is
        # press_m below the surface, a vehicle that stays at it is held up by the deck
        pressed = tau - self._drop_at >= (self.p.flare_height_m + self._lift + self.m.press_m) / self.p.final_descent_speed_m_s
        if height > self.p.touchdown_height_m or (abs(closing) > self.p.touchdown_speed_m_s and not pressed):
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
        hold = np.array([X[0, 0], X[1, 0], X[2, 0] + self._approach[2]])  # above the last estimate
        duration = max(MIN_MOVE_S, PEAK_OVER_MEAN_SPEED * float(np.linalg.norm(hold - here)) / self.m.climb_speed_m_s)
        self._hold = traj.RestToRest(here, hold, duration, 0.0, 0.0)
        self._lost_at = tau
        self._consistent_since = None
        self._drop_at = None
        self._capture = None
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
        self.history.append((tau, phase.value))
        self.events.append((tau, f"landing_{phase.value}", detail))
