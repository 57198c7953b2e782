"""Mission files (what the companion flies) and simulation scenarios (the world it is
flown in) are apart: a real flight refuses every simulation option and table, naming it."""

import pytest

from companion.cli import main as companion_main
from companion.config.mission import SIMULATION_ONLY, load_mission, parse_mission, shipped_missions
from companion.config.validated_toml import ConfigError
from sitl.scenario import SCENARIO_DIR, load_scenario, shipped_scenarios

QUICK = ("--timeout", "5", "--log", "/dev/null", "--tlog", "/dev/null")  # if a refusal ever breaks, the run gives up in seconds
HOVER = {"name": "m", "duration_s": 5.0, "trajectory": {"type": "hold", "position": [0.0, 0.0, -1.0]}}


@pytest.mark.parametrize("option, value", [("--fail-rotor", "3"), ("--fail-at", "2"), ("--position-noise", "0.001"),
                                           ("--seed", "4"), ("--airframe", "hex550")])
def test_companion_run_refuses_a_simulation_option_naming_it(capsys, option, value):
    assert companion_main(["run", option, value, "--fc", "udpout:127.0.0.1:9", "--mocap", "127.0.0.1:9", *QUICK]) == 2
    err = capsys.readouterr().err
    assert f"{option} is a simulation option" in err and "Traceback" not in err


def test_companion_run_names_the_simulation_option_before_missing_links(capsys):
    assert companion_main(["run", "--fail-rotor", "3", "--fail-at", "2", *QUICK]) == 2
    assert "--fail-rotor is a simulation option" in capsys.readouterr().err


@pytest.mark.parametrize("table", sorted(SIMULATION_ONLY))
def test_a_mission_file_with_a_simulation_table_is_refused_naming_it(tmp_path, capsys, table):
    path = tmp_path / "bad.toml"
    text = (load_mission("mission-hover").path).read_text()
    path.write_text(f"{table} = 1\n" + text if table in ("seed", "mission") else text + f"\n[{table}]\nx = 1\n")
    with pytest.raises(ConfigError, match=f"bad.toml: {table}: simulation only"):
        load_mission(path)
    assert companion_main(["run", "--mission", str(path), "--fc", "udpout:127.0.0.1:9", "--mocap", "127.0.0.1:9", *QUICK]) == 2
    assert f"{table}: simulation only" in capsys.readouterr().err


def test_a_scenario_file_given_as_a_mission_is_refused(capsys):
    assert companion_main(["run", "--mission", str(SCENARIO_DIR / "seed-ch3.toml"), "--fc", "udpout:127.0.0.1:9",
                           "--mocap", "127.0.0.1:9", *QUICK]) == 2
    err = capsys.readouterr().err
    assert "simulation only" in err and "Traceback" not in err


def test_every_shipped_scenario_names_a_shipped_mission_of_its_name():
    for name in shipped_scenarios():
        s = load_scenario(name)
        assert s.mission.name == name and name in shipped_missions()
        assert s.mission.path.parent.name == "missions"


def test_mission_fields_are_validated():
    with pytest.raises(ConfigError, match=r"phases\.start: unknown value 'sky'"):
        parse_mission({**HOVER, "phases": {"start": "sky"}}, "m.toml")
    with pytest.raises(ConfigError, match=r"phases\.ground_z_m: only for start = 'air'"):
        parse_mission({**HOVER, "phases": {"ground_z_m": 0.0}}, "m.toml")
    with pytest.raises(ConfigError, match="at or below the ground"):
        parse_mission({**HOVER, "trajectory": {"type": "hold", "position": [0.0, 0.0, 0.5]},
                       "phases": {"start": "air"}}, "m.toml")
    with pytest.raises(ConfigError, match=r"failure_handling\.recovery: unknown value"):
        parse_mission({**HOVER, "failure_handling": {"recovery": "pray"}}, "m.toml")


def test_a_mission_can_extend_another(tmp_path):
    path = tmp_path / "slow.toml"
    path.write_text('extends = "mission-hover"\nname = "slow"\n[phases]\ntakeoff_s = 6.0\n')
    m = load_mission(path)
    assert m.name == "slow" and m.phases.takeoff_s == 6.0 and m.phases.land_s == 3.0 and m.duration_s == 6.0


def test_a_scenario_without_a_mission_or_with_a_wrong_one_says_so(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('name = "s"\n[noise]\nposition_std_m = 0.0\n')
    with pytest.raises(ConfigError, match="s.toml: mission: missing"):
        load_scenario(path)
    path.write_text('name = "s"\nmission = "no-such-mission"\n')
    with pytest.raises(ConfigError, match="no such mission"):
        load_scenario(path)


def test_every_kind_of_file_names_the_misspelling_behind_a_missing_key(tmp_path):
    """Mission, scenario, airframe and campaign files: a misspelt required key is named."""
    from sitl.campaign import load_campaign
    from sitl.plant.airframe import AIRFRAME_DIR, load_airframe

    mission = tmp_path / "m.toml"
    mission.write_text((load_mission("mission-hover").path).read_text().replace("duration_s", "duraton_s", 1))
    with pytest.raises(ConfigError, match=r"m.toml: duration_s: missing; duraton_s is not a key \(a misspelling of duration_s\?\)"):
        load_mission(mission)
    scenario = tmp_path / "s.toml"
    scenario.write_text('nme = "s"\nmission = "mission-hover"\n')
    with pytest.raises(ConfigError, match=r"s.toml: name: missing; nme is not a key \(a misspelling of name\?\)"):
        load_scenario(scenario)
    airframe = tmp_path / "a.toml"
    airframe.write_text((AIRFRAME_DIR / "quad-x.toml").read_text().replace("torque_coeff_fwd", "torque_coef_fwd"))
    with pytest.raises(ConfigError, match=r"propeller.torque_coeff_fwd: missing; propeller.torque_coef_fwd is not a key"):
        load_airframe(airframe)
    campaign = tmp_path / "c.toml"
    campaign.write_text('nam = "c"\n')
    with pytest.raises(ConfigError, match=r"c.toml: name: missing; nam is not a key \(a misspelling of name\?\)"):
        load_campaign(str(campaign))
