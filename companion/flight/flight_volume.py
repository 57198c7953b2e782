"""The flight volume: the box, in the mocap frame (NED, m), that a flight must stay in.

A mission's `[safety] volume_min` / `volume_max` bound the north, east and down
coordinates. A trajectory that leaves the box is refused before arming
(`first_exit`); a vehicle that leaves it in flight is landed where it is (`contains`).
Pure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEFT_VOLUME = "left the volume"


@dataclass(frozen=True)
class FlightVolume:
    lo: np.ndarray  # (3,) NED minimum
    hi: np.ndarray  # (3,) NED maximum

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        if lo.shape != (3,) or hi.shape != (3,) or not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise ValueError("a flight volume is two finite NED points")
        if not (lo < hi).all():
            raise ValueError(f"volume_min {lo.tolist()} must be below volume_max {hi.tolist()} on every axis")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def contains(self, p: np.ndarray) -> bool:
        """`p` (NED, m) is inside the box (its faces included). A non-finite point is not."""
        return bool(np.all(p >= self.lo) and np.all(p <= self.hi))

    def first_exit(self, t: np.ndarray, points: np.ndarray) -> tuple[float, np.ndarray] | None:
        """The first sample of a path (times `t` (N,), NED points (N, 3)) outside the box, or None."""
        outside = ~(np.all(points >= self.lo, axis=1) & np.all(points <= self.hi, axis=1))
        if not outside.any():
            return None
        k = int(np.argmax(outside))
        return float(t[k]), points[k]

    def describe_exit(self, p: np.ndarray) -> str:
        """Which faces a point outside the box crossed, in words."""
        names = ("north", "east", "down")
        parts = []
        for a in range(3):
            if p[a] < self.lo[a]:
                parts.append(f"{names[a]} {p[a]:.2f} < {self.lo[a]:g}")
            elif p[a] > self.hi[a]:
                parts.append(f"{names[a]} {p[a]:.2f} > {self.hi[a]:g}")
        return ", ".join(parts) or "inside"
