"""The chapter 4 carrier-platform vehicle (spec 10): its plant, its model, and its flight."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.models.carrier_platform import accelerations, model_params
from sitl.plant.carrier_platform import CarrierPlatformPlant, disturbance_record, load_carrier_platform_airframe


def _airframe(**changes):
    return dataclasses.replace(load_carrier_platform_airframe("carrier-platform"), **changes)


def _still():
    return disturbance_record(np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4))


def test_energy_is_conserved_with_zero_inputs_and_the_rod_keeps_its_length():
    """Free flight, no inputs, no damping: both bodies fall and swing about each other.
    RK4 at 1 kHz must keep the energy (a 4 s run with a fast spin and a lateral throw) and
    the rod length to tight tolerances."""
    plant = CarrierPlatformPlant(_airframe(actuator_time_constant_s=0.0), _still(), 1000.0)
    plant.place(np.array([0.0, 0.0, 0.3]), 0.2, q1_dot=np.array([1.0, 2.0, 4.0]), beta_dot=-3.0, u=np.zeros(3))
    e0 = plant.energy()
    worst_energy = worst_rod = 0.0
    for k in range(40):
        plant.advance(np.zeros(3), 0.1 * k, 0.1)
        worst_energy = max(worst_energy, abs(plant.energy() - e0))
        worst_rod = max(worst_rod, abs(plant.rod_length() - plant.airframe.rod_length_m))
    assert worst_energy < 1e-7 * abs(e0) + 1e-7
    assert worst_rod < 1e-9


def test_work_of_the_inputs_is_the_change_of_energy():
    """With constant inputs, the energy changes by exactly the actuators' work (trapezoid at
    the plant step): checks the input forces and where they act."""
    plant = CarrierPlatformPlant(_airframe(actuator_time_constant_s=0.0), _still(), 2000.0)
    plant.place(np.array([0.0, 0.0, 0.2]), -0.1, q1_dot=np.array([0.3, -0.2, 1.0]), beta_dot=0.5)
    cmd = np.array([20.0, 0.05, 1.5])
    plant.advance(cmd, 0.0, plant.dt)  # actuators now deliver cmd
    e0, work, p_prev = plant.energy(), 0.0, plant.input_power()
    for k in range(4000):
        plant.advance(cmd, 0.0, plant.dt)
        p = plant.input_power()
        work += 0.5 * (p + p_prev) * plant.dt
        p_prev = p
    de = plant.energy() - e0
    assert abs(de) > 1.0  # the inputs did real work
    assert abs(de - work) < 1e-4 * abs(de)


def test_the_plants_own_equations_agree_with_the_controllers_model():
    """Random states and inputs: the plant's constrained Newton-Euler accelerations equal
    M^-1 (tau - C q1' - G) and u2 / IQ of (4.1)-(4.2)."""
    af = _airframe(actuator_time_constant_s=0.0)
    plant = CarrierPlatformPlant(af, _still(), 1000.0)
    P = model_params(af.platform_mass_kg, af.carrier_mass_kg, af.platform_inertia_kg_m2, af.carrier_inertia_kg_m2,
                     af.rod_length_m, af.gravity_m_s2).array
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.uniform(-1.5, 1.5, 3)
        qd = rng.uniform(-3.0, 3.0, 3)
        beta, beta_dot = rng.uniform(-1.0, 1.0, 2)
        u = np.array([rng.uniform(0, 36), rng.uniform(-2, 2), rng.uniform(-8, 8)])
        plant.place(q, beta, qd, beta_dot, u=u)
        plant_acc = plant.accelerations()
        model_acc = accelerations(q, qd, beta, u[0], u[1], u[2], P)
        np.testing.assert_allclose(plant_acc[[0, 1, 2, 5]], model_acc, rtol=1e-9, atol=1e-9)
