"""Rotor speed <-> ESC PWM pulse width (docs/equations.md §2.4, [A.2, A.15]).

Each direction is a calibrated quadratic `PWM = a w^2 + b w + c` (w in rad/s, PWM in us).
A unidirectional ESC has only the forward map (c is the pulse at which the motor starts);
a bidirectional (3D) ESC has both, with a dead band between the reverse map's c (the
largest pulse that still turns backwards) and the forward map's c. Pulses are clamped to
the configured limits; the inverse maps a pulse to the speed the ESC settles at, with the
dead band and anything below a unidirectional ESC's start pulse mapping to 0. The pulses a
controller sends are whole microseconds (`whole_pulses`): what the ESC receives, and so
what the speed it settles at must be computed from.

Coefficients travel as float64 arrays `(a, b, c)`; kernels loop over rotors.
"""

from __future__ import annotations

import math

import numpy as np

from companion._kernels.jit import kernel, kernel_step


@kernel
def _quadratic(coeffs: np.ndarray, w: float) -> float:
    return (coeffs[0] * w + coeffs[1]) * w + coeffs[2]


@kernel
def _root(coeffs: np.ndarray, pwm: float, forward: bool) -> float:
    """The speed of one direction's map at `pwm`: the root on that direction's branch."""
    a, b, c = coeffs[0], coeffs[1], coeffs[2] - pwm
    if abs(a) < 1e-15:
        return -c / b
    disc = max(b * b - 4.0 * a * c, 0.0)
    # Numerically stable roots; pick the one of the right sign closest to zero speed.
    sq = math.sqrt(disc)
    q = -0.5 * (b + sq) if b >= 0.0 else -0.5 * (b - sq)
    r1 = q / a
    r2 = c / q if q != 0.0 else r1
    if forward:
        lo, hi = (r1, r2) if r1 < r2 else (r2, r1)
        return hi if lo < 0.0 else lo
    lo, hi = (r1, r2) if r1 < r2 else (r2, r1)
    return lo if hi > 0.0 else hi


@kernel
def pwm_from_speed(
    w: np.ndarray, fwd: np.ndarray, rev: np.ndarray, reversible: bool, pwm_min: float, pwm_max: float
) -> np.ndarray:
    """Pulse widths (us, unrounded, clamped) that command speeds `w` (rad/s)."""
    out = np.empty(w.shape[0])
    for j in range(w.shape[0]):
        if w[j] > 0.0 or (w[j] == 0.0 and not reversible):
            p = _quadratic(fwd, max(w[j], 0.0)) if w[j] > 0.0 else pwm_min
        elif w[j] == 0.0:
            p = 0.5 * (rev[2] + fwd[2])  # middle of the dead band: stopped
        else:
            p = _quadratic(rev, w[j])
        out[j] = min(pwm_max, max(pwm_min, p))
    return out


@kernel_step
def whole_pulses(
    w: np.ndarray, fwd: np.ndarray, rev: np.ndarray, reversible: bool, pwm_min: float, pwm_max: float
) -> np.ndarray:
    """Pulse widths (us) that command speeds `w` (rad/s), clamped to [pwm_min, pwm_max] and
    rounded to whole microseconds (half to even), as the flight controller forwards them."""
    return np.round(pwm_from_speed(w, fwd, rev, reversible, pwm_min, pwm_max))


@kernel
def speed_from_pwm(
    pwm: np.ndarray, fwd: np.ndarray, rev: np.ndarray, reversible: bool, pwm_min: float, pwm_max: float
) -> np.ndarray:
    """Speeds (rad/s) an ESC settles at for pulses `pwm` (us), after clamping."""
    out = np.empty(pwm.shape[0])
    for j in range(pwm.shape[0]):
        p = min(pwm_max, max(pwm_min, pwm[j]))
        if p >= fwd[2] and (p > fwd[2] or not reversible):
            out[j] = _root(fwd, p, True) if p > fwd[2] else 0.0
        elif reversible and p < rev[2]:
            out[j] = _root(rev, p, False)
        else:
            out[j] = 0.0
    return out
