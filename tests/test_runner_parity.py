"""The in-process runner flies what the two-process MAVLink run flies (issue 11): the same
scenario and seed give the same tracking error, with the scenario's motion-capture latency
and losses applied in both, and an airborne scenario ends on its own over MAVLink."""

import json
import re
from pathlib import Path

import pytest

from companion.cli import main as companion_main
from sitl.inprocess import simulate
from sitl.scenario import SCENARIO_DIR, load_scenario

# Wall-clock flights (real time, or lockstep with a 250 ms answer timeout): one xdist worker
# runs them one after another, so no two of them compete for the cores (pyproject: -n 2).
pytestmark = pytest.mark.xdist_group("wall_clock")

MOCAP = "[mocap]\nrate_hz = 100.0\nlatency_s = 0.012\nloss_probability = 0.03\n"


def with_mocap(tmp_path: Path, name: str) -> Path:
    """The shipped scenario with 12 ms of mocap latency and 3 % of frames lost."""
    text = (SCENARIO_DIR / f"{name}.toml").read_text()
    text = re.sub(r"\[mocap\]\n(?:[a-z_]+ = .*\n)*", "", text)
    path = tmp_path / f"{name}-lossy.toml"
    path.write_text(text.replace(f'name = "{name}"', f'name = "{name}-lossy"') + "\n" + MOCAP)
    return path


@pytest.mark.parametrize("name", ["seed-ch3"])  # mission-ch3 (which has latency and losses): test_flight_mavlink
def test_in_process_and_lockstep_mavlink_agree_within_2_percent(tmp_path, name):
    path = with_mocap(tmp_path, name)
    scenario = load_scenario(path)
    assert scenario.mocap.latency_s == 0.012 and scenario.mocap.loss_probability == 0.03
    seed = 4
    metrics = tmp_path / "m.json"
    code = companion_main(["sim", str(path), "--seed", str(seed), "--log", str(tmp_path / "f.mcap"),
                           "--metrics", str(metrics), "--quiet", "--timeout", "300"])
    over_mavlink = json.loads(metrics.read_text())
    in_process = simulate(scenario, seed=seed).metrics
    assert code == 0 and over_mavlink["landed"] and in_process["landed"]  # both end on the ground, on their own
    assert over_mavlink["watchdog_events"] == 0 and over_mavlink["link_rx_errors"] == 0
    assert abs(over_mavlink["position_rms_m"] / in_process["position_rms_m"] - 1) < 0.02
    # the losses were applied: the SITL lost frames and the companion counted the gaps
    assert over_mavlink["mocap_lost"] > 0


def deck_variation(tmp_path: Path) -> Path:
    """Not a shipped scenario: the seed's deck landing from another start, over a slower deck."""
    text = (SCENARIO_DIR / "land-moving-deck.toml").read_text()
    text = text.replace('name = "land-moving-deck"', 'name = "land-moving-deck-variation"')
    text = text.replace("position = [-10.0, 1.0, -5.0]", "position = [-7.0, 3.0, -4.0]")
    text = text.replace("velocity_m_s = [1.0, 0.0]", "velocity_m_s = [0.8, 0.0]")
    assert "[-7.0, 3.0, -4.0]" in text and "[0.8, 0.0]" in text
    path = tmp_path / "land-moving-deck-variation.toml"
    path.write_text(text)
    return path


def test_a_deck_landing_in_process_and_over_mavlink_agree_within_2_percent(tmp_path):
    """The deck landing's own figures (it is not scored on a track) from the two runners:
    the in-process metrics from the simulator's session, the two-process ones from the
    flight log (`companion.review.metrics`), the crash rule the same function in both."""
    path = deck_variation(tmp_path)
    scenario = load_scenario(path)
    seed = 2
    metrics = tmp_path / "m.json"
    code = companion_main(["sim", str(path), "--seed", str(seed), "--log", str(tmp_path / "f.mcap"),
                           "--metrics", str(metrics), "--quiet", "--timeout", "300"])
    over_mavlink = json.loads(metrics.read_text())
    in_process = simulate(scenario, seed=seed).metrics
    assert code == 0 and over_mavlink["watchdog_events"] == 0
    for m in (over_mavlink, in_process):
        assert m["landed_on_deck"] and m["deck_ok"] and not m["crashed"] and not m["touched_ground"]
    for key in ("deck_touchdown_time_s", "duration_s"):
        assert abs(over_mavlink[key] / in_process[key] - 1) < 0.02, (key, over_mavlink[key], in_process[key])
    assert abs(over_mavlink["touchdown_offset_m"] - in_process["touchdown_offset_m"]) < 0.02  # (m, of a few cm)
