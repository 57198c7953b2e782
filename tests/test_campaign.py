"""Campaigns run flights in parallel and summarise them."""

import json

from companion.cli import main as companion_main


def test_tiny_campaign_runs_on_two_processes_and_summarises(tmp_path, capsys):
    spec = tmp_path / "tiny.toml"
    spec.write_text('name = "tiny"\nscenarios = ["seed-ch2"]\nrotors = [0, 3]\nfailure_times_s = [10.0]\n'
                    'seeds = [1]\nposition_noise_m = [1.0e-4]\nduration_s = 14.0\nbaseline = false\n')
    out = tmp_path / "res"
    assert companion_main(["campaign", str(spec), "--jobs", "2", "--out", str(out), "--quiet"]) == 0
    rows = json.loads(out.with_suffix(".json").read_text())
    assert [r["rotor"] for r in rows] == [0, 3]
    assert rows[0]["false_alarms"] == 0 and rows[1]["isolated_rotor"] == 3 and rows[1]["recovered"]
    summary = json.loads((tmp_path / "res-summary.json").read_text())
    assert summary[0]["runs"] == 2 and summary[0]["detected"] == 1 and summary[0]["recovered"] == 1
    assert "recovered" in capsys.readouterr().out
    assert out.with_suffix(".csv").read_text().count("\n") == 3


def test_campaign_vehicle_axis_skips_rotors_an_airframe_does_not_have(tmp_path):
    from sitl.campaign import load_campaign

    spec = tmp_path / "v.toml"
    spec.write_text('name = "v"\nvehicles = ["quad-x", "octo-x"]\nscenarios = ["hover"]\n'
                    'rotors = [1, 2, 3, 4, 5, 6, 7, 8]\nfailure_times_s = [8.0]\n')
    runs = load_campaign(str(spec)).runs
    assert sorted(r.rotor for r in runs if r.vehicle == "quad-x") == [1, 2, 3, 4]
    assert sorted(r.rotor for r in runs if r.vehicle == "octo-x") == list(range(1, 9))
    plain = tmp_path / "p.toml"
    plain.write_text('name = "p"\nscenarios = ["hover"]\nrotors = [4]\n')
    assert [r.vehicle for r in load_campaign(str(plain)).runs] == [None]


def test_campaign_rows_and_summary_are_strict_json_when_a_metric_is_nan(tmp_path):
    """A rotor lost in the take-off leaves no track phase to score (NaN): null in both files."""
    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")

    spec = tmp_path / "nan.toml"
    spec.write_text('name = "nan"\nscenarios = ["mission-hover"]\nrotors = [1]\nfailure_times_s = [1.5]\nbaseline = false\n')
    out = tmp_path / "res"
    companion_main(["campaign", str(spec), "--jobs", "1", "--out", str(out), "--quiet"])
    rows = json.loads(out.with_suffix(".json").read_text(), parse_constant=refuse)
    assert rows[0]["position_rms_m"] is None
    json.loads((tmp_path / "res-summary.json").read_text(), parse_constant=refuse)
