"""The moving target's state from its measured position: the fourth-order EHGO chain chi3
of docs/equations.md §5.2 per axis (pure: arrays in, arrays out).

The target (a ground vehicle's deck) is a rigid body of the motion-capture stream; only
its position `x_p1` (NED, m) is measured. Per axis the chain `[x_p1, x_p2, x_p3,
sigma_xp]` models the position as a cubic whose jerk `sigma_xp` is the unknown input
(relative degree 3, no known part: phi = 0), discretised like every other chain of the
project (`companion.estimation.ehgo.design_chain`, pole-matched by default, docs/equations.md §5.4),
with the vehicle file's `observer.reference_alpha` (default (4, 6, 4, 1)) and
`landing.target_eps`. A tick corrects with a new sample (if one came) and the estimate
it exposes is that corrected one; then it predicts one period on.

The reference the multirotor tracks (docs/equations.md §8) is the target's estimate predicted `ahead_s`
on (the sample's age: the deck's stream may lag the multirotor's own) plus an offset,
with the estimated velocity, acceleration and jerk as the reference's derivatives. Those
enter the control saturated (docs/equations.md §5.3: `k sat(x / k)`, the vehicle file's
`landing.target_*` bounds), so a peaking chain (its first samples, a target re-acquired
elsewhere) cannot throw the controller; the position error itself is bounded by the
controller's tanh (`observer.position_bound_m`, docs/equations.md §5.3 [2.43]), which is what takes the
seed's 10 m initial error.

The acceleration and jerk fed forward need not be as fast as the chain (docs/deck-landing.md
4): with `feedforward_s` > 0 they come from a second, slower chain run on the chain's
acceleration, `[a_f, a_f']` with poles (s + 1/feedforward_s)^2 (exact on a ramp, so a
deck's steady turn or speed-up is not lagged). At 1 mm mocap noise the chain's own
acceleration and jerk (eps = 0.1: 0.05 m/s^2 and 0.12 m/s^3 per mm) were a third of the
thrust direction's jitter. Position and velocity stay the chain's. The feed-forward is
blended in with the mocap noise estimated from the innovations (`feedforward_noise_m`,
`companion.estimation.noise_level`): at 0.1 mm the chain's own is better (no lag).

A sample farther than `jump_m` from the chain's prediction is not fed to it (`update`
returns False): a mocap system that swaps bodies or loses its lock makes such jumps.
"""

from __future__ import annotations

import math

import numpy as np

from companion.estimation import ehgo, noise_level

FEEDFORWARD_ALPHA = (2.0, 1.0)  # the feed-forward chain's (s + 1/tau)^2


class TargetEstimator:
    def __init__(self, period_s: float, eps: float, alpha: tuple[float, ...], bounds: tuple[float, float, float],
                 discretisation: ehgo.Discretisation = "exact", feedforward_s: float = 0.0,
                 feedforward_noise_m: tuple[float, float] = (0.0, 0.0)) -> None:
        """`bounds`: saturation of the estimated (velocity m/s, acceleration m/s^2, jerk m/s^3);
        `feedforward_s`: time scale (s) of the acceleration and jerk fed forward (0: the
        chain's), blended in from `feedforward_noise_m[0]` to `[1]` of estimated noise (m)."""
        if len(alpha) != 4:
            raise ValueError(f"the target chain is of order 4 (docs/equations.md §5.2, chi3), got {len(alpha)} gains")
        self.design = ehgo.design_chain(tuple(alpha), eps, period_s, 3, discretisation)
        self.feedforward_s = feedforward_s
        self.ff_design = ehgo.design_chain(FEEDFORWARD_ALPHA, feedforward_s or 1.0, period_s, 1, discretisation)
        self.feedforward_noise_m = feedforward_noise_m
        self.innovation_gain = noise_level.innovation_gain(self.design)
        self.innovation_ms = 0.0  # running mean square of the innovations (m^2 per axis): kept across restarts
        self.period_s = period_s
        self.bounds = np.asarray(bounds, float)
        self.X = np.zeros((3, 4))  # per axis [x_p1, x_p2, x_p3, sigma_xp]
        self.A = np.zeros((3, 2))  # per axis [a_f, a_f']: the band-limited acceleration and jerk
        self.started = False
        self._phi = np.zeros(3)

    def reset(self, position: np.ndarray) -> None:
        """Start at a measured position, at rest (velocity, acceleration and jerk 0)."""
        self.X[:] = 0.0
        self.A[:] = 0.0
        self.X[:, 0] = position
        self.started = True

    def innovation(self, position: np.ndarray) -> float:
        """Distance (m) of a sample from the chain's prediction for this tick."""
        d = position - self.X[:, 0]
        return math.sqrt(float(d @ d))

    def update(self, position: np.ndarray | None, jump_m: float = math.inf) -> bool:
        """One tick: correct with `position` (NED, m; None: no new sample) unless it jumps
        more than `jump_m` from the prediction. Returns whether the sample was used. Call
        `propagate` after reading the estimate."""
        if position is None:
            return False
        if not self.started:
            self.reset(position)
            return True
        innovation = self.innovation(position)
        if innovation > jump_m:
            return False
        self.innovation_ms += self.period_s / noise_level.NOISE_WINDOW_S * (innovation * innovation / 3.0 - self.innovation_ms)
        ehgo.correct(self.X, position, self.design.Lc)
        return True

    def propagate(self) -> None:
        """Predict one period on (phi = 0: the jerk is the chain's unknown input). The
        feed-forward chain is corrected here with this tick's acceleration estimate, so the
        next tick's reference reads its prediction."""
        if self.feedforward_s:
            ehgo.correct(self.A, self.X[:, 2].copy(), self.ff_design.Lc)
            ehgo.propagate(self.A, self._phi, self.ff_design.Phi, self.ff_design.Gamma)
        ehgo.propagate(self.X, self._phi, self.design.Phi, self.design.Gamma)

    @property
    def noise_weight(self) -> float:
        """0 to 1: how far the mocap noise measured on this body (its innovations) is into the
        band `feedforward_noise_m` where the band-limited paths take over (noise_level)."""
        return noise_level.filter_weight(self.innovation_ms, self.innovation_gain, *self.feedforward_noise_m)

    def reference(self, offset: np.ndarray, ahead_s: float = 0.0) -> np.ndarray:
        """(5, 3) reference: the target's estimate predicted `ahead_s` (s) on plus `offset`
        (NED, m), then its saturated velocity, acceleration and jerk, and 0 snap."""
        X = self.X
        s = ahead_s
        ref = np.zeros((5, 3))
        # the cubic of the chain's model, evaluated `ahead_s` on
        ref[0] = X[:, 0] + s * X[:, 1] + 0.5 * s * s * X[:, 2] + s ** 3 / 6.0 * X[:, 3] + offset
        ref[1] = np.clip(X[:, 1] + s * X[:, 2] + 0.5 * s * s * X[:, 3], -self.bounds[0], self.bounds[0])
        acc, jerk = X[:, 2], X[:, 3]
        if self.feedforward_s:
            w = self.noise_weight
            acc, jerk = acc + w * (self.A[:, 0] - acc), jerk + w * (self.A[:, 1] - jerk)
        ref[2] = np.clip(acc + s * jerk, -self.bounds[1], self.bounds[1])
        ref[3] = np.clip(jerk, -self.bounds[2], self.bounds[2])
        return ref
