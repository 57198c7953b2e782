"""Campaign of landings on a moving deck (issue 14), flown in-process, one after another.

    PYTHONPATH=. .venv/bin/python benchmarks/deck_landing.py [--seeds 20] [--quick] [--noise 1e-3] [--starts]

From the seed's case (`sitl/scenarios/land-moving-deck.toml`: start [-10, 1, -5]) in calm
air (`--winds`: with the chapter 2 disturbances, under which a deck at constant velocity
needs a tilt of atan(1 / 9.81) = 5.8 deg all the time, beyond the 5 deg limit) with 1 mm
mocap noise on both bodies and 20 ms latency on the deck's, it flies
- a circle of radius 3 m at 1.5 m/s, straight lines at 2 and 3 m/s, and `--seeds`
  random driven paths (speed <= 3 m/s, acceleration <= 1.5 m/s^2, jerk <= 2 m/s^3);
- the seed's case with the deck's samples lost for 1 s (and for 5 s, past the 3 s
  timeout) 1 s into the descent,
(`--starts`: instead the sweep of `start_cases`), and prints one row per flight (landed on
the deck, touchdown offset, relative vertical speed, tilt, within the limits) and the
totals. The limits: `companion.review.metrics.DECK_LIMITS`.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from companion.review.metrics import DECK_LIMITS as LIMITS
from sitl.inprocess import simulate
from sitl.scenario import Disturbance, load_scenario

NOISE_M = 1e-3
DECK_LATENCY_S = 0.02


def _deck(base, path_type: str, path: dict, noise_m: float):
    mocap = dataclasses.replace(base.deck.mocap, position_std_m=noise_m, latency_s=DECK_LATENCY_S)
    return dataclasses.replace(base.deck, path_type=path_type, path=path, mocap=mocap)


def cases(seeds: int, winds: bool = False, noise_m: float = NOISE_M):
    import numpy as np
    base = load_scenario("land-moving-deck")
    if not winds:
        calm = Disturbance(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))
        base = base.with_overrides(rotation_disturbance=calm, translation_disturbance=calm)
    yield "circle r 3 m, 1.5 m/s", base.with_overrides(
        position_noise_m=noise_m,
        deck=_deck(base, "circle", {"centre": np.zeros(2), "radius_m": 3.0, "speed_m_s": 1.5, "start_rad": 0.0}, noise_m))
    for speed in (2.0, 3.0):
        yield f"line {speed:g} m/s", base.with_overrides(
            position_noise_m=noise_m,
            deck=_deck(base, "line", {"waypoints": np.array([[0.0, 2.0], [1.0, 2.0]]), "speed_m_s": speed}, noise_m))
    for s in range(1, seeds + 1):
        yield f"driven seed {s}", base.with_overrides(
            position_noise_m=noise_m, seed=s,
            deck=_deck(base, "driven", {"start": np.array([0.0, 2.0]), "heading_deg": 0.0, "max_speed_m_s": 3.0,
                                        "speed_m_s": 1.5, "max_accel_m_s2": 1.5, "max_jerk_m_s3": 2.0,
                                        "retarget_s": 2.0, "seed": s}, noise_m))


STARTS = ([-10.0, 1.0, -5.0], [10.0, -5.0, -3.0], [0.5, 2.5, -2.0], [-20.0, 10.0, -10.0])


def start_cases(noise_m: float = NOISE_M):
    """Starts far, ahead, just beside and very far from the deck over seven paths (the seed's,
    a circle, lines at 0.05, 1 and 3 m/s, a diagonal line, a driven path heading 45 deg), the
    deck's stream with no latency and 50 ms, calm air: a check of the capture and approach
    rather than of the touchdown's statistics."""
    import numpy as np
    base = load_scenario("land-moving-deck")
    calm = Disturbance(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))
    base = base.with_overrides(rotation_disturbance=calm, translation_disturbance=calm, position_noise_m=noise_m)
    line = lambda wps, v: ("line", {"waypoints": np.array(wps, float), "speed_m_s": v})  # noqa: E731
    paths = {
        "seed": (base.deck.path_type, base.deck.path),
        "circle r3 1.5": ("circle", {"centre": np.zeros(2), "radius_m": 3.0, "speed_m_s": 1.5, "start_rad": 0.0}),
        "line 0.05": line([[0.0, 2.0], [1.0, 2.0]], 0.05),
        "line 1": line([[0.0, 2.0], [1.0, 2.0]], 1.0),
        "line 3": line([[0.0, 2.0], [1.0, 2.0]], 3.0),
        "diagonal 3": line([[0.0, 0.0], [1.0, 1.0]], 3.0),
        "driven 5 h45": ("driven", {"start": np.array([0.0, 2.0]), "heading_deg": 45.0, "max_speed_m_s": 3.0,
                                    "speed_m_s": 1.5, "max_accel_m_s2": 1.5, "max_jerk_m_s3": 2.0,
                                    "retarget_s": 2.0, "seed": 5}),
    }
    for pname, (kind, path) in paths.items():
        for latency in (0.0, 0.05):
            mocap = dataclasses.replace(base.deck.mocap, position_std_m=noise_m, latency_s=latency)
            deck = dataclasses.replace(base.deck, path_type=kind, path=path, mocap=mocap)
            for start in STARTS:
                name = f"{pname}, {latency * 1e3:g} ms, from {start}"
                yield name, dataclasses.replace(base.with_overrides(deck=deck), start_position=tuple(start))


