"""The best any controller could do after a quad-x rotor loss: an optimal-control study on the
plant's own airframe file (docs/fault-tolerance.md, section 4.2).

    PYTHONPATH=. .venv/bin/python benchmarks/quad_rotor_loss_optimum.py [--rotor 1] [--horizon 1.0]

Question: from the state at the failure (level hover at rest), with the plant's first-order
ESCs (`esc.time_constant_s`), its rotor force range (0 .. the force at `pwm_max_us`, no
reversal) and the rotor commands frozen at hover for the detection delay, does ANY sequence of
the three remaining rotors' commands keep the tilt bounded and reach a state from which the
relaxed hover can be held? The controller is given everything: the true state, no noise, and
an optimiser that sees the future.

Method (direct single shooting). The command is piecewise constant over the controller's
ticks (100 Hz): each remaining rotor's speed target `w_cmd = u w_max`, `u` in [0, 1]
(the ESC follows `w' = (w_cmd - w) / tau_m`, the force is `c w^2`, the drag torque `k w^2`;
`sitl.plant.dynamics` with the same constants). The plant's rigid-body equations are
integrated with RK4 at 2 ms (`_simulate`, compiled). Cost, minimised with L-BFGS-B over the
box [0, 1]^(3 N) with forward-difference gradients (all perturbed trajectories in one compiled
call): a soft maximum of the tilt over the horizon (log-sum-exp, temperature 2 deg) plus small
terms for the end state (tilt, horizontal and vertical speed). Several starts (hover commands;
the partner cut and the neighbours at full force, which spins up fastest; random), the best
kept. This is a local optimiser: its result is an upper bound on the best peak tilt, a
sequence that exists, not proof that nothing better does.

Then the capture. Table 2: from each optimum's end state, the gain-scheduled discrete LQR
about the relaxed hover (Mueller and D'Andrea's approach, IJRR 2016;
`companion.control.relaxed_hover_lqr`, RH-1..RH-4), true state, on the same rigid body and
ESCs for 4 s, with a slow position loop over the failure point. Table 3 (`--lqr-only`, seconds):
that LQR alone from the failure, per detection delay, scheduled and with the design at r*
only: what the companion flies, with perfect knowledge.
"""

from __future__ import annotations

import argparse
import math
import time

import numba
import numpy as np
from scipy.optimize import minimize

from companion.config.vehicle import GRAVITY
from companion.control import relaxed_hover_lqr as rh
from companion.fault.reconfiguration import choose
from companion.models.rotation import rotation_from_quat
from sitl.plant.airframe import load_airframe

H = 0.002  # s, integration step
TICK = 0.01  # s, the controller's period (quad-x: 100 Hz)
SUB = int(round(TICK / H))
SOFT_DEG = 2.0  # temperature of the soft maximum of the tilt
CRASH_TILT_DEG = 80.0  # the simulator's crash criterion (companion.flight.metrics.CRASH_TILT_RAD)


