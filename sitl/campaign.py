"""Campaigns: many in-process flights over a grid of conditions, on all cores.

A campaign file (`sitl/campaigns/*.toml`) names base scenarios and the axes to sweep:

    name = "failure-matrix"
    scenarios = ["seed-ch2", "seed-ch3"]     # disturbance sets (any scenario)
    vehicles = ["hex550", "octo-x"]          # optional: companion vehicle files (default: the scenario's)
    rotors = [1, 2, 3, 4, 5, 6]              # 0 = no failure (false-alarm flights)
    failure_times_s = [8.0, 14.0, 20.0]
    seeds = [1, 2, 3]
    position_noise_m = [1.0e-4]
    recovery = ["yaw-free"]                  # companion.fault.recovery strategies
    duration_s = 30.0                        # optional: override the scenarios' duration
    reversal = "realistic"                   # optional: plant ESC reversal ("ideal" for the seed's idealised runs)
    baseline = true                          # optional: run the EKF rotor-health baseline too
    # eps sweeps (remark 3.2) instead of failure times:
    # eps = [0.002, 0.007, 0.01]; switching = [false, true]; ratio_T_eps = 0.4; noise_free = true
    # tumbling starts (air-start scenarios): random_start = true draws, per seed, roll or pitch
    # of 120-180 deg (either sign), any yaw and body rates of any direction up to 3 rad/s

Every combination is one run; runs are independent, so they go to a process pool. The
result is one row per run (the flight metrics plus the run's parameters).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from sitl.scenario import Failure, load_scenario
from companion.config.validated_toml import Table, hint_missing_keys, load_toml, resolve_named_file
from companion.config.vehicle import ChainParams, load_vehicle

CAMPAIGN_DIR = Path(__file__).resolve().parent / "campaigns"


@dataclass(frozen=True)
class Run:
    scenario: str
    rotor: int
    failure_time_s: float
    seed: int
    position_noise_m: float
    recovery: str
    duration_s: float | None = None
    reversal: str | None = None
    baseline: bool = True
    eps: float | None = None  # rotational and translational observers' eps (eps sweeps)
    switching: bool = True
    control_rate_hz: float | None = None
    noise_free: bool = False
    vehicle: str | None = None  # the companion's vehicle file (None: the scenario's); the plant flies its airframe
    random_start: bool = False  # a tumbling start drawn from the seed (random_tumble)

    def key(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Campaign:
    name: str
    runs: tuple[Run, ...]


def load_campaign(name_or_path: str) -> Campaign:
    path = resolve_named_file(name_or_path, CAMPAIGN_DIR, "campaign")
    return parse_campaign(load_toml(path), path.name)


@hint_missing_keys
def parse_campaign(data: dict, source: str) -> Campaign:
    t = Table(data, source)
    name = t.string("name")
    scenarios = [str(s) for s in t._get("scenarios", ["seed-ch2"])]
    rotors = [int(r) for r in t.vector("rotors", None, (4,))]
    times = t.vector("failure_times_s", None, (14.0,))
    seeds = [int(s) for s in t.vector("seeds", None, (1,))]
    noises = t.vector("position_noise_m", None, (1e-4,), nonnegative=True)
    recoveries = [str(r) for r in t._get("recovery", ["yaw-free"])]
    duration = t.number("duration_s", None, positive=True) if t.has("duration_s") else None
    reversal = t.string("reversal", None, choices=["realistic", "ideal"]) if t.has("reversal") else None
    baseline = t.boolean("baseline", True)
    eps_values = t.vector("eps", None, (math.nan,)) if t.has("eps") else (None,)
    switching = [bool(s) for s in t._get("switching", [True])]
    ratio = t.number("ratio_T_eps", 0.4, positive=True)
    noise_free = t.boolean("noise_free", False)
    vehicles = [str(v) for v in t._get("vehicles", [])] or [None]
    random_start = t.boolean("random_start", False)
    t.finish()
    runs = []
    for veh, sc, rotor, tf, seed, noise, rec, eps, sw in itertools.product(
            vehicles, scenarios, rotors, times, seeds, noises, recoveries, eps_values, switching):
        if veh is not None and rotor > load_vehicle(veh).n_rotors:
            continue  # rotor 5 of a quadrotor: no such run
        rate = None
        if eps is not None:
            rate = max(100.0, _round_rate(1.0 / (ratio * eps)))  # the sample rate this eps needs
        runs.append(Run(sc, rotor, tf if rotor else 0.0, seed, noise, rec, duration, reversal, baseline,
                        eps, sw, rate, noise_free, veh, random_start))
    for sc in scenarios:
        load_scenario(sc)  # fail early on a bad name
    return Campaign(name, tuple(runs))


def _round_rate(rate: float) -> float:
    """A control rate that divides a 1 kHz-multiple plant step: 100, 125, 200, 250, 500, 1000, 2000, 2500, 5000 Hz..."""
    for r in (100.0, 125.0, 200.0, 250.0, 500.0, 1000.0, 2000.0, 2500.0, 5000.0, 10000.0):
        if r >= rate:
            return r
    return 10000.0


def run_one(run: Run) -> dict:
    """One flight (in a worker process)."""
    from companion.flight.session import controller_options
    from sitl.inprocess import simulate

    scenario = load_scenario(run.scenario)
    # without switching the nominal controller flies on alone (no family, no detector)
    mission = scenario.mission
    mission_changes: dict = {"failure": dataclasses.replace(mission.failure, recovery=run.recovery,
                                                            baseline=run.baseline and run.switching,
                                                            detection=run.switching)}
    changes: dict = {"failures": (Failure(run.rotor, run.failure_time_s),) if run.rotor else (),
                     "position_noise_m": 0.0 if run.noise_free else run.position_noise_m}
    if run.noise_free:
        changes["attitude_noise_rad"] = changes["gyro_noise_rad_s"] = 0.0
    if run.duration_s is not None:
        mission_changes["duration_s"] = run.duration_s
    if run.reversal is not None:
        changes["ideal_reversal"] = run.reversal == "ideal"
    if run.random_start:
        changes["start_attitude_deg"], changes["start_body_rates"] = random_tumble(run.seed)
    if run.control_rate_hz is not None:
        mission_changes["control_rate_hz"] = run.control_rate_hz
        changes["plant_rate_hz"] = max(scenario.plant_rate_hz, run.control_rate_hz)
    scenario = scenario.with_overrides(mission=mission.with_overrides(**mission_changes), **changes)
    vehicle = load_vehicle(run.vehicle or scenario.vehicle)
    if run.eps is not None:
        obs = vehicle.observer
        vehicle = vehicle.with_changes(observer=dataclasses.replace(
            obs, translation=ChainParams(run.eps, obs.translation.alpha), rotation=ChainParams(run.eps, obs.rotation.alpha)))
    options = controller_options(scenario.mission, vehicle)
    started = time.perf_counter()
    try:
        metrics = simulate(scenario, vehicle=vehicle, seed=run.seed, options=options).metrics
    except Exception as exc:  # a run that blows up is a result, not the end of the campaign
        metrics = {"error": f"{type(exc).__name__}: {exc}"}
    metrics["run_wall_s"] = time.perf_counter() - started
    metrics["flown_s"] = metrics.pop("duration_s", None)  # keep the run's own duration_s
    row = {**metrics, **run.key()}
    row["vehicle"] = run.vehicle or vehicle.name
    if run.random_start:
        row["start_attitude_deg"], row["start_body_rates"] = scenario.start_attitude_deg, scenario.start_body_rates
    return row


RANDOM_TILT_DEG = (120.0, 180.0)  # roll or pitch of a random tumbling start
RANDOM_RATE_RAD_S = 3.0  # its body rates, any direction, up to this


def random_tumble(seed: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(Z-Y-X roll, pitch, yaw in deg; body rates in rad/s) of the tumbling start of `seed`:
    roll or pitch (one, chosen at random) 120-180 deg of either sign, yaw anywhere, rates of
    uniform random direction and a size uniform up to 3 rad/s."""
    import numpy as np

    rng = np.random.default_rng([seed, 15])
    tilt = rng.uniform(*RANDOM_TILT_DEG) * rng.choice([-1.0, 1.0])
    yaw = rng.uniform(-180.0, 180.0)
    attitude = (tilt, 0.0, yaw) if rng.random() < 0.5 else (0.0, tilt, yaw)
    direction = rng.standard_normal(3)
    rates = direction / np.linalg.norm(direction) * rng.uniform(0.0, RANDOM_RATE_RAD_S)
    return tuple(float(a) for a in attitude), tuple(float(r) for r in rates)


