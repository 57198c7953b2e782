"""The chapter 4 carrier-platform vehicle (docs/equations.md §10): its plant, its model, and its flight."""

from __future__ import annotations

import dataclasses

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
    assert worst_energy < 1e-9 * abs(e0)  # measured 1.6e-11
    assert worst_rod < 1e-9  # m; measured 6e-11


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
    assert abs(de - work) < 1e-6 * abs(de)  # measured 1.3e-7 (the trapezoid's error)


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


def test_the_inverse_map_gives_back_the_generalised_forces():
    """(u1, u3, beta_c) of the inverse map, put through (4.1)'s input map, are tau again."""
    from companion.control.carrier_platform import inverse_map
    from companion.models.carrier_platform import input_map

    P = model_params(0.3, 1.5, 0.004, 0.03, 0.8, 9.81).array
    rng = np.random.default_rng(3)
    for _ in range(50):
        tau = np.array([rng.uniform(-5, 5), rng.uniform(5, 30), rng.uniform(-8, 8)])
        alpha = rng.uniform(-1.2, 1.2)
        u1, u3, beta_c = inverse_map(tau, alpha, 0.8)
        assert u1 > 0
        np.testing.assert_allclose(input_map(alpha, beta_c, u1, u3, P), tau, atol=1e-12)


def test_the_command_filter_is_the_exact_discretisation():
    """(s + wf)^2 with beta_c held over the tick: Af = expm(A T), Bf the held input's
    integral, and unit DC gain (beta_r settles on a constant beta_c)."""
    from scipy.linalg import expm

    from companion.control.carrier_platform import command_filter

    wf, T = 20.0, 0.01
    A = np.array([[0.0, 1.0], [-wf * wf, -2.0 * wf]])
    Af, Bf = command_filter(wf, T)
    np.testing.assert_allclose(Af, expm(A * T), atol=1e-14)
    np.testing.assert_allclose(Bf, np.linalg.solve(A, (expm(A * T) - np.eye(2)) @ [0.0, wf * wf]), atol=1e-14)
    np.testing.assert_allclose(np.linalg.solve(np.eye(2) - Af, Bf), [1.0, 0.0], atol=1e-12)


# -- flying the seed's task ----------------------------------------------------------------

@pytest.fixture(scope="module")
def seed_flights():
    from sitl.carrier_platform.scenario import load_carrier_platform_scenario
    from sitl.carrier_platform.simulation import simulate_carrier_platform

    return {name: simulate_carrier_platform(load_carrier_platform_scenario(name)).metrics
            for name in ("carrier-platform", "carrier-platform-ablation")}


def test_the_seed_task_meets_its_targets(seed_flights):
    """Chapter 4's task under its disturbances and 0.1 mm / 0.1 deg noise: platform position
    <= 2 cm RMS and angle <= 1 deg RMS after 0.5 s; the law never asks for more than a limit
    (so what is sent is what it wants)."""
    m = seed_flights["carrier-platform"]
    assert not m["lost_control"] and m["ticks"] == 1001
    assert m["position_rms_m"] <= 0.02
    assert m["angle_rms_deg"] <= 1.0
    assert m["u1_peak_n"] <= 36.0 and m["u2_peak_nm"] <= 2.0 and m["u3_peak_n"] <= 8.0 and m["u1_min_n"] >= 0.0
    assert m["demand_over_limits_ticks"] == 0 and m["inputs_within_limits"]


def test_zeroing_the_disturbance_estimates_makes_it_at_least_five_times_worse(seed_flights):
    ehgo, zeroed = seed_flights["carrier-platform"], seed_flights["carrier-platform-ablation"]
    assert zeroed["zero_estimates"] and not ehgo["zero_estimates"]
    assert zeroed["position_rms_m"] >= 5.0 * ehgo["position_rms_m"]
    assert zeroed["angle_rms_deg"] >= 5.0 * ehgo["angle_rms_deg"]


# -- the product: companion sim, the log, companion review -------------------------------

