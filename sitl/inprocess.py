"""In-process simulation: the SITL's simulator and the companion's flight session in one
loop, with no sockets and no framing.

It is the lockstep run without its two processes. The simulated side is the `Simulator`
`sitl serve` runs (plant from its own airframe, sensors with attitude and gyro noise, the
motion-capture stream at its rate with its latency, losses and dropouts, the emulated PX4
with its bridge and failsafe); the companion's side is what shapes each command in
`companion run`: `MocapInput` pairing the mocap frames with attitude samples by arrival
and placing them on the control clock, `companion.flight.step.CompanionStep` (the flight
session's tick with its watchdogs, when to forward vision, what to log), the same
MOTOR_COMMAND. Messages go between them as the objects
pymavlink would have decoded (mocap frames as their datagrams); the handshake (streams,
arm, OFFBOARD) is the runtime's, answered at once. So for a scenario and seed it flies what
the lockstep MAVLink run flies, deterministically, at several times its speed; campaigns
and most tests use it.

When the companion stops commanding (a watchdog), the simulator flies on under the emulated
flight controller's failsafe until it disarms (at most `FAILSAFE_HORIZON_S`), as the
SITL would; the metrics score the companion's ticks.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.config.vehicle import Vehicle, load_vehicle
from companion.control.controller import ControllerOptions
from companion.flight.metrics import (CRASH_POSITION_ERROR_M, CRASH_TILT_RAD, LANDING_START_WINDOW_S, failure_metrics,
                                      landing_crash, landing_error_limit_m, score_touchdown, tracking_metrics)
from companion.flight.plan import Phase
from companion.flight.session import FlightSession, controller_options, mission_metrics_mask
from companion.flight.step import CompanionStep
from companion.flight.attitude_metrics import geometric_metrics
from companion.flightlog.recorder import FlightRecorder
from companion.links import mocap_datagram
from companion.links.mocap_input import MocapInput
from companion.links.fc.interface import BRIDGE_STATUS_RATE_HZ, OWN_COMPID
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import (MSG_ID_BRIDGE_STATUS, MotorCommandFlags, make_mavlink, motor_command_message,
                                      output_scale)
from sitl.flight_controller import px4
from sitl.scenario import Scenario, airframe_for, check_rates
from sitl.plant.deck_metrics import deck_metrics
from sitl.simulator import MOCAP, Simulator
from sitl.sitl_log import SitlLog, open_sim_log

MISSION_SLACK_S = 10.0  # a flight that has not landed this long after its plan ends stops
FAILSAFE_HORIZON_S = 30.0  # the flight controller's failsafe is flown this long at most


@dataclass
class SimResult:
    metrics: dict
    series: dict[str, np.ndarray] = field(repr=False)


class _Companion:
    """The companion's side of the loop: the messages it would send, as objects."""

    def __init__(self, sim: Simulator, vehicle: Vehicle, target_body: int | None = None) -> None:
        self.sim = sim
        self.mav = make_mavlink(srcSystem=1, srcComponent=OWN_COMPID)
        self.mocap = MocapInput(None, target_body)  # (.target: the body a mission with [landing] lands on)
        self.attitude = None  # the newest ATTITUDE message delivered
        self.attitude_quaternion = None  # the newest ATTITUDE_QUATERNION (streamed for the geometric mode)
        self._arrival = 0  # delivery order stands in for the arrival stamps
        esc = vehicle.esc
        self.scale = output_scale(esc.reversible, esc.pwm_min_us, esc.pwm_max_us)
        self.seq = 0

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.sim.handle(self.mav.command_long_encode(px4.SYSTEM_ID, px4.COMPONENT_ID, command, 0, *p))

    def deliver(self) -> None:
        """Take what the simulator sent, in its order: mocap datagrams to the mocap input
        (as the kernel would stamp their arrival), attitude samples noted there."""
        for channel, payload in self.sim.take_outputs():
            self._arrival += 1
            if channel == MOCAP:
                self.mocap.route(mocap_datagram.decode(payload), self._arrival)
            elif payload.get_msgId() == mavlink.MAVLINK_MSG_ID_ATTITUDE:
                self.attitude = payload
                self.mocap.note_attitude(payload.time_boot_ms * 1e-3, self._arrival)
            elif payload.get_msgId() == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
                self.attitude_quaternion = payload  # the same sample as its ATTITUDE

    def send_motors(self, pwm: np.ndarray, time_usec: int, failure_mode: int) -> None:
        self.seq += 1
        flags = int(MotorCommandFlags.FAILURE_RECOVERY) if failure_mode else 0
        self.sim.handle(motor_command_message(self.mav, px4.SYSTEM_ID, px4.COMPONENT_ID, self.seq, time_usec,
                                              pwm.tolist(), self.scale, flags))

    def send_vision(self) -> None:
        sample, t = self.mocap.newest, self.mocap.newest_control_time
        if sample is not None:
            self.sim.handle(self.mav.vision_position_estimate_encode(round(t * 1e6), *sample.position, 0.0, 0.0, 0.0))


