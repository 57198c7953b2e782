"""In-process simulation: the companion's controller and the plant in one loop, no I/O.

Deterministic for a given scenario and seed. Each control tick: sample the sensors at
t_k, run the controller, hold its pulses on the plant for one period. This is the
reference the MAVLink SITL path is compared against (same semantics in lockstep).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from companion.controller import ControllerOptions, FlightController
from companion.flight_metrics import tracking_metrics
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


def simulate(
    scenario: Scenario,
    vehicle: Vehicle | None = None,
    seed: int | None = None,
    options: ControllerOptions | None = None,
    stop_on_crash: bool = True,
) -> SimResult:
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
    wall0 = time.perf_counter()
    ticks = 0
    for k in range(n_ticks):
        t = k * T
        p_meas = sensors.position(sim.position)
        _, eta_meas = sensors.attitude(sim.quaternion)
        ref, yaw, yaw_rate = trajectory.sample(t)
        out = controller.step(p_meas, eta_meas, ref, yaw, yaw_rate)
        a = controller.active
        rec["t"][k] = t
        rec["position"][k] = sim.position
        rec["position_ref"][k] = ref[0]
        rec["euler"][k] = sim.euler
        rec["euler_ref"][k] = out.eta_r[a]
        rec["tilt"][k] = sim.tilt_rad
        rec["sigma_rho"][k] = controller.state.Xt[a, :, 2]
        rec["varsigma_xi"][k] = controller.state.Xr[a, :, 2]
        rec["pwm"][k] = out.pwm
        rec["w_model"][k] = controller.state.w_model
        rec["w_true"][k] = sim.rotor_speeds
        sim.advance(out.pwm, T)
        ticks = k + 1
        if stop_on_crash and (sim.tilt_rad > 1.4 or np.linalg.norm(sim.position - ref[0]) > 10.0):
            break
    wall = time.perf_counter() - wall0
    rec = {key: v[:ticks] for key, v in rec.items()}
    metrics = tracking_metrics(rec["t"], rec["position"], rec["position_ref"], rec["euler"], rec["euler_ref"], rec["tilt"])
    metrics.update({
        "scenario": scenario.name, "vehicle": vehicle.name, "seed": seed,
        "duration_s": ticks * T, "ticks": ticks, "wall_s": wall,
        "realtime_factor": ticks * T / wall if wall > 0 else float("inf"),
    })
    return SimResult(metrics, rec)
