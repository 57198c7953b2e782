"""Geometric flight on SO(3) (docs/equations.md §9, issue 15): the R^18 observer, the desired-attitude
observer, Lee's law, and two seed flights in-process."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config.validated_toml import ConfigError
from companion.config.vehicle import load_vehicle, load_vehicle_text
from companion.control.geometric_attitude import attitude_error, desired_attitude, lee_torque
from companion.estimation import ehgo, so3_ehgo
from companion.models.rotation import quat_from_rotvec, rotation_from_quat


def _rotation(v) -> np.ndarray:
    return rotation_from_quat(quat_from_rotvec(np.asarray(v, float)))


def _skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _vee(S):
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def test_column_observer_is_stable_at_the_seeds_eps_and_rate_and_converges():
    """The nine column chains share the rotation chain's exact, pole-matched design
    (docs/equations.md §5.4): discrete error poles inside the unit circle at eps = 0.025, 100 Hz, and
    an estimate of R', sigma_I that converges on a rigid body spun by a known torque."""
    v = load_vehicle("hex550-geometric")
    T = 1.0 / v.control.rate_hz
    d = ehgo.design_chain(v.observer.rotation.alpha, v.observer.rotation.eps, T, 2, "exact")
    assert d.spectral_radius < 1.0
    assert np.allclose(np.sort(np.abs(np.linalg.eigvals(d.error_matrix))),
                       np.sort(np.abs(np.exp(ehgo.continuous_poles(d.alpha, d.eps) * T))), atol=1e-9)

    J = v.inertia
    sigma_I = np.array([0.8, -0.5, 0.3])  # constant inertial angular-acceleration disturbance
    R, w_b = _rotation([0.3, -0.2, 0.5]), np.array([1.0, -0.5, 0.2])
    w_0 = np.array([0.4, -0.3, 0.2])
    X = so3_ehgo.initial_state(R, 3)  # at rest: the rates and the disturbance are to be found
    h = T / 20
    for k in range(300):
        # a known torque that keeps the body turning slowly (so sigma_I x r_i, which the
        # third-order chains model as constant, changes slowly: its lag is eps a2/a3 = 0.125 s)
        tau = np.cross(w_b, J * w_b) - 3.0 * J * (w_b - w_0)
        so3_ehgo.update_attitude_observer(X, R, d.Lc)
        R_hat = so3_ehgo.columns(X, 0)
        assert np.allclose(R_hat.T @ R_hat, np.eye(3), atol=1e-12) and np.linalg.det(R_hat) > 0
        so3_ehgo.propagate_attitude_observer(X, R, tau, J, d.Phi, d.Gamma)
        for _ in range(20):  # the true body, integrated finely
            w_dot = (tau - np.cross(w_b, J * w_b)) / J + R.T @ sigma_I
            R = R @ _rotation(w_b * h)
            w_b = w_b + h * w_dot
    so3_ehgo.update_attitude_observer(X, R, d.Lc)
    R_hat = so3_ehgo.columns(X, 0)
    w_hat = R_hat.T @ so3_ehgo.inertial_rate(R_hat, so3_ehgo.columns(X, 1))
    assert np.linalg.norm(w_hat - w_b) < 0.02  # rad/s
    assert np.linalg.norm(so3_ehgo.disturbance(R, X) - sigma_I) < 0.1  # rad/s^2


def test_projection_keeps_R_a_rotation_and_its_rate_tangent():
    rng = np.random.default_rng(3)
    X = np.zeros((9, 3))
    R = _rotation([2.5, -1.0, 0.7])
    X[:, 0] = so3_ehgo.flatten(R + 0.05 * rng.standard_normal((3, 3)))
    X[:, 1] = rng.standard_normal(9)
    so3_ehgo.project(X)
    R_hat, R_dot = so3_ehgo.columns(X, 0), so3_ehgo.columns(X, 1)
    assert np.allclose(R_hat.T @ R_hat, np.eye(3), atol=1e-12)
    assert np.linalg.det(R_hat) == pytest.approx(1.0)
    assert np.linalg.norm(R_hat - R) < 0.15  # the nearest rotation, not any rotation
    A = R_hat.T @ R_dot
    assert np.allclose(A, -A.T, atol=1e-12)  # R^T R' skew: each r_i' is orthogonal to r_i
    # a reflection (det -1) is projected to a rotation too
    X[:, 0] = so3_ehgo.flatten(np.diag([1.0, 1.0, -1.0]) @ R)
    so3_ehgo.project(X)
    assert np.linalg.det(so3_ehgo.columns(X, 0)) == pytest.approx(1.0)


