"""Geometric attitude control on SO(3): the desired attitude from the translational law and
Lee's law with disturbance compensation (docs/equations.md §9, [2.53, 2.61, 2.63-2.65, 2.67]).

Frames: R, Rd map body / desired body (FRD) to NED; body rates rad/s FRD; torques N m FRD;
`sigma_I` the rotational disturbance as an inertial angular acceleration (rad/s^2, NED).

Desired attitude [2.63-2.65]. With the translational command `f_t` (m/s^2, NED, docs/equations.md §4,
including `-g e3`), the desired thrust force is `F = m f_t` and thrust acts along `-b3`, so
`b3d = -F/|F|`. For a heading point `p = [cos psi_r, sin psi_r, 0]` (the seed's `[1, 0, 0]`
is psi_r = 0), `b2d = (b3d x p)/|b3d x p|` and `b1d = b2d x b3d`, which equals the
dissertation's (2.64) `-(b3d x (b3d x p))/|.|`. Handedness: `b1d x b2d = (b2d x b3d) x b2d = b3d`, so
`Rd = [b1d b2d b3d]` has determinant +1 (the dissertation's printed order does not;
tests/test_geometric_attitude.py checks it). At hover (`f_t = -g e3`, psi_r = 0) Rd = I.

Lee's law [2.53, 2.61], with `C = R^T Rd`:

    e_R = S^-1(Rd^T R - R^T Rd)/2,   e_W = Omega_b - C Omega_bd,
    tau = J(-kR e_R - kW e_W) + Omega_b x J Omega_b - J(S(Omega_b) C Omega_bd - C Omega_bd') - J R^T sigma_I^.

With `J Omega_b' = tau - Omega_b x J Omega_b + J R^T sigma_I` (the plant) and
`d/dt(C Omega_bd) = -S(Omega_b) C Omega_bd + C Omega_bd'`, it gives exactly
`e_W' = -kR e_R - kW e_W` when the disturbance estimate is right; near Rd, `e_R' ~ e_W`, so
kR, kW play the roles of beta1, beta2 of the Euler law (docs/equations.md §4) per body axis.

Upside down. `|e_R| = sin(theta)` (theta the angle of Rd^T R) is zero at theta = pi: the
printed law's torque from the seed's R(0), 178.2 deg from Rd, is only sin(1.8 deg) = 3 % of
its size at 90 deg, so the vehicle leaves the inverted attitude slowly and falls meanwhile.
`[control] geometric_error = "half-angle"` (the vehicle file's choice) uses the gradient
of Lee's second error function `2 - sqrt(1 + tr(Rd^T R))` instead, scaled by 4:
`e_R / sqrt(1 + tr(Rd^T R)) * 2`, of size `2 sin(theta/2)`; near Rd it equals e_R (same
linear error dynamics), and it is largest upside down. "lee" keeps the printed law.

Thrust: the magnitude along the actual thrust axis, `u = -F . b3` (Lee's projection), so an
upside-down vehicle does not push itself towards the ground; it is bounded below by
`u_min` (the rotors keep spinning to give torque).

Attitude error [2.67]: `Psi = tr(I - Rd^T R)/2` in [0, 2]; 2 is upside down from Rd.
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel
from companion.models.rotation import cross, matTmul3, matTvec3, matvec3

HALF_ANGLE_FLOOR = 1e-3  # 1 + tr(Rd^T R) at exactly upside down is 0: the error's direction is then arbitrary


@kernel
def desired_attitude(f_t: np.ndarray, psi_r: float) -> np.ndarray:
    """Rd (3x3, desired body FRD -> NED) whose `-b3d` points along f_t (m/s^2, NED) and
    whose heading is psi_r (rad) [2.63-2.65]."""
    n = math.sqrt(f_t[0] * f_t[0] + f_t[1] * f_t[1] + f_t[2] * f_t[2])
    b3 = -f_t / n
    p = np.empty(3)
    p[0], p[1], p[2] = math.cos(psi_r), math.sin(psi_r), 0.0
    b2 = cross(b3, p)
    b2 /= math.sqrt(b2[0] * b2[0] + b2[1] * b2[1] + b2[2] * b2[2])
    b1 = cross(b2, b3)
    Rd = np.empty((3, 3))
    Rd[:, 0] = b1
    Rd[:, 1] = b2
    Rd[:, 2] = b3
    return Rd


@kernel
def attitude_error(R: np.ndarray, Rd: np.ndarray) -> float:
    """`Psi = tr(I - Rd^T R)/2` [2.67] (0 on Rd, 2 upside down from it)."""
    tr = 0.0
    for a in range(3):
        for i in range(3):
            tr += Rd[a, i] * R[a, i]
    return 0.5 * (3.0 - tr)


@kernel
def lee_torque(R: np.ndarray, Rd: np.ndarray, omega_b: np.ndarray, omega_bd: np.ndarray,
               omega_bd_dot: np.ndarray, sigma_I: np.ndarray, inertia: np.ndarray,
               kR: np.ndarray, kW: np.ndarray, half_angle: bool) -> tuple:
    """(tau, e_R, e_W) of Lee's law with disturbance compensation [2.53, 2.61]: tau in N m
    FRD; `inertia` diag(J) (kg m^2); kR (1/s^2), kW (1/s) per body axis; `half_angle`: the
    attitude error scaled to 2 sin(theta/2) (module docstring)."""
    A = matTmul3(Rd, R)
    e_R = np.empty(3)
    e_R[0] = 0.5 * (A[2, 1] - A[1, 2])
    e_R[1] = 0.5 * (A[0, 2] - A[2, 0])
    e_R[2] = 0.5 * (A[1, 0] - A[0, 1])
    if half_angle:
        # |e_R| = sin(theta) vanishes upside down; 2 e_R / sqrt(1 + tr(Rd^T R)) has size
        # 2 sin(theta/2): the same near Rd, largest at theta = pi (module docstring)
        c = 1.0 + A[0, 0] + A[1, 1] + A[2, 2]
        e_R *= 2.0 / math.sqrt(max(c, HALF_ANGLE_FLOOR))
    C = matTmul3(R, Rd)
    omega_d_body = matvec3(C, omega_bd)  # the desired rate seen in the body
    e_W = omega_b - omega_d_body
    feed = cross(omega_b, omega_d_body) - matvec3(C, omega_bd_dot)
    acc = -kR * e_R - kW * e_W - feed - matTvec3(R, sigma_I)
    tau = inertia * acc + cross(omega_b, inertia * omega_b)
    return tau, e_R, e_W


@kernel
def thrust_along_axis(f_t: np.ndarray, R: np.ndarray, mass: float, u_min: float) -> float:
    """`u = max(-m f_t . b3, u_min)` (N): the desired force's part along the thrust axis."""
    u = -mass * (f_t[0] * R[0, 2] + f_t[1] * R[1, 2] + f_t[2] * R[2, 2])
    return max(u, u_min)
