"""Landing on a moving ground vehicle (issue 14): the deck in the plant, the target's
fourth-order chain, the landing manoeuvre, the seed's case flown in-process."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from companion.config.landing import LandingMission, LandingParams
from companion.config.mission import load_mission
from companion.config.validated_toml import ConfigError
from companion.estimation.target import TargetEstimator
from companion.flight.deck_landing import DeckLanding, LandingPhase
from companion.links import mocap_datagram
from sitl.plant.airframe import load_airframe
from sitl.plant.deck import TABLE_DT_S
from sitl.plant.vehicle import SimulatedVehicle
from sitl.scenario import load_scenario, parse_scenario

SEED_PATH = {"type": "sinusoid", "velocity_m_s": [1.0, 0.0],
             "sinusoid": [{"amplitude": [0.0, 2.0], "frequency_rad_s": [0.0, 1.0], "phase_rad": [0.0, math.pi / 2]}]}


def _scenario(path=SEED_PATH, **deck):
    return parse_scenario({"name": "t", "mission": load_mission("hover"),
                           "deck": {"size_m": [1.0, 1.0], "height_m": 0.5, "path": path, **deck}})


def _stopped_pwm(airframe) -> np.ndarray:
    return np.full(airframe.n_rotors, 0.5 * (airframe.esc.map_fwd[2] + airframe.esc.map_rev[2]))  # 3D ESC: stopped


def _lowest_foot_z(v: SimulatedVehicle) -> float:
    from companion.models.rotation import rotation_from_quat
    R = rotation_from_quat(v.quaternion)
    return float(np.max(v.position[2] + (R @ v.airframe.feet.T)[2]))


def test_a_vehicle_set_down_on_the_moving_deck_rides_with_it_without_sinking_in():
    sc = _scenario()
    airframe = load_airframe("hex550")
    v = SimulatedVehicle(airframe, sc)
    deck0, _ = v.deck_truth(0.0)
    gear = float(airframe.feet[:, 2].max())
    v.reset_landed(np.array([deck0[0], deck0[1], deck0[2] - gear - 0.01]))
    v.state.set("landed", False)
    # the vehicle starts at rest on a deck doing 1 m/s: friction drags it up to speed
    v.advance(_stopped_pwm(airframe), 1.0)
    offsets, depth = [], 0.0
    for _ in range(300):  # 3 s more, the deck swinging 2 m either side at up to 2 m/s^2
        v.advance(_stopped_pwm(airframe), 0.01)
        deck, deck_v = v.deck_truth()
        offsets.append(v.position[:2] - deck[:2])
        depth = max(depth, _lowest_foot_z(v) - deck[2])
        assert v.on_deck and not v.landed
    offsets = np.array(offsets)
    assert np.max(np.linalg.norm(offsets - offsets[0], axis=1)) < 0.01  # it stays where it stood
    assert np.linalg.norm(v.velocity[:2] - deck_v[:2]) < 0.02
    assert depth < 0.002  # no interpenetration beyond a couple of mm
    td = v.deck_touchdown()
    assert td is not None and td["tilt_deg"] < 1.0


def test_a_drop_beside_the_deck_falls_to_the_ground():
    sc = _scenario()
    airframe = load_airframe("hex550")
    v = SimulatedVehicle(airframe, sc)
    deck0, _ = v.deck_truth(0.0)
    v.reset_landed(np.array([deck0[0], deck0[1] + 0.9, deck0[2] - 0.3]))  # 0.9 m east of the centre: beside it
    v.state.set("landed", False)
    v.advance(_stopped_pwm(airframe), 1.5)
    assert v.landed and v.deck_touchdown() is None and not v.on_deck
    assert v.position[2] == pytest.approx(0.0)


def test_a_driven_path_keeps_its_speed_acceleration_and_jerk_bounds():
    sc = _scenario({"type": "driven", "max_speed_m_s": 3.0, "max_accel_m_s2": 1.5, "max_jerk_m_s3": 2.0, "seed": 4},
                   duration_s=120.0)
    table = sc.deck.table(sc.seed)
    v = table[:, 2:]
    a = np.diff(v, axis=0) / TABLE_DT_S
    j = np.diff(a, axis=0) / TABLE_DT_S
    speed = np.linalg.norm(v, axis=1)
    assert speed.max() <= 3.0 + 1e-9 and speed.max() > 2.0  # it drives, and never too fast
    assert np.linalg.norm(a, axis=1).max() <= 1.5 + 1e-6
    assert np.linalg.norm(j, axis=1).max() <= 2.0 + 1e-6
    assert np.ptp(table[:, 0]) > 10.0 or np.ptp(table[:, 1]) > 10.0


def test_the_deck_table_is_refused_with_the_field_named():
    with pytest.raises(ConfigError, match=r"deck\.path\.type: unknown value 'circel'.*did you mean 'circle'"):
        _scenario({"type": "circel", "radius_m": 3.0, "speed_m_s": 1.0})
    with pytest.raises(ConfigError, match=r"deck\.path\.speed_m_s: must be > 0"):
        _scenario({"type": "line", "waypoints": [[0.0, 0.0], [5.0, 0.0]], "speed_m_s": 0.0})


def test_the_target_chain_gives_the_deck_s_velocity_acceleration_and_jerk_and_bounds_them():
    T = 0.01
    est = TargetEstimator(T, 0.1, (4.0, 6.0, 4.0, 1.0), (5.0, 5.0, 20.0))
    rng = np.random.default_rng(3)
    worst = np.zeros(4)
    for k in range(600):
        t = k * T
        y = np.array([t, 2 * math.cos(t), -0.5]) + 1e-3 * rng.standard_normal(3)
        est.update(y)
        ref = est.reference(np.zeros(3))
        truth = np.array([[t, 2 * math.cos(t), -0.5], [1.0, -2 * math.sin(t), 0.0],
                          [0.0, -2 * math.cos(t), 0.0], [0.0, 2 * math.sin(t), 0.0]])
        if t > 2.0:
            worst = np.maximum(worst, np.abs(ref[:4] - truth).max(axis=1))
        est.propagate()
    assert worst[0] < 0.005 and worst[1] < 0.05 and worst[2] < 0.3 and worst[3] < 3.0, worst
    # a target that reappears 3 m away (a jump let through): the chain peaks, the reference does not
    peak = 0.0
    for k in range(100):
        est.update(np.array([9.0, 0.0, -0.5]))
        ref = est.reference(np.zeros(3))
        peak = max(peak, float(np.abs(est.X[:, 1]).max()))
        assert np.all(np.abs(ref[1]) <= 5.0) and np.all(np.abs(ref[2]) <= 5.0) and np.all(np.abs(ref[3]) <= 20.0)
        est.propagate()
    assert peak > 10.0  # (the bound did bind)


def test_an_old_sender_s_datagram_is_the_multirotor_and_a_body_id_round_trips():
    old = mocap_datagram.encode(7, 123, [1.0, 2.0, 3.0])  # body field 0: the layout before body ids
    assert mocap_datagram.decode(old).body in mocap_datagram.OWN_BODIES
    deck = mocap_datagram.decode(mocap_datagram.encode(8, 124, [4.0, 5.0, -0.5], body=2))
    assert deck.body == 2 and deck.position[2] == -0.5 and len(old) == mocap_datagram.SIZE


def test_the_mocap_input_routes_the_deck_s_body_to_the_target_input():
    from companion.links.mocap_input import MocapInput
    m = MocapInput(None, target_body=2)
    for seq, (body, pos) in enumerate(((0, [1.0, 0, 0]), (2, [5.0, 0, -0.5]), (3, [9.0, 0, 0]))):
        m.route(mocap_datagram.decode(mocap_datagram.encode(seq, 1000 * seq, pos, body=body)), float(seq))
    m.note_attitude(0.01, 10.0)
    assert m.take().position[0] == 1.0 and m.target.take().position[0] == 5.0
    assert m.stats.rejected["other_body"] == 1


def _fly_ideal(landing: DeckLanding, deck_at, steps: int, T: float, deliver=lambda k: True):
    """The landing logic with a multirotor that follows its reference exactly."""
    own = np.zeros((3, 2))
    own[:, 0] = [-3.0, 0.0, -3.0]
    phases = []
    for k in range(steps):
        tau = k * T
        sample = deck_at(tau) if deliver(k) else None
        age = 0.0 if sample is not None else (landing._last_used is not None and tau - landing._last_used) or math.inf
        ref = landing.step(tau, sample, age, own)
        own[:, 0], own[:, 1] = ref[0], ref[1]
        phases.append(landing.phase)
        if landing.finished:
            break
    return phases, own


def test_with_the_target_lost_in_the_descent_it_climbs_holds_and_aborts_never_landing_blind():
    T = 0.01
    p, m = LandingParams(), LandingMission(lost_timeout_s=2.0)
    landing = DeckLanding(p, m, (4.0, 6.0, 4.0, 1.0), T)
    landing.start(0.0, 60.0)
    deck_at = lambda tau: np.array([tau, 0.0, -0.5])  # noqa: E731
    lost_from = []

    def deliver(k):
        if landing.phase == LandingPhase.DESCEND and not lost_from:
            lost_from.append(k)
        return not lost_from or k < lost_from[0] + 20  # samples stop 0.2 s into the descent
    phases, own = _fly_ideal(landing, deck_at, 4000, T, deliver)
    kinds = [e[1] for e in landing.events]
    assert kinds[:4] == ["landing_approach", "landing_descend", "landing_target_lost", "landing_abort"], kinds
    assert LandingPhase.TOUCHDOWN not in phases
    # it held at the approach height above where the deck was last seen
    lost = next(e for e in landing.events if e[1] == "landing_target_lost")
    assert own[2, 0] == pytest.approx(lost[2]["hold"][2], abs=1e-6)
    assert lost[2]["hold"][2] < -0.5 - p.gear_height_m - 0.9 * m.offset_m


def test_a_target_back_after_a_short_loss_is_approached_again_and_landed_on():
    T = 0.01
    landing = DeckLanding(LandingParams(), LandingMission(), (4.0, 6.0, 4.0, 1.0), T)
    landing.start(0.0, 60.0)
    deck_at = lambda tau: np.array([0.5 * tau, 0.0, -0.5])  # noqa: E731
    state = {"k": None}

    def deliver(k):
        if landing.phase == LandingPhase.DESCEND and state["k"] is None:
            state["k"] = k
        return state["k"] is None or not state["k"] + 10 <= k < state["k"] + 110  # 1 s without samples
    phases, own = _fly_ideal(landing, deck_at, 6000, T, deliver)
    kinds = [e[1] for e in landing.events]
    kinds = [k for k in kinds if k != "landing_final_descent"]
    assert kinds[:5] == ["landing_approach", "landing_descend", "landing_target_lost", "landing_approach",
                         "landing_descend"], kinds
    assert phases[-1] == LandingPhase.TOUCHDOWN


def test_the_seed_case_lands_on_the_moving_deck_within_the_limits():
    from sitl.inprocess import simulate
    m = simulate(load_scenario("land-moving-deck")).metrics
    assert m["landed_on_deck"] and m["landed"] and not m["touched_ground"]
    assert m["touchdown_offset_m"] <= 0.05
    assert 0.0 < m["touchdown_speed_m_s"] <= 0.3
    assert m["touchdown_tilt_deg"] <= 5.0


def test_the_sim_summary_of_a_deck_landing_gives_the_touchdown_not_nan():
    """A deck landing has no track phase to score: the summary says so and gives the
    touchdown figures instead of 'nan cm RMS'."""
    from companion.cli.sim import summary

    m = {"scenario": "land-moving-deck", "vehicle": "hex550-landing", "seed": 1, "runner": "in-process",
         "duration_s": 21.6, "ticks": 2155, "landed": True, "touchdown_speed_m_s": 0.153, "landed_on_deck": True,
         "touchdown_offset_m": 0.023, "touchdown_tilt_deg": 3.39, "position_rms_m": math.nan,
         "position_max_m": math.nan, "attitude_rms_rad": math.nan}
    text = summary(m)
    assert "landed on the deck: 2.3 cm from its centre, 0.15 m/s down, tilted 3.4 deg" in text
    assert "not scored" in text and "nan" not in text


def test_companion_review_of_a_deck_landing_gives_the_touchdown_and_the_deck_section(tmp_path):
    """`companion review` (its field selection included) of the seed case's log: the deck
    keys as the simulator reported them, and the section with the paths, the relative
    position and speed, the target estimate and the touchdown table."""
    import json

    from companion.review.cli import review_files
    from sitl.inprocess import simulate
    log, html, out, png = tmp_path / "deck.mcap", tmp_path / "deck.html", tmp_path / "m.json", tmp_path / "png"
    sim = simulate(load_scenario("land-moving-deck"), log_path=log).metrics
    review_files([log], html=html, metrics=out, png=png, quiet=True)
    m = json.loads(out.read_text())
    for key in ("landed_on_deck", "touched_ground", "deck_ok", "target_samples_rejected"):
        assert m[key] == sim[key], key
    assert [p for _, p in m["landing_phases"]] == [p for _, p in sim["landing_phases"]] == \
        ["approach", "descend", "touchdown"]
    assert [t for t, _ in m["landing_phases"]] == pytest.approx([t for t, _ in sim["landing_phases"]], abs=0.02)
    for key in ("touchdown_offset_m", "touchdown_speed_m_s", "touchdown_tilt_deg"):
        assert m[key] == pytest.approx(sim[key], rel=1e-9), key
    # no track phase, so no tracking score, in process as in the review of the log (the
    # in-process runner scored the approach and descent: 2.5 cm RMS against the review's none)
    for key in ("position_rms_m", "position_max_m", "attitude_rms_rad"):
        assert math.isnan(sim[key]) and (m[key] is None or math.isnan(m[key])), (key, sim[key], m[key])
    assert {"deck-paths.png", "deck-relative.png", "deck-estimate0.png"} <= {p.name for p in png.iterdir()}
    text = html.read_text()
    assert "Landing on the deck" in text and "Touchdown (the plant" in text


def _with_path(scenario, path: dict):
    """The scenario with its deck moving along `path` (a `[deck.path]` table), all else kept."""
    import dataclasses
    from companion.config.validated_toml import Table
    from sitl.plant.deck import parse_deck
    d = parse_deck(Table({"path": path}, "t"))
    return dataclasses.replace(scenario, deck=dataclasses.replace(scenario.deck, path_type=d.path_type, path=d.path))


def _capture_peak_accel(delta: np.ndarray, duration: float) -> float:
    """Peak acceleration (m/s^2) of the capture offset (dp + dv t)(1 - h(t/T)), by finite
    differences of the trajectory the landing itself samples (not of capture_duration's table)."""
    from companion.flight import trajectory as traj
    h = traj.RestToRest(np.zeros(1), np.ones(1), duration)
    t = np.linspace(0.0, duration, 4001)
    off = np.array([(delta[0] + delta[1] * tk) * (1.0 - h.sample(tk)[0][0, 0]) for tk in t])
    acc = np.diff(off, 2, axis=0) / (t[1] - t[0]) ** 2
    return float(np.max(np.linalg.norm(acc, axis=1)))


def test_the_capture_s_duration_keeps_a_short_capture_under_the_peak_acceleration():
    from companion.flight.deck_landing import MIN_MOVE_S, capture_duration
    m = LandingMission()
    speed, accel = m.approach_speed_m_s, m.approach_accel_m_s2
    near = np.array([[0.5, 0.5, -0.3], [-0.05, 0.0, 0.0]])  # 0.8 m from the approach point, deck at 0.05 m/s
    for bound in (accel, 2.0):
        T = capture_duration(near, speed, bound)
        assert T > MIN_MOVE_S  # the speed alone gives the 1 s floor
        assert _capture_peak_accel(near, T) <= bound * 1.01
    assert _capture_peak_accel(near, MIN_MOVE_S) > 6.5  # what the floor alone gave
    # far (the seed's 10 m start): the speed binds, the acceleration bound changes nothing
    far = np.array([[-10.0, 3.0, -3.0], [-1.0, 0.0, 0.0]])
    assert capture_duration(far, speed, accel) == capture_duration(far, speed, 1e6)
    assert _capture_peak_accel(far, capture_duration(far, speed, accel)) <= accel


def test_a_start_near_a_slow_deck_is_captured_gently_and_lands_on_it():
    """Found by a sweep of starts (calm air): 0.7 m from the approach point over a 0.05 m/s deck, the
    speed-bound capture took 1 s, peaked at 7 m/s^2, saturated the rotors and tumbled the
    vehicle at 1.6 s. With the acceleration bound it lands on the deck."""
    import dataclasses
    from sitl.inprocess import simulate
    from sitl.scenario import Disturbance
    calm = Disturbance(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3))
    base = load_scenario("land-moving-deck").with_overrides(rotation_disturbance=calm, translation_disturbance=calm)
    slow = {"type": "line", "waypoints": [[0.0, 2.0], [1.0, 2.0]], "speed_m_s": 0.05}
    sc = dataclasses.replace(_with_path(base, slow), start_position=(0.5, 2.5, -2.0))
    m = simulate(sc).metrics
    assert m["landed_on_deck"] and not m["touched_ground"], m
    assert m["touchdown_offset_m"] <= 0.05 and m["touchdown_tilt_deg"] <= 5.0


