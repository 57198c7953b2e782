"""Closed loop in-process on the seed hexrotor and the other airframes (issue 2's floors).

100 Hz control, 1 kHz RK4 plant with the realistic ESC, 0.1 mm / 0.1 deg noise.
"""

import json

import numpy as np
import pytest
from mcap.reader import make_reader

from companion.cli import main as companion_main
from companion.config.mission import ObserverOptions, parse_mission
from companion.config.vehicle import load_vehicle
from sitl.inprocess import simulate
from sitl.scenario import Mismatch, load_scenario, parse_scenario


def step_scenario(duration_s: float):
    """Hold 0.5 m to the east of where the vehicle hovers (y step), from the air."""
    mission = parse_mission({"name": "step", "duration_s": duration_s, "phases": {"start": "air"},
                             "trajectory": {"type": "hold", "position": [0.0, 0.5, -1.0]}})
    return parse_scenario({"name": "step", "mission": mission, "start": {"position": [0.0, 0.0, -1.0]}})


def rms(name, vehicle="hex550", **overrides):
    s = load_scenario(name)
    if overrides:
        s = s.with_overrides(**overrides)
    m = simulate(s, vehicle=load_vehicle(vehicle)).metrics
    assert not m["crashed"]
    return m["position_rms_m"]


def test_seed_hexrotor_hover_within_2cm():
    assert rms("hover") < 0.02


def test_seed_hexrotor_chapter2_disturbances_within_12cm():
    assert rms("seed-ch2") < 0.12


def test_seed_hexrotor_chapter3_disturbances_within_45cm_and_estimates_matter():
    with_estimates = rms("seed-ch3")
    s = load_scenario("seed-ch3")
    zeroed = simulate(s.with_mission(observer=ObserverOptions(estimates_in_control=False)), stop_on_crash=False).metrics
    assert with_estimates < 0.45
    assert zeroed["position_rms_m"] > 3 * with_estimates


def test_model_mismatch_chapter2_within_20cm():
    assert rms("seed-ch2", mismatch=Mismatch(mass=1.15, inertia=1.2, thrust_coeff=0.9, esc_time_constant=1.3)) < 0.20


def test_tuned_hexrotor_tracks_chapter2_within_5cm():
    assert rms("seed-ch2", vehicle="hex550-tuned") < 0.05


@pytest.mark.parametrize("vehicle", ["quad-x", "octo-x"])
def test_other_airframes_hover_and_track_chapter2(vehicle):
    assert rms("hover", vehicle=vehicle) < 0.02
    assert rms("seed-ch2", vehicle=vehicle) < 0.05


def test_lateral_step_with_the_derived_phi_sign():
    r = simulate(step_scenario(10.0))
    end = r.series["t"] < 10.0  # before the landing
    assert np.linalg.norm(r.series["position"][end][-1] - [0.0, 0.5, -1.0]) < 0.01


def _dominant(signal, dt):
    x = signal - signal.mean()
    spectrum = np.abs(np.fft.rfft(x))
    freqs = np.fft.rfftfreq(len(x), dt)
    return freqs[1 + np.argmax(spectrum[1:])], float(np.sqrt(np.mean(x ** 2)))


def test_remark_2_1_observer_fed_commands_oscillates():
    """Fed the commanded speeds instead of the modelled ones, the roll disturbance estimate
    oscillates at a couple of hertz with tens of rad/s^2 (0.5 m lateral step)."""
    s = step_scenario(20.0)
    out = {}
    for model in (True, False):
        r = simulate(s.with_mission(observer=ObserverOptions(actuator_model=model)), stop_on_crash=False)
        t = r.series["t"]
        out[model] = _dominant(r.series["varsigma_xi"][(t > 2.0) & (t < 20.0), 0], 0.01)
    freq, amp = out[False]
    assert 1.5 < freq < 3.5 and amp > 10.0
    assert out[True][1] < amp / 10


def test_runs_are_deterministic_and_seed_matters():
    s = load_scenario("seed-ch2")
    a, b = simulate(s).metrics, simulate(s).metrics
    c = simulate(s, seed=7).metrics
    assert a["position_rms_m"] == b["position_rms_m"]
    assert c["position_rms_m"] != a["position_rms_m"]


def test_sim_command_writes_metrics(tmp_path, capsys):
    out, log = tmp_path / "m.json", tmp_path / "f.mcap"
    assert companion_main(["sim", "hover", "--in-process", "--metrics", str(out), "--seed", "3", "--vehicle", "quad-x",
                           "--log", str(log)]) == 0
    m = json.loads(out.read_text())
    for key in ("position_rms_m", "position_max_m", "attitude_rms_rad", "duration_s", "ticks", "wall_s", "realtime_factor", "crashed"):
        assert key in m
    assert m["seed"] == 3 and m["vehicle"] == "quad-x" and m["landed"] and not m["crashed"]
    assert "position error" in capsys.readouterr().out
    with open(log, "rb") as fh:
        summary = make_reader(fh).get_summary()
    topics = {c.topic: summary.statistics.channel_message_counts[c.id] for c in summary.channels.values()}
    assert topics["/command"] == m["ticks"] and topics["/truth"] >= m["ticks"] and all(s.encoding == "jsonschema" for s in summary.schemas.values())


def test_sim_command_bad_scenario_is_one_line(capsys):
    assert companion_main(["sim", "no-such", "--in-process"]) == 2
    err = capsys.readouterr().err
    assert "no such scenario" in err and "Traceback" not in err
