"""Calibration round trip (issue 6): synthetic test-stand data -> fitted vehicle file ->
the file loads, validates and flies the core's hover scenario."""

import shutil

import numpy as np

from companion.calibration.synthetic import write_example_set
from companion.cli import main as companion_main
from sitl.scenario import load_scenario
from companion.config.vehicle import VEHICLE_DIR, load_vehicle
from sitl.inprocess import simulate


def test_fitted_vehicle_file_flies_hover(tmp_path):
    files = write_example_set(tmp_path / "data", seed=7)
    vehicle_file = tmp_path / "my-hex.toml"
    shutil.copy(VEHICLE_DIR / "hex550.toml", vehicle_file)
    for command, inputs in (
        ("inertia", [files["pendulum"]]),
        ("esc-map", [files["esc_map"]]),
        ("thrust", [files["thrust"]]),
        ("esc-dynamics", [files["steps"], files["reversal"]]),
    ):
        assert companion_main(["calibrate", command, *map(str, inputs), "--vehicle", str(vehicle_file), "--write"]) == 0
    fitted = load_vehicle(str(vehicle_file))
    seed = load_vehicle("hex550")
    # the fit changed the file (it is not the shipped one) and landed near the truth
    assert vehicle_file.read_text() != (VEHICLE_DIR / "hex550.toml").read_text()
    np.testing.assert_allclose(fitted.inertia, seed.inertia, rtol=0.02)
    assert abs(fitted.thrust_coeff_fwd / seed.thrust_coeff_fwd - 1) < 0.01
    assert abs(fitted.esc.time_constant_s / seed.esc.time_constant_s - 1) < 0.03
    # and it flies: the controller uses the fitted numbers, the plant its own airframe (hex550)
    m = simulate(load_scenario("hover"), vehicle=fitted).metrics
    assert not m["crashed"] and m["position_rms_m"] < 0.02