def test_the_capture_s_peak_acceleration_is_refused_outside_0_to_9_m_s2_with_the_field_named(tmp_path):
    for value, why in (("0.0", "must be > 0"), ("20.0", "must be <= 9")):
        path = tmp_path / "accel.toml"
        path.write_text(f'extends = "land-on-target"\n[landing]\napproach_accel_m_s2 = {value}\n')
        with pytest.raises(ConfigError, match=rf"accel\.toml: landing\.approach_accel_m_s2: {why}"):
            load_mission(path)



def test_over_mavlink_mocap_the_deck_comes_as_landing_target_and_is_landed_on(tmp_path):
    """`companion sim --mocap-mavlink`: the SITL's mocap relay puts both bodies on the MAVLink
    link (ATT_POS_MOCAP from component 197 for the multirotor, LANDING_TARGET with target_num 2
    for the deck), the companion flies `--mocap mavlink` and lands on the deck as over the
    datagrams. The tlog (what the companion received) holds the relay's messages."""
    import json

    from pymavlink import mavutil

    from companion.cli import main as companion_main
    log, out = tmp_path / "deck.mcap", tmp_path / "m.json"
    assert companion_main(["sim", "land-moving-deck", "--mocap-mavlink", "--log", str(log), "--metrics", str(out),
                           "--quiet", "--timeout", "120"]) == 0
    m = json.loads(out.read_text())
    assert m["landed_on_deck"] and not m["touched_ground"], m
    assert m["touchdown_offset_m"] <= 0.05 and m["touchdown_speed_m_s"] <= 0.3 and m["touchdown_tilt_deg"] <= 5.0
    seen = Counter()
    tlog = mavutil.mavlink_connection(str(log.with_suffix(".tlog")))
    while (msg := tlog.recv_match(type=["ATT_POS_MOCAP", "LANDING_TARGET"])) is not None:
        seen[msg.get_type(), msg.get_srcComponent(), getattr(msg, "target_num", None)] += 1
    assert seen[("ATT_POS_MOCAP", 197, None)] > 1500 and seen[("LANDING_TARGET", 197, 2)] > 1500, seen
    assert m["mocap_rx"] > 1500  # the multirotor's own frames, taken from the link
    assert [p for _, p in m["landing_phases"]] == ["approach", "descend", "touchdown"]
    assert m["mocap_transport"] == "mavlink"


def test_mocap_over_mavlink_is_refused_where_there_is_no_mavlink_link():
    from companion.cli import main as companion_main
    assert companion_main(["sim", "land-moving-deck", "--mocap-mavlink", "--in-process"]) == 2
    assert companion_main(["sim", "land-moving-deck", "--mocap-mavlink", "--link", "dds"]) == 2
