"""What every control tick writes to the flight log, in one place for all runners.

`FlightRecorder.tick()` takes the measurement, the reference and the controller after its
step, and writes `/measurement`, `/estimate/translation`, `/estimate/rotation` (active
model), `/reference`, `/command` and `/rotor_speed/model`. Runners add their own channels
(`/truth` from a simulator, `/timing` and `/link` from the runtime).
"""

from __future__ import annotations

import numpy as np

from companion.controller import FlightController
from companion.esc_map import normalized_from_pwm
from companion.flight_log import FlightLog


class FlightRecorder:
    def __init__(self, log: FlightLog, controller: FlightController) -> None:
        self.log = log
        self.controller = controller
        v = controller.vehicle
        self._esc = (v.esc.reversible, v.esc.pwm_min_us, v.esc.pwm_max_us)

    def tick(self, t_ns: int, position: np.ndarray, euler: np.ndarray, quaternion: np.ndarray | None,
             ref: np.ndarray, yaw: float, seq: int, sent: bool = True,
             mocap_age_s: float = 0.0, attitude_age_s: float = 0.0) -> None:
        c, log = self.controller, self.log
        t = t_ns * 1e-9
        a = c.active
        S, O = c.state, c.output
        log.write("/measurement", t_ns, {"t": t, "position": position, "euler": euler,
                                         "quaternion": quaternion if quaternion is not None else [],
                                         "mocap_age_s": mocap_age_s, "attitude_age_s": attitude_age_s})
        log.write("/estimate/translation", t_ns, {"t": t, "model": c.modes[a], "states": S.Xt[a], "sigma_rho": S.Xt[a, :, 2]})
        log.write("/estimate/rotation", t_ns, {"t": t, "model": c.modes[a], "states": S.Xr[a], "varsigma_xi": S.Xr[a, :, 2]})
        log.write("/reference", t_ns, {"t": t, "position": ref[0], "velocity": ref[1], "acceleration": ref[2],
                                       "jerk": ref[3], "yaw": yaw, "euler": O.eta_r[a], "euler_rate": O.eta_r_dot[a],
                                       "thrust_n": float(O.thrust_ref[a])})
        log.write("/command", t_ns, {"t": t, "seq": seq, "mode": c.modes[a], "thrust_n": float(O.thrust_ref[a] + S.trim),
                                     "torque_nm": O.torque, "forces_n": O.forces, "rotor_speed_cmd": O.w_cmd,
                                     "pwm_us": O.pwm, "normalized": normalized_from_pwm(O.pwm, *self._esc), "sent": sent})
        log.write("/rotor_speed/model", t_ns, {"t": t, "rad_s": S.w_model})

