"""In-process simulation: the companion's flight session and the plant in one loop, no I/O.

Deterministic for a given scenario and seed. Each control tick: sample the sensors at
t_k (position noise first, then attitude, as the SITL does), run the same
`FlightSession.tick` the companion runtime runs, hold its pulses on the plant for one
period. A scenario with a `[mission]` starts on the ground, takes off, flies and lands
(arming is instantaneous here); otherwise it starts hovering at the trajectory's start.
This is the reference the MAVLink SITL path is compared against.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.control.controller import ControllerOptions
from companion.flightlog.writer import FlightLog
from companion.flight.metrics import CRASH_POSITION_ERROR_M, CRASH_TILT_RAD, failure_metrics, tracking_metrics
from companion.flightlog.recorder import FlightRecorder
from companion.flight.session import FlightSession, controller_options, mission_metrics_mask
from companion.config.scenario import Scenario, check_rates
from companion.config.vehicle import Vehicle, load_vehicle
from sitl.sensors import Sensors
from sitl.plant import dynamics as plant
from sitl.plant.vehicle import SimulatedVehicle

MISSION_SLACK_S = 10.0  # a mission that has not landed this long after its plan ends stops


@dataclass
class SimResult:
    metrics: dict
    series: dict[str, np.ndarray] = field(repr=False)


def open_sim_log(path: str | Path, scenario: Scenario, vehicle: Vehicle, seed: int, runner: str) -> FlightLog:
    """A flight log on the simulation epoch, with the vehicle and scenario files attached."""
    log = FlightLog(path, epoch="sim", metadata={
        "vehicle": vehicle.name, "scenario": scenario.name, "seed": seed, "runner": runner,
        "n_rotors": vehicle.n_rotors, "control_rate_hz": scenario.control_rate_hz or vehicle.control.rate_hz,
    })
    for f in (vehicle.path, scenario.path):
        if f is not None:
            log.attach(0, f.name, f.read_bytes(), "application/toml")
    return log


def truth_message(sim: SimulatedVehicle, t: float, x: np.ndarray, rotor_speeds: np.ndarray, failed_rotor: int) -> dict:
    """The `/truth` message of `sim`'s plant at t (s), from its state vector `x` (13,) and
    rotor speeds (rad/s) then (the plant's own arrays, or a copy taken at t)."""
    rot, tr = sim.true_disturbances(t)
    euler, _ = plant.euler_and_tilt(x)
    return {"t": t, "position": x[0:3], "velocity": x[3:6], "quaternion": x[6:10], "euler": euler,
            "body_rates": x[10:13], "rotor_speeds": rotor_speeds, "disturbance_rotation": rot,
            "disturbance_translation": tr, "failed_rotor": failed_rotor}


def log_truth(log: FlightLog, t_ns: int, sim: SimulatedVehicle) -> None:
    log.write("/truth", t_ns, truth_message(sim, t_ns * 1e-9, sim.state.x, sim.rotor_speeds, sim.failed_rotor))


def start_state(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """(position, velocity, yaw, on_ground) the vehicle starts in, as the SITL uses too."""
    ref0, yaw0, _ = scenario.trajectory.build().sample(0.0)
    p0 = np.array(scenario.start_position, float) if scenario.start_position is not None else ref0[0].copy()
    if scenario.mission is not None:
        p0[2] = 0.0
        return p0, np.zeros(3), yaw0, True
    return p0, ref0[1].copy(), yaw0, False


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


def _warm_up(session: FlightSession, sim: SimulatedVehicle) -> None:
    """Load (or compile) the kernels first, so `wall_s` measures flying."""
    session.warm_up()
    v = copy.deepcopy(sim)
    v.advance(np.full(v.vehicle.n_rotors, v.vehicle.esc.pwm_min_us), session.period_s)
    v.true_disturbances(0.0)  # what a /truth record adds


def simulate(
    scenario: Scenario,
    vehicle: Vehicle | None = None,
    seed: int | None = None,
    options: ControllerOptions | None = None,
    stop_on_crash: bool = True,
    log_path: str | Path | None = None,
    plant_vehicle: Vehicle | None = None,
) -> SimResult:
    """Fly `scenario` in one loop; with `log_path`, record the flight to MCAP (sim epoch).

    `vehicle` is what the companion believes (its vehicle file); the plant is built from
    `plant_vehicle` when given (e.g. the true airframe behind a calibrated file), else from
    the same file, then scaled by the scenario's mismatch."""
    vehicle = vehicle or load_vehicle(scenario.vehicle)
    options = options or controller_options(scenario, vehicle)
    check_rates(scenario, options.rate_hz)
    seed = scenario.seed if seed is None else seed
    session = FlightSession(vehicle, scenario, options)
    controller = session.controller
    sim = SimulatedVehicle(plant_vehicle or vehicle, scenario)
    sensors = Sensors(scenario.position_noise_m, scenario.attitude_noise_rad, np.random.default_rng(seed))
    T = session.period_s

    p0, v0, yaw0, on_ground = start_state(scenario)
    if on_ground:
        sim.reset_landed(p0, yaw0)
    else:
        sim.reset_hover(p0, v0, yaw0)
    session.begin(0.0, p0, on_ground)
    horizon = session.plan.land_end_s + MISSION_SLACK_S if session.plan else scenario.duration_s
    n_ticks = int(round(horizon / T))
    n = vehicle.n_rotors
    rec = {
        "t": np.zeros(n_ticks), "position": np.zeros((n_ticks, 3)), "position_ref": np.zeros((n_ticks, 3)),
        "euler": np.zeros((n_ticks, 3)), "euler_ref": np.zeros((n_ticks, 3)), "tilt": np.zeros(n_ticks),
        "sigma_rho": np.zeros((n_ticks, 3)), "varsigma_xi": np.zeros((n_ticks, 3)),
        "pwm": np.zeros((n_ticks, n)), "w_model": np.zeros((n_ticks, n)), "w_true": np.zeros((n_ticks, n)),
    }
    log = recorder = None
    if log_path is not None:
        log = open_sim_log(log_path, scenario, vehicle, seed, runner="in-process")
        recorder = FlightRecorder(log, session)
    failures = sorted(scenario.failures, key=lambda f: f.time_s)
    phase = None
    landed = sim.landed
    _warm_up(session, sim)
    X_t, X_r, w_model = controller.state.Xt, controller.state.Xr, controller.state.w_model
    position, quaternion, rotor_speeds = sim.position, sim.quaternion, sim.rotor_speeds  # live views
    wall0 = time.perf_counter()
    ticks = 0
    stop = None
    for k in range(n_ticks):
        t = k * T
        p_meas = sensors.position(position)
        _, eta_meas = sensors.attitude(quaternion)
        res = session.tick(t, p_meas, eta_meas, 0.0)
        session.finish_tick()
        if res.pwm is None:
            stop = res.reason or session.phase.value
            break
        a = controller.active
        out = controller.output
        euler, tilt = sim.attitude_truth()
        rec["t"][k] = t
        rec["position"][k] = position
        rec["position_ref"][k] = res.ref[0]
        rec["euler"][k] = euler
        rec["euler_ref"][k] = out.eta_r[a]
        rec["tilt"][k] = tilt
        rec["sigma_rho"][k] = X_t[a, :, 2]
        rec["varsigma_xi"][k] = X_r[a, :, 2]
        rec["pwm"][k] = res.pwm
        rec["w_model"][k] = w_model
        rec["w_true"][k] = rotor_speeds
        ticks = k + 1
        if log is not None:
            t_ns = round(t * 1e9)
            if session.phase != phase:
                phase = session.phase
                log.write("/mission", t_ns, {"t": t, "phase": phase.value})
            recorder.tick(t_ns, p_meas, eta_meas, None, res.ref, res.yaw, seq=k)
            log_truth(log, t_ns, sim)
            while failures and failures[0].time_s <= t:
                log.event(round(failures[0].time_s * 1e9), "rotor_failure_injected", rotor=failures.pop(0).rotor)
            if sim.landed != landed:
                landed = sim.landed
                if landed:  # as the SITL logs it
                    log.event(t_ns, "touchdown", speed_m_s=sim.touchdown_speed)
        if stop_on_crash and (tilt > CRASH_TILT_RAD or _distance(position, res.ref[0]) > CRASH_POSITION_ERROR_M):
            stop = "crash"
            break
        sim.advance(res.pwm, T)
        if session.ready_to_disarm:
            session.disarmed()
            break
        if session.finished:
            break
    wall = time.perf_counter() - wall0
    if log is not None:
        t_end = round(ticks * T * 1e9)
        if session.phase != phase:
            log.write("/mission", t_end, {"t": t_end * 1e-9, "phase": session.phase.value})
        if stop:
            log.event(round(ticks * T * 1e9), "crash" if stop == "crash" else "stopped", reason=stop)
        log.close()
    rec = {key: v[:ticks] for key, v in rec.items()}
    scored = mission_metrics_mask(rec["t"], 0.0, session.plan)
    metrics = tracking_metrics(rec["t"], rec["position"], rec["position_ref"], rec["euler"], rec["euler_ref"],
                               rec["tilt"], scored=scored)
    metrics.update({
        "scenario": scenario.name, "vehicle": vehicle.name, "seed": seed,
        "duration_s": ticks * T, "ticks": ticks, "wall_s": wall,
        "realtime_factor": ticks * T / wall if wall > 0 else float("inf"),
    })
    if session.plan is not None:
        metrics["landed"] = session.phase.value == "done"
        metrics["touchdown_speed_m_s"] = sim.touchdown_speed
    if stop and stop != "crash":
        metrics["stop_reason"] = stop
    if session.detector is not None:
        d = session.detector
        error = np.linalg.norm(rec["position"] - rec["position_ref"], axis=1)
        failure_time = scenario.failures[0].time_s if scenario.failures else None
        metrics.update(failure_metrics(rec["t"], error, failure_time, d.detected_at, d.isolated_at,
                                       d.isolated_rotor, metrics["crashed"]))
        metrics["seed_isolated_rotor"] = d.argmin_at_detection or None
        metrics["lyapunov_detected_at_s"] = d.lyapunov_detected_at
    if session.baseline is not None:
        b = session.baseline
        failure_time = scenario.failures[0].time_s if scenario.failures else None
        metrics["baseline_detected_rotor"] = b.failed_rotor or None
        metrics["baseline_detected_at_s"] = b.failed_at
        metrics["baseline_false_alarms"] = int(b.failed_at is not None and (failure_time is None or b.failed_at < failure_time
                                                                            or b.failed_rotor != scenario.failures[0].rotor))
    return SimResult(metrics, rec)