@numba.njit(cache=False)
def _deriv(y, wc, Bf, Bq, health, c, k, J, m, g, tau_m, dy):
    n = wc.shape[0]
    fx = fy = fz = tx = ty = tz = 0.0
    for j in range(n):
        w = y[13 + j]
        f = c * w * w * health[j]
        q = k * w * w * health[j]
        fx += Bf[0, j] * f
        fy += Bf[1, j] * f
        fz += Bf[2, j] * f
        tx += Bf[3, j] * f + Bq[3, j] * q
        ty += Bf[4, j] * f + Bq[4, j] * q
        tz += Bf[5, j] * f + Bq[5, j] * q
        dy[13 + j] = (wc[j] - w) / tau_m
    qw, qx, qy, qz = y[6], y[7], y[8], y[9]
    dy[0], dy[1], dy[2] = y[3], y[4], y[5]
    dy[3] = ((1 - 2 * (qy * qy + qz * qz)) * fx + 2 * (qx * qy - qw * qz) * fy + 2 * (qx * qz + qw * qy) * fz) / m
    dy[4] = (2 * (qx * qy + qw * qz) * fx + (1 - 2 * (qx * qx + qz * qz)) * fy + 2 * (qy * qz - qw * qx) * fz) / m
    dy[5] = (2 * (qx * qz - qw * qy) * fx + 2 * (qy * qz + qw * qx) * fy + (1 - 2 * (qx * qx + qy * qy)) * fz) / m + g
    ox, oy, oz = y[10], y[11], y[12]
    dy[6] = 0.5 * (-qx * ox - qy * oy - qz * oz)
    dy[7] = 0.5 * (qw * ox + qy * oz - qz * oy)
    dy[8] = 0.5 * (qw * oy - qx * oz + qz * ox)
    dy[9] = 0.5 * (qw * oz + qx * oy - qy * ox)
    dy[10] = (tx - (oy * J[2] * oz - oz * J[1] * oy)) / J[0]
    dy[11] = (ty - (oz * J[0] * ox - ox * J[2] * oz)) / J[1]
    dy[12] = (tz - (ox * J[1] * oy - oy * J[0] * ox)) / J[2]


