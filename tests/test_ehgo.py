"""EHGO chains: exact discretisation, pole matching, O(eps) recovery, Euler's limit (docs/equations.md §5)."""

import math

import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_lyapunov

from companion.estimation import ehgo
from companion.fault.detector import lyapunov_matrix

SEED_ALPHA = (3.0, 3.0, 0.6)


def test_chain_model_is_the_exact_discretisation():
    for order, r in [(3, 2), (4, 2), (4, 3), (5, 2)]:
        Phi, Gamma = ehgo.chain_model(order, r, 0.01)
        A = np.eye(order, k=1)
        np.testing.assert_allclose(Phi, expm(A * 0.01), atol=1e-15)
        # Gamma = integral_0^T expm(A s) e_r ds: the top-right block of expm of the augmented matrix
        aug = np.zeros((order + 1, order + 1))
        aug[:order, :order] = A
        aug[r - 1, order] = 1.0
        np.testing.assert_allclose(Gamma, expm(aug * 0.01)[:order, order], rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("alpha, eps", [(SEED_ALPHA, 0.025), (SEED_ALPHA, 0.002), ((4.0, 6.0, 4.0, 1.0), 0.05)])
def test_pole_matching_places_the_images_of_the_continuous_poles(alpha, eps):
    d = ehgo.design_chain(alpha, eps, 0.01)
    # compare characteristic polynomials: (s + 1)^4 has a repeated root, whose numerical
    # eigenvalues split by ~machine-eps^(1/4) although the polynomial is exact
    got = np.poly(d.error_matrix)
    want = np.real(np.poly(np.exp(ehgo.continuous_poles(alpha, eps) * 0.01)))
    np.testing.assert_allclose(got, want, atol=1e-10)


def test_forward_euler_limit_and_exact_stability():
    """Spec 5.4: Euler with alpha = (3, 3, 0.6) is stable only for T/eps < 1.20."""
    T = 0.01
    assert ehgo.design_chain(SEED_ALPHA, T / 1.15, T, method="euler").spectral_radius < 1.0
    assert ehgo.design_chain(SEED_ALPHA, T / 1.25, T, method="euler").spectral_radius > 1.0
    for eps in (0.025, 0.008, 0.002, 0.0005):
        assert ehgo.design_chain(SEED_ALPHA, eps, T).spectral_radius < 1.0


def _observe_sinusoid(eps, T, method, t_end=12.0, sub=20, noise=0.0, rng=None):
    """y'' = phi + sigma(t), phi = 0.5 known, sigma = sin(t) unknown; returns the max
    disturbance-estimate error after the transient."""
    d = ehgo.design_chain(SEED_ALPHA, eps, T, method=method)
    X = np.zeros((1, 3))
    pos, vel = 0.0, 0.0
    worst = 0.0
    h = T / sub
    for k in range(int(t_end / T)):
        t = k * T
        y = np.array([pos + (noise * rng.standard_normal() if noise else 0.0)])
        ehgo.correct(X, y, d.Lc)
        if not np.all(np.isfinite(X)) or abs(X[0, 2]) > 1e6:
            return math.inf
        if t > 4.0:
            worst = max(worst, abs(X[0, 2] - math.sin(t)))
        ehgo.propagate(X, np.array([0.5]), d.Phi, d.Gamma)
        for i in range(sub):  # the true system, integrated exactly for constant phi
            ti = t + i * h
            acc0 = 0.5 + math.sin(ti)
            jerk = math.cos(ti)
            pos += vel * h + acc0 * h * h / 2 + jerk * h ** 3 / 6
            vel += acc0 * h + jerk * h * h / 2
    return worst


def test_chain_recovers_a_sinusoidal_disturbance_within_order_eps():
    errs = {eps: _observe_sinusoid(eps, 0.001, "exact") for eps in (0.04, 0.02, 0.01)}
    for eps, err in errs.items():
        assert err < 8 * eps  # O(eps): lag ~ eps a2/a3 = 5 eps times |sigma'| <= 1
    assert 1.6 < errs[0.04] / errs[0.02] < 2.4 and 1.6 < errs[0.02] / errs[0.01] < 2.4


def test_exact_discretisation_is_unbiased_and_stable_where_euler_diverges():
    T = 0.01
    assert _observe_sinusoid(0.005, T, "euler") == math.inf
    exact = _observe_sinusoid(0.005, T, "exact")
    assert exact < 0.05


def test_pole_matched_noise_gain_is_about_half_of_euler():
    """Spec 5.4: white-noise gain y -> sigma^ about 250 (pole matched) against 450 (Euler)."""
    exact = ehgo.noise_gain(ehgo.design_chain(SEED_ALPHA, 0.025, 0.01), 2)
    euler = ehgo.noise_gain(ehgo.design_chain(SEED_ALPHA, 0.025, 0.01, method="euler"), 2)
    assert exact == pytest.approx(250, rel=0.05) and euler == pytest.approx(450, rel=0.05)
    rng = np.random.default_rng(3)
    d = ehgo.design_chain(SEED_ALPHA, 0.025, 0.01)
    X = np.zeros((1, 3))
    est = []
    for k in range(40000):
        ehgo.correct(X, np.array([rng.standard_normal()]), d.Lc)
        est.append(X[0, 2])
        ehgo.propagate(X, np.zeros(1), d.Phi, d.Gamma)
    assert np.std(est[1000:]) == pytest.approx(exact, rel=0.05)


def test_fourth_order_chain_follows_a_ramp_disturbance_without_lag():
    T = 0.01
    d3 = ehgo.design_chain(SEED_ALPHA, 0.025, T)
    d4 = ehgo.design_chain((4.0, 6.0, 4.0, 1.0), 0.05, T)
    X3, X4 = np.zeros((1, 3)), np.zeros((1, 4))
    for k in range(2000):
        t = k * T
        y = np.array([0.1 * t ** 3 / 6])  # y'' = sigma = 0.1 t, a ramp
        for X, d in ((X3, d3), (X4, d4)):
            ehgo.correct(X, y, d.Lc)
        if k == 1999:
            assert abs(X4[0, 2] - 0.1 * t) < 1e-6 and abs(X4[0, 3] - 0.1) < 1e-6
            assert abs(X3[0, 2] - 0.1 * t) == pytest.approx(0.1 * 0.025 * 3 / 0.6, rel=0.05)
        for X, d in ((X3, d3), (X4, d4)):
            ehgo.propagate(X, np.zeros(1), d.Phi, d.Gamma)


def test_saturation_helpers():
    assert ehgo.saturate(5.0, 2.0) == 2.0 and ehgo.saturate(-5.0, 2.0) == -2.0 and ehgo.saturate(1.5, 2.0) == 1.5
    assert ehgo.position_bound(0.01, 2.0) == pytest.approx(0.01, rel=1e-4)
    assert ehgo.position_bound(100.0, 2.0) == pytest.approx(2.0)


def test_lyapunov_matrix_closed_form_matches_scipy():
    b1, b2 = 40.0, 20.0
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-b1 * np.eye(3), -b2 * np.eye(3)]])
    P = solve_continuous_lyapunov(A.T, -np.eye(6))
    np.testing.assert_allclose(lyapunov_matrix(b1, b2), P, rtol=1e-10)
    assert not np.allclose(solve_continuous_lyapunov(A, -np.eye(6)), P)  # the tempting wrong call
