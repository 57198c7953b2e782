"""What a quadrotor that loses a rotor in hover needs, from the plant's own airframe file
(docs/fault-tolerance.md, section 4).

    PYTHONPATH=. .venv/bin/python benchmarks/quad_rotor_loss.py [--airframe quad-x] [--vehicle quad-x]

Prints three tables:

1. The relaxed-hover equilibria of the three rotors left (Mueller and D'Andrea's, without
   aerodynamic yaw drag, which this plant does not model): zero yaw torque needs the diagonal
   partner's force equal to the two neighbours' sum; the partner's unbalanced roll/pitch torque
   is carried by the gyroscopic torque of the spin, `f_p d = (J_z - J_xy) r^2 tan(cone)`.
   Per cone angle: spin rate, rotor forces, and whether they are within the rotor's range.
2. The tumble after the loss, idealised: this airframe's rigid body and first-order ESCs,
   the vehicle's control rate and reduced-attitude gains with *perfect* state knowledge, the
   rotor commands frozen at hover until the controller reacts (the detection delay). Per
   reaction delay and thrust law (projected on the tilted axis, RA-5; or kept along it,
   RA-5'): peak tilt in the first second, when it passes 80 deg, the horizontal speed then.
3. Body-rate estimates in relaxed hover: the absolute EHGO chain (Euler coordinates, the
   vehicle's `[observer.rotation]`) against the SO(3) estimate of
   `companion.estimation.spin_rates`, from attitude samples with 0.1 deg noise.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from companion.config.vehicle import GRAVITY, load_vehicle
from companion.estimation import ehgo
from companion.estimation.spin_rates import rotation_log_rate, update_spin_rates
from companion.models.dynamics import rotational_known_part
from companion.models.rotation import (body_rate_matrix, euler_from_quat, quat_from_rotvec, quat_multiply, rotation_from_euler,
                                      rotation_from_quat, wrap_angle)
from sitl.plant.airframe import load_airframe

CRASH_TILT_DEG = 80.0


def _wrench_per_force(af) -> np.ndarray:
    """(4, n): [thrust up; roll, pitch, yaw torque] per newton of each rotor's force."""
    B_f, B_q = af.wrench_matrices()
    W = B_f + B_q * (af.torque_coeff_fwd / af.thrust_coeff_fwd)
    return np.vstack((-W[2], W[3:]))


def _max_force(af) -> float:
    a, b, c = af.esc.map_fwd
    w = (-b + math.sqrt(b * b - 4 * a * (c - af.esc.pwm_max_us))) / (2 * a)
    return af.thrust_coeff_fwd * w * w


def equilibria(af, lost: int) -> None:
    M = _wrench_per_force(af)
    n = af.n_rotors
    partner = int(np.argmax(np.linalg.norm(af.positions[:, :2] - af.positions[lost, :2], axis=1)))
    d = float(np.linalg.norm(af.positions[partner, :2]))  # the partner's arm about the neighbours' diagonal
    J = af.inertia
    dj = J[2] - 0.5 * (J[0] + J[1])
    f_max = _max_force(af)
    m = af.mass_kg
    print(f"\n1. relaxed hover of {af.name}, rotor {lost + 1} lost (partner {partner + 1}); "
          f"rotor force range 0..{f_max:.2f} N, J_z - J_xy = {dj:.4f} kg m^2")
    others = [j for j in range(n) if j not in (lost, partner)]
    b = abs(M[3, partner])
    print(f"   partner stopped: yaw torque b m g = {b * m * GRAVITY:.3f} N m, {b * m * GRAVITY / J[2]:.2f} rad/s^2 "
          "for ever: no equilibrium without aerodynamic yaw drag")
    print("   cone (deg)  spin (rad/s)  partner (N)  neighbours (N)  within range")
    for cone in (0.05, 0.10, 0.15, 0.20, 0.30):
        thrust = m * GRAVITY / math.cos(cone)
        f_p = thrust / 2.0  # zero yaw torque: f_p = sum of the neighbours
        r = math.sqrt(f_p * d / (dj * math.tan(cone)))
        ok = f_p <= f_max and f_p / 2 <= f_max
        print(f"   {math.degrees(cone):9.1f}  {r:12.1f}  {f_p:11.2f}  {f_p / 2:7.2f} each  {'yes' if ok else 'NO'}"
              f"   ({[j + 1 for j in others]})")