@numba.njit(cache=False)
def _rk4(y, wc, Bf, Bq, health, c, k, J, m, g, tau_m, h):
    n = y.shape[0]
    k1, k2, k3, k4 = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    _deriv(y, wc, Bf, Bq, health, c, k, J, m, g, tau_m, k1)
    _deriv(y + 0.5 * h * k1, wc, Bf, Bq, health, c, k, J, m, g, tau_m, k2)
    _deriv(y + 0.5 * h * k2, wc, Bf, Bq, health, c, k, J, m, g, tau_m, k3)
    _deriv(y + h * k3, wc, Bf, Bq, health, c, k, J, m, g, tau_m, k4)
    y += (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    qn = math.sqrt(y[6] ** 2 + y[7] ** 2 + y[8] ** 2 + y[9] ** 2)
    y[6:10] /= qn


@numba.njit(cache=False)
def _simulate(y0, wcmd, Bf, Bq, health, c, k, J, m, g, tau_m, h, sub, tilts, ends):
    """Fly the tick-wise speed targets `wcmd` (N, n) from `y0`; tilt (rad) after every tick
    into `tilts` (N,), the end state into `ends` (17,)."""
    y = y0.copy()
    for t in range(wcmd.shape[0]):
        for s in range(sub):
            _rk4(y, wcmd[t], Bf, Bq, health, c, k, J, m, g, tau_m, h)
        r33 = 1.0 - 2.0 * (y[7] * y[7] + y[8] * y[8])
        tilts[t] = math.acos(min(1.0, max(-1.0, r33)))
    ends[:] = y


@numba.njit(cache=False)
def _batch(y0, base, pert, alive, w_max, n_frozen, Bf, Bq, health, c, k, J, m, g, tau_m, h, sub, tilts, ends):
    """Trajectory b of the batch flies `base + pert[b]` (free ticks x alive rotors, fractions
    of w_max) after `n_frozen` ticks at the hover commands in `y0`."""
    N = n_frozen + base.shape[0]
    n = Bf.shape[1]
    for b in range(pert.shape[0]):
        wc = np.empty((N, n))
        for t in range(N):
            for j in range(n):
                wc[t, j] = y0[13 + j]
        for t in range(base.shape[0]):
            for a in range(alive.shape[0]):
                u = min(1.0, max(0.0, base[t, a] + pert[b, t, a]))
                wc[n_frozen + t, alive[a]] = u * w_max
        _simulate(y0, wc, Bf, Bq, health, c, k, J, m, g, tau_m, h, sub, tilts[b], ends[b])


class Problem:
    """One optimisation: the airframe's constants, the lost rotor, the delay and horizon."""

    def __init__(self, af, lost: int, delay_s: float, horizon_s: float) -> None:
        self.af = af
        n = af.n_rotors
        self.Bf, self.Bq = af.wrench_matrices()
        self.c, self.k = af.thrust_coeff_fwd, af.torque_coeff_fwd
        W = self.Bf + self.Bq * (self.k / self.c)
        self.M = np.vstack((-W[2], W[3:]))  # thrust up and body torque per newton of rotor force
        self.J, self.m = np.asarray(af.inertia, float), af.mass_kg
        self.tau_m = af.esc.time_constant_s
        a, b, cc = af.esc.map_fwd
        self.w_max = (-b + math.sqrt(b * b - 4 * a * (cc - af.esc.pwm_max_us))) / (2 * a)
        self.health = np.ones(n)
        self.health[lost] = 0.0
        self.alive = np.array([j for j in range(n) if j != lost], dtype=np.int64)
        w_hover = math.sqrt(self.m * GRAVITY / n / self.c)
        self.y0 = np.zeros(13 + n)
        self.y0[6] = 1.0
        self.y0[13:] = w_hover
        self.n_frozen = int(round(delay_s / TICK))
        self.N = int(round(horizon_s / TICK))
        self.n_free = self.N - self.n_frozen

    def run(self, U: np.ndarray, pert: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        U = U.reshape(self.n_free, len(self.alive))
        if pert is None:
            pert = np.zeros((1,) + U.shape)
        tilts = np.empty((pert.shape[0], self.N))
        ends = np.empty((pert.shape[0], self.y0.shape[0]))
        _batch(self.y0, U, pert, self.alive, self.w_max, self.n_frozen, self.Bf, self.Bq, self.health,
               self.c, self.k, self.J, self.m, GRAVITY, self.tau_m, H, SUB, tilts, ends)
        return tilts, ends

    def cost_of(self, tilts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Soft maximum of the tilt (deg) plus the end state's tilt and speeds."""
        d = np.degrees(tilts) / SOFT_DEG
        top = d.max(axis=1)
        soft = SOFT_DEG * (top + np.log(np.mean(np.exp(d - top[:, None]), axis=1)))
        end_tilt = np.degrees(tilts[:, -1])
        v_h = np.hypot(ends[:, 3], ends[:, 4])
        return soft + 0.2 * end_tilt + 1.0 * v_h + 2.0 * np.abs(ends[:, 5])

    def fun_grad(self, x: np.ndarray, step: float = 1e-5) -> tuple[float, np.ndarray]:
        nx = x.size
        pert = np.zeros((nx + 1, nx))
        # the step points inside the box (a one-sided difference that never leaves [0, 1])
        sgn = np.where(x > 1.0 - step, -1.0, 1.0)
        pert[np.arange(1, nx + 1), np.arange(nx)] = step * sgn
        tilts, ends = self.run(x, pert.reshape((nx + 1, self.n_free, len(self.alive))))
        J = self.cost_of(tilts, ends)
        return float(J[0]), (J[1:] - J[0]) / (step * sgn)

    def optimise(self, starts: list[np.ndarray], iters: int) -> tuple[np.ndarray, float]:
        best = (None, math.inf)
        for x0 in starts:
            res = minimize(self.fun_grad, x0.ravel(), jac=True, method="L-BFGS-B",
                           bounds=[(0.0, 1.0)] * x0.size, options={"maxiter": iters})
            if res.fun < best[1]:
                best = (res.x, float(res.fun))
        return best

    def starts(self, seed: int = 1) -> list[np.ndarray]:
        na = len(self.alive)
        hover = np.full((self.n_free, na), self.y0[13] / self.w_max)
        lost = int(np.flatnonzero(self.health == 0)[0])
        pos = self.af.positions
        partner = int(np.argmax(np.linalg.norm(pos[:, :2] - pos[lost, :2], axis=1)))
        spin = np.ones((self.n_free, na))
        spin[:, list(self.alive).index(partner)] = 0.0
        rng = np.random.default_rng(seed)
        return [hover, spin, 0.5 * (hover + spin), rng.uniform(0.2, 0.8, (self.n_free, na))]

    def describe(self, x: np.ndarray) -> dict:
        tilts, ends = self.run(x)
        t = np.degrees(tilts[0])
        e = ends[0]
        return {"peak_tilt_deg": float(t.max()), "end_tilt_deg": float(t[-1]),
                "alt_loss_m": float(e[2]), "drift_m": float(np.hypot(e[0], e[1])),
                "speed_h_m_s": float(np.hypot(e[3], e[4])), "v_down_m_s": float(e[5]),
                "spin_rad_s": float(e[12]), "rates_xy_rad_s": float(np.hypot(e[10], e[11])), "end": e}


def relaxed_hovers(p: Problem) -> list[rh.RelaxedHover]:
    """The gain-scheduled LQR of RH-3 (`relaxed_hover_lqr.schedule`) about the relaxed hover
    the reconfiguration picks for these rotors (`companion.fault.reconfiguration.choose`, from
    the airframe's own geometry)."""
    n = p.af.n_rotors
    lost = int(np.flatnonzero(p.health == 0)[0])
    choice = choose(p.M, p.J[2], p.m, np.zeros(n), np.full(n, p.c * p.w_max ** 2), lost + 1,
                    inertia_xy=float(np.mean(p.J[:2])))
    running = np.ones(n)
    running[[j - 1 for j in choice.stopped]] = 0.0
    return rh.schedule(p.M, running, p.c, p.J, p.m, GRAVITY, p.tau_m, TICK, p.w_max, choice.spin_rate_rad_s)


def fly_lqr(p: Problem, y_start: np.ndarray, seconds: float, frozen_ticks: int = 0, scheduled: bool = True,
            k_pos: float = 0.6, k_vel: float = 1.2) -> dict:
    """The relaxed-hover LQR (RH-4) flown with the true state from `y_start` (after
    `frozen_ticks` at the start's rotor commands), its spin axis steered back over the
    failure point (the origin) and its height held by a slow position loop
    (`a = -k_pos p - k_vel v`, `wanted_axis`, at most `WANTED_AXIS_MAX_TILT_RAD`; the vertical
    speed error `v_d + (k_pos / k_vel) z`). `scheduled` False: only the design at r*."""
    designs = relaxed_hovers(p)
    if not scheduled:
        designs = designs[-1:]
    spins = np.array([abs(h.spin) for h in designs])
    margin = rh.SCHEDULE_MARGIN * spins[-1]
    y = y_start.copy()
    n = p.y0.shape[0] - 13
    tilts, wcmd, ends = np.empty(1), np.empty((1, n)), np.empty(y.shape[0])
    peak, dist_max, crash, zeta = 0.0, 0.0, None, 0.0
    spin_last, axis_last = [], []
    for t in range(int(seconds / TICK)):
        if t < frozen_ticks:
            wcmd[0] = y_start[13:]
        else:
            R = rotation_from_quat(y[6:10])
            d = rh.wanted_axis(-k_pos * y[0:3] - k_vel * y[3:6], GRAVITY, rh.WANTED_AXIS_MAX_TILT_RAD)
            h = designs[rh.scheduled_design(spins, y[12], margin)]
            v_err = y[5] + (k_pos / k_vel) * y[2]
            zeta += TICK * v_err
            wcmd[0] = rh.command(h, R.T @ d, y[10:13], y[13:], v_err, zeta)
        _simulate(y, wcmd, p.Bf, p.Bq, p.health, p.c, p.k, p.J, p.m, GRAVITY, p.tau_m, H, SUB, tilts, ends)
        y = ends.copy()
        peak = max(peak, math.degrees(tilts[0]))
        dist_max = max(dist_max, float(np.hypot(y[0], y[1])))
        if peak > CRASH_TILT_DEG:
            crash = t * TICK
            break
        if t * TICK > seconds - 1.0:
            spin_last.append(abs(y[12]))
            axis_last.append(math.degrees(rh.axis_tilt(y[6:10], y[10:13])))
    out = {"peak_tilt_deg": peak, "crash_s": crash, "dist_max_m": dist_max, "dist_end_m": float(np.hypot(y[0], y[1])),
           "height_change_m": float(-y[2]), "speed_m_s": float(np.linalg.norm(y[3:6]))}
    if crash is None:
        out.update(spin=(min(spin_last), max(spin_last)), axis_tilt_deg=max(axis_last))
    return out


def _row(prefix: str, c: dict) -> str:
    if c["crash_s"] is not None:
        return f"{prefix}  {c['peak_tilt_deg']:15.1f}  passes {CRASH_TILT_DEG:.0f} deg at {c['crash_s']:.2f} s"
    return (f"{prefix}  {c['peak_tilt_deg']:15.1f}  {c['spin'][0]:8.1f} .. {c['spin'][1]:5.1f}  {c['axis_tilt_deg']:12.1f}"
            f"  {c['dist_max_m']:9.2f} / {c['dist_end_m']:4.2f}  {c['height_change_m']:13.2f}  {c['speed_m_s']:9.2f}")


CAPTURE_HEADER = ("peak tilt (deg)  spin last s (rad/s)  axis tilt (deg)  from failure point max / end (m)"
                  "  height change (m)  speed (m/s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--airframe", default="quad-x")
    ap.add_argument("--rotor", type=int, default=1)
    ap.add_argument("--horizon", type=float, default=1.0, help="s of optimised commands")
    ap.add_argument("--delays", default="0,30,40,50", help="ms, comma-separated")
    ap.add_argument("--iters", type=int, default=150)
    ap.add_argument("--lqr-only", action="store_true", help="table 3 only (seconds, not minutes)")
    args = ap.parse_args()
    af = load_airframe(args.airframe)
    print(f"{af.name}, rotor {args.rotor} lost in hover; ESC {af.esc.time_constant_s * 1e3:.0f} ms, "
          f"horizon {args.horizon:g} s, commands every {TICK * 1e3:.0f} ms")
    found = {}
    if args.lqr_only:
        args.delays = ""
    print("\n1. the best input found (true state, commands frozen at hover for the delay)")
    print("   delay (ms)  peak tilt (deg)  tilt at end  alt. loss (m)  drift (m)  speed h (m/s)  v down (m/s)"
          "  spin (rad/s)  xy rates (rad/s)  time (s)")
    for delay in (float(d) / 1e3 for d in args.delays.split(",") if d):
        t0 = time.perf_counter()
        p = Problem(af, args.rotor - 1, delay, args.horizon)
        x, _ = p.optimise(p.starts(), args.iters)
        d = p.describe(x)
        found[delay] = (p, d)
        print(f"   {delay * 1e3:10.0f}  {d['peak_tilt_deg']:15.1f}  {d['end_tilt_deg']:11.1f}  {d['alt_loss_m']:13.2f}"
              f"  {d['drift_m']:9.2f}  {d['speed_h_m_s']:13.2f}  {d['v_down_m_s']:12.2f}  {d['spin_rad_s']:12.1f}"
              f"  {d['rates_xy_rad_s']:16.1f}  {time.perf_counter() - t0:8.1f}")
    print("\n2. then the scheduled relaxed-hover LQR (true state, 4 s); axis tilt: the body rate vector's"
          " from vertical, last s")
    print(f"   delay (ms)  {CAPTURE_HEADER}")
    for delay, (p, d) in found.items():
        print(_row(f"   {delay * 1e3:10.0f}", fly_lqr(p, d["end"], 4.0)))
    print("\n3. the scheduled LQR alone from the failure (what the companion flies), true state, 6 s")
    print(f"   rotor  delay (ms)  schedule  {CAPTURE_HEADER}")
    for delay in (0.03, 0.04, 0.05, 0.06):
        p = Problem(af, args.rotor - 1, delay, 1.0)
        for sched in (True, False):
            c = fly_lqr(p, p.y0, 6.0, p.n_frozen, sched)
            print(_row(f"   {args.rotor:5d}  {delay * 1e3:10.0f}  {'yes' if sched else 'r* only':8s}", c))


if __name__ == "__main__":
    main()
