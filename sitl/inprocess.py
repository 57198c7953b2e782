"""In-process simulation: the SITL's simulator and the companion's flight session in one
loop, with no sockets and no framing.

It is the lockstep run without its two processes. The simulated side is the `Simulator`
`sitl serve` runs (plant from its own airframe, sensors with attitude and gyro noise, the
motion-capture stream at its rate with its latency, losses and dropouts, the emulated PX4
with its bridge and failsafe); the companion's side is what shapes each command in
`companion run`: `MocapInput` pairing the mocap frames with attitude samples by arrival
and placing them on the control clock, `FlightSession.tick` with its watchdogs, the same
MOTOR_COMMAND, vision forwarded at the same rate. Messages go between them as the objects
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
from companion.flight.metrics import (CRASH_POSITION_ERROR_M, CRASH_TILT_RAD, failure_metrics, score_touchdown,
                                      tracking_metrics)
from companion.flight.session import FlightSession, controller_options, mission_metrics_mask
from companion.flight.attitude_metrics import geometric_metrics
from companion.flightlog.recorder import FlightRecorder
from companion.links import mocap_datagram
from companion.links.mocap_input import MocapInput
from companion.links.fc.interface import BRIDGE_STATUS_RATE_HZ, OWN_COMPID
from companion.runtime.process import vision_due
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
    controller = session.controller
    T = session.period_s
    _warm_up(session, vehicle, scenario, seed, parameters)

    log = recorder = sitl_log = None
    if log_path is not None:
        log = open_sim_log(log_path, scenario, vehicle, seed, runner="in-process",
                           airframe_path=airframe_for(scenario, vehicle).path)
        recorder = FlightRecorder(log, session)
        sitl_log = SitlLog(log, owns_log=False)
    sim = Simulator(vehicle, scenario, seed, frozen=True, log=sitl_log, parameters=parameters)
    plant = sim.plant
    comp = _Companion(sim, vehicle, mission.landing.target_body if mission.landing is not None else None)

    # the runtime's handshake: streams, arm, companion control (each answered at once)
    comp.deliver()
    # the geometric mode (also as a flip recovery's) flies on the quaternion: stream it with every sample
    geometric = options.attitude == "geometric" or vehicle.control.flip_recovery_tilt_rad > 0
    for msg_id, interval in ((mavlink.MAVLINK_MSG_ID_ATTITUDE, round(T * 1e6)),
                             (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, round(T * 1e6) if geometric else -1),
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
    t0 = sim.now_s
    session.begin(t0, comp.mocap.newest.position)
    horizon = session.plan.land_end_s + MISSION_SLACK_S
    n_ticks = int(round(horizon / T)) + 1
    n = vehicle.n_rotors
    rec = {
        "t": np.zeros(n_ticks), "position": np.zeros((n_ticks, 3)), "position_ref": np.zeros((n_ticks, 3)),
        "euler": np.zeros((n_ticks, 3)), "euler_ref": np.zeros((n_ticks, 3)), "tilt": np.zeros(n_ticks),
        "yaw_ref": np.zeros(n_ticks), "spin_rate": np.zeros(n_ticks), "tilt_error": np.zeros(n_ticks),
        "sigma_rho": np.zeros((n_ticks, 3)), "varsigma_xi": np.zeros((n_ticks, 3)),
        "pwm": np.zeros((n_ticks, n)), "w_model": np.zeros((n_ticks, n)), "w_true": np.zeros((n_ticks, n)),
        "psi": np.zeros(n_ticks),
    }
    X_t, X_r, w_model = controller.state.Xt, controller.state.Xr, controller.state.w_model
    position, rotor_speeds = plant.position, plant.rotor_speeds  # live views
    phase = None
    crash_distance = None  # a landing on a target starts far from it (the seed: 10 m): the limit is on top of that
    vision_t = None
    ticks = 0
    stop = None
    wall0 = time.perf_counter()
    for k in range(n_ticks):
        t_us = sim.next_attitude_us()
        sim.advance_to(t_us)
        comp.deliver()
        msg = comp.attitude
        t = msg.time_boot_ms * 1e-3
        sample = comp.mocap.take()
        p_meas = sample.position if sample is not None else None
        eta = np.array([msg.roll, msg.pitch, msg.yaw])
        mq = comp.attitude_quaternion
        q = np.array([mq.q1, mq.q2, mq.q3, mq.q4]) if geometric and mq.time_boot_ms == msg.time_boot_ms else None
        age = comp.mocap.age(t)
        target_input = comp.mocap.target
        target = target_input.take() if target_input is not None else None
        res = session.tick(t, p_meas, eta, age, q, target=target.position if target is not None else None,
                           target_age_s=target_input.age_on(comp.mocap.clock, t) if target_input is not None else math.inf)
        if res.pwm is None:
            stop = res.reason or session.phase.value
            break
        if session.controller is not controller:  # a flip recovery switched to the geometric mode
            controller = session.controller
            X_t, X_r, w_model = controller.state.Xt, controller.state.Xr, controller.state.w_model
        comp.send_motors(res.pwm, round(t * 1e6), controller.mode)
        session.finish_tick()
        due, vision_t = vision_due(t, vision_t)
        if due:
            comp.send_vision()
        a = controller.active
        out = controller.output
        euler, tilt = plant.attitude_truth()
        tau = t - t0
        rec["t"][k] = tau
        rec["position"][k] = position
        rec["position_ref"][k] = res.ref[0]
        rec["euler"][k] = euler
        rec["euler_ref"][k] = out.eta_r[a]
        rec["tilt"][k] = tilt
        rec["yaw_ref"][k] = res.yaw
        rec["spin_rate"][k] = out.spin_rate
        rec["tilt_error"][k] = out.tilt_error
        rec["sigma_rho"][k] = X_t[a, :, 2]
        rec["varsigma_xi"][k] = X_r[a, :, 2]
        rec["pwm"][k] = res.pwm
        rec["w_model"][k] = w_model
        rec["w_true"][k] = rotor_speeds
        if controller.options.attitude == "geometric":
            rec["psi"][k] = out.psi
        ticks = k + 1
        if log is not None:
            t_ns = round(t * 1e9)
            if session.phase != phase:
                phase = session.phase
                log.write("/mission", t_ns, {"t": t, "phase": phase.value})
            for tau_e, kind, detail in session.events:  # the landing manoeuvre's steps
                log.event(round((t0 + tau_e) * 1e9), kind, **detail)
            if session.landing is not None:
                log.write("/target", t_ns, session.landing.log_message(t))
            recorder.tick(t_ns, p_meas if p_meas is not None else comp.mocap.newest.position, eta, q, res.ref,
                          res.yaw, seq=comp.seq, mocap_age_s=age)
            sitl_log.write_pending()
        session.events.clear()
        if crash_distance is None and (session.landing is None or target is not None):
            # (a landing: from its first sight of the target, whose distance is on top of the limit)
            crash_distance = CRASH_POSITION_ERROR_M + (_distance(position, target.position) if session.landing else 0.0)
        off = crash_distance is not None and _distance(position, res.ref[0]) > crash_distance
        if stop_on_crash and ((tilt > CRASH_TILT_RAD and not geometric) or off):
            stop = "crash"
            break
        if session.ready_to_disarm:
            comp.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
            if not sim.autopilot.armed:
                session.disarmed()
            else:
                stop = "disarm refused after landing"
            break
    else:
        stop = f"not landed {MISSION_SLACK_S:g} s after the plan's end"
    fc_disarmed_after = None
    if stop is not None and stop != "crash":
        stopped_at = sim.now_s
        _request_failsafe(session, comp)
        _fly_failsafe(sim, comp)
        if not sim.autopilot.armed:
            fc_disarmed_after = sim.now_s - stopped_at
    wall = time.perf_counter() - wall0
    if log is not None:
        t_end = round(sim.now_s * 1e9)
        if session.phase != phase:
            log.write("/mission", t_end, {"t": t_end * 1e-9, "phase": session.phase.value})
        if stop:
            log.event(t_end, "crash" if stop == "crash" else "stopped", reason=stop)
        sitl_log.close()
        log.close()
    rec = {key: v[:ticks] for key, v in rec.items()}
    scored = mission_metrics_mask(rec["t"], 0.0, session.plan)
    if session.landing is not None:  # approach and descent, no track phase: unscored, as the review of its log
        scored[:] = False
    metrics = tracking_metrics(rec["t"], rec["position"], rec["position_ref"], rec["euler"], rec["euler_ref"],
                               rec["tilt"], scored=scored, crash_tilt_rad=math.pi + 1.0 if geometric else CRASH_TILT_RAD)
    if session.landing is not None and crash_distance is not None:  # (the approach starts far from its reference)
        bad = (rec["tilt"] > CRASH_TILT_RAD) | (np.linalg.norm(rec["position"] - rec["position_ref"], axis=1) > crash_distance)
        metrics.update(crashed=bool(bad.any()), crash_time_s=float(rec["t"][np.argmax(bad)]) if bad.any() else None)
    if session.flip_recovery_at is not None or vehicle.control.flip_recovery_tilt_rad > 0:
        metrics["flip_recovery_at_s"] = session.flip_recovery_at
    if geometric:
        metrics.update(geometric_metrics(rec["t"], rec["psi"], rec["position"], rec["position_ref"], scored,
                                         session.plan.ground_z))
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
    if stop and stop != "crash":
        metrics["stop_reason"] = stop
        metrics["fc_disarmed_after_stop_s"] = fc_disarmed_after  # None: still armed at the failsafe horizon
    failure_time = scenario.failures[0].time_s if scenario.failures else None
    if session.detector is not None:
        d = session.detector
        error = np.linalg.norm(rec["position"] - rec["position_ref"], axis=1)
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
    return SimResult(metrics, rec)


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
