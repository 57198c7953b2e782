"""Landing on a moving deck at 1 mm mocap noise (issue 14; docs/deck-landing.md 4): the
noise estimated from the innovations, the band-limited feed-forward of the deck's
acceleration and jerk, and a 1 mm landing flown in-process, which fails without the
band-limited feed-forwards."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from companion.config.validated_toml import ConfigError
from companion.config.vehicle import VEHICLE_DIR, load_vehicle, parse_vehicle
from companion.estimation import noise_level
from companion.estimation.target import TargetEstimator

T = 0.01
ALPHA = (4.0, 6.0, 4.0, 1.0)
BOUNDS = (5.0, 5.0, 20.0)


def _track(std_m: float, feedforward_s: float, seconds: float = 8.0, seed: int = 2):
    """A deck speeding up at a constant jerk (0.3 m/s^3 north) measured with `std_m`
    noise: the reference's acceleration and jerk errors after the first 3 s."""
    est = TargetEstimator(T, 0.1, ALPHA, BOUNDS, feedforward_s=feedforward_s, feedforward_noise_m=(2e-4, 6e-4))
    rng = np.random.default_rng(seed)
    j = 0.3
    acc_err, jerk_err = [], []
    for k in range(int(seconds / T)):
        t = k * T
        est.update(np.array([j * t ** 3 / 6, 0.0, -0.5]) + std_m * rng.standard_normal(3))
        ref = est.reference(np.zeros(3))
        if t > 3.0:
            acc_err.append(ref[2] - [j * t, 0.0, 0.0])
            jerk_err.append(ref[3] - [j, 0.0, 0.0])
        est.propagate()
    return est, np.array(acc_err), np.array(jerk_err)


def test_the_innovations_give_the_mocap_noise_and_the_feed_forward_weight():
    for std in (1e-4, 1e-3):
        est, _, _ = _track(std, 0.3)
        sigma = np.sqrt(est.innovation_ms) / est.innovation_gain
        assert sigma == pytest.approx(std, rel=0.15)
    assert noise_level.filter_weight(1e-8 * 1.15 ** 2, 1.15, 2e-4, 6e-4) == 0.0  # 0.1 mm: the chain's own
    assert noise_level.filter_weight(1e-6 * 1.15 ** 2, 1.15, 2e-4, 6e-4) == 1.0  # 1 mm: the band-limited one
    assert noise_level.filter_weight(4e-8, 1.0, 0.0, 0.0) == 1.0  # no band: always on


def test_the_band_limited_feed_forward_cuts_the_deck_s_jerk_noise_without_lagging_a_ramp():
    _, acc0, jerk0 = _track(1e-3, 0.0)
    _, acc1, jerk1 = _track(1e-3, 0.3)
    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))  # noqa: E731
    assert rms(jerk1) < rms(jerk0) / 5 and rms(acc1) < rms(acc0) / 2, (rms(jerk0), rms(jerk1), rms(acc0), rms(acc1))
    # exact on an acceleration ramp (a deck speeding up steadily is not lagged)
    assert abs(float(np.mean(acc1[:, 0]))) < 0.01 and abs(float(np.mean(jerk1[:, 0]))) < 0.02
    # at 0.1 mm the chain's own estimates are used (weight 0): the same as without the filter
    _, acc2, _ = _track(1e-4, 0.0)
    _, acc3, _ = _track(1e-4, 0.3)
    assert np.allclose(acc2, acc3)


def test_the_feed_forward_noise_band_is_refused_backwards_with_the_field_named():
    with open(VEHICLE_DIR / "hex550.toml", "rb") as fh:
        data = tomllib.load(fh)
    data["control"]["disturbance_filter_noise_m"] = [6e-4, 2e-4]
    with pytest.raises(ConfigError, match=r"control\.disturbance_filter_noise_m: \[from, to\]"):
        parse_vehicle(data, source="broken.toml")
    data["control"]["disturbance_filter_noise_m"] = [2e-4, 6e-4]
    data["control"]["rotation_disturbance_filter_s"] = -0.1
    with pytest.raises(ConfigError, match=r"control\.rotation_disturbance_filter_s: must be >= 0"):
        parse_vehicle(data, source="broken.toml")


