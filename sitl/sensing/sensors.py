"""Measurement models: what motion capture and the flight controller's attitude estimate
report, given the true state.

Position: true position plus white Gaussian noise (std in m per axis). Attitude: the true
attitude rotated by a small random rotation (rotation vector with std in rad per axis),
reported as a quaternion and as Z-Y-X Euler angles, like PX4's ATTITUDE(_QUATERNION).
Body rates: the true rates plus white noise (rad/s per axis), as ATTITUDE's rollspeed,
pitchspeed and yawspeed carry PX4's filtered gyro; drawn from their own generator so the
position and attitude noise sequences do not depend on it.
"""

from __future__ import annotations

import numpy as np

from companion._kernels.jit import kernel
from companion.models.rotation import euler_from_quat, quat_from_rotvec, quat_multiply


@kernel
def _perturbed_attitude(q_true: np.ndarray, rotvec: np.ndarray):
    q = quat_multiply(q_true, quat_from_rotvec(rotvec))
    return q, euler_from_quat(q)


class Sensors:
    """Noise is drawn from `rng` in blocks (one call per `BLOCK` samples, not per sample):
    the same seed gives the same sequence, at a fraction of the per-call cost."""

    BLOCK = 4096

    def __init__(self, position_std_m: float, attitude_std_rad: float, rng: np.random.Generator,
                 gyro_std_rad_s: float = 0.0, gyro_rng: np.random.Generator | None = None) -> None:
        self.position_std_m = position_std_m
        self.attitude_std_rad = attitude_std_rad
        self.rng = rng
        self._pos = _NoiseStream(rng, position_std_m, self.BLOCK)
        self._att = _NoiseStream(rng, attitude_std_rad, self.BLOCK)
        self._gyro = _NoiseStream(gyro_rng, gyro_std_rad_s, self.BLOCK) if gyro_rng is not None else None

    def position(self, p_true: np.ndarray) -> np.ndarray:
        return p_true + self._pos.next()

    def attitude(self, q_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(quaternion, Euler angles) of the noisy attitude."""
        return _perturbed_attitude(q_true, self._att.next())

    def body_rates(self, rates_true: np.ndarray) -> np.ndarray:
        """Body rates (rad/s, FRD) with gyro noise (the true ones without a gyro generator)."""
        return rates_true + self._gyro.next() if self._gyro is not None else rates_true.copy()


class _NoiseStream:
    def __init__(self, rng: np.random.Generator, std: float, block: int) -> None:
        self._rng, self._std, self._block = rng, std, block
        self._buf = np.empty((0, 3))
        self._i = 0

    def next(self) -> np.ndarray:
        if self._i == len(self._buf):
            self._buf = self._std * self._rng.standard_normal((self._block, 3))
            self._i = 0
        self._i += 1
        return self._buf[self._i - 1]