def test_companion_sim_flies_it_in_process_and_review_reads_the_log(tmp_path, capsys):
    """`companion sim carrier-platform --in-process` writes metrics and an MCAP log; the
    review recomputes the same metrics from the log alone and embeds the figures and the
    animation (an SVG, no script, nothing fetched)."""
    import base64
    import json
    import re

    from mcap.reader import make_reader

    from companion.cli import main
    from companion.review.cli import review_files

    log, out = tmp_path / "cp.mcap", tmp_path / "m.json"
    assert main(["sim", "carrier-platform", "--in-process", "--log", str(log), "--metrics", str(out), "--quiet",
                 "--seed", "2"]) == 0
    m = json.loads(out.read_text())
    assert m["seed"] == 2 and m["position_rms_m"] <= 0.02
    with open(log, "rb") as fh:
        reader = make_reader(fh)
        topics = {ch.topic for ch in reader.get_summary().channels.values()}
        counts = reader.get_summary().statistics.channel_message_counts
    assert {"/carrier_platform/truth", "/carrier_platform/command", "/carrier_platform/estimate"} <= topics
    assert set(counts.values()) == {m["ticks"]}
    html, review = tmp_path / "cp.html", tmp_path / "r.json"
    review_files([log], html=html, metrics=review, quiet=True)
    r = json.loads(review.read_text())
    for key in ("position_rms_m", "angle_rms_deg", "u1_peak_n", "u2_peak_nm", "u3_peak_n"):
        assert r[key] == pytest.approx(m[key], rel=1e-4), key
    assert r["demand_over_limits_ticks"] == m["demand_over_limits_ticks"]
    text = html.read_text()
    assert "<script" not in text
    for sid in ("cp-animation", "cp-pose", "cp-carrier", "cp-inputs", "cp-disturbances"):
        assert f'id="{sid}"' in text
    svg = base64.b64decode(re.search(r'data:image/svg\+xml;base64,([A-Za-z0-9+/=]+)', text).group(1)).decode()
    assert svg.count("<animateTransform") == 6 and 'repeatCount="indefinite"' in svg
    # translations of the reference ghost, the platform and the carrier, in that order
    ghost, platform, carrier = (np.array([[float(x) for x in xy.split(",")] for xy in values.split(";")])
                                for values in re.findall(r'type="translate" values="([^"]+)"', svg))
    assert len(platform) == pytest.approx(10.0 * 25 + 1, abs=1)
    np.testing.assert_allclose(np.linalg.norm(carrier - platform, axis=1), 0.8, atol=1e-3)  # the rod, frame by frame
    assert 1e-3 < np.abs(platform - ghost).max() < 0.02  # the truth, not the reference, within the tracking error


def test_a_flight_beyond_the_carriers_thrust_stops_as_lost_control(tmp_path):
    """Eight times the seed's disturbances need more than the carrier's 36 N (docs): the
    flight stops when the platform is 1 m off its reference, says why, and the log ends there."""
    import json

    from companion.review.cli import review_files
    from sitl.carrier_platform.scenario import load_carrier_platform_scenario
    from sitl.carrier_platform.simulation import LOSS_OF_CONTROL_M, simulate_carrier_platform

    sc = load_carrier_platform_scenario("carrier-platform")
    log = tmp_path / "lost.mcap"
    eight_times = dataclasses.replace(sc, dist_amplitude=tuple(8.0 * a for a in sc.dist_amplitude))
    result = simulate_carrier_platform(eight_times, log_path=log)
    m, rec = result.metrics, result.series
    assert m["lost_control"] and m["stop_reason"] == "loss of control" and 100 < m["ticks"] < 1001
    assert m["u1_peak_n"] == pytest.approx(36.0)  # on its limit
    miss = np.hypot(*(rec["q"][:, :2] - rec["q_ref"][:, 0, :2]).T)
    assert miss[-1] > LOSS_OF_CONTROL_M and (miss[:-1] <= LOSS_OF_CONTROL_M).all()
    review = tmp_path / "r.json"
    review_files([log], metrics=review, quiet=True)
    r = json.loads(review.read_text())
    assert r["lost_control"] and r["ticks"] == m["ticks"]


def test_without_in_process_it_flies_in_process_and_says_so_and_refuses_a_link(capsys, tmp_path):
    import json

    from companion.cli import main

    metrics = tmp_path / "m.json"
    assert main(["sim", "carrier-platform", "--no-log", "--metrics", str(metrics)]) == 0
    out = capsys.readouterr()
    assert out.err.count("\n") == 1 and "carrier-platform flies in-process" in out.err
    assert "(in-process)" in out.out and json.loads(metrics.read_text())["runner"] == "in-process"
    assert main(["sim", "carrier-platform", "--no-log", "--serial"]) == 2  # a link it has not: refused, named
    assert "--serial does not apply" in capsys.readouterr().err


def test_bad_files_name_the_field_and_the_reason(tmp_path):
    from companion.config.validated_toml import ConfigError
    from sitl.carrier_platform.scenario import load_carrier_platform_scenario
    from companion.config.carrier_platform import parse_carrier_platform_vehicle
    from companion.config.validated_toml import load_toml
    from companion.config.carrier_platform import MULTIBODY_VEHICLE_DIR

    bad = tmp_path / "bad.toml"
    bad.write_text('kind = "carrier-platform"\nname = "x"\n[task]\nend = [1.0, 1.0, 2.0]\nduration_s = 5.0\n')
    with pytest.raises(ConfigError, match=r"task\.end: the platform angle must stay within"):
        load_carrier_platform_scenario(bad)
    bad.write_text('kind = "carrier-platform"\nname = "x"\n[task]\nend = [1.0, 1.0, 1.0]\nduraton_s = 5.0\n')
    with pytest.raises(ConfigError, match=r"task\.duration_s: missing"):
        load_carrier_platform_scenario(bad)
    data = load_toml(MULTIBODY_VEHICLE_DIR / "carrier-platform.toml")
    data["carrier"]["thrust_max_n"] = 15.0
    with pytest.raises(ConfigError, match=r"carrier\.thrust_max_n: 15 N cannot hold"):
        parse_carrier_platform_vehicle(data, "v.toml")
    data = load_toml(MULTIBODY_VEHICLE_DIR / "carrier-platform.toml")
    data["observer"]["platform_angle"]["alpha"] = [3.0, 3.0, 0.6]
    with pytest.raises(ConfigError, match=r"observer\.platform_angle\.alpha: the platform's chains share one order"):
        parse_carrier_platform_vehicle(data, "v.toml")
