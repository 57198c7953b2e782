"""Synthetic measurements from known parameters, with realistic noise and outliers.

For tests, for the worked example of docs/calibration.md and for checking a calibration
chain end to end (measurements -> fitted vehicle file -> simulation): each function draws
what a test stand or pendulum would record for the given true parameters from a seeded
`numpy.random.Generator`; `write_csv` writes them in the documented formats.

The default true parameters (`TRUE_*`) are those of a hex550 *as built*, which differs from
the shipped file companion/vehicles/hex550.toml (`HEX550_*`, the dissertation's numbers) by
5 to 20 % in every calibrated quantity: a calibration that wrote nothing, or wrote the
shipped numbers back, would be told apart from one that fitted the data.

The reversal model is the plant's (docs/equations.md §2.3): brake first order toward zero until the motor
stalls (|w| below a small speed, then 0), a dwell at zero, then a first-order rise to the
reverse speed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from companion.calibration.esc_map_fit import speed_on_branch
from companion.calibration.pendulum import period_from_inertia

# the shipped seed hexrotor (dissertation table 3.1, appendix A; companion/vehicles/hex550.toml)
HEX550_INERTIA = (0.0228, 0.0241, 0.0446)  # kg m^2
HEX550_MASS = 1.824  # kg
HEX550_MAP_FWD = (3.305e-4, 0.218, 1528.0)  # (A.15)
HEX550_MAP_REV = (-2.457e-4, 0.267, 1474.0)
HEX550_C_FWD = 1.8182e-5  # N s^2 (A.16)
HEX550_C_REV = 3.6364e-6
HEX550_DRAG = 0.1  # m
HEX550_TAU = 0.059  # s (A.10)
HEX550_HOVER_SPEED = 405.0  # rad/s
HEX550_REVERSAL_TIME = 0.45  # s

# the hex550 as built: what the synthetic measurements measure (each off the shipped value)
TRUE_MASS = HEX550_MASS  # weighed, not calibrated here (an input of the pendulum)
TRUE_INERTIA = (0.0251, 0.0262, 0.0490)  # +10 %, +9 %, +10 %
TRUE_MAP_FWD = (3.6e-4, 0.235, 1538.0)  # a +9 %, b +8 %, c +10 us: the shipped pulse for hover gives 11 % less speed
TRUE_MAP_REV = (-2.7e-4, 0.290, 1466.0)  # a +10 %, b +9 %, c -8 us
TRUE_C_FWD = 1.98e-5  # +9 %
TRUE_C_REV = 3.3e-6  # -9 %
TRUE_DRAG = 0.112  # +12 %
TRUE_TAU = 0.052  # -12 %
TRUE_N_ROTORS = 6
TRUE_HOVER_SPEED = math.sqrt(TRUE_MASS * 9.80665 / (TRUE_N_ROTORS * TRUE_C_FWD))  # 389 rad/s
PENDULUM_LENGTH = 1.0  # m
PENDULUM_RADII = (0.12, 0.12, 0.18)  # m, attachment radius per axis


def _outliers(rng: np.random.Generator, x: np.ndarray, fraction: float, size: float) -> np.ndarray:
    """Replace a fraction of the samples by gross errors of +-(3..6) * size."""
    x = x.copy()
    n = int(round(fraction * x.size))
    if n:
        idx = rng.choice(x.size, n, replace=False)
        x[idx] += rng.choice([-1.0, 1.0], n) * rng.uniform(3.0, 6.0, n) * size
    return x


def pendulum_periods(rng: np.random.Generator, inertia: Sequence[float] = TRUE_INERTIA, *,
                     mass_kg: float = TRUE_MASS, cable_length_m: float = PENDULUM_LENGTH,
                     radii_m: Sequence[float] = PENDULUM_RADII, repeats: int = 6, timing_sd_s: float = 0.005,
                     n_outliers: int = 1) -> dict[str, list]:
    """Timed periods (each the time of ten swings / 10, stopwatch error `timing_sd_s`), per axis,
    with `n_outliers` miscounted swings (a period 10 % off) among them."""
    cols: dict[str, list] = {k: [] for k in ("axis", "mass_kg", "cable_length_m", "radius_m", "period_s")}
    for axis, J, r in zip("xyz", inertia, radii_m):
        tau = period_from_inertia(mass_kg, cable_length_m, r, J)
        periods = tau + rng.normal(0.0, timing_sd_s, repeats)
        for i in range(min(n_outliers, repeats)):
            periods[rng.integers(repeats)] = tau * rng.choice([0.9, 1.1])
        for p in periods:
            cols["axis"].append(axis)
            cols["mass_kg"].append(mass_kg)
            cols["cable_length_m"].append(cable_length_m)
            cols["radius_m"].append(r)
            cols["period_s"].append(float(p))
    return cols


def swing_trace(rng: np.random.Generator, period_s: float, *, duration_s: float = 20.0, rate_hz: float = 100.0,
                amplitude_rad: float = 0.15, decay_1_s: float = 0.03, noise: float = 0.004,
                outlier_fraction: float = 0.01, rate: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """A gyro (rate, rad/s) or angle (rad) trace of a lightly damped swing of undamped period
    `period_s`, with white noise and gross outliers."""
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    wn = 2.0 * math.pi / period_s
    wd = math.sqrt(wn * wn - decay_1_s**2)
    phase = rng.uniform(0.0, 2.0 * math.pi)
    angle = amplitude_rad * np.exp(-decay_1_s * t) * np.cos(wd * t + phase)
    if rate:
        x = amplitude_rad * np.exp(-decay_1_s * t) * (-decay_1_s * np.cos(wd * t + phase) - wd * np.sin(wd * t + phase))
        size = amplitude_rad * wn
    else:
        x, size = angle, amplitude_rad
    x = x + rng.normal(0.0, noise, t.size)
    return t, _outliers(rng, x, outlier_fraction, size)


def esc_map_samples(rng: np.random.Generator, *, map_fwd: Sequence[float] = TRUE_MAP_FWD,
                    map_rev: Sequence[float] | None = TRUE_MAP_REV, pwm_min: float = 1000.0, pwm_max: float = 2000.0,
                    step_us: float = 10.0, speed_sd: float = 3.0, outlier_fraction: float = 0.03,
                    n_dropouts: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(PWM us, signed speed rad/s) over the PWM range; 0 inside the dead band (or below the
    start pulse); speed noise `speed_sd`, gross outliers and tachometer drop-outs (0 at speed)."""
    pwm = np.arange(pwm_min, pwm_max + 0.5 * step_us, step_us)
    fwd = np.asarray(map_fwd, float)
    w = np.where(pwm > fwd[2], speed_on_branch(pwm, fwd, True), 0.0)
    if map_rev is not None:
        rev = np.asarray(map_rev, float)
        w = np.where(pwm < rev[2], speed_on_branch(pwm, rev, False), w)
    turning = w != 0.0
    noisy = w + np.where(turning, rng.normal(0.0, speed_sd, w.size), 0.0)
    noisy[turning] = _outliers(rng, noisy[turning], outlier_fraction, 10.0 * speed_sd)
    fast = np.flatnonzero(np.abs(w) > 300.0)
    if n_dropouts and fast.size:
        noisy[rng.choice(fast, min(n_dropouts, fast.size), replace=False)] = 0.0
    return pwm, noisy


