"""Lyapunov-derivative failure detection (docs/equations.md §7, [3.14, 3.15]).

The rotational error dynamics under state feedback are `xi' = A xi` with
`A = [[0, I3], [-beta1 I3, -beta2 I3]]`; `V = xi^T P xi` with `P A + A^T P = -I6` is their
Lyapunov function. While the nominal model is right, the estimated derivative
`Vdot^ = 2 xi^T P xi'^` stays below `a0 - |xi|^2`; a failed rotor breaks that.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion._kernels.jit import kernel
from companion._kernels.record import Record


def lyapunov_blocks(beta1: float, beta2: float) -> tuple[float, float, float]:
    """(p11, p12, p22): one axis's 2 x 2 block of P_xi for gains beta1, beta2."""
    return ((beta1 ** 2 + beta1 + beta2 ** 2) / (2 * beta1 * beta2), 1.0 / (2 * beta1),
            (beta1 + 1.0) / (2 * beta1 * beta2))


def lyapunov_matrix(beta1: float, beta2: float) -> np.ndarray:
    """`P_xi` in closed form (6 x 6) for the error ordering `[xi1 (3), xi2 (3)]`:
    `[[(b1^2 + b1 + b2^2)/(2 b1 b2) I, 1/(2 b1) I], [1/(2 b1) I, (b1 + 1)/(2 b1 b2) I]]`."""
    I3 = np.eye(3)
    p11, p12, p22 = lyapunov_blocks(beta1, beta2)
    return np.block([[p11 * I3, p12 * I3], [p12 * I3, p22 * I3]])


@dataclass(frozen=True)
class DetectorConfig:
    statistic: str = "residual"  # "residual" (default) or the seed's "lyapunov" (3.14, 3.15)
    a0: float = 2.0  # the seed's fixed threshold on Vdot^ + |xi^|^2
    adaptive: bool = True  # thresholds from the noise seen in nominal flight
    lyapunov_k: float = 10.0  # adaptive Lyapunov threshold = max(a0, k * RMS)
    residual_window_s: float = 0.06  # the residual is the change of sigma_abs over this window
    residual_k: float = 5.0  # adaptive residual threshold = max(residual_min, k * RMS)
    residual_min: float = 3.0  # rad/s^2
    residual_fixed: float = 8.0  # rad/s^2, when not adaptive
    arming_s: float = 2.0  # no decision during the start-up transient
    adapt_tau_s: float = 5.0  # time constant of the learned RMS
    isolation: str = "signature"  # "signature" or the seed's "argmin" (3.16)
    min_cosine: float = 0.9  # signature isolation: accept when the best match is this good...
    min_margin: float = 0.15  # ... and this much better than the second
    max_wait_s: float = 0.15  # decide by then at the latest (best match)
    baseline_s: tuple[float, float] = (0.30, 0.15)  # window before detection: the pre-failure estimate


@dataclass
class Decision:
    lyapunov: float  # Vdot^ + |xi^|^2
    lyapunov_threshold: float
    residual: float  # |sigma_abs(t) - sigma_abs(t - window)| (rad/s^2)
    residual_threshold: float
    detected: bool  # a failure has been declared (latched)
    isolated_rotor: int  # 1-based; 0 while undecided
    argmin_rotor: int  # the seed's argmin_i |varsigma^(i)| (3.16), for comparison
    cosines: np.ndarray | None = None


STAT_RESIDUAL, STAT_LYAPUNOV = 0, 1


@kernel
def arming_clock_start(first_tau: float, arming_s: float) -> float:
    """Where a detector first fed at mission time `first_tau` (s since control began) starts
    its arming clock: the start-up transient is the first half of the arming window after
    control began, the noise is learned over the second half, so a detector first fed after
    take-off has no transient to wait out and learns at once."""
    return max(first_tau - 0.5 * arming_s, 0.0)


def armed_at(first_tau: float, arming_s: float) -> float:
    """When that detector may first decide (s, mission time)."""
    return arming_clock_start(first_tau, arming_s) + arming_s


