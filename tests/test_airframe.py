"""The simulated airframe is the plant's own description of the vehicle (sitl.plant.airframe):
its wrench comes from rotor positions, spins and propeller coefficients, never from the
companion's mixer, so a wrong vehicle file flies as badly in simulation as on the aircraft."""

import math

import numpy as np
import pytest

from companion.config.validated_toml import ConfigError
from companion.config.vehicle import load_vehicle, shipped_vehicles
from sitl.inprocess import simulate
from sitl.plant.airframe import load_airframe, mismatches, parse_airframe, shipped_airframes
from sitl.scenario import airframe_for, load_scenario

R, B = 0.275, 0.1  # the seed hexrotor's arm length (m) and drag-to-thrust ratio (m)


def test_hex550_airframe_gives_the_dissertations_hexrotor_matrix():
    """Thrust, roll, pitch and yaw per newton of rotor force, from the airframe's rotor
    positions and spins, against the matrix printed in [A.5] (docs/equations.md §2.1), typed here."""
    a = load_airframe("hex550")
    B_f, B_q = a.wrench_matrices()
    s3 = math.sqrt(3.0)
    printed = np.array([
        [1, 1, 1, 1, 1, 1],
        [-R / 2, -R, -R / 2, R / 2, R, R / 2],
        [R * s3 / 2, 0, -R * s3 / 2, -R * s3 / 2, 0, R * s3 / 2],
        [B, -B, B, -B, B, -B],
    ])
    k = a.torque_coeff_fwd / a.thrust_coeff_fwd  # drag torque per newton of thrust
    from_airframe = np.vstack((-B_f[2], B_f[3], B_f[4], B_q[5] * k))
    np.testing.assert_allclose(from_airframe, printed, atol=1e-6)
    np.testing.assert_allclose(B_f[:2], 0.0, atol=1e-12)  # no horizontal force from level rotors


@pytest.mark.parametrize("name", ["hex550", "quad-x", "octo-x", "hex550-oneway"])
def test_each_shipped_vehicle_file_describes_its_airframe(name):
    """The companion's mixer and the simulated airframe agree because both describe the
    same aircraft (a data check: neither is built from the other)."""
    vehicle, airframe = load_vehicle(name), load_airframe(name)
    B_f, B_q = airframe.wrench_matrices()
    k = airframe.torque_coeff_fwd / airframe.thrust_coeff_fwd
    np.testing.assert_allclose(np.vstack((-B_f[2], B_f[3], B_f[4], B_q[5] * k)), vehicle.mixer, atol=1e-5)
    assert airframe.mass_kg == vehicle.mass_kg and airframe.esc.reversible == vehicle.esc.reversible


def test_every_shipped_vehicle_has_a_simulated_airframe():
    scenario = load_scenario("hover")
    for name in shipped_vehicles():
        vehicle = load_vehicle(name)
        assert airframe_for(scenario, vehicle).name in shipped_airframes()


def test_a_tilted_rotor_pushes_sideways_and_its_drag_reacts_along_its_axis():
    data = _airframe_data()
    data["rotor"][0]["axis"] = [0.0, math.sin(0.2), -math.cos(0.2)]  # tilted 0.2 rad towards +y
    a = parse_airframe(data)
    B_f, B_q = a.wrench_matrices()
    np.testing.assert_allclose(B_f[:3, 0], [0.0, math.sin(0.2), -math.cos(0.2)])
    # counter-clockwise: drag reacts against the spin, -spin * axis
    np.testing.assert_allclose(B_q[3:, 0], [0.0, -math.sin(0.2), math.cos(0.2)])
    np.testing.assert_allclose(B_f[3:, 0], np.cross(data["rotor"][0]["position_m"], B_f[:3, 0]))


@pytest.mark.parametrize("change, message", [
    (lambda d: d["body"].update(mass_kg=-1.0), "body.mass_kg: must be > 0"),
    (lambda d: d["rotor"][2].update(spin="left"), "rotor[2].spin: unknown value 'left'"),
    (lambda d: d["rotor"][1].update(axis=[0.0, 0.0, 0.0]), "rotor[1].axis: must be a non-zero direction"),
    (lambda d: d.update(rotor=d["rotor"][:3]), "rotor: expected at least 4"),
    (lambda d: [r.update(spin="ccw") for r in d["rotor"]], "cannot produce thrust, roll, pitch and yaw"),
    (lambda d: d["esc"].update(map_rev=[0.0, 1.0, 1500.0]), "esc.map_rev: only for a reversible ESC"),
])
def test_a_wrong_airframe_file_names_the_field_and_the_reason(change, message):
    data = _airframe_data()
    change(data)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_airframe(data, "bad.toml")


def _swapped(tmp_path, base: str, angles: list[float], signs: list[int]) -> str:
    path = tmp_path / f"{base}-swapped.toml"
    path.write_text(f'extends = "{base}"\n[rotors]\nlayout = "custom"\nangles_deg = {angles}\nyaw_signs = {signs}\n')
    return str(path)