def execute(campaign: Campaign, jobs: int | None = None, progress=sys.stderr) -> list[dict]:
    """Run every flight of the campaign on `jobs` processes (default: all cores)."""
    jobs = jobs or os.cpu_count() or 1
    total = len(campaign.runs)
    rows: list[dict | None] = [None] * total
    started = time.monotonic()
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(run_one, r): i for i, r in enumerate(campaign.runs)}
        for done, fut in enumerate(as_completed(futures), 1):
            rows[futures[fut]] = fut.result()
            if progress is not None:
                _progress(progress, done, total, time.monotonic() - started)
    if progress is not None and getattr(progress, "isatty", lambda: False)():
        progress.write("\n")
    return rows


def _progress(out, done: int, total: int, elapsed: float) -> None:
    tty = getattr(out, "isatty", lambda: False)()
    if not tty and done % max(1, total // 20) and done != total:
        return  # a log file gets a line every 5 %, a terminal a live bar
    width = 30
    filled = int(width * done / total)
    eta = elapsed / done * (total - done)
    line = f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total}  {elapsed:5.0f} s elapsed, ~{eta:4.0f} s left"
    out.write(f"\r{line}" if tty else f"{line}\n")
    out.flush()


SUMMARY_GROUP = ("vehicle", "scenario", "position_noise_m", "recovery", "reversal", "eps", "switching")


