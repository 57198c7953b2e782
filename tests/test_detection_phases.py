"""Rotor-failure detection in every airborne phase: take-off, track and landing, above the
mission's `[failure_handling] detect_above_m` (companion.flight.session, DETECTION_PHASES).

Before, the detector ran in the track phase only: a rotor lost in the final descent of a
mission (or in the climb of a take-off) went unnoticed and the vehicle crashed."""

from __future__ import annotations

import pytest

from companion.fault.detector import DetectorConfig, armed_at
from sitl.inprocess import simulate
from sitl.scenario import Failure, load_scenario


def _fly(scenario: str, rotor: int, at_s: float) -> dict:
    s = load_scenario(scenario).with_overrides(failures=(Failure(rotor, at_s),))
    return simulate(s, seed=1).metrics


def test_a_detector_first_fed_after_take_off_arms_after_learning_the_noise_only():
    arming = DetectorConfig().arming_s
    assert armed_at(0.0, arming) == arming  # from the start of control: the transient, then the noise
    assert armed_at(2.3, arming) == pytest.approx(2.3 + 0.5 * arming)  # fed from 2.3 s: the noise only


@pytest.mark.parametrize("scenario, at_s, phase", [
    ("hover", 21.0, "landing"),  # 1 s into the 4 s descent from 1 m: about 0.9 m up
    ("mission-ch3", 3.5, "take-off"),  # 3.5 s into the 4 s climb from the ground (past 0.3 m at 2.3 s)
])
def test_a_rotor_lost_outside_the_track_phase_is_isolated_and_the_vehicle_lands(scenario, at_s, phase):
    m = _fly(scenario, 3, at_s)
    assert m["false_alarms"] == 0
    assert m["isolated_rotor"] == 3, f"a rotor lost in the {phase} was not isolated"
    assert m["isolation_delay_s"] <= 0.1
    assert not m["crashed"] and m["landed"]
    assert m["touchdown_speed_m_s"] <= 1.0
    assert m["landing_distance_from_failure_m"] <= 1.0