@pytest.mark.parametrize("base, angles, signs", [
    ("hex550", [90.0, 30.0, 150.0, 210.0, 270.0, 330.0], [-1, 1, 1, -1, 1, -1]),  # outputs 1 and 2 swapped
    ("quad-x", [135.0, 45.0, 225.0, 315.0], [-1, 1, 1, -1]),
])
def test_a_vehicle_file_with_two_motors_swapped_fails_loudly(tmp_path, base, angles, signs):
    """The companion believes outputs 1 and 2 drive each other's rotors; the simulated
    airframe has them where they are. The flight must not succeed: it crashes or the
    companion's watchdog stops it. The same flight with the right file lands."""
    wrong = load_vehicle(_swapped(tmp_path, base, angles, signs))
    with pytest.raises(ConfigError, match=rf"vehicle {base} does not describe airframe {base}: rotor 1 at .* rotor 2 at"):
        airframe_for(load_scenario("mission-hover"), wrong)  # refused unless meant
    scenario = load_scenario("mission-hover").with_overrides(airframe_mismatch_ok=True)
    assert airframe_for(scenario, wrong).name == base  # the same aircraft, wrongly described
    m = simulate(scenario, vehicle=wrong).metrics
    assert m["crashed"] or m.get("stop_reason"), m
    assert not m["landed"]
    right = simulate(scenario, vehicle=load_vehicle(base)).metrics
    assert right["landed"] and not right["crashed"]


def _oneway_copy(tmp_path, **esc) -> str:
    """hex550 with one-way ESCs, its reverse branch dropped, still naming the hex550 airframe."""
    path = tmp_path / "my-hex.toml"
    path.write_text('extends = "hex550"\nname = "my-hex"\n'
                    'drop = ["rotors.thrust_coeff_rev", "esc.map_rev", "esc.reversal_time_s"]\n'
                    '[esc]\nreversible = false\nmap_fwd = [6.48e-4, 0.427, 1075.0]\n'
                    + "".join(f"{k} = {v}\n" for k, v in esc.items()))
    return str(path)


def test_a_one_way_copy_of_hex550_is_not_flown_on_the_reversible_airframe(tmp_path):
    """The vehicle file says one-way ESCs; the airframe it names has 3D ESCs: refused by
    name, in the simulator and on the command line, unless the mismatch is asked for."""
    vehicle = load_vehicle(_oneway_copy(tmp_path))
    assert mismatches(load_airframe("hex550"), vehicle) == [
        "ESCs one-way in the vehicle file (esc.reversible = false), reversible on the airframe"]
    assert mismatches(load_airframe("hex550-oneway"), vehicle) == []
    with pytest.raises(ConfigError, match="vehicle my-hex does not describe airframe hex550: ESCs one-way"):
        simulate(load_scenario("mission-hover"), vehicle=vehicle)
    with pytest.raises(ConfigError, match="--airframe-mismatch-ok"):
        airframe_for(load_scenario("mission-hover"), load_vehicle("hex550-oneway").with_changes(airframe="hex550"))


def test_the_command_line_names_the_mismatch_and_flies_it_when_asked(tmp_path, capsys):
    from companion.cli import main as companion_main

    args = ["sim", "mission-hover", "--vehicle", "hex550-oneway", "--airframe", "hex550", "--in-process", "--no-log",
            "--quiet"]
    assert companion_main(args) == 2
    err = capsys.readouterr().err
    assert "vehicle hex550-oneway does not describe airframe hex550: ESCs one-way" in err and "Traceback" not in err
    out = tmp_path / "m.json"
    assert companion_main([*args, "--airframe-mismatch-ok", "--metrics", str(out)]) in (0, 3)
    assert out.exists()


@pytest.mark.parametrize("change, found", [
    (lambda a: a.positions.__setitem__((2, 0), a.positions[2, 0] + 0.02), "rotor 3 at (-0.238, 0.137) m in the vehicle "
                                                                         "file, (-0.218, 0.138) m on the airframe (0.020 m apart)"),
    (lambda a: a.spins.__setitem__(4, -1.0), "rotor 5 spins ccw in the vehicle file, cw on the airframe"),
    (lambda a: a.axes.__setitem__(0, [0.0, math.sin(0.1), -math.cos(0.1)]), "rotor 1 is tilted 5.7 deg on the airframe"),
])
def test_a_rotor_moved_reversed_or_tilted_on_the_airframe_is_named(change, found):
    import copy

    airframe = copy.deepcopy(load_airframe("hex550"))
    change(airframe)
    found_all = mismatches(airframe, load_vehicle("hex550"))
    assert len(found_all) == 1 and found_all[0].startswith(found), found_all


def test_a_rotor_within_a_centimetre_is_where_the_vehicle_file_says():
    """Measured with a ruler: 5 mm is the same place (POSITION_TOLERANCE_M)."""
    import copy

    airframe = copy.deepcopy(load_airframe("hex550"))
    airframe.positions[:, :2] += 0.005
    assert mismatches(airframe, load_vehicle("hex550")) == []


def test_hex550_oneway_flies_mission_hover_and_lands():
    """The shipped one-way hexrotor on its own airframe: it flies the hover as the 3D one
    does (1.6 cm RMS either way) and lands."""
    m = simulate(load_scenario("mission-hover"), vehicle=load_vehicle("hex550-oneway")).metrics
    assert m["landed"] and not m["crashed"] and not m.get("stop_reason"), m
    assert m["position_rms_m"] < 0.03


def _airframe_data() -> dict:
    rotors = [{"position_m": [0.2 * math.cos(a), 0.2 * math.sin(a), 0.0], "spin": s}
              for a, s in zip(np.radians([45, 135, 225, 315]), ("ccw", "cw", "ccw", "cw"))]
    return {"name": "t", "body": {"mass_kg": 1.0, "inertia_kg_m2": [0.01, 0.01, 0.02]},
            "propeller": {"thrust_coeff_fwd": 1e-5, "torque_coeff_fwd": 2e-7},
            "esc": {"reversible": False, "time_constant_s": 0.05, "pwm_min_us": 1000, "pwm_max_us": 2000,
                    "map_fwd": [5e-4, 0.5, 1075.0]},
            "rotor": rotors}
