"""PX4 parameters for a vehicle file, and QGroundControl's `.params` file format.

`vehicle_params(vehicle)` is the parameter set a stock PX4 (v1.15+) needs to fly beside
the companion: the airframe as PX4's control allocator models it (used when PX4's own
controller flies: before the companion takes over and after a handback), the output
stage that turns the companion's normalized motor commands into the pulses its ESC map
was calibrated with, the uXRCE-DDS client, the external-vision estimator and the
offboard-loss failsafe. Each `Param` carries the reason it has its value; the writer puts
that reason in a comment above it. Pure: no file, no socket.

Frames and signs (checked against PX4's control_allocator `module.yaml`):
- `CA_ROTORn_PX/PY/PZ` are FRD body positions (m) from the centre of gravity; the vehicle
  file's rotor j (1-based, clockwise from the nose at `angles_deg`) sits at
  `(r cos a, r sin a, 0)`, the mixer's positions (`companion.models.mixer`).
- `CA_ROTORn_KM`: "positive for a rotor with CCW rotation". The vehicle file's yaw sign
  +1 is a rotor whose drag turns the body clockwise (positive FRD yaw), which is a
  propeller turning counter-clockwise seen from above, so `KM = yaw_sign * drag_ratio_m`.
- PX4 numbers rotors from 0 and outputs from 1: the vehicle's rotor j is `CA_ROTOR{j-1}`
  and drives `PWM_MAIN{j}` (`PWM_MAIN_FUNC{j} = 100 + j`, "Motor j").

The `.params` format (what QGroundControl saves and loads): `#` comment lines, then one
line per parameter, `vehicle_id<TAB>component_id<TAB>NAME<TAB>value<TAB>type`, type a
MAV_PARAM_TYPE (6 INT32, 9 REAL32). `format_params` / `parse_params` write and read it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterable

from companion.config.px4_settings import SERIAL_PORTS, EKF2_HGT_REF_BARO, EKF2_HGT_REF_VISION
from companion.config.validated_toml import ConfigError

if TYPE_CHECKING:
    from companion.config.vehicle import Vehicle

INT32, REAL32 = 6, 9  # MAV_PARAM_TYPE
TYPE_NAMES = {INT32: "INT32", REAL32: "REAL32"}
PX4_MAX_ROTORS = 12  # CA_ROTOR_COUNT's largest value
PX4_MAX_KM = 1.0  # CA_ROTORn_KM range [-1, 1]
COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1
MOTOR_FUNCTION_BASE = 100  # PWM_MAIN_FUNCn = 101 is "Motor 1"
COM_RC_IN_MODE_DISABLED = 4  # manual control disabled: arm and fly with no RC
COM_RCL_EXCEPT_OFFBOARD = 4  # bit 2: no RC-loss failsafe in offboard


@dataclass(frozen=True)
class Param:
    """One PX4 parameter: name, value, MAV_PARAM_TYPE (INT32 or REAL32) and why."""

    name: str
    value: int | float
    type: int
    reason: str = ""

    def __post_init__(self) -> None:
        if not 1 <= len(self.name) <= 16 or not self.name.replace("_", "").isalnum():
            raise ValueError(f"{self.name!r}: a PX4 parameter name is 1-16 letters, digits and '_'")
        if self.type not in TYPE_NAMES:
            raise ValueError(f"{self.name}: type {self.type} is neither INT32 (6) nor REAL32 (9)")
        if self.type == INT32 and (isinstance(self.value, float) and not self.value.is_integer()):
            raise ValueError(f"{self.name}: INT32 value {self.value!r} is not whole")


def _int(name: str, value: int | float, reason: str) -> Param:
    return Param(name, int(value), INT32, reason)


def _real(name: str, value: float, reason: str) -> Param:
    return Param(name, float(value), REAL32, reason)


def vehicle_params(vehicle: "Vehicle", *, arm_without_rc: bool = False) -> list[Param]:
    """The PX4 parameters for `vehicle` (a loaded, validated vehicle file), in file order.

    `arm_without_rc`: also let PX4 arm and fly with no RC transmitter (manual control
    off, no RC-loss failsafe in offboard): for a mocap lab where the safety pilot's
    switch is elsewhere. Raises ConfigError naming the vehicle-file field when a value
    cannot be expressed in PX4's parameters.
    """
    src = vehicle.source
    n = vehicle.n_rotors
    if n > PX4_MAX_ROTORS:
        raise ConfigError(f"{src}: rotors.layout: {n} rotors; PX4's CA_ROTOR_COUNT takes at most {PX4_MAX_ROTORS}")
    if vehicle.drag_ratio_m > PX4_MAX_KM:
        raise ConfigError(f"{src}: rotors.drag_ratio_m: {vehicle.drag_ratio_m:g} m exceeds PX4's CA_ROTORn_KM "
                          f"range [-{PX4_MAX_KM:g}, {PX4_MAX_KM:g}]")
    esc = vehicle.esc
    px4 = vehicle.px4.resolved(esc.reversible, esc.pwm_min_us, esc.pwm_max_us)
    out: list[Param] = [
        _int("MAV_SYS_ID", px4.sys_id, "[px4] sys_id: the FC's MAVLink system id (DDS vehicle_command target_system)"),
        _int("CA_AIRFRAME", 0, "multirotor: the control allocator's effectiveness from CA_ROTOR* positions and moments"),
        _int("CA_ROTOR_COUNT", n, f"{vehicle.layout}: {n} rotors in the vehicle file"),
    ]
    angles, signs = vehicle.angles_rad, vehicle.yaw_signs
    r = vehicle.arm_length_m
    ct = vehicle.max_force_n  # PX4: thrust = CT u^2, u = 1 at full forward command
    for j in range(n):
        a = float(angles[j])
        x, y = r * math.cos(a), r * math.sin(a)
        x, y = (0.0 if abs(x) < 1e-12 else x), (0.0 if abs(y) < 1e-12 else y)
        spin = "ccw" if signs[j] > 0 else "cw"
        deg = math.degrees(a)
        out += [
            _real(f"CA_ROTOR{j}_PX", round(x, 6), f"motor {j + 1}: {deg:g} deg clockwise from the nose at "
                  f"{r:g} m (rotors.arm_length_m): FRD x (m)"),
            _real(f"CA_ROTOR{j}_PY", round(y, 6), f"motor {j + 1}: FRD y (m), right positive"),
            _real(f"CA_ROTOR{j}_PZ", 0.0, f"motor {j + 1}: rotors in the plane of the centre of gravity"),
            _real(f"CA_ROTOR{j}_KM", float(signs[j]) * vehicle.drag_ratio_m,
                  f"motor {j + 1}: spins {spin} seen from above (yaw sign {int(signs[j]):+d}); "
                  f"|KM| = rotors.drag_ratio_m, positive = CCW"),
            _real(f"CA_ROTOR{j}_CT", round(ct, 4), f"motor {j + 1}: thrust at full command {ct:.2f} N "
                  "(rotors.thrust_coeff_fwd x the speed at esc.pwm_max_us squared)"),
        ]
    mask = (1 << n) - 1 if esc.reversible else 0
    out.append(_int("CA_R_REV", mask, ("esc.reversible = true: every motor is 3D, [-1, 1] maps onto min..max "
                                       "around the centre" if esc.reversible else
                                       "esc.reversible = false: motors one direction only, [0, 1] onto min..max")))
    lo, hi, dis, fail = px4.pwm_min_us, px4.pwm_max_us, px4.disarmed_us, px4.failsafe_us
    for j in range(1, n + 1):
        out += [
            _int(f"PWM_MAIN_FUNC{j}", MOTOR_FUNCTION_BASE + j, f"output {j} drives motor {j} (the vehicle file's rotor {j})"),
            _int(f"PWM_MAIN_MIN{j}", lo, "[px4] pwm_min_us (default esc.pwm_min_us): the pulse of command "
                 + ("-1 (full reverse)" if esc.reversible else "0") + ", as the ESC map was calibrated"),
            _int(f"PWM_MAIN_MAX{j}", hi, "[px4] pwm_max_us (default esc.pwm_max_us): the pulse of command +1"),
            _int(f"PWM_MAIN_DIS{j}", dis, "[px4] disarmed_us: " + ("the 3D ESC's stop (centre)" if esc.reversible
                                                                 else "below pwm_min_us: the motor does not spin")),
            _int(f"PWM_MAIN_FAIL{j}", fail, "[px4] failsafe_us: output failsafe stops the motor"),
        ]
    out.append(_real("THR_MDL_FAC", 0.0, "no thrust-curve inversion: the companion already maps speed to pulse "
                     "through the calibrated ESC map (esc.map_fwd/map_rev)"))
    code, baud_param = SERIAL_PORTS[px4.dds_port]
    out += [
        _int("UXRCE_DDS_CFG", code, f"[px4] dds_port = {px4.dds_port}: the uXRCE-DDS client talks to the "
             "Micro XRCE-DDS Agent on the companion over this port"),
        _int(baud_param, px4.dds_baud, f"[px4] dds_baud: {px4.dds_baud} baud, as MicroXRCEAgent serial -b"),
        _int("UXRCE_DDS_DOM_ID", px4.dds_domain, "[px4] dds_domain: the DDS domain the companion joins"),
        _int("UXRCE_DDS_PTCFG", 1 if px4.dds_localhost else 0,
             "[px4] dds_localhost: the agent's participant stays on localhost (the companion's DDS binds to "
             "127.0.0.1; no DDS traffic on the mocap network)" if px4.dds_localhost else
             "[px4] dds_localhost = false: the agent's participant on every interface"),
    ]
    if px4.dds_port == "TELEM2":
        out.append(_int("MAV_1_CONFIG", 0, "TELEM2 belongs to the uXRCE-DDS client: no MAVLink instance on it"))
    elif px4.dds_port == "TELEM1":
        out.append(_int("MAV_0_CONFIG", 0, "TELEM1 belongs to the uXRCE-DDS client: no MAVLink instance on it"))
    out += [
        _int("EKF2_EV_CTRL", px4.ev_ctrl, "fuse the forwarded mocap: horizontal and vertical position"
             + (" and heading ([px4] vision_yaw)" if px4.vision_yaw else " ([px4] vision_yaw = false: no heading)")),
        _int("EKF2_HGT_REF", EKF2_HGT_REF_VISION if px4.vision_height else EKF2_HGT_REF_BARO,
             "height from vision ([px4] vision_height)" if px4.vision_height else "height from the barometer "
             "([px4] vision_height = false)"),
        _real("EKF2_EV_DELAY", px4.vision_delay_ms, "[px4] vision_delay_ms: mocap capture to arrival at PX4 (ms)"),
        _real("COM_OF_LOSS_T", px4.offboard_loss_timeout_s, "[px4] offboard_loss_timeout_s: PX4 holds the last motor "
              "command until the offboard stream is this old, so short, yet several periods of the 10 Hz "
              "pre-flight keepalive"),
        _int("COM_OBL_RC_ACT", px4.offboard_loss_action_code,
             f"[px4] offboard_loss_action = {px4.offboard_loss_action}: PX4's own controller takes over"),
        _int("COM_ARM_WO_GPS", 1, "indoor flight on motion capture: arm without GPS"),
    ]
    if arm_without_rc:
        out += [
            _int("COM_RC_IN_MODE", COM_RC_IN_MODE_DISABLED, "--arm-without-rc: manual control disabled, arming "
                 "needs no RC transmitter"),
            _int("COM_RCL_EXCEPT", COM_RCL_EXCEPT_OFFBOARD, "--arm-without-rc: no RC-loss failsafe in offboard"),
        ]
    return out


# -- the .params file ------------------------------------------------------------------------

def _value_text(p: Param) -> str:
    if p.type == INT32:
        return str(int(p.value))
    return format(float(p.value), ".9g")


def format_params(params: Iterable[Param], *, vehicle_id: int = 1, component_id: int = COMPONENT_ID,
                  header: Iterable[str] = ()) -> str:
    """QGroundControl `.params` text: the header lines and each parameter's reason as `#`
    comments, one tab-separated line per parameter."""
    lines = [f"# {h}" if h else "#" for h in header]
    lines.append("# Vehicle-Id Component-Id Name Value Type")
    for p in params:
        if p.reason:
            lines.append(f"# {p.name}: {p.reason}")
        lines.append(f"{vehicle_id}\t{component_id}\t{p.name}\t{_value_text(p)}\t{p.type}")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class ParamEntry:
    """One parameter line of a `.params` file."""

    vehicle_id: int
    component_id: int
    name: str
    value: int | float
    type: int
    line: int  # 1-based line number in the file


def parse_params(text: str, source: str = "<params>") -> dict[str, ParamEntry]:
    """The parameters of `.params` text, by name. Blank lines and `#` comments are skipped;
    anything else that is not `vid<TAB>cid<TAB>NAME<TAB>value<TAB>type` (whitespace
    accepted too), a type other than INT32 / REAL32, a non-whole INT32 or a repeated
    name raises ConfigError naming the line."""
    out: dict[str, ParamEntry] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = line.split("\t") if "\t" in line else line.split()
        where = f"{source}: line {number}"
        if len(fields) != 5:
            raise ConfigError(f"{where}: expected 5 fields (vehicle, component, name, value, type), got {len(fields)}")
        vid, cid, name, value_text, type_text = (f.strip() for f in fields)
        try:
            vehicle_id, component_id, ptype = int(vid), int(cid), int(type_text)
        except ValueError:
            raise ConfigError(f"{where}: vehicle id, component id and type must be integers") from None
        if ptype not in TYPE_NAMES:
            raise ConfigError(f"{where}: {name}: type {ptype} is not INT32 (6) or REAL32 (9)")
        try:
            value: int | float = int(value_text) if ptype == INT32 else float(value_text)
        except ValueError:
            raise ConfigError(f"{where}: {name}: value {value_text!r} is not a {TYPE_NAMES[ptype]}") from None
        if ptype == REAL32 and not math.isfinite(value):
            raise ConfigError(f"{where}: {name}: value must be finite, got {value_text}")
        if name in out:
            raise ConfigError(f"{where}: {name} given twice (first on line {out[name].line})")
        try:
            Param(name, value, ptype)
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        out[name] = ParamEntry(vehicle_id, component_id, name, value, ptype, number)
    return out


def read_params(path: str | Path) -> dict[str, ParamEntry]:
    """`parse_params` of a file (ConfigError naming the file when it cannot be read)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    return parse_params(text, source=path.name)


def values_equal(expected: int | float, actual: int | float, ptype: int) -> bool:
    """Whether a parameter read back equals the expected value: INT32 exactly, REAL32 to
    float32 precision (PX4 stores float32)."""
    if ptype == INT32:
        return int(expected) == int(actual)
    return math.isclose(float(expected), float(actual), rel_tol=1e-6, abs_tol=1e-6)
