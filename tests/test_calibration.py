"""Calibration (issue 6): measurements generated from known parameters (a hex550 as built,
`synthetic.TRUE_*`, 5-20 % off every calibrated value of the shipped
companion/vehicles/hex550.toml) with noise and outliers are recovered through the real CLI
(`companion.cli.main`), and the vehicle file is updated in place keeping everything else.
Every fitted value is checked near the truth and far from the shipped value, so a
calibration that writes nothing (or the shipped numbers) fails.

Tolerances (docs/calibration.md): over 40 seeds the largest errors were inertia 0.62 %
(timed periods) / 0.008 % (trace), map coefficients a, b 2.7 % and c 1.1 us, speed at the
PWM limits 2.1 rad/s, c+ 0.14 %, c- 0.65 %, b 0.23 %, tau_m 0.66 %, reversal time 1.6 ms.
The asserted tolerances below are about twice those.
"""

from __future__ import annotations

import math
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from companion import cli
from companion.models import esc_map
from companion.calibration import CalibrationError, synthetic as S
from companion.calibration.esc_map_fit import fit_esc_map, speed_on_branch
from companion.calibration.pendulum import inertia_from_period, period_from_inertia
from companion.calibration.robust import robust_linear_fit, robust_mean
from companion.calibration.vehicle_update import format_number, updated_text, write_updated_vehicle
from companion.config.vehicle import VEHICLE_DIR, load_vehicle, parse_vehicle

TRUE_J = np.array(S.TRUE_INERTIA)
REVERSAL_TRUE = S.TRUE_REVERSAL_TIME


def near_truth_far_from_shipped(fitted, truth, shipped, rel=None, abs=None) -> None:
    """`fitted` within the tolerance of `truth`, and the shipped value outside twice that
    tolerance of the truth (so the check could not pass on the unchanged file)."""
    fitted, truth, shipped = (np.atleast_1d(np.asarray(x, float)) for x in (fitted, truth, shipped))
    tol = np.abs(truth) * rel if rel is not None else np.full(truth.shape, abs)
    assert np.all(np.abs(shipped - truth) > 2 * tol), ("the truth is too close to the shipped value", truth, shipped)
    assert np.all(np.abs(fitted - truth) <= tol), (fitted, truth, tol)
    assert np.all(np.abs(fitted - shipped) > tol), (fitted, shipped)


# -- helpers ---------------------------------------------------------------------------------------