def _descent_start(metrics: dict) -> float | None:
    return next((tau for tau, phase in metrics.get("landing_phases", []) if phase == "descend"), None)


def lost_cases():
    """The seed's case with the deck's samples gone for 1 s and 5 s, 1 s into the descent."""
    base = load_scenario("land-moving-deck")
    nominal = simulate(base).metrics
    t = _descent_start(nominal)
    for gap in (1.0, 5.0):
        mocap = dataclasses.replace(base.deck.mocap, dropouts=((t + 1.0, gap),))
        yield f"seed case, deck lost {gap:g} s in the descent", \
            base.with_overrides(deck=dataclasses.replace(base.deck, mocap=mocap)), (t + 1.0, t + 1.0 + gap)


def _row(name: str, m: dict, wall: float, window=None) -> str:
    f = lambda k, d=3: "-" if m.get(k) is None else f"{m[k]:.{d}f}"  # noqa: E731
    phases = " ".join(p for _, p in m.get("landing_phases", []))
    blind = ""
    if window is not None and m.get("deck_touchdown_time_s") is not None:
        # (sim time ~ mission time here: control starts within a few ms)
        blind = " LANDED BLIND" if window[0] <= m["deck_touchdown_time_s"] <= window[1] else ""
    return (f"{name:42s} {str(m.get('landed_on_deck')):6s} {str(m.get('touched_ground')):6s} "
            f"{f('touchdown_offset_m')} {f('touchdown_speed_m_s')} {f('touchdown_tilt_deg', 2):>6s} "
            f"{str(m.get('deck_ok')):6s} {wall:5.1f}s  {phases}{blind}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--quick", action="store_true", help="2 driven seeds, no loss cases")
    ap.add_argument("--winds", action="store_true", help="with the seed's chapter 2 disturbances")
    ap.add_argument("--noise", type=float, default=NOISE_M, help="mocap position noise of both bodies (m)")
    ap.add_argument("--starts", action="store_true",
                    help="instead: the sweep of starts, paths and deck latencies (start_cases)")
    args = ap.parse_args()
    seeds = 2 if args.quick else args.seeds
    print(f"limits: {LIMITS}; mocap noise {args.noise * 1e3:g} mm (both bodies), deck latency {DECK_LATENCY_S * 1e3:g} ms")
    print(f"{'case':42s} {'deck':6s} {'ground':6s} off_m  vz_m_s tilt   ok     wall    phases")
    ok = on_ground = total = 0
    print("air:", "the chapter 2 disturbances" if args.winds and not args.starts else "calm")
    flights = start_cases(args.noise) if args.starts else cases(seeds, args.winds, args.noise)
    for name, sc in flights:
        t0 = time.perf_counter()
        m = simulate(sc).metrics
        print(_row(name, m, time.perf_counter() - t0), flush=True)
        total += 1
        ok += bool(m.get("deck_ok"))
        on_ground += bool(m.get("touched_ground"))
    print(f"within the limits: {ok}/{total} ({100 * ok / total:.0f} %); touched down off the deck: {on_ground}")
    if not (args.quick or args.starts):
        for name, sc, window in lost_cases():
            t0 = time.perf_counter()
            m = simulate(sc).metrics
            print(_row(name, m, time.perf_counter() - t0, window), flush=True)


if __name__ == "__main__":
    main()
