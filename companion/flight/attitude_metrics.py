"""Figures of a flight in the geometric attitude mode (docs/equations.md §9): how fast the attitude error
`Psi = tr(I - Rd^T R)/2` [2.67] comes down, what altitude a recovery costs, and the
tracking after the start-up (issue 15's targets). The same for a simulated and a logged
flight: time series in, numbers out.
"""

from __future__ import annotations

import math

import numpy as np

PSI_RECOVERED = 0.01  # "recovered": Psi below this (about 11 deg of attitude error) ...
AFTER_S = 2.0  # ... and the tracking scored from this long after the start


def geometric_metrics(t: np.ndarray, psi: np.ndarray, position: np.ndarray, position_ref: np.ndarray,
                      scored: np.ndarray, ground_z: float) -> dict:
    """From tick times t (s from the start of control), Psi, true position and its reference
    (NED m), the mask of the scored (track-phase) ticks and the ground's z (NED m):

    - `psi_start`, `psi_final` (last scored tick), `psi_max_after_2s_s`;
    - `recovery_time_s`: from the start until Psi falls below PSI_RECOVERED and stays there
      to the end of the scored ticks (None: it does not);
    - `altitude_loss_m`: the most the vehicle sank below its starting height while scored
      or before (>= 0);
    - `min_height_m` above the ground while scored, and `ground_contact` (under 5 cm);
    - `position_rms_after_2s_m`: 3-D position error RMS over scored ticks after AFTER_S."""
    if not len(t):
        return {}
    track = scored | (t < AFTER_S)
    end = int(np.flatnonzero(track)[-1]) if track.any() else len(t) - 1
    window = slice(0, end + 1)
    above = psi[window] >= PSI_RECOVERED
    if above[-1]:
        recovery = None
    else:
        last_above = int(np.flatnonzero(above)[-1]) if above.any() else -1
        recovery = float(t[last_above + 1] - t[0])
    late = scored & (t >= t[0] + AFTER_S)
    err = np.linalg.norm(position - position_ref, axis=1)
    z = position[window, 2]
    height = ground_z - z
    return {
        "psi_start": float(psi[0]),
        "psi_final": float(psi[end]),
        "psi_max_after_2s": float(psi[late].max()) if late.any() else math.nan,
        "recovery_time_s": recovery,
        "altitude_loss_m": float(max(0.0, z.max() - z[0])),
        "min_height_m": float(height.min()),
        "ground_contact": bool(height.min() < 0.05),
        "position_rms_after_2s_m": float(np.sqrt(np.mean(err[late] ** 2))) if late.any() else math.nan,
    }
