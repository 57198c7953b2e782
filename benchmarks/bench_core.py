"""Benchmark of the core: one control tick, one plant period, the in-process simulation.

    .venv/bin/python benchmarks/bench_core.py [--ticks N]

Prints median and p99 microseconds of
- one control tick (observer + control + allocation + ESC map: `FlightController.step`)
  for the single-model controller and the 7-model family;
- one full flight-session tick with the 7-model family: observers + detector (Python) +
  control + allocation + watchdog checks (`FlightSession.tick`), before and after a
  rotor failure (the recovery mode allocates with the active-set WLS);
- the constrained allocation alone (active-set WLS, failure mode 4, warm-started);
- the plant over one 10 ms control period (10 RK4 steps);
and the real-time factor of the in-process simulation of the shipped scenarios. Kernels
are compiled/loaded before timing.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from companion.control.controller import ControllerOptions, FlightController
from sitl.scenario import airframe_for, load_scenario
from companion.config.vehicle import load_vehicle
from sitl.inprocess import simulate
from sitl.sensing.sensors import Sensors
from sitl.plant.vehicle import SimulatedVehicle


def percentiles(samples_ns: list[int]) -> tuple[float, float]:
    a = np.asarray(samples_ns) / 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def bench_tick(vehicle_name: str, modes: tuple[int, ...], ticks: int) -> tuple[float, float]:
    vehicle = load_vehicle(vehicle_name)
    scenario = load_scenario("seed-ch2")
    controller = FlightController(vehicle, ControllerOptions(modes=modes))
    sim = SimulatedVehicle(airframe_for(scenario, vehicle), scenario)
    sensors = Sensors(1e-4, 1.7e-3, np.random.default_rng(0))
    trajectory = scenario.mission.trajectory.build()
    ref, yaw, _ = trajectory.sample(0.0)
    controller.reset(ref[0], ref[1], sim.reset_hover(ref[0], ref[1], yaw))
    samples = []
    for k in range(ticks):
        ref, yaw, yaw_rate = trajectory.sample(k * 0.01)
        p, (_, eta) = sensors.position(sim.position), sensors.attitude(sim.quaternion)
        t0 = time.perf_counter_ns()
        out = controller.step(p, eta, ref, yaw, yaw_rate)
        samples.append(time.perf_counter_ns() - t0)
        sim.advance(out.pwm, 0.01)
    return percentiles(samples[10:])


def bench_session(ticks: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """7-model flight-session tick before and after rotor 4 fails at half time."""
    import dataclasses

    from companion.flight.session import FlightSession, controller_options
    from sitl.scenario import Failure

    vehicle = load_vehicle("hex550")
    scenario = load_scenario("seed-ch2")
    half = ticks * 0.01 / 2
    scenario = scenario.with_overrides(failures=(Failure(4, half),)).with_mission(
        duration_s=ticks * 0.01, failure=dataclasses.replace(scenario.mission.failure, baseline=False))
    session = FlightSession(vehicle, scenario.mission, controller_options(scenario.mission, vehicle))
    sim = SimulatedVehicle(airframe_for(scenario, vehicle), scenario)
    sensors = Sensors(1e-4, 1.7e-3, np.random.default_rng(0))
    ref, yaw, _ = session.pattern.sample(0.0)
    sim.reset_hover(ref[0], ref[1], yaw)
    session.begin(0.0, ref[0])
    before, after = [], []
    for k in range(ticks):
        p, (_, eta) = sensors.position(sim.position), sensors.attitude(sim.quaternion)
        t0 = time.perf_counter_ns()
        res = session.tick(k * 0.01, p, eta, 0.0)
        (before if session.controller.mode == 0 else after).append(time.perf_counter_ns() - t0)
        sim.advance(res.pwm, 0.01)
    assert session.controller.mode == 4, "the rotor failure was not isolated"
    return percentiles(before[300:]), percentiles(after[10:])


def bench_wls(calls: int) -> tuple[float, float]:
    from companion.control import allocation
    from companion.fault.recovery import mode_config

    vehicle = load_vehicle("hex550")
    cfg = mode_config(vehicle, 4, "yaw-free")
    B = allocation.mode_effectiveness(vehicle.mixer, 4)
    H = allocation.wls_problem(B, cfg.weights, 1e4)
    rng = np.random.default_rng(1)
    f = np.zeros(6)
    working = np.zeros(6, dtype=np.int64)
    samples = []
    for _ in range(calls):
        u = np.array([17.9, *(0.3 * rng.standard_normal(3))])
        t0 = time.perf_counter_ns()
        allocation.wls_allocate(H, B, cfg.weights, 1e4, u, np.zeros(6), cfg.f_min, cfg.f_max, f, working, 50)
        samples.append(time.perf_counter_ns() - t0)
    return percentiles(samples[10:])


def bench_plant(ticks: int) -> tuple[float, float]:
    vehicle = load_vehicle("hex550")
    scenario = load_scenario("seed-ch3")
    sim = SimulatedVehicle(airframe_for(scenario, vehicle), scenario)
    sim.reset_hover(np.array([0.0, 0.0, -1.0]))
    pwm = vehicle.esc.pwm(np.full(6, vehicle.hover_speed_rad_s))
    samples = []
    for _ in range(ticks):
        t0 = time.perf_counter_ns()
        sim.advance(pwm, 0.01)
        samples.append(time.perf_counter_ns() - t0)
    return percentiles(samples[10:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=5000)
    args = parser.parse_args()
    print(f"machine: {platform.machine()} {platform.processor() or ''} python {platform.python_version()}")
    simulate(load_scenario("hover"))  # compile / load every kernel once
    for label, modes in (("single model", (0,)), ("7-model family", tuple(range(7)))):
        med, p99 = bench_tick("hex550", modes, args.ticks)
        print(f"control tick, {label:15s}: median {med:6.1f} us   p99 {p99:6.1f} us")
    (med, p99), (med2, p992) = bench_session(args.ticks)
    print(f"flight-session tick, 7 models + detector, nominal : median {med:6.1f} us   p99 {p99:6.1f} us")
    print(f"flight-session tick, 7 models + detector, recovery: median {med2:6.1f} us   p99 {p992:6.1f} us")
    med, p99 = bench_wls(args.ticks)
    print(f"constrained allocation (active-set WLS, mode 4) : median {med:6.1f} us   p99 {p99:6.1f} us")
    med, p99 = bench_plant(args.ticks)
    print(f"plant, one 10 ms period (10 RK4 steps at 1 kHz): median {med:6.1f} us   p99 {p99:6.1f} us")
    import dataclasses

    for name in ("hover", "seed-ch2", "seed-ch3"):
        s = load_scenario(name)
        for label, detection in (("single model", False), ("7-model family", True)):
            m = simulate(s.with_mission(failure=dataclasses.replace(s.mission.failure, detection=detection))).metrics
            print(f"in-process simulation {name:9s} {label:15s}: {m['duration_s']:.0f} s flown in {m['wall_s']:.3f} s wall"
                  f" = {m['realtime_factor']:.0f}x real time")


if __name__ == "__main__":
    main()
