"""Lift-off proof: a take-off from the ground must show that the vehicle flies.

A companion that only raises thrust cannot tell a vehicle that climbs from one whose ESCs
are unpowered, a propeller missing, or a foot caught: it goes on commanding a vehicle that
does not respond. So from the moment the commanded collective thrust first reaches the
hover estimate, the measured height (mocap, above the ground the vehicle stood on) must
rise by `liftoff_m` within `timeout_s`, and while it is below that the tilt must stay
under `ground_tilt_rad` (a vehicle pivoting on a caught foot tips before it rises). A
failed check is final: the runner cuts the motors and disarms.

The same height decides the landing's end: `LiftoffCheck.airborne` says whether the mocap
still sees the vehicle above `liftoff_m`, and a landing must not disarm while it does.

Pure: heights m (up positive, from the starting ground), thrust N, angles rad, times s on the
caller's clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

NO_LIFTOFF = "no lift-off"
TIPPING = "tipping on the ground"


@dataclass(frozen=True)
class LiftoffLimits:
    liftoff_m: float = 0.1  # rise that proves the vehicle flies ([takeoff] liftoff_m)
    timeout_s: float = 2.0  # from thrust at hover to that rise ([takeoff] liftoff_timeout_s)
    ground_tilt_rad: float = math.radians(15.0)  # tilt allowed below liftoff_m ([takeoff] ground_tilt_deg)

    def __post_init__(self) -> None:
        if not (self.liftoff_m > 0 and self.timeout_s > 0 and 0 < self.ground_tilt_rad < math.pi / 2):
            raise ValueError(f"lift-off limits out of range: {self}")


class LiftoffCheck:
    """Fed every take-off tick; `verdict` is None until the vehicle has lifted off (then
    `lifted` is True) or the check has failed (then it names why)."""

    def __init__(self, limits: LiftoffLimits) -> None:
        self.limits = limits
        self.thrust_at_hover_since: float | None = None
        self.lifted_at: float | None = None
        self.verdict: str | None = None

    @property
    def lifted(self) -> bool:
        return self.lifted_at is not None

    def airborne(self, height_m: float) -> bool:
        """The vehicle is clear of the ground by the lift-off margin."""
        return height_m >= self.limits.liftoff_m

    def update(self, t: float, height_m: float, tilt_rad: float, thrust_n: float, hover_thrust_n: float) -> str | None:
        """One tick: `height_m` above the starting ground, `tilt_rad` the measured tilt,
        `thrust_n` the commanded collective thrust and `hover_thrust_n` its hover estimate.
        Returns the failure's reason once, the tick it is found; None otherwise."""
        if self.lifted or self.verdict is not None:
            return None
        lim = self.limits
        if self.airborne(height_m):
            self.lifted_at = t
            return None
        if tilt_rad > lim.ground_tilt_rad:
            self.verdict = f"{TIPPING}: tilted {math.degrees(tilt_rad):.0f} deg below {lim.liftoff_m:g} m " \
                           f"(limit {math.degrees(lim.ground_tilt_rad):.0f} deg)"
            return self.verdict
        if self.thrust_at_hover_since is None and thrust_n >= hover_thrust_n:
            self.thrust_at_hover_since = t
        if self.thrust_at_hover_since is not None and t - self.thrust_at_hover_since > lim.timeout_s:
            self.verdict = f"{NO_LIFTOFF}: rose {100 * max(height_m, 0.0):.0f} cm in {lim.timeout_s:g} s at hover thrust " \
                           f"(needs {100 * lim.liftoff_m:.0f} cm)"
            return self.verdict
        return None
