"""Divergence: a position error from the reference that stays too large for too long.

A controller that is losing the vehicle shows it first as a growing tracking error. When
the distance from the reference exceeds `max_error_m` ([safety] max_position_error_m) for
`hold_s` ([safety] max_error_s) or longer, the flight ends by the safety rules in place:
hand back to the flight controller with all rotors working, the recovery landing with one
out. A shorter excursion (a gust, a step in the reference) is allowed. Pure; metres,
seconds.
"""

from __future__ import annotations

import math

DIVERGED = "position error too large"


class DivergenceCheck:
    def __init__(self, max_error_m: float, hold_s: float) -> None:
        if not (max_error_m > 0 and hold_s >= 0):
            raise ValueError(f"divergence limits out of range: {max_error_m} m, {hold_s} s")
        self.max_error_m = max_error_m
        self.hold_s = hold_s
        self._above_since: float | None = None
        self.tripped = False

    def update(self, t: float, error_m: float) -> str | None:
        """One tick's distance from the reference (a non-finite one counts as too large).
        Returns the reason the tick it trips; None otherwise."""
        if self.tripped:
            return None
        if math.isfinite(error_m) and error_m <= self.max_error_m:
            self._above_since = None
            return None
        if self._above_since is None:
            self._above_since = t
        if t - self._above_since >= self.hold_s:
            self.tripped = True
            return f"{DIVERGED}: {error_m:.2f} m from the reference for {t - self._above_since:.2f} s " \
                   f"(limit {self.max_error_m:g} m for {self.hold_s:g} s)"
        return None
