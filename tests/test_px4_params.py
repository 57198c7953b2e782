"""PX4 parameters from the vehicle file (`companion px4-params`) and the `.params` format."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.cli import main as companion_main
from companion.config.px4_params import INT32, REAL32, format_params, parse_params, read_params, vehicle_params
from companion.config.validated_toml import ConfigError
from companion.config.vehicle import load_vehicle
from sitl.plant.airframe import load_airframe


def by_name(vehicle, **kw) -> dict:
    return {p.name: p for p in vehicle_params(vehicle, **kw)}


def extending(tmp_path, base: str, px4: str, name: str = "v"):
    path = tmp_path / f"{name}.toml"
    path.write_text(f'extends = "{base}"\nname = "{name}"\n\n[px4]\n{px4}\n')
    return path


def test_round_trip_through_the_params_file():
    params = vehicle_params(load_vehicle("hex550"), arm_without_rc=True)
    text = format_params(params, vehicle_id=1, header=["hex550"])
    back = parse_params(text)
    assert list(back) == [p.name for p in params]
    for p in params:
        e = back[p.name]
        assert (e.vehicle_id, e.component_id, e.type) == (1, 1, p.type)
        assert e.value == pytest.approx(p.value, rel=1e-9) and type(e.value) is (int if p.type == INT32 else float)
    # every parameter line has its reason in the comment just above it
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if not line.startswith("#"):
            name = line.split("\t")[2]
            assert lines[i - 1].startswith(f"# {name}: ") and len(lines[i - 1]) > len(name) + 10


def test_a_value_for_each_reason_hex550_reversible():
    p = by_name(load_vehicle("hex550"))
    expect = {
        "CA_AIRFRAME": 0, "CA_ROTOR_COUNT": 6, "CA_R_REV": 0b111111, "THR_MDL_FAC": 0.0,
        "UXRCE_DDS_CFG": 102, "SER_TEL2_BAUD": 921600, "UXRCE_DDS_DOM_ID": 0, "MAV_1_CONFIG": 0, "UXRCE_DDS_PTCFG": 1,
        "EKF2_EV_CTRL": 1 | 2 | 8, "EKF2_HGT_REF": 3, "COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 5,
        "MAV_SYS_ID": 1, "COM_ARM_WO_GPS": 1,
    }
    for name, value in expect.items():
        assert p[name].value == pytest.approx(value), name
    for j in range(1, 7):  # 3D ESCs: full reverse .. full forward, stopped at the centre
        assert [p[f"PWM_MAIN_{k}{j}"].value for k in ("FUNC", "MIN", "MAX", "DIS", "FAIL")] == [100 + j, 1000, 2000,
                                                                                                1500, 1500]
    assert "COM_RC_IN_MODE" not in p  # arming without RC only when asked
    rc = by_name(load_vehicle("hex550"), arm_without_rc=True)
    assert rc["COM_RC_IN_MODE"].value == 4 and rc["COM_RCL_EXCEPT"].value & 4
    assert all(q.type == INT32 for q in p.values() if q.name.startswith(("PWM_MAIN", "CA_R_REV", "UXRCE")))
    assert all(q.type == REAL32 for q in p.values() if q.name.startswith("CA_ROTOR") and q.name != "CA_ROTOR_COUNT")


def test_unidirectional_quad_has_no_reversible_bits_and_a_disarmed_pulse_below_min():
    p = by_name(load_vehicle("quad-x"))
    assert p["CA_ROTOR_COUNT"].value == 4 and p["CA_R_REV"].value == 0
    assert p["PWM_MAIN_DIS1"].value == 1000 and p["PWM_MAIN_MIN1"].value == 1000
    assert "CA_ROTOR4_PX" not in p and "PWM_MAIN_FUNC5" not in p


@pytest.mark.parametrize("name", ["hex550", "quad-x", "octo-x"])
def test_rotor_geometry_and_spin_match_the_airframe_as_built_and_give_the_vehicle_mixer(name):
    """Positions FRD and KM > 0 for CCW, checked against the simulated airframe (written
    independently, spins by name) and, through PX4's own effectiveness formula
    (moment per newton = p x a - KM a, a = (0, 0, -1)), against the vehicle's mixer."""
    vehicle, airframe = load_vehicle(name), load_airframe(name)
    p = by_name(vehicle)
    n = vehicle.n_rotors
    assert p["CA_ROTOR_COUNT"].value == n == airframe.n_rotors
    pos = np.array([[p[f"CA_ROTOR{j}_P{axis}"].value for axis in "XYZ"] for j in range(n)])
    km = np.array([p[f"CA_ROTOR{j}_KM"].value for j in range(n)])
    np.testing.assert_allclose(pos, airframe.positions, atol=1e-5)
    assert np.array_equal(np.sign(km), airframe.spins)  # +1 = ccw seen from above
    axis = np.array([0.0, 0.0, -1.0])
    moments = np.cross(pos, axis) - km[:, None] * axis
    np.testing.assert_allclose(moments.T, vehicle.mixer[1:], atol=1e-6)


