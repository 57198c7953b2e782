"""The companion step (companion/flight/step.py), on a real flight session fed samples by
hand: what a runner is told to do with each attitude sample -- send or not, why, when to
forward vision, what to log -- is what both runners (the asyncio runtime and the in-process
simulator) then do."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from companion.config.mission import load_mission
from companion.config.vehicle import load_vehicle
from companion.flight.plan import Phase
from companion.flight.session import MOCAP_TIMEOUT_S, FlightSession, controller_options
from companion.flight.step import VISION_RATE_HZ, CompanionStep, vision_due

T = 0.01  # the hover mission's control period
HOVER = np.array([0.0, 0.0, -1.0])
LEVEL = np.zeros(3)


@pytest.fixture(scope="module")
def hover_session() -> FlightSession:
    vehicle, mission = load_vehicle("hex550"), load_mission("hover")
    return FlightSession(vehicle, mission, controller_options(mission, vehicle))


@pytest.fixture
def step(hover_session) -> CompanionStep:
    """A step in control, hovering, after ten good ticks (t = 0 .. 0.09 s)."""
    s = CompanionStep(copy.deepcopy(hover_session))
    s.begin(0.0, HOVER)
    for k in range(10):
        r = s.on_attitude(k * T, LEVEL, None, HOVER, 0.0, HOVER)
        assert r.pwm is not None and not r.stopped and r.reason is None
        s.finish()
    return s


def test_a_good_sample_gives_pulses_and_what_to_log(step):
    r = step.on_attitude(0.10, LEVEL, None, None, 0.004, HOVER + 0.001)  # no new mocap sample this tick
    assert r.pwm is not None and r.pwm.shape == (6,) and np.all(np.isfinite(r.pwm))
    assert not r.recovery and r.phase == Phase.TRACK
    log = r.log
    assert log.t == 0.10 and log.mocap_age_s == 0.004 and log.target is None
    np.testing.assert_array_equal(log.position, HOVER + 0.001)  # the newest sample, logged when none is new
    assert log.ref.shape == (5, 3)
    assert step.finish() == Phase.TRACK


def test_no_motors_for_a_non_finite_sample_and_the_flight_goes_on(step):
    dropped = step.session.dropped_samples
    r = step.on_attitude(0.10, np.array([math.nan, 0.0, 0.0]), None, HOVER, 0.0, HOVER)
    assert r.pwm is None and r.log is None and not r.stopped and "non-finite" in r.reason
    assert step.on_attitude(math.nan, LEVEL, None, HOVER, 0.0, HOVER) is None  # no time: no tick at all
    assert step.session.dropped_samples == dropped + 2
    r = step.on_attitude(0.11, LEVEL, None, HOVER, 0.0, HOVER)
    assert r.pwm is not None and r.phase.commanding


def test_no_motors_for_a_stale_mocap_sample_ever_again(step):
    r = step.on_attitude(0.10, LEVEL, None, None, MOCAP_TIMEOUT_S + 0.01, HOVER)
    assert r.pwm is None and r.stopped and r.phase == Phase.FAILSAFE and "mocap stale" in r.reason
    r = step.on_attitude(0.11, LEVEL, None, HOVER, 0.0, HOVER)  # a good sample after it
    assert r.pwm is None and r.stopped and r.reason is None  # (already said)


def test_a_mocap_sample_just_within_the_timeout_is_flown(step):
    r = step.on_attitude(0.10, LEVEL, None, None, MOCAP_TIMEOUT_S - 0.01, HOVER)
    assert r.pwm is not None and not r.stopped


def test_a_repeated_sample_is_not_ticked(step):
    assert not step.wants(0.09) and step.wants(0.10)
    assert step.on_attitude(0.09, LEVEL, None, HOVER, 0.0, HOVER) is None
    assert step.t_ticked == 0.09


@pytest.mark.parametrize("rate_hz", [100.0, 250.0])
def test_vision_is_due_at_its_rate_on_the_sample_clock(rate_hz):
    vehicle, mission = load_vehicle("hex550"), load_mission("hover")
    s = CompanionStep(FlightSession(vehicle, mission, controller_options(mission, vehicle, rate_hz=rate_hz)))
    s.begin(0.0, HOVER)
    due = []
    for k in range(round(2.0 * rate_hz)):  # 2 s of samples
        t = k / rate_hz
        r = s.on_attitude(t, LEVEL, None, HOVER, 0.0, HOVER)
        assert r.pwm is not None
        if r.vision_due:
            due.append(t)
        s.finish()
    assert len(due) == 2 * VISION_RATE_HZ  # 40 Hz, not every third 100 Hz sample's 33 Hz
    assert np.diff(due).max() <= 1.0 / VISION_RATE_HZ + 1.0 / rate_hz + 1e-9


def test_vision_after_a_gap_restarts_its_grid():
    due, next_t = vision_due(0.0, None)
    assert due and next_t == pytest.approx(0.025)
    assert vision_due(0.02, next_t) == (False, next_t)
    due, after_gap = vision_due(0.5, next_t)  # 475 ms late: due now, the next one period on
    assert due and after_gap == pytest.approx(0.525)


def test_the_landing_manoeuvre_events_are_passed_through_once():
    vehicle, mission = load_vehicle("hex550-landing"), load_mission("land-on-target")
    s = CompanionStep(FlightSession(vehicle, mission, controller_options(mission, vehicle)))
    start = np.array([-10.0, 1.0, -5.0])
    s.begin(5.0, start)  # control begins at sample time 5 s
    deck = np.array([0.0, 2.0, -0.5])
    r = s.on_attitude(5.0, LEVEL, None, start, 0.0, start, target=deck, target_age_s=0.0)
    assert r.pwm is not None and r.phase == Phase.APPROACH
    assert [(t, kind) for t, kind, _ in r.events] == [(5.0, "landing_approach")]  # on the sample clock
    assert r.log.target is not None and r.log.target["phase"] == "approach"
    s.finish()
    r = s.on_attitude(5.01, LEVEL, None, start, 0.0, start, target=deck, target_age_s=0.0)
    assert r.events == [] and s.session.events == []  # drained: each event once


def test_both_controllers_answer_the_controller_protocol_and_one_takes_over_from_the_other():
    from companion.control.controller import ControllerOptions
    from companion.control.geometric_controller import GeometricFlightController
    from companion.control.interface import Controller

    vehicle, mission = load_vehicle("hex550-flip"), load_mission("hover")
    s = FlightSession(vehicle, mission, controller_options(mission, vehicle))
    s.begin(0.0, HOVER)
    for k in range(20):
        s.tick(k * T, HOVER + [0.0, 0.01 * k, 0.0], LEVEL, 0.0, np.array([1.0, 0.0, 0.0, 0.0]))
        s.finish_tick()
    euler = s.controller
    geometric = GeometricFlightController(vehicle, ControllerOptions(attitude="geometric"))
    assert isinstance(euler, Controller) and isinstance(geometric, Controller)
    assert np.linalg.norm(euler.velocity_estimate) > 0.1  # it saw the vehicle move east
    geometric.take_over_from(euler)
    np.testing.assert_array_equal(geometric.position_estimate, euler.position_estimate)
    np.testing.assert_array_equal(geometric.velocity_estimate, euler.velocity_estimate)
    np.testing.assert_array_equal(geometric.rotor_speeds_model, euler.rotor_speeds_model)
    np.testing.assert_array_equal(geometric.rotor_forces_model, euler.rotor_forces_model)
    assert geometric.thrust_command - geometric.thrust_reference == pytest.approx(float(euler.state.trim))
