"""Benchmark of the core: one control tick, one plant period, the in-process simulation.

    .venv/bin/python benchmarks/bench_core.py [--ticks N]

Prints median and p99 microseconds of one control tick (observer + control + allocation +
ESC map, the `FlightController.step` call) for the single-model controller and the
7-model family, of the plant over one 10 ms control period (10 RK4 steps), and the
real-time factor of the in-process simulation of the shipped scenarios. Kernels are
compiled/loaded before timing.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from companion.controller import ControllerOptions, FlightController
from companion.scenario import load_scenario
from companion.vehicle import load_vehicle
from sitl.inprocess import simulate
from sitl.sensors import Sensors
from sitl.simulated_vehicle import SimulatedVehicle


def percentiles(samples_ns: list[int]) -> tuple[float, float]:
    a = np.asarray(samples_ns) / 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def bench_tick(vehicle_name: str, modes: tuple[int, ...], ticks: int) -> tuple[float, float]:
    vehicle = load_vehicle(vehicle_name)
    scenario = load_scenario("seed-ch2")
    controller = FlightController(vehicle, ControllerOptions(modes=modes))
    sim = SimulatedVehicle(vehicle, scenario)
    sensors = Sensors(1e-4, 1.7e-3, np.random.default_rng(0))
    trajectory = scenario.trajectory.build()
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


def bench_plant(ticks: int) -> tuple[float, float]:
    vehicle = load_vehicle("hex550")
    sim = SimulatedVehicle(vehicle, load_scenario("seed-ch3"))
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
    med, p99 = bench_plant(args.ticks)
    print(f"plant, one 10 ms period (10 RK4 steps at 1 kHz): median {med:6.1f} us   p99 {p99:6.1f} us")
    for name in ("hover", "seed-ch2", "seed-ch3"):
        m = simulate(load_scenario(name)).metrics
        print(f"in-process simulation {name:9s}: {m['duration_s']:.0f} s flown in {m['wall_s']:.3f} s wall = {m['realtime_factor']:.0f}x real time")


if __name__ == "__main__":
    main()
