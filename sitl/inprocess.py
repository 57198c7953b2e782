"""In-process simulation: the companion's controller and the plant in one loop, no I/O.

Deterministic for a given scenario and seed. Each control tick: sample the sensors at
t_k, run the controller, hold its pulses on the plant for one period. This is the
reference the MAVLink SITL path is compared against (same semantics in lockstep).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.controller import ControllerOptions, FlightController
from companion.flight_metrics import CRASH_POSITION_ERROR_M, CRASH_TILT_RAD, tracking_metrics
from companion.flight_log import FlightLog
from companion.flight_recorder import FlightRecorder
from companion.scenario import Scenario, check_rates
from companion.vehicle import Vehicle, load_vehicle
from sitl.sensors import Sensors
from sitl.simulated_vehicle import SimulatedVehicle


@dataclass
class SimResult:
    metrics: dict
    series: dict[str, np.ndarray] = field(repr=False)


def controller_options(scenario: Scenario, vehicle: Vehicle, **overrides) -> ControllerOptions:
    o = scenario.observer
    base = dict(
        discretisation=o.discretisation,
        actuator_model=o.actuator_model,
        use_disturbance_estimates=o.estimates_in_control,
        rate_hz=scenario.control_rate_hz or vehicle.control.rate_hz,
    )
    base.update(overrides)
    return ControllerOptions(**base)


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


def log_truth(log: FlightLog, t_ns: int, sim: SimulatedVehicle) -> None:
    t = t_ns * 1e-9
    rot, tr = sim.true_disturbances(t)
    euler, _ = sim.attitude_truth()
    log.write("/truth", t_ns, {"t": t, "position": sim.position, "velocity": sim.velocity, "quaternion": sim.quaternion,
                               "euler": euler, "body_rates": sim.body_rates, "rotor_speeds": sim.rotor_speeds,
                               "disturbance_rotation": rot, "disturbance_translation": tr, "failed_rotor": sim.failed_rotor})


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


def _warm_up(controller: FlightController, sim: SimulatedVehicle, p0: np.ndarray, ref0: np.ndarray) -> None:
    """Load (or compile) the kernels on throwaway copies, so `wall_s` measures flying."""
    c, v = copy.deepcopy(controller), copy.deepcopy(sim)
    out = c.step(p0, np.zeros(3), ref0, 0.0, 0.0)
    v.advance(out.pwm, c.period_s)


def simulate(
    scenario: Scenario,
    vehicle: Vehicle | None = None,
    seed: int | None = None,
    options: ControllerOptions | None = None,
    stop_on_crash: bool = True,
    log_path: str | Path | None = None,
) -> SimResult:
    """Fly `scenario` in one loop; with `log_path`, record the flight to MCAP (sim epoch)."""
    vehicle = vehicle or load_vehicle(scenario.vehicle)
    options = options or controller_options(scenario, vehicle)
    check_rates(scenario, options.rate_hz)
    seed = scenario.seed if seed is None else seed
    controller = FlightController(vehicle, options)
    sim = SimulatedVehicle(vehicle, scenario)
    sensors = Sensors(scenario.position_noise_m, scenario.attitude_noise_rad, np.random.default_rng(seed))
    trajectory = scenario.trajectory.build()
    T = controller.period_s
    ref0, yaw0, _ = trajectory.sample(0.0)
    p0 = np.array(scenario.start_position) if scenario.start_position is not None else ref0[0]
    controller.reset(p0, ref0[1], sim.reset_hover(p0, ref0[1], yaw0))

    n_ticks = int(round(scenario.duration_s / T))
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
        recorder = FlightRecorder(log, controller)
        log.write("/mission", 0, {"t": 0.0, "phase": "track"})
    failures = sorted(scenario.failures, key=lambda f: f.time_s)
    _warm_up(controller, sim, p0, ref0)
    wall0 = time.perf_counter()
    ticks = 0
    X_t, X_r, w_model = controller.state.Xt, controller.state.Xr, controller.state.w_model
    position, quaternion, rotor_speeds = sim.position, sim.quaternion, sim.rotor_speeds  # live views
    for k in range(n_ticks):
        t = k * T
        p_meas = sensors.position(position)
        _, eta_meas = sensors.attitude(quaternion)
        ref, yaw, yaw_rate = trajectory.sample(t)
        out = controller.step(p_meas, eta_meas, ref, yaw, yaw_rate)
        a = controller.active
        euler, tilt = sim.attitude_truth()
        rec["t"][k] = t
        rec["position"][k] = position
        rec["position_ref"][k] = ref[0]
        rec["euler"][k] = euler
        rec["euler_ref"][k] = out.eta_r[a]
        rec["tilt"][k] = tilt
        rec["sigma_rho"][k] = X_t[a, :, 2]
        rec["varsigma_xi"][k] = X_r[a, :, 2]
        rec["pwm"][k] = out.pwm
        rec["w_model"][k] = w_model
        rec["w_true"][k] = rotor_speeds
        ticks = k + 1
        if log is not None:
            t_ns = round(t * 1e9)
            recorder.tick(t_ns, p_meas, eta_meas, None, ref, yaw, seq=k)
            log_truth(log, t_ns, sim)
            while failures and failures[0].time_s <= t:
                log.event(round(failures[0].time_s * 1e9), "rotor_failure_injected", rotor=failures.pop(0).rotor)
        if stop_on_crash and (tilt > CRASH_TILT_RAD or _distance(position, ref[0]) > CRASH_POSITION_ERROR_M):
            break
        sim.advance(out.pwm, T)
    wall = time.perf_counter() - wall0
    if log is not None:
        if ticks < n_ticks:
            log.event(round(ticks * T * 1e9), "crash", tilt_deg=math.degrees(tilt))
        log.close()
    rec = {key: v[:ticks] for key, v in rec.items()}
    metrics = tracking_metrics(rec["t"], rec["position"], rec["position_ref"], rec["euler"], rec["euler_ref"], rec["tilt"])
    metrics.update({
        "scenario": scenario.name, "vehicle": vehicle.name, "seed": seed,
        "duration_s": ticks * T, "ticks": ticks, "wall_s": wall,
        "realtime_factor": ticks * T / wall if wall > 0 else float("inf"),
    })
    return SimResult(metrics, rec)
