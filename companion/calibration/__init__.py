"""Calibration: from test-stand and pendulum measurements to a validated vehicle file.

Dissertation appendix A is how an airframe gets its numbers; this package does the
fitting and the vehicle-file editing, one module per job:

- `measurements`: CSV files in the documented formats (units in the header), read into SI
  arrays with one-line errors naming file, line and column;
- `robust`: least squares with k*MAD outlier rejection and the statistics every fit reports
  (standard errors, confidence intervals, RMS residual, R^2, points rejected);
- `pendulum`: inertia from a bifilar pendulum, J = m g r^2 tau^2 / (4 pi^2 L) (A.1);
- `esc_map_fit`: PWM = a w^2 + b w + c per direction (A.15), the dead band and the speed at
  the PWM limits;
- `thrust_fit`: f = c+ w^2 / f = -c- w^2 (A.16) and the drag ratio b (torque = b f);
- `esc_dynamics`: tau_m of tau_m w' = w_des - w (A.10) from step responses, and the
  direction-reversal time (fig. A.8);
- `vehicle_update`: edits a vehicle file in place with tomlkit (comments, order and
  formatting kept) and validates the result with `companion.config.vehicle.parse_vehicle` before
  anything is written;
- `plots`: PNG figures (data, fit, residuals) with matplotlib's Agg canvas;
- `cli`: `companion calibrate inertia | esc-map | thrust | esc-dynamics`.

The procedures and file formats are in docs/calibration.md.
"""

from __future__ import annotations

from companion.config.validated_toml import ConfigError


class CalibrationError(ConfigError):
    """Bad measurements or a failed fit; the message is one line naming file, column, row."""


class FitQualityError(CalibrationError):
    """A fit ran but fails its own quality check (R^2, relative standard error, outliers)."""
