"""The emulated flight controller's own state estimate (what PX4's EKF2 would output).

PX4 always has its IMU and barometer, so attitude, body rates, altitude and vertical
velocity are the true state plus small noise (`*_STD`). The horizontal position comes
from the VISION_POSITION_ESTIMATE messages the companion forwards, and is valid while the
newest is less than `VISION_TIMEOUT_S` old (on the simulation clock, by arrival); the
horizontal velocity (EKF2 fusing vision with the IMU) is then the true one plus noise.
Without fresh vision there is no horizontal estimate.

Before any companion has connected the autopilot needs a position too (an airborne start
holds position from boot): the *boot fix* (the true horizontal position plus noise, as if
EKF2 had its origin where it powered up) stands in for it until the first vision message
or the first companion session, whichever comes first; from then on vision is the only
horizontal source, as on the real vehicle.

Noise is drawn from the estimator's own generator, so it never disturbs the sensor noise
sequence the companion sees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.models.rotation import quat_from_rotvec, quat_multiply

VISION_TIMEOUT_S = 0.5
ATTITUDE_STD_RAD = 1.0e-3
RATE_STD_RAD_S = 5.0e-3
ALTITUDE_STD_M = 5.0e-3
VELOCITY_STD_M_S = 1.0e-2
BOOT_FIX_STD_M = 5.0e-3


@dataclass(frozen=True)
class FcEstimate:
    """One estimate. Frames: position/velocity NED (m, m/s), quaternion w, x, y, z body -> NED,
    body rates FRD (rad/s). `position[:2]` and `velocity[:2]` are NaN unless
    `horizontal_valid`."""

    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    body_rates: np.ndarray
    horizontal_valid: bool


class FcEstimator:
    def __init__(self, rng: np.random.Generator, vision_horizontal: bool = True) -> None:
        """`vision_horizontal`: vision gives the horizontal position (EKF2_EV_CTRL bit 0)."""
        self._rng = rng
        self._vision_horizontal = vision_horizontal
        self._boot_fix = True
        self._vision_xy: np.ndarray | None = None
        self._vision_at_s = -np.inf

    def vision(self, position_ned: np.ndarray, now_s: float) -> None:
        """A VISION_POSITION_ESTIMATE (finite NED position, m) arrived at `now_s` (not fused
        without EKF2_EV_CTRL's horizontal bit)."""
        if not self._vision_horizontal:
            self._boot_fix = False
            return
        self._vision_xy = np.array(position_ned[:2], dtype=float)
        self._vision_at_s = now_s
        self._boot_fix = False

    def end_boot_fix(self) -> None:
        """A companion session started: from now on only vision gives a horizontal position."""
        self._boot_fix = False

    def position_valid(self, now_s: float) -> bool:
        """Whether there is a horizontal position estimate at `now_s`."""
        return self._boot_fix or now_s - self._vision_at_s < VISION_TIMEOUT_S

    def estimate(self, now_s: float, position: np.ndarray, velocity: np.ndarray, quaternion: np.ndarray,
                 body_rates: np.ndarray) -> FcEstimate:
        """The estimate at `now_s`, given the true state (same frames as `FcEstimate`)."""
        n = self._rng.standard_normal(12)
        valid = self.position_valid(now_s)
        p = np.array(position, dtype=float)
        p[2] += ALTITUDE_STD_M * n[0]
        v = np.array(velocity, dtype=float) + VELOCITY_STD_M_S * n[1:4]
        if self._boot_fix:
            p[:2] += BOOT_FIX_STD_M * n[4:6]
        elif valid:
            p[:2] = self._vision_xy
        else:
            p[:2] = v[:2] = np.nan
        q = quat_multiply(np.asarray(quaternion, dtype=float), quat_from_rotvec(ATTITUDE_STD_RAD * n[6:9]))
        w = np.asarray(body_rates, dtype=float) + RATE_STD_RAD_S * n[9:12]
        return FcEstimate(p, v, q, w, valid)
