"""The collective-thrust trim: a slow integrator of the thrust the ESC model says is
missing.

The ESC low-passes rotor speed while force goes with its square, so a noisy command
delivers less mean thrust than it asks for (the hover "sags"). The companion's ESC model
knows what it delivers over the tick; the trim integrates the shortfall

    trim[k+1] = clip(trim[k] + (T / tau) (u_wanted - u_delivered), -limit, limit)    (N)

and the next tick asks for `u_wanted + trim`. `tau` is the vehicle file's
`[control] thrust_trim_s` (0: off), the limit a tenth of the weight.

Parameters (fields of the controller's params record, built by `trim_params`):
  trim_gain   T / tau, per tick (0 = off)
  trim_limit  N, the largest trim either way
"""

from __future__ import annotations

import numpy as np

from companion._kernels.jit import kernel_step
from companion.config.vehicle import GRAVITY, Vehicle

TRIM_LIMIT_FRACTION = 0.1  # of the weight: the trim answers a sag, never a wrong mass


def trim_params(vehicle: Vehicle, period_s: float) -> dict:
    """The trim's fields of the params record, from `[control] thrust_trim_s` and the mass."""
    tau = vehicle.control.thrust_trim_s
    return dict(trim_gain=period_s / tau if tau > 0 else 0.0,
                trim_limit=TRIM_LIMIT_FRACTION * vehicle.mass_kg * GRAVITY)


@kernel_step
def delivered_thrust(effectiveness: np.ndarray, forces: np.ndarray) -> float:
    """Collective thrust (N) of rotor forces `forces` (N) through the thrust row of a
    (4, n) effectiveness matrix."""
    total = 0.0
    for j in range(forces.shape[0]):
        total += effectiveness[0, j] * forces[j]
    return total


@kernel_step
def updated_trim(trim: float, wanted: float, delivered: float, gain: float, limit: float) -> float:
    """One tick of the trim (N): the shortfall `wanted - delivered` (N) integrated with
    `gain` (T / tau) and clipped to +-`limit` (N)."""
    trimmed = trim + gain * (wanted - delivered)
    return min(limit, max(-limit, trimmed))