def test_desired_attitude_is_right_handed_and_points_the_thrust():
    assert np.allclose(desired_attitude(np.array([0.0, 0.0, -9.81]), 0.0), np.eye(3))
    rng = np.random.default_rng(1)
    for _ in range(50):
        f = rng.standard_normal(3) * 5 + np.array([0.0, 0.0, -9.81])
        psi = rng.uniform(-math.pi, math.pi)
        Rd = desired_attitude(f, psi)
        assert np.allclose(Rd.T @ Rd, np.eye(3), atol=1e-12)
        assert np.linalg.det(Rd) == pytest.approx(1.0)  # the handedness check of docs/equations.md §9
        assert np.allclose(-Rd[:, 2], f / np.linalg.norm(f))  # thrust (along -b3) along f_t
        p = np.array([math.cos(psi), math.sin(psi), 0.0])  # heading point: b1d in the plane of b3d and p
        assert abs(Rd[:, 1] @ p) < 1e-12 and Rd[:, 0] @ p > 0


def test_attitude_error_psi():
    R = _rotation([0.2, -0.4, 1.1])
    assert attitude_error(R, R) == pytest.approx(0.0, abs=1e-15)
    for angle in (0.3, 1.5, math.pi):
        Rd = R @ _rotation(np.array([0.0, 0.6, 0.8]) * angle)
        assert attitude_error(R, Rd) == pytest.approx(1 - math.cos(angle))  # tr(I - Rd^T R)/2
    seed_R0 = np.array([[1, 0, 0], [0, -0.9995, -0.0314], [0, 0.0314, -0.9995]])
    assert attitude_error(seed_R0, np.eye(3)) == pytest.approx(1.9995)  # "starts near 2"


@pytest.mark.parametrize("half_angle", [False, True])
def test_lee_law_gives_the_linear_error_dynamics(half_angle):
    """With the plant `J W' = tau - W x J W + J R^T sigma_I`, the law makes
    e_W' = -kR e_R - kW e_W exactly [2.61]; checked by finite differences along the flow."""
    J = np.array([0.0228, 0.0241, 0.0446])
    kR, kW = np.array([150.0, 150.0, 40.0]), np.array([25.0, 25.0, 20.0])
    sigma_I = np.array([0.7, -1.2, 0.4])
    R, w = _rotation([0.4, -0.3, 0.9]), np.array([0.5, -1.0, 0.3])

    def desired(t):  # a smooth desired attitude with its body rate and acceleration
        v = np.array([0.3 * math.sin(t), 0.2 * math.cos(2 * t), 0.5 * t])
        return _rotation(v)

    def body_rate(t, dt=1e-6):  # Omega_bd = S^-1(Rd^T Rd')
        return _vee(desired(t).T @ (desired(t + dt) - desired(t - dt)) / (2 * dt))

    def rates(t, dt=1e-4):
        return desired(t), body_rate(t), (body_rate(t + dt) - body_rate(t - dt)) / (2 * dt)

    def errors(t, R, w):
        Rd, wd, wd_dot = rates(t)
        tau, e_R, e_W = lee_torque(R, Rd, w, wd, wd_dot, sigma_I, J, kR, kW, half_angle)
        return tau, e_R, e_W

    t, h = 0.3, 1e-4
    tau, e_R, e_W = errors(t, R, w)
    w_dot = (tau - np.cross(w, J * w)) / J + R.T @ sigma_I
    R2, w2 = R @ _rotation(w * h), w + h * w_dot
    _, _, e_W2 = errors(t + h, R2, w2)
    assert np.allclose((e_W2 - e_W) / h, -kR * e_R - kW * e_W, atol=2e-3 * np.abs(kR * e_R).max())
    # and the uncompensated disturbance would show
    tau0, _, _ = lee_torque(R, rates(t)[0], w, *rates(t)[1:], np.zeros(3), J, kR, kW, half_angle)
    assert np.linalg.norm((tau0 - tau) / J - R.T @ sigma_I) < 1e-9


def test_half_angle_error_is_large_upside_down():
    J, k = np.array([0.0228, 0.0241, 0.0446]), np.full(3, 150.0)
    seed_R0 = np.array([[1, 0, 0], [0, -0.9995, -0.0314], [0, 0.0314, -0.9995]])
    z = np.zeros(3)
    printed = np.linalg.norm(lee_torque(seed_R0, np.eye(3), z, z, z, z, J, k, k, False)[1])
    scaled = np.linalg.norm(lee_torque(seed_R0, np.eye(3), z, z, z, z, J, k, k, True)[1])
    assert printed < 0.04 and scaled > 1.9  # sin(1.8 deg) against 2 sin(89.1 deg)


def test_vehicle_file_switch_is_validated(tmp_path):
    assert load_vehicle("hex550").control.attitude == "euler"
    v = load_vehicle("hex550-geometric")
    assert v.control.attitude == "geometric" and v.control.geometric_error == "half-angle"
    with pytest.raises(ConfigError, match=r"attitude.*'euler', 'geometric'|attitude"):
        load_vehicle_text('extends = "hex550"\n[control]\nattitude = "quaternion"\n', tmp_path / "v.toml")
    with pytest.raises(ConfigError, match="attitude_law"):
        load_vehicle_text('extends = "hex550"\n[control]\nattitude = "geometric"\nattitude_law = "reduced"\n',
                          tmp_path / "v.toml")


