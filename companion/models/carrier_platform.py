"""The carrier-platform model of docs/equations.md §10 (dissertation 4.1, 4.2), as the controller
believes it.

Vertical plane, y up, angles counter-clockwise. A carrier multirotor (mass mQ, inertia IQ,
angle beta from the vertical, thrust u1 along `[-sin beta, cos beta]`, torque u2) holds a
rigid massless rod of length L on a passive revolute joint at its centre of mass; the rod
is fixed to a platform (mass mP, inertia IP, angle alpha) whose two rotors push with u3
along `[cos alpha, sin alpha]`, perpendicular to the rod, with no net moment. The carrier
sits at `pQ = pP + L [-sin alpha, cos alpha]`. With `q1 = [xP, yP, alpha]` (m, m, rad):

    M(q1) q1'' + C(q1, q1') q1' + G(q1) = tau(q1, beta, u1, u3)         (4.1)
    IQ beta'' = u2                                                      (4.2)

    M   = [[mP+mQ, 0, -mQ L c(alpha)], [0, mP+mQ, -mQ L s(alpha)],
           [-mQ L c(alpha), -mQ L s(alpha), IP + mQ L^2]]
    C   = [[0, 0, mQ L alpha' s(alpha)], [0, 0, -mQ L alpha' c(alpha)], [0, 0, 0]]
    G   = [0, (mP+mQ) g, -mQ g L s(alpha)]
    tau = [u3 c(alpha) - u1 s(beta), u3 s(alpha) + u1 c(beta), u1 L s(beta - alpha)]

`f = M^-1 (-C q1' - G)` is the drift of (4.7): `q1'' = f + M^-1 tau`. These functions
are the controller's; the simulated plant (`sitl.plant.carrier_platform`) integrates
equations it derives itself, and a test compares the two.

Parameters travel as one structured record (`companion._kernels.record.Record`) with
fields `mP, mQ, IP, IQ, L, g` (kg, kg m^2, m, m/s^2).
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel
from companion._kernels.record import Record


def model_params(mP: float, mQ: float, IP: float, IQ: float, L: float, g: float) -> Record:
    """The record the kernels below read."""
    return Record(mP=float(mP), mQ=float(mQ), IP=float(IP), IQ=float(IQ), L=float(L), g=float(g))


@kernel
def mass_matrix(alpha: float, P) -> np.ndarray:
    """M(q1) of (4.1), 3x3."""
    p = P[0]
    M = np.empty((3, 3))
    m = p.mP + p.mQ
    a = p.mQ * p.L
    M[0, 0] = m
    M[0, 1] = 0.0
    M[0, 2] = -a * math.cos(alpha)
    M[1, 0] = 0.0
    M[1, 1] = m
    M[1, 2] = -a * math.sin(alpha)
    M[2, 0] = M[0, 2]
    M[2, 1] = M[1, 2]
    M[2, 2] = p.IP + p.mQ * p.L * p.L
    return M


@kernel
def bias_forces(alpha: float, alpha_dot: float, P) -> np.ndarray:
    """`C(q1, q1') q1' + G(q1)` of (4.1) (N, N, N m); C acts on alpha' only."""
    p = P[0]
    a = p.mQ * p.L
    out = np.empty(3)
    out[0] = a * alpha_dot * alpha_dot * math.sin(alpha)
    out[1] = -a * alpha_dot * alpha_dot * math.cos(alpha) + (p.mP + p.mQ) * p.g
    out[2] = -p.mQ * p.g * p.L * math.sin(alpha)
    return out


@kernel
def input_map(alpha: float, beta: float, u1: float, u3: float, P) -> np.ndarray:
    """tau of (4.1): the generalised forces of the thrusts u1 (carrier) and u3 (platform)."""
    L = P[0].L
    out = np.empty(3)
    out[0] = u3 * math.cos(alpha) - u1 * math.sin(beta)
    out[1] = u3 * math.sin(alpha) + u1 * math.cos(beta)
    out[2] = u1 * L * math.sin(beta - alpha)
    return out


@kernel
def solve3(M: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`M^-1 b` for a 3x3 M by Cramer's rule (M is positive definite here: det > 0)."""
    c00 = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    c01 = M[1, 2] * M[2, 0] - M[1, 0] * M[2, 2]
    c02 = M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]
    det = M[0, 0] * c00 + M[0, 1] * c01 + M[0, 2] * c02
    out = np.empty(3)
    out[0] = (b[0] * c00 + M[0, 1] * (b[2] * M[1, 2] - b[1] * M[2, 2]) + M[0, 2] * (b[1] * M[2, 1] - b[2] * M[1, 1])) / det
    out[1] = (M[0, 0] * (b[1] * M[2, 2] - M[1, 2] * b[2]) + b[0] * c01 + M[0, 2] * (M[1, 0] * b[2] - b[1] * M[2, 0])) / det
    out[2] = (M[0, 0] * (M[1, 1] * b[2] - b[1] * M[2, 1]) + M[0, 1] * (b[1] * M[2, 0] - M[1, 0] * b[2]) + b[0] * c02) / det
    return out


@kernel
def accelerations(q: np.ndarray, qd: np.ndarray, beta: float, u1: float, u2: float, u3: float, P) -> np.ndarray:
    """`[xP'', yP'', alpha'', beta'']` of (4.1)-(4.2): `M^-1 (tau - C q1' - G)`, `u2 / IQ`."""
    M = mass_matrix(q[2], P)
    rhs = input_map(q[2], beta, u1, u3, P) - bias_forces(q[2], qd[2], P)
    out = np.empty(4)
    out[:3] = solve3(M, rhs)
    out[3] = u2 / P[0].IQ
    return out
