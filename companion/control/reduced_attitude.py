"""Reduced-attitude control on S^2 for a vehicle that has given up yaw (docs/fault-tolerance.md).

When the rotors left after a failure cannot hold the heading (`companion.fault.reconfiguration`),
the vehicle turns, and fast under a large yaw disturbance. An Euler-angle attitude loop around
the measured heading then fails: its reference lives in a frame that turns with the body, and
its rates grow with the spin. What a multirotor needs to fly is only the direction of its
thrust, a point on the sphere S^2: the idea of Mueller and D'Andrea ("Stability and control
of a quadrocopter despite the complete loss of one, two, or three propellers", ICRA 2014; the
"relaxed hover" of "Relaxed hover solutions for multicopters", IJRR 35(8), 2016, doi
10.1177/0278364915596233: a constant body angular velocity parallel to gravity, the primary
axis) and of Sun et al. ("Incremental nonlinear fault-tolerant control of a quadrotor with
complete loss of two opposing rotors", IEEE T-RO 37(1), 2021: reduced-attitude control with the
spin left free). This module is such a law in the body frame, written for the feedback
linearization and the EHGO disturbance estimates of the rest of the controller; the
equation numbers (1)-(6) below are this project's (docs/fault-tolerance.md, RA-1 to RA-6),
derived here, not copied from those papers. It uses the rotation matrix R
(body FRD -> NED), so it has no singularity and no preferred heading.

Notation (NED, FRD, SI): `b3 = R e3` the body z axis in NED (thrust acts along -b3);
`f_t` the desired specific thrust from the translational law (docs/equations.md §4 [2.17], m/s^2,
`-(u/m) b3 = f_t` wanted) and `f_t'` its rate; `Omega` the body angular velocity (rad/s);
`sigma_b` the body angular-acceleration disturbance (rad/s^2).

1. Desired thrust axis and its rate (docs/equations.md §9 [2.63] with F = m f_t):
       b3d = -f_t / |f_t|,   b3d' = -(I - n n^T) f_t' / |f_t|,  n = f_t / |f_t|.
2. Reduced-attitude error and the desired angular velocity normal to b3 (the kinematics
   `b3' = omega x b3`, omega = R Omega; the reduced-attitude error of Chaturvedi, Sanyal,
   McClamroch, "Rigid-body attitude control", IEEE Control Systems 31(3), 2011):
       e = b3 x b3d                                    (|e| = sin of the tilt error)
       omega_d = k_p e + b3d x b3d'                    (NED)
   With omega's normal part = omega_d, `d/dt (1 - b3.b3d) = -k_p |e|^2` near alignment.
3. Body frame: `Omega_d = R^T omega_d`; its rate, neglecting b3d'',
       Omega_d' = -Omega x Omega_d + R^T k_p e',  e' = (omega x b3) x b3d + b3 x b3d'.
   The first term is what a spinning body sees of a fixed desired axis; without it the rate
   loop lags the spin.
4. Rate loop on the two components normal to the body z axis (x, y), the spin (z) free:
       Omega'_des,xy = Omega_d,xy' + k_d (Omega_d - Omega)_xy,   Omega'_des,z = 0,
   and the feedback linearization of `J Omega' = tau - Omega x J Omega + J sigma_b` (docs/equations.md §3):
       tau = J (Omega'_des - sigma_b) + Omega x J Omega.
   The yaw torque is left to the allocation (yaw weight 0: it is whatever the rotors'
   roll and pitch torques make it).
5. Collective thrust: the part of the wanted force along the actual axis,
       u = max(-m f_t . b3, u_min)      (N).
   5'. In relaxed hover (`u_hold_max` > 0) the wanted force's size is kept along the
   controlled axis instead, however far it is tilted from the wanted one (up to 73 deg), capped
   at `u_hold_max`: `u = min(m |f_t| / (n_B,z max(cos e, 0.3)), u_hold_max)`. After a rotor
   loss the collective thrust is also what spins the vehicle up (the tied yaw torque) and
   what holds its height while the tumble lasts (docs/fault-tolerance.md, 4.1).

6. Relaxed hover (Mueller and D'Andrea; the quadrotor after a rotor loss, with no
   aerodynamic yaw drag in the model, so the spin is held by the allocation, not by drag):
   where the rotors left cannot hover level without a yaw torque (`c0 u` of
   `companion.fault.reconfiguration`), the spin is regulated to the rate r* of a hover without
   yaw torque by a static body torque `tau_s` (`companion.control.spin_regulation`), which the
   gyroscopic torque balances when the body rates are tilted from the body z axis:
       Omega_bar = [tau_s,y / ((J_x - J_z) r), tau_s,x / ((J_z - J_y) r), r],  Omega_bar x J Omega_bar = tau_s,
   and the controlled axis becomes the spin axis `n_B = Omega_bar / |Omega_bar|` (its NED
   direction `R n_B` takes b3's place in (2)-(3), and `Omega_bar_xy` is added to `Omega_d`);
   the thrust is divided by `n_B,z`, the cosine of the cone the thrust axis sweeps.

Gains: `k_d = beta2`, `k_p = beta1 / beta2`, so the linearised tilt error obeys
`e'' + beta2 e' + beta1 e = 0`, the same poles as the Euler law (docs/equations.md §4).
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel
from companion.models.rotation import cross, matTvec3, matvec3


HOLD_MIN_COS = 0.3  # (5'): the thrust stops growing with the tilt error beyond acos(0.3) = 73 deg


@kernel
def reduced_attitude_command(
    R: np.ndarray, omega: np.ndarray, f_t: np.ndarray, f_t_dot: np.ndarray, sigma_b: np.ndarray,
    inertia: np.ndarray, mass: float, k_p: float, k_d: float, u_min: float, tau_static: np.ndarray,
    u_hold_max: float = 0.0,
) -> np.ndarray:
    """`[tau_x, tau_y, tau_z, u, tilt_error]`: body torque (N m, FRD), collective thrust
    (N) and the angle between the controlled axis and b3d (rad). `R` body -> NED, `omega`
    body rates (rad/s), `f_t`, `f_t_dot` (m/s^2, m/s^3, NED), `sigma_b` (rad/s^2, body),
    `inertia` diag(J) (kg m^2), `tau_static` the relaxed hover's static body torque (N m;
    zero: the controlled axis is b3), `u_hold_max` the cap of (5') (N; 0: thrust by (5)). See
    the module docstring for the equations (1-6)."""
    # (6) relaxed hover: the spin axis n_B the static torque tilts the body rates to
    r = omega[2]
    n_b = np.zeros(3)
    n_b[2] = 1.0
    bar = np.zeros(3)
    if (tau_static[0] != 0.0 or tau_static[1] != 0.0) and abs(r) > 1.0:
        bar[0] = tau_static[1] / ((inertia[0] - inertia[2]) * r)
        bar[1] = tau_static[0] / ((inertia[2] - inertia[1]) * r)
        bar[2] = r
        nb = math.sqrt(bar[0] * bar[0] + bar[1] * bar[1] + r * r)
        n_b = bar / nb
        if r < 0.0:
            n_b = -n_b
        bar[2] = 0.0
    axis = matvec3(R, n_b)  # the controlled axis in NED (b3 without a static torque)
    norm = math.sqrt(f_t[0] * f_t[0] + f_t[1] * f_t[1] + f_t[2] * f_t[2])
    n = f_t / norm
    b3d = -n
    along = n[0] * f_t_dot[0] + n[1] * f_t_dot[1] + n[2] * f_t_dot[2]
    b3d_dot = -(f_t_dot - along * n) / norm  # (1)
    e = cross(axis, b3d)  # (2)
    omega_ff = cross(b3d, b3d_dot)
    omega_d_i = k_p * e + omega_ff
    omega_i = matvec3(R, omega)  # inertial angular velocity
    axis_dot = cross(omega_i, axis)
    e_dot = cross(axis_dot, b3d) + cross(axis, b3d_dot)
    omega_d = matTvec3(R, omega_d_i) + bar  # (3)
    omega_d_dot = -cross(omega, omega_d) + matTvec3(R, k_p * e_dot)
    acc = np.zeros(3)  # (4): x, y only; the spin is free
    for a in range(2):
        acc[a] = omega_d_dot[a] + k_d * (omega_d[a] - omega[a]) - sigma_b[a]
    tau = inertia * acc + cross(omega, inertia * omega)
    out = np.empty(5)
    out[0], out[1], out[2] = tau[0], tau[1], 0.0
    b3 = np.empty(3)
    for a in range(3):
        b3[a] = R[a, 2]
    # (5): the wanted force along the thrust axis, divided by the cone's cosine in relaxed hover
    cos_err = -(n[0] * axis[0] + n[1] * axis[1] + n[2] * axis[2])
    if u_hold_max > 0.0:
        # (5') the wanted force's size along the controlled axis, kept while it is tilted
        # away: it spins the vehicle up and holds its height through the tumble
        out[3] = min(mass * norm / (max(n_b[2], 0.5) * max(cos_err, HOLD_MIN_COS)), u_hold_max)
    else:
        out[3] = max(-mass * (f_t[0] * b3[0] + f_t[1] * b3[1] + f_t[2] * b3[2]), u_min) / max(n_b[2], 0.5)
    out[4] = math.acos(min(1.0, max(-1.0, cos_err)))
    return out
