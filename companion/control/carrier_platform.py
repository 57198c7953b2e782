"""Output feedback of the carrier-platform (docs/equations.md §10; dissertation 4.7, 4.10): feedback
linearization of the platform pose with EHGO estimates, the inverse map to the carrier's
thrust and attitude, and the carrier's attitude loop.

One control tick (period T, states and frames as in `companion.models.carrier_platform`):

1. EHGO correction with the new measurement (docs/equations.md §5.4 structure, `companion.estimation.ehgo`):
   chains on xP, yP (one design) and alpha (its own eps), measured: the platform's position
   and angle, state `[q, q', sigma_q, (sigma_q')]` per coordinate; and the carrier's chain
   on its measured angle (step 4).
2. Pose law (4.7), with the saturated estimates (docs/equations.md §5.3):
   `tau_c = M(q^) (-k1 e1 - k2 e2 - sigma_q^ + q_d'') + C(q^, q'^) q'^ + G(q^)`,
   e1 = q^ - q_d, e2 = q'^ - q_d' (`M (-f)` written out: no inverse needed).
3. Inverse map: `u3 = tau1 c(alpha) + tau2 s(alpha) + tau3 / L`,
   `u1 = |(u3 c(alpha) - tau1, tau2 - u3 s(alpha))|`,
   `beta_c = atan2(u3 c(alpha) - tau1, tau2 - u3 s(alpha))`.
4. Carrier attitude: beta_c passes a critically damped command filter (bandwidth wf,
   exact zero-order hold) giving `beta_r, beta_r', beta_r''`; a third-order chain on the
   measured beta, state `[beta, beta', sigma_beta]`;
   `u2 = IQ (beta_r'' - k3 (beta^ - beta_r) - k4 (beta'^ - beta_r') - sigma_beta^)`.
   This departs from the seed's chain on `beta~ = beta - beta_c` whose lumped varsigma_beta
   carries -beta_c'' (docs/equations.md §10): beta_c is recomputed every tick from noisy estimates, and
   differentiating that staircase twice inside the observer kept u2 on its limit and lost
   the platform within 1.5 s at the seed's noise (docs/carrier-platform.md, with numbers).
5. The inputs are clipped to the vehicle file's limits; the chains are propagated over the
   tick with the known parts of the inputs actually sent: `q1'' = M^-1 (tau(alpha^, beta, u1,
   u3) - C q'^ - G)` with the measured carrier angle, `beta~'' = u2 / IQ`.

`zero_estimates` (the ablation): the disturbance estimates sigma_q^, sigma_beta^ are
zeroed in the control (the observer still runs and supplies the rates).
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel
from companion._kernels.record import Record
from companion.config.carrier_platform import CarrierPlatformVehicle
from companion.estimation.ehgo import correct, design_chain, propagate, saturate
from companion.models.carrier_platform import bias_forces, input_map, mass_matrix, model_params, solve3

# out[] of `control_tick`
U_SENT = slice(0, 3)  # u1 (N), u2 (N m), u3 (N) after the limits
BETA_C = 3  # beta_c (rad)
U_DEMAND = slice(4, 7)  # the same before the limits
N_OUT = 7


@kernel
def inverse_map(tau: np.ndarray, alpha: float, L: float) -> tuple[float, float, float]:
    """`(u1, u3, beta_c)` whose generalised forces (4.1) are `tau` (docs/equations.md §10): the exact
    inverse of `companion.models.carrier_platform.input_map` for u1 > 0."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    u3 = tau[0] * ca + tau[1] * sa + tau[2] / L
    a = u3 * ca - tau[0]
    b = tau[1] - u3 * sa
    return math.sqrt(a * a + b * b), u3, math.atan2(a, b)


@kernel
def control_tick(Xq: np.ndarray, Xb: np.ndarray, Fb: np.ndarray, y: np.ndarray, ref: np.ndarray, out: np.ndarray, C,
                 P) -> None:
    """One tick, in place on the chains Xq (3, rho) and Xb (1, rho), the command filter
    Fb = [beta_r, beta_r'] and out (N_OUT).
    y = measured `[xP, yP, alpha, beta]`; ref rows `q_d, q_d', q_d''` (3, 3)."""
    c = C[0]
    p = P[0]
    # every chain corrected through one call site (numba inlines each call site: one costs a
    # third of the compilation of three; [:] makes the record's fixed-shape gains plain
    # arrays of one type); the beta chain's measurement is beta itself
    blocks, measured, gains = (Xq[0:2], Xq[2:3], Xb[0:1]), (y[0:2], y[2:3], y[3:4]), (c.Lc_q[:], c.Lc_a[:], c.Lc_b[:])
    for b in range(3):
        correct(blocks[b], measured[b], gains[b])
    q = Xq[:, 0].copy()
    qd = np.empty(3)
    v = np.empty(3)
    for i in range(3):
        bound = c.rate_bound[0] if i < 2 else c.rate_bound[1]
        sbound = c.sigma_bound[0] if i < 2 else c.sigma_bound[1]
        qd[i] = saturate(Xq[i, 1], bound)
        sigma = saturate(Xq[i, 2], sbound) * c.use_estimates
        v[i] = -c.k1 * (q[i] - ref[0, i]) - c.k2 * (qd[i] - ref[1, i]) - sigma + ref[2, i]
    M = mass_matrix(q[2], P)
    bias = bias_forces(q[2], qd[2], P)  # C q'^ + G
    tau = np.empty(3)
    for i in range(3):  # M v + bias, written out: a 3x3 product is cheaper than a BLAS call
        tau[i] = M[i, 0] * v[0] + M[i, 1] * v[1] + M[i, 2] * v[2] + bias[i]
    u1, u3, beta_c = inverse_map(tau, q[2], p.L)
    # carrier attitude: beta_c through the command filter, the beta chain (corrected above)
    r_acc = c.wf * c.wf * (beta_c - Fb[0]) - 2.0 * c.wf * Fb[1]
    sigma_b = saturate(Xb[0, 2], c.sigma_beta_bound) * c.use_estimates
    u2 = p.IQ * (r_acc - c.k3 * (Xb[0, 0] - Fb[0]) - c.k4 * (saturate(Xb[0, 1], c.beta_rate_bound) - Fb[1]) - sigma_b)
    r0 = c.Af[0, 0] * Fb[0] + c.Af[0, 1] * Fb[1] + c.Bf[0] * beta_c
    Fb[1] = c.Af[1, 0] * Fb[0] + c.Af[1, 1] * Fb[1] + c.Bf[1] * beta_c
    Fb[0] = r0
    out[4], out[5], out[6] = u1, u2, u3
    out[0] = min(max(u1, c.u1_min), c.u1_max)
    out[1] = min(max(u2, -c.u2_max), c.u2_max)
    out[2] = min(max(u3, -c.u3_max), c.u3_max)
    out[3] = beta_c
    # propagate with the known parts of what is sent
    known = input_map(q[2], y[3], out[0], out[2], P) - bias
    phi_b = np.empty(1)
    phi_b[0] = out[1] / p.IQ
    chains, known_parts = (Xq[0:3], Xb[0:1]), (solve3(M, known), phi_b)
    models, inputs = (c.Phi_q[:, :], c.Phi_b[:, :]), (c.Gamma_q[:], c.Gamma_b[:])  # [:]: plain arrays
    for b in range(2):
        propagate(chains[b], known_parts[b], models[b], inputs[b])


