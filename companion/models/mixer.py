"""Control-effectiveness ("mixer") matrices built from rotor geometry (docs/equations.md §2.1, §2.5).

`[u_f; tau] = M f`: f are the signed rotor forces (N, positive = lift along -b3), u_f the
collective thrust (N) and tau the body torque (N m, FRD). Rotor j sits at angle a_j
(clockwise from the nose, seen from above) and radius r, at `(x, y) = (r cos a_j, r sin a_j)`
in FRD; its force gives roll torque `-y_j f_j`, pitch torque `x_j f_j` and yaw torque
`s_j b f_j` (s_j the rotor's yaw sign, b the drag-to-thrust ratio in m).

Rotors are numbered clockwise from the front-right arm [2.5.1, A.1.2]. The preset layouts
reproduce the dissertation's quad [A.2], hex [A.5] and octo [A.8] matrices.
"""

from __future__ import annotations

import numpy as np

# name -> (angles in degrees clockwise from the nose, yaw signs)
LAYOUTS: dict[str, tuple[tuple[float, ...], tuple[int, ...]]] = {
    "quad-x": ((45.0, 135.0, 225.0, 315.0), (1, -1, 1, -1)),
    "hex-x": ((30.0, 90.0, 150.0, 210.0, 270.0, 330.0), (1, -1, 1, -1, 1, -1)),
    "octo-x": (tuple(22.5 + 45.0 * k for k in range(8)), (-1, 1, -1, 1, -1, 1, -1, 1)),
}


def rotor_positions(angles_rad: np.ndarray, radius: float) -> np.ndarray:
    """Rotor positions (n, 2) in the body x-y plane (m)."""
    return np.column_stack((radius * np.cos(angles_rad), radius * np.sin(angles_rad)))


def mixer_matrix(angles_rad: np.ndarray, radius: float, yaw_signs: np.ndarray, drag_ratio: float) -> np.ndarray:
    """The 4 x n matrix M of docs/equations.md §2.1 (rows: thrust, roll, pitch, yaw)."""
    xy = rotor_positions(np.asarray(angles_rad, float), radius)
    n = xy.shape[0]
    M = np.empty((4, n))
    M[0] = 1.0
    M[1] = -xy[:, 1]
    M[2] = xy[:, 0]
    M[3] = np.asarray(yaw_signs, float) * drag_ratio
    # Exact zeros where the geometry gives them (cos 90 deg is 6e-17, not 0), so that
    # rank tests and printed matrices read as the dissertation's.
    M[np.abs(M) < 1e-12 * max(radius, 1.0)] = 0.0
    return M


def failure_matrix(n_rotors: int, mode: int) -> np.ndarray:
    """`F(i) = diag(d)`, d_j = 0 for j = i else 1; mode 0 is nominal (docs/equations.md §2.5).

    Modes and rotors are 1-based as in the dissertation.
    """
    if not 0 <= mode <= n_rotors:
        raise ValueError(f"failure mode {mode} outside 0..{n_rotors}")
    d = np.ones(n_rotors)
    if mode:
        d[mode - 1] = 0.0
    return np.diag(d)


def opposite_rotor(rotor: int, n_rotors: int) -> int:
    """The rotor across the centre from `rotor` (1-based): j = i +- n/2 [3.6]."""
    half = n_rotors // 2
    return rotor + half if rotor <= half else rotor - half


def min_energy_inverse(M: np.ndarray) -> np.ndarray:
    """`M^+ = M^T (M M^T)^-1` for a full-row-rank M; pinv otherwise (docs/equations.md §6)."""
    if np.linalg.matrix_rank(M) == M.shape[0]:
        return M.T @ np.linalg.inv(M @ M.T)
    return np.linalg.pinv(M)