def tumble(af, vehicle, lost: int, delay_s: float, hold: bool, t_end: float = 1.0, h: float = 5e-4) -> dict:
    """The idealised tumble (table 2): perfect state, frozen hover commands until `delay_s`."""
    M = _wrench_per_force(af)
    n = af.n_rotors
    J, m = af.inertia, af.mass_kg
    c, tau_m = af.thrust_coeff_fwd, af.esc.time_constant_s
    f_max = _max_force(af)
    alive = [j for j in range(n) if j != lost]
    A_inv = np.linalg.inv(M[:3, alive])
    k_d = vehicle.control.beta[1]
    k_p = vehicle.control.beta[0] / k_d
    T = 1.0 / vehicle.control.rate_hz
    every = int(round(T / h))
    R, Om, v = np.eye(3), np.zeros(3), np.zeros(3)
    f_cmd = np.full(n, m * GRAVITY / n)
    w = np.sqrt(f_cmd / c)
    health = np.ones(n)
    health[lost] = 0.0
    peak, crash_t, speed = 0.0, None, 0.0
    for k in range(int(t_end / h)):
        t = k * h
        if k % every == 0 and t >= delay_s:
            b3 = R[:, 2]
            e = np.cross(b3, np.array([0.0, 0.0, 1.0]))
            acc = k_d * (R.T @ (k_p * e) - Om)
            tq = J * acc + np.cross(Om, J * Om)
            cos_err = max(b3[2], 0.3)
            u = min(m * GRAVITY / cos_err, 0.9 * 2 * f_max) if hold else max(m * GRAVITY * b3[2], 0.2 * m * GRAVITY)
            # torque first: the thrust moves within the range that keeps every rotor in bounds
            cu, base = A_inv[:, 0], A_inv[:, 1:] @ tq[:2]
            lo, hi = -np.inf, np.inf
            for i in range(3):
                if abs(cu[i]) > 1e-12:
                    a1, a2 = -base[i] / cu[i], (f_max - base[i]) / cu[i]
                    lo, hi = max(lo, min(a1, a2)), min(hi, max(a1, a2))
            if lo <= hi:
                u = min(max(u, lo), hi)
            f_cmd[:] = 0.0
            f_cmd[alive] = np.clip(cu * u + base, 0.0, f_max)
        w += h * (np.sqrt(f_cmd / c) - w) / tau_m
        wr = M @ (c * w * w * health)
        v += h * (R @ np.array([0.0, 0.0, -wr[0] / m]) + np.array([0.0, 0.0, GRAVITY]))
        Om += h * (wr[1:] - np.cross(Om, J * Om)) / J
        R = R @ rotation_from_quat(quat_from_rotvec(Om * h))
        tilt = math.degrees(math.acos(min(1.0, R[2, 2])))
        peak = max(peak, tilt)
        if tilt > CRASH_TILT_DEG:
            crash_t, speed = t, float(np.hypot(v[0], v[1]))
            break
    else:
        speed = float(np.hypot(v[0], v[1]))
    return {"peak": peak, "crash": crash_t, "speed": speed}


def rate_estimates(vehicle, spin: float, cone: float, seconds: float = 3.0, seed: int = 1) -> tuple[float, float]:
    """RMS body-rate error (rad/s) of the absolute EHGO chain and of the SO(3) estimate in a
    relaxed hover spinning at `spin` with the body rates `cone` off the body z axis (table 3)."""
    J = vehicle.inertia.astype(float)
    T = 1.0 / vehicle.control.rate_hz
    rt = vehicle.observer.rotation
    design = ehgo.design_chain(rt.alpha, rt.eps, T, 2, "exact")
    Om = np.array([spin * math.tan(cone), 0.0, spin])
    tau = np.cross(Om, J * Om)  # the static torque that holds the relaxed hover
    rng = np.random.default_rng(seed)
    sigma = math.radians(0.1)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    step = quat_from_rotvec(Om * T)
    Xa = np.zeros((3, len(rt.alpha)))
    omega_sr = Om.copy()
    R_prev = None
    err_e, err_s = [], []
    for k in range(int(seconds / T)):
        q = quat_multiply(q, step)
        eta = euler_from_quat(q) + rng.normal(0.0, sigma, 3)
        innov = Xa[:, 0] + np.array([wrap_angle(eta[a] - Xa[a, 0]) for a in range(3)])
        ehgo.correct(Xa, innov, design.Lc)
        Xa[2, 0] = wrap_angle(Xa[2, 0])
        R = rotation_from_euler(*eta)
        if R_prev is not None:
            update_spin_rates(omega_sr, rotation_log_rate(R_prev, R, T), tau, J, T, 0.3)
        R_prev = R
        if k * T > 1.0:  # after the chain's transient
            err_e.append(body_rate_matrix(eta[0], eta[1]) @ Xa[:, 1] - Om)
            err_s.append(omega_sr - Om)
        ehgo.propagate(Xa, rotational_known_part(eta, Xa[:, 1].copy(), tau, J), design.Phi, design.Gamma)
    rms = lambda e: float(np.sqrt(np.mean(np.sum(np.square(e), axis=1))))  # noqa: E731
    return rms(np.array(err_e)), rms(np.array(err_s))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--airframe", default="quad-x")
    ap.add_argument("--vehicle", default="quad-x")
    ap.add_argument("--rotor", type=int, default=1)
    args = ap.parse_args()
    af, vehicle = load_airframe(args.airframe), load_vehicle(args.vehicle)
    lost = args.rotor - 1
    equilibria(af, lost)
    print(f"\n2. the tumble, idealised (perfect state, {vehicle.control.rate_hz:g} Hz, ESC {af.esc.time_constant_s * 1e3:.0f} ms)")
    print("   reaction (ms)  thrust law   peak tilt (deg)  passes 80 deg at (s)  horizontal speed then (m/s)")
    for delay in (0.0, 0.02, 0.03, 0.04, 0.05, 0.06):
        for hold in (False, True):
            r = tumble(af, vehicle, lost, delay, hold)
            when = f"{r['crash']:.3f}" if r["crash"] is not None else "never (1 s)"
            print(f"   {delay * 1e3:13.0f}  {'kept (5p)' if hold else 'projected':10s}  {r['peak']:15.1f}  {when:>20s}  {r['speed']:10.1f}")
    print(f"\n3. body-rate estimates in relaxed hover, 0.1 deg attitude noise, {vehicle.control.rate_hz:g} Hz "
          f"(EHGO eps {vehicle.observer.rotation.eps:g} s: poles at {1 / vehicle.observer.rotation.eps:.1f} rad/s)")
    print("   spin (rad/s)  cone (deg)  EHGO RMS error (rad/s)  SO(3) RMS error (rad/s)")
    for spin in (5.0, 15.0, 29.3):
        e, s = rate_estimates(vehicle, spin, 0.15)
        print(f"   {spin:12.1f}  {math.degrees(0.15):10.1f}  {e:22.2f}  {s:23.2f}")


if __name__ == "__main__":
    main()