def command_filter(wf: float, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of the critically damped filter
    `r'' = wf^2 (beta_c - r) - 2 wf r'`: `[r, r'][k+1] = Af [r, r'][k] + Bf beta_c[k]`.
    Closed form (a double pole at -wf): `expm(A T) = e^(-wf T) [[1 + wf T, T], [-wf^2 T, 1 - wf T]]`,
    and Bf is the step response at T, `[1 - e^(-wf T) (1 + wf T), wf^2 T e^(-wf T)]`."""
    T = period_s
    e = math.exp(-wf * T)
    Af = e * np.array([[1.0 + wf * T, T], [-wf * wf * T, 1.0 - wf * T]])
    Bf = np.array([1.0 - e * (1.0 + wf * T), wf * wf * T * e])
    return Af, Bf


class CarrierPlatformController:
    """The controller and its observer state. `tick(y, ref)` returns `out` (see `U_SENT`,
    `BETA_C`, `U_DEMAND`); `Xq`, `Xb` are the chains (live)."""

    def __init__(self, vehicle: CarrierPlatformVehicle, zero_estimates: bool = False) -> None:
        v = vehicle
        self.vehicle = v
        self.period_s = 1.0 / v.rate_hz
        dq = design_chain(v.observer_q.alpha, v.observer_q.eps, self.period_s, 2, v.discretisation)
        # the angle's chain: same model (Phi, Gamma: same order and period), its own gain
        da = design_chain(v.observer_alpha.alpha, v.observer_alpha.eps, self.period_s, 2, v.discretisation)
        db = design_chain(v.observer_beta.alpha, v.observer_beta.eps, self.period_s, 2, v.discretisation)
        Af, Bf = command_filter(v.beta_filter_rad_s, self.period_s)
        self.P = model_params(v.platform_mass_kg, v.carrier_mass_kg, v.platform_inertia_kg_m2, v.carrier_inertia_kg_m2,
                              v.rod_length_m, v.gravity_m_s2).array
        self.C = Record(
            k1=v.k_q[0], k2=v.k_q[1], k3=v.k_beta[0], k4=v.k_beta[1],
            u1_min=v.u1_min_n, u1_max=v.u1_max_n, u2_max=v.u2_max_nm, u3_max=v.u3_max_n,
            rate_bound=np.array(v.rate_bound), sigma_bound=np.array(v.sigma_bound),
            beta_rate_bound=v.beta_rate_bound, sigma_beta_bound=v.sigma_beta_bound,
            use_estimates=0.0 if zero_estimates else 1.0, wf=v.beta_filter_rad_s, Af=Af, Bf=Bf,
            Lc_q=dq.Lc, Lc_a=da.Lc, Phi_q=dq.Phi, Gamma_q=dq.Gamma, Lc_b=db.Lc, Phi_b=db.Phi, Gamma_b=db.Gamma,
        ).array
        self.Xq = np.zeros((3, dq.order))
        self.Xb = np.zeros((1, db.order))
        self.Fb = np.zeros(2)
        self.out = np.zeros(N_OUT)

    def reset(self, y: np.ndarray) -> None:
        """Start at rest at the measured pose (the vehicle is taken over hovering)."""
        self.Xq[:] = 0.0
        self.Xq[:, 0] = y[:3]
        self.Xb[:] = 0.0
        self.Xb[0, 0] = y[3]
        self.Fb[:] = (y[3], 0.0)

    def tick(self, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        control_tick(self.Xq, self.Xb, self.Fb, y, ref, self.out, self.C, self.P)
        return self.out

    @property
    def sigma_q(self) -> np.ndarray:
        """sigma_q^ (m/s^2, m/s^2, rad/s^2), unsaturated."""
        return self.Xq[:, 2]

    @property
    def sigma_beta(self) -> float:
        """sigma_beta^ (rad/s^2), unsaturated."""
        return float(self.Xb[0, 2])