@kernel
def _detector_step(state: np.ndarray, params: np.ndarray, tau: float, lyapunov: float, sigma_abs: np.ndarray):
    """The per-tick part of detection (a kernel: it runs every tick on every flight):
    ring buffer of sigma_abs, the residual, the learned noise levels (plain mean for the
    first `warm` samples, then EWMA; samples above threshold are not learned), thresholds
    and whether a statistic fired. Returns (residual, lyapunov threshold, residual
    threshold, fired, lyapunov exceeded). `state`, `params`: the length-1 records."""
    S, P = state[0], params[0]
    R = S.ring.shape[0]
    S.head = (S.head + 1) % R
    S.ring[S.head] = sigma_abs
    S.filled = min(S.filled + 1, R)
    if S.count == 0:
        S.t0 = arming_clock_start(tau, P.arming_s)  # (tau: time since control began)
    S.count += 1
    residual = 0.0
    if S.filled > P.window:
        old = (S.head - P.window) % R
        residual = np.sqrt(np.sum((S.ring[S.head] - S.ring[old]) ** 2))
    if P.adaptive:
        lyap_thr = max(P.a0, P.lyapunov_k * np.sqrt(S.ms_lyap))
        resid_thr = max(P.residual_min, P.residual_k * np.sqrt(S.ms_resid))
    else:
        lyap_thr, resid_thr = P.a0, P.residual_fixed
    elapsed = tau - S.t0
    armed = elapsed >= P.arming_s
    lyap_exceeded = armed and lyapunov > lyap_thr
    fired = armed and (residual > resid_thr if P.statistic == STAT_RESIDUAL else lyapunov > lyap_thr)
    if not fired and elapsed >= 0.5 * P.arming_s:  # learn the noise, past the worst of the start-up
        if np.isfinite(lyapunov) and (not armed or lyapunov <= lyap_thr):
            S.n_lyap += 1
            a = 1.0 / S.n_lyap if S.n_lyap <= P.warm else P.ewma
            S.ms_lyap += a * (lyapunov * lyapunov - S.ms_lyap)
        if not armed or residual <= resid_thr:
            S.n_resid += 1
            a = 1.0 / S.n_resid if S.n_resid <= P.warm else P.ewma
            S.ms_resid += a * (residual * residual - S.ms_resid)
    return residual, lyap_thr, resid_thr, fired, lyap_exceeded


