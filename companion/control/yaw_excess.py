"""When heading comes second: a yaw disturbance beyond what the rotors answer even with
none lost.

The Euler law and the clipped pseudo-inverse would give roll and pitch away to such a
disturbance, so once the absolute-attitude chain's yaw disturbance estimate `sigma_psi`
(rad/s^2), averaged by a first-order filter of time constant `YAW_EXCESS_TAU_S`,

    e[k+1] = e[k] + (T / tau) (|sigma_psi[k]| - e[k]),

exceeds `YAW_EXCESS_FRACTION` of the yaw acceleration every rotor together can give at
level hover (the interval of `companion.fault.reconfiguration.yaw_range`, its smaller
end), the controller flies the reduced-attitude heading law (`heading_control`) and
allocates the nominal mode with yaw last (WLS weights `wls_weights_prio`, yaw at
`YAW_PRIORITY r / b`). It does not switch back.

Parameters (fields of the controller's params record, built by `yaw_excess_params`):
  yaw_excess_limit   rad/s^2, the filtered |sigma_psi| that gives heading up (0: never,
                     the reduced heading law already flies or the rotors have no yaw range)
  yaw_excess_rate    T / tau, per tick
  hessian_prio       (n, n) the WLS Hessian of the nominal mode with yaw last
  wls_weights_prio   (4,) its weights on thrust, roll, pitch, yaw
"""

from __future__ import annotations

import numpy as np

from companion._kernels.jit import kernel_step
from companion.config.vehicle import GRAVITY, Vehicle
from companion.control import allocation
from companion.fault.reconfiguration import yaw_range
from companion.fault.recovery import YAW_PRIORITY

YAW_EXCESS_FRACTION = 0.8  # the yaw disturbance, of what every rotor together can answer at hover, that gives up heading first
YAW_EXCESS_TAU_S = 0.1  # the yaw disturbance estimate is averaged over about this long before it is compared


def yaw_excess_params(vehicle: Vehicle, heading_law: str, nominal_effectiveness: np.ndarray, wls_lambda: float,
                      period_s: float) -> dict:
    """The yaw-excess fields of the params record: the limit from the vehicle's mixer, rotor
    force bounds, mass and yaw inertia (only for `heading_law == "euler"`), and the nominal
    mode's yaw-last allocation from its (4, n) effectiveness."""
    n = vehicle.n_rotors
    weights = np.array([1.0, 1.0, 1.0, YAW_PRIORITY * vehicle.arm_length_m / vehicle.drag_ratio_m])
    yaw_all = yaw_range(vehicle.mixer, np.full(n, vehicle.min_force_n), np.full(n, vehicle.max_force_n),
                        vehicle.mass_kg * GRAVITY)
    limit = 0.0
    if heading_law == "euler" and yaw_all.feasible:
        limit = YAW_EXCESS_FRACTION * min(-yaw_all.tau_min, yaw_all.tau_max) / vehicle.inertia[2]
    return dict(yaw_excess_limit=limit, yaw_excess_rate=period_s / YAW_EXCESS_TAU_S,
                hessian_prio=allocation.wls_problem(nominal_effectiveness, weights, wls_lambda),
                wls_weights_prio=weights)


@kernel_step
def filtered_yaw_excess(level: float, yaw_disturbance: float, rate: float) -> float:
    """One tick of the filter (rad/s^2): `level` moved by `rate` (T / tau) towards
    |`yaw_disturbance`| (rad/s^2)."""
    return level + rate * (abs(yaw_disturbance) - level)
