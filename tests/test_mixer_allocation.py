"""Mixer matrices from geometry (docs/equations.md §2.1), failure modes (§2.5), allocation (§6), App. E."""

import math

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from companion.control import allocation
from companion.models.mixer import LAYOUTS, failure_matrix, min_energy_inverse, mixer_matrix, opposite_rotor

R, B = 0.275, 0.1
S2, S3 = math.sqrt(2), math.sqrt(3)


def build(layout):
    angles, signs = LAYOUTS[layout]
    return mixer_matrix(np.radians(angles), R, np.array(signs, float), B)


def test_quad_matrix_is_dissertation_A2():
    expected = np.array([
        [1, 1, 1, 1],
        [-R / S2, -R / S2, R / S2, R / S2],
        [R / S2, -R / S2, -R / S2, R / S2],
        [B, -B, B, -B],
    ])
    np.testing.assert_allclose(build("quad-x"), expected, atol=1e-12)


def test_hex_matrix_is_dissertation_A5():
    expected = np.array([
        [1, 1, 1, 1, 1, 1],
        [-R / 2, -R, -R / 2, R / 2, R, R / 2],
        [R * S3 / 2, 0, -R * S3 / 2, -R * S3 / 2, 0, R * S3 / 2],
        [B, -B, B, -B, B, -B],
    ])
    np.testing.assert_allclose(build("hex-x"), expected, atol=1e-12)
    assert build("hex-x")[2, 1] == 0.0  # exact zeros, as printed


def test_octo_matrix_is_dissertation_A8():
    lo, hi = math.sqrt(2 - S2) / 2, math.sqrt(2 + S2) / 2
    expected = np.array([
        [1] * 8,
        [-R * lo, -R * hi, -R * hi, -R * lo, R * lo, R * hi, R * hi, R * lo],
        [R * hi, R * lo, -R * lo, -R * hi, -R * hi, -R * lo, R * lo, R * hi],
        [-B, B, -B, B, -B, B, -B, B],
    ])
    np.testing.assert_allclose(build("octo-x"), expected, atol=1e-12)


def test_failure_matrix_and_opposite_rotor():
    np.testing.assert_array_equal(np.diag(failure_matrix(6, 4)), [1, 1, 1, 0, 1, 1])
    np.testing.assert_array_equal(failure_matrix(6, 0), np.eye(6))
    assert [opposite_rotor(i, 6) for i in range(1, 7)] == [4, 5, 6, 1, 2, 3]
    with pytest.raises(ValueError):
        failure_matrix(6, 7)


def test_appendix_E_rank():
    """Rotor 4 failed: shutting rotor 1 off leaves roll/pitch/yaw rank 2 (uncontrollable,
    E.5); keeping rotor 1 for reverse thrust restores rank 3 (E.6)."""
    M = build("hex-x")
    J = np.diag([0.0228, 0.0241, 0.0446])

    def controllability_rank(Mmod):
        A = np.block([[np.zeros((3, 3)), np.eye(3)], [np.zeros((3, 3)), np.zeros((3, 3))]])
        Bm = np.vstack([np.zeros((3, 6)), np.linalg.inv(J) @ Mmod[1:]])
        return np.linalg.matrix_rank(np.hstack([np.linalg.matrix_power(A, k) @ Bm for k in range(6)]))

    both_off = M @ np.diag([0, 1, 1, 0, 1, 1])
    only_failed = M @ failure_matrix(6, 4)
    assert controllability_rank(both_off) < 6
    assert controllability_rank(only_failed) == 6


def test_one_sided_yaw_after_failure():
    """Spec 7: n^T M F(4) = -3 r e_1^T, so n^T u = -3 r f_1: at level hover (u = [mg, 0, 0, 0])
    the opposite rotor sits at exactly 0 N and, with f_1 <= 0, only one sign of yaw is left."""
    M = build("hex-x")
    n = np.array([0.0, 1.0, -S3, -R / B])
    np.testing.assert_allclose(n @ (M @ failure_matrix(6, 4)), -3 * R * np.eye(6)[0], atol=1e-12)
    f = allocation.mode_inverse(M, 4) @ np.array([17.9, 0, 0, 0])
    assert f[0] == pytest.approx(0.0, abs=1e-9) and f[3] == 0.0


def test_pseudo_inverse_is_exact_and_minimum_energy(rng):
    M = build("hex-x")
    Minv = min_energy_inverse(M)
    u = np.array([18.0, 0.1, -0.2, 0.05])
    f = Minv @ u
    np.testing.assert_allclose(M @ f, u, atol=1e-12)
    # any other exact solution differs by a null-space vector and has more energy
    null = np.linalg.svd(M)[2][4:]
    other = f + null.T @ rng.standard_normal(2)
    assert np.linalg.norm(other) > np.linalg.norm(f)


def test_clip_allocation_respects_bounds_and_failed_rotor():
    M = build("hex-x")
    Minv = allocation.mode_inverse(M, 2)
    f = allocation.clip_allocate(Minv, np.array([40.0, 2.0, 0.0, 0.0]), np.zeros(6), np.full(6, 8.0))
    assert f[1] == 0.0 and np.all(f >= 0) and np.all(f <= 8.0)


def _wls_case(rng, mode, saturate):
    M = build("hex-x")
    Bm = allocation.mode_effectiveness(M, mode)
    w_v = np.array([1.0, 1.0, 1.0, 0.01])
    lam = 1e4
    H = allocation.wls_problem(Bm, w_v, lam)
    u = np.array([18.0 if not saturate else 60.0, *(rng.standard_normal(3) * [0.5, 0.5, 0.2])])
    f_min, f_max = np.zeros(6), np.full(6, 12.0)
    if mode:
        opp = opposite_rotor(mode, 6) - 1
        f_min[mode - 1] = f_max[mode - 1] = 0.0
        f_min[opp], f_max[opp] = -3.0, -0.0
    f = np.clip(allocation.mode_inverse(M, mode) @ u, f_min, f_max)
    working = np.zeros(6, dtype=np.int64)
    iters = allocation.wls_allocate(H, Bm, w_v, lam, u, np.zeros(6), f_min, f_max, f, working, 50)
    A = np.vstack([math.sqrt(lam) * np.diag(w_v) @ Bm, np.eye(6)])
    b = np.concatenate([math.sqrt(lam) * w_v * u, np.zeros(6)])
    lo, hi = f_min.copy(), f_max.copy()
    fixed = lo == hi
    lo[fixed] -= 1e-12  # lsq_linear needs lo < hi
    ref = lsq_linear(A, b, bounds=(lo, hi), method="bvls", tol=1e-12).x
    return f, ref, iters, f_min, f_max


@pytest.mark.parametrize("mode", [0, 1, 4, 6])
@pytest.mark.parametrize("saturate", [False, True])
def test_active_set_wls_matches_scipy_bvls(rng, mode, saturate):
    for _ in range(10):
        f, ref, iters, f_min, f_max = _wls_case(rng, mode, saturate)
        assert iters <= 50
        assert np.all(f >= f_min - 1e-12) and np.all(f <= f_max + 1e-12)
        np.testing.assert_allclose(f, ref, atol=1e-6)
