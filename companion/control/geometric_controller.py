"""One control tick of the geometric attitude mode (vehicle file `[control] attitude =
"geometric"`, docs/equations.md §9): translational EHGO and law as in the Euler mode, then the desired
attitude, the R^18 rotational observer, the desired-attitude observer and Lee's law, then
the same allocation, ESC map and ESC model.

It composes pure pieces (`ehgo`, `so3_ehgo`, `position_control`, `geometric_attitude`,
`tilt_error`) and the Euler tick's steps from the wrench to the rotors
(`companion.control.actuation`: allocation, pulses, ESC model, thrust trim), and owns no
maths of its own. The input is
the attitude quaternion (w, x, y, z, FRD body -> NED, as ATTITUDE_QUATERNION and
`vehicle_attitude` carry it); Euler angles never enter the attitude loop, so it flies any
attitude, upside down included.

Order within a tick (measurement at t_k), as in `companion.control.controller`:
 1. translational observer corrected with the measured position (when a new sample came);
    saturated estimates -> `f_t` (docs/equations.md §4, §5.5), tilt-limited;
 2. `Rd` from `f_t` and the yaw reference [2.63-2.65]; both SO(3) observers corrected (the
    attitude observer with the measured R, projected, App. D; the desired-attitude
    observer with Rd); `Omega_b^`, `sigma_I^`, `Omega_bd^`, `Omega_bd'^` (saturated);
    Lee's torque [2.61] and the thrust along the measured thrust axis;
 3. allocation, rotor speeds, whole-microsecond pulses, the speeds they settle at;
 4. ESC model over the tick; observers propagated with the mean force over the tick.
On the first tick after `reset` both SO(3) observers start at what they measure (R, Rd at
rest), so taking over a tumbling vehicle does not start from a wrong attitude.

Failure-mode families (failure detection, docs/equations.md §7) stay with the Euler mode: the geometric
mode runs the nominal model only (`GeometricFlightController` refuses more).

Frames and units: positions m NED, R body FRD -> NED, rates rad/s, torques N m FRD, forces
N, rotor speeds rad/s, pulses us.
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel
from companion._kernels.record import Record
from companion.config.vehicle import Vehicle
from companion.control.actuation import ALLOC_WLS, allocate_pulses, esc_step, trim_step
from companion.control.controller import ControllerOptions, FlightController, reference_error_block
from companion.control.geometric_attitude import attitude_error, desired_attitude, lee_torque, thrust_along_axis
from companion.control.position_control import MIN_THRUST_FRACTION, acceleration_command, limit_tilt
from companion.control.tilt_error import tilt_error
from companion.estimation import ehgo, so3_ehgo
from companion.models.rotation import matTvec3, rotation_from_quat


@kernel
def _saturate_norm(v: np.ndarray, bound: float) -> np.ndarray:
    """v shortened to |v| <= bound (direction kept: a rate or disturbance vector on SO(3)
    has no preferred axes to clip per component)."""
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return v * (bound / n) if n > bound else v.copy()


@kernel
def geometric_tick(params: np.ndarray, state: np.ndarray, output: np.ndarray, p_meas: np.ndarray,
                   has_position: bool, q: np.ndarray, ref: np.ndarray, psi_r: float) -> None:
    P, S, O = params[0], state[0], output[0]
    n = S.w_model.shape[0]
    dist = 1.0 if P.use_disturbance else 0.0
    R = rotation_from_quat(q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]))

    # 1: translational observer and law (the Euler mode's, model 0)
    Xt = S.Xt[0]
    if has_position:
        ehgo.correct(Xt, p_meas, P.Lc_t)
    rho1, rho2, sig, _ = reference_error_block(P, Xt, ref)
    f_t = limit_tilt(acceleration_command(rho1, rho2, dist * sig, ref[2], P.gamma1, P.gamma2, P.gravity),
                     P.max_tilt, P.gravity)
    O.f_t[0] = f_t

    # 2: desired attitude, SO(3) observers, Lee's law
    Rd = desired_attitude(f_t, psi_r)
    if not S.so3_started:
        for i in range(3):
            for a in range(3):
                S.Xg[3 * i + a, 0] = R[a, i]
                S.Xd[3 * i + a, 0] = Rd[a, i]
        S.Xg[:, 1:] = 0.0
        S.Xd[:, 1:] = 0.0
        S.so3_started = True
    so3_ehgo.update_attitude_observer(S.Xg, R, P.Lc_r)
    ehgo.correct(S.Xd, so3_ehgo.flatten(Rd), P.Lc_d)
    R_hat = so3_ehgo.columns(S.Xg, 0)
    omega_b = _saturate_norm(matTvec3(R_hat, so3_ehgo.inertial_rate(R_hat, so3_ehgo.columns(S.Xg, 1))), P.sat_r[1])
    sigma_I = _saturate_norm(so3_ehgo.disturbance(R, S.Xg), P.sat_r[2])
    omega_d, omega_d_dot = so3_ehgo.desired_rates(Rd, S.Xd)
    omega_d = _saturate_norm(omega_d, P.sat_r[1])
    omega_d_dot = _saturate_norm(omega_d_dot, P.sat_desired_accel)
    tau, e_R, e_W = lee_torque(R, Rd, omega_b, omega_d, omega_d_dot, dist * sigma_I, P.inertia, P.kR, P.kW,
                               P.half_angle)
    u_ref = thrust_along_axis(f_t, R, P.mass, MIN_THRUST_FRACTION * P.mass * P.gravity)
    O.psi = attitude_error(R, Rd)
    O.e_R[:] = e_R
    O.e_W[:] = e_W
    O.omega_b[:] = omega_b
    O.omega_bd[:] = omega_d
    O.sigma_I[:] = sigma_I
    O.R_d[:] = Rd
    # Z-Y-X Euler angles of Rd: the Euler-mode reference channel, for logs and metrics only
    O.eta_r[0, 0] = math.atan2(Rd[2, 1], Rd[2, 2])
    O.eta_r[0, 1] = math.asin(min(1.0, max(-1.0, -Rd[2, 0])))
    O.eta_r[0, 2] = math.atan2(Rd[1, 0], Rd[0, 0])
    O.thrust_ref[0] = u_ref
    O.spin_rate = omega_b[2]
    O.tilt_error = tilt_error(f_t, R[:, 2])

    # 3: allocation and the pulses (as the Euler mode's)
    u = np.empty(4)
    u[0] = u_ref + S.trim
    u[1:] = tau
    O.torque[:] = tau
    allocate_pulses(P, S, O, u, 0, P.alloc_method[0] == ALLOC_WLS, P.hessian[0], P.wls_weights[0])

    # 4: ESC model, trim, propagation with the input the vehicle receives (as the Euler mode's)
    f_bar = esc_step(P, S, O)
    trim_step(P, S, O, f_bar, 0)
    u_bar = np.zeros(4)
    for i in range(4):
        for j in range(n):
            u_bar[i] += P.effectiveness[0, i, j] * f_bar[j]
    phi_t = -(u_bar[0] / P.mass) * R[:, 2]
    phi_t[2] += P.gravity
    ehgo.propagate(Xt, phi_t, P.Phi_t, P.Gamma_t)
    so3_ehgo.propagate_attitude_observer(S.Xg, R, u_bar[1:].copy(), P.inertia, P.Phi_r, P.Gamma_r)
    ehgo.propagate(S.Xd, np.zeros(9), P.Phi_d, P.Gamma_d)


class GeometricFlightController(FlightController):
    """The Euler controller's translational EHGO, allocation and ESC model with the
    attitude flown on SO(3) (module docstring). Same interface; `step` needs the quaternion."""

    def __init__(self, vehicle: Vehicle, options: ControllerOptions = ControllerOptions()) -> None:
        if len(options.modes) != 1 or options.modes[0] != 0:
            raise ValueError("the geometric attitude mode flies the nominal model only: failure detection "
                             "(a family of failure-mode models) needs [control] attitude = \"euler\"")
        super().__init__(vehicle, options)
        c, obs = vehicle.control, vehicle.observer
        d = obs.desired_attitude or obs.rotation  # (an ObserverParams built without it: the rotation block's)
        self.desired_design = ehgo.design_chain(d.alpha, d.eps, self.period_s, 2, options.discretisation)
        if len(obs.rotation.alpha) != 3:
            raise ValueError("the geometric attitude mode needs a third-order rotation chain ([observer.rotation] "
                             f"alpha with 3 gains, got {len(obs.rotation.alpha)})")
        kR, kW = c.geometric_gains, c.geometric_gains_yaw
        self.params = _extended(self.params, kR=np.array([kR[0], kR[0], kW[0]]), kW=np.array([kR[1], kR[1], kW[1]]),
                                Phi_d=self.desired_design.Phi, Gamma_d=self.desired_design.Gamma,
                                Lc_d=self.desired_design.Lc, sat_desired_accel=obs.sat_desired_angular_accel,
                                half_angle=c.geometric_error == "half-angle")
        order_d = len(d.alpha)
        self.state = _extended(self.state, Xg=np.zeros((9, 3)), Xd=np.zeros((9, order_d)), so3_started=False)
        self.output = _extended(self.output, psi=0.0, e_R=np.zeros(3), e_W=np.zeros(3), omega_b=np.zeros(3),
                                omega_bd=np.zeros(3), sigma_I=np.zeros(3), R_d=np.eye(3))

    def reset(self, position: np.ndarray, velocity: np.ndarray, rotor_speeds: np.ndarray, yaw: float = 0.0) -> None:
        super().reset(position, velocity, rotor_speeds, yaw)
        self.state.set("so3_started", False)  # the SO(3) observers start from the first measurement

    def switch_to(self, mode: int) -> None:
        raise ValueError("the geometric attitude mode has no failure modes to switch to")

    def step(self, position: np.ndarray | None, eta: np.ndarray, ref: np.ndarray, psi_r: float, psi_r_dot: float,
             quaternion: np.ndarray | None = None) -> Record:
        """One tick on the attitude quaternion (w, x, y, z, FRD -> NED); `eta` is not used
        (the Euler reference output `eta_r` is Rd's angles, for logs)."""
        if quaternion is None:
            raise ValueError("the geometric attitude mode needs the attitude quaternion")
        has_position = position is not None
        geometric_tick(self.params.array, self.state.array, self.output.array,
                       position if has_position else self._no_position, has_position,
                       quaternion, ref, psi_r)
        return self.output

    # -- accessors (companion.control.interface.Controller) ------------------------------
    @property
    def flown_rotational_disturbance(self) -> np.ndarray:
        return self.output.sigma_I.copy()  # the SO(3) observer's (inertial) estimate

    def take_over_from(self, other: FlightController) -> None:
        """As `FlightController.take_over_from`; the SO(3) observers start at the next
        measured attitude."""
        super().take_over_from(other)
        self.state.set("so3_started", False)


def _extended(record: Record, **fields) -> Record:
    """A new record with the fields of `record` (values copied) and `fields` added."""
    names = record.array.dtype.names
    return Record(**{name: record.array[name][0] for name in names}, **fields)