def test_px4_table_values_reach_the_parameters(tmp_path):
    v = load_vehicle(extending(tmp_path, "hex550", 'pwm_min_us = 1100\npwm_max_us = 1900\noffboard_loss_action = "land"\n'
                                                   'offboard_loss_timeout_s = 0.3\nsys_id = 7\ndds_port = "TELEM1"\n'
                                                   'vision_yaw = false\nvision_delay_ms = 12'))
    p = by_name(v)
    assert (p["PWM_MAIN_MIN3"].value, p["PWM_MAIN_MAX3"].value, p["PWM_MAIN_DIS3"].value) == (1100, 1900, 1500)
    assert p["COM_OBL_RC_ACT"].value == 4 and p["COM_OF_LOSS_T"].value == pytest.approx(0.3)
    assert p["MAV_SYS_ID"].value == 7 and p["UXRCE_DDS_CFG"].value == 101 and "SER_TEL1_BAUD" in p
    assert p["MAV_0_CONFIG"].value == 0 and "MAV_1_CONFIG" not in p
    assert p["EKF2_EV_CTRL"].value == 3 and p["EKF2_EV_DELAY"].value == pytest.approx(12.0)


@pytest.mark.parametrize(("px4", "field", "words"), [
    ('offboard_loss_action = "lnd"', "px4.offboard_loss_action", "did you mean 'land'"),
    ("pwm_max_us = 900", "px4.pwm_max_us", "must exceed pwm_min_us"),
    ("sysid = 2", "px4.sysid", "did you mean 'sys_id'"),
    ("disarmed_us = 900", "px4.disarmed_us", "3D ESC stops at the centre"),
    ('dds_port = "TELEM9"', "px4.dds_port", "TELEM2"),
    ("offboard_loss_timeout_s = 0", "px4.offboard_loss_timeout_s", ">= 0.01"),
])
def test_a_wrong_px4_field_is_named(tmp_path, px4, field, words):
    with pytest.raises(ConfigError) as err:
        load_vehicle(extending(tmp_path, "hex550", px4))
    assert f"v.toml: {field}:" in str(err.value) and words in str(err.value)


def test_the_command_writes_the_file_and_names_a_wrong_field(tmp_path, capsys):
    out = tmp_path / "hex550.params"
    assert companion_main(["px4-params", "hex550", "-o", str(out)]) == 0
    params = read_params(out)
    assert params["CA_R_REV"].value == 63 and params["PWM_MAIN_MAX6"].value == 2000
    bad = extending(tmp_path, "quad-x", "disarmed_us = 1200", name="bad")
    assert companion_main(["px4-params", str(bad), "-o", str(tmp_path / "bad.params")]) == 2
    assert "bad.toml: px4.disarmed_us: must not exceed pwm_min_us" in capsys.readouterr().err
    assert not (tmp_path / "bad.params").exists()


@pytest.mark.parametrize(("line", "words"), [
    ("1\t1\tCA_R_REV\t63", "line 2: expected 5 fields"),
    ("1\t1\tCA_R_REV\t63\t3", "type 3 is not INT32"),
    ("1\t1\tCA_R_REV\t6.5\t6", "not a INT32"),
    ("1\t1\tCOM_OF_LOSS_T\tnan\t9", "must be finite"),
    ("1\t1\tTHIS_NAME_IS_TOO_LONG\t1\t6", "1-16 letters"),
    ("1\t1\tMAV_SYS_ID\t2\t6", "MAV_SYS_ID given twice (first on line 1)"),
])
def test_a_wrong_params_line_is_named(line, words):
    with pytest.raises(ConfigError) as err:
        parse_params("1\t1\tMAV_SYS_ID\t1\t6\n" + line + "\n", source="x.params")
    assert str(err.value).startswith("x.params: line 2") and words in str(err.value)


def test_qgc_space_separated_and_comment_lines_are_read():
    back = parse_params("# saved by QGC\n\n1 1 COM_OF_LOSS_T 1.000000000000000000 9\n1 1 CA_R_REV 0 6\n")
    assert back["COM_OF_LOSS_T"].value == 1.0 and back["CA_R_REV"].value == 0
    assert math.isclose(back["COM_OF_LOSS_T"].value, 1.0)
