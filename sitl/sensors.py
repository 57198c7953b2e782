"""Measurement models: what motion capture and the flight controller's attitude estimate
report, given the true state.

Position: true position plus white Gaussian noise (std in m per axis). Attitude: the true
attitude rotated by a small random rotation (rotation vector with std in rad per axis),
reported as a quaternion and as Z-Y-X Euler angles, like PX4's ATTITUDE(_QUATERNION).
"""

from __future__ import annotations

import numpy as np

from companion.rotation import euler_from_quat, quat_from_rotvec, quat_multiply


class Sensors:
    def __init__(self, position_std_m: float, attitude_std_rad: float, rng: np.random.Generator) -> None:
        self.position_std_m = position_std_m
        self.attitude_std_rad = attitude_std_rad
        self.rng = rng

    def position(self, p_true: np.ndarray) -> np.ndarray:
        return p_true + self.position_std_m * self.rng.standard_normal(3)

    def attitude(self, q_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(quaternion, Euler angles) of the noisy attitude."""
        q = quat_multiply(q_true, quat_from_rotvec(self.attitude_std_rad * self.rng.standard_normal(3)))
        return q, euler_from_quat(q)
