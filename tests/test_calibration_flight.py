"""Calibration round trip (issue 6): synthetic test-stand data of a hex550 as built (each
calibrated value 5-20 % off the shipped file) -> fitted vehicle file -> the file loads,
lands near the truth, not the shipped numbers, and flies a simulated airframe built from
the same truth better than the shipped (uncalibrated) file does."""

import shutil
from pathlib import Path

import numpy as np
import orjson
import pytest
import tomlkit
from mcap.reader import make_reader

from companion.calibration import synthetic as S
from companion.calibration.esc_map_fit import speed_on_branch
from companion.cli import main as companion_main
from companion.config.vehicle import VEHICLE_DIR, load_vehicle
from sitl.inprocess import simulate
from sitl.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def truth_airframe(path: Path) -> Path:
    """The simulated airframe of the hex550 as built: sitl/airframes/hex550.toml (rotor
    geometry, spins) with the synthetic truth's inertia, propeller and ESC."""
    doc = tomlkit.parse((ROOT / "sitl" / "airframes" / "hex550.toml").read_text())
    doc["name"] = "hex550-as-built"
    doc["body"]["mass_kg"] = S.TRUE_MASS
    doc["body"]["inertia_kg_m2"] = list(S.TRUE_INERTIA)
    prop = doc["propeller"]
    prop["thrust_coeff_fwd"], prop["thrust_coeff_rev"] = S.TRUE_C_FWD, S.TRUE_C_REV
    prop["torque_coeff_fwd"], prop["torque_coeff_rev"] = S.TRUE_DRAG * S.TRUE_C_FWD, S.TRUE_DRAG * S.TRUE_C_REV
    esc = doc["esc"]
    esc["time_constant_s"], esc["reversal_time_s"] = S.TRUE_TAU, round(S.TRUE_REVERSAL_TIME, 4)
    esc["map_fwd"], esc["map_rev"] = list(S.TRUE_MAP_FWD), list(S.TRUE_MAP_REV)
    path.write_text(tomlkit.dumps(doc))
    return path


def rotor_speed_model_error(log: Path) -> float:
    """Median over the flight of the controller's modelled rotor speeds relative to the
    plant's true ones (|w_model / w_true - 1|, averaged over the rotors)."""
    model, truth = {}, {}
    with open(log, "rb") as fh:
        for _, ch, m in make_reader(fh).iter_messages(topics=["/rotor_speed/model", "/truth"]):
            d = orjson.loads(m.data)
            if ch.topic == "/truth":
                truth[m.log_time] = np.array(d["rotor_speeds"])
            else:
                model[m.log_time] = np.array(d["rad_s"])
    common = sorted(set(model) & set(truth))[100:]  # past the first second
    ratios = [np.mean(np.abs(model[t] / truth[t] - 1.0)) for t in common]
    return float(np.median(ratios))


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    d = tmp_path_factory.mktemp("calibration")
    files = S.write_example_set(d / "data", seed=7)
    vehicle_file = d / "my-hex.toml"
    shutil.copy(VEHICLE_DIR / "hex550.toml", vehicle_file)
    for command, inputs in (
        ("inertia", [files["pendulum"]]),
        ("esc-map", [files["esc_map"]]),
        ("thrust", [files["thrust"]]),
        ("esc-dynamics", [files["steps"], files["reversal"]]),
    ):
        assert companion_main(["calibrate", command, *map(str, inputs), "--vehicle", str(vehicle_file), "--write"]) == 0
    return load_vehicle(str(vehicle_file)), truth_airframe(d / "hex550-as-built.toml"), d


def test_fitted_vehicle_file_is_the_truth_not_the_shipped_file(fitted):
    v, _, _ = fitted
    shipped = load_vehicle("hex550")
    for got, truth, was, rel in (
        (v.inertia, S.TRUE_INERTIA, shipped.inertia, 0.02),
        (v.thrust_coeff_fwd, S.TRUE_C_FWD, shipped.thrust_coeff_fwd, 0.01),
        (v.thrust_coeff_rev, S.TRUE_C_REV, shipped.thrust_coeff_rev, 0.03),
        (v.drag_ratio_m, S.TRUE_DRAG, shipped.drag_ratio_m, 0.01),
        (v.esc.time_constant_s, S.TRUE_TAU, shipped.esc.time_constant_s, 0.03),
        (v.esc.reversal_time_s, S.TRUE_REVERSAL_TIME, shipped.esc.reversal_time_s, 0.03),
        (v.hover_speed_rad_s, S.TRUE_HOVER_SPEED, shipped.hover_speed_rad_s, 0.01),
        (v.esc.max_speed, speed_on_branch(np.array([2000.0]), np.array(S.TRUE_MAP_FWD), True)[0], shipped.esc.max_speed,
         0.01),
    ):
        got, truth, was = (np.atleast_1d(np.asarray(x, float)) for x in (got, truth, was))
        assert np.all(np.abs(got / truth - 1) < rel), (got, truth)
        assert np.all(np.abs(was / truth - 1) > 2 * rel), (was, truth)  # the shipped value would fail


def test_fitted_file_flies_the_airframe_it_was_measured_on_better_than_the_shipped_file(fitted):
    """Hover on the as-built airframe: with the fitted file the controller's rotor model
    matches the plant's rotors (its commanded speeds are the speeds the rotors turn at);
    with the shipped file it is off by the map and thrust-coefficient errors, and the
    observer has to carry the difference as a disturbance."""
    v, airframe, d = fitted
    scenario = load_scenario("hover").with_overrides(airframe=str(airframe))
    runs = {}
    for name, vehicle in (("fitted", v), ("shipped", load_vehicle("hex550"))):
        log = d / f"{name}.mcap"
        m = simulate(scenario, vehicle=vehicle, log_path=log).metrics
        assert not m["crashed"], name
        runs[name] = (m, rotor_speed_model_error(log))
    (fm, f_err), (sm, s_err) = runs["fitted"], runs["shipped"]
    assert fm["position_rms_m"] < 0.02  # it flies, as the shipped file flies the shipped airframe
    assert f_err < 0.01, f_err  # the modelled rotor speeds within 1 % of the true ones
    assert s_err > 3 * f_err and s_err > 0.02, (s_err, f_err)  # uncalibrated: several % off
    assert sm["position_rms_m"] >= fm["position_rms_m"] * 0.98  # and it does not fly better
