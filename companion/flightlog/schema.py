"""The flight log's channels: topic names and the JSON schema of each message.

One place for the contract between the writers (companion runtime, in-process simulator,
SITL) and the readers (`companion review`, PlotJuggler/Foxglove layouts). Every message
carries its sample time `t` (s, on the log's epoch); vectors are JSON arrays in the frame
the field name says (NED inertial, FRD body), SI units unless the name says otherwise.
Channels may be absent from a given log (a real flight has no `/truth`); readers must
cope.
"""

from __future__ import annotations

SCHEMA_VERSION = 1


def _vec(n: int | None = None, desc: str = "") -> dict:
    s: dict = {"type": "array", "items": {"type": "number"}}
    if n is not None:
        s["minItems"] = s["maxItems"] = n
    if desc:
        s["description"] = desc
    return s


def _matrix(desc: str) -> dict:
    return {"type": "array", "items": {"type": "array", "items": {"type": "number"}}, "description": desc}


def _obj(title: str, props: dict, required: list[str] | None = None) -> dict:
    props = {"t": {"type": "number", "description": "sample time (s) on the log epoch"}, **props}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object",
            "properties": props, "required": required or ["t"]}


NUM = {"type": "number"}
INT = {"type": "integer"}
STR = {"type": "string"}
BOOL = {"type": "boolean"}

CHANNELS: dict[str, dict] = {
    "/measurement": _obj("ehgo.Measurement", {
        "position": _vec(3, "mocap position, NED (m)"),
        "euler": _vec(3, "attitude from the flight controller, Z-Y-X roll, pitch, yaw (rad)"),
        "quaternion": _vec(4, "attitude quaternion w, x, y, z (body -> NED)"),
        "mocap_age_s": NUM, "attitude_age_s": NUM,
    }),
    "/estimate/translation": _obj("ehgo.TranslationEstimate", {
        "model": INT,
        "states": _matrix("per axis N, E, D: [p, p', sigma_rho, (sigma_rho')] (m, m/s, m/s^2, m/s^3)"),
        "sigma_rho": _vec(3, "translational disturbance estimate, NED (m/s^2)"),
    }),
    "/estimate/rotation": _obj("ehgo.RotationEstimate", {
        "model": INT,
        "states": _matrix("per Euler axis: [xi1, xi2, varsigma_xi, (varsigma')] (rad, rad/s, rad/s^2, rad/s^3)"),
        "varsigma_xi": _vec(3, "lumped rotational disturbance estimate (rad/s^2, Euler-rate coordinates)"),
    }),
    "/reference": _obj("ehgo.Reference", {
        "position": _vec(3), "velocity": _vec(3), "acceleration": _vec(3), "jerk": _vec(3),
        "yaw": NUM, "euler": _vec(3, "attitude reference eta_r (rad)"),
        "euler_rate": _vec(3, "analytic reference rate eta_r'bar (rad/s)"), "thrust_n": NUM,
    }),
    "/command": _obj("ehgo.Command", {
        "seq": INT, "mode": {"type": "integer", "description": "failure mode of the active controller (0 nominal)"},
        "thrust_n": NUM, "torque_nm": _vec(3, "body torque, FRD (N m)"),
        "forces_n": _vec(None, "allocated rotor forces (N)"), "rotor_speed_cmd": _vec(None, "rad/s"),
        "pwm_us": _vec(None, "pulse widths sent (us)"), "normalized": _vec(None, "PX4 actuator_motors [-1, 1]"),
        "sent": {"type": "boolean", "description": "false when the watchdog withheld the command"},
    }),
    "/rotor_speed/model": _obj("ehgo.RotorSpeedModel", {"rad_s": _vec(None, "the companion's modelled rotor speeds")}),
    "/truth": _obj("ehgo.Truth", {
        "position": _vec(3), "velocity": _vec(3), "quaternion": _vec(4), "euler": _vec(3), "body_rates": _vec(3),
        "rotor_speeds": _vec(None, "true rotor speeds (rad/s)"),
        "disturbance_rotation": _vec(3, "applied sigma_xi (rad/s^2)"),
        "disturbance_translation": _vec(3, "applied sigma_rho (m/s^2)"),
        "failed_rotor": INT,
    }),
    "/timing": _obj("ehgo.Timing", {
        "period_s": {"type": "number", "description": "time since the previous tick's sample"},
        "latency_s": {"type": "number", "description": "attitude sample arrived (kernel receive stamp on UDP, read time on serial) -> command sent (wall clock)"},
        "compute_s": NUM, "overrun": BOOL,
    }),
    "/link": _obj("ehgo.LinkStats", {
        "rx_msgs": INT, "rx_bytes": INT, "rx_errors": INT, "rx_dropped": INT, "tx_msgs": INT,
        "mocap_rx": INT, "mocap_rejected": INT, "commands_sent": INT, "watchdog_events": INT,
    }),
    "/bridge_status": _obj("ehgo.BridgeStatus", {
        "state": STR, "armed": BOOL, "applied_pwm": _vec(None), "last_command_age_ms": NUM,
        "accepted": INT, "rejected": {"type": "object"}, "stale_handbacks": INT,
    }),
    "/detector": _obj("ehgo.Detector", {
        "vdot": {"type": "number", "description": "Vdot^ = 2 xi^T P xi^' of the nominal model (3.14)"},
        "threshold": {"type": "number", "description": "the seed's right-hand side: Lyapunov threshold - |xi^|^2 (3.15)"},
        "lyapunov": {"type": "number", "description": "Vdot^ + |xi^|^2"}, "lyapunov_threshold": NUM,
        "residual": {"type": "number", "description": "change of sigma_abs over the residual window (rad/s^2)"},
        "residual_threshold": NUM,
        "sigma_abs": _vec(3, "absolute-attitude disturbance estimate of the nominal model (rad/s^2)"),
        "sigma_norms": _vec(None, "|varsigma_xi^(i)| per model (rad/s^2)"),
        "mode": INT, "detected": BOOL, "isolated_rotor": INT, "argmin_rotor": INT,
        "health": _vec(None, "EKF baseline rotor health per rotor"),
    }),
    "/recovery": _obj("ehgo.Recovery", {
        "mode": {"type": "integer", "description": "the active failure mode (the rotor lost)"},
        "yaw_free": BOOL,
        "spin_rate_rad_s": {"type": "number", "description": "body z rate from the absolute chain (rad/s)"},
        "tilt_error_rad": {"type": "number", "description": "angle between the controlled axis and the wanted thrust direction (rad)"},
        "thrust_n": NUM,
    }),
    "/attitude/geometric": _obj("ehgo.GeometricAttitude", {
        "psi": {"type": "number", "description": "attitude error Psi = tr(I - Rd^T R)/2 (0 on Rd, 2 upside down) [2.67]"},
        "e_R": _vec(3, "attitude error vector S^-1(Rd^T R - R^T Rd)/2, body FRD"),
        "e_W": _vec(3, "rate error Omega_b - R^T Rd Omega_bd (rad/s, FRD)"),
        "omega_b": _vec(3, "body-rate estimate of the SO(3) observer (rad/s, FRD)"),
        "omega_bd": _vec(3, "desired body rate from the Rd observer (rad/s)"),
        "sigma_I": _vec(3, "rotational disturbance estimate, inertial angular acceleration (rad/s^2, NED)"),
        "R_d": _vec(9, "desired attitude Rd, row-major (desired body FRD -> NED)"),
    }),
    "/mission": _obj("ehgo.MissionPhase", {"phase": STR}),
    "/event": _obj("ehgo.Event", {"kind": STR, "detail": {"type": "object"}}),
    # landing on a moving target (docs/deck-landing.md): the deck as simulated, and the companion's estimate of it
    "/deck": _obj("ehgo.Deck", {
        "position": _vec(3, "the deck's surface centre, NED (m): the plant's truth (simulation only)"),
        "velocity": _vec(3, "its velocity, NED (m/s)"),
        "on_deck": {"type": "boolean", "description": "a foot of the multirotor touches the deck"},
        "touchdown": {"type": "object", "description": "the first contact (empty before it): time_s, offset_m, "
                      "speed_m_s and horizontal_speed_m_s relative to the deck, tilt_deg"},
    }),
    "/target": _obj("ehgo.TargetEstimate", {
        "states": _matrix("per axis N, E, D: the target chain [x_p1, x_p2, x_p3, sigma_xp] (m, m/s, m/s^2, m/s^3)"),
        "phase": STR,
    }),
}