def thrust_samples(rng: np.random.Generator, *, c_fwd: float = TRUE_C_FWD, c_rev: float | None = TRUE_C_REV,
                   drag_m: float = TRUE_DRAG, speeds: Sequence[float] | None = None, repeats: int = 3,
                   force_sd_n: float = 0.03, torque_sd_n_m: float = 0.002, outlier_fraction: float = 0.03
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(signed speed rad/s, force N, torque N m) from a load cell at steady speeds, (A.16)."""
    if speeds is None:
        fwd = np.linspace(150.0, 900.0, 16)
        speeds = np.concatenate([fwd, -fwd]) if c_rev is not None else fwd
    w = np.repeat(np.asarray(speeds, float), repeats)
    w = w * (1.0 + rng.normal(0.0, 0.002, w.size))  # the speed is measured too
    f = np.where(w >= 0.0, c_fwd * w**2, -(c_rev or 0.0) * w**2)
    force = _outliers(rng, f + rng.normal(0.0, force_sd_n, w.size), outlier_fraction, 10.0 * force_sd_n)
    torque = _outliers(rng, drag_m * f + rng.normal(0.0, torque_sd_n_m, w.size), outlier_fraction, 10.0 * torque_sd_n_m)
    return w, force, torque


def step_trace(rng: np.random.Generator, *, tau_s: float = TRUE_TAU, levels: Sequence[float] = (300, 550, 400, 700, 450),
               hold_s: float = 0.5, rate_hz: float = 500.0, delay_s: float = 0.0, speed_sd: float = 2.0,
               outlier_fraction: float = 0.01) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time s, command rad/s, speed rad/s) of first-order (A.10) responses to command steps
    between `levels`, each held `hold_s`; the first level is the settled start."""
    t = np.arange(0.0, hold_s * len(levels), 1.0 / rate_hz)
    k = np.minimum((t // hold_s).astype(int), len(levels) - 1)
    command = np.asarray(levels, float)[k]
    w = np.empty_like(t)
    w[0] = levels[0]
    for i in range(1, t.size):
        t_cmd = k[i] * hold_s
        if k[i] != k[i - 1]:
            w_start = w[i - 1]
            seg_start = t_cmd
        s = t[i] - seg_start - delay_s if k[i] > 0 else -1.0
        if k[i] == 0 or s < 0:
            w[i] = w_start if k[i] > 0 else levels[0]
        else:
            w[i] = command[i] + (w_start - command[i]) * math.exp(-s / tau_s)
    speed = _outliers(rng, w + rng.normal(0.0, speed_sd, t.size), outlier_fraction, 15.0 * speed_sd)
    return t, command, speed


def reversal_model(t: np.ndarray, *, w_start: float, w_reverse: float, tau_brake_s: float, tau_rise_s: float,
                   stall_speed: float, dwell_s: float) -> np.ndarray:
    """Speed (rad/s) after a reverse command at t = 0: first-order brake toward zero until
    |w| <= stall_speed, `dwell_s` at zero, first-order rise to `w_reverse`."""
    t_stall = tau_brake_s * math.log(abs(w_start) / stall_speed)
    t_rise = t_stall + dwell_s
    return np.where(t < 0.0, w_start,
                    np.where(t < t_stall, w_start * np.exp(-np.clip(t, 0, None) / tau_brake_s),
                             np.where(t < t_rise, 0.0,
                                      w_reverse * (1.0 - np.exp(-np.clip(t - t_rise, 0, None) / tau_rise_s)))))


def reversal_time_of_model(*, w_start: float, w_reverse: float, tau_brake_s: float, tau_rise_s: float,
                           stall_speed: float, dwell_s: float) -> float:
    """The model's time from the reverse command to 90 % of the reverse speed (s)."""
    return tau_brake_s * math.log(abs(w_start) / stall_speed) + dwell_s + tau_rise_s * math.log(10.0)


REVERSAL_DEFAULTS = dict(w_start=TRUE_HOVER_SPEED, w_reverse=-600.0, tau_brake_s=TRUE_TAU,
                         tau_rise_s=TRUE_TAU, stall_speed=30.0, dwell_s=0.12)  # -> 0.373 s (shipped: 0.45)
TRUE_REVERSAL_TIME = reversal_time_of_model(**REVERSAL_DEFAULTS)


def reversal_trace(rng: np.random.Generator, *, n_reversals: int = 2, hold_s: float = 1.2, rate_hz: float = 500.0,
                   speed_sd: float = 2.0, outlier_fraction: float = 0.01, **model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time s, command rad/s, speed rad/s): hover, reverse, back to hover, ... `n_reversals`
    forward-to-reverse commands (the way back is first order with tau_rise_s)."""
    p = {**REVERSAL_DEFAULTS, **model}
    dt = 1.0 / rate_hz
    pieces_t, pieces_c, pieces_w = [], [], []
    t0 = 0.0
    lead = np.arange(0.0, 0.3, dt)
    pieces_t.append(lead)
    pieces_c.append(np.full(lead.size, p["w_start"]))
    pieces_w.append(np.full(lead.size, p["w_start"]))
    t0 = lead[-1] + dt
    for _ in range(n_reversals):
        s = np.arange(0.0, hold_s, dt)
        pieces_t.append(t0 + s)
        pieces_c.append(np.full(s.size, p["w_reverse"]))
        pieces_w.append(reversal_model(s, **p))
        t0 += s.size * dt
        back = reversal_model(s, w_start=p["w_reverse"], w_reverse=p["w_start"], tau_brake_s=p["tau_brake_s"],
                              tau_rise_s=p["tau_rise_s"], stall_speed=p["stall_speed"], dwell_s=p["dwell_s"])
        pieces_t.append(t0 + s)
        pieces_c.append(np.full(s.size, p["w_start"]))
        pieces_w.append(back)
        t0 += s.size * dt
    t = np.concatenate(pieces_t)
    command = np.concatenate(pieces_c)
    w = np.concatenate(pieces_w)
    turning = w != 0.0
    speed = w + np.where(turning, rng.normal(0.0, speed_sd, w.size), 0.0)
    speed = _outliers(rng, speed, outlier_fraction, 15.0 * speed_sd)
    return t, command, speed


def write_csv(path: str | Path, columns: Mapping[str, Sequence]) -> Path:
    """Write columns (header = keys, e.g. 'pwm_us') as CSV, one sample a row."""
    path = Path(path)
    keys = list(columns)
    n = len(columns[keys[0]])
    lines = [",".join(keys)]
    for i in range(n):
        cells = []
        for key in keys:
            v = columns[key][i]
            cells.append(v if isinstance(v, str) else f"{float(v):.9g}")
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_example_set(directory: str | Path, seed: int = 2021) -> dict[str, Path]:
    """Write a full set of example measurements of the hex550 as built (`TRUE_*`) into `directory`:
    pendulum.csv (timed periods for x and y, a gyro trace for z: swing_z.csv), esc_map.csv,
    thrust.csv, steps.csv and reversal.csv. Returns the paths by name."""
    rng = np.random.default_rng(seed)
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    out: dict[str, Path] = {}
    periods = pendulum_periods(rng, n_outliers=1)
    keep = [i for i, a in enumerate(periods["axis"]) if a != "z"]
    table = {k: [v[i] for i in keep] for k, v in periods.items()}
    table["trace_file"] = [""] * len(keep)
    tau_z = period_from_inertia(TRUE_MASS, PENDULUM_LENGTH, PENDULUM_RADII[2], TRUE_INERTIA[2])
    t, x = swing_trace(rng, tau_z)
    out["swing_z"] = write_csv(d / "swing_z.csv", {"time_s": t, "rate_rad_s": x})
    for key, value in (("axis", "z"), ("mass_kg", TRUE_MASS), ("cable_length_m", PENDULUM_LENGTH),
                       ("radius_m", PENDULUM_RADII[2]), ("period_s", ""), ("trace_file", "swing_z.csv")):
        table[key].append(value)
    out["pendulum"] = write_csv(d / "pendulum.csv", table)
    pwm, w = esc_map_samples(rng)
    out["esc_map"] = write_csv(d / "esc_map.csv", {"pwm_us": pwm, "speed_rad_s": w})
    w, f, q = thrust_samples(rng)
    out["thrust"] = write_csv(d / "thrust.csv", {"speed_rad_s": w, "force_n": f, "torque_n_m": q})
    t, c, w = step_trace(rng)
    out["steps"] = write_csv(d / "steps.csv", {"time_s": t, "command_rad_s": c, "speed_rad_s": w})
    t, c, w = reversal_trace(rng)
    out["reversal"] = write_csv(d / "reversal.csv", {"time_s": t, "command_rad_s": c, "speed_rad_s": w})
    return out


if __name__ == "__main__":
    import sys

    if len(sys.argv) != 2:
        print("usage: python -m companion.calibration.synthetic OUTDIR", file=sys.stderr)
        sys.exit(2)
    for name, p in write_example_set(sys.argv[1]).items():
        print(p)
