"""Benchmark of `companion review` on a long flight log.

    .venv/bin/python benchmarks/bench_review.py [--minutes 60] [--rate-hz 200] [--log F.mcap] [--keep]

Generates (or reuses, with `--log` naming an existing file) a flight log of the given
length written by `companion.flightlog.writer.FlightLog` with the messages
`companion.flightlog.recorder` and the runtime write (measurement, estimates, reference,
command, modelled rotor speeds, truth, timing, detector at the control rate; bridge status
at 20 Hz, link statistics at 1 Hz; mission phases, events, text log). The signals are
synthesised (this measures the reader, not the controller): a figure-eight with take-off
and landing, sinusoidal disturbances, rotor 4 failing five minutes before the end and the
detector isolating it. Then it runs the review (metrics, figures, HTML) and prints the
time of each stage and the HTML size.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from companion.flightlog.writer import FlightLog

N_ROTORS = 6
BLOCK_S = 10.0


def _quat_from_euler(e: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler (n, 3) -> quaternion w, x, y, z (n, 4)."""
    cr, sr = np.cos(e[:, 0] / 2), np.sin(e[:, 0] / 2)
    cp, sp = np.cos(e[:, 1] / 2), np.sin(e[:, 1] / 2)
    cy, sy = np.cos(e[:, 2] / 2), np.sin(e[:, 2] / 2)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)


def _phase(t: float, duration: float) -> str:
    if t < 5.0:
        return "preflight"
    if t < 15.0:
        return "takeoff"
    if t < duration - 25.0:
        return "track"
    if t < duration - 5.0:
        return "land"
    return "landed"