def test_at_1_mm_mocap_noise_it_lands_within_the_limits_and_not_without_the_band_limited_feed_forwards():
    """Two of the campaign's flights (benchmarks/deck_landing.py: from the seed's start in
    calm air, 1 mm on both bodies, 20 ms on the deck's stream): the line at 2 m/s and
    driven path 3."""
    from sitl.inprocess import simulate
    from sitl.scenario import Disturbance, load_scenario
    base = load_scenario("land-moving-deck")
    calm = Disturbance(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))
    mocap = dataclasses.replace(base.deck.mocap, position_std_m=1e-3, latency_s=0.02)

    def flight(path_type, path, seed=1):
        return base.with_overrides(rotation_disturbance=calm, translation_disturbance=calm, position_noise_m=1e-3,
                                   seed=seed, deck=dataclasses.replace(base.deck, path_type=path_type, path=path,
                                                                       mocap=mocap))
    flights = {
        "line 2 m/s": flight("line", {"waypoints": np.array([[0.0, 2.0], [1.0, 2.0]]), "speed_m_s": 2.0}),
        "driven seed 3": flight("driven", {"start": np.array([0.0, 2.0]), "heading_deg": 0.0, "max_speed_m_s": 3.0,
                                           "speed_m_s": 1.5, "max_accel_m_s2": 1.5, "max_jerk_m_s3": 2.0,
                                           "retarget_s": 2.0, "seed": 3}, seed=3),
    }
    vehicle = load_vehicle("hex550-landing")
    raw = dataclasses.replace(
        vehicle, control=dataclasses.replace(vehicle.control, disturbance_filter_s=0.0, rotation_disturbance_filter_s=0.0),
        landing=dataclasses.replace(vehicle.landing, target_feedforward_s=0.0))
    for name, sc in flights.items():
        m = simulate(sc, vehicle=vehicle).metrics
        assert m["landed_on_deck"] and not m["touched_ground"], name
        assert m["touchdown_offset_m"] <= 0.05 and 0.0 < m["touchdown_speed_m_s"] <= 0.3, (name, m)
        assert m["touchdown_tilt_deg"] <= 3.0, (name, m["touchdown_tilt_deg"])
    m = simulate(flights["line 2 m/s"], vehicle=raw).metrics
    assert m["touchdown_tilt_deg"] > 5.0, m["touchdown_tilt_deg"]  # the raw estimates' noise tilts it


def test_a_tilted_vehicle_waits_at_the_flare_with_its_lowest_foot_clear():
    """Held at the flare by a 10 deg command (no level moment), the reference keeps the
    flare's clearance under the lowest foot: `gear_radius_m sin(10 deg)` higher."""
    from companion.config.landing import LandingMission, LandingParams
    from companion.flight.deck_landing import DeckLanding, LandingPhase
    p = LandingParams(gear_radius_m=0.17, flare_height_m=0.03, flare_wait_s=30.0)
    landing = DeckLanding(p, LandingMission(), ALPHA, T)
    landing.start(0.0, 60.0)
    own = np.zeros((3, 2))
    own[:, 0] = [-3.0, 0.0, -3.0]
    tilt = np.radians(10.0)
    f_t = np.array([9.81 * np.tan(tilt), 0.0, -9.81])
    refs = []
    for k in range(3000):
        ref = landing.step(k * T, np.array([0.0, 0.0, -0.5]), 0.0, own, f_t, np.zeros(3))
        own[:, 0], own[:, 1] = ref[0], ref[1]
        if landing.phase == LandingPhase.DESCEND:
            refs.append(ref[0, 2])
    assert landing.phase == LandingPhase.DESCEND and landing._drop_at is None  # still waiting for a level moment
    expected = -0.5 - p.gear_height_m - p.flare_height_m - 0.17 * np.sin(tilt)
    assert refs[-1] == pytest.approx(expected, abs=1e-6)
