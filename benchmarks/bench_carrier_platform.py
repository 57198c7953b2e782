"""Speed of the carrier-platform in-process simulation (docs/equations.md §10): the seed task (10 s of
flight, 100 Hz control, 1 kHz RK4 plant) flown `--repeat` times after a warm-up, without
and with the MCAP log, the log's own cost, and the cost of the parts of a control tick. Prints
real-time factors (on wall time and on the process's CPU time) with the machine's load.

    PYTHONPATH=. python benchmarks/bench_carrier_platform.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from companion.config.carrier_platform import load_carrier_platform_vehicle
from companion.control.carrier_platform import CarrierPlatformController
from sitl.carrier_platform.log import write_carrier_platform_log
from sitl.carrier_platform.scenario import load_carrier_platform_scenario
from sitl.carrier_platform.simulation import simulate_carrier_platform
from sitl.plant.carrier_platform import CarrierPlatformPlant, disturbance_record, load_carrier_platform_airframe


def _per_tick_us(fn, n: int = 2000) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    sc = load_carrier_platform_scenario("carrier-platform")
    simulate_carrier_platform(sc)  # compile or load the kernels
    flight_s = sc.flight_s
    for label, logged in (("no log", False), ("MCAP log", True)):
        factors, cpu_factors = [], []
        for _ in range(args.repeat):
            with tempfile.TemporaryDirectory() as d:
                log = Path(d) / "cp.mcap" if logged else None
                t0, c0 = time.perf_counter(), time.process_time()
                m = simulate_carrier_platform(sc, log_path=log).metrics
                factors.append(flight_s / (time.perf_counter() - t0))
                cpu_factors.append(flight_s / (time.process_time() - c0))
        # wall time is what a user waits; process (CPU) time shows the cost without the
        # other jobs' share of a loaded machine
        print(f"{label:9s}: {statistics.median(factors):6.0f}x real time (median of {args.repeat}; "
              f"min {min(factors):.0f}x, max {max(factors):.0f}x), the whole call; "
              f"{statistics.median(cpu_factors):.0f}x on CPU time; loop alone {m['realtime_factor']:.0f}x")
    result = simulate_carrier_platform(sc)
    vehicle, airframe = load_carrier_platform_vehicle(sc.vehicle), load_carrier_platform_airframe(sc.airframe)
    with tempfile.TemporaryDirectory() as d:
        log_ms = 1e3 * min(_timed(lambda: write_carrier_platform_log(Path(d) / "cp.mcap", sc, vehicle, airframe,
                                                                      result.series, result.metrics))
                           for _ in range(args.repeat))
    print(f"the log alone ({result.metrics['ticks']} ticks, 5 messages each): {log_ms:.1f} ms (best of {args.repeat})")
    ctrl = CarrierPlatformController(load_carrier_platform_vehicle(sc.vehicle))
    y, ref = np.zeros(4), np.zeros((3, 3))
    ctrl.reset(y)
    plant = CarrierPlatformPlant(load_carrier_platform_airframe(sc.airframe),
                                 disturbance_record(sc.dist_amplitude, sc.dist_frequency, sc.dist_phase, sc.dist_constant),
                                 sc.plant_rate_hz)
    hover = np.array([17.658, 0.0, 0.0])
    traj = sc.trajectory()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"per control tick: controller {_per_tick_us(lambda: ctrl.tick(y, ref)):.1f} us, "
          f"plant (10 RK4 steps) {_per_tick_us(lambda: plant.advance(hover, 0.0, 0.01)):.1f} us, "
          f"reference sample {_per_tick_us(lambda: traj.sample(1.0)):.1f} us")


if __name__ == "__main__":
    main()
