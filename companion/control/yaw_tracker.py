"""The yaw "reference" of a mode that gives yaw up (rotor-loss recovery): a critically
damped second-order follower of the measured yaw,

    r' = f^2 wrap(psi - psi_r) - 2 f r,    psi_r' = r        (Euler forward over the tick T)

with natural frequency f (rad/s). The attitude reference is then built around the actual
heading and the yaw chain of the rotational observer keeps estimating the yaw rate (it
measures `psi - psi_r`, which stays small and smooth instead of growing with the spin).

Parameters (fields of the controller's params record, built by `yaw_tracker_params`):
  yaw_track_frequency  f, rad/s
"""

from __future__ import annotations

import numpy as np

from companion._kernels.jit import kernel_step
from companion.models.rotation import wrap_angle


def yaw_tracker_params(frequency_rad_s: float) -> dict:
    """The tracker's field of the params record (`ControllerOptions.yaw_track_frequency`)."""
    return dict(yaw_track_frequency=frequency_rad_s)


@kernel_step
def track_yaw(track: np.ndarray, yaw: float, frequency: float, T: float) -> None:
    """Advance `track` = [psi_r (rad), psi_r' (rad/s)] in place by one tick of `T` s
    towards the measured `yaw` (rad); the angle is kept wrapped to (-pi, pi]."""
    e = wrap_angle(yaw - track[0])
    track[1] += T * (frequency * frequency * e - 2.0 * frequency * track[1])
    track[0] = wrap_angle(track[0] + T * track[1])
