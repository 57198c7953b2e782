"""Body rates of a spinning vehicle on SO(3) (companion.estimation.spin_rates, SR-1..SR-3)
against the absolute EHGO chain the reduced-attitude law used before."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config.vehicle import load_vehicle
from companion.estimation import ehgo
from companion.estimation.spin_rates import rotation_log_rate, update_spin_rates
from companion.models.dynamics import rotational_known_part
from companion.models.rotation import (body_rate_matrix, euler_from_quat, quat_from_rotvec, quat_multiply,
                                      rotation_from_euler, rotation_from_quat, wrap_angle)


def test_the_log_of_two_samples_is_the_constant_rate_between_them():
    omega = np.array([1.3, -4.4, 29.3])
    T = 0.01
    R0 = rotation_from_euler(0.2, -0.1, 2.0)
    R1 = R0 @ rotation_from_quat(quat_from_rotvec(omega * T))
    assert np.allclose(rotation_log_rate(R0, R1, T), omega, atol=1e-9)
    assert np.allclose(rotation_log_rate(R0, R0, T), 0.0)


def _relaxed_hover_rates(spin: float, seconds: float = 2.0) -> tuple[float, float]:
    """A rigid body in relaxed hover (quad-x's inertia, body rates 0.15 rad off the body z
    axis, the static torque that holds them), sampled at the control rate with 0.1 deg of
    noise: RMS error (rad/s) of the absolute EHGO chain and of SR-1..SR-3."""
    v = load_vehicle("quad-x")
    J = v.inertia.astype(float)
    T = 1.0 / v.control.rate_hz
    rt = v.observer.rotation
    design = ehgo.design_chain(rt.alpha, rt.eps, T, 2, "exact")
    Om = np.array([spin * math.tan(0.15), 0.0, spin])
    tau = np.cross(Om, J * Om)
    rng = np.random.default_rng(3)
    q, step = np.array([1.0, 0.0, 0.0, 0.0]), quat_from_rotvec(Om * T)
    Xa = np.zeros((3, len(rt.alpha)))
    est, R_prev = Om.copy(), None
    err_e, err_s = [], []
    for k in range(int(seconds / T)):
        q = quat_multiply(q, step)
        eta = euler_from_quat(q) + rng.normal(0.0, math.radians(0.1), 3)
        ehgo.correct(Xa, Xa[:, 0] + np.array([wrap_angle(eta[a] - Xa[a, 0]) for a in range(3)]), design.Lc)
        Xa[2, 0] = wrap_angle(Xa[2, 0])
        R = rotation_from_euler(*eta)
        if R_prev is not None:
            update_spin_rates(est, rotation_log_rate(R_prev, R, T), tau, J, T, 0.3)
        R_prev = R
        if k * T > 1.0:
            err_e.append(body_rate_matrix(eta[0], eta[1]) @ Xa[:, 1] - Om)
            err_s.append(est - Om)
        ehgo.propagate(Xa, rotational_known_part(eta, Xa[:, 1].copy(), tau, J), design.Phi, design.Gamma)
    rms = [float(np.sqrt(np.mean(np.sum(np.square(e), axis=1)))) for e in (err_e, err_s)]
    return rms[0], rms[1]


@pytest.mark.parametrize("spin", [5.0, 29.3])
def test_rates_follow_a_relaxed_hover_spin_the_euler_chain_cannot(spin):
    """At quad-x's relaxed-hover spin (29.3 rad/s) the roll and pitch angles swing at the
    spin frequency, beyond the chain's 17 rad/s: its rates are off by about 1 rad/s RMS. The
    estimate on SO(3), whose prediction carries the gyroscopic coupling, stays at the
    noise's 0.1 rad/s at any spin."""
    chain, so3 = _relaxed_hover_rates(spin)
    assert so3 < 0.2
    if spin > 20.0:
        assert chain > 0.6
