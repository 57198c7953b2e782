"""The actuator lead (`control.actuator_lead`, docs/deck-landing.md 4): rotor forces
commanded k times past the modelled ones, so the ESC's first-order lag looks k times
shorter to the attitude loop, whose 2-3 Hz resonance (tau_m s^3 + s^2 + beta2 s + beta1)
otherwise carries most of the roll noise at 1 mm mocap noise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from companion.config.validated_toml import ConfigError
from companion.config.vehicle import load_vehicle
from companion.control.controller import FlightController
from companion.models.rotor import force_from_speed


def _with_lead(vehicle, k: float):
    return dataclasses.replace(vehicle, control=dataclasses.replace(vehicle.control, actuator_lead=k))


def _one_tick(vehicle, offset_m: float) -> np.ndarray:
    """The forces of one tick from hover at the origin with the reference `offset_m` north."""
    c = FlightController(vehicle)
    hover = np.full(vehicle.n_rotors, vehicle.hover_speed_rad_s)
    c.reset(np.zeros(3), np.zeros(3), hover)
    ref = np.zeros((5, 3))
    ref[0, 0] = offset_m
    return c.step(np.zeros(3), np.zeros(3), ref, 0.0, 0.0).forces.copy()


def test_the_lead_commands_k_times_past_the_modelled_force_within_the_bounds():
    vehicle = load_vehicle("hex550-landing")
    assert vehicle.control.actuator_lead == 3.0
    plain, led = _with_lead(vehicle, 1.0), _with_lead(vehicle, 3.0)
    f_hover = force_from_speed(np.full(vehicle.n_rotors, vehicle.hover_speed_rad_s), vehicle.thrust_coeff_fwd, vehicle.thrust_coeff_rev)
    # a small step: exactly three times as far from the modelled (hover) force
    f1, f3 = _one_tick(plain, 0.02), _one_tick(led, 0.02)
    assert np.abs(f1 - f_hover).max() > 0.01  # (the step asks for something)
    assert np.allclose(f3 - f_hover, 3.0 * (f1 - f_hover), atol=1e-9)
    # a large step: the led forces stay within the rotors' bounds
    c = FlightController(led)
    f_big = _one_tick(led, 3.0)
    assert (f_big <= c.params.f_max[c.active] + 1e-12).all() and (f_big >= c.params.f_min[c.active] - 1e-12).all()
    assert np.isclose(f_big, c.params.f_max[c.active]).any() or np.isclose(f_big, c.params.f_min[c.active]).any()


def test_at_1_mm_mocap_noise_the_lead_stops_the_attitude_loop_ringing():
    """Hover at 1 mm: without the lead the roll wanders twice as far as its reference
    asks (the resonance); with it the roll follows the reference's own noise."""
    from sitl.inprocess import simulate
    from sitl.scenario import load_scenario
    scenario = load_scenario("hover").with_overrides(position_noise_m=1e-3)
    vehicle = load_vehicle("hex550-landing")

    def roll_ratio(k: float) -> float:
        s = simulate(scenario, vehicle=_with_lead(vehicle, k)).series
        keep = s["t"] > 2.0
        roll, ref = s["euler"][keep, 0], s["euler_ref"][keep, 0]
        return float(np.std(roll) / np.std(ref))

    led, plain = roll_ratio(3.0), roll_ratio(1.0)
    assert led < 1.25, led
    assert plain > 1.6, plain


def test_the_lead_is_refused_outside_1_to_10_with_the_field_named(tmp_path):
    for bad in (0.5, 12.0):
        path = tmp_path / "lead.toml"
        path.write_text(f'extends = "hex550-landing"\n[control]\nactuator_lead = {bad}\n')
        with pytest.raises(ConfigError, match=r"lead\.toml: control\.actuator_lead: must be [<>]= (1|10), got"):
            load_vehicle(path)
