"""Real-time flights as each link flies them (issue 29): the SITL (`sitl serve --realtime`)
and the companion (`companion run`) as two processes on the wall clock, through
`companion sim --realtime`, for MAVLink alone, DDS alone and the split link (motors over
DDS, attitude from MAVLink), on scenarios that are not shipped (another seed and hover
height, written to tmp_path).

Each fails on a false alarm (the failure detector fired, and no rotor failed), on a median
tick period more than 10 % off the mission's, and on a position error more than 20 % (and
1 mm) above the same flight's in lockstep (in-process, which the lockstep two-process flights equal
within 2 %: test_flight_mavlink, test_flight_dds). The period is measured on the flight
controller's sample clock (the sample times of consecutive ticks in the flight log), not
on the wall clock: a loaded machine delays the ticks but does not change it.

Each link fails a way of its own when a tick is not one attitude sample: the MAVLink link
ticked on ATTITUDE and ATTITUDE_QUATERNION both (2 ms / 8 ms periods and a false alarm
with the split link), and DDS kept one sample of vehicle_attitude, so two that came before
a drain were one tick (20-30 ms periods, and the stale-attitude watchdog stopped the flight).
"""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from companion.cli import main as companion_main
from sitl.inprocess import simulate
from sitl.scenario import load_scenario
from test_sitl_harness import messages

pytestmark = pytest.mark.xdist_group("wall_clock")

ROOT = Path(__file__).parents[1]


def hover_variant(tmp_path: Path, rate_hz: int, seed: int, height_m: float, start: str = "ground") -> Path:
    """mission-hover shortened (4 s held), at `height_m`, at `rate_hz`, from the ground or
    the air, under seed `seed`: the scenario's path."""
    mission = (ROOT / "companion/missions/mission-hover.toml").read_text()
    mission = (mission.replace('name = "mission-hover"', 'name = "hover-rt"').replace("duration_s = 6.0", "duration_s = 4.0")
               .replace("position = [0.0, 0.0, -1.0]", f"position = [0.0, 0.0, {-height_m}]"))
    if start == "air":
        mission = mission.replace('start = "ground"\ntakeoff_s = 3.0', 'start = "air"\nground_z_m = 0.0')
    assert f"{-height_m}" in mission and (start == "ground" or 'start = "air"' in mission)
    (tmp_path / "hover-rt.toml").write_text(mission + f"\n[control]\nrate_hz = {rate_hz}\n")
    scenario = (ROOT / "sitl/scenarios/mission-hover.toml").read_text()
    scenario = (scenario.replace('name = "mission-hover"', 'name = "hover-rt"')
                .replace('mission = "mission-hover"', f'mission = "{tmp_path / "hover-rt.toml"}"')
                .replace("seed = 1", f"seed = {seed}"))
    path = tmp_path / "hover-rt-scenario.toml"
    path.write_text(scenario)
    return path


def fly_realtime_and_check(tmp_path: Path, scenario: Path, link: str, rate_hz: int) -> dict:
    log, out = tmp_path / "flight.mcap", tmp_path / "m.json"
    code = companion_main(["sim", str(scenario), "--link", link, "--realtime", "--log", str(log), "--metrics", str(out),
                           "--quiet", "--timeout", "120"])
    load = os.getloadavg()[0]
    m = json.loads(out.read_text())
    ref = simulate(load_scenario(scenario)).metrics
    detected = [(round(d["t"], 3), d["kind"]) for _, _, d in messages(log, "/event")
                if d["kind"] in ("failure_detected", "rotor_isolated")]
    ticks = np.array([d["t"] for _, _, d in messages(log, "/timing")])  # sample times of the ticks (FC clock)
    period = float(np.median(np.diff(ticks)))
    figures = (f"{link} at {rate_hz} Hz: median tick period {1e3 * period:.2f} ms, detector {detected[:2] or 'quiet'}, "
               f"{100 * m['position_rms_m']:.2f} cm RMS (lockstep {100 * ref['position_rms_m']:.2f} cm), exit {code}, "
               f"stop reason {m.get('stop_reason')!r}; load average {load:.1f} on {os.cpu_count()} cores")
    assert abs(period * rate_hz - 1) <= 0.1, figures
    assert not detected and not m.get("false_alarms"), "false alarm (no rotor failed): " + figures
    assert code == 0 and m["landed"] and not m["crashed"] and ref["landed"], figures
    assert m["pacing"] == "real time"
    # no worse than lockstep by 20 % (and 1 mm: a hover's error is a few millimetres). One-sided:
    # the from-air MAVLink hover scores 0.21-0.25 cm in real time against 0.34 cm in lockstep on
    # every run so far (not yet explained); flying better in real time is no fault of the link
    assert np.isfinite(m["position_rms_m"]) and m["position_rms_m"] <= 1.2 * ref["position_rms_m"] + 1e-3, figures
    return m


def test_mavlink_alone_in_real_time_at_200_hz_from_the_air_is_scored_and_ticks_once_per_sample(tmp_path):
    """From the air, so the real-time phase records (stamped on the extrapolated clock
    before control) are the case that went unscored: the track phase is scored."""
    m = fly_realtime_and_check(tmp_path, hover_variant(tmp_path, 200, seed=11, height_m=1.2, start="air"), "mavlink", 200)
    assert m["transport"] == "udp" and np.isfinite(m["position_rms_m"])


def test_dds_alone_in_real_time_at_100_hz_ticks_once_per_sample(tmp_path):
    """DDS alone flies at 100 Hz at most (PX4's client cap: `DdsFcLink.stream_requests` refuses more)."""
    m = fly_realtime_and_check(tmp_path, hover_variant(tmp_path, 100, seed=23, height_m=1.4), "dds", 100)
    assert m["transport"] == "dds"


def test_split_link_in_real_time_at_200_hz_ticks_once_per_attitude_sample(tmp_path):
    """Attitude from MAVLink at 200 Hz beside the ATTITUDE_QUATERNION PX4 keeps streaming
    (here the 100 Hz stream its DDS vehicle_attitude is rendered from), motors over DDS."""
    m = fly_realtime_and_check(tmp_path, hover_variant(tmp_path, 200, seed=5, height_m=1.3), "dds+mavlink", 200)
    assert m["transport"] == "dds+mavlink"
