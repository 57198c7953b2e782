"""Dynamics model, attitude reference (with the printed-sign check), torque law (docs/equations.md §3-5)."""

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


# --- the laws the control tick composes, each in its own module --------------------------

from companion.config.vehicle import GRAVITY, load_vehicle  # noqa: E402
from companion.control.controller import ControllerOptions, FlightController  # noqa: E402
from companion.control.heading_control import heading_torque  # noqa: E402
from companion.control.spin_regulation import CONE_LIMIT_RAD, spin_torque  # noqa: E402
from companion.control.thrust_trim import delivered_thrust, trim_params, updated_trim  # noqa: E402
from companion.control.tilt_error import tilt_error  # noqa: E402
from companion.control.yaw_excess import YAW_EXCESS_TAU_S, filtered_yaw_excess, yaw_excess_params  # noqa: E402
from companion.control.yaw_tracker import track_yaw  # noqa: E402
from companion.estimation.noise_level import NOISE_WINDOW_S, innovation_mean_square  # noqa: E402
from companion.models.esc_map import pwm_from_speed, speed_from_pwm, whole_pulses  # noqa: E402

HEX = load_vehicle("hex550")


def test_thrust_trim_integrates_the_shortfall_and_saturates_at_its_limit():
    quad = load_vehicle("quad-x")  # (hex550 flies without the trim, as the seed does)
    p = trim_params(quad, 0.01)
    assert quad.control.thrust_trim_s > 0.0 and p["trim_gain"] == pytest.approx(0.01 / quad.control.thrust_trim_s)
    assert p["trim_limit"] == pytest.approx(0.1 * quad.mass_kg * GRAVITY)
    gain, limit = 0.01, 2.0
    assert updated_trim(0.0, 18.0, 17.0, gain, limit) == pytest.approx(0.01)  # 1 N short: asked back slowly
    assert updated_trim(0.5, 17.0, 18.0, gain, limit) == pytest.approx(0.49)  # too much: given back
    trim = 0.0
    for _ in range(100000):  # a shortfall the trim can never make up
        trim = updated_trim(trim, 30.0, 17.0, gain, limit)
    assert trim == limit
    for _ in range(100000):
        trim = updated_trim(trim, 0.0, 17.0, gain, limit)
    assert trim == -limit
    B = np.array([[1.0, 1.0, 1.0], [0.2, 0.0, -0.2], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert delivered_thrust(B, np.array([1.0, 2.0, 3.0])) == pytest.approx(6.0)  # the thrust row only


def test_trim_off_when_no_time_constant():
    assert HEX.control.thrust_trim_s == 0.0 and trim_params(HEX, 0.01)["trim_gain"] == 0.0


def test_yaw_excess_filter_has_its_time_constant():
    T = 0.01
    rate = yaw_excess_params(HEX, "euler", np.zeros((4, 6)), 1e4, T)["yaw_excess_rate"]
    level, ticks = 0.0, round(YAW_EXCESS_TAU_S / T)
    for _ in range(ticks):
        level = filtered_yaw_excess(level, -2.0, rate)  # the size of the disturbance counts, not its sign
    assert level == pytest.approx(2.0 * (1.0 - (1.0 - T / YAW_EXCESS_TAU_S) ** ticks))  # first order, T / tau a tick
    assert level == pytest.approx(2.0 * (1.0 - math.exp(-1.0)), rel=0.05)  # about 63 % after one time constant
    for _ in range(20 * ticks):
        level = filtered_yaw_excess(level, 2.0, rate)
    assert level == pytest.approx(2.0, rel=1e-6)


def test_yaw_excess_limit_is_a_fraction_of_what_the_rotors_answer_and_off_for_the_reduced_law():
    from companion.fault.reconfiguration import yaw_range

    p = yaw_excess_params(HEX, "euler", np.zeros((4, 6)), 1e4, 0.01)
    r = yaw_range(HEX.mixer, np.full(6, HEX.min_force_n), np.full(6, HEX.max_force_n), HEX.mass_kg * GRAVITY)
    assert p["yaw_excess_limit"] == pytest.approx(0.8 * min(-r.tau_min, r.tau_max) / HEX.inertia[2])
    assert p["yaw_excess_limit"] > 0.0
    assert yaw_excess_params(HEX, "reduced", np.zeros((4, 6)), 1e4, 0.01)["yaw_excess_limit"] == 0.0
    assert p["wls_weights_prio"][3] < p["wls_weights_prio"][1]  # yaw last


def test_heading_loop_turns_the_short_way_and_cancels_the_gyroscopic_torque():
    Jz = J[2]
    assert heading_torque(0.3, 0.0, 0.0, np.zeros(3), 0.0, J, 4.0, 3.0) == pytest.approx(Jz * 4.0 * 0.3)
    # across +-pi: the error is -0.2 rad, not 2 pi - 0.2
    tau = heading_torque(math.pi - 0.1, 0.0, -math.pi + 0.1, np.zeros(3), 0.0, J, 4.0, 3.0)
    assert tau == pytest.approx(Jz * 4.0 * -0.2)
    # rate error, disturbance estimate and the gyroscopic term (J_y - J_x) p q
    omega = np.array([2.0, -1.5, 0.5])
    tau = heading_torque(0.0, 1.0, 0.0, omega, 0.7, J, 4.0, 3.0)
    assert tau == pytest.approx(Jz * (3.0 * 0.5 - 0.7) + (J[1] - J[0]) * 2.0 * -1.5)


def test_yaw_tracker_follows_the_yaw_without_overshoot_and_across_the_wrap():
    track = np.array([0.0, 0.0])
    peak = 0.0
    for _ in range(400):
        track_yaw(track, 1.0, 4.0, 0.01)
        peak = max(peak, track[0])
    assert track[0] == pytest.approx(1.0, abs=1e-3)
    assert peak <= 1.0 + 1e-9  # critically damped
    track = np.array([math.pi - 0.05, 0.0])
    for _ in range(400):
        track_yaw(track, -math.pi + 0.05, 4.0, 0.01)  # 0.1 rad further on, past the wrap
    assert abs(track[0]) > 3.0 and math.cos(track[0] - (-math.pi + 0.05)) == pytest.approx(1.0, abs=1e-6)


def test_tilt_error_is_the_angle_between_the_thrust_axis_and_the_command():
    f_t = np.array([0.0, 0.0, -GRAVITY])
    assert tilt_error(f_t, thrust_axis(0.0, 0.0, 0.0)) == pytest.approx(0.0, abs=1e-7)
    assert tilt_error(f_t, thrust_axis(0.2, 0.0, 1.0)) == pytest.approx(0.2)
    assert tilt_error(3.0 * f_t, thrust_axis(0.0, -0.35, 0.0)) == pytest.approx(0.35)  # size does not count
    assert tilt_error(f_t, -thrust_axis(0.0, 0.0, 0.0)) == pytest.approx(math.pi)  # upside down


def test_innovation_mean_square_averages_over_its_window():
    T = 0.01
    rate = T / NOISE_WINDOW_S
    ms = 0.0
    measured, predicted = np.array([1e-3, -1e-3, 2e-3]), np.zeros(3)
    for _ in range(round(NOISE_WINDOW_S / T)):
        ms = innovation_mean_square(ms, measured, predicted, rate)
    per_axis = (1e-6 + 1e-6 + 4e-6) / 3.0
    assert ms == pytest.approx(per_axis * (1.0 - math.exp(-1.0)), rel=0.02)
    for _ in range(20 * round(NOISE_WINDOW_S / T)):
        ms = innovation_mean_square(ms, measured, predicted, rate)
    assert ms == pytest.approx(per_axis, rel=1e-6)


def test_pulses_are_whole_microseconds_and_clipped():
    esc = HEX.esc
    w = np.array([-2000.0, -300.0, 0.0, 123.4567, 400.0, 5000.0])
    pwm = whole_pulses(w, esc.map_fwd, esc.map_rev, esc.reversible, esc.pwm_min_us, esc.pwm_max_us)
    raw = pwm_from_speed(w, esc.map_fwd, esc.map_rev, esc.reversible, esc.pwm_min_us, esc.pwm_max_us)
    np.testing.assert_array_equal(pwm, np.round(pwm))
    assert np.all(np.abs(pwm - raw) <= 0.5)
    assert np.any(pwm != raw)  # some did need rounding
    assert pwm[0] == esc.pwm_min_us and pwm[-1] == esc.pwm_max_us


@pytest.mark.parametrize("attitude", ["euler", "geometric"])
def test_both_ticks_send_whole_pulses_and_model_the_speed_they_settle_at(attitude):
    from companion.control.geometric_controller import GeometricFlightController

    cls = GeometricFlightController if attitude == "geometric" else FlightController
    c = cls(HEX, ControllerOptions(attitude=attitude))
    c.reset(np.zeros(3), np.zeros(3), np.full(6, HEX.hover_speed_rad_s))
    ref = np.zeros((5, 3))
    ref[0, 0] = 0.3  # a step: the pulses are not all the hover's
    out = c.step(np.zeros(3), np.zeros(3), ref, 0.0, 0.0, np.array([1.0, 0.0, 0.0, 0.0]))
    p = c.params
    np.testing.assert_array_equal(out.pwm, np.round(out.pwm))
    assert len(set(out.pwm.tolist())) > 1
    np.testing.assert_array_equal(out.w_applied, speed_from_pwm(out.pwm, p.map_fwd, p.map_rev, p.reversible,
                                                                p.pwm_min, p.pwm_max))
    assert not np.array_equal(out.w_applied, out.w_cmd)  # the settled speeds are the rounded pulses'


def test_spin_torque_asks_nothing_inside_the_band_and_stays_in_the_cone():
    tied = np.array([0.0, 0.5, -0.3])
    f_t = np.array([0.0, 0.0, -GRAVITY])
    assert np.all(spin_torque(tied, 20.0, 4.0, 1.8, J, np.array([0.0, 0.0, 22.0]), f_t) == 0.0)
    for r in (10.0, 30.0):  # below, above the band: torque that brings the spin back, within the cone
        tau = spin_torque(tied, 20.0, 4.0, 1.8, J, np.array([0.0, 0.0, r]), f_t)
        assert np.sign(tied[1:] @ tau[:2]) == np.sign(20.0 - r)
        limit = math.tan(CONE_LIMIT_RAD) * abs(J[2] - 0.5 * (J[0] + J[1])) * r * r
        assert np.hypot(tau[0], tau[1]) <= limit + 1e-12
    assert np.all(spin_torque(np.array([0.1, 0.0, 0.0]), 20.0, 4.0, 1.8, J, np.zeros(3), f_t) == 0.0)  # no lever
