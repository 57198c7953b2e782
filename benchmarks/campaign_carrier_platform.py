"""Hidden-task campaign of the carrier-platform (docs/equations.md §10): other end poses, durations of
3-8 s, disturbance amplitudes 0.5-2x the seed's, position noise 0.1-1 mm, each flown
in-process like `companion sim carrier-platform --in-process`. Prints one row per flight
and the worst case against the bound: no loss of control, pose errors within 3x of the
seed task's (the shipped scenario, flown first).

    PYTHONPATH=. python benchmarks/campaign_carrier_platform.py [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time

from sitl.carrier_platform.scenario import load_carrier_platform_scenario
from sitl.carrier_platform.simulation import simulate_carrier_platform

END_POSES = ((1.0, 1.0, 1.0), (-1.0, 0.5, 0.5), (0.5, -1.0, -0.8), (1.5, 0.5, -1.0), (0.0, 1.0, 1.2), (-0.8, -0.6, 0.0))
DURATIONS_S = (3.0, 5.0, 8.0)
SCALES = (0.5, 1.0, 2.0)
NOISE_M = (1e-4, 1e-3)
BOUND = 3.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two end poses only")
    args = ap.parse_args()
    seed_task = load_carrier_platform_scenario("carrier-platform")
    ref = simulate_carrier_platform(seed_task).metrics
    pos_bound, ang_bound = BOUND * ref["position_rms_m"], BOUND * ref["angle_rms_deg"]
    print(f"seed task: position {100 * ref['position_rms_m']:.2f} cm RMS, angle {ref['angle_rms_deg']:.3f} deg RMS; "
          f"bound (x{BOUND:g}): {100 * pos_bound:.2f} cm, {ang_bound:.3f} deg")
    print(f"{'end pose':>22} {'T s':>4} {'dist':>5} {'noise mm':>8} | {'pos cm':>7} {'ang deg':>8} {'u2 pk':>6} "
          f"{'over':>5} {'lost':>5} ok")
    rows, wall0 = [], time.perf_counter()
    poses = END_POSES[:2] if args.quick else END_POSES
    for end, dur, scale, noise in itertools.product(poses, DURATIONS_S, SCALES, NOISE_M):
        sc = dataclasses.replace(seed_task, end=end, duration_s=dur, position_noise_m=noise,
                                 dist_amplitude=tuple(scale * a for a in seed_task.dist_amplitude))
        m = simulate_carrier_platform(sc).metrics
        ok = not m["lost_control"] and m["position_rms_m"] <= pos_bound and m["angle_rms_deg"] <= ang_bound
        rows.append((end, dur, scale, noise, m, ok))
        print(f"{str(end):>22} {dur:4.0f} {scale:5.1f} {1e3 * noise:8.1f} | {100 * m['position_rms_m']:7.2f} "
              f"{m['angle_rms_deg']:8.3f} {m['u2_peak_nm']:6.2f} {m['demand_over_limits_ticks']:5d} "
              f"{str(m['lost_control']):>5} {'yes' if ok else 'NO'}", flush=True)
    wall = time.perf_counter() - wall0
    worst_p = max(rows, key=lambda r: r[4]["position_rms_m"])
    worst_a = max(rows, key=lambda r: r[4]["angle_rms_deg"])
    print(f"\n{len(rows)} flights in {wall:.1f} s; {sum(r[5] for r in rows)} within the bound, "
          f"{sum(r[4]['lost_control'] for r in rows)} lost control")
    print(f"worst position {100 * worst_p[4]['position_rms_m']:.2f} cm ({worst_p[4]['position_rms_m'] / ref['position_rms_m']:.1f}x "
          f"the seed task): end {worst_p[0]}, {worst_p[1]:g} s, x{worst_p[2]:g}, {1e3 * worst_p[3]:g} mm")
    print(f"worst angle {worst_a[4]['angle_rms_deg']:.3f} deg ({worst_a[4]['angle_rms_deg'] / ref['angle_rms_deg']:.1f}x): "
          f"end {worst_a[0]}, {worst_a[1]:g} s, x{worst_a[2]:g}, {1e3 * worst_a[3]:g} mm")
    for factor, values, col in (("duration", DURATIONS_S, 1), ("disturbance x", SCALES, 2), ("noise m", NOISE_M, 3)):
        parts = []
        for v in values:
            sel = [r[4] for r in rows if r[col] == v]
            parts.append(f"{v:g}: {100 * max(m['position_rms_m'] for m in sel):.2f} cm / "
                         f"{max(m['angle_rms_deg'] for m in sel):.3f} deg")
        print(f"  worst by {factor:13s} " + "; ".join(parts))


if __name__ == "__main__":
    main()
