"""Dynamics model, attitude reference (with the printed-sign check), torque law (spec 3-5)."""

import math

import numpy as np
import pytest

from companion.control.attitude_control import torque_command
from companion.models.dynamics import rotational_known_part, translational_known_part
from companion.control.position_control import (
    acceleration_command,
    attitude_reference,
    attitude_reference_rate,
    limit_tilt,
)
from companion.models.rotation import (
    body_rate_matrix,
    euler_from_quat,
    euler_rate_matrix,
    quat_from_euler,
    quat_multiply,
    rotation_from_euler,
    rotation_from_quat,
    thrust_axis,
)

G = 9.81
J = np.array([0.0228, 0.0241, 0.0446])


def test_rotation_conventions(rng):
    for _ in range(20):
        eta = rng.uniform([-1, -1, -3], [1, 1, 3])
        R = rotation_from_euler(*eta)
        np.testing.assert_allclose(R[:, 2], thrust_axis(*eta), atol=1e-12)
        np.testing.assert_allclose(rotation_from_quat(quat_from_euler(*eta)), R, atol=1e-12)
        np.testing.assert_allclose(euler_from_quat(quat_from_euler(*eta)), eta, atol=1e-12)
        np.testing.assert_allclose(euler_rate_matrix(eta[0], eta[1]) @ body_rate_matrix(eta[0], eta[1]), np.eye(3), atol=1e-12)


def test_rotational_known_part_matches_rigid_body(rng):
    """eta'' from the Euler-form model equals the finite difference of Euler angles of a
    rigid body integrated with quaternions."""
    for _ in range(5):
        eta = rng.uniform([-0.5, -0.5, -1], [0.5, 0.5, 1])
        omega = rng.standard_normal(3)
        tau = 0.1 * rng.standard_normal(3)
        h = 1e-5

        eta_dot = euler_rate_matrix(eta[0], eta[1]) @ omega
        # second derivative by central differences of a trajectory started at (eta, omega)
        steps = [np.array(eta)]
        q = quat_from_euler(*eta)
        w = omega.copy()
        for _ in range(2):
            acc = (tau - np.cross(w, J * w)) / J
            w_mid = w + 0.5 * h * acc
            dq = np.concatenate([[1.0], 0.5 * w_mid * h])
            q = quat_multiply(q, dq / np.linalg.norm(dq))
            w = w + h * (tau - np.cross(w_mid, J * w_mid)) / J
            steps.append(euler_from_quat(q))
        eta_ddot_fd = (steps[2] - 2 * steps[1] + steps[0]) / h ** 2
        model = rotational_known_part(np.array(eta), eta_dot, tau, J)
        np.testing.assert_allclose(model, eta_ddot_fd, rtol=2e-3, atol=2e-3)


def test_attitude_reference_realises_the_acceleration_command(rng):
    m = 1.824
    for _ in range(50):
        f = np.array([*rng.uniform(-4, 4, 2), -G + rng.uniform(-3, 3)])
        psi = rng.uniform(-math.pi, math.pi)
        phi_r, theta_r, u = attitude_reference(f, psi, m)
        np.testing.assert_allclose(-(u / m) * thrust_axis(phi_r, theta_r, psi), f, atol=1e-12)


def test_reference_rates_are_the_derivative_of_the_reference(rng):
    m = 1.824

    def f_of(t):
        return np.array([2 * math.sin(t), 1.5 * math.cos(2 * t), -G + 0.5 * math.sin(3 * t)])

    def fdot_of(t):
        return np.array([2 * math.cos(t), -3 * math.sin(2 * t), 1.5 * math.cos(3 * t)])

    psi_of = lambda t: 0.3 * t  # noqa: E731
    h = 1e-6
    for t in rng.uniform(0, 5, 10):
        rates = attitude_reference_rate(f_of(t), fdot_of(t), psi_of(t), 0.3)
        fd = (attitude_reference(f_of(t + h), psi_of(t + h), m) - attitude_reference(f_of(t - h), psi_of(t - h), m)) / (2 * h)
        np.testing.assert_allclose(rates[:2], fd[:2], rtol=1e-5, atol=1e-7)


def _lateral_step(sign):
    """Translational loop with perfect attitude tracking (eta = eta_r): y step of 0.5 m."""
    m = 1.824
    p, v = np.zeros(3), np.zeros(3)
    target = np.array([0.0, 0.5, 0.0])
    dt = 0.01
    for _ in range(1000):
        f = acceleration_command(p - target, v, np.zeros(3), np.zeros(3), 2.0, 1.5, G)
        phi, theta, u = attitude_reference(f, 0.0, m)
        phi *= sign  # sign = -1: the dissertation's printed phi_r = atan(-f_y / ...)
        acc = translational_known_part(u, m, np.array([phi, theta, 0.0]), G)
        v += dt * acc
        p += dt * v
    return abs(p[1] - target[1])


def test_printed_phi_sign_is_unstable_in_ned_and_the_derived_one_converges():
    assert _lateral_step(+1) < 1e-3
    assert _lateral_step(-1) > 5.0


def test_tilt_limit_keeps_vertical_and_bounds_tilt():
    f = limit_tilt(np.array([30.0, 0.0, -G]), math.radians(30), G)
    assert f[2] == -G and math.degrees(math.atan2(f[0], -f[2])) == pytest.approx(30)
    assert limit_tilt(np.array([0.0, 0.0, 5.0]), 0.5, G)[2] == pytest.approx(-0.2 * G)


def test_torque_law_linearises_the_error_dynamics(rng):
    """With exact states and disturbance, xi'' = -beta1 xi1 - beta2 xi2 (constant reference)."""
    b1, b2 = 40.0, 20.0
    for _ in range(20):
        eta = rng.uniform([-0.5, -0.5, -2], [0.5, 0.5, 2])
        eta_r = eta + rng.uniform(-0.1, 0.1, 3)
        eta_dot = rng.uniform(-1, 1, 3)
        sigma = rng.uniform(-10, 10, 3)
        xi1, xi2 = eta - eta_r, eta_dot
        tau = torque_command(xi1, xi2, sigma, eta, np.zeros(3), J, np.full(3, b1), np.full(3, b2))
        eta_ddot = rotational_known_part(eta, eta_dot, tau, J) + sigma
        np.testing.assert_allclose(eta_ddot, -b1 * xi1 - b2 * xi2, atol=1e-9)
