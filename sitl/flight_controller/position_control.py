"""The emulated flight controller's own position controller: what flies the vehicle when
the companion does not (position hold, landing), like PX4's multicopter cascade.

    position P -> velocity PI -> thrust vector -> attitude P -> rate PID -> mixer

Position and velocity are NED (m, m/s); the thrust vector gives the desired body z axis
and, with the heading setpoint, the desired attitude; the attitude error is the
geometric one (`e_R = vee(R_d^T R - R^T R_d) / 2`, body frame, rad); rates are FRD
(rad/s). Without a horizontal position estimate the horizontal loops are off and the
attitude is held level. In a landing the vertical loop tracks a descent speed instead
of the hold altitude.

Its mixer is its own: the minimum-energy pseudo-inverse of the vehicle's effectiveness
matrix M (`companion.models.mixer`), rotor forces clipped to forward thrust between an idle
force and the rotor's maximum, then rotor speed and ESC pulse from the vehicle file's
maps. Gains scale with the vehicle's mass, inertia and ESC time constant (`for_vehicle`),
so one design flies the shipped quad, hex and octo.

Pure: arrays in, pulses out; the integrators and the previous rates are the only state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.models.mixer import min_energy_inverse
from companion.models.rotation import cross, rotation_from_quat
from companion.config.vehicle import GRAVITY, Vehicle
from sitl.flight_controller.estimator import FcEstimate

IDLE_FORCE_FRACTION = 0.05  # idle rotor force, as a fraction of the hover force per rotor
LAND_SPEED_M_S = 0.5  # AUTO.LAND descent speed (down)


@dataclass(frozen=True)
class Setpoint:
    """What to hold. `position` NED (m): x, y are used when the estimate has a horizontal
    position; z unless `descend_m_s` (m/s, down positive) is given. `yaw` (rad)."""

    position: np.ndarray
    yaw: float
    descend_m_s: float | None = None


@dataclass(frozen=True)
class FailsafeGains:
    """Per-loop gains; (horizontal, vertical) pairs for the translational loops and
    (roll, pitch, yaw) triples for the rotational ones."""

    position_p: tuple[float, float]  # 1/s
    velocity_p: tuple[float, float]  # 1/s
    velocity_i: tuple[float, float]  # 1/s^2
    velocity_i_limit: tuple[float, float]  # bound on the integral's acceleration contribution (m/s^2)
    attitude_p: np.ndarray  # 1/s
    rate_p: np.ndarray  # 1/s
    rate_i: np.ndarray  # 1/s^2
    rate_d: np.ndarray  # dimensionless (angular acceleration per angular acceleration)
    rate_i_limit: float  # rad/s^2
    max_speed_m_s: tuple[float, float]
    max_rate_rad_s: np.ndarray
    max_tilt_rad: float

    @staticmethod
    def for_vehicle(vehicle: Vehicle) -> "FailsafeGains":
        """Gains for the vehicle's ESC time constant tau: the rate loop closes at about
        1/tau, each outer loop a factor of three to four slower."""
        tau = vehicle.esc.time_constant_s
        rate_p = 1.2 / tau
        att_p = 0.35 / tau
        vel_p = 0.12 / tau
        return FailsafeGains(
            position_p=(vel_p / 3.0, 1.0),
            velocity_p=(vel_p, 3.0),
            velocity_i=(0.1 * vel_p, 1.0),
            velocity_i_limit=(2.0, 6.0),
            attitude_p=np.array([att_p, att_p, 0.5 * att_p]),
            rate_p=np.array([rate_p, rate_p, 0.5 * rate_p]),
            rate_i=np.array([0.5 * rate_p, 0.5 * rate_p, 0.25 * rate_p]),
            rate_d=np.array([0.4, 0.4, 0.0]),
            rate_i_limit=5.0,
            max_speed_m_s=(1.0, 1.0),
            max_rate_rad_s=np.array([3.0, 3.0, 1.0]),
            max_tilt_rad=math.radians(25.0),
        )


class FailsafeController:
    def __init__(self, vehicle: Vehicle, gains: FailsafeGains | None = None) -> None:
        self.gains = gains or FailsafeGains.for_vehicle(vehicle)
        self._mass = vehicle.mass_kg
        self._inertia = vehicle.inertia.copy()
        self._pinv = min_energy_inverse(vehicle.mixer)
        self._c_fwd = vehicle.thrust_coeff_fwd
        self._f_min = max(vehicle.min_force_n, IDLE_FORCE_FRACTION * vehicle.hover_force_n)
        self._f_max = vehicle.max_force_n
        self._esc = vehicle.esc
        self._n = vehicle.n_rotors
        self.reset()

    def reset(self) -> None:
        """Clear the integrators (call when the controller takes over the motors)."""
        self._velocity_integral = np.zeros(3)
        self._rate_integral = np.zeros(3)
        self._previous_rates: np.ndarray | None = None

    def idle(self) -> np.ndarray:
        """Pulses (us) that spin every rotor at the idle force (armed on the ground)."""
        return self._pulses(np.full(self._n, self._f_min))

    def update(self, dt_s: float, est: FcEstimate, sp: Setpoint) -> np.ndarray:
        """One control step of `dt_s` (s): the pulses (us, whole numbers) to hold until the next."""
        force = self._thrust_vector(dt_s, est, sp)
        R = rotation_from_quat(est.quaternion)
        R_d = _attitude_from_thrust(force, sp.yaw)
        thrust = max(0.0, -float(force @ R[:, 2]))
        torque = self._torque(dt_s, est.body_rates, _attitude_error(R, R_d))
        f = self._pinv @ np.concatenate(([thrust], torque))
        return self._pulses(f)

    # -- loops ------------------------------------------------------------------------

    def _thrust_vector(self, dt_s: float, est: FcEstimate, sp: Setpoint) -> np.ndarray:
        """Desired thrust force, NED (N), from the position and velocity loops."""
        g = self.gains
        v_sp = np.zeros(3)
        if est.horizontal_valid:
            v_sp[:2] = g.position_p[0] * (sp.position[:2] - est.position[:2])
            speed = math.hypot(v_sp[0], v_sp[1])
            if speed > g.max_speed_m_s[0]:
                v_sp[:2] *= g.max_speed_m_s[0] / speed
        if sp.descend_m_s is None:
            v_sp[2] = float(np.clip(g.position_p[1] * (sp.position[2] - est.position[2]),
                                    -g.max_speed_m_s[1], g.max_speed_m_s[1]))
        else:
            v_sp[2] = sp.descend_m_s
        e_v = v_sp - est.velocity
        if not est.horizontal_valid:
            e_v[:2] = 0.0
            self._velocity_integral[:2] = 0.0
        kp = np.array([g.velocity_p[0], g.velocity_p[0], g.velocity_p[1]])
        ki = np.array([g.velocity_i[0], g.velocity_i[0], g.velocity_i[1]])
        limit = np.array([g.velocity_i_limit[0], g.velocity_i_limit[0], g.velocity_i_limit[1]])
        self._velocity_integral = np.clip(self._velocity_integral + e_v * dt_s, -limit / ki, limit / ki)
        accel = kp * e_v + ki * self._velocity_integral
        force = self._mass * (accel - np.array([0.0, 0.0, GRAVITY]))
        force[2] = min(force[2], -0.1 * self._mass * GRAVITY)  # always some lift
        horizontal = math.hypot(force[0], force[1])
        max_horizontal = -force[2] * math.tan(g.max_tilt_rad)
        if horizontal > max_horizontal:
            force[:2] *= max_horizontal / horizontal
        return force

    def _torque(self, dt_s: float, rates: np.ndarray, attitude_error: np.ndarray) -> np.ndarray:
        """Body torque, FRD (N m), from the attitude and rate loops."""
        g = self.gains
        rate_sp = np.clip(-g.attitude_p * attitude_error, -g.max_rate_rad_s, g.max_rate_rad_s)
        e_w = rate_sp - rates
        self._rate_integral = np.clip(self._rate_integral + e_w * dt_s, -g.rate_i_limit / g.rate_i,
                                      g.rate_i_limit / g.rate_i)
        rate_dot = np.zeros(3) if self._previous_rates is None else (rates - self._previous_rates) / dt_s
        self._previous_rates = rates.copy()
        alpha = g.rate_p * e_w + g.rate_i * self._rate_integral - g.rate_d * rate_dot
        J = self._inertia
        return J * alpha + cross(rates, J * rates)

    def _pulses(self, forces: np.ndarray) -> np.ndarray:
        f = np.clip(forces, self._f_min, self._f_max)
        return np.rint(self._esc.pwm(np.sqrt(f / self._c_fwd)))


def _attitude_from_thrust(force: np.ndarray, yaw: float) -> np.ndarray:
    """Body -> NED rotation whose -z axis points along `force` with heading `yaw`."""
    b3 = -force / np.linalg.norm(force)
    b1_c = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    b2 = cross(b3, b1_c)
    b2 /= np.linalg.norm(b2)
    b1 = cross(b2, b3)
    return np.column_stack((b1, b2, b3))


def _attitude_error(R: np.ndarray, R_d: np.ndarray) -> np.ndarray:
    """Geometric attitude error vee(R_d^T R - R^T R_d) / 2, body frame (rad for small errors)."""
    E = 0.5 * (R_d.T @ R - R.T @ R_d)
    return np.array([E[2, 1], E[0, 2], E[1, 0]])
