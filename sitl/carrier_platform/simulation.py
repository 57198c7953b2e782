"""In-process simulation of the carrier-platform (docs/equations.md §10): the plant
(`sitl.plant.carrier_platform`, from its own airframe file) and the companion's controller
(`companion.control.carrier_platform`, from its vehicle file) in one loop, a kernel (`fly`):
a Python loop's per-tick calls and row copies cost as much as the kernels they called.

Each control tick at t_k: the sensors sample the plant (platform position and angle,
carrier angle, each with the scenario's white noise), the controller computes the inputs,
and the plant integrates over the tick with them held (RK4 at the plant rate, actuator
limits and lag in the plant). The companion sees only those measurements and its own
reference. With `log_path`, the flight is written to MCAP (`carrier_platform_log`).

This vehicle kind flies in-process only (no MAVLink vehicle of its kind exists).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion._kernels.jit import kernel
from companion._kernels.record import Record
from companion.config.carrier_platform import CarrierPlatformVehicle, load_carrier_platform_vehicle
from companion.config.validated_toml import ConfigError
from companion.control.carrier_platform import BETA_C, U_DEMAND, U_SENT, CarrierPlatformController, control_tick
from companion.flight.carrier_platform_metrics import carrier_platform_metrics
from sitl.carrier_platform.scenario import CarrierPlatformScenario
from sitl.plant.carrier_platform import (CarrierPlatformAirframe, CarrierPlatformPlant, disturbance_into,
                                         disturbance_record, load_carrier_platform_airframe, step_plant)

LOSS_OF_CONTROL_M = 1.0  # platform 1 m off its reference (or a non-finite state): the flight stops


@kernel
def fly(ticks: np.ndarray, s: np.ndarray, control: np.ndarray, C, P, Pp, D, loop: np.ndarray) -> tuple[int, bool]:
    """The flight's ticks in one kernel (no Python between them). `ticks` has one record per
    control tick k at t_k = k T: what goes in, the companion's reference `ref` (known ahead)
    and the sensor noise `noise`, and what is recorded, the plant state `s`, the disturbance
    `sigma` applied at t_k, the controller's output `out`, its chains `Xq` and `Xb`, the
    measurement `y`. Per tick: the sensors (`y = [xP, yP, alpha, beta] + noise`), the
    controller's tick on its state (record `control`: Xq, Xb, Fb, out; records C, P), the
    row recorded, the loss-of-control check (platform `bound` m off the reference, or a
    non-finite state), and the plant over the tick (its state `s`, records Pp, D). `loop`
    holds T, dt, substeps, bound. Returns (ticks flown, lost)."""
    L, K = loop[0], control[0]
    T, dt, substeps, bound = L.T, L.dt, L.substeps, L.bound
    Xq, Xb, Fb, out = K.Xq, K.Xb, K.Fb, K.out
    y = np.empty(4)
    n = ticks.shape[0]
    for k in range(n):
        tick = ticks[k]
        noise, ref = tick.noise, tick.ref
        y[0], y[1], y[2], y[3] = s[0] + noise[0], s[1] + noise[1], s[2] + noise[2], s[5] + noise[3]
        control_tick(Xq, Xb, Fb, y, ref, out, C, P)
        tick.s[:] = s
        disturbance_into(k * T, D, tick.sigma)
        tick.out[:] = out
        tick.Xq[:] = Xq
        tick.Xb[:] = Xb[0]
        tick.y[:] = y
        # not (d <= bound): a non-finite state counts as lost too
        if not math.hypot(s[0] - ref[0, 0], s[1] - ref[0, 1]) <= bound:
            return k + 1, True
        if k + 1 < n:
            step_plant(s, out[0:3], k * T, dt, substeps, Pp, D)
    return n, False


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
        raise ConfigError(f"{scenario.source}: plant.rate_hz ({scenario.plant_rate_hz:g}) must be a whole multiple of "
                         f"the control rate ({vehicle.rate_hz:g} Hz)")
    dist = disturbance_record(scenario.dist_amplitude, scenario.dist_frequency, scenario.dist_phase, scenario.dist_constant)
    plant = CarrierPlatformPlant(airframe, dist, scenario.plant_rate_hz, q1=np.array(scenario.start))
    trajectory = scenario.trajectory()
    n = int(round(scenario.flight_s / T)) + 1
    t_all = np.arange(n) * T
    refs = np.array([trajectory.sample(t)[0][:3] for t in t_all])  # the companion's reference, known ahead
    rng = np.random.default_rng(scenario.seed)
    noise = rng.standard_normal((n, 4)) * np.array([scenario.position_noise_m, scenario.position_noise_m,
                                                    scenario.angle_noise_rad, scenario.angle_noise_rad])
    s = plant.s
    y0 = np.array([s[0], s[1], s[2], s[5]]) + noise[0]
    controller.reset(y0)
    # the kernel steps a copy of the controller's state taken here (the object itself is not stepped)
    control = Record(Xq=controller.Xq, Xb=controller.Xb, Fb=controller.Fb, out=controller.out)
    # one record per tick: the inputs, and only whole rows stored (the plant state, the controller's output and chains)
    row = Record(ref=refs[0], noise=noise[0], s=s, sigma=np.zeros(4), out=controller.out, Xq=controller.Xq,
                 Xb=controller.Xb[0], y=np.zeros(4))
    table = np.zeros(n, dtype=row.array.dtype)
    table["ref"], table["noise"] = refs, noise
    loop = Record(T=T, dt=plant.dt, substeps=round(ratio), bound=LOSS_OF_CONTROL_M)
    args = (control.array, controller.C, controller.P, plant.P, plant.D, loop.array)
    fly(table[:0], s.copy(), *args)  # compile or load first
    wall0 = time.perf_counter()
    ticks, lost = fly(table, s, *args)
    wall = time.perf_counter() - wall0
    S, SIG, OUT, XQ, XB, Y = (table[name] for name in ("s", "sigma", "out", "Xq", "Xb", "y"))
    stop = "loss of control" if lost else None
    m = ticks
    t_all = t_all[:m]
    rec = {
        "t": t_all, "q": S[:m, 0:3], "q_dot": S[:m, 6:9], "q_ref": refs[:m], "beta": S[:m, 5], "carrier": S[:m, 3:5],
        "y": Y[:m], "u_sent": OUT[:m, U_SENT], "u_demand": OUT[:m, U_DEMAND], "beta_c": OUT[:m, BETA_C],
        "u_delivered": S[:m, 12:15], "q_hat": XQ[:m], "beta_hat": XB[:m],
        "sigma_hat": np.column_stack((XQ[:m, :, 2], XB[:m, 2])),
        "sigma_true": SIG[:m],
    }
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
        from sitl.carrier_platform.log import write_carrier_platform_log

        write_carrier_platform_log(log_path, scenario, vehicle, airframe, rec, metrics)
    return CarrierPlatformResult(metrics, rec)
