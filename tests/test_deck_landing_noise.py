"""Landing on a moving deck at 1 mm mocap noise (issue 14; docs/deck-landing.md 4): the
noise estimated from the innovations, the band-limited feed-forward of the deck's
acceleration and jerk, the final descent's tilt bound, and 1 mm landings flown in-process,
which miss without each of their parts."""

from __future__ import annotations

import dataclasses
import importlib.util
import tomllib
from pathlib import Path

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


def _campaign(*names: str) -> list:
    """Flights of the campaign (benchmarks/deck_landing.py: from the seed's start in calm
    air, 1 mm on both bodies, 20 ms on the deck's stream), by name."""
    path = Path(__file__).resolve().parent.parent / "benchmarks" / "deck_landing.py"
    spec = importlib.util.spec_from_file_location("deck_landing_campaign", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    flights = dict(bench.cases(seeds=1))
    return [flights[name] for name in names]


def _within_limits(m: dict) -> bool:
    return (m["landed_on_deck"] and not m["touched_ground"] and m["touchdown_offset_m"] <= 0.05
            and 0.0 < m["touchdown_speed_m_s"] <= 0.3 and m["touchdown_tilt_deg"] <= 5.0)


def test_at_1_mm_mocap_noise_it_lands_within_the_limits_and_not_without_each_of_its_parts(tmp_path):
    """The line at 2 m/s and driven path 1 land within the limits, the reference no more
    than `final_descent_tilt_deg` from the level moment to the contact. Driven path 1 misses
    with any one part taken away: the band-limited disturbance estimates (off the centre),
    the actuator lead or the final descent's tilt bound (tilted)."""
    from companion.review.metrics import events
    from companion.review.reader import read_flight
    from sitl.inprocess import simulate
    vehicle = load_vehicle("hex550-landing")
    assert vehicle.landing.final_descent_tilt_deg == 3.0
    line, driven = _campaign("line 2 m/s", "driven seed 1")
    m = simulate(line, vehicle=vehicle).metrics
    assert _within_limits(m), m
    log = tmp_path / "driven1.mcap"
    m = simulate(driven, vehicle=vehicle, log_path=log).metrics
    assert _within_limits(m), m
    flight = read_flight(log)
    times = {kind: t for t, kind, _ in reversed(events(flight))}  # (the first of each kind)
    ref = flight.get("/reference")
    euler = ref.num("euler")
    tilt = np.degrees(np.arccos(np.cos(euler[:, 0]) * np.cos(euler[:, 1])))
    final = (ref.t > times["landing_final_descent"]) & (ref.t <= times["deck_touchdown"])
    assert final.sum() > 20 and tilt[final].max() <= 3.0 + 1e-5, tilt[final].max()

    c, p = vehicle.control, vehicle.landing
    raw = simulate(driven, vehicle=dataclasses.replace(vehicle, control=dataclasses.replace(
        c, disturbance_filter_s=0.0, rotation_disturbance_filter_s=0.0))).metrics
    no_lead = simulate(driven, vehicle=dataclasses.replace(
        vehicle, control=dataclasses.replace(c, actuator_lead=1.0))).metrics
    no_bound = simulate(driven, vehicle=dataclasses.replace(
        vehicle, landing=dataclasses.replace(p, final_descent_tilt_deg=0.0))).metrics
    assert raw["touchdown_offset_m"] > 0.05, raw["touchdown_offset_m"]
    assert no_lead["touchdown_tilt_deg"] > 5.0, no_lead["touchdown_tilt_deg"]
    assert no_bound["touchdown_tilt_deg"] > 5.0, no_bound["touchdown_tilt_deg"]


def test_the_tilt_bound_holds_only_in_the_final_descent():
    """`tilt_limit_rad`: None in the approach and while waiting at the flare, the bound
    from the level moment on, None again once the target is lost and it climbs."""
    from companion.config.landing import LandingMission, LandingParams
    from companion.flight.deck_landing import DeckLanding, LandingPhase
    p = LandingParams(final_descent_tilt_deg=3.0)
    landing = DeckLanding(p, LandingMission(lost_timeout_s=5.0), ALPHA, T)
    landing.start(0.0, 60.0)
    own = np.zeros((3, 2))
    own[:, 0] = [-3.0, 0.0, -3.0]
    seen, lost_at = [], None
    for k in range(4000):
        tau = k * T
        if lost_at is None and landing._drop_at is not None:
            lost_at = k + 5  # samples stop 50 ms into the final descent
        sample = None if lost_at is not None and k >= lost_at else np.array([0.5 * tau, 0.0, -0.5])
        age = 0.0 if sample is not None else tau - landing._last_used
        ref = landing.step(tau, sample, age, own)
        own[:, 0], own[:, 1] = ref[0], ref[1]
        seen.append((landing.phase, landing._drop_at is not None, landing.tilt_limit_rad))
        if landing.finished:
            break
    assert any(final for _, final, _ in seen)
    for phase, final, limit in seen:
        if phase == LandingPhase.DESCEND and final:
            assert limit == pytest.approx(np.radians(3.0))
        else:
            assert limit is None, phase
    assert LandingPhase.TARGET_LOST in [phase for phase, _, _ in seen] and seen[-1][0] == LandingPhase.ABORT
    # off by default
    off = DeckLanding(LandingParams(), LandingMission(), ALPHA, T)
    off.phase, off._drop_at = LandingPhase.DESCEND, 0.0
    assert off.tilt_limit_rad is None


def test_the_final_descent_tilt_is_refused_outside_0_to_45_deg_with_the_field_named(tmp_path):
    path = tmp_path / "tilt.toml"
    path.write_text('extends = "hex550-landing"\n[landing]\nfinal_descent_tilt_deg = 50.0\n')
    with pytest.raises(ConfigError, match=r"tilt\.toml: landing\.final_descent_tilt_deg: must be <= 45, got 50"):
        load_vehicle(path)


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


def test_at_low_noise_the_flare_lifts_only_what_keeps_the_lowest_foot_clear():
    """At 0.1 mm (noise weight 0) the flare's whole lift delayed the contact past the level
    moment, so none was applied; but a vehicle waiting at the 3 cm flare tilted 10 deg has its
    lowest foot 0.17 sin(10 deg) = 3.0 cm lower: it is lifted just enough to keep 1 cm."""
    from companion.config.landing import LandingMission, LandingParams
    from companion.flight.deck_landing import DeckLanding
    p = LandingParams(gear_radius_m=0.17, flare_height_m=0.03, flare_clearance_m=0.01)
    landing = DeckLanding(p, LandingMission(), ALPHA, T)
    for deg, weight, lift in ((10.0, 0.0, 0.17 * np.sin(np.radians(10.0)) - 0.02), (3.0, 0.0, 0.0),
                              (3.0, 1.0, 0.17 * np.sin(np.radians(3.0))), (10.0, 1.0, 0.17 * np.sin(np.radians(10.0)))):
        assert landing.flare_lift(np.radians(deg), weight) == pytest.approx(lift, abs=1e-12), (deg, weight)


def test_a_vehicle_tilted_at_the_flare_in_the_seed_s_winds_does_not_put_a_foot_on_the_deck():
    """The seed's case (0.1 mm) with the deck lost for 1 s in the descent and a slow recapture
    (approach_accel_m_s2 = 2): it waited at the flare tilted 12-18 deg to follow the deck, its
    lowest foot touched the deck at 11.9 deg and dragged for 9 s until the model watchdog
    stopped the flight. With the clearance lift it waits clear and lands level."""
    from sitl.inprocess import simulate
    from sitl.scenario import load_scenario
    base = load_scenario("land-moving-deck")
    mission = dataclasses.replace(base.mission, landing=dataclasses.replace(base.mission.landing,
                                                                            approach_accel_m_s2=2.0))
    deck = dataclasses.replace(base.deck, mocap=dataclasses.replace(base.deck.mocap, dropouts=((14.04, 1.0),)))
    m = simulate(dataclasses.replace(base, mission=mission, deck=deck)).metrics
    phases = [phase for _, phase in m["landing_phases"]]
    assert phases == ["approach", "descend", "target_lost", "approach", "descend", "touchdown"], phases
    assert m["landed_on_deck"] and m.get("stop_reason") is None, m.get("stop_reason")
    assert m["touchdown_tilt_deg"] <= 5.0 and m["touchdown_offset_m"] <= 0.05


def _wait_at_flare(p, command_tilt_deg: float, offset_m: float, seconds: float):
    """Fly the manoeuvre ideally (the vehicle on its reference, `offset_m` north of it) over a
    still deck with the controller commanding a constant tilt: (landing, the final descent's
    event or None)."""
    from companion.config.landing import LandingMission
    from companion.flight.deck_landing import DeckLanding
    landing = DeckLanding(p, LandingMission(), ALPHA, T)
    landing.start(0.0, 120.0)
    own = np.zeros((3, 2))
    own[:, 0] = [-3.0, 0.0, -3.0]
    tilt = np.radians(command_tilt_deg)
    f_t = np.array([9.81 * np.tan(tilt), 0.0, -9.81])
    for k in range(int(seconds / T)):
        ref = landing.step(k * T, np.array([0.0, 0.0, -0.5]), 0.0, own, f_t, np.zeros(3))
        own[:, 0], own[:, 1] = ref[0], ref[1]
        if landing._drop_at is None and landing._descent is not None:
            own[0, 0] += offset_m  # (only while it waits: the approach needs the 4 cm to descend)
        if landing._drop_at is not None:
            break
    final = [e for e in landing.events if e[1] == "landing_final_descent"]
    return landing, (final[0][2] if final else None)


def test_the_flare_takes_a_level_moment_with_twice_the_error_after_its_wait_and_drops_tilted_after_twice_it():
    from companion.config.landing import LandingParams
    p = LandingParams(gear_radius_m=0.17, flare_height_m=0.03, final_descent_tilt_deg=3.0, flare_wait_s=4.0,
                      touchdown_tilt_deg=3.5)
    # level, 6 cm off: not over the deck (4 cm), until the wait is over; the bound stays 3 deg
    landing, final = _wait_at_flare(p, 1.0, 0.06, 30.0)
    assert final is not None and 4.0 <= final["waited_s"] < 4.05 and final["horizontal_error_m"] == pytest.approx(0.06)
    assert landing.tilt_limit_rad == pytest.approx(np.radians(3.0))
    # level, 9 cm off: never
    landing, final = _wait_at_flare(p, 1.0, 0.09, 30.0)
    assert final is None
    # over the deck but the deck asks for 8 deg throughout (a circle): down after twice the
    # wait, the bound raised to the tilt it needs (bounded at 3 deg, the deck ran away under it)
    landing, final = _wait_at_flare(p, 8.0, 0.0, 30.0)
    assert final is not None and 8.0 <= final["waited_s"] < 8.05
    assert landing.tilt_limit_rad == pytest.approx(np.radians(8.0), abs=1e-6)


def test_over_the_seed_s_path_with_100_ms_of_deck_latency_it_lands_on_the_deck_level():
    """Calm air, 1 mm, the deck's stream 100 ms late: no level moment came within 4 cm, the
    wait ran out, the feet went down at a 10.9 deg prediction with the tilt bounded at 3 deg,
    the deck ran away under them (0.57 m/s horizontally at the contact) and the vehicle
    tripped over. Now it takes a level moment within 8 cm and lands on the deck, level."""
    from sitl.inprocess import simulate
    from sitl.scenario import Disturbance, load_scenario
    calm = Disturbance(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))
    base = load_scenario("land-moving-deck").with_overrides(rotation_disturbance=calm, translation_disturbance=calm,
                                                            position_noise_m=1e-3)
    deck = dataclasses.replace(base.deck, mocap=dataclasses.replace(base.deck.mocap, position_std_m=1e-3, latency_s=0.1))
    m = simulate(base.with_overrides(deck=deck)).metrics
    assert m["landed_on_deck"] and not m["crashed"], m
    assert m["touchdown_tilt_deg"] <= 5.0 and m["touchdown_horizontal_speed_m_s"] <= 0.1
    assert m["touchdown_offset_m"] <= 0.08
