"""The plant: equilibrium, conservation, integration accuracy, ESC reversal, failures, ground."""

import math

import numpy as np
import pytest

from companion.config.mission import parse_mission
from companion.config.vehicle import load_vehicle
from companion.flight.metrics import score_touchdown
from sitl.inprocess import simulate
from sitl.plant.airframe import load_airframe
from sitl.plant.vehicle import SimulatedVehicle
from sitl.scenario import parse_scenario

HEX = load_vehicle("hex550")
AIRFRAME = load_airframe("hex550")
UP = np.array([0.0, 0.0, -5.0])  # 5 m above the ground


def scenario(trajectory=None, **tables):
    mission = parse_mission({"name": "t", "duration_s": 10.0, "phases": {"start": "air"},
                             "trajectory": trajectory or {"type": "hold", "position": [0.0, 0.0, -1.0]}})
    data = {"name": "t", "mission": mission, "noise": {"position_std_m": 0.0, "attitude_std_rad": 0.0}}
    data.update(tables)
    return parse_scenario(data)


def hover_pwm(sim):
    return HEX.esc.pwm(np.full(6, math.sqrt(sim.params.mass * 9.81 / 6 / sim.params.c_fwd)))


def test_hover_is_an_equilibrium():
    sim = SimulatedVehicle(AIRFRAME, scenario())
    sim.reset_hover(np.array([0.0, 0.0, -1.0]))
    sim.advance(hover_pwm(sim), 5.0)
    np.testing.assert_allclose(sim.position, [0, 0, -1], atol=1e-5)
    np.testing.assert_allclose(sim.body_rates, 0, atol=1e-9)


def test_torque_free_spin_conserves_energy_and_unit_quaternion():
    sim = SimulatedVehicle(AIRFRAME, scenario(plant={"rate_hz": 1000.0}))
    sim.reset_hover(np.array([0.0, 0.0, -1000.0]))  # falls 490 m in the 10 s: no ground contact
    sim.state.x[10:13] = [3.0, 0.1, 2.0]  # tumbling about an axis near the intermediate one
    sim.state.w[:] = 0.0
    J = sim.params.inertia
    e0 = 0.5 * np.sum(J * sim.body_rates ** 2)
    L0 = np.linalg.norm(J * sim.body_rates)
    sim.advance(np.full(6, 1501.0), 10.0)  # rotors stopped (dead band)
    assert not sim.landed
    assert abs(np.linalg.norm(sim.quaternion) - 1.0) < 1e-12
    assert 0.5 * np.sum(J * sim.body_rates ** 2) == pytest.approx(e0, rel=1e-6)
    assert np.linalg.norm(J * sim.body_rates) == pytest.approx(L0, rel=1e-6)


def test_integration_step_against_a_20x_finer_one():
    """Replay the pulses of an aggressive closed-loop figure-eight on plants stepped at 1 ms
    and 50 us: positions agree within 1 mm after 10 s (the 1 kHz step is justified)."""
    fig8 = scenario({"type": "figure-eight", "centre": [0.0, 0.0, -2.0], "size_m": [2.0, 1.0], "period_s": 4.0})
    res = simulate(fig8)
    assert not res.metrics["crashed"]
    speed = np.linalg.norm(np.gradient(res.series["position"], 0.01, axis=0), axis=1)
    assert speed.max() > 2.5  # it is aggressive
    final = {}
    for rate in (1000.0, 20000.0):
        sim = SimulatedVehicle(AIRFRAME, fig8.with_overrides(plant_rate_hz=rate))
        start = fig8.mission.trajectory.build().sample(0.0)[0]
        sim.reset_hover(start[0], start[1])
        for pwm in res.series["pwm"][res.series["t"] < 10.0]:
            sim.advance(pwm, 0.01)
        final[rate] = sim.position.copy()
    assert np.linalg.norm(final[1000.0] - final[20000.0]) < 1e-3


def _reversal_time(ideal):
    sim = SimulatedVehicle(AIRFRAME, scenario(plant={"reversal": "ideal" if ideal else "realistic"}))
    w_h = sim.reset_hover(UP)[0]
    pwm = hover_pwm(sim)
    pwm[0] = HEX.esc.pwm(np.array([-w_h]))[0]
    t = 0.0
    while sim.state.w[0] > -0.9 * w_h:
        sim.advance(pwm, 0.001)
        t += 0.001
        assert t < 2.0
    return t


def test_direction_reversal_takes_the_airframe_reversal_time():
    assert _reversal_time(False) == pytest.approx(AIRFRAME.esc.reversal_time_s, abs=0.01)
    ideal = _reversal_time(True)
    assert ideal < 0.25  # first order through zero: about tau ln 19


def test_failed_rotor_gives_no_force():
    sim = SimulatedVehicle(AIRFRAME, scenario(failure=[{"rotor": 1, "time_s": 0.5}]))
    sim.reset_hover(UP)
    sim.advance(hover_pwm(sim), 0.5)
    assert np.all(sim.state.health == 1)
    sim.advance(hover_pwm(sim), 0.2)
    assert sim.state.health[0] == 0 and sim.failed_rotor == 1
    # rotor 1 is front-right: without its lift the right side drops (positive roll, FRD)
    assert sim.euler[0] > 0.05 and sim.position[2] > UP[2]


def test_mismatch_scales_plant_parameters():
    sim = SimulatedVehicle(AIRFRAME, scenario(mismatch={"mass": 1.15, "inertia": 1.2, "thrust_coeff": 0.9, "esc_time_constant": 1.3}))
    assert sim.params.mass == pytest.approx(1.824 * 1.15)
    np.testing.assert_allclose(sim.params.inertia, AIRFRAME.inertia * 1.2)
    assert sim.params.c_fwd == pytest.approx(1.8182e-5 * 0.9) and sim.params.tau_m == pytest.approx(0.059 * 1.3)


def test_ground_stops_a_falling_vehicle_and_records_touchdown():
    sim = SimulatedVehicle(AIRFRAME, scenario())
    sim.reset_hover(np.array([0.0, 0.0, -0.2]))
    sim.advance(np.full(6, 1501.0), 1.0)  # motors stopped: falls 0.2 m
    assert sim.landed and sim.position[2] == 0.0 and np.all(sim.velocity == 0.0)
    assert sim.touchdown_speed == pytest.approx(math.sqrt(2 * 9.81 * 0.2), rel=0.02)


def test_a_fall_onto_the_ground_scores_as_a_crash_not_a_landing():
    """The ground stops and levels any impact; the metrics call a touchdown faster than
    CRASH_TOUCHDOWN_SPEED_M_S a crash (a 0.2 m drop is a landing, a 1 m drop is not)."""
    for height, crash in ((0.2, False), (1.0, True)):
        sim = SimulatedVehicle(AIRFRAME, scenario())
        sim.reset_hover(np.array([0.0, 0.0, -height]))
        sim.advance(np.full(6, 1501.0), 1.5)  # motors stopped
        m = {"crashed": False, "landed": True, "touchdown_speed_m_s": sim.touchdown_speed}
        score_touchdown(m)
        assert sim.landed and m["crashed"] is crash and m["landed"] is not crash
