"""Thrust coefficients per direction and the drag ratio (dissertation A.2.3, eq. A.16).

    f = c+ w^2   for w >= 0,      f = -c- w^2   for w < 0                       (A.16)

with w the rotor speed (rad/s, negative in reverse), f the rotor force (N, positive along the
forward thrust direction, so a reversed rotor pushes with f < 0) and c+, c- > 0 (N s^2).
Each direction is a robust least-squares line through the origin in w^2 (residuals in N).
When the yaw reaction torque Q (N m) is measured, the drag ratio of the mixer
(docs/equations.md §2.1, row 4: `s_j b f_j`) is the robust line through the origin Q = b f over every
turning sample; b > 0 in the vehicle file, so its magnitude is reported (the sign only says
which way the measured rotor spins).
Samples with |w| <= the stall speed carry no information about c and are left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.calibration import CalibrationError
from companion.calibration.robust import DEFAULT_K, Fit, robust_linear_fit

MIN_POINTS = 4


@dataclass(frozen=True)
class DirectionFit:
    forward: bool
    fit: Fit  # parameter "c" (N s^2), residuals in N
    speed: np.ndarray  # rad/s
    force: np.ndarray  # N

    @property
    def coeff(self) -> float:
        return self.fit.value("c")

    @property
    def coeff_se(self) -> float:
        return self.fit.se("c")


@dataclass(frozen=True)
class DragFit:
    fit: Fit  # parameter "b" (m, signed as measured), residuals in N m
    force: np.ndarray
    torque: np.ndarray

    @property
    def ratio(self) -> float:
        return abs(self.fit.value("b"))

    @property
    def ratio_se(self) -> float:
        return self.fit.se("b")


@dataclass(frozen=True)
class ThrustFit:
    fwd: DirectionFit
    rev: DirectionFit | None
    drag: DragFit | None
    n_samples: int
    n_stopped: int
    n_reverse_ignored: int

    def vehicle_updates(self) -> dict[str, float]:
        """rotors.thrust_coeff_fwd (and _rev, drag_ratio_m when measured)."""
        out = {"rotors.thrust_coeff_fwd": self.fwd.coeff}
        if self.rev is not None:
            out["rotors.thrust_coeff_rev"] = self.rev.coeff
        if self.drag is not None:
            out["rotors.drag_ratio_m"] = self.drag.ratio
        return out


def fit_thrust(speed: np.ndarray, force: np.ndarray, torque: np.ndarray | None = None, *, reversible: bool,
               stall_speed: float = 5.0, k: float = DEFAULT_K, subject: str = "thrust") -> ThrustFit:
    """Fit (A.16) to (signed speed rad/s, force N[, torque N m]) samples.

    `reversible`: both directions required; otherwise reverse samples are ignored (and do not
    enter the drag fit either).
    """
    w = np.asarray(speed, float)
    f = np.asarray(force, float)
    moving = np.abs(w) > stall_speed
    fwd_sel, rev_sel = moving & (w > 0), moving & (w < 0)
    n_rev = int(np.count_nonzero(rev_sel))
    if not np.any(fwd_sel):
        raise CalibrationError(f"{subject}: no forward samples (speed > {stall_speed:g} rad/s)")
    if reversible and n_rev == 0:
        raise CalibrationError(f"{subject}: forward samples only, but both directions are required "
                               f"(esc.reversible = true): add reverse samples (speed < 0) or pass --unidirectional")
    fwd = _direction(w[fwd_sel], f[fwd_sel], True, k, subject)
    rev = _direction(w[rev_sel], f[rev_sel], False, k, subject) if reversible else None
    drag = None
    if torque is not None:
        use = fwd_sel | (rev_sel if reversible else False)
        q = np.asarray(torque, float)[use]
        fu = f[use]
        if fu.size < MIN_POINTS:
            raise CalibrationError(f"{subject}: too few samples with torque ({fu.size}); need at least {MIN_POINTS}")
        dfit = robust_linear_fit(fu[:, None], q, ("b",), k=k, subject=f"{subject}: drag ratio")
        drag = DragFit(dfit, fu, q)
    return ThrustFit(fwd, rev, drag, int(w.size), int(np.count_nonzero(~moving)), 0 if reversible else n_rev)


def _direction(w: np.ndarray, f: np.ndarray, forward: bool, k: float, subject: str) -> DirectionFit:
    name = "forward" if forward else "reverse"
    label = f"{subject}: {name} thrust"
    if w.size < MIN_POINTS:
        raise CalibrationError(f"{label}: too few samples ({w.size}); need at least {MIN_POINTS} speeds")
    sign = 1.0 if forward else -1.0
    wrong = int(np.count_nonzero(np.sign(f) == -sign))
    if wrong > 0.2 * w.size:
        want = "f > 0 for w > 0" if forward else "f < 0 for w < 0"
        raise CalibrationError(f"{label}: {wrong} of {w.size} forces have the wrong sign for (A.16) ({want}): "
                               f"speed and force must both be signed, force positive along the forward thrust")
    fit = robust_linear_fit((sign * w**2)[:, None], f, ("c",), k=k, subject=label)
    if fit.value("c") <= 0:
        raise CalibrationError(f"{label}: fitted coefficient is not positive ({fit.value('c'):.3g} N s^2)")
    return DirectionFit(forward, fit, w, f)
