"""One flight, tick by tick: mission phases, watchdogs, controller (pure; no I/O, no clock).

Both the companion runtime (over MAVLink) and the in-process simulator drive a flight
through `FlightSession.tick()`, once per attitude sample (by way of
`companion.flight.step.CompanionStep`), so what is flown and when the companion refuses to
command are the same code in both. The controller is read through its accessors
(`companion.control.interface.Controller`), never its arrays.

Safety rules (checked every tick, before and after the controller):
- an attitude sample with a non-finite value is dropped (no tick, no command) and counted;
- a gap of more than `ATTITUDE_GAP_PERIODS` control periods between attitude samples,
  or a mocap sample older than `MOCAP_TIMEOUT_S` on the flight controller's clock, or a
  controller output that is not finite or outside the pulse limits, makes the session
  stop commanding for good (phase FAILSAFE) with the reason; the flight controller's own
  failsafe then flies (the bridge hands back when the command stream stops); with a
  rotor out the FC's position hold cannot fly, so `failsafe_request` says what the runner
  must tell it: terminate or land (mission [failure_handling] on_stop);
- a confirmed rotor failure switches the mission to a recovery landing under the
  reconfigured controller (phase RECOVERY: hold, descend, touch down, idle, disarm); the
  companion never hands back voluntarily while a rotor is out;
- so does a vehicle that does not behave like its model: with every rotor healthy, the
  active model's rotational disturbance estimate |varsigma_xi| averaged over
  `control.model_disturbance_window_s` above `control.model_disturbance_limit_rad_s2`
  (vehicle file) is no disturbance the air gives a multirotor but a wrong mixer, rotor
  numbering, spin direction or ESC map, which a model-based controller must not fly on.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from companion.control.controller import ControllerOptions, FlightController
from companion.control.interface import Controller
from companion.models.rotation import euler_from_quat, quat_from_euler, tilt_angle
from companion.fault.detector import Decision, DetectorConfig, FailureDetector
from companion.fault.health_ekf import HealthEkfConfig, RotorHealthEKF
from companion.config.mission import Mission
from companion.config.vehicle import Vehicle
from companion.flight.metrics import SETTLE_S
from companion.flight.plan import LandedDetector, MissionPlan, Phase, recovery_landing
from companion.flight.deck_landing import DeckLanding, LandingPhase

ATTITUDE_GAP_PERIODS = 3.0
REFERENCE_REUSE_S = 1e-9  # a precomputed reference is used for a tau this close (float rounding of sample times)
MOCAP_TIMEOUT_S = 0.3
IDLE_BEFORE_DISARM_S = 0.3
# the phases of a landing on a moving target (mission [landing]) and the session phase of each
LANDING_PHASES = (Phase.APPROACH, Phase.DESCEND, Phase.TARGET_LOST)
# where the failure detector runs (above [failure_handling] detect_above_m); not over a deck
# (a recovery landing there would descend onto the deck it does not know of)
DETECTION_PHASES = (Phase.TAKEOFF, Phase.TRACK, Phase.LAND)
_FROM_LANDING = {LandingPhase.APPROACH: Phase.APPROACH, LandingPhase.DESCEND: Phase.DESCEND,
                 LandingPhase.TARGET_LOST: Phase.TARGET_LOST, LandingPhase.TOUCHDOWN: Phase.LANDED}


def controller_options(mission: Mission, vehicle: Vehicle, **overrides) -> ControllerOptions:
    """The controller options a mission asks for (observer switches, control rate, the
    failure-mode family when detection is on)."""
    o, f = mission.observer, mission.failure
    base = dict(
        discretisation=o.discretisation,
        actuator_model=o.actuator_model,
        use_disturbance_estimates=o.estimates_in_control,
        rate_hz=mission.control_rate_hz or vehicle.control.rate_hz,
        # (the geometric attitude mode has no failure-mode family: it flies the nominal model only)
        modes=tuple(range(vehicle.n_rotors + 1)) if f.detection and vehicle.control.attitude == "euler" else (0,),
        recovery=f.recovery if f.recovery != "none" else "auto",
        heading_law=vehicle.control.attitude_law,
        attitude=vehicle.control.attitude,
    )
    base.update(overrides)
    return ControllerOptions(**base)


@dataclass
class TickResult:
    pwm: np.ndarray | None  # pulses to send now, or None: send nothing
    reason: str | None = None  # why nothing is sent, when that is new this tick
    ref: np.ndarray | None = None  # (5, 3) reference used
    yaw: float = 0.0


class FlightSession:
    controller: Controller  # the controller flown (a flip recovery replaces it)

    def __init__(self, vehicle: Vehicle, mission: Mission, options: ControllerOptions) -> None:
        self.vehicle = vehicle
        self.mission = mission
        self._flip_controller = None  # flip recovery: the geometric controller taken over beyond the tilt limit
        self.flip_recovery_at: float | None = None  # tau of that switch
        if options.attitude == "geometric" or vehicle.control.flip_recovery_tilt_rad > 0:
            from companion.control.geometric_controller import GeometricFlightController
            geometric = GeometricFlightController(vehicle, dataclasses.replace(options, attitude="geometric", modes=(0,)))
        if options.attitude == "geometric":
            self.controller = geometric
        else:
            self.controller = FlightController(vehicle, options)
            if vehicle.control.flip_recovery_tilt_rad > 0:
                self._flip_controller = geometric
        f = mission.failure
        self.detector = None
        if len(self.controller.modes) > 1:
            self.detector = FailureDetector(
                DetectorConfig(statistic=f.statistic, a0=f.a0, adaptive=f.adaptive_threshold, isolation=f.isolation),
                self.controller.period_s)
        self.recover = f.recovery != "none"
        self.baseline = RotorHealthEKF(vehicle, self.controller.period_s,
                                       HealthEkfConfig(attitude_std_rad=vehicle.attitude_std_rad)) \
            if f.baseline else None
        self._decision: Decision | None = None
        self._detect_at: float | None = None  # tau of a tick whose detection has not run yet
        self._next_reference: tuple[float, tuple] | None = None  # (tau, reference) expected next (finish_tick)
        self.period_s = self.controller.period_s
        self.pattern = mission.trajectory.build()
        self.phase = Phase.PREFLIGHT
        self.plan: MissionPlan | None = None
        self.t_start: float | None = None  # sample time at which control began
        self._t_last: float | None = None
        self._landed: LandedDetector | None = None
        self._landed_at: float | None = None
        self.dropped_samples = 0
        c = vehicle.control
        self._model_gain = self.period_s / c.model_disturbance_window_s  # of the running mean of |varsigma_xi|
        self._model_limit = c.model_disturbance_limit
        self.model_disturbance = 0.0  # that running mean (rad/s^2)
        self.stop_reason: str | None = None
        self.recovery_started_at: float | None = None  # tau at which the recovery landing began
        # what the flight controller's failsafe must do when the companion stops with a rotor out:
        # "terminate" (motors off: parachute or drop) or "land" (mission [failure_handling] on_stop);
        # None: its own failsafe as configured (every rotor healthy)
        self.failsafe_request: str | None = None
        esc = vehicle.esc
        self._idle = esc.pwm(np.zeros(vehicle.n_rotors))
        self._pwm_limits = (esc.pwm_min_us, esc.pwm_max_us)
        self.landing: DeckLanding | None = None  # the manoeuvre of a mission with [landing] (made at begin)
        self.events: list[tuple[float, str, dict]] = []  # (tau, kind, detail) for the log; the runner drains it

    # -- start ------------------------------------------------------------------------
    def warm_up(self) -> None:
        """Compile (first run) or load every kernel a flight uses, on throwaway copies, so
        the first real tick is not seconds late. Call before taking control."""
        for t in np.linspace(0.0, self.mission.duration_s, 25):
            self.pattern.sample(t)  # every kind of segment the trajectory has
        start = self.pattern.sample(0.0)[0][0]
        trial = copy.deepcopy(self)
        trial.begin(0.0, start)
        plan = trial.plan
        # a few ticks in each phase of the plan, with the detector whatever the trial's height
        # (a ground start's trial stands on the ground; compiled at lift-off instead, the
        # detector stalled a cold-cache flight 0.6 s at 0.3 m)
        for t0 in (0.0, plan.takeoff_end_s, plan.track_end_s):
            for k in range(3):
                trial._t_last = None  # no attitude-gap watchdog across the jumps
                tau = t0 + k * trial.period_s
                trial.tick(tau, start, np.zeros(3), 0.0, np.array([1.0, 0.0, 0.0, 0.0]))
                if trial.detector is not None:
                    trial._detect_at = tau
                trial.finish_tick()
        for t in np.linspace(0.0, trial.plan.land_end_s, 25):
            trial.reference(t)
        if self.detector is not None and self.recover:  # and what a confirmed failure runs
            trial = copy.deepcopy(self)
            trial.begin(0.0, start)
            trial.controller.switch_to(1)
            trial._begin_recovery(0.0)
            for k in range(3):
                trial.tick(k * trial.period_s, start, np.zeros(3), 0.0, np.array([1.0, 0.0, 0.0, 0.0]))
                trial.finish_tick()
        if self._flip_controller is not None:  # and the geometric tick a flip recovery would switch to
            trial = copy.deepcopy(self)
            trial.begin(0.0, start)
            trial._flip_recovery(0.0)
            trial.tick(0.0, start, np.zeros(3), 0.0, np.array([1.0, 0.0, 0.0, 0.0]))
            trial.finish_tick()
        euler_from_quat(quat_from_euler(0.0, 0.0, 0.0))  # attitude conversions at the edge

    def begin(self, t: float, position: np.ndarray) -> None:
        """Take control at sample time t with the vehicle at `position` (its newest mocap
        sample): on the ground or hovering, as the mission says it starts."""
        self.t_start = t
        self._t_last = None
        self._next_reference = None
        self.model_disturbance = 0.0
        self.recovery_started_at = None
        self.failsafe_request = None
        yaw0 = self.pattern.sample(0.0)[1]
        phases = self.mission.phases
        self.plan = MissionPlan.build(self.pattern, self.mission.duration_s, position, phases)
        self._landed = LandedDetector(self.plan.ground_z)
        if phases.start_on_ground:
            self.controller.reset(position, np.zeros(3), np.zeros(self.vehicle.n_rotors), yaw0)
            self.phase = Phase.TAKEOFF
        else:
            self.controller.reset(position, np.zeros(3), np.full(self.vehicle.n_rotors, self.vehicle.hover_speed_rad_s), yaw0)
            self.phase = Phase.TRACK
        if self.baseline is not None:
            self.baseline.reset(np.array([0.0, 0.0, yaw0]))
        if self.mission.landing is not None:
            self.landing = DeckLanding(self.vehicle.landing, self.mission.landing, self.vehicle.observer.reference_alpha,
                                       self.period_s, self.controller.options.discretisation)
            if not phases.start_on_ground:
                self._begin_landing(0.0)

    def reference(self, tau: float) -> tuple[np.ndarray, float, float]:
        return self.plan.reference.sample(tau)

    @property
    def finished(self) -> bool:
        """The flight is over: landed and disarmed, or the companion stopped commanding."""
        return self.phase in (Phase.DONE, Phase.FAILSAFE)

    # -- the tick ---------------------------------------------------------------------
    def tick(self, t: float, position: np.ndarray | None, eta: np.ndarray, mocap_age_s: float,
             quaternion: np.ndarray | None = None, target: np.ndarray | None = None,
             target_age_s: float = math.inf) -> TickResult:
        """One attitude sample at time t (s, flight-controller clock). `position` is a new
        mocap sample since the last tick, or None; `mocap_age_s` the age of the newest;
        `quaternion` the same sample as w, x, y, z (the geometric attitude mode flies on it).
        `target`, `target_age_s`: the same for the body a mission with [landing] lands on.
        Failure detection of the tick runs in `finish_tick`."""
        self.finish_tick()
        if not self.phase.commanding:
            return TickResult(None)
        if not _finite3(eta):
            self.dropped_samples += 1
            return TickResult(None, "attitude sample with a non-finite value dropped")
        if self._t_last is not None and t - self._t_last > ATTITUDE_GAP_PERIODS * self.period_s + 1e-9:
            return self._stop(f"attitude stale: {1e3 * (t - self._t_last):.0f} ms since the last sample "
                              f"(limit {ATTITUDE_GAP_PERIODS:g} periods)")
        if mocap_age_s > MOCAP_TIMEOUT_S + 1e-9:
            return self._stop(f"mocap stale: newest sample {1e3 * mocap_age_s:.0f} ms old (limit {1e3 * MOCAP_TIMEOUT_S:.0f} ms)")
        if position is not None and not _finite3(position):
            position = None  # never fed to the observer
        self._t_last = t
        tau = t - self.t_start
        cached = self._next_reference
        if self.phase in LANDING_PHASES or (self.phase == Phase.LANDED and self.landing is not None
                                            and self.landing.phase == LandingPhase.TOUCHDOWN):
            if target is not None and not _finite3(target):
                target = None
            c = self.controller
            own = np.column_stack((c.position_estimate, c.velocity_estimate))
            f_t, f_t_dot = c.acceleration_command  # (the last tick's)
            ref = self.landing.step(tau, target, target_age_s, own, f_t, f_t_dot)
            self.controller.set_tilt_limit(self.landing.tilt_limit_rad)
            yaw, yaw_rate = self._landing_yaw, 0.0
        elif cached is not None and abs(cached[0] - tau) <= REFERENCE_REUSE_S:
            ref, yaw, yaw_rate = cached[1]
        else:
            ref, yaw, yaw_rate = self.reference(tau)
        if self.baseline is not None:
            self.baseline.update(tau, eta, self.controller.rotor_forces_model)
        if self._flip_controller is not None and quaternion is not None and self.controller.mode == 0 \
                and tilt_angle(quaternion) > self.vehicle.control.flip_recovery_tilt_rad:
            self._flip_recovery(tau)
        if self.controller.options.attitude == "geometric" and (quaternion is None or not np.isfinite(quaternion).all()):
            self.dropped_samples += 1
            return TickResult(None, "the geometric attitude mode needs a finite attitude quaternion with each sample")
        out = self.controller.step(position, eta, ref, yaw, yaw_rate, quaternion)
        self._decision = None  # set only on ticks the detector runs
        if self.detector is not None and self.phase in DETECTION_PHASES and \
                self.plan.ground_z - self.controller.position_estimate[2] \
                >= self.mission.failure.detect_above_m:
            self._detect_at = tau  # see finish_tick
        pwm = out.pwm
        lo, hi = self._pwm_limits
        # the wrench too: the allocation and the ESC map's clamp turn a NaN into finite pulses
        if not (math.isfinite(out.thrust_ref[self.controller.active]) and _finite3(out.torque)) \
                or not all(lo <= v <= hi for v in pwm.tolist()):  # a NaN fails both comparisons
            return self._stop("controller output not finite or outside the pulse limits")
        if self.controller.mode == 0 and self.phase != Phase.LANDED:
            # the Euler chain's estimate, or with the reduced-attitude heading law (whose yaw may
            # be far from its reference when the rotors cannot hold it) the absolute chain's, or
            # the SO(3) observer's (inertial) estimate in the geometric mode
            s = self.controller.flown_rotational_disturbance
            self.model_disturbance += self._model_gain * (math.sqrt(s[0] * s[0] + s[1] * s[1] + s[2] * s[2])
                                                          - self.model_disturbance)
            if self.model_disturbance > self._model_limit:
                return self._stop(f"the vehicle does not behave like its model: rotational disturbance estimate "
                                  f"{self.model_disturbance:.0f} rad/s^2 held (limit {self._model_limit:g}); check "
                                  "the vehicle file's rotor numbering, spin directions and ESC map")
        self._advance_phase(tau)
        if self.phase == Phase.LANDED:
            pwm = self._idle
            if self._landed_at is None:
                self._landed_at = tau
        return TickResult(pwm.copy(), None, ref, yaw)

    def finish_tick(self) -> None:
        """The part of the last tick that does not shape its command: failure detection and
        isolation on the controller's signals of that tick (a switch to the isolated
        rotor's controller acts from the next tick on), and the reference one period on
        for the next tick. Call it once the command is out, so it does not delay the
        command; the next tick, and reading `decision`, call it otherwise."""
        if self._t_last is not None and self.t_start is not None:
            # the reference one period on, where the next sample will most likely be (used
            # if the next tick's tau is within REFERENCE_REUSE_S of it)
            tau_next = (self._t_last + self.period_s) - self.t_start
            if self._next_reference is None or self._next_reference[0] != tau_next:
                self._next_reference = (tau_next, self.reference(tau_next))
        tau, self._detect_at = self._detect_at, None
        if tau is None:
            return
        c, out = self.controller, self.controller.output
        self._decision = self.detector.update(tau, out.detector_stat, out.sigma_abs, out.signatures, out.sigma_norms)
        if self._decision.isolated_rotor and self.recover and c.mode == 0:
            c.switch_to(self._decision.isolated_rotor)
            self._begin_recovery(tau)

    def _flip_recovery(self, tau: float) -> None:
        """The tilt has left the Euler mode's envelope (vehicle file `[control]
        flip_recovery_tilt_deg`): the geometric controller takes over for good, from the
        Euler controller's translational estimates and modelled rotor speeds; its SO(3)
        observers start at the measured attitude. Failure detection ends with it."""
        g = self._flip_controller
        g.take_over_from(self.controller)
        self.controller, self._flip_controller = g, None
        self.detector = None
        self._detect_at = None
        self.flip_recovery_at = tau

    def _begin_recovery(self, tau: float) -> None:
        """A confirmed failure: the mission becomes a recovery landing under the
        reconfigured controller, over where the vehicle is now (its active model's
        position estimate) or the mission's safe point. It is never handed back."""
        f = self.mission.failure
        here = self.controller.position_estimate
        yaw = float(self.reference(tau)[1])
        self.plan = recovery_landing(self.plan, tau, here, yaw, f.land_hold_s, f.land_speed_m_s, f.safe_point_m)
        self._landed = LandedDetector(self.plan.ground_z)
        self._next_reference = None
        self.phase = Phase.RECOVERY
        self.recovery_started_at = tau

    @property
    def decision(self) -> Decision | None:
        """The detector's decision of the last tick (None on ticks it does not run)."""
        self.finish_tick()
        return self._decision

    def _begin_landing(self, tau: float) -> None:
        """The mission's landing on its target begins (after the take-off, or at once)."""
        self._landing_yaw = float(self.pattern.sample(0.0)[1])
        self.landing.start(tau, self.mission.duration_s)
        self.phase = Phase.APPROACH
        self._next_reference = None

    def _advance_landing(self, tau: float) -> None:
        """Follow the landing manoeuvre's phase; an abort becomes a ground landing under
        the vehicle (the recovery landing's hold and descent, mission [failure_handling])."""
        lp = self.landing.phase
        self.events += self.landing.events
        self.landing.events.clear()
        if lp == LandingPhase.ABORT:
            f = self.mission.failure
            here = self.controller.position_estimate
            self.plan = recovery_landing(self.plan, tau, here, self._landing_yaw, f.land_hold_s, f.land_speed_m_s)
            self._landed = LandedDetector(self.plan.ground_z)
            self.phase = Phase.LAND
        else:
            self.phase = _FROM_LANDING[lp]

    def _advance_phase(self, tau: float) -> None:
        if self.phase in (Phase.TAKEOFF, Phase.TRACK):
            self.phase = self.plan.phase_at(tau)
        if self.landing is not None:
            if self.phase == Phase.TRACK:
                self._begin_landing(tau)
            if self.phase in LANDING_PHASES:
                self._advance_landing(tau)
                return
        if self.phase in (Phase.LAND, Phase.RECOVERY) and tau > self.plan.track_end_s + 0.5 * (self.plan.land_end_s - self.plan.track_end_s):
            c = self.controller
            if self._landed.update(tau, c.position_estimate[2], c.velocity_estimate[2]):
                self.phase = Phase.LANDED

    @property
    def ready_to_disarm(self) -> bool:
        return self.phase == Phase.LANDED and self._landed_at is not None and \
            self._t_last - self.t_start - self._landed_at >= IDLE_BEFORE_DISARM_S

    def disarmed(self) -> None:
        self.phase = Phase.DONE

    def _stop(self, reason: str) -> TickResult:
        self.phase = Phase.FAILSAFE
        if self.controller.mode != 0:
            rotor = self.controller.mode
            self.failsafe_request = self.mission.failure.on_stop
            reason += (f"; rotor {rotor} is out, so the flight controller's position hold cannot fly: "
                       f"it is told to {self.failsafe_request}")
        self.stop_reason = reason
        return TickResult(None, reason)


def _finite3(v) -> bool:
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


def mission_metrics_mask(t: np.ndarray, t_start: float, plan: MissionPlan) -> np.ndarray:
    """Samples scored by the tracking metrics: the track phase, after the first SETTLE_S
    of the flight (the start-up transient of a flight that starts in the air)."""
    tau = t - t_start
    return (tau >= max(plan.takeoff_end_s, SETTLE_S)) & (tau < plan.track_end_s)