def _warm_up(session: FlightSession, vehicle: Vehicle, scenario: Scenario, seed: int, parameters=None) -> None:
    """Load (or compile) the kernels first, so `wall_s` measures flying."""
    session.warm_up()
    sim = Simulator(vehicle, scenario, seed, frozen=False, parameters=parameters)
    sim.advance_to(sim.grid_us * 20)
    sim.plant.true_disturbances(0.0)  # what a /truth record adds
    copy.deepcopy(sim.plant)


def simulate(
    scenario: Scenario,
    vehicle: Vehicle | None = None,
    seed: int | None = None,
    options: ControllerOptions | None = None,
    stop_on_crash: bool = True,
    log_path: str | Path | None = None,
    parameters=None,
) -> SimResult:
    """Fly `scenario` in one loop; with `log_path`, record the flight to MCAP (sim epoch).

    `vehicle` is the companion's vehicle file (default the scenario's); the plant flies the
    scenario's airframe (`sitl.scenario.airframe_for`), scaled by its mismatch. `parameters`:
    the emulated PX4's (`sitl.flight_controller.parameters.Px4Parameters`; default: set up
    for the vehicle)."""
    vehicle = vehicle or load_vehicle(scenario.vehicle)
    mission = scenario.mission
    options = options or controller_options(mission, vehicle)
    check_rates(scenario, options.rate_hz)
    seed = scenario.seed if seed is None else seed
    session = FlightSession(vehicle, mission, options)
    _warm_up(session, vehicle, scenario, seed, parameters)

    log = None
    if log_path is not None:
        log = open_sim_log(log_path, scenario, vehicle, seed, runner="in-process",
                           airframe_path=airframe_for(scenario, vehicle).path)
    sim = Simulator(vehicle, scenario, seed, frozen=True, log=SitlLog(log, owns_log=False) if log else None,
                    parameters=parameters)
    comp = _Companion(sim, vehicle, mission.landing.target_body if mission.landing is not None else None)
    # the geometric mode (also as a flip recovery's) flies on the quaternion: stream it with every sample
    geometric = options.attitude == "geometric" or vehicle.control.flip_recovery_tilt_rad > 0
    _handshake(sim, comp, session.period_s, geometric)
    step = CompanionStep(session)
    step.begin(sim.now_s, comp.mocap.newest.position)
    wall0 = time.perf_counter()
    flight = _tick_loop(sim, comp, step, geometric, stop_on_crash, log)
    if flight.stop is not None and flight.stop != "crash":
        stopped_at = sim.now_s
        _request_failsafe(session, comp)
        _fly_failsafe(sim, comp)
        if not sim.autopilot.armed:
            flight.fc_disarmed_after_s = sim.now_s - stopped_at
    flight.wall_s = time.perf_counter() - wall0
    if log is not None:
        t_end = round(sim.now_s * 1e9)
        if session.phase != flight.logged_phase:
            log.write("/mission", t_end, {"t": t_end * 1e-9, "phase": session.phase.value})
        if flight.stop:
            log.event(t_end, "crash" if flight.stop == "crash" else "stopped", reason=flight.stop)
        sim.log.close()
        log.close()
    return SimResult(_metrics(scenario, vehicle, seed, session, sim.plant, flight, geometric), flight.series)


