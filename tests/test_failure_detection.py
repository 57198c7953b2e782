"""Rotor-failure detection, isolation and recovery (issue 4), on representative cases of
the acceptance matrix (the full matrix is `companion campaign failure-matrix`)."""

import numpy as np
import pytest

from companion.fault.detector import DetectorConfig, FailureDetector
from sitl.scenario import Failure, load_scenario
from sitl.inprocess import simulate


def fly(scenario="seed-ch2", rotor=4, at=14.0, noise=None, seed=1, duration=None, **handling):
    s = load_scenario(scenario)
    changes = {"failures": (Failure(rotor, at),) if rotor else ()}
    mission_changes = {}
    if noise is not None:
        changes["position_noise_m"] = noise
    if duration is not None:
        mission_changes["duration_s"] = duration
    if handling:
        import dataclasses

        reversal = handling.pop("reversal", None)
        if reversal:
            changes["ideal_reversal"] = reversal == "ideal"
        mission_changes["failure"] = dataclasses.replace(s.mission.failure, **handling)
    s = s.with_overrides(mission=s.mission.with_overrides(**mission_changes), **changes)
    return simulate(s, seed=seed).metrics


@pytest.mark.parametrize("rotor, at", [(4, 14.0), (1, 8.0), (5, 20.0)])
def test_failure_detected_isolated_and_recovered_on_real_escs(rotor, at):
    m = fly(rotor=rotor, at=at)
    assert m["false_alarms"] == 0
    assert m["detection_delay_s"] <= 0.06
    assert m["isolated_rotor"] == rotor and m["isolation_delay_s"] <= 0.1
    assert m["recovered"] and not m["crashed"]
    assert m["max_deviation_after_failure_m"] < 0.8


def test_detection_at_1mm_noise_is_as_fast():
    m = fly(rotor=2, at=14.0, noise=1e-3)
    assert m["detection_delay_s"] <= 0.15 and m["isolated_rotor"] == 2 and m["recovered"]


def test_no_false_alarm_under_chapter3_disturbances_at_both_noise_levels():
    for noise in (1e-4, 1e-3):
        m = fly("seed-ch3", rotor=0, noise=noise, duration=60.0)
        assert m["false_alarms"] == 0 and m["failure_detected_at_s"] is None and not m["crashed"]


def test_seed_fixed_threshold_false_alarms_at_1mm_noise():
    """The seed's a0 = 2 on the Lyapunov statistic fires right after the arming window at
    1 mm mocap noise (docs/equations.md §7): why the residual statistic and adaptive thresholds exist."""
    m = fly("seed-ch3", rotor=0, noise=1e-3, duration=10.0, statistic="lyapunov", adaptive_threshold=False, recovery="none")
    assert m["false_alarms"] == 1 and m["failure_detected_at_s"] < 3.0


def test_signature_isolation_is_right_where_the_seed_argmin_is_biased():
    """Under chapter 3's large disturbances the argmin of (3.16) at the detection instant
    names a wrong rotor; the signature rule names the right one (the vehicle is not
    expected to survive this case with real ESCs)."""
    m = fly("seed-ch3", rotor=4, at=14.0, recovery="none")
    assert m["isolated_rotor"] == 4
    assert m["seed_isolated_rotor"] != 4


def test_idealised_bidirectional_reconfiguration_recovers_chapter3():
    m = fly("seed-ch3", rotor=4, at=14.0, recovery="bidirectional", reversal="ideal")
    assert m["recovered"] and not m["crashed"]


def test_ekf_baseline_declares_a_healthy_rotor_under_chapter3_disturbances():
    m = fly("seed-ch3", rotor=0, duration=15.0, baseline=True, recovery="none")
    assert m["baseline_false_alarms"] == 1 and m["baseline_detected_at_s"] < 10.0
    assert m["false_alarms"] == 0
    quiet = fly("seed-ch2", rotor=4, at=14.0, baseline=True)
    assert quiet["baseline_detected_rotor"] == 4 and quiet["baseline_false_alarms"] == 0


def test_detector_learns_the_noise_and_names_the_rotor_by_signature():
    rng = np.random.default_rng(0)
    det = FailureDetector(DetectorConfig(), period_s=0.01)
    signatures = np.array([[np.cos(a), np.sin(a), (-1) ** j * 0.3] for j, a in enumerate(np.radians([120, 180, 240, 300, 0, 60]))]) * 40
    sigma = np.zeros(3)
    decision = None
    for k in range(600):
        tau = k * 0.01
        if tau >= 5.0:  # rotor 3 lost: the estimate steps by its signature within ~50 ms
            sigma = np.minimum(1.0, (tau - 5.0) / 0.05) * signatures[2]
        noisy = sigma + 0.4 * rng.standard_normal(3)
        decision = det.update(tau, 0.1, noisy, signatures, np.ones(7))
        if tau < 5.0:
            assert not decision.detected
    assert decision.detected and decision.isolated_rotor == 3
    assert 5.0 < det.detected_at < 5.06 and det.isolated_at - det.detected_at < 0.05
    assert 3.0 <= decision.residual_threshold < 10.0