def run(capsys, *argv) -> tuple[int, str, str]:
    rc = cli.main(["calibrate", *map(str, argv)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def vehicle_copy(tmp_path: Path, name: str = "hex550") -> Path:
    dest = tmp_path / f"{name}.toml"
    shutil.copy(VEHICLE_DIR / f"{name}.toml", dest)
    return dest


def changed_lines(before: str, after: str) -> list[str]:
    a, b = before.splitlines(), after.splitlines()
    assert len(a) == len(b), "line count changed"
    return [y for x, y in zip(a, b) if x != y]


def assert_one_line_error(rc: int, err: str, *needles: str) -> None:
    assert rc != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def esc_map_csv(path: Path, seed: int = 1, rpm: bool = False, **kw) -> Path:
    pwm, w = S.esc_map_samples(np.random.default_rng(seed), **kw)
    if rpm:
        return S.write_csv(path, {"pwm_us": pwm, "speed_rpm": w * 60.0 / (2.0 * math.pi)})
    return S.write_csv(path, {"pwm_us": pwm, "speed_rad_s": w})


def thrust_csv(path: Path, seed: int = 2, grams: bool = False, torque: bool = True, **kw) -> Path:
    w, f, q = S.thrust_samples(np.random.default_rng(seed), **kw)
    cols = {"speed_rad_s": w}
    cols.update({"force_g": f / 9.80665e-3} if grams else {"force_n": f})
    if torque:
        cols["torque_n_m"] = q
    return S.write_csv(path, cols)


def steps_csv(path: Path, seed: int = 3, **kw) -> Path:
    t, c, w = S.step_trace(np.random.default_rng(seed), **kw)
    return S.write_csv(path, {"time_s": t, "command_rad_s": c, "speed_rad_s": w})


def reversal_csv(path: Path, seed: int = 4, **kw) -> Path:
    t, c, w = S.reversal_trace(np.random.default_rng(seed), **kw)
    return S.write_csv(path, {"time_s": t, "command_rad_s": c, "speed_rad_s": w})


def pendulum_csv(path: Path, seed: int = 5) -> Path:
    return S.write_csv(path, S.pendulum_periods(np.random.default_rng(seed)))


# -- pure functions --------------------------------------------------------------------------------

def test_bifilar_formula_round_trip():
    # A.1: J = m g r^2 tau^2 / (4 pi^2 L)
    tau = period_from_inertia(1.824, 1.0, 0.12, 0.0228)
    assert inertia_from_period(1.824, 1.0, 0.12, tau) == pytest.approx(0.0228, rel=1e-12)
    assert inertia_from_period(2.0, 0.5, 0.1, 1.0) == pytest.approx(2.0 * 9.81 * 0.01 / (4 * math.pi**2 * 0.5))


def test_branch_inverse_matches_esc_map():
    fwd, rev = np.array(S.HEX550_MAP_FWD), np.array(S.HEX550_MAP_REV)
    pwm = np.linspace(1000.0, 2000.0, 401)
    ours = np.where(pwm > fwd[2], speed_on_branch(pwm, fwd, True),
                    np.where(pwm < rev[2], speed_on_branch(pwm, rev, False), 0.0))
    theirs = esc_map.speed_from_pwm(pwm, fwd, rev, True, 1000.0, 2000.0)
    np.testing.assert_allclose(ours, theirs, atol=1e-9)
    assert ours[-1] == pytest.approx(910.0, abs=1.0) and ours[0] == pytest.approx(-948.0, abs=1.0)  # docs/equations.md §2.4


def test_robust_fit_rejects_outliers_and_reports_them():
    rng = np.random.default_rng(0)
    x = np.linspace(0.0, 10.0, 100)
    y = 2.0 * x + 1.0 + rng.normal(0.0, 0.1, x.size)
    y[[5, 50, 77]] += [5.0, -8.0, 3.0]
    fit = robust_linear_fit(np.column_stack([x, np.ones_like(x)]), y, ("slope", "offset"))
    assert set(np.flatnonzero(fit.rejected)) >= {5, 50, 77}
    assert fit.n_rejected <= 5
    assert fit.value("slope") == pytest.approx(2.0, abs=4 * fit.se("slope") + 1e-3)
    lo, hi = fit.ci("slope")
    assert lo < fit.value("slope") < hi
    assert fit.rms == pytest.approx(0.1, rel=0.3)
    assert fit.r_squared > 0.999
    loc = robust_mean([1.0, 1.01, 0.99, 1.0, 1.5, 1.02])
    assert loc.rejected.tolist() == [False, False, False, False, True, False]


def test_format_number_matches_the_shipped_style():
    assert format_number(1.8182e-5) == "1.8182e-5"
    assert format_number(-2.457e-4) == "-2.457e-4"
    assert format_number(0.059) == "0.059"
    assert format_number(1528.0) == "1528.0"
    assert format_number(1528.34) == "1528.3"
    assert tomllib.loads(f"x = {format_number(3.6364e-6)}")["x"] == pytest.approx(3.6364e-6)


def test_esc_map_dead_band_is_not_fitted_and_dropouts_are_rejected():
    pwm, w = S.esc_map_samples(np.random.default_rng(11), n_dropouts=2)
    res = fit_esc_map(pwm, w, reversible=True)
    assert res.n_stopped == 7  # 1470..1530 us: stopped, not part of either branch
    assert res.fwd.n_dropouts + res.rev.n_dropouts == 2  # zeros at speed: rejected, not dead band
    lo, hi = res.dead_band
    near_truth_far_from_shipped(lo, S.TRUE_MAP_REV[2], S.HEX550_MAP_REV[2], abs=2.5)
    near_truth_far_from_shipped(hi, S.TRUE_MAP_FWD[2], S.HEX550_MAP_FWD[2], abs=2.5)


def test_write_updated_vehicle_api(tmp_path):
    """The function the hover round-trip test will call: fitted updates -> a loadable file."""
    src = vehicle_copy(tmp_path)
    before = src.read_bytes()
    dest = tmp_path / "calibrated.toml"
    v = write_updated_vehicle(src, {"rotors.thrust_coeff_fwd": 1.9e-5, "esc.time_constant_s": 0.061}, dest)
    assert v.thrust_coeff_fwd == pytest.approx(1.9e-5) and v.esc.time_constant_s == pytest.approx(0.061)
    assert src.read_bytes() == before
    assert load_vehicle(dest).thrust_coeff_fwd == pytest.approx(1.9e-5)
    # a change that would not load is refused and nothing is written
    with pytest.raises(CalibrationError, match="would not load"):
        write_updated_vehicle(src, {"rotors.thrust_coeff_fwd": 1e-7}, tmp_path / "never.toml")
    assert not (tmp_path / "never.toml").exists()


def test_update_keeps_comments_and_order():
    text = (VEHICLE_DIR / "hex550.toml").read_text()
    new = updated_text(text, {"esc.map_fwd": [3.3e-4, 0.2181, 1527.6]})
    changed = changed_lines(text, new)
    old_line = next(ln for ln in text.splitlines() if ln.startswith("map_fwd"))
    assert len(changed) == 1 and changed[0].startswith("map_fwd = [3.3e-4, 0.2181, 1527.6] ")
    assert changed[0].index("#") == old_line.index("#")  # the comment stays in its column
    assert changed[0].split("#", 1)[1] == old_line.split("#", 1)[1]


# -- inertia ---------------------------------------------------------------------------------------

def test_inertia_from_timed_periods(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path)
    before = vehicle.read_text()
    data = pendulum_csv(tmp_path / "pendulum.csv")
    rc, out, err = run(capsys, "inertia", data, "--vehicle", vehicle, "--write")
    assert rc == 0, err
    J = load_vehicle(vehicle).inertia
    near_truth_far_from_shipped(J, TRUE_J, S.HEX550_INERTIA, rel=0.015)
    assert "rejected as outliers" in out and "REJECTED" in out  # the miscounted swings
    assert "95 % CI" in out
    assert [ln.split("=")[0].strip() for ln in changed_lines(before, vehicle.read_text())] == ["inertia_kg_m2"]
    assert "# principal moments about body x, y, z" in vehicle.read_text()


def test_inertia_from_traces_in_other_units(tmp_path, capsys):
    """One swing trace per axis: gyro rate in rad/s, angle in degrees, rate in deg/s, time in ms."""
    rng = np.random.default_rng(21)
    rows = ["axis,mass_g,cable_length_cm,radius_mm,trace_file"]
    kinds = [("rate_rad_s", 1.0, True, "time_s", 1.0), ("angle_deg", 180 / math.pi, False, "time_ms", 1e3),
             ("rate_deg_s", 180 / math.pi, True, "time_s", 1.0)]
    for axis, J, r, (col, scale, rate, tcol, tscale) in zip("xyz", TRUE_J, S.PENDULUM_RADII, kinds):
        t, x = S.swing_trace(rng, period_from_inertia(S.HEX550_MASS, 1.0, r, J), rate=rate)
        S.write_csv(tmp_path / f"swing_{axis}.csv", {tcol: t * tscale, col: x * scale})
        rows.append(f"{axis},{S.HEX550_MASS * 1000},100,{r * 1000},swing_{axis}.csv")
    (tmp_path / "setup.csv").write_text("\n".join(rows) + "\n")
    vehicle = vehicle_copy(tmp_path)
    before = vehicle.read_bytes()
    new = tmp_path / "new.toml"
    rc, out, err = run(capsys, "inertia", tmp_path / "setup.csv", "--vehicle", vehicle, "-o", new,
                       "--png", tmp_path / "png")
    assert rc == 0, err
    near_truth_far_from_shipped(load_vehicle(new).inertia, TRUE_J, S.HEX550_INERTIA, rel=0.002)
    assert vehicle.read_bytes() == before  # -o leaves the source alone
    assert (tmp_path / "png" / "inertia-trace-y-1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "zero crossings" in out


def test_inertia_single_axis_keeps_the_others(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path)
    cols = S.pendulum_periods(np.random.default_rng(8), inertia=(0.025, 0.0241, 0.0446))
    keep = [i for i, a in enumerate(cols["axis"]) if a == "x"]
    S.write_csv(tmp_path / "x.csv", {k: [v[i] for i in keep] for k, v in cols.items()})
    rc, out, err = run(capsys, "inertia", tmp_path / "x.csv", "--vehicle", vehicle, "--write")
    assert rc == 0, err
    J = load_vehicle(vehicle).inertia
    assert J[0] == pytest.approx(0.025, rel=0.015) and J[1] == 0.0241 and J[2] == 0.0446
    assert "not measured: axis y, z" in out


# -- esc-map ---------------------------------------------------------------------------------------

def check_map(v, reverse: bool = True) -> None:
    """The fitted map is the true one (within the tolerances of docs/calibration.md), not the
    shipped one. The quadratic's a and b trade against each other within the noise, so
    they are checked at 5 %; what flies is the speed a pulse gives, checked along the map."""
    fwd, rev = np.array(S.TRUE_MAP_FWD), np.array(S.TRUE_MAP_REV)
    sfwd, srev = np.array(S.HEX550_MAP_FWD), np.array(S.HEX550_MAP_REV)
    np.testing.assert_allclose(v.esc.map_fwd[:2], fwd[:2], rtol=0.05)
    near_truth_far_from_shipped(v.esc.map_fwd[2], fwd[2], sfwd[2], abs=2.5)
    near_truth_far_from_shipped(v.esc.max_speed, speed_on_branch(np.array([2000.0]), fwd, True)[0],
                                speed_on_branch(np.array([2000.0]), sfwd, True)[0], abs=5.0)
    pwm = np.array([1600.0, 1700.0, 1800.0, 1900.0])
    near_truth_far_from_shipped(speed_on_branch(pwm, np.array(v.esc.map_fwd), True), speed_on_branch(pwm, fwd, True),
                                speed_on_branch(pwm, sfwd, True), abs=5.0)
    if reverse:
        np.testing.assert_allclose(v.esc.map_rev[:2], rev[:2], rtol=0.05)
        near_truth_far_from_shipped(v.esc.map_rev[2], rev[2], srev[2], abs=2.5)
        near_truth_far_from_shipped(v.esc.max_reverse_speed, speed_on_branch(np.array([1000.0]), rev, False)[0],
                                    speed_on_branch(np.array([1000.0]), srev, False)[0], abs=5.0)
        pwm = np.array([1100.0, 1300.0, 1420.0])
        near_truth_far_from_shipped(speed_on_branch(pwm, np.array(v.esc.map_rev), False), speed_on_branch(pwm, rev, False),
                                    speed_on_branch(pwm, srev, False), abs=5.0)


def test_esc_map_both_directions(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path)
    before = vehicle.read_text()
    data = esc_map_csv(tmp_path / "map.csv")
    rc, out, err = run(capsys, "esc-map", data, "--vehicle", vehicle, "--write", "--png", tmp_path / "png")
    assert rc == 0, err
    check_map(load_vehicle(vehicle))
    assert "dead band" in out and "speed at 2000 us" in out and "speed at 1000 us" in out
    assert "R^2" in out and "rejected as outliers" in out
    assert {ln.split("=")[0].strip() for ln in changed_lines(before, vehicle.read_text())} == {"map_fwd", "map_rev"}
    assert (tmp_path / "png" / "esc-map.png").read_bytes()[:4] == b"\x89PNG"


def test_esc_map_rpm_header_is_converted(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path)
    rc, _, err = run(capsys, "esc-map", esc_map_csv(tmp_path / "rpm.csv", rpm=True), "--vehicle", vehicle, "--write")
    assert rc == 0, err
    check_map(load_vehicle(vehicle))


def test_esc_map_separate_files_per_direction(tmp_path, capsys):
    pwm, w = S.esc_map_samples(np.random.default_rng(9))
    S.write_csv(tmp_path / "fwd.csv", {"pwm_us": pwm[pwm >= 1500], "speed_rad_s": w[pwm >= 1500]})
    S.write_csv(tmp_path / "rev.csv", {"pwm_us": pwm[pwm < 1500], "speed_rad_s": w[pwm < 1500]})
    vehicle = vehicle_copy(tmp_path)
    rc, _, err = run(capsys, "esc-map", tmp_path / "fwd.csv", tmp_path / "rev.csv", "--vehicle", vehicle, "-o",
                     tmp_path / "out.toml")
    assert rc == 0, err
    check_map(load_vehicle(tmp_path / "out.toml"))


def test_esc_map_unidirectional_vehicle(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path, "quad-x")
    before = vehicle.read_text()
    true = (5.5e-4, 0.45, 1090.0)  # the shipped quad-x: (4.986e-4, 0.5, 1075.0)
    shipped = load_vehicle("quad-x").esc.map_fwd
    data = esc_map_csv(tmp_path / "uni.csv", map_fwd=true, map_rev=None)
    rc, out, err = run(capsys, "esc-map", data, "--vehicle", vehicle, "--write")
    assert rc == 0, err
    v = load_vehicle(vehicle)
    np.testing.assert_allclose(v.esc.map_fwd[:2], true[:2], rtol=0.05)
    near_truth_far_from_shipped(v.esc.map_fwd[2], true[2], shipped[2], abs=2.5)
    assert "map_rev" not in vehicle.read_text()
    assert [ln.split("=")[0].strip() for ln in changed_lines(before, vehicle.read_text())] == ["map_fwd"]
    assert "forward only" in out


def test_esc_map_forward_only_needs_unidirectional_flag(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path)
    before = vehicle.read_bytes()
    pwm, w = S.esc_map_samples(np.random.default_rng(1))
    data = S.write_csv(tmp_path / "fwd_only.csv", {"pwm_us": pwm[pwm >= 1500], "speed_rad_s": w[pwm >= 1500]})
    rc, _, err = run(capsys, "esc-map", data, "--vehicle", vehicle, "--write")
    assert_one_line_error(rc, err, "fwd_only.csv", "both directions are required")
    assert vehicle.read_bytes() == before
    rc, out, err = run(capsys, "esc-map", data, "--vehicle", vehicle, "--write", "--unidirectional")
    assert rc == 0, err
    v = load_vehicle(vehicle)
    check_map(v, reverse=False)
    np.testing.assert_array_equal(v.esc.map_rev, S.HEX550_MAP_REV)  # kept
    assert "esc.map_rev kept" in out


def test_esc_map_reverse_data_for_a_unidirectional_vehicle_is_refused(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path, "quad-x")
    before = vehicle.read_bytes()
    rc, _, err = run(capsys, "esc-map", esc_map_csv(tmp_path / "both.csv"), "--vehicle", vehicle, "--write")
    assert_one_line_error(rc, err, "reverse samples", "esc.reversible = false", "--unidirectional")
    assert vehicle.read_bytes() == before


# -- thrust ----------------------------------------------------------------------------------------

def test_thrust_both_directions_with_torque(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path)
    before = vehicle.read_text()
    rc, out, err = run(capsys, "thrust", thrust_csv(tmp_path / "thrust.csv"), "--vehicle", vehicle, "--write",
                       "--png", tmp_path / "png")
    assert rc == 0, err
    v = load_vehicle(vehicle)
    near_truth_far_from_shipped(v.thrust_coeff_fwd, S.TRUE_C_FWD, S.HEX550_C_FWD, rel=0.005)
    near_truth_far_from_shipped(v.thrust_coeff_rev, S.TRUE_C_REV, S.HEX550_C_REV, rel=0.015)
    near_truth_far_from_shipped(v.drag_ratio_m, S.TRUE_DRAG, S.HEX550_DRAG, rel=0.005)
    assert {ln.split("=")[0].strip() for ln in changed_lines(before, vehicle.read_text())} == {
        "thrust_coeff_fwd", "thrust_coeff_rev", "drag_ratio_m"}
    assert "c- / c+ = 0.16" in out  # 3.3e-6 / 1.98e-5 = 0.1667 (the shipped file: 0.2000)
    assert (tmp_path / "png" / "thrust.png").exists()


def test_thrust_grams_and_no_torque(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path)
    data = thrust_csv(tmp_path / "grams.csv", seed=12, grams=True, torque=False)
    rc, out, err = run(capsys, "thrust", data, "--vehicle", vehicle, "--write")
    assert rc == 0, err
    v = load_vehicle(vehicle)
    near_truth_far_from_shipped(v.thrust_coeff_fwd, S.TRUE_C_FWD, S.HEX550_C_FWD, rel=0.005)
    assert v.drag_ratio_m == 0.1  # not measured: kept
    assert "drag ratio" not in out


def test_thrust_unidirectional_vehicle(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path, "octo-x")
    data = thrust_csv(tmp_path / "fwd.csv", seed=13, c_rev=None, drag_m=0.016)
    rc, _, err = run(capsys, "thrust", data, "--vehicle", vehicle, "--write")
    assert rc == 0, err
    v = load_vehicle(vehicle)
    near_truth_far_from_shipped(v.thrust_coeff_fwd, S.TRUE_C_FWD, load_vehicle("octo-x").thrust_coeff_fwd, rel=0.005)
    assert v.drag_ratio_m == pytest.approx(0.016, rel=0.02)
    assert "thrust_coeff_rev" not in vehicle.read_text()


# -- esc-dynamics ----------------------------------------------------------------------------------

def test_esc_dynamics_steps_and_reversal(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path)
    before = vehicle.read_text()
    rc, out, err = run(capsys, "esc-dynamics", steps_csv(tmp_path / "steps.csv"), reversal_csv(tmp_path / "rev.csv"),
                       "--vehicle", vehicle, "--write", "--png", tmp_path / "png")
    assert rc == 0, err
    v = load_vehicle(vehicle)
    near_truth_far_from_shipped(v.esc.time_constant_s, S.TRUE_TAU, S.HEX550_TAU, rel=0.015)
    near_truth_far_from_shipped(v.esc.reversal_time_s, REVERSAL_TRUE, S.HEX550_REVERSAL_TIME, abs=0.005)
    assert "no significant improvement" in out and "chosen: without delay" in out
    assert "reverse to forward (not written)" in out
    assert {ln.split("=")[0].strip() for ln in changed_lines(before, vehicle.read_text())} == {
        "time_constant_s", "reversal_time_s"}
    for name in ("esc-steps.png", "esc-reversal.png"):
        assert (tmp_path / "png" / name).exists()


def test_esc_dynamics_transport_delay_is_detected(tmp_path, capsys):
    data = steps_csv(tmp_path / "delayed.csv", seed=31, delay_s=0.01)
    rc, out, err = run(capsys, "esc-dynamics", data)
    assert rc == 0, err
    assert "the delay improves the fit significantly" in out and "chosen: with delay" in out
    tau = float(out.split("tau_m = ")[-1].split()[0])
    near_truth_far_from_shipped(tau, S.TRUE_TAU, S.HEX550_TAU, rel=0.02)
    assert "(no --vehicle: nothing written)" in out


def test_esc_dynamics_pwm_command_and_ms_time(tmp_path, capsys):
    """The command column may be the pulse width (only its change instants matter)."""
    t, c, w = S.step_trace(np.random.default_rng(41), rate_hz=250.0)
    pwm = esc_map.pwm_from_speed(c, np.array(S.HEX550_MAP_FWD), np.array(S.HEX550_MAP_REV), True, 1000.0, 2000.0)
    S.write_csv(tmp_path / "pwm.csv", {"time_ms": t * 1e3, "pwm_us": np.round(pwm), "speed_rpm": w * 60 / (2 * math.pi)})
    vehicle = vehicle_copy(tmp_path)
    rc, out, err = run(capsys, "esc-dynamics", tmp_path / "pwm.csv", "--vehicle", vehicle, "--write")
    assert rc == 0, err
    near_truth_far_from_shipped(load_vehicle(vehicle).esc.time_constant_s, S.TRUE_TAU, S.HEX550_TAU, rel=0.02)
    assert load_vehicle(vehicle).esc.reversal_time_s == 0.45  # no reversal in the data: kept
    assert "esc.reversal_time_s kept" in out


# -- round trip ------------------------------------------------------------------------------------

def test_full_calibration_round_trip(tmp_path, capsys):
    """Every measurement into one vehicle file; it loads and only the fitted lines changed."""
    vehicle = vehicle_copy(tmp_path)
    before = vehicle.read_text()
    files = S.write_example_set(tmp_path / "data", seed=77)
    for argv in (["inertia", files["pendulum"]], ["esc-map", files["esc_map"]], ["thrust", files["thrust"]],
                 ["esc-dynamics", files["steps"], files["reversal"]]):
        rc, _, err = run(capsys, *argv, "--vehicle", vehicle, "--write")
        assert rc == 0, err
    after = vehicle.read_text()
    v = parse_vehicle(tomllib.loads(after), source="calibrated")
    near_truth_far_from_shipped(v.inertia, TRUE_J, S.HEX550_INERTIA, rel=0.015)
    check_map(v)
    near_truth_far_from_shipped(v.thrust_coeff_fwd, S.TRUE_C_FWD, S.HEX550_C_FWD, rel=0.005)
    near_truth_far_from_shipped(v.thrust_coeff_rev, S.TRUE_C_REV, S.HEX550_C_REV, rel=0.015)
    near_truth_far_from_shipped(v.drag_ratio_m, S.TRUE_DRAG, S.HEX550_DRAG, rel=0.005)
    near_truth_far_from_shipped(v.esc.time_constant_s, S.TRUE_TAU, S.HEX550_TAU, rel=0.015)
    near_truth_far_from_shipped(v.esc.reversal_time_s, REVERSAL_TRUE, S.HEX550_REVERSAL_TIME, abs=0.005)
    near_truth_far_from_shipped(v.hover_speed_rad_s, S.TRUE_HOVER_SPEED, S.HEX550_HOVER_SPEED, rel=0.01)
    assert len(changed_lines(before, after)) == 8  # inertia, 2 maps, c+, c-, b, tau_m, reversal
    for line in changed_lines(before, after):
        assert "#" in line  # every updated value kept its comment


# -- bad input -------------------------------------------------------------------------------------

BAD_FILES = [
    # (subcommand, file text, words the one-line error must contain)
    ("esc-map", "", ["empty file"]),
    ("esc-map", "pwm_us,speed_rad_s\n", ["no data rows"]),
    ("esc-map", "pwm,rpm\n1500,0\n", ["missing column", "pulse width"]),
    ("esc-map", "pwm_us,speed_krpm\n1500,0\n", ["missing column", "speed_krpm"]),
    ("esc-map", "pwm_us,speed_erpm\n1500,0\n", ["electrical rpm", "pole pairs"]),
    ("esc-map", "pwm_us,speed_rad_s\n1500,0\n1600,nan\n", ["line 3", "speed_rad_s", "nan"]),
    ("esc-map", "pwm_us,speed_rad_s\n1500,0\n1600,fast\n", ["line 3", "not a number"]),
    ("esc-map", "pwm_us,speed_rad_s\n1500,0\n1600\n", ["line 3", "1 field", "header has 2"]),
    ("esc-map", "pwm_us,speed_rad_s\n1600,200\n1700,400\n1800,600\n1400,-200\n", ["too few forward samples"]),
    ("thrust", "speed_rad_s,force_n\n" + "".join(f"{w},{1.8e-5 * w * w}\n" for w in range(200, 900, 50)),
     ["both directions are required"]),
    ("thrust", "speed_rad_s\n100\n", ["missing column", "rotor force"]),
    ("thrust", "speed_rad_s,force_n\n500,4.5\n600,6.5\n-500,-0.9\n", ["too few"]),
    ("esc-dynamics", "time_s,command_rad_s,speed_rad_s\n0,300,300\n0.01,300,300\n", ["command never changes"]),
    ("esc-dynamics", "time_s,command_rad_s,speed_rad_s\n0,300,300\n0.02,300,300\n0.01,500,310\n",
     ["line 4", "time_s", "not increasing"]),
    ("esc-dynamics", "time_s,speed_rad_s\n0,300\n", ["missing column", "command_rad_s", "pwm_us"]),
    ("esc-dynamics", "time_s,command_rad_s,pwm_us,speed_rad_s\n0,1,2,3\n", ["only one of"]),
    ("inertia", "axis,mass_kg,cable_length_m,radius_m\nx,1.8,1,0.1\n", ["period_s", "trace_file"]),
    ("inertia", "axis,mass_kg,cable_length_m,radius_m,period_s\nq,1.8,1,0.1,1.9\n", ["line 2", "x, y or z"]),
    ("inertia", "axis,mass_kg,cable_length_m,radius_m,period_s\nx,1.8,1,0.1,1.9\n", ["one timed period"]),
    ("inertia", "axis,mass_kg,cable_length_m,radius_m,period_s\nx,1.8,-1,0.1,1.9\n", ["line 2", "cable_length_m", "> 0"]),
    ("inertia", "axis,mass_kg,cable_length_m,radius_m,trace_file\nx,1.8,1,0.1,missing.csv\n", ["missing.csv", "no such file"]),
]


@pytest.mark.parametrize("command,text,needles", BAD_FILES, ids=[f"{c}-{i}" for i, (c, _, _) in enumerate(BAD_FILES)])
def test_bad_input_is_one_line_and_leaves_the_vehicle_alone(tmp_path, capsys, command, text, needles):
    vehicle = vehicle_copy(tmp_path)
    before = vehicle.read_bytes()
    data = tmp_path / "bad.csv"
    data.write_text(text)
    rc, out, err = run(capsys, command, data, "--vehicle", vehicle, "--write")
    assert rc == 2
    assert_one_line_error(rc, err, *needles)
    if "line" not in needles[0] and "missing.csv" not in needles:
        assert "bad.csv" in err
    assert vehicle.read_bytes() == before


def test_missing_file(tmp_path, capsys):
    rc, _, err = run(capsys, "thrust", tmp_path / "nope.csv")
    assert_one_line_error(rc, err, "nope.csv", "no such file")


def test_failed_quality_check_writes_nothing(tmp_path, capsys):
    vehicle = vehicle_copy(tmp_path)
    before = vehicle.read_bytes()
    rng = np.random.default_rng(5)
    w = np.concatenate([np.linspace(150, 900, 30), -np.linspace(150, 900, 30)])
    f = np.where(w > 0, 1.8e-5, -3.6e-6) * w**2 + rng.normal(0.0, 2.0, w.size)  # a broken load cell
    S.write_csv(tmp_path / "noisy.csv", {"speed_rad_s": w, "force_n": f})
    rc, out, err = run(capsys, "thrust", tmp_path / "noisy.csv", "--vehicle", vehicle, "--write")
    assert rc == 3
    assert_one_line_error(rc, err, "noisy.csv", "thrust")
    assert ("R^2" in err) or ("relative standard error" in err)
    assert vehicle.read_bytes() == before
    assert "c+ =" in out  # the fit is still shown


def test_fit_that_would_not_load_is_not_written(tmp_path, capsys):
    """c+ ten times too small: the vehicle could not hover, so parse_vehicle refuses it."""
    vehicle = vehicle_copy(tmp_path)
    before = vehicle.read_bytes()
    data = thrust_csv(tmp_path / "weak.csv", c_fwd=1.8e-6, c_rev=3.6e-7, force_sd_n=0.003, torque=False)
    rc, _, err = run(capsys, "thrust", data, "--vehicle", vehicle, "--write")
    assert_one_line_error(rc, err, "not writing", "would not load", "cannot hover")
    assert vehicle.read_bytes() == before


def test_option_errors(tmp_path, capsys):
    data = thrust_csv(tmp_path / "t.csv")
    rc, _, err = run(capsys, "thrust", data, "--write")
    assert_one_line_error(rc, err, "--vehicle")
    rc, _, err = run(capsys, "thrust", data, "--vehicle", "hex550", "--write")
    assert_one_line_error(rc, err, "shipped vehicle")
    shipped = (VEHICLE_DIR / "hex550.toml").read_bytes()
    rc, out, err = run(capsys, "thrust", data, "--vehicle", "hex550")  # dry run on a shipped vehicle is fine
    assert rc == 0, err
    assert "dry run" in out
    assert (VEHICLE_DIR / "hex550.toml").read_bytes() == shipped


def test_unsigned_speeds_are_refused(tmp_path, capsys):
    """A photo-tachometer gives |w|; the files must carry the sign (negative in reverse)."""
    vehicle = vehicle_copy(tmp_path)
    before = vehicle.read_bytes()
    pwm, w = S.esc_map_samples(np.random.default_rng(1))
    S.write_csv(tmp_path / "abs_map.csv", {"pwm_us": pwm, "speed_rad_s": np.abs(w)})
    rc, _, err = run(capsys, "esc-map", tmp_path / "abs_map.csv", "--vehicle", vehicle, "--write", "--unidirectional")
    assert_one_line_error(rc, err, "abs_map.csv", "signed")
    t, c, w = S.reversal_trace(np.random.default_rng(2))
    S.write_csv(tmp_path / "abs_rev.csv", {"time_s": t, "command_rad_s": c, "speed_rad_s": np.abs(w)})
    rc, _, err = run(capsys, "esc-dynamics", tmp_path / "abs_rev.csv", "--vehicle", vehicle, "--write")
    assert_one_line_error(rc, err, "abs_rev.csv: line", "signed")
    w, f, _ = S.thrust_samples(np.random.default_rng(3))
    S.write_csv(tmp_path / "abs_force.csv", {"speed_rad_s": w, "force_n": np.abs(f)})
    rc, _, err = run(capsys, "thrust", tmp_path / "abs_force.csv", "--vehicle", vehicle, "--write")
    assert_one_line_error(rc, err, "abs_force.csv", "wrong sign")
    assert vehicle.read_bytes() == before


def test_jittery_pwm_command_is_not_a_step(tmp_path):
    from companion.calibration.esc_dynamics import find_steps

    t, c, w = S.step_trace(np.random.default_rng(4))
    pwm = np.round(1500 + 0.4 * c) + np.random.default_rng(5).integers(-1, 2, c.size)  # +-1 us of logging jitter
    steps = find_steps(t, pwm, w, signed_command=False)
    assert [s.kind for s in steps] == ["step"] * 4


def test_geometry_uncertainty_enters_the_inertia_error(tmp_path, capsys):
    rng = np.random.default_rng(22)
    r = S.PENDULUM_RADII[2]
    t, x = S.swing_trace(rng, period_from_inertia(S.HEX550_MASS, 1.0, r, TRUE_J[2]))
    S.write_csv(tmp_path / "swing.csv", {"time_s": t, "rate_rad_s": x})
    (tmp_path / "setup.csv").write_text("axis,mass_kg,cable_length_m,radius_m,radius_sd_mm,cable_length_sd_mm,trace_file\n"
                                        f"z,{S.HEX550_MASS},1.0,{r},1.0,2.0,swing.csv\n")
    rc, out, err = run(capsys, "inertia", tmp_path / "setup.csv")
    assert rc == 0, err
    rel = float(out.split("Jz = ")[1].split("(")[1].split()[0]) / 100.0
    assert rel == pytest.approx(math.hypot(2 * 1.0e-3 / r, 2.0e-3), rel=0.05)  # 1.13 % (printed 1.1 %): r dominates


# -- vehicle files that extend another -------------------------------------------------------------

def test_extending_vehicle_gets_overrides(tmp_path, capsys):
    """hex550-tuned extends hex550 and has no [esc] table: the fit is added as an override."""
    new = tmp_path / "tuned-calibrated.toml"
    rc, out, err = run(capsys, "esc-dynamics", steps_csv(tmp_path / "s.csv"), reversal_csv(tmp_path / "r.csv"),
                       "--vehicle", "hex550-tuned", "-o", new)
    assert rc == 0, err
    assert "(inherited 0.059)" in out
    base_text = (VEHICLE_DIR / "hex550-tuned.toml").read_text()
    text = new.read_text()
    assert text.startswith(base_text.rstrip("\n"))  # the file itself unchanged, the override appended
    v = load_vehicle(new)
    near_truth_far_from_shipped(v.esc.time_constant_s, S.TRUE_TAU, S.HEX550_TAU, rel=0.015)
    assert v.observer.translation.alpha == (4.0, 6.0, 4.0, 1.0)  # the tuning is still there


def test_relative_extends_and_partial_inertia(tmp_path, capsys):
    shutil.copy(VEHICLE_DIR / "hex550.toml", tmp_path / "base.toml")
    child = tmp_path / "child.toml"
    child.write_text('extends = "base.toml"\nname = "child"\n\n[esc]\ntime_constant_s = 0.05   # measured\n')
    cols = S.pendulum_periods(np.random.default_rng(8), inertia=(0.025, 0.0241, 0.0446))
    keep = [i for i, a in enumerate(cols["axis"]) if a == "x"]
    S.write_csv(tmp_path / "x.csv", {k: [v[i] for i in keep] for k, v in cols.items()})
    rc, out, err = run(capsys, "inertia", tmp_path / "x.csv", "--vehicle", child, "--write")
    assert rc == 0, err
    J = load_vehicle(child).inertia
    assert J[0] == pytest.approx(0.025, rel=0.015) and J[1] == 0.0241 and J[2] == 0.0446  # y, z inherited
    assert "time_constant_s = 0.05   # measured" in child.read_text()
    # a copy somewhere the relative base does not exist would not load: refused
    elsewhere = tmp_path / "sub"
    elsewhere.mkdir()
    rc, _, err = run(capsys, "inertia", tmp_path / "x.csv", "--vehicle", child, "-o", elsewhere / "c.toml")
    assert_one_line_error(rc, err, "would not load", "base.toml")
    assert not (elsewhere / "c.toml").exists() and list(elsewhere.iterdir()) == []  # no temporary left behind


def test_many_dropouts_and_few_dead_band_samples(tmp_path):
    """Drop-outs (zeros at speed) outnumbering the dead-band samples are still just outliers."""
    pwm, w = S.esc_map_samples(np.random.default_rng(12), step_us=25.0, n_dropouts=3)
    res = fit_esc_map(pwm, w, reversible=True)
    assert res.fwd.n_dropouts + res.rev.n_dropouts == 3
    near_truth_far_from_shipped(res.fwd.coeffs[2], S.TRUE_MAP_FWD[2], S.HEX550_MAP_FWD[2], abs=4.0)
