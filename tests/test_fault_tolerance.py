"""Fault tolerance on every airframe (issue 13): the reconfiguration chosen from the
attainable wrench, reduced-attitude control of a spinning vehicle, the recovery landing,
and the flight controller told what to do when the companion must stop with a rotor out.

The closed-loop flights are short and shared through module-scoped fixtures; the full
matrices are campaigns (`companion campaign fault-tolerance-*`, docs/fault-tolerance.md)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.config.vehicle import GRAVITY, load_vehicle
from companion.control.reduced_attitude import reduced_attitude_command
from companion.fault.reconfiguration import choose, for_vehicle, yaw_range
from companion.fault.recovery import mode_config
from companion.flight.plan import LAND_BELOW_GROUND_M, MissionPlan, recovery_landing
from companion.flight import trajectory as traj
from companion.models.mixer import opposite_rotor
from companion.models.rotation import rotation_from_euler
from sitl.inprocess import simulate
from sitl.scenario import Failure, load_scenario


# -- the reconfiguration, from geometry and limits ----------------------------------------

@pytest.mark.parametrize("name", ["quad-x", "hex550", "octo-x"])
def test_reconfiguration_for_every_single_rotor(name):
    """Octo: seven rotors hold yaw both ways at hover, so yaw is kept. Hex: five rotors
    without reversal make yaw torque of one sign only (one end of the interval is 0), so
    yaw is given up and the opposite rotor stopped (zero yaw torque at level hover). Quad:
    three rotors cannot hover level at all without a yaw torque of b m g; yaw is given up
    and no further rotor can be stopped (two would not span roll and pitch)."""
    v = load_vehicle(name)
    n = v.n_rotors
    need = 3.0 * v.inertia[2]
    for rotor in range(1, n + 1):
        c = for_vehicle(v, rotor)
        assert c.failed_rotor == rotor and rotor in c.stopped
        cfg = mode_config(v, rotor, "auto")
        assert cfg.f_min[rotor - 1] == cfg.f_max[rotor - 1] == 0.0
        assert cfg.yaw_free == (not c.keep_yaw)
        if name == "octo-x":
            assert c.keep_yaw and c.stopped == (rotor,)
            assert c.yaw_range.tau_min < -need and c.yaw_range.tau_max > need
            assert cfg.weights[3] > 0.0 and np.count_nonzero(cfg.f_max) == n - 1
        elif name == "hex550":
            assert not c.keep_yaw
            assert set(c.stopped) == {rotor, opposite_rotor(rotor, n)}
            assert min(abs(c.yaw_range.tau_min), abs(c.yaw_range.tau_max)) < 1e-6  # one-sided
            assert max(abs(c.yaw_range.tau_min), abs(c.yaw_range.tau_max)) > 1.0
            assert c.hover_yaw_accel_rad_s2 < 1e-6
            assert cfg.weights[3] == 0.0 and np.count_nonzero(cfg.f_max) == n - 2
        else:
            assert not c.keep_yaw and c.stopped == (rotor,)
            assert c.hover_yaw_accel_rad_s2 == pytest.approx(v.drag_ratio_m * v.mass_kg * GRAVITY / v.inertia[2], rel=1e-6)
            assert np.count_nonzero(cfg.f_max) == n - 1


def test_reconfiguration_follows_the_limits_not_the_airframe_name():
    """The same octo geometry with a quarter of the drag ratio (yaw torque per newton) can
    no longer hold yaw both ways; the same hex with reversible rotors (lower bound below
    zero) could. Nothing is looked up by layout."""
    v = load_vehicle("octo-x")
    M = v.mixer.copy()
    M[3] *= 0.25
    n = v.n_rotors
    weak = choose(M, v.inertia[2], v.mass_kg, np.full(n, v.min_force_n), np.full(n, v.max_force_n), 3)
    assert not weak.keep_yaw
    h = load_vehicle("hex550")
    rev = choose(h.mixer, h.inertia[2], h.mass_kg, np.full(6, -2.0), np.full(6, h.max_force_n), 4)
    assert rev.keep_yaw


def test_yaw_range_is_the_attainable_interval():
    """The linear programme's ends are attained by a feasible force vector, and nothing
    beyond them is: random feasible level-hover allocations stay inside."""
    v = load_vehicle("octo-x")
    n = v.n_rotors
    lo, hi = np.full(n, v.min_force_n), np.full(n, v.max_force_n)
    lo[2] = hi[2] = 0.0
    r = yaw_range(v.mixer, lo, hi, v.mass_kg * GRAVITY)
    rng = np.random.default_rng(3)
    idx = [j for j in range(n) if j != 2]
    A = v.mixer[:3, idx]
    null = np.linalg.svd(A)[2][3:]  # level-hover null space of the rotors left
    f0 = np.linalg.pinv(A) @ np.array([v.mass_kg * GRAVITY, 0.0, 0.0])
    seen = []
    for _ in range(4000):
        f = np.zeros(n)
        f[idx] = f0 + rng.normal(size=null.shape[0]) @ null * rng.uniform(0.0, 4.0)
        if (f >= lo - 1e-9).all() and (f <= hi + 1e-9).all():
            seen.append(v.mixer[3] @ f)
    assert len(seen) > 100
    assert r.tau_min - 1e-9 <= min(seen) and max(seen) <= r.tau_max + 1e-9
    assert r.tau_min < 0.0 < r.tau_max


# -- the reduced-attitude law -------------------------------------------------------------

def _fly_attitude(spin: float, tilt0_deg: float, sigma: np.ndarray, t_end: float = 2.0) -> tuple[float, float]:
    """A rigid body J Omega' = tau - Omega x J Omega + sigma (body), flown by the law with
    the true rates and disturbance, from a tilt of `tilt0_deg` while spinning at `spin`
    rad/s. Returns the final tilt error (deg) and spin rate."""
    J = np.array([0.0228, 0.0241, 0.0446])
    R = rotation_from_euler(math.radians(tilt0_deg), 0.0, 0.0).copy()
    omega = np.array([0.0, 0.0, spin])
    f_t = np.array([0.0, 0.0, -GRAVITY])
    dt = 1e-3
    err = math.nan
    for _ in range(int(t_end / dt)):
        out = reduced_attitude_command(R, omega, f_t, np.zeros(3), sigma, J, 1.8, 2.0, 20.0, 1.0, np.zeros(3))
        tau = out[:3]
        err = math.degrees(out[4])
        omega = omega + dt * ((tau - np.cross(omega, J * omega)) / J + sigma)
        w = omega * dt
        th = np.linalg.norm(w)
        K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / max(th, 1e-12)
        R = R @ (np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K)
    return err, omega[2]


@pytest.mark.parametrize("spin", [0.0, 25.0])
def test_reduced_attitude_levels_the_thrust_axis_at_any_spin(spin):
    """From 25 deg of tilt, with a body disturbance the law is given, at rest and spinning
    at 25 rad/s (faster than the chapter 3 hexrotor gets): the thrust axis is back within
    0.5 deg in 3 s (the slow pole of beta = (40, 20) is at 2.3 rad/s), and the spin is left alone (no yaw torque)."""
    sigma = np.array([3.0, -2.0, 0.0])
    err, r = _fly_attitude(spin, 25.0, sigma, t_end=3.0)
    assert err < 0.5
    assert r == pytest.approx(spin, abs=0.01)


def test_reduced_attitude_thrust_is_the_wanted_force_along_the_actual_axis():
    R = rotation_from_euler(math.radians(30.0), 0.0, 1.0).copy()
    f_t = np.array([0.0, 0.0, -GRAVITY])
    out = reduced_attitude_command(R, np.zeros(3), f_t, np.zeros(3), np.zeros(3), np.ones(3), 2.0, 2.0, 20.0, 1.0, np.zeros(3))
    assert out[3] == pytest.approx(2.0 * GRAVITY * math.cos(math.radians(30.0)))
    assert math.degrees(out[4]) == pytest.approx(30.0)


# -- the recovery landing plan ------------------------------------------------------------

def test_recovery_landing_holds_then_descends_to_the_ground_at_the_bounded_speed():
    pattern = traj.Hold(np.array([0.0, 0.0, -2.0]))
    plan = MissionPlan(traj.Sequence([pattern]), 0.0, 30.0, 34.0, 0.0)
    here = np.array([0.4, -0.3, -2.1])
    p = recovery_landing(plan, 12.0, here, 0.5, 2.0, 0.6)
    assert np.allclose(p.reference.sample(12.0)[0][0], here)
    assert np.allclose(p.reference.sample(13.9)[0][0], here)  # the hold
    assert p.track_end_s == pytest.approx(12.0)
    ts = np.linspace(14.0, p.land_end_s, 400)
    v = np.array([p.reference.sample(t)[0][1, 2] for t in ts])
    assert v.max() == pytest.approx(0.6, rel=0.02) and v.min() >= -1e-9
    end = p.reference.sample(p.land_end_s + 5.0)[0][0]
    assert np.allclose(end, [0.4, -0.3, LAND_BELOW_GROUND_M])
    safe = recovery_landing(plan, 12.0, here, 0.5, 2.0, 0.6, safe_point=(3.0, 1.0))
    assert np.allclose(safe.reference.sample(safe.land_end_s + 1.0)[0][0][:2], [3.0, 1.0])


# -- closed loop: shared flights ----------------------------------------------------------

def _fly(scenario: str, vehicle: str | None, rotor: int, at: float, duration: float, **changes) -> dict:
    s = load_scenario(scenario)
    s = s.with_overrides(mission=s.mission.with_overrides(duration_s=duration),
                         failures=(Failure(rotor, at),), **changes)
    v = load_vehicle(vehicle) if vehicle else None
    return simulate(s, vehicle=v, seed=1)


@pytest.fixture(scope="module")
def hex_ch3():
    """The seed hexrotor under chapter 3's disturbances (12 rad/s^2 on yaw), real ESCs,
    rotor 4 lost at 14 s: 0/54 recovered before the reduced-attitude mode."""
    return _fly("seed-ch3", None, 4, 14.0, 16.0)


@pytest.fixture(scope="module")
def octo_ch2():
    return _fly("seed-ch2", "octo-x", 3, 12.0, 14.0)


def test_hexrotor_under_chapter3_spins_and_lands_under_reduced_attitude(hex_ch3):
    m, rec = hex_ch3.metrics, hex_ch3.series
    assert m["isolated_rotor"] == 4 and m["detection_delay_s"] <= 0.06
    assert m["recovered"] and not m["crashed"] and m["max_deviation_after_failure_m"] < 0.6
    assert m["landed"] and m["touchdown_speed_m_s"] <= 1.0
    after = rec["t"] > 14.5
    yaw = np.unwrap(rec["euler"][after, 2])
    assert abs(yaw[-1] - yaw[0]) > 2 * math.pi  # it turned through every heading
    assert "stop_reason" not in m
    # the recovery landing: from the switch on the reference stands over one point and descends
    ref = rec["position_ref"][rec["t"] > 14.2]
    # (down to the ground: the vehicle may touch down a few cm ahead of it)
    assert np.ptp(ref[:, 0]) < 1e-9 and np.ptp(ref[:, 1]) < 1e-9 and ref[-1, 2] > -0.1
    assert m["landing_distance_from_failure_m"] < 1.0


def test_octorotor_keeps_yaw_and_lands(octo_ch2):
    m, rec = octo_ch2.metrics, octo_ch2.series
    assert m["isolated_rotor"] == 3 and m["recovered"] and not m["crashed"]
    assert m["max_deviation_after_failure_m"] <= 0.4
    assert m["landed"] and m["touchdown_speed_m_s"] <= 1.0
    after = rec["t"] > 12.0
    assert np.max(np.abs(rec["euler"][after, 2])) < math.radians(10.0)  # yaw held (reference 0)


def test_a_watchdog_stop_with_a_rotor_out_tells_the_flight_controller_to_terminate():
    """Mocap lost after the failure: the companion must stop, and the FC's position hold
    cannot fly five rotors, so the companion tells it to terminate (forced disarm) instead
    of leaving it to loiter; the run ends at once instead of after the loiter."""
    s = load_scenario("hover")
    mocap = dataclasses.replace(s.mocap, dropouts=((5.0, 1.0),))
    r = _fly("hover", None, 2, 3.0, 8.0, mocap=mocap)
    m = r.metrics
    assert m["isolated_rotor"] == 2
    assert "mocap stale" in m["stop_reason"] and "told to terminate" in m["stop_reason"]
    assert not m["landed"]
    # terminated at once, not after its position hold's time-out (5 s) and a landing
    assert m["fc_disarmed_after_stop_s"] is not None and m["fc_disarmed_after_stop_s"] < 0.2


def test_octorotor_under_chapter3_gives_up_heading_not_attitude():
    """Chapter 3's 12 rad/s^2 on yaw is 1.02 N m on octo-x, its eight rotors make 0.39 N m:
    with the Euler law and the clipped pseudo-inverse it crashes at 1.75 s; with the
    reduced-attitude law and yaw second in the allocation (`attitude_law = "reduced"`) the
    heading goes and the flight does not (octo-x-reduced: octo-x with that law)."""
    s = load_scenario("seed-ch3")
    s = s.with_overrides(mission=s.mission.with_overrides(duration_s=5.0))
    m = simulate(s, vehicle=load_vehicle("octo-x-reduced"), seed=1).metrics
    assert not m["crashed"] and m["landed"] and m["position_rms_m"] < 0.3
    assert "stop_reason" not in m  # nor does the model-consistency watchdog stop it


# -- the quadrotor's tumble and the octorotor's chapter 3 limit (docs/fault-tolerance.md, 4) --

def test_relaxed_hover_keeps_the_thrust_along_a_tilted_axis_up_to_the_level_maximum():
    """RA-5': with rotor 1 of quad-x lost the most thrust without roll or pitch torque is the
    two neighbours at full force (the partner can only add torque); kept along an axis tilted
    60 deg from the wanted one, the thrust is m g / cos 60, where RA-5 would give m g cos 60."""
    v = load_vehicle("quad-x")
    c = for_vehicle(v, 1)
    assert c.level_thrust_max_n == pytest.approx(2.0 * v.max_force_n, rel=1e-6)
    cap = mode_config(v, 1, "auto").hold_thrust_max_n
    assert 0.0 < cap < c.level_thrust_max_n
    assert mode_config(load_vehicle("hex550"), 1, "auto").hold_thrust_max_n == 0.0  # no spin sought: RA-5
    R = rotation_from_euler(math.radians(60.0), 0.0, 0.0).copy()
    f_t = np.array([0.0, 0.0, -GRAVITY])
    args = (R, np.zeros(3), f_t, np.zeros(3), np.zeros(3), v.inertia, v.mass_kg, 2.0, 20.0, 1.0, np.zeros(3))
    assert reduced_attitude_command(*args, cap)[3] == pytest.approx(v.mass_kg * GRAVITY / 0.5)
    assert reduced_attitude_command(*args, 0.0)[3] == pytest.approx(v.mass_kg * GRAVITY * 0.5)
    assert reduced_attitude_command(*args, 10.0)[3] == pytest.approx(10.0)


def test_quadrotor_captures_the_relaxed_hover_and_lands_after_a_rotor_loss_in_hover():
    """quad-x, hover at 1 m, rotor 2 lost at 3 s (isolated in 30 ms). Before the relaxed-hover
    LQR (companion.control.relaxed_hover_lqr) it rode out the tumble and crashed 1.3-1.5 s
    after the failure, 60-75 deg off, drifting away. Now the gain-scheduled LQR about the
    spinning equilibrium catches it: the tilt peaks below 80 deg, the spin builds towards the
    relaxed hover's 29 rad/s, and the recovery landing puts it down within 1 m of where it
    lost the rotor at under 1.5 m/s (issue 13's quadrotor target; docs/fault-tolerance.md, 4.2)."""
    r = _fly("hover", "quad-x", 2, 3.0, 4.0)
    m, rec = r.metrics, r.series
    assert m["isolated_rotor"] == 2 and m["detection_delay_s"] <= 0.04
    assert not m["crashed"] and m["recovered"]
    tumble = (rec["t"] > 3.0) & (rec["t"] < 4.0)
    assert np.degrees(rec["tilt"][tumble]).max() < 80.0
    assert m["spin_rate_max_rad_s"] > 0.8 * 29.3  # it spins into the relaxed hover
    assert m["landed"] and m["touchdown_speed_m_s"] <= 1.5
    assert m["landing_distance_from_failure_m"] <= 1.0
    # down and disarmed with the plan (2 s hold, 1 m descent: about 9.1 s), not hovering a
    # centimetre above the ground (without the vertical integral: 18.9 s)
    assert m["duration_s"] < 10.0
    assert "stop_reason" not in m


def test_octorotor_yaw_authority_is_below_chapter3_even_with_every_rotor():
    """The documented limit of the octo-x chapter 3 case, from geometry and limits (RC-1 with
    no rotor lost): chapter 3 puts 12 rad/s^2 on yaw, 12 J_z N m, and all eight rotors of
    octo-x make well under that at hover, either way."""
    v = load_vehicle("octo-x")
    s = load_scenario("seed-ch3")
    n = v.n_rotors
    r = yaw_range(v.mixer, np.full(n, v.min_force_n), np.full(n, v.max_force_n), v.mass_kg * GRAVITY)
    d = s.rotation_disturbance
    need = (float(np.abs(d.amplitude[:, 2]).sum()) + abs(float(d.constant[2]))) * v.inertia[2]  # its peak yaw torque
    assert need == pytest.approx(12.0 * 0.085)
    assert r.feasible and max(abs(r.tau_min), abs(r.tau_max)) < 0.5 * need


def test_octorotor_gives_up_heading_by_itself_when_every_rotor_together_cannot_hold_it():
    """octo-x keeps the Euler law (the better tracker in calm air) until its absolute chain
    sees a yaw disturbance beyond 0.8 of what all eight rotors answer at hover (4.5 rad/s^2):
    under chapter 3 it then flies on the reduced-attitude heading law, as octo-x-reduced does
    from the start, instead of crashing at 1.75 s; under chapter 2 (1 rad/s^2) it never
    switches (test_octorotor_keeps_yaw_and_lands)."""
    s = load_scenario("seed-ch3")
    s = s.with_overrides(mission=s.mission.with_overrides(duration_s=5.0))
    m = simulate(s, vehicle=load_vehicle("octo-x"), seed=1).metrics
    assert not m["crashed"] and m["landed"] and m["position_rms_m"] < 0.35
    assert "stop_reason" not in m