def _smooth(x: np.ndarray) -> np.ndarray:
    """0 -> 1 with zero slope at both ends (smoothstep)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _reference(t: np.ndarray, duration: float) -> np.ndarray:
    """Position reference (n, 3): take-off to 1.5 m, figure-eight, landing."""
    h = 1.5
    up = _smooth((t - 5.0) / 10.0) * _smooth((duration - 5.0 - t) / 20.0)
    w = 2 * math.pi / 20.0
    ramp = _smooth((t - 15.0) / 5.0) * _smooth((duration - 25.0 - t) / 5.0)
    return np.stack([1.0 * np.sin(w * t) * ramp, 0.5 * np.sin(2 * w * t) * ramp, -h * up], axis=1)


FAILURE_BUMP_M = 1.5  # peak of the position error the failure causes (before its 1.5 s decay)
FAILURE_BUMP_DIRECTION = (0.7, -0.5, 0.5)  # its direction (not a unit vector: |d| = 0.995)


def generate_log(path: Path, duration_s: float = 3600.0, rate_hz: float = 200.0, seed: int = 0,
                 events: bool = True) -> int:
    """Write a synthetic flight log of `duration_s` at `rate_hz`; returns the number of
    messages. Rotor 4 fails at max(duration - 300 s, 0.6 duration); the detector channel
    flags the detection 50 ms and the isolation 120 ms later. `events=False` leaves out the
    failure events (injected, detected, isolated), as a log of a real flight or of a
    detector that logs no events would: the channels alone then say what happened."""
    rng = np.random.default_rng(seed)
    T = 1.0 / rate_hz
    n_total = int(round(duration_s * rate_hz))
    fail_t = max(duration_s - 300.0, 0.6 * duration_s)
    detect_t, isolate_t = fail_t + 0.05, fail_t + 0.12
    f32 = np.float32
    log = FlightLog(path, epoch="sim", metadata={
        "vehicle": "hex550", "scenario": "bench-long", "seed": seed, "runner": "bench_review (synthetic)",
        "n_rotors": N_ROTORS, "control_rate_hz": rate_hz})
    log.write("/mission", 0, {"t": 0.0, "phase": "preflight"})
    log.text(0, 20, "synthetic flight log for the review benchmark")
    phase = "preflight"
    w_hover = 405.0
    injected = detected = isolated = False
    link = dict(rx_msgs=0, rx_bytes=0, rx_errors=0, rx_dropped=0, tx_msgs=0, mocap_rx=0, mocap_rejected=0,
                commands_sent=0, watchdog_events=0)
    block = int(BLOCK_S * rate_hz)
    for k0 in range(0, n_total, block):
        n = min(block, n_total - k0)
        t = (k0 + np.arange(n)) * T
        ref = _reference(t, duration_s)
        vel = np.gradient(ref, T, axis=0)
        acc = np.gradient(vel, T, axis=0)
        jerk = np.gradient(acc, T, axis=0)
        failed = t >= fail_t
        bump = np.where(failed, FAILURE_BUMP_M * np.exp(-np.clip(t - fail_t, 0, None) / 1.5) * np.clip((t - fail_t) / 0.3, 0, 1), 0.0)
        err = 0.02 * np.stack([np.sin(0.7 * t + 1), np.cos(0.5 * t), 0.5 * np.sin(0.9 * t)], axis=1)
        err += rng.normal(0, 0.002, (n, 3)) + bump[:, None] * np.array(FAILURE_BUMP_DIRECTION)
        pos = ref + err
        euler_ref = np.stack([acc[:, 1] / 9.81, -acc[:, 0] / 9.81, np.zeros(n)], axis=1)
        euler = euler_ref + 0.01 * np.stack([np.sin(1.3 * t), np.cos(1.1 * t), 0.3 * np.sin(0.2 * t)], axis=1)
        euler[:, 2] += np.where(failed, 0.4 * (1 - np.exp(-np.clip(t - fail_t, 0, None))), 0.0)
        euler += rng.normal(0, 0.002, (n, 3))
        quat = _quat_from_euler(euler)
        d_tr = 0.5 * np.stack([np.cos(t), np.sin(t), np.cos(t)], axis=1)
        d_rot = np.stack([np.sin(t), np.cos(t), np.sin(t)], axis=1)
        sig_rho = d_tr + rng.normal(0, 0.03, (n, 3))
        vs_xi = d_rot + rng.normal(0, 0.1, (n, 3)) + np.where(failed & (t < isolate_t), 40.0, 0.0)[:, None]
        w_true = w_hover + 15 * np.sin(np.outer(t, np.ones(N_ROTORS)) * 2.0 + np.arange(N_ROTORS)) + rng.normal(0, 2, (n, N_ROTORS))
        w_true[:, 3] = np.where(failed, w_true[:, 3] * np.exp(-np.clip(t - fail_t, 0, None) / 0.05), w_true[:, 3])
        w_model = w_true + rng.normal(0, 3, (n, N_ROTORS))
        w_model[:, 3] = np.where(failed & (t < isolate_t), w_hover, w_model[:, 3])
        w_cmd = w_model + rng.normal(0, 5, (n, N_ROTORS))
        pwm = 1100 + 800 * np.clip(w_cmd / 900.0, 0, 1)
        forces = 1.09e-5 * w_cmd ** 2
        states_t = np.stack([pos, vel + rng.normal(0, 0.01, (n, 3)), sig_rho, np.gradient(sig_rho, T, axis=0) * 0.01], axis=2)
        states_r = np.stack([euler, np.gradient(euler, T, axis=0), vs_xi, np.zeros((n, 3))], axis=2)
        period = T + rng.normal(0, 2e-5, n)
        over = rng.random(n) < 2e-4
        period[over] += 3 * T
        latency = 1.5e-3 + np.abs(rng.normal(0, 3e-4, n))
        compute = 1.8e-4 + np.abs(rng.normal(0, 2e-5, n))
        norms = np.abs(vs_xi).sum(axis=1, keepdims=True) * 0 + 40.0 + rng.normal(0, 2, (n, 7))
        norms[:, 0] = np.linalg.norm(vs_xi, axis=1)
        norms[:, 4] = np.where(failed, np.linalg.norm(d_rot, axis=1), norms[:, 4])
        vdot = -1.0 + rng.normal(0, 0.3, n) + np.where(failed & (t < isolate_t), 80.0, 0.0)
        xi_sq = np.abs(rng.normal(0, 0.05, n))
        residual = np.abs(rng.normal(0, 0.6, n)) + np.where(failed & (t < isolate_t + 0.2), 40.0, 0.0)
        sigma_abs = vs_xi + np.where(failed, 35.0, 0.0)[:, None] * np.array([0.5, -0.8, 0.3])
        cast = {name: a.astype(f32) for name, a in dict(
            pos=pos, ref=ref, vel=vel, acc=acc, jerk=jerk, euler=euler, euler_ref=euler_ref, quat=quat,
            meas=pos + rng.normal(0, 1e-4, (n, 3)), eta=euler + rng.normal(0, 1.7e-3, (n, 3)),
            d_tr=d_tr, d_rot=d_rot, sig_rho=sig_rho, vs_xi=vs_xi, w_true=w_true, w_model=w_model, w_cmd=w_cmd,
            pwm=pwm, forces=forces, states_t=states_t, states_r=states_r, norms=norms,
            normalized=(pwm - 1500) / 400, sigma_abs=sigma_abs).items()}
        c = cast
        zeros3 = np.zeros(3, f32)
        for i in range(n):
            k = k0 + i
            ti = float(t[i])
            t_ns = round(ti * 1e9)
            ph = _phase(ti, duration_s)
            if ph != phase:
                phase = ph
                log.write("/mission", t_ns, {"t": ti, "phase": ph})
                log.text(t_ns, 20, f"mission phase {ph}")
            if not injected and ti >= fail_t:
                injected = True
                if events:
                    log.event(t_ns, "rotor_failure_injected", rotor=4)
                log.text(t_ns, 30, "rotor 4 failed (injected)")
            if not detected and ti >= detect_t:
                detected = True
                if events:
                    log.event(t_ns, "failure_detected", residual=40.5, residual_threshold=3.2, lyapunov=79.0,
                              lyapunov_threshold=2.0, argmin_rotor=4)
            if not isolated and ti >= isolate_t:
                isolated = True
                if events:
                    log.event(t_ns, "rotor_isolated", rotor=4, argmin_rotor=4, cosines=[0.1, -0.2, 0.3, 0.98, 0.2, -0.1])
                    log.event(t_ns, "mode_switch", mode=4)
                log.text(t_ns, 40, "rotor 4 isolated, switching to mode 4")
            mode = 4 if isolated else 0
            log.write("/measurement", t_ns, {"t": ti, "position": c["meas"][i], "euler": c["eta"][i], "quaternion": c["quat"][i],
                                             "mocap_age_s": 0.004, "attitude_age_s": 0.001})
            log.write("/estimate/translation", t_ns, {"t": ti, "model": mode, "states": c["states_t"][i], "sigma_rho": c["sig_rho"][i]})
            log.write("/estimate/rotation", t_ns, {"t": ti, "model": mode, "states": c["states_r"][i], "varsigma_xi": c["vs_xi"][i]})
            log.write("/reference", t_ns, {"t": ti, "position": c["ref"][i], "velocity": c["vel"][i], "acceleration": c["acc"][i],
                                           "jerk": c["jerk"][i], "yaw": 0.0, "euler": c["euler_ref"][i], "euler_rate": zeros3,
                                           "thrust_n": 17.9})
            log.write("/command", t_ns, {"t": ti, "seq": k, "mode": mode, "thrust_n": 17.9, "torque_nm": zeros3,
                                         "forces_n": c["forces"][i], "rotor_speed_cmd": c["w_cmd"][i], "pwm_us": c["pwm"][i],
                                         "normalized": c["normalized"][i], "sent": True})
            log.write("/rotor_speed/model", t_ns, {"t": ti, "rad_s": c["w_model"][i]})
            log.write("/truth", t_ns, {"t": ti, "position": c["pos"][i], "velocity": c["vel"][i], "quaternion": c["quat"][i],
                                       "euler": c["euler"][i], "body_rates": zeros3, "rotor_speeds": c["w_true"][i],
                                       "disturbance_rotation": c["d_rot"][i], "disturbance_translation": c["d_tr"][i],
                                       "failed_rotor": 4 if injected else 0})
            log.write("/timing", t_ns, {"t": ti, "period_s": float(period[i]), "latency_s": float(latency[i]),
                                        "compute_s": float(compute[i]), "overrun": bool(over[i])})
            log.write("/detector", t_ns, {"t": ti, "vdot": float(vdot[i]), "threshold": 2.0 - float(xi_sq[i]),
                                          "lyapunov": float(vdot[i] + xi_sq[i]), "lyapunov_threshold": 2.0,
                                          "residual": float(residual[i]), "residual_threshold": 3.2,
                                          "sigma_abs": c["sigma_abs"][i], "sigma_norms": c["norms"][i], "mode": mode,
                                          "detected": detected, "isolated_rotor": 4 if isolated else 0,
                                          "argmin_rotor": int(np.argmin(c["norms"][i][1:])) + 1, "health": []})
            link["rx_msgs"] += 3
            link["rx_bytes"] += 120
            link["tx_msgs"] += 1
            link["mocap_rx"] += 1
            link["commands_sent"] += 1
            if k % 20 == 0:
                log.write("/bridge_status", t_ns, {"t": ti, "state": "companion" if ph not in ("preflight", "landed") else "idle",
                                                   "armed": ph != "preflight", "applied_pwm": c["pwm"][i],
                                                   "last_command_age_ms": 4.0 + float(latency[i]) * 1e3,
                                                   "accepted": k, "rejected": {}, "stale_handbacks": 0})
            if k % int(rate_hz) == 0:
                if rng.random() < 0.01:
                    link["rx_errors"] += 1
                    link["rx_dropped"] += 1
                log.write("/link", t_ns, {"t": ti, **link})
    log.close()
    return log.messages


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--rate-hz", type=float, default=200.0)
    ap.add_argument("--log", type=Path, help="log file to use (generated if it does not exist)")
    ap.add_argument("--out", type=Path, help="directory for the report (default: a temporary one)")
    args = ap.parse_args()

    from companion.review.cli import review_files

    tmp = tempfile.TemporaryDirectory()
    out = args.out or Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    log_path = args.log or out / "bench-long.mcap"
    if not log_path.exists():
        t0 = time.perf_counter()
        n = generate_log(log_path, args.minutes * 60.0, args.rate_hz)
        print(f"generated {log_path}: {n} messages, {log_path.stat().st_size / 1e6:.1f} MB in {time.perf_counter() - t0:.1f} s")
    html = out / "bench-long.html"
    t0 = time.perf_counter()
    stages = review_files([log_path], html=html, quiet=True)
    total = time.perf_counter() - t0
    print(f"review: {total:.1f} s total (" + ", ".join(f"{k} {v:.1f} s" for k, v in stages.items()) + ")")
    print(f"html:   {html.stat().st_size / 1e6:.2f} MB")
    tmp.cleanup()


if __name__ == "__main__":
    main()
