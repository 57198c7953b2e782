"""Flight metrics of the carrier-platform task (docs/equations.md §10), one definition for the simulator
and the review: the platform's pose errors after the first `SETTLE_S`, the input peaks,
whether the inputs stayed within the limits, and the disturbance estimates' error.

- `position_rms_m`, `position_max_m`: platform position error |(xP, yP) - (xP_d, yP_d)| (m);
- `angle_rms_deg`, `angle_max_deg`: platform angle error |alpha - alpha_d| (deg);
- `u1_peak_n`, `u2_peak_nm`, `u3_peak_n`: the largest |input| sent (the carrier's thrust,
  its torque, the platform's thrust); `demand_over_limits_ticks`: ticks where the law
  asked for more than a limit (the limit was sent instead); `inputs_within_limits`;
- `sigma_q_error_rms`: RMS over the scored window of |sigma_q^ - sigma_q| over the three
  platform coordinates (m/s^2 and rad/s^2 together, as the controller adds them);
- `lost_control`: the flight stopped early (platform 1 m off its reference, or non-finite).
"""

from __future__ import annotations

import math

import numpy as np

SETTLE_S = 0.5


def carrier_platform_metrics(t: np.ndarray, q: np.ndarray, q_ref: np.ndarray, u_sent: np.ndarray, u_demand: np.ndarray,
                             limits: tuple[float, float, float, float], sigma_hat: np.ndarray | None = None,
                             sigma_true: np.ndarray | None = None, lost: bool = False) -> dict:
    """`t` (n,) s; `q`, `q_ref` (n, 3) pose and its reference; `u_*` (n, 3) `[u1, u2, u3]`;
    `limits` = (u1_min, u1_max, u2_max, u3_max); sigma (n, >= 3) estimate and truth."""
    scored = t >= SETTLE_S
    pos = np.hypot(q[:, 0] - q_ref[:, 0], q[:, 1] - q_ref[:, 1])[scored]
    ang = np.abs(q[:, 2] - q_ref[:, 2])[scored]
    u1_min, u1_max, u2_max, u3_max = limits
    over = ((u_demand[:, 0] < u1_min - 1e-9) | (u_demand[:, 0] > u1_max + 1e-9) | (np.abs(u_demand[:, 1]) > u2_max + 1e-9)
            | (np.abs(u_demand[:, 2]) > u3_max + 1e-9))
    m = {
        "duration_s": float(t[-1]) if len(t) else 0.0, "ticks": int(len(t)),
        "position_rms_m": _rms(pos), "position_max_m": float(pos.max()) if pos.size else math.nan,
        "angle_rms_deg": math.degrees(_rms(ang)), "angle_max_deg": math.degrees(float(ang.max())) if ang.size else math.nan,
        "u1_peak_n": float(np.abs(u_sent[:, 0]).max()), "u2_peak_nm": float(np.abs(u_sent[:, 1]).max()),
        "u3_peak_n": float(np.abs(u_sent[:, 2]).max()), "u1_min_n": float(u_sent[:, 0].min()),
        "demand_over_limits_ticks": int(over.sum()), "inputs_within_limits": bool(not over.any()),
        "lost_control": bool(lost),
    }
    if sigma_hat is not None and sigma_true is not None:
        err = np.linalg.norm(sigma_hat[scored, :3] - sigma_true[scored, :3], axis=1)
        m["sigma_q_error_rms"] = _rms(err)
    return m


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan
