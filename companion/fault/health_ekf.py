"""Baseline for comparison: an extended Kalman filter of rotor health (spec 7, [3.5, 91]).

State `x = [eta (3), eta' (3), h (n)]`: Euler angles, their rates and a health factor per
rotor (rotor force = h_j x modelled force). Model: the rotational dynamics of spec 3 with
no disturbance term, `eta'' = f0(eta, eta') + Psi J^-1 M_tau diag(h) f`, and a random walk
on h; measurement: the attitude. A rotor is declared failed when its health falls below
0.5 (the cutoff of [91]). Because the model has no disturbance, a torque disturbance is
explained as a change of health: under the seed's chapter 3 disturbances a healthy rotor
is declared failed early in the flight (fig. 3.3), which is the point of the comparison.

Pure: fed once per tick with the measured attitude and the modelled rotor forces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.models.dynamics import rotational_known_part
from companion.models.rotation import euler_rate_matrix, wrap_angle
from companion.config.vehicle import Vehicle


@dataclass(frozen=True)
class HealthEkfConfig:
    attitude_std_rad: float = 1.745e-3  # measurement noise
    rate_process_std: float = 0.5  # rad/s^2: unmodelled angular acceleration (white)
    health_process_std: float = 0.3  # 1/sqrt(s): how fast health may change
    cutoff: float = 0.5


class RotorHealthEKF:
    def __init__(self, vehicle: Vehicle, period_s: float, config: HealthEkfConfig = HealthEkfConfig()) -> None:
        self.config = config
        self.T = period_s
        self.n = vehicle.n_rotors
        self.inertia = vehicle.inertia.astype(float)
        self.M_tau = vehicle.mixer[1:4]
        dim = 6 + self.n
        self.x = np.zeros(dim)
        self.x[6:] = 1.0
        self.P = np.diag([1e-4] * 3 + [1e-2] * 3 + [1e-3] * self.n)
        self.Q = np.diag([1e-12] * 3 + [(config.rate_process_std * period_s) ** 2] * 3
                         + [config.health_process_std ** 2 * period_s] * self.n)
        self.R = np.eye(3) * config.attitude_std_rad ** 2
        self.H = np.zeros((3, dim))
        self.H[:, :3] = np.eye(3)
        self.failed_rotor = 0  # 1-based, 0 = none declared
        self.failed_at: float | None = None

    def reset(self, eta: np.ndarray) -> None:
        self.x[:3] = eta
        self.x[3:6] = 0.0
        self.x[6:] = 1.0

    @property
    def health(self) -> np.ndarray:
        return self.x[6:]

    def _accel(self, x: np.ndarray, forces: np.ndarray) -> np.ndarray:
        tau = self.M_tau @ (x[6:] * forces)
        return rotational_known_part(x[:3].copy(), x[3:6].copy(), tau, self.inertia)

    def update(self, t: float, eta: np.ndarray, forces: np.ndarray) -> None:
        """Predict over one tick with the modelled rotor forces (N), correct with eta."""
        T, x = self.T, self.x
        dim = x.shape[0]
        acc = self._accel(x, forces)
        # Jacobian of the acceleration: by finite differences in (eta, eta'); exact in h
        J_acc = np.zeros((3, dim))
        for i in range(6):
            d = np.zeros(dim)
            d[i] = 1e-6
            J_acc[:, i] = (self._accel(x + d, forces) - self._accel(x - d, forces)) / 2e-6
        Psi = euler_rate_matrix(x[0], x[1])
        J_acc[:, 6:] = Psi @ (self.M_tau * forces / self.inertia[:, None])
        F = np.eye(dim)
        F[:3, 3:6] = T * np.eye(3)
        F[3:6, :] += T * J_acc
        x_pred = x.copy()
        x_pred[:3] += T * x[3:6] + 0.5 * T * T * acc
        x_pred[3:6] += T * acc
        P = F @ self.P @ F.T + self.Q
        innovation = np.array([wrap_angle(eta[i] - x_pred[i]) for i in range(3)])
        S = self.H @ P @ self.H.T + self.R
        K = P @ self.H.T @ np.linalg.inv(S)
        self.x = x_pred + K @ innovation
        self.x[6:] = np.clip(self.x[6:], 0.0, 1.5)
        self.P = (np.eye(dim) - K @ self.H) @ P
        if not self.failed_rotor:
            j = int(np.argmin(self.x[6:]))
            if self.x[6 + j] < self.config.cutoff:
                self.failed_rotor, self.failed_at = j + 1, t