def test_seed_inverted_start_and_circle_in_process():
    """The seed's two SO(3) flights (docs/equations.md §9), shipped as scenarios."""
    from sitl.inprocess import simulate
    from sitl.scenario import load_scenario

    flip = simulate(load_scenario("flip-recovery").with_mission(duration_s=4.0)).metrics
    assert flip["psi_start"] > 1.99
    assert flip["recovery_time_s"] is not None and flip["recovery_time_s"] < 3.0
    assert not flip["ground_contact"] and flip["altitude_loss_m"] < 2.0
    assert flip["psi_final"] < 0.01

    circle = simulate(load_scenario("so3-circle").with_mission(duration_s=8.0)).metrics
    assert circle["psi_max_after_2s"] < 0.01
    assert circle["position_rms_after_2s_m"] < 0.05


def test_flip_recovery_switches_to_the_geometric_mode_and_logs_it(tmp_path):
    """An Euler-mode vehicle with `flip_recovery_tilt_deg` taken over upside down: the
    geometric controller takes over at once, recovers, and the switch is an event in the
    MCAP log (read back with the log reader)."""
    from companion.review.metrics import events
    from companion.review.reader import read_flight
    from sitl.inprocess import simulate
    from sitl.scenario import load_scenario

    log = tmp_path / "flip.mcap"
    m = simulate(load_scenario("flip-recovery-switch").with_mission(duration_s=3.0), log_path=log).metrics
    assert m["flip_recovery_at_s"] == 0.0
    assert m["recovery_time_s"] is not None and m["recovery_time_s"] < 3.0 and not m["ground_contact"]
    flight = read_flight(log)
    assert [kind for _, kind, _ in events(flight)].count("flip_recovery") == 1
    psi = flight.get("/attitude/geometric").num("psi")
    assert psi[0] > 1.99 and psi[-1] < 0.01


def test_random_tumbling_starts_are_in_range_and_reproducible():
    from sitl.campaign import load_campaign, random_tumble

    starts = [random_tumble(seed) for seed in range(1, 31)]
    assert starts == [random_tumble(seed) for seed in range(1, 31)]
    for (roll, pitch, yaw), rates in starts:
        assert 120.0 <= max(abs(roll), abs(pitch)) <= 180.0 and min(abs(roll), abs(pitch)) == 0.0
        assert -180.0 <= yaw <= 180.0 and np.linalg.norm(rates) <= 3.0
    runs = load_campaign("tumble-starts").runs
    assert len(runs) == 30 and all(r.random_start and r.rotor == 0 for r in runs)


def test_ramped_figure_eight_starts_and_ends_at_rest_with_consistent_derivatives():
    from companion.flight.trajectory import FigureEight

    f = FigureEight(np.array([0.0, 0.0, -3.0]), (8.0, 2.0), 4.0, ramp_s=4.0, cruise_s=4.0)
    # at rest (velocity, acceleration, jerk; the snap jumps at the ramp ends)
    assert np.allclose(f.sample(0.0)[0][1:4], 0.0) and np.allclose(f.sample(12.0)[0][1:4], 0.0)
    h = 1e-6
    for t in (0.7, 3.9, 6.0, 9.3, 11.5):
        a, b = f.sample(t)[0], f.sample(t + h)[0]
        assert np.allclose((b[:4] - a[:4]) / h, a[1:], atol=1e-3 * max(1.0, np.abs(a[1:]).max()))
    steep = max(np.linalg.norm(f.sample(t)[0][2]) for t in np.linspace(4.0, 8.0, 81))
    assert steep > 9.81 * math.tan(math.radians(60.0))  # the cruise needs more than 60 deg of tilt


def test_the_mavlink_link_drives_geometric_ticks_with_the_quaternion():
    """ATTITUDE_QUATERNION (not ATTITUDE) is streamed and reaches the runtime as the
    quaternion with its Euler angles, in the geometric mode only."""
    from companion.links.fc.mavlink import MavlinkFcLink
    from companion.models.rotation import euler_from_quat, quat_from_euler
    from firmware_bridge.protocol import make_mavlink

    got = []

    class Events:
        def on_attitude(self, t, eta, rx_wall, quaternion=None):
            got.append((t, eta, quaternion))

    for name, streams in (("hex550-geometric", {30: -1, 31: 10_000}), ("hex550", {30: 10_000, 31: -1})):
        link = MavlinkFcLink("udpout:127.0.0.1:1", load_vehicle(name))
        try:
            asked = {int(p[0]): p[1] for _, p, _ in link.stream_requests(0.01) if int(p[0]) in (30, 31)}
            assert asked == streams
            link._events = Events()
            fc = make_mavlink(srcSystem=1, srcComponent=1)
            q = quat_from_euler(2.9, -0.4, 1.0)
            msg = fc.attitude_quaternion_encode(1234, *q.tolist(), 0.0, 0.0, 0.0)
            link._on_message(fc.decode(bytearray(msg.pack(fc))), 0.0)
        finally:
            link.close()
    t, eta, quaternion = got[0]
    assert t == pytest.approx(1.234) and np.allclose(quaternion, q, atol=1e-7)
    assert np.allclose(eta, euler_from_quat(q), atol=1e-6)