def _handshake(sim: Simulator, comp: _Companion, period_s: float, geometric: bool) -> None:
    """The runtime's handshake (`companion.runtime.process`): streams, wait for attitude and
    mocap, arm, companion control; each answered at once."""
    comp.deliver()
    for msg_id, interval in ((mavlink.MAVLINK_MSG_ID_ATTITUDE, round(period_s * 1e6)),
                             (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, round(period_s * 1e6) if geometric else -1),
                             (MSG_ID_BRIDGE_STATUS, round(1e6 / BRIDGE_STATUS_RATE_HZ))):
        comp.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)
    comp.deliver()
    # wait for attitude and mocap as the runtime does, while the frozen clock repeats them
    clock_us = 0
    while comp.attitude is None or comp.mocap.newest is None:
        clock_us = sim.frozen_next_us()
        sim.frozen_tick(clock_us)
        comp.deliver()
        if clock_us > 1_000_000:
            raise RuntimeError("no attitude or mocap from the simulated flight controller")
    comp.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    comp.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4.MAIN_OFFBOARD)
    comp.deliver()
    if sim.frozen or comp.mocap.newest is None:
        raise RuntimeError("the simulated flight controller did not enter companion control")


@dataclass
class _Flight:
    """What the tick loop leaves for the metrics: one row a commanded tick."""

    series: dict[str, np.ndarray]
    stop: str | None = None  # why the companion stopped, None: landed and disarmed
    logged_phase: Phase | None = None  # the phase the log's /mission has last said
    wall_s: float = 0.0
    fc_disarmed_after_s: float | None = None  # None: still armed at the failsafe horizon (or no stop)


def _series(n_ticks: int, n: int) -> dict[str, np.ndarray]:
    return {
        "t": np.zeros(n_ticks), "position": np.zeros((n_ticks, 3)), "position_ref": np.zeros((n_ticks, 3)),
        "euler": np.zeros((n_ticks, 3)), "euler_ref": np.zeros((n_ticks, 3)), "tilt": np.zeros(n_ticks),
        "yaw_ref": np.zeros(n_ticks), "spin_rate": np.zeros(n_ticks), "tilt_error": np.zeros(n_ticks),
        "sigma_rho": np.zeros((n_ticks, 3)), "varsigma_xi": np.zeros((n_ticks, 3)),
        "pwm": np.zeros((n_ticks, n)), "w_model": np.zeros((n_ticks, n)), "w_true": np.zeros((n_ticks, n)),
        "psi": np.zeros(n_ticks),
    }


class _CrashWatch:
    """The crash rule, tick by tick (`stop_on_crash`), as the metrics score it afterwards:
    the error limit `CRASH_POSITION_ERROR_M`, a landing's on top of its start
    (`companion.flight.metrics.landing_error_limit_m`, with the running largest error of the
    start window), and the tilt (not in the geometric mode, which flies any tilt)."""

    def __init__(self, landing: bool, geometric: bool) -> None:
        self.landing, self.geometric = landing, geometric
        self._first: float | None = None
        self._start_error = 0.0

    def crashed(self, tau: float, error: float, tilt: float) -> bool:
        limit = CRASH_POSITION_ERROR_M
        if self.landing:
            if self._first is None:
                self._first = tau
            if tau <= self._first + LANDING_START_WINDOW_S:
                self._start_error = max(self._start_error, error)
            limit = landing_error_limit_m(self._start_error)
        return error > limit or (tilt > CRASH_TILT_RAD and not self.geometric)


