"""Reference trajectories with analytic derivatives to 4th order (NED, m, s).

Every trajectory answers `sample(t)` with a `(5, 3)` array `[p, p', p'', p''', p'''']` and a
yaw reference with its rate. The controller needs p'' (feed-forward) and p''' (reference
rates, docs/equations.md §4); p'''' is there for smoothness checks and for the observer-based variants.

- `Hold`: a fixed point.
- `RestToRest`: 9th-order polynomial between two points, all derivatives to 4th order zero
  at both ends: `p0 + (p1 - p0) h(s)`, `h = 126 s^5 - 420 s^6 + 540 s^7 - 315 s^8 + 70 s^9`.
- `Circle`: horizontal circle, constant speed.
- `FigureEight`: horizontal 1:2 Lissajous figure.
- `Sequence`: segments back to back (a mission: take-off, pattern, landing); each segment
  is sampled in its own time.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Protocol, Sequence as Seq

import numpy as np

from companion._kernels.jit import kernel

# h(s) and its derivatives: coefficients of s^k, k = 0..9, for derivative orders 0..4
_H = np.zeros((5, 10))
_H[0, 5:] = [126.0, -420.0, 540.0, -315.0, 70.0]
for _d in range(1, 5):
    _H[_d, :-1] = _H[_d - 1, 1:] * np.arange(1, 10)


@kernel
def _rest_to_rest(t: float, duration: float, start: np.ndarray, delta: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Rows: position and its first four time derivatives; column 3 carries the profile
    h and h' (for yaw). s = t / duration is clamped to [0, 1]."""
    s = min(max(t / duration, 0.0), 1.0)
    inside = 0.0 < t < duration
    out = np.zeros((5, 4))
    for d in range(5):
        acc = 0.0
        for k in range(9, -1, -1):  # Horner
            acc = acc * s + H[d, k]
        h = acc / duration ** d if (d == 0 or inside) else 0.0
        for a in range(3):
            out[d, a] = h * delta[a] + (start[a] if d == 0 else 0.0)
        out[d, 3] = h
    return out


class Trajectory(Protocol):
    duration_s: float

    def sample(self, t: float) -> tuple[np.ndarray, float, float]:
        """`(derivs (5, 3), yaw (rad), yaw rate (rad/s))` at time t (s)."""


@dataclass
class Hold:
    position: np.ndarray
    yaw: float = 0.0
    duration_s: float = math.inf

    def sample(self, t: float) -> tuple[np.ndarray, float, float]:
        out = np.zeros((5, 3))
        out[0] = self.position
        return out, self.yaw, 0.0


@dataclass
class RestToRest:
    start: np.ndarray
    end: np.ndarray
    duration_s: float
    yaw_start: float = 0.0
    yaw_end: float = 0.0

    def __post_init__(self) -> None:
        self.start = np.asarray(self.start, float)
        self._delta = np.asarray(self.end, float) - self.start

    def sample(self, t: float) -> tuple[np.ndarray, float, float]:
        out = _rest_to_rest(t, self.duration_s, self.start, self._delta, _H)
        dyaw = self.yaw_end - self.yaw_start
        return out[:, :3], self.yaw_start + dyaw * out[0, 3], dyaw * out[1, 3]


@dataclass
class Circle:
    centre: np.ndarray
    radius_m: float
    period_s: float
    phase_rad: float = 0.0
    duration_s: float = math.inf
    yaw: float = 0.0

    def sample(self, t: float) -> tuple[np.ndarray, float, float]:
        w = 2.0 * math.pi / self.period_s
        a = w * t + self.phase_rad
        out = np.zeros((5, 3))
        for k in range(5):
            # d^k/dt^k [cos a, sin a] = w^k [cos(a + k pi/2), sin(a + k pi/2)]
            out[k, 0] = self.radius_m * w ** k * math.cos(a + k * math.pi / 2)
            out[k, 1] = self.radius_m * w ** k * math.sin(a + k * math.pi / 2)
        out[0] += self.centre
        return out, self.yaw, 0.0


