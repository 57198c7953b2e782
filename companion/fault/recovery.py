"""Reconfiguration after a rotor failure: how each failure mode's controller allocates
(docs/equations.md §6 and §7).

A mode's configuration is the allocation problem its controller solves: force bounds per
rotor, WLS weights `w_v` on (thrust, roll, pitch, yaw), and whether yaw is controlled.
Mode 0 (nominal) is the pseudo-inverse with clipping to [idle, max]. For failure mode i
(rotor i lost; j its opposite) the strategies are:

- "auto" (default): chosen from the remaining rotors' attainable wrench
  (`companion.fault.reconfiguration.for_vehicle`): where they can hold yaw both ways at
  hover (an octorotor), every rotor but i stays in [idle, max] and yaw is controlled
  (weight `YAW_PRIORITY r / b`); otherwise yaw is given up and the rotors that choice stops (the
  hexrotor: i and j, as "yaw-free"; the quadrotor: i alone) are held at 0 N. A yaw-free
  mode flies the reduced attitude (`companion.control.reduced_attitude`).
- "yaw-free" (works with real ESCs on the hexrotor): rotor i and its opposite j both at 0 N, the
  other four span thrust, roll and pitch (rank 3) and the yaw torque is whatever they
  make, `tau_z = (b/r)(tau_x - sqrt3 tau_y)` for the hexrotor; yaw weight 0 and the yaw
  reference follows the measured yaw. The vehicle holds position while it turns slowly
  under the yaw disturbance; no rotor reverses.
- "yaw-free-reversed": as "yaw-free", but j may reverse once and then stays reversed
  (bounds [max reverse force, 0]): one sign of yaw torque comes back, weighted lightly.
- "seed": the dissertation's reconfiguration (3.6): j negative only, yaw weighted low but
  controlled. With level hover it leaves one sign of yaw torque (docs/equations.md §7) and yaws away.
- "bidirectional": every rotor reverses freely, in the nominal mode too (the seed's
  idealised simulation, fig. 3.2, and its eps study, remark 3.2); only meaningful with
  the plant's ideal reversal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.models.mixer import opposite_rotor
from companion.config.vehicle import Vehicle
from companion.fault.reconfiguration import for_vehicle

STRATEGIES = ("auto", "yaw-free", "yaw-free-reversed", "seed", "bidirectional")
ALLOC_CLIP, ALLOC_WLS = 0, 1
YAW_WEIGHT = 0.1  # w_v on yaw where yaw is kept: below thrust, roll and pitch [3.6]
HOLD_THRUST_FRACTION = 0.9  # relaxed hover: of the most level thrust, kept for the roll and pitch differential
YAW_PRIORITY = 0.1  # "auto": yaw's weight relative to roll and pitch per unit of rotor force


@dataclass(frozen=True)
class ModeConfig:
    f_min: np.ndarray  # (n,) N
    f_max: np.ndarray  # (n,) N
    method: int  # ALLOC_CLIP or ALLOC_WLS
    weights: np.ndarray  # (4,) w_v on thrust, roll, pitch, yaw
    yaw_free: bool
    tied_yaw: tuple[float, float, float] = (0.0, 0.0, 0.0)  # yaw-free: tau_z = c . [u_f, tau_x, tau_y]
    spin_rate_rad_s: float = 0.0  # relaxed hover's spin rate (0: none; companion.fault.reconfiguration)
    hold_thrust_max_n: float = 0.0  # relaxed hover: thrust kept along a tilted axis up to this (N; 0: projected)


def mode_config(vehicle: Vehicle, mode: int, strategy: str, prioritised_nominal: bool = False) -> ModeConfig:
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown recovery strategy '{strategy}'; expected one of {', '.join(STRATEGIES)}")
    n = vehicle.n_rotors
    f_min = np.full(n, vehicle.min_force_n)
    f_max = np.full(n, vehicle.max_force_n)
    reverse = vehicle.max_reverse_force_n  # <= 0; 0 for unidirectional ESCs
    if mode == 0:
        if strategy == "bidirectional":  # every rotor reverses freely, in every mode
            f_min[:] = reverse
        if prioritised_nominal:  # yaw second to thrust, roll and pitch (the reduced-attitude heading law)
            w_yaw = YAW_PRIORITY * vehicle.arm_length_m / vehicle.drag_ratio_m
            return ModeConfig(f_min, f_max, ALLOC_WLS, np.array([1.0, 1.0, 1.0, w_yaw]), False)
        return ModeConfig(f_min, f_max, ALLOC_CLIP, np.array([1.0, 1.0, 1.0, 1.0]), False)
    failed = mode - 1
    f_min[failed] = f_max[failed] = 0.0
    if strategy == "auto":
        choice = for_vehicle(vehicle, mode)
        if choice.keep_yaw:
            # yaw weighted in its own units: a newton of rotor force makes r N m of roll or
            # pitch torque but only b N m of yaw, so w_yaw = YAW_PRIORITY r / b keeps yaw a
            # little below roll and pitch whatever the drag ratio (with the fixed 0.1 of
            # "seed", an octo's b = 0.016 would make yaw effectively unweighted)
            w_yaw = YAW_PRIORITY * vehicle.arm_length_m / vehicle.drag_ratio_m
            return ModeConfig(f_min, f_max, ALLOC_WLS, np.array([1.0, 1.0, 1.0, w_yaw]), False)
        for j in choice.stopped:
            f_min[j - 1] = f_max[j - 1] = 0.0
        f_min[f_max > 0.0] = 0.0  # a rotor may slow to a stop (level hover of a quadrotor needs one at 0)
        return ModeConfig(f_min, f_max, ALLOC_WLS, np.array([1.0, 1.0, 1.0, 0.0]), True,
                          choice.tied_yaw, choice.spin_rate_rad_s, HOLD_THRUST_FRACTION * choice.level_thrust_max_n)
    opp = opposite_rotor(mode, n) - 1
    if strategy == "yaw-free":
        f_min[opp] = f_max[opp] = 0.0
        return ModeConfig(f_min, f_max, ALLOC_WLS, np.array([1.0, 1.0, 1.0, 0.0]), True)
    if strategy == "yaw-free-reversed":
        f_min[opp], f_max[opp] = reverse, 0.0
        return ModeConfig(f_min, f_max, ALLOC_WLS, np.array([1.0, 1.0, 1.0, 0.01]), True)
    if strategy == "seed":
        f_min[opp], f_max[opp] = reverse, 0.0
        return ModeConfig(f_min, f_max, ALLOC_WLS, np.array([1.0, 1.0, 1.0, YAW_WEIGHT]), False)
    others = np.arange(n) != failed
    f_min[others] = reverse
    return ModeConfig(f_min, f_max, ALLOC_WLS, np.array([1.0, 1.0, 1.0, YAW_WEIGHT]), False)
