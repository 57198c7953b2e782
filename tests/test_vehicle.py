"""Vehicle files: shipped ones load with the seed's numbers; bad ones name field and reason."""

import tomllib

import numpy as np
import pytest

from companion.config.validated_toml import ConfigError
from companion.config.vehicle import VEHICLE_DIR, load_vehicle, parse_vehicle, shipped_vehicles


def seed_data() -> dict:
    with open(VEHICLE_DIR / "hex550.toml", "rb") as fh:
        return tomllib.load(fh)


def test_shipped_vehicles_load():
    assert {"hex550", "quad-x", "octo-x"} <= set(shipped_vehicles())
    for name in shipped_vehicles():
        v = load_vehicle(name)
        assert v.mixer.shape == (4, v.n_rotors)


def test_hex550_carries_the_seed_parameters():
    v = load_vehicle("hex550")
    assert v.mass_kg == 1.824
    np.testing.assert_allclose(v.inertia, [0.0228, 0.0241, 0.0446])
    assert (v.arm_length_m, v.drag_ratio_m) == (0.275, 0.1)
    assert v.thrust_coeff_fwd == 1.8182e-5 and v.thrust_coeff_rev == pytest.approx(1.8182e-5 / 5, rel=1e-3)
    assert v.esc.time_constant_s == 0.059 and v.esc.reversible
    assert v.control.beta == (40.0, 20.0) and v.control.gamma == (2.0, 1.5) and v.control.rate_hz == 100
    assert v.observer.rotation.eps == 0.025 and v.observer.rotation.alpha == (3.0, 3.0, 0.6)
    # docs/equations.md §2.6: hover needs about 2.98 N a rotor, 405 rad/s, about 1670 us
    assert v.hover_force_n == pytest.approx(2.98, abs=0.01)
    assert v.hover_speed_rad_s == pytest.approx(405, abs=1)
    assert v.esc.pwm(np.array([v.hover_speed_rad_s]))[0] == pytest.approx(1670, abs=2)
    # docs/equations.md §2.4: PWM 2000 is about +910 rad/s, 1000 about -948 rad/s
    assert v.esc.max_speed == pytest.approx(910, abs=2)
    assert v.esc.max_reverse_speed == pytest.approx(-948, abs=2)


