"""The rotational EHGO on SO(3): the columns of R and their rates as vectors in R^18
(docs/equations.md §9, [2.49-2.58], App. D), and the desired-attitude observer (docs/equations.md §9, [2.59, 2.60]).

Frames: R maps body (FRD) to inertial (NED), column i is body axis i in NED. `Omega_I` is
the angular velocity in NED, `Omega_b = R^T Omega_I` in FRD (rad/s); torques N m FRD;
`sigma_I` the rotational disturbance as an inertial angular acceleration (rad/s^2).

Each column obeys [2.50-2.52]

    r_i'' = f(r_i, r_i') + g(r_i) tau + varsigma_i,   varsigma_i = sigma_I x r_i,
    f = [J_I^-1 (-Omega_I x J_I Omega_I)] x r_i + Omega_I x r_i',  g tau = (J_I^-1 R tau) x r_i,

with `J_I = R J R^T` and `Omega_I = (sum_j r_j x r_j')/2` [2.49]. Because
`J_I^-1 (Omega_I x J_I Omega_I) = R J^-1 (Omega_b x J Omega_b)`, the known part is
`alpha_I x r_i + Omega_I x r_i'` with `alpha_I = R J^-1 (tau - Omega_b x J Omega_b)`, the
inertial angular acceleration: no 3x3 inverse per tick.

The observer is a third-order chain [r_i, r_i', varsigma_i] per component of each column
(2.56): nine scalar chains of relative degree 2, stored as one (9, 3) block (row 3 i + a is
component a of column i) and updated by the same batched `ehgo.correct` / `ehgo.propagate`
kernels, with the same exact discretisation and pole-matched gain as the Euler chains
(docs/equations.md §5.4; `ehgo.design_chain`). Its outputs [2.57, 2.58]:

    sigma_I^ = (sum_i r_i x varsigma_i^)/2,   Omega_I^ = (sum_i r_i^ x r_i'^)/2,   Omega_b^ = R^^T Omega_I^.

(`sum_i r_i x (s x r_i) = 2 s` and `sum_i r_i x (w x r_i) = 2 w` for orthonormal columns.)

Projection every tick after the correction (App. D): R^ to the nearest rotation (its
orthogonal polar factor, by Newton's iteration; the dissertation's `exp(skew(log R))` is
the same point), and R^' to the tangent space at the
projected R^: `r_i'^ <- Omega_I^ x r_i^`. That is the orthogonal projection of R^' onto
`T_R SO(3) = {R S(w)}` (its w is exactly (2.58)'s), which puts each `r_i'` in the plane
orthogonal to `r_i` as App. D asks and also makes `R^T R'` skew.

The desired-attitude observer (2.59) is the same chain on the columns of Rd with no known
part: its states are Rd, Rd', Rd'' (the last the chain's "disturbance"), and [2.60]

    Omega_bd = S^-1(Rd^T Rd'),   Omega_bd' = S^-1(Rd'^T Rd' + Rd^T Rd'') = S^-1(Rd^T Rd'')

(Rd'^T Rd' is symmetric; S^-1 here takes the skew part, `vee((A - A^T)/2)`, so the
estimates' small non-skew residue is discarded rather than read as a rate).
"""

from __future__ import annotations

import numpy as np

from companion._kernels.jit import kernel
from companion.estimation import ehgo
from companion.models.rotation import cross, matTmul3, matTvec3, matvec3

POLAR_TOL = 1e-13  # Newton's polar iteration stops when an entry changes by less
POLAR_MAX_ITER = 30


@kernel
def columns(X: np.ndarray, state: int) -> np.ndarray:
    """The 3x3 matrix whose column i is state `state` of chains 3 i .. 3 i + 2 of X (9, rho)."""
    M = np.empty((3, 3))
    for i in range(3):
        for a in range(3):
            M[a, i] = X[3 * i + a, state]
    return M


@kernel
def flatten(M: np.ndarray) -> np.ndarray:
    """A 3x3 matrix as the (9,) measurement of the column chains (row 3 i + a = M[a, i])."""
    y = np.empty(9)
    for i in range(3):
        for a in range(3):
            y[3 * i + a] = M[a, i]
    return y


@kernel
def vee_skew(A: np.ndarray) -> np.ndarray:
    """`S^-1((A - A^T)/2)`: the vector of A's skew-symmetric part."""
    out = np.empty(3)
    out[0] = 0.5 * (A[2, 1] - A[1, 2])
    out[1] = 0.5 * (A[0, 2] - A[2, 0])
    out[2] = 0.5 * (A[1, 0] - A[0, 1])
    return out


@kernel
def inertial_rate(R: np.ndarray, R_dot: np.ndarray) -> np.ndarray:
    """`Omega_I = (sum_j r_j x r_j')/2` [2.49, 2.58] (rad/s, NED)."""
    w = np.zeros(3)
    for j in range(3):
        w[0] += 0.5 * (R[1, j] * R_dot[2, j] - R[2, j] * R_dot[1, j])
        w[1] += 0.5 * (R[2, j] * R_dot[0, j] - R[0, j] * R_dot[2, j])
        w[2] += 0.5 * (R[0, j] * R_dot[1, j] - R[1, j] * R_dot[0, j])
    return w