class FailureDetector:
    """Detection with an arming window and adaptive thresholds, and isolation of the
    failed rotor (pure; fed once per tick with the controller's signals).

    Two statistics, both computed every tick:
    - the seed's Lyapunov statistic `Vdot^ + |xi^|^2` on the nominal model's attitude
      error (3.14, 3.15). Its noise grows with the square of the position noise: position
      noise reaches the attitude reference eta_r through the translational estimates, and
      the error observer differentiates it; at 1 mm mocap noise it is about 60x larger
      than at 0.1 mm and a failure no longer stands out in the first 100-200 ms;
    - the residual: how much the nominal absolute-attitude chain's disturbance estimate
      `sigma_abs` moved over the last `residual_window_s`. A lost rotor steps it by
      `-G tau_j` (35-50 rad/s^2 on the seed hexrotor) while slowly varying disturbances
      and model errors move it little; it sees only attitude noise, so its level does not
      depend on the mocap noise.
    `statistic` chooses which one declares the failure; each threshold is `k` times the
    statistic's RMS learned in nominal flight (with a floor), or fixed.

    Isolation by signature: a lost rotor j moves the nominal disturbance estimates by
    `-G tau_j` (every model's moves by the same amount; only their offsets differ). The
    change of `sigma_abs` since just before the failure is compared with each rotor's
    signature (cosine similarity); the rotor is named as soon as one matches clearly. The
    seed's `argmin_i |varsigma^(i)|` (3.16) is also reported: it is biased by the
    disturbance until the estimates converge (docs/equations.md §7).
    """

    def __init__(self, config: DetectorConfig, period_s: float) -> None:
        self.config = config
        self.period_s = period_s
        window = max(1, round(config.residual_window_s / period_s))
        ring = max(window + 1, int(config.baseline_s[0] / period_s) + 2)
        self._params = Record(
            window=window, arming_s=config.arming_s, warm=int(0.5 * config.arming_s / period_s),
            ewma=period_s / config.adapt_tau_s, adaptive=config.adaptive, a0=config.a0,
            lyapunov_k=config.lyapunov_k, residual_k=config.residual_k, residual_min=config.residual_min,
            residual_fixed=config.residual_fixed,
            statistic=STAT_RESIDUAL if config.statistic == "residual" else STAT_LYAPUNOV,
        )
        self._state = Record(ring=np.zeros((ring, 3)), head=-1, filled=0, count=0, t0=0.0,
                             n_lyap=0, ms_lyap=0.0, n_resid=0, ms_resid=0.0)
        self.detected_at: float | None = None
        self.lyapunov_detected_at: float | None = None  # first exceedance of the Lyapunov threshold
        self.isolated_at: float | None = None
        self.isolated_rotor = 0
        self.argmin_at_detection = 0
        self._baseline: np.ndarray | None = None

    def thresholds(self) -> tuple[float, float]:
        c, S = self.config, self._state
        if not c.adaptive:
            return c.a0, c.residual_fixed
        return (max(c.a0, c.lyapunov_k * float(np.sqrt(S.ms_lyap))),
                max(c.residual_min, c.residual_k * float(np.sqrt(S.ms_resid))))

    def _ring_window(self, newest_ago: float, oldest_ago: float) -> np.ndarray:
        """Mean of the stored sigma_abs samples taken between the two ages (s)."""
        S = self._state
        R, head, filled = S.ring.shape[0], int(S.head), int(S.filled)
        picks = [S.ring[(head - i) % R] for i in range(filled) if newest_ago <= i * self.period_s <= oldest_ago]
        return np.mean(picks, axis=0) if picks else S.ring[(head - filled + 1) % R].copy()

    def update(self, tau: float, lyapunov: float, sigma_abs: np.ndarray, signatures: np.ndarray,
               sigma_norms: np.ndarray) -> Decision:
        """One tick at mission time tau (s) while the detector is armed for this phase."""
        c = self.config
        if self.detected_at is None:
            residual, lyap_thr, resid_thr, fired, lyap_exceeded = _detector_step(
                self._state.array, self._params.array, tau, lyapunov, sigma_abs)
            if lyap_exceeded and self.lyapunov_detected_at is None:
                self.lyapunov_detected_at = tau
            argmin = 0
            if fired:
                self.detected_at = tau
                argmin = self.argmin_at_detection = _argmin(sigma_norms)
                self._baseline = self._ring_window(c.baseline_s[1], c.baseline_s[0])
            elif not self.isolated_rotor:
                return Decision(lyapunov, lyap_thr, residual, resid_thr, False, 0, 0)
        else:
            residual, (lyap_thr, resid_thr) = 0.0, self.thresholds()
            argmin = _argmin(sigma_norms)
        cosines = None
        if not self.isolated_rotor:
            if c.isolation == "argmin":
                self.isolated_rotor, self.isolated_at = argmin, tau
            else:
                change = np.asarray(sigma_abs, float) - self._baseline
                norms = np.linalg.norm(signatures, axis=1) * max(float(np.linalg.norm(change)), 1e-12)
                cosines = signatures @ change / np.maximum(norms, 1e-12)
                order = np.argsort(cosines)[::-1]
                best, second = cosines[order[0]], cosines[order[1]]
                late = tau - self.detected_at >= c.max_wait_s
                if (best >= c.min_cosine and best - second >= c.min_margin) or late:
                    self.isolated_rotor, self.isolated_at = int(order[0]) + 1, tau
        return Decision(lyapunov, lyap_thr, residual, resid_thr, self.detected_at is not None,
                        self.isolated_rotor, argmin, cosines)


def _argmin(sigma_norms: np.ndarray) -> int:
    """The seed's isolation (3.16): the failure model with the smallest disturbance estimate."""
    return int(np.argmin(sigma_norms[1:])) + 1 if sigma_norms.shape[0] > 1 else 0
