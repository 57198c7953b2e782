"""Signed rotor force (docs/equations.md §2.2), ESC first-order model (§2.3), PWM maps (§2.4)."""

import numpy as np
import pytest

from companion.config.vehicle import load_vehicle
from companion.models import esc_model
from companion.models.rotor import force_from_speed, speed_from_force
from firmware_bridge.protocol import pwm_from_setpoint, setpoint_from_pwm

HEX = load_vehicle("hex550")
QUAD = load_vehicle("quad-x")


def test_signed_force_round_trip():
    w = np.array([-900.0, -400.0, -1.0, 0.0, 1.0, 405.0, 900.0])
    f = force_from_speed(w, HEX.thrust_coeff_fwd, HEX.thrust_coeff_rev)
    assert f[5] == pytest.approx(2.98, abs=0.01)
    assert f[1] == pytest.approx(-3.6364e-6 * 400 ** 2)
    assert np.all(np.sign(f) == np.sign(w))
    np.testing.assert_allclose(speed_from_force(f, HEX.thrust_coeff_fwd, HEX.thrust_coeff_rev), w, atol=1e-9)


def test_pwm_map_both_directions_round_trip():
    esc = HEX.esc
    w = np.concatenate([np.linspace(-948, -5, 50), np.linspace(5, 909, 50)])
    pwm = esc.pwm(w)
    assert np.all(np.diff(pwm) > 0)
    np.testing.assert_allclose(esc.speed(pwm), w, atol=1e-6)
    # seed calibration endpoints (docs/equations.md §2.4)
    assert esc.pwm(np.array([910.0]))[0] == pytest.approx(2000, abs=1)
    assert esc.pwm(np.array([-948.0]))[0] == pytest.approx(1000, abs=1)


def test_dead_band_and_clamping():
    esc = HEX.esc
    np.testing.assert_array_equal(esc.speed(np.array([1474.0, 1490.0, 1500.0, 1528.0])), 0.0)
    assert esc.pwm(np.array([0.0]))[0] == pytest.approx(1501.0)  # stopped: middle of the dead band
    assert esc.pwm(np.array([5000.0]))[0] == 2000.0 and esc.pwm(np.array([-5000.0]))[0] == 1000.0
    assert esc.speed(np.array([2600.0]))[0] == pytest.approx(esc.max_speed)
    assert esc.speed(np.array([100.0]))[0] == pytest.approx(esc.max_reverse_speed)


def test_unidirectional_map_never_reverses():
    esc = QUAD.esc
    np.testing.assert_array_equal(esc.speed(np.array([1000.0, 1050.0, 1075.0])), 0.0)
    assert esc.pwm(np.array([-300.0]))[0] == 1000.0
    w = np.linspace(10, 940, 30)
    np.testing.assert_allclose(esc.speed(esc.pwm(w)), w, atol=1e-6)


def test_normalized_setpoints_follow_px4_convention():
    pwm = np.array([1000.0, 1500.0, 2000.0])
    np.testing.assert_allclose(setpoint_from_pwm(pwm, 1000.0, 2000.0, True), [-1, 0, 1])
    np.testing.assert_allclose(setpoint_from_pwm(pwm, 1000.0, 2000.0, False), [0, 0.5, 1])
    np.testing.assert_allclose(pwm_from_setpoint(np.array([-1.0, 0.0, 1.0]), 1000.0, 2000.0, True), pwm)
    np.testing.assert_allclose(pwm_from_setpoint(np.array([0.0, 0.25, 1.0]), 1100.0, 1900.0, False), [1100, 1300, 1900])


def test_exact_esc_discretisation_and_mean_force():
    tau, T = 0.059, 0.01
    d = esc_model.EscDiscretisation(T, tau)
    w0, wd = np.array([300.0, 500.0]), np.array([450.0, 100.0])
    # references: the analytic response, and its force averaged by a fine midpoint rule
    t = (np.arange(100000) + 0.5) * (T / 100000)
    w_t = wd + (w0 - wd) * np.exp(-t[:, None] / tau)
    f_mean = force_from_speed(w_t.ravel(), 1.8e-5, 3.6e-6).reshape(w_t.shape).mean(axis=0)
    np.testing.assert_allclose(esc_model.advance(w0, wd, d.decay), wd + (w0 - wd) * np.exp(-T / tau), rtol=1e-12)
    np.testing.assert_allclose(esc_model.mean_force(w0, wd, d.k1, d.k2, 1.8e-5, 3.6e-6), f_mean, rtol=1e-8)