def _tick_loop(sim: Simulator, comp: _Companion, step: CompanionStep, geometric: bool, stop_on_crash: bool,
               log) -> _Flight:
    """The companion's ticks, one per attitude sample, until it lands and disarms, stops,
    crashes (with `stop_on_crash`) or the plan's end is `MISSION_SLACK_S` past."""
    session, plant = step.session, sim.plant
    t0, T = session.t_start, session.period_s
    n_ticks = int(round((session.plan.land_end_s + MISSION_SLACK_S) / T)) + 1
    rec = _series(n_ticks, session.vehicle.n_rotors)
    flight = _Flight(rec)
    recorder = FlightRecorder(log, session) if log is not None else None
    position, rotor_speeds = plant.position, plant.rotor_speeds  # live views
    watch = _CrashWatch(session.landing is not None, geometric)
    k = 0  # rows: the commanded ticks
    for _ in range(n_ticks):
        sim.advance_to(sim.next_attitude_us())
        comp.deliver()
        msg, mq = comp.attitude, comp.attitude_quaternion
        t = msg.time_boot_ms * 1e-3
        q = np.array([mq.q1, mq.q2, mq.q3, mq.q4]) if geometric and mq.time_boot_ms == msg.time_boot_ms else None
        mocap, target_input = comp.mocap, comp.mocap.target
        sample = mocap.take()
        target = target_input.take() if target_input is not None else None
        res = step.on_attitude(t, np.array([msg.roll, msg.pitch, msg.yaw]), q,
                               sample.position if sample is not None else None, mocap.age(t), mocap.newest.position,
                               target=target.position if target is not None else None,
                               target_age_s=target_input.age_on(mocap.clock, t) if target_input is not None
                               else math.inf)
        if res.pwm is None:
            if res.stopped:
                flight.stop = res.reason or session.phase.value
                break
            continue  # a dropped sample: no command, no row
        comp.send_motors(res.pwm, round(t * 1e6), res.recovery)
        phase = step.finish()
        if res.vision_due:
            comp.send_vision()
        c = session.controller  # (a flip recovery switches to the geometric one)
        euler, tilt = plant.attitude_truth()
        rec["t"][k] = t - t0
        rec["position"][k] = position
        rec["position_ref"][k] = res.log.ref[0]
        rec["euler"][k] = euler
        rec["euler_ref"][k] = c.attitude_reference[0]
        rec["tilt"][k] = tilt
        rec["yaw_ref"][k] = res.log.yaw
        rec["spin_rate"][k] = c.output.spin_rate
        rec["tilt_error"][k] = c.output.tilt_error
        rec["sigma_rho"][k] = c.translational_disturbance
        rec["varsigma_xi"][k] = c.rotational_disturbance
        rec["pwm"][k] = res.pwm
        rec["w_model"][k] = c.rotor_speeds_model
        rec["w_true"][k] = rotor_speeds
        if c.options.attitude == "geometric":
            rec["psi"][k] = c.output.psi
        k += 1
        if log is not None:
            if phase != flight.logged_phase:
                flight.logged_phase = phase
                log.write("/mission", round(t * 1e9), {"t": t, "phase": phase.value})
            for t_event, kind, detail in res.events:  # the landing manoeuvre's steps
                log.event(round(t_event * 1e9), kind, **detail)
            recorder.record(res.log, comp.seq)
            sim.log.write_pending()
        if stop_on_crash and watch.crashed(t - t0, _distance(position, res.log.ref[0]), tilt):
            flight.stop = "crash"
            break
        if session.ready_to_disarm:
            comp.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
            if not sim.autopilot.armed:
                session.disarmed()
            else:
                flight.stop = "disarm refused after landing"
            break
    else:
        flight.stop = f"not landed {MISSION_SLACK_S:g} s after the plan's end"
    flight.series = {key: v[:k] for key, v in rec.items()}
    return flight