@kernel
def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation closest to M in the Frobenius norm: its orthogonal polar factor, by
    Newton's iteration `Q <- (Q + Q^-T)/2` (quadratic convergence; an observer's R^ is
    within about 1e-3 of a rotation, so two or three steps), with `Q^-T` from the cross
    products of the columns; by SVD (`U V^T`, det +1) when det M <= 0."""
    Q = M.copy()
    C = np.empty((3, 3))  # cofactors: column i is q_(i+1) x q_(i+2), so Q^-T = C / det Q
    for _ in range(POLAR_MAX_ITER):
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            C[0, i] = Q[1, j] * Q[2, k] - Q[2, j] * Q[1, k]
            C[1, i] = Q[2, j] * Q[0, k] - Q[0, j] * Q[2, k]
            C[2, i] = Q[0, j] * Q[1, k] - Q[1, j] * Q[0, k]
        det = Q[0, 0] * C[0, 0] + Q[1, 0] * C[1, 0] + Q[2, 0] * C[2, 0]
        if det <= 0.0:
            U, _, Vt = np.linalg.svd(M)
            if np.linalg.det(U @ Vt) < 0.0:
                U[:, 2] = -U[:, 2]
            return U @ Vt
        change = 0.0
        for a in range(3):
            for i in range(3):
                new = 0.5 * (Q[a, i] + C[a, i] / det)
                change = max(change, abs(new - Q[a, i]))
                Q[a, i] = new
        if change < POLAR_TOL:
            break
    return Q


@kernel
def project(X: np.ndarray) -> None:
    """In place, App. D: states 0 of X (9, rho) to the nearest rotation R^, states 1 to the
    tangent space at R^ (`r_i' = Omega_I^ x r_i`)."""
    R = nearest_rotation(columns(X, 0))
    w = inertial_rate(R, columns(X, 1))
    for i in range(3):
        b = 3 * i
        X[b, 0], X[b + 1, 0], X[b + 2, 0] = R[0, i], R[1, i], R[2, i]
        X[b, 1] = w[1] * R[2, i] - w[2] * R[1, i]  # w x r_i
        X[b + 1, 1] = w[2] * R[0, i] - w[0] * R[2, i]
        X[b + 2, 1] = w[0] * R[1, i] - w[1] * R[0, i]


@kernel
def known_part(R: np.ndarray, R_dot: np.ndarray, torque: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """`f(r_i, r_i') + g(r_i) tau` for the three columns [2.50-2.52], as the (9,) input of
    the chains (m/s^2 of unit vectors: 1/s^2). `inertia` is diag(J) (kg m^2, FRD)."""
    w_I = inertial_rate(R, R_dot)
    w_b = matTvec3(R, w_I)
    alpha_b = (torque - cross(w_b, inertia * w_b)) / inertia
    alpha_I = matvec3(R, alpha_b)
    out = np.empty(9)
    a, w = alpha_I, w_I
    for i in range(3):
        b = 3 * i  # alpha_I x r_i + Omega_I x r_i'
        out[b] = a[1] * R[2, i] - a[2] * R[1, i] + w[1] * R_dot[2, i] - w[2] * R_dot[1, i]
        out[b + 1] = a[2] * R[0, i] - a[0] * R[2, i] + w[2] * R_dot[0, i] - w[0] * R_dot[2, i]
        out[b + 2] = a[0] * R[1, i] - a[1] * R[0, i] + w[0] * R_dot[1, i] - w[1] * R_dot[0, i]
    return out


@kernel
def disturbance(R: np.ndarray, X: np.ndarray) -> np.ndarray:
    """`sigma_I^ = (sum_i r_i x varsigma_i^)/2` [2.57] (rad/s^2, NED), with R the measured
    attitude and varsigma_i^ states 2 of X."""
    s = np.zeros(3)
    for i in range(3):
        b = 3 * i
        s[0] += 0.5 * (R[1, i] * X[b + 2, 2] - R[2, i] * X[b + 1, 2])
        s[1] += 0.5 * (R[2, i] * X[b, 2] - R[0, i] * X[b + 2, 2])
        s[2] += 0.5 * (R[0, i] * X[b + 1, 2] - R[1, i] * X[b, 2])
    return s


@kernel
def update_attitude_observer(X: np.ndarray, R_meas: np.ndarray, Lc: np.ndarray) -> None:
    """In place: correct the nine column chains with the measured R (one batched
    correction), then project (App. D)."""
    ehgo.correct(X, flatten(R_meas), Lc)
    project(X)


@kernel
def propagate_attitude_observer(X: np.ndarray, R_meas: np.ndarray, torque: np.ndarray, inertia: np.ndarray,
                                Phi: np.ndarray, Gamma: np.ndarray) -> None:
    """In place: predict the column chains over the tick with the known part at the
    measured R and the estimated rates, under the torque the rotors give (N m, FRD)."""
    ehgo.propagate(X, known_part(R_meas, columns(X, 1), torque, inertia), Phi, Gamma)


@kernel
def desired_rates(Rd: np.ndarray, Xd: np.ndarray) -> tuple:
    """(Omega_bd, Omega_bd') [2.60] (rad/s, rad/s^2, desired body frame) from the desired
    attitude Rd and its observer's Rd' (states 1) and Rd'' (states 2)."""
    return vee_skew(matTmul3(Rd, columns(Xd, 1))), vee_skew(matTmul3(Rd, columns(Xd, 2)))


def initial_state(R: np.ndarray, order: int) -> np.ndarray:
    """Chain state (9, order) of an attitude R at rest (the observer's start)."""
    X = np.zeros((9, order))
    X[:, 0] = flatten(np.asarray(R, float))
    return X
