"""Benchmark: one control tick in the geometric attitude mode against the Euler mode.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_geometric.py [--ticks N]

Both controllers (single model, hex550 tuning) are stepped on the same hover measurement
with noise; prints the median and p99 microseconds of `FlightController.step` and
`GeometricFlightController.step` and their ratio (issue 15's target: geometric <= 1.5x
Euler). Kernels are compiled/loaded before timing.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from companion.config.vehicle import load_vehicle
from companion.control.controller import ControllerOptions, FlightController
from companion.control.geometric_controller import GeometricFlightController
from companion.models.rotation import quat_from_euler


def bench(controller, ticks: int, rng: np.random.Generator) -> tuple[float, float]:
    v = controller.vehicle
    controller.reset(np.array([0.0, 0.0, -1.0]), np.zeros(3), np.full(v.n_rotors, v.hover_speed_rad_s))
    ref = np.zeros((5, 3))
    ref[0] = [0.0, 0.0, -1.0]
    samples = []
    for _ in range(ticks):
        p = ref[0] + 1e-4 * rng.standard_normal(3)
        eta = 1.7e-3 * rng.standard_normal(3)
        q = quat_from_euler(eta[0], eta[1], eta[2])
        t0 = time.perf_counter_ns()
        controller.step(p, eta, ref, 0.0, 0.0, q)
        samples.append(time.perf_counter_ns() - t0)
    a = np.asarray(samples[ticks // 10:]) / 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000)
    args = ap.parse_args()
    v = load_vehicle("hex550")
    rng = np.random.default_rng(1)
    euler = FlightController(v, ControllerOptions())
    geometric = GeometricFlightController(v, ControllerOptions(attitude="geometric"))
    bench(euler, 200, rng), bench(geometric, 200, rng)  # compile / load
    e = bench(euler, args.ticks, rng)
    g = bench(geometric, args.ticks, rng)
    print(f"euler tick      median {e[0]:6.1f} us  p99 {e[1]:6.1f} us")
    print(f"geometric tick  median {g[0]:6.1f} us  p99 {g[1]:6.1f} us")
    print(f"ratio (median)  {g[0] / e[0]:.2f}x  (target <= 1.5x)")


if __name__ == "__main__":
    main()
