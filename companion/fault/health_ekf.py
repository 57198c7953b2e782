"""Baseline for comparison: an extended Kalman filter of rotor health (docs/equations.md §7, [3.5, 91]).

State `x = [eta (3), eta' (3), h (n)]`: Euler angles, their rates and a health factor per
rotor (rotor force = h_j x modelled force). Model: the rotational dynamics of docs/equations.md §3 with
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

from companion._kernels.jit import kernel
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
        self.M_tau = np.ascontiguousarray(vehicle.mixer[1:4], float)
        dim = 6 + self.n
        self.x = np.zeros(dim)
        self.x[6:] = 1.0
        self.P = np.diag([1e-4] * 3 + [1e-2] * 3 + [1e-3] * self.n)
        self.Q = np.diag([1e-12] * 3 + [(config.rate_process_std * period_s) ** 2] * 3
                         + [config.health_process_std ** 2 * period_s] * self.n)
        self.R = np.eye(3) * config.attitude_std_rad ** 2
        self.failed_rotor = 0  # 1-based, 0 = none declared
        self.failed_at: float | None = None

    def reset(self, eta: np.ndarray) -> None:
        self.x[:3] = eta
        self.x[3:6] = 0.0
        self.x[6:] = 1.0

    @property
    def health(self) -> np.ndarray:
        return self.x[6:]

    def update(self, t: float, eta: np.ndarray, forces: np.ndarray) -> None:
        """Predict over one tick with the modelled rotor forces (N), correct with eta."""
        self.x, self.P = _ekf_step(self.x, self.P, self.Q, self.R, self.M_tau, self.inertia,
                                   np.asarray(forces, float), np.asarray(eta, float), self.T)
        if not self.failed_rotor:
            j = int(np.argmin(self.x[6:]))
            if self.x[6 + j] < self.config.cutoff:
                self.failed_rotor, self.failed_at = j + 1, t


@kernel
def _accel(x: np.ndarray, forces: np.ndarray, M_tau: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    tau = M_tau @ (x[6:] * forces)
    return rotational_known_part(x[:3].copy(), x[3:6].copy(), tau, inertia)


@kernel
def _ekf_step(x: np.ndarray, P: np.ndarray, Q: np.ndarray, R: np.ndarray, M_tau: np.ndarray, inertia: np.ndarray,
              forces: np.ndarray, eta: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """One predict (the rotational model of docs/equations.md §3 with health-scaled forces, Euler step) and
    correct (the measured attitude) of the health EKF: the new (x, P). A kernel: it ran at
    0.3 ms a tick in numpy, a third of a flight's time when the baseline is on."""
    dim = x.shape[0]
    acc = _accel(x, forces, M_tau, inertia)
    # Jacobian of the acceleration: by finite differences in (eta, eta'); exact in h
    J_acc = np.zeros((3, dim))
    for i in range(6):
        d = np.zeros(dim)
        d[i] = 1e-6
        J_acc[:, i] = (_accel(x + d, forces, M_tau, inertia) - _accel(x - d, forces, M_tau, inertia)) / 2e-6
    Psi = euler_rate_matrix(x[0], x[1])
    J_acc[:, 6:] = Psi @ (M_tau * forces / inertia.reshape(3, 1))
    F = np.eye(dim)
    for i in range(3):
        F[i, 3 + i] = T
    F[3:6, :] += T * J_acc
    x_pred = x.copy()
    x_pred[:3] += T * x[3:6] + 0.5 * T * T * acc
    x_pred[3:6] += T * acc
    P_pred = F @ P @ F.T + Q
    innovation = np.empty(3)
    for i in range(3):
        innovation[i] = wrap_angle(eta[i] - x_pred[i])
    # H = [I3, 0]: H P H^T is P's top-left block, P H^T its first three columns
    S = P_pred[:3, :3] + R
    K = np.ascontiguousarray(P_pred[:, :3]) @ np.linalg.inv(S)
    x_new = x_pred + K @ innovation
    for j in range(6, dim):
        x_new[j] = min(max(x_new[j], 0.0), 1.5)
    KH = np.zeros((dim, dim))
    KH[:, :3] = K
    P_new = (np.eye(dim) - KH) @ P_pred
    return x_new, P_new