def test_found_by_path_too(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_bytes((VEHICLE_DIR / "quad-x.toml").read_bytes())
    assert load_vehicle(str(path)).name == "quad-x"


def test_extends_merges_tables_over_the_base(tmp_path):
    v = load_vehicle("hex550-tuned")
    assert v.mass_kg == 1.824 and v.observer.translation.alpha == (4.0, 6.0, 4.0, 1.0) and v.control.thrust_trim_s == 0.5
    assert v.observer.rotation.eps == 0.05
    loop = tmp_path / "a.toml"
    loop.write_text('extends = "a.toml"\nname = "a"\n')
    with pytest.raises(ConfigError, match="cycle"):
        load_vehicle(str(loop))


def _broken(mutate) -> str:
    data = seed_data()
    mutate(data)
    with pytest.raises(ConfigError) as err:
        parse_vehicle(data, source="broken.toml")
    return str(err.value)


@pytest.mark.parametrize(
    "mutate, expected",
    [
        (lambda d: d["body"].pop("mass_kg"), "broken.toml: body.mass_kg: missing"),
        (lambda d: d["body"].update(mass_kg="heavy"), "body.mass_kg: expected a number, got string 'heavy'"),
        (lambda d: d["body"].update(mass_kg=-1.0), "body.mass_kg: must be > 0, got -1"),
        (lambda d: d["body"].update(inertia_kg_m2=[0.02, 0.02]), "body.inertia_kg_m2: expected 3 numbers, got 2"),
        (lambda d: d["observer"].update(alpha=[3.0, -3.0, 0.6]), "observer.alpha[1]: must be > 0, got -3"),
        (lambda d: d["observer"].update(alpha=[1.0, 1.0, 5.0]), "observer.alpha: s^3 + ... with coefficients [1.0, 1.0, 5.0] is not Hurwitz"),
        (lambda d: d["rotors"].update(layout="hexa"), "rotors.layout: unknown value 'hexa' (did you mean 'hex-x'?)"),
        (lambda d: d["rotors"].update(arm_lenght_m=0.3), "rotors.arm_lenght_m: unknown key (did you mean 'arm_length_m'?)"),
        (lambda d: d["esc"].update(reversible="yes"), "esc.reversible: expected true or false"),
        (lambda d: d["esc"].update(map_fwd=[3e-4, -0.5, 1528.0]), "esc.map_fwd: pulse width must increase with speed"),
        (lambda d: d["esc"].update(pwm_max_us=900), "esc.pwm_max_us: must exceed pwm_min_us (1000), got 900"),
        (lambda d: d["esc"].update(pwm_max_us=1200), "esc.map_fwd"),
        (lambda d: d["rotors"].pop("thrust_coeff_rev"), "rotors.thrust_coeff_rev: missing (required when esc.reversible = true)"),
        (lambda d: d["body"].update(mass_kg=10.0), "cannot hover"),
        (lambda d: d["rotors"].update(layout="custom"), "rotors.angles_deg: missing"),
    ],
)
def test_bad_vehicle_names_field_and_reason(mutate, expected):
    assert expected in _broken(mutate)


def test_custom_layout_reproduces_preset():
    data = seed_data()
    data["rotors"].update(layout="custom", angles_deg=[30, 90, 150, 210, 270, 330], yaw_signs=[1, -1, 1, -1, 1, -1])
    custom = parse_vehicle(data)
    np.testing.assert_allclose(custom.mixer, load_vehicle("hex550").mixer, atol=1e-12)


def test_custom_layout_rejects_bad_sign_and_rank():
    data = seed_data()
    data["rotors"].update(layout="custom", angles_deg=[0, 90, 180, 270], yaw_signs=[1, 1, 1, 1])
    with pytest.raises(ConfigError, match="rank < 4"):
        parse_vehicle(data)
    data["rotors"].update(yaw_signs=[1, 2, 1, -1])
    with pytest.raises(ConfigError, match=r"rotors.yaw_signs: each yaw sign must be \+1 or -1"):
        parse_vehicle(data)


def test_not_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        load_vehicle(str(bad))
    with pytest.raises(ConfigError, match="no such vehicle.*did you mean 'hex550'"):
        load_vehicle("hex55")


def _renamed(table: dict, old: str, new: str) -> None:
    table[new] = table.pop(old)


@pytest.mark.parametrize("mutate, expected", [
    (lambda d: _renamed(d["body"], "mass_kg", "mas_kg"),
     "broken.toml: body.mass_kg: missing; body.mas_kg is not a key (a misspelling of mass_kg?)"),
    (lambda d: _renamed(d["observer"]["saturation"], "velocity_m_s", "velocity_ms"),
     "observer.saturation.velocity_m_s: missing; observer.saturation.velocity_ms is not a key"),
    (lambda d: _renamed(d, "body", "bdy"), "broken.toml: body: missing; bdy is not a key (a misspelling of body?)"),
])
def test_a_misspelt_required_key_is_named_beside_the_missing_one(mutate, expected):
    assert _broken(mutate) == expected if expected.startswith("broken.toml") else expected in _broken(mutate)


@pytest.mark.parametrize("table, missing, present", [
    ("esc", "pwm_min_us", "pwm_max_us"), ("rotors", "thrust_coeff_fwd", "thrust_coeff_rev")])
def test_a_missing_key_is_never_blamed_on_a_real_key_of_close_spelling(table, missing, present):
    """pwm_max_us is read by the parser: it is no misspelling of pwm_min_us."""
    message = _broken(lambda d: d[table].pop(missing))
    assert message == f"broken.toml: {table}.{missing}: missing" and present not in message


def _file(tmp_path, text: str) -> str:
    path = tmp_path / "v.toml"
    path.write_text(text)
    return str(path)


def test_drop_removes_inherited_keys_so_a_one_way_copy_of_hex550_loads(tmp_path):
    """Without `drop`, hex550's reverse map cannot be left out of a one-way copy."""
    oneway = 'extends = "hex550"\nname = "v"\n[esc]\nreversible = false\nmap_fwd = [6.48e-4, 0.427, 1075.0]\n'
    with pytest.raises(ConfigError, match=r"esc.map_rev: only for a reversible ESC"):
        load_vehicle(_file(tmp_path, oneway))
    v = load_vehicle(_file(tmp_path, 'drop = ["rotors.thrust_coeff_rev", "esc.map_rev", "esc.reversal_time_s"]\n' + oneway))
    assert not v.esc.reversible and v.thrust_coeff_rev == 0.0 and v.esc.reversal_time_s == 0.0
    assert v.mass_kg == load_vehicle("hex550").mass_kg  # the rest inherited
    shipped = load_vehicle("hex550-oneway")
    assert not shipped.esc.reversible and shipped.esc.map_fwd.tolist() == v.esc.map_fwd.tolist()


def test_drop_takes_a_whole_table_and_the_file_may_give_it_again(tmp_path):
    v = load_vehicle(_file(tmp_path, 'extends = "hex550-tuned"\nname = "v"\ndrop = ["observer.translation"]\n'))
    base = load_vehicle("hex550")
    assert v.observer.translation.alpha == base.observer.translation.alpha  # the tuned block gone: the observer's own
    assert load_vehicle("hex550-tuned").observer.translation.alpha != base.observer.translation.alpha


@pytest.mark.parametrize("text, message", [
    ('extends = "hex550"\nname = "v"\ndrop = ["esc.map_reverse"]\n',
     "v.toml: drop: 'esc.map_reverse' is not in the base 'hex550' (did you mean 'esc.map_rev'?)"),
    ('extends = "hex550"\nname = "v"\ndrop = "esc.map_rev"\n', "v.toml: drop: expected an array of dotted key names"),
    ('name = "v"\ndrop = ["esc.map_rev"]\n', "v.toml: drop: only with extends"),
])
def test_a_wrong_drop_is_named(tmp_path, text, message):
    with pytest.raises(ConfigError) as err:
        load_vehicle(_file(tmp_path, text))
    assert str(err.value).startswith(message)
