"""In-process simulation of the carrier-platform (spec 10): the plant
(`sitl.plant.carrier_platform`, from its own airframe file) and the companion's controller
(`companion.control.carrier_platform`, from its vehicle file) in one loop.

Each control tick at t_k: the sensors sample the plant (platform position and angle,
carrier angle, each with the scenario's white noise), the controller computes the inputs,
and the plant integrates over the tick with them held (RK4 at the plant rate, actuator
limits and lag in the plant). The companion sees only those measurements and its own
reference. With `log_path`, the flight is written to MCAP (`carrier_platform_log`).

This vehicle kind flies in-process only (no MAVLink vehicle of its kind exists).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion.config.carrier_platform import CarrierPlatformVehicle, load_carrier_platform_vehicle
from companion.control.carrier_platform import BETA_C, U_DEMAND, U_SENT, CarrierPlatformController
from companion.flight.carrier_platform_metrics import carrier_platform_metrics
from sitl.carrier_platform_scenario import CarrierPlatformScenario
from sitl.plant.carrier_platform import (CarrierPlatformAirframe, CarrierPlatformPlant, disturbance_record,
                                         load_carrier_platform_airframe)

LOSS_OF_CONTROL_M = 1.0  # platform 1 m off its reference (or a non-finite state): the flight stops


@dataclass
class CarrierPlatformResult:
    metrics: dict
    series: dict[str, np.ndarray] = field(repr=False)


def simulate_carrier_platform(scenario: CarrierPlatformScenario, vehicle: CarrierPlatformVehicle | None = None,
                              airframe: CarrierPlatformAirframe | None = None,
                              log_path: str | Path | None = None) -> CarrierPlatformResult:
    vehicle = vehicle or load_carrier_platform_vehicle(scenario.vehicle)
    airframe = airframe or load_carrier_platform_airframe(scenario.airframe)
    controller = CarrierPlatformController(vehicle, zero_estimates=scenario.zero_estimates)
    T = controller.period_s
    ratio = scenario.plant_rate_hz * T
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ValueError(f"{scenario.source}: plant.rate_hz ({scenario.plant_rate_hz:g}) must be a whole multiple of "
                         f"the control rate ({vehicle.rate_hz:g} Hz)")
    dist = disturbance_record(scenario.dist_amplitude, scenario.dist_frequency, scenario.dist_phase, scenario.dist_constant)
    plant = CarrierPlatformPlant(airframe, dist, scenario.plant_rate_hz, q1=np.array(scenario.start))
    trajectory = scenario.trajectory()
    n = int(round(scenario.flight_s / T)) + 1
    rng = np.random.default_rng(scenario.seed)
    noise = rng.standard_normal((n, 4)) * np.array([scenario.position_noise_m, scenario.position_noise_m,
                                                    scenario.angle_noise_rad, scenario.angle_noise_rad])
    rec = {
        "t": np.arange(n) * T, "q": np.zeros((n, 3)), "q_dot": np.zeros((n, 3)), "q_ref": np.zeros((n, 3, 3)),
        "beta": np.zeros(n), "beta_c": np.zeros(n), "carrier": np.zeros((n, 2)), "y": np.zeros((n, 4)),
        "u_sent": np.zeros((n, 3)), "u_demand": np.zeros((n, 3)), "u_delivered": np.zeros((n, 3)),
        "sigma_hat": np.zeros((n, 4)), "sigma_true": np.zeros((n, 4)), "q_hat": np.zeros((n, 3, controller.Xq.shape[1])),
        "beta_hat": np.zeros((n, controller.Xb.shape[1])),
    }
    y = np.empty(4)
    y[:3] = plant.q1
    y[3] = plant.beta
    controller.reset(y + noise[0])
    controller.tick(y + noise[0], trajectory.sample(0.0)[0][:3])  # compile or load the kernels before timing
    controller.reset(y + noise[0])
    stop = None
    ticks = 0
    wall0 = time.perf_counter()
    for k in range(n):
        t = k * T
        y[:3] = plant.q1
        y[3] = plant.beta
        y += noise[k]
        ref = trajectory.sample(t)[0][:3]
        out = controller.tick(y, ref)
        rec["q"][k] = plant.q1
        rec["q_dot"][k] = plant.q1_dot
        rec["q_ref"][k] = ref
        rec["beta"][k] = plant.beta
        rec["carrier"][k] = plant.carrier_position
        rec["y"][k] = y
        rec["u_delivered"][k] = plant.delivered
        rec["sigma_true"][k] = plant.disturbance(t)
        rec["u_sent"][k] = out[U_SENT]
        rec["u_demand"][k] = out[U_DEMAND]
        rec["beta_c"][k] = out[BETA_C]
        rec["sigma_hat"][k, :3] = controller.Xq[:, 2]
        rec["sigma_hat"][k, 3] = controller.Xb[0, 2]
        rec["q_hat"][k] = controller.Xq
        rec["beta_hat"][k] = controller.Xb[0]
        ticks = k + 1
        if not np.isfinite(plant.s).all() or np.hypot(*(plant.q1[:2] - ref[0, :2])) > LOSS_OF_CONTROL_M:
            stop = "loss of control"
            break
        if k + 1 < n:
            plant.advance(out[U_SENT], t, T)
    wall = time.perf_counter() - wall0
    rec = {key: value[:ticks] for key, value in rec.items()}
    metrics = carrier_platform_metrics(rec["t"], rec["q"], rec["q_ref"][:, 0], rec["u_sent"], rec["u_demand"],
                                       (vehicle.u1_min_n, vehicle.u1_max_n, vehicle.u2_max_nm, vehicle.u3_max_n),
                                       rec["sigma_hat"], rec["sigma_true"], lost=stop is not None)
    metrics.update({
        "scenario": scenario.name, "vehicle": vehicle.name, "airframe": airframe.name, "seed": scenario.seed,
        "zero_estimates": scenario.zero_estimates, "wall_s": wall,
        "realtime_factor": (ticks - 1) * T / wall if wall > 0 else float("inf"),
    })
    if stop:
        metrics["stop_reason"] = stop
    if log_path is not None:
        from sitl.carrier_platform_log import write_carrier_platform_log

        write_carrier_platform_log(log_path, scenario, vehicle, airframe, rec, metrics)
    return CarrierPlatformResult(metrics, rec)