def _metrics(scenario: Scenario, vehicle: Vehicle, seed: int, session: FlightSession, plant, flight: _Flight,
             geometric: bool) -> dict:
    """The flight's metrics (`companion sim --metrics`), scored on the companion's ticks."""
    rec, mission, T = flight.series, scenario.mission, session.period_s
    ticks = len(rec["t"])
    scored = mission_metrics_mask(rec["t"], 0.0, session.plan)
    if session.landing is not None:  # approach and descent, no track phase: unscored, as the review of its log
        scored[:] = False
    metrics = tracking_metrics(rec["t"], rec["position"], rec["position_ref"], rec["euler"], rec["euler_ref"],
                               rec["tilt"], scored=scored, crash_tilt_rad=math.pi + 1.0 if geometric else CRASH_TILT_RAD)
    error = np.linalg.norm(rec["position"] - rec["position_ref"], axis=1)
    if session.landing is not None:  # (the approach starts far from the deck)
        metrics.update(landing_crash(rec["t"], error, rec["tilt"]))
    if session.flip_recovery_at is not None or vehicle.control.flip_recovery_tilt_rad > 0:
        metrics["flip_recovery_at_s"] = session.flip_recovery_at
    if geometric:
        metrics.update(geometric_metrics(rec["t"], rec["psi"], rec["position"], rec["position_ref"], scored,
                                         session.plan.ground_z))
    wall = flight.wall_s
    metrics.update({
        "scenario": scenario.name, "mission": mission.name, "vehicle": vehicle.name, "seed": seed,
        "duration_s": ticks * T, "ticks": ticks, "wall_s": wall,
        "realtime_factor": ticks * T / wall if wall > 0 else float("inf"),
        "landed": session.phase.value == "done",
        "touchdown_speed_m_s": plant.touchdown_speed,
    })
    if scenario.deck is not None:
        metrics.update(deck_metrics(plant, session))
    score_touchdown(metrics)  # (on a deck: the speed relative to it)
    stop = flight.stop
    if stop and stop != "crash":
        metrics["stop_reason"] = stop
        metrics["fc_disarmed_after_stop_s"] = flight.fc_disarmed_after_s  # None: still armed at the failsafe horizon
    failure_time = scenario.failures[0].time_s if scenario.failures else None
    if session.detector is not None:
        d = session.detector
        metrics.update(failure_metrics(rec["t"], error, failure_time, d.detected_at, d.isolated_at,
                                       d.isolated_rotor, metrics["crashed"], position=rec["position"],
                                       yaw=rec["euler"][:, 2], yaw_ref=rec["yaw_ref"]))
        metrics["seed_isolated_rotor"] = d.argmin_at_detection or None
        metrics["lyapunov_detected_at_s"] = d.lyapunov_detected_at
    if session.baseline is not None:
        b = session.baseline
        metrics["baseline_detected_rotor"] = b.failed_rotor or None
        metrics["baseline_detected_at_s"] = b.failed_at
        metrics["baseline_false_alarms"] = int(b.failed_at is not None and (failure_time is None or b.failed_at < failure_time
                                                                            or b.failed_rotor != scenario.failures[0].rotor))
    return metrics


def _request_failsafe(session: FlightSession, comp: _Companion) -> None:
    """What the runtime tells the flight controller when it stops with a rotor out
    (`FlightSession.failsafe_request`): terminate (a forced disarm) or land."""
    if session.failsafe_request == "terminate":
        comp.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, px4.DISARM_FORCE_MAGIC)
    elif session.failsafe_request == "land":
        comp.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4.MAIN_AUTO,
                     px4.SUB_AUTO_LAND)
    comp.deliver()


def _fly_failsafe(sim: Simulator, comp: _Companion) -> None:
    """The companion has stopped: the flight controller's failsafe flies until it disarms."""
    end_us = sim.now_us + round(FAILSAFE_HORIZON_S * 1e6)
    step_us = 10 * sim.grid_us
    while sim.autopilot.armed and sim.now_us < end_us:
        sim.advance_to(sim.now_us + step_us)
        comp.deliver()
        if sim.log is not None:
            sim.log.write_pending()


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)