# Text log: Foxglove's Log schema, so Foxglove and PlotJuggler show it as a log panel.
LOG_TOPIC = "/log"
FOXGLOVE_LOG_SCHEMA = {
    "title": "foxglove.Log", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": INT, "nsec": INT}},
        "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
        "message": STR, "name": STR, "file": STR, "line": INT,
    },
}

# The chapter 4 carrier-platform (docs/equations.md §10; sitl.carrier_platform.simulation, companion.review.carrier_platform):
# vertical plane, y up, angles counter-clockwise; q1 = [xP, yP, alpha] (m, m, rad).
CHANNELS.update({
    "/carrier_platform/truth": _obj("ehgo.CarrierPlatformTruth", {
        "q": _vec(3, "platform pose [xP, yP, alpha] (m, m, rad)"), "q_dot": _vec(3, "its rate"),
        "beta": {"type": "number", "description": "carrier angle (rad)"},
        "carrier_position": _vec(2, "carrier centre of mass [x, y] (m)"),
        "sigma": _vec(4, "applied disturbance [sigma_xP, sigma_yP, sigma_alpha, sigma_beta] (m/s^2, rad/s^2)"),
        "u_delivered": _vec(3, "inputs the actuators deliver [u1 (N), u2 (N m), u3 (N)]"),
    }),
    "/carrier_platform/measurement": _obj("ehgo.CarrierPlatformMeasurement", {
        "q": _vec(3, "measured platform pose"), "beta": {"type": "number", "description": "measured carrier angle (rad)"},
    }),
    "/carrier_platform/reference": _obj("ehgo.CarrierPlatformReference", {
        "q": _vec(3, "q_d"), "q_dot": _vec(3, "q_d'"), "q_ddot": _vec(3, "q_d''"),
        "beta_c": {"type": "number", "description": "carrier angle command of the inverse map (rad)"},
    }),
    "/carrier_platform/estimate": _obj("ehgo.CarrierPlatformEstimate", {
        "states_q": _matrix("per coordinate xP, yP, alpha: the chain [q, q', sigma_q, (sigma_q')]"),
        "states_beta": _vec(None, "the carrier chain [beta, beta', sigma_beta]"),
        "sigma_q": _vec(3, "sigma_q^ (m/s^2, m/s^2, rad/s^2)"), "sigma_beta": NUM,
    }),
    "/carrier_platform/command": _obj("ehgo.CarrierPlatformCommand", {
        "u": _vec(3, "inputs sent [u1 (N), u2 (N m), u3 (N)], within the limits"),
        "u_demand": _vec(3, "the law's inputs before the limits"),
    }),
})
