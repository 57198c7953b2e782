"""Attitude kinematics in the project's conventions (docs/equations.md §1).

Inertial frame NED, body frame FRD. Euler angles Z-Y-X, `eta = [phi, theta, psi]` (rad),
`R = Rz(psi) Ry(theta) Rx(phi)` maps body vectors to NED. Quaternions are Hamilton,
scalar first, body->NED (PX4's `ATTITUDE_QUATERNION` convention).

All functions are numba kernels on scalars and 3-vectors (float64).
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel


@kernel
def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@kernel
def thrust_axis(phi: float, theta: float, psi: float) -> np.ndarray:
    """`R3(eta)`, the third column of R: the body z axis in NED (docs/equations.md §1)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    out = np.empty(3)
    out[0] = cf * st * cp + sf * sp
    out[1] = cf * st * sp - sf * cp
    out[2] = cf * ct
    return out


@kernel
def rotation_from_euler(phi: float, theta: float, psi: float) -> np.ndarray:
    """`R = Rz(psi) Ry(theta) Rx(phi)` (body -> NED)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    R = np.empty((3, 3))
    R[0, 0] = ct * cp
    R[0, 1] = sf * st * cp - cf * sp
    R[0, 2] = cf * st * cp + sf * sp
    R[1, 0] = ct * sp
    R[1, 1] = sf * st * sp + cf * cp
    R[1, 2] = cf * st * sp - sf * cp
    R[2, 0] = -st
    R[2, 1] = sf * ct
    R[2, 2] = cf * ct
    return R


@kernel
def euler_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """`Psi(eta)` with `eta' = Psi Omega` (docs/equations.md §1, [2.1.1])."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    P = np.empty((3, 3))
    P[0, 0] = 1.0
    P[0, 1] = sf * tt
    P[0, 2] = cf * tt
    P[1, 0] = 0.0
    P[1, 1] = cf
    P[1, 2] = -sf
    P[2, 0] = 0.0
    P[2, 1] = sf / ct
    P[2, 2] = cf / ct
    return P


@kernel
def body_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """`W = Psi^-1` with `Omega = W eta'` (docs/equations.md §1)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    W = np.empty((3, 3))
    W[0, 0] = 1.0
    W[0, 1] = 0.0
    W[0, 2] = -st
    W[1, 0] = 0.0
    W[1, 1] = cf
    W[1, 2] = sf * ct
    W[2, 0] = 0.0
    W[2, 1] = -sf
    W[2, 2] = cf * ct
    return W


@kernel
def body_rate_matrix_dot(phi: float, theta: float, phi_dot: float, theta_dot: float) -> np.ndarray:
    """`W'`, the time derivative of W along `(phi', theta')`."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    D = np.zeros((3, 3))
    D[0, 2] = -ct * theta_dot
    D[1, 1] = -sf * phi_dot
    D[1, 2] = cf * ct * phi_dot - sf * st * theta_dot
    D[2, 1] = -cf * phi_dot
    D[2, 2] = -sf * ct * phi_dot - cf * st * theta_dot
    return D


@kernel
def quat_from_euler(phi: float, theta: float, psi: float) -> np.ndarray:
    cf, sf = math.cos(0.5 * phi), math.sin(0.5 * phi)
    ct, st = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cp, sp = math.cos(0.5 * psi), math.sin(0.5 * psi)
    q = np.empty(4)
    q[0] = cf * ct * cp + sf * st * sp
    q[1] = sf * ct * cp - cf * st * sp
    q[2] = cf * st * cp + sf * ct * sp
    q[3] = cf * ct * sp - sf * st * cp
    return q


@kernel
def euler_from_quat(q: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles of a unit quaternion (pitch clamped at +-90 deg)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out = np.empty(3)
    out[0] = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    s = min(1.0, max(-1.0, s))
    out[1] = math.asin(s)
    out[2] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


@kernel
def rotation_from_quat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[0], q[1], q[2], q[3]
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


@kernel
def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@kernel
def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation by |v| about v/|v|."""
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    q = np.empty(4)
    if angle < 1e-12:
        q[0] = 1.0
        q[1] = 0.5 * v[0]
        q[2] = 0.5 * v[1]
        q[3] = 0.5 * v[2]
    else:
        s = math.sin(0.5 * angle) / angle
        q[0] = math.cos(0.5 * angle)
        q[1] = s * v[0]
        q[2] = s * v[1]
        q[3] = s * v[2]
    return q / math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)


@kernel
def tilt_angle(q: np.ndarray) -> float:
    """Angle between body z and NED z (rad): 0 level, pi upside down."""
    c = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
    return math.acos(min(1.0, max(-1.0, c)))


@kernel
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@kernel
def matvec3(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    for i in range(3):
        out[i] = M[i, 0] * v[0] + M[i, 1] * v[1] + M[i, 2] * v[2]
    return out


# 3x3 products as loops: `@` on 3x3 arrays goes to BLAS, whose call costs more than the product
@kernel
def matmul3(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B (3x3)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return out


@kernel
def matTmul3(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A^T B (3x3)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[0, i] * B[0, j] + A[1, i] * B[1, j] + A[2, i] * B[2, j]
    return out


@kernel
def matTvec3(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """M^T v (3x3, 3)."""
    out = np.empty(3)
    for i in range(3):
        out[i] = M[0, i] * v[0] + M[1, i] * v[1] + M[2, i] * v[2]
    return out