def summarise(rows: list[dict]) -> list[dict]:
    """One line per group of runs (disturbance set, noise, strategy, ...)."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row.get(k) for k in SUMMARY_GROUP), []).append(row)
    out = []
    for key, rs in groups.items():
        fail = [r for r in rs if r["rotor"]]
        nominal = [r for r in rs if not r["rotor"]]
        delays = [r["detection_delay_s"] for r in fail if r.get("detection_delay_s") is not None]
        dev = [r["max_deviation_after_failure_m"] for r in fail if r.get("max_deviation_after_failure_m") is not None]
        rec = [r["recovery_time_s"] for r in fail if r.get("recovery_time_s") is not None]
        td = [r["touchdown_speed_m_s"] for r in fail if r.get("touchdown_speed_m_s") is not None]
        ld = [r["landing_distance_from_failure_m"] for r in fail if r.get("landing_distance_from_failure_m") is not None]
        yd = [r["yaw_deviation_after_failure_deg"] for r in fail if r.get("yaw_deviation_after_failure_deg") is not None]
        sp = [r["spin_rate_max_rad_s"] for r in fail if r.get("spin_rate_max_rad_s") is not None]
        s = dict(zip(SUMMARY_GROUP, key))
        s.update({
            "runs": len(rs), "failures": len(fail),
            "detected": len(delays),
            "delay_median_ms": _ms(_median(delays)), "delay_max_ms": _ms(max(delays) if delays else None),
            "isolated_right": sum(r.get("isolated_rotor") == r["rotor"] for r in fail),
            "seed_argmin_right": sum(r.get("seed_isolated_rotor") == r["rotor"] for r in fail),
            "recovered": sum(bool(r.get("recovered")) for r in fail),
            "crashed": sum(bool(r.get("crashed")) for r in rs),
            "deviation_median_m": _median(dev), "deviation_max_m": max(dev) if dev else None,
            "recovery_median_s": _median(rec), "recovery_max_s": max(rec) if rec else None,
            "false_alarms": sum(int(r.get("false_alarms") or 0) for r in rs),
            "nominal_runs": len(nominal),
            "baseline_false_alarms": sum(int(r.get("baseline_false_alarms") or 0) for r in rs),
            "baseline_right": sum(r.get("baseline_detected_rotor") == r["rotor"] for r in fail),
            "landed": sum(bool(r.get("landed")) for r in fail),
            "recovered_and_landed": sum(bool(r.get("recovered")) and bool(r.get("landed")) for r in fail),
            "touchdown_median_m_s": _median(td), "touchdown_max_m_s": max(td) if td else None,
            "landing_distance_max_m": max(ld) if ld else None,
            "yaw_deviation_max_deg": max(yd) if yd else None,
            "spin_max_rad_s": max(sp) if sp else None,
            "ended_on_own": sum("stop_reason" not in r or r.get("stop_reason") is None for r in rs),
            "errors": sum("error" in r for r in rs),
        })
        if any(r.get("random_start") for r in rs):  # tumbling starts: recovered = Psi below 0.01 for good, no ground contact
            loss = [r["altitude_loss_m"] for r in rs if r.get("altitude_loss_m") is not None]
            t_rec = [r["recovery_time_s"] for r in rs if r.get("recovery_time_s") is not None]
            s.update({"tumbles_recovered": sum(r.get("recovery_time_s") is not None and not r.get("ground_contact")
                                               and not r.get("crashed") for r in rs),
                      "altitude_loss_median_m": _median(loss), "altitude_loss_max_m": max(loss) if loss else None,
                      "tumble_recovery_median_s": _median(t_rec), "tumble_recovery_max_s": max(t_rec) if t_rec else None})
        out.append(s)
    return out


def _median(v: list[float]) -> float | None:
    if not v:
        return None
    v = sorted(v)
    m = len(v) // 2
    return v[m] if len(v) % 2 else 0.5 * (v[m - 1] + v[m])


def _ms(x: float | None) -> float | None:
    return None if x is None else round(1e3 * x, 1)
