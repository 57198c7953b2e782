"""What every control tick writes to the flight log, in one place for all runners.

`FlightRecorder.tick()` takes the measurement, the reference and the flight session after
its tick, and writes `/measurement`, `/estimate/translation`, `/estimate/rotation` (active
model), `/reference`, `/command`, `/rotor_speed/model` and, with the failure family,
`/detector` plus the `failure_detected`, `rotor_isolated`, `mode_switch` and
`baseline_failure_declared` events. Runners add their own channels (`/truth` from a
simulator, `/timing` and `/link` from the runtime).
"""

from __future__ import annotations

import math

import numpy as np

from companion.flight.session import FlightSession
from companion.flight.step import TickRecord
from firmware_bridge.protocol import setpoint_from_pwm
from companion.flightlog.writer import FlightLog


class FlightRecorder:
    def __init__(self, log: FlightLog, session: FlightSession) -> None:
        self.log = log
        self.session = session
        self.controller = session.controller
        v = self.controller.vehicle
        self._esc = (v.esc.pwm_min_us, v.esc.pwm_max_us, v.esc.reversible)
        self._seen = {"detected": False, "isolated": 0, "mode": 0, "baseline": 0}

    def record(self, tick: TickRecord, seq: int, sent: bool = True, attitude_age_s: float = 0.0) -> None:
        """A commanded tick of `companion.flight.step.CompanionStep`: `tick` and, in a
        landing on a moving target, `/target`."""
        t_ns = round(tick.t * 1e9)
        self.tick(t_ns, tick.position, tick.euler, tick.quaternion, tick.ref, tick.yaw, seq, sent=sent,
                  mocap_age_s=tick.mocap_age_s, attitude_age_s=attitude_age_s)
        if tick.target is not None:
            self.log.write("/target", t_ns, tick.target)

    def tick(self, t_ns: int, position: np.ndarray, euler: np.ndarray, quaternion: np.ndarray | None,
             ref: np.ndarray, yaw: float, seq: int, sent: bool = True,
             mocap_age_s: float = 0.0, attitude_age_s: float = 0.0) -> None:
        if self.session.controller is not self.controller:  # a flip recovery switched to the geometric mode
            self.controller = self.session.controller
            self.log.event(t_ns, "flip_recovery", tilt_limit_deg=round(math.degrees(
                self.controller.vehicle.control.flip_recovery_tilt_rad), 3), at_s=self.session.flip_recovery_at)
        c, log = self.controller, self.log
        t = t_ns * 1e-9
        O = c.output  # (the tick's own outputs; the active model's through the accessors)
        log.write("/measurement", t_ns, {"t": t, "position": position, "euler": euler,
                                         "quaternion": quaternion if quaternion is not None else [],
                                         "mocap_age_s": mocap_age_s, "attitude_age_s": attitude_age_s})
        log.write("/estimate/translation", t_ns, {"t": t, "model": c.mode, "states": c.translational_states,
                                                  "sigma_rho": c.translational_disturbance})
        log.write("/estimate/rotation", t_ns, {"t": t, "model": c.mode, "states": c.rotational_states,
                                               "varsigma_xi": c.rotational_disturbance})
        eta_r, eta_r_dot = c.attitude_reference
        log.write("/reference", t_ns, {"t": t, "position": ref[0], "velocity": ref[1], "acceleration": ref[2],
                                       "jerk": ref[3], "yaw": yaw, "euler": eta_r, "euler_rate": eta_r_dot,
                                       "thrust_n": c.thrust_reference})
        log.write("/command", t_ns, {"t": t, "seq": seq, "mode": c.mode, "thrust_n": c.thrust_command,
                                     "torque_nm": O.torque, "forces_n": O.forces, "rotor_speed_cmd": O.w_cmd,
                                     "pwm_us": O.pwm, "normalized": setpoint_from_pwm(O.pwm, *self._esc), "sent": sent})
        log.write("/rotor_speed/model", t_ns, {"t": t, "rad_s": c.rotor_speeds_model})
        if c.mode != 0:  # after a failure: what the reduced-attitude mode flies (docs/fault-tolerance.md)
            log.write("/recovery", t_ns, {"t": t, "mode": c.mode, "yaw_free": c.yaw_free,
                                          "spin_rate_rad_s": float(O.spin_rate), "tilt_error_rad": float(O.tilt_error),
                                          "thrust_n": c.thrust_reference})
        if c.options.attitude == "geometric":  # what the SO(3) mode flies (docs/geometric-flight.md)
            log.write("/attitude/geometric", t_ns, {"t": t, "psi": float(O.psi), "e_R": O.e_R, "e_W": O.e_W,
                                                    "omega_b": O.omega_b, "omega_bd": O.omega_bd, "sigma_I": O.sigma_I,
                                                    "R_d": O.R_d.ravel()})
        d = self.session.decision
        if d is not None:
            self._detector(t_ns, t, d)
        else:
            self._baseline_event(t_ns)

    def _detector(self, t_ns: int, t: float, d) -> None:
        log, c, O, seen = self.log, self.controller, self.controller.output, self._seen
        baseline = self.session.baseline
        log.write("/detector", t_ns, {
            "t": t, "vdot": float(O.vdot), "threshold": d.lyapunov_threshold - float(O.xi_norm_sq),
            "lyapunov": d.lyapunov, "lyapunov_threshold": d.lyapunov_threshold,
            "residual": d.residual, "residual_threshold": d.residual_threshold, "sigma_abs": O.sigma_abs,
            "sigma_norms": O.sigma_norms, "mode": c.mode, "detected": d.detected,
            "isolated_rotor": d.isolated_rotor, "argmin_rotor": d.argmin_rotor,
            "health": baseline.health if baseline is not None else [],
        })
        if d.detected and not seen["detected"]:
            seen["detected"] = True
            log.event(t_ns, "failure_detected", residual=d.residual, residual_threshold=d.residual_threshold,
                      lyapunov=d.lyapunov, lyapunov_threshold=d.lyapunov_threshold, argmin_rotor=d.argmin_rotor)
        if d.isolated_rotor and not seen["isolated"]:
            seen["isolated"] = d.isolated_rotor
            log.event(t_ns, "rotor_isolated", rotor=d.isolated_rotor, argmin_rotor=d.argmin_rotor,
                      cosines=[] if d.cosines is None else [round(float(v), 3) for v in d.cosines])
        if c.mode != seen["mode"]:
            seen["mode"] = c.mode
            log.event(t_ns, "mode_switch", mode=c.mode)
        self._baseline_event(t_ns)

    def _baseline_event(self, t_ns: int) -> None:
        """The EKF baseline's declaration, whenever it comes (it keeps running in the
        recovery landing, where the detector no longer does)."""
        baseline, seen = self.session.baseline, self._seen
        if baseline is not None and baseline.failed_rotor and not seen["baseline"]:
            seen["baseline"] = baseline.failed_rotor
            self.log.event(t_ns, "baseline_failure_declared", rotor=baseline.failed_rotor)



def bridge_status_message(t: float, status) -> dict:
    """The `/bridge_status` message for a `firmware_bridge.protocol.BridgeStatus` at t (s)."""
    return {
        "t": t, "state": status.state.name, "armed": status.armed,
        "applied_pwm": status.applied_pwm[: status.n_motors].astype(float),
        "last_command_age_ms": float(status.last_command_age_ms), "accepted": status.accepted,
        "rejected": {"not_armed": status.rejected_not_armed, "not_in_mode": status.rejected_not_in_mode,
                     "nonfinite": status.rejected_nonfinite, "malformed": status.rejected_malformed,
                     "out_of_order": status.rejected_out_of_order, "wrong_target": status.rejected_wrong_target},
        "stale_handbacks": status.stale_handbacks,
    }