@dataclass
class FigureEight:
    centre: np.ndarray
    size_m: tuple[float, float]  # half-extent along north and east
    period_s: float
    duration_s: float = math.inf
    yaw: float = 0.0
    ramp_s: float = 0.0  # the phase rate rises from 0 to full over this long (no velocity step at the start)
    cruise_s: float = math.inf  # with ramp_s: this long at full rate, then it falls back to 0 over ramp_s (at rest)

    def sample(self, t: float) -> tuple[np.ndarray, float, float]:
        w = 2.0 * math.pi / self.period_s
        out = np.zeros((5, 3))
        if self.ramp_s > 0.0:
            th = _ramped_phase(t, w, self.ramp_s, self.cruise_s)
            out[:, 0] = self.size_m[0] * _sin_derivatives(th)
            out[:, 1] = self.size_m[1] * _sin_derivatives(2.0 * th) / 2.0
        else:
            for k in range(5):
                out[k, 0] = self.size_m[0] * w ** k * math.sin(w * t + k * math.pi / 2)
                out[k, 1] = self.size_m[1] * (2 * w) ** k * math.sin(2 * w * t + k * math.pi / 2) / 2.0
        out[0] += self.centre
        return out, self.yaw, 0.0


def _ramped_phase(t: float, w: float, ramp_s: float, cruise_s: float = math.inf) -> np.ndarray:
    """The phase theta and its first four derivatives, for a phase rate that rises as
    `w s(t / ramp_s)`, s(u) = u^3 (10 - 15 u + 6 u^2) the quintic smoothstep (so the
    acceleration and jerk of the path are continuous; its snap jumps at the ramp's ends),
    and is w after the ramp; after `cruise_s` at w it falls back to 0 the same way (mirrored)."""
    end = 2.0 * ramp_s + cruise_s
    if t >= end:
        return np.array([w * (end - ramp_s), 0.0, 0.0, 0.0, 0.0])
    if t > ramp_s + cruise_s:  # the ramp down: the ramp up run backwards from the end
        up = _ramped_phase(end - t, w, ramp_s)
        return np.array([w * (end - ramp_s) - up[0], up[1], -up[2], up[3], -up[4]])
    if t >= ramp_s:
        return np.array([w * (t - 0.5 * ramp_s), w, 0.0, 0.0, 0.0])
    u = max(t, 0.0) / ramp_s
    S = u ** 4 * (2.5 - 3.0 * u + u * u)  # the integral of s from 0 to u (1/2 at u = 1)
    s = u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u)
    s1 = 30.0 * u * u * (1.0 - u) ** 2
    s2 = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    s3 = 60.0 * (1.0 - 6.0 * u + 6.0 * u * u)
    return np.array([w * ramp_s * S, w * s, w * s1 / ramp_s, w * s2 / ramp_s ** 2, w * s3 / ramp_s ** 3])


def _sin_derivatives(th: np.ndarray) -> np.ndarray:
    """d^k/dt^k sin(theta(t)) for k = 0..4 from theta and its derivatives (Faa di Bruno)."""
    a, d1, d2, d3, d4 = th
    s, c = math.sin(a), math.cos(a)
    return np.array([
        s,
        c * d1,
        -s * d1 ** 2 + c * d2,
        -c * d1 ** 3 - 3.0 * s * d1 * d2 + c * d3,
        s * d1 ** 4 - 6.0 * c * d1 ** 2 * d2 - 3.0 * s * d2 ** 2 - 4.0 * s * d1 * d3 + c * d4,
    ])


@dataclass
class Sequence:
    """Segments flown one after another; the last one is held after its end."""

    segments: Seq[Trajectory]
    starts: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        durations = [s.duration_s for s in self.segments]
        if any(math.isinf(d) for d in durations[:-1]):
            raise ValueError("only the last segment of a sequence may be open-ended")
        self.starts = np.concatenate(([0.0], np.cumsum(durations[:-1])))
        self._starts = [float(x) for x in self.starts]

    @property
    def duration_s(self) -> float:
        return float(self.starts[-1] + self.segments[-1].duration_s)

    def segment_at(self, t: float) -> int:
        return max(0, bisect.bisect_right(self._starts, t) - 1)

    def sample(self, t: float) -> tuple[np.ndarray, float, float]:
        i = self.segment_at(t)
        return self.segments[i].sample(t - self.starts[i])


@dataclass
class Clip:
    """`inner` flown for `duration_s` only (a finite segment of an open-ended pattern)."""

    inner: Trajectory
    duration_s: float

    def sample(self, t: float) -> tuple[np.ndarray, float, float]:
        return self.inner.sample(min(t, self.duration_s))
