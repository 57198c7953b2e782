"""Lift-off proof, flight volume and divergence (companion/flight/liftoff.py,
flight_volume.py, divergence.py): the checks a first real flight needs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.flight.divergence import DivergenceCheck
from companion.flight.flight_volume import FlightVolume
from companion.flight.liftoff import NO_LIFTOFF, TIPPING, LiftoffCheck, LiftoffLimits

HOVER_N = 15.0
T = 0.01


def _fly(check: LiftoffCheck, height, tilt=lambda t: 0.0, thrust=lambda t: min(HOVER_N * t / 1.0, 1.2 * HOVER_N),
         duration=6.0):
    """Feed a take-off; the first verdict and when it came."""
    for k in range(int(duration / T)):
        t = k * T
        reason = check.update(t, height(t), tilt(t), thrust(t), HOVER_N)
        if reason is not None:
            return reason, t
    return None, None


def test_a_vehicle_that_climbs_passes():
    check = LiftoffCheck(LiftoffLimits())
    reason, _ = _fly(check, height=lambda t: max(0.0, 0.5 * (t - 1.2)))  # leaves the ground 0.2 s after hover thrust
    assert reason is None and check.lifted and check.lifted_at == pytest.approx(1.4, abs=T)


def test_a_vehicle_that_does_not_rise_is_stopped_timeout_after_thrust_reached_hover():
    check = LiftoffCheck(LiftoffLimits(timeout_s=2.0))
    reason, t = _fly(check, height=lambda t: 0.0)  # ESCs unpowered: thrust commanded, nothing moves
    assert reason.startswith(NO_LIFTOFF) and t == pytest.approx(1.0 + 2.0, abs=2 * T)
    assert check.update(t + T, 0.0, 0.0, HOVER_N, HOVER_N) is None  # said once; final
    assert not check.lifted and check.verdict == reason


def test_a_vehicle_that_rises_a_little_on_its_springs_does_not_pass():
    reason, _ = _fly(LiftoffCheck(LiftoffLimits()), height=lambda t: 0.03)
    assert reason.startswith(NO_LIFTOFF) and "3 cm" in reason


def test_a_vehicle_tipping_over_a_caught_foot_is_stopped_before_it_goes_over():
    reason, t = _fly(LiftoffCheck(LiftoffLimits()), height=lambda t: 0.02 * max(0.0, t - 1.0),
                     tilt=lambda t: math.radians(10.0) * max(0.0, t - 1.0))
    assert reason.startswith(TIPPING) and t == pytest.approx(2.5, abs=2 * T)  # 15 deg at 1.5 s of tipping


def test_tilt_after_lift_off_is_not_the_ground_check():
    reason, _ = _fly(LiftoffCheck(LiftoffLimits()), height=lambda t: max(0.0, 0.5 * (t - 1.0)),
                     tilt=lambda t: math.radians(40.0) if t > 1.5 else 0.0)
    assert reason is None


def test_airborne_decides_a_landing_s_end():
    check = LiftoffCheck(LiftoffLimits(liftoff_m=0.1))
    assert check.airborne(0.5) and not check.airborne(0.02)


@pytest.mark.parametrize("bad", [dict(liftoff_m=0.0), dict(timeout_s=-1.0), dict(ground_tilt_rad=2.0)])
def test_limits_are_validated(bad):
    with pytest.raises(ValueError):
        LiftoffLimits(**bad)


def test_the_volume_contains_its_inside_and_names_the_face_crossed():
    v = FlightVolume(np.array([-2.0, -2.0, -3.0]), np.array([2.0, 2.0, 0.1]))
    assert v.contains(np.array([0.0, 0.0, -1.0])) and v.contains(np.array([2.0, -2.0, 0.1]))
    assert not v.contains(np.array([0.0, 2.5, -1.0])) and not v.contains(np.array([np.nan, 0.0, -1.0]))
    assert v.describe_exit(np.array([0.0, 2.5, -3.5])) == "east 2.50 > 2, down -3.50 < -3"


def test_a_trajectory_that_leaves_the_volume_is_found_at_its_first_sample_outside():
    v = FlightVolume(np.array([-2.0, -2.0, -3.0]), np.array([2.0, 2.0, 0.1]))
    t = np.linspace(0.0, 10.0, 1001)
    path = np.stack([2.5 * np.sin(t), np.zeros_like(t), -np.ones_like(t)], axis=1)
    t_out, p = v.first_exit(t, path)
    assert t_out == pytest.approx(math.asin(2.0 / 2.5), abs=0.011) and p[0] > 2.0
    assert v.first_exit(t, 0.5 * path) is None


def test_a_volume_must_be_a_box():
    with pytest.raises(ValueError, match="below volume_max"):
        FlightVolume(np.array([0.0, 0.0, 0.0]), np.array([1.0, -1.0, 1.0]))


def test_divergence_trips_only_when_the_error_is_held():
    d = DivergenceCheck(max_error_m=1.0, hold_s=0.5)
    # a 0.3 s excursion is allowed
    assert all(d.update(k * T, 1.5 if 100 <= k < 130 else 0.1) is None for k in range(300))
    trips = [(k * T, r) for k in range(300, 500) if (r := d.update(k * T, 2.0)) is not None]
    assert len(trips) == 1 and trips[0][0] == pytest.approx(3.5, abs=T) and "2.00 m" in trips[0][1]


def test_a_non_finite_error_counts_as_too_large():
    d = DivergenceCheck(max_error_m=1.0, hold_s=0.0)
    assert d.update(0.0, math.nan) is not None
