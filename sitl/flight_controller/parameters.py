"""The emulated PX4's parameters: the store, what the emulation takes from it, its output
stage, and MAVLink's parameter protocol.

The store holds PX4's defaults for every parameter the emulation reads
(`PX4_DEFAULTS`), overlaid by a QGroundControl `.params` file (`sitl serve --px4-params
FILE`, the output of `companion px4-params`), or, without a file, by the vehicle file's
own parameter set (`companion.config.px4_params.vehicle_params`): a SITL started without
a file behaves as a flight controller set up for the vehicle.

What the emulation does with them (PX4 behaviour it reproduces; the rest are stored and
served, not emulated):

| parameter | emulated as |
|---|---|
| `PWM_MAIN_FUNCn` | output n drives motor `FUNCn - 100` (101..112); any other value: output off (disarmed pulse) |
| `PWM_MAIN_MINn`, `PWM_MAIN_MAXn`, `CA_R_REV` | the output mapping from normalized control to pulses (`OutputStage`) |
| `PWM_MAIN_DISn` | the pulse while disarmed, and for a NaN / negative unidirectional command |
| `THR_MDL_FAC` | PX4's thrust-model inversion applied to the commands before the mapping |
| `COM_OF_LOSS_T` | on the DDS link, how old the newest OffboardControlMode may be before PX4 leaves OFFBOARD (the last ActuatorMotors is held until then); the MAVLink bridge has its own stale timeout (the firmware module's, 0.1 s) |
| `COM_OBL_RC_ACT` | what follows (`autopilot.LOSS_ACTIONS`): position, altitude, manual, hold: hold, then land after the scenario's `land_after_s`; return, land: land; terminate, disarm: motors off |
| `EKF2_EV_CTRL` bit 0 | whether forwarded vision gives the emulated EKF a horizontal position |
| `CA_ROTOR_COUNT`, `CA_ROTORn_PX/PY/KM` | the effectiveness matrix of PX4's own controller (hold, land), as its control allocator builds it |
| `MAV_SYS_ID` | must be 1 (the system id the SITL answers as) |

`EKF2_HGT_REF` and `EKF2_EV_DELAY` have no equivalent: the emulated EKF's height is its
barometer-like truth plus noise and it takes vision on arrival.

The companion's commands reach the output stage as the bridge applied them: the pulse
the companion asked for, turned back into PX4's normalized control with the bridge's own
limits (`protocol.setpoint_from_pwm`, which is what a PX4 bridge module publishes in
`actuator_motors`), then mapped with these parameters (`protocol.pwm_from_setpoint`). With
parameters that match the vehicle file that is the identity; a wrong `PWM_MAIN_MAXn` or
`CA_R_REV` makes the ESCs see other pulses than the calibration asked for, as on the
aircraft. PX4's own controller's pulses take the same path.

Parameter protocol (MAVLink parameter microservice, read side): PARAM_REQUEST_LIST
answers every parameter as PARAM_VALUE with its index and the count; PARAM_REQUEST_READ
by name (`param_index = -1`) or by index answers one; an unknown name gets no answer, as
on PX4. INT32 values travel bytewise in the float field, PX4's encoding
(`encode_value` / `decode_value`).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.config.px4_params import INT32, REAL32, ParamEntry, read_params, vehicle_params
from companion.config.px4_settings import OFFBOARD_LOSS_ACTIONS
from companion.config.validated_toml import ConfigError
from companion.config.vehicle import Vehicle
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import MAX_MOTORS, make_mavlink, pwm_from_setpoint, setpoint_from_pwm
from sitl.flight_controller import px4
from sitl.flight_controller.autopilot import LOSS_ACTIONS

MOTOR_FUNCTION_BASE = 100  # PWM_MAIN_FUNCn 101 = Motor 1
_FACTORY = make_mavlink(srcSystem=px4.SYSTEM_ID, srcComponent=px4.COMPONENT_ID)  # builds messages, never sends
_ACTION_NAMES = {code: name for name, code in OFFBOARD_LOSS_ACTIONS.items()}


def _px4_defaults() -> dict[str, tuple[int | float, int]]:
    """PX4 v1.15 defaults of the parameters the emulation reads (name -> (value, type))."""
    d: dict[str, tuple[int | float, int]] = {
        "MAV_SYS_ID": (1, INT32), "CA_AIRFRAME": (0, INT32), "CA_ROTOR_COUNT": (0, INT32), "CA_R_REV": (0, INT32),
        "THR_MDL_FAC": (0.0, REAL32), "COM_OF_LOSS_T": (1.0, REAL32), "COM_OBL_RC_ACT": (0, INT32),
        "EKF2_EV_CTRL": (15, INT32), "EKF2_HGT_REF": (1, INT32), "EKF2_EV_DELAY": (0.0, REAL32),
    }
    for j in range(MAX_MOTORS):
        d.update({f"CA_ROTOR{j}_PX": (0.0, REAL32), f"CA_ROTOR{j}_PY": (0.0, REAL32),
                  f"CA_ROTOR{j}_PZ": (0.0, REAL32), f"CA_ROTOR{j}_KM": (0.05, REAL32)})
    for j in range(1, MAX_MOTORS + 1):
        d.update({f"PWM_MAIN_FUNC{j}": (0, INT32), f"PWM_MAIN_MIN{j}": (1000, INT32),
                  f"PWM_MAIN_MAX{j}": (2000, INT32), f"PWM_MAIN_DIS{j}": (900, INT32)})
    return d


PX4_DEFAULTS = _px4_defaults()


def encode_value(value: int | float, ptype: int) -> float:
    """PARAM_VALUE.param_value for a value: REAL32 as it is, INT32 bytewise (its 32 bits
    reinterpreted as a float, PX4's encoding)."""
    if ptype == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(param_value: float, ptype: int) -> int | float:
    """The value carried by PARAM_VALUE.param_value (the inverse of `encode_value`)."""
    if ptype == INT32:
        return struct.unpack("<i", struct.pack("<f", param_value))[0]
    return float(param_value)


class Px4Parameters:
    """An emulated PX4's parameter store: ordered name -> (value, MAV_PARAM_TYPE)."""

    def __init__(self, values: dict[str, tuple[int | float, int]], source: str) -> None:
        self._values = dict(PX4_DEFAULTS)
        self._values.update(values)
        self.source = source  # where the values came from (a file name, or "vehicle NAME")
        self._names = sorted(self._values)

    @classmethod
    def for_vehicle(cls, vehicle: Vehicle) -> "Px4Parameters":
        """A flight controller set up for `vehicle`: its `companion px4-params` set."""
        return cls({p.name: (p.value, p.type) for p in vehicle_params(vehicle)}, f"vehicle {vehicle.name}")

    @classmethod
    def from_entries(cls, entries: dict[str, ParamEntry], source: str) -> "Px4Parameters":
        return cls({name: (e.value, e.type) for name, e in entries.items()}, source)

    @classmethod
    def from_file(cls, path: str | Path) -> "Px4Parameters":
        """A `.params` file loaded over PX4's defaults (ConfigError naming the line)."""
        return cls.from_entries(read_params(path), Path(path).name)

    # -- access -----------------------------------------------------------------------
    def __contains__(self, name: str) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self._names)

    def value(self, name: str) -> int | float:
        return self._values[name][0]

    def type(self, name: str) -> int:
        return self._values[name][1]

    def names(self) -> list[str]:
        """Every name, in index order (the order PARAM_REQUEST_LIST sends them in)."""
        return list(self._names)

    def describe(self) -> str:
        """Where the parameters came from and what the emulation takes from them (one line)."""
        return (f"{self.source}, {len(self)} parameters; outputs PWM_MAIN_MIN1..MAX1 {self.value('PWM_MAIN_MIN1')}.."
                f"{self.value('PWM_MAIN_MAX1')} us, CA_R_REV {self.value('CA_R_REV')}, COM_OF_LOSS_T "
                f"{float(self.value('COM_OF_LOSS_T')):g} s, COM_OBL_RC_ACT {self.value('COM_OBL_RC_ACT')} "
                f"({self.loss_action})")

    def _error(self, name: str, reason: str) -> ConfigError:
        return ConfigError(f"{self.source}: {name} = {self.value(name)!r}: {reason}")

    # -- what the emulation takes ----------------------------------------------------------
    def check_for(self, vehicle: Vehicle) -> None:
        """Refuse parameters the emulation cannot fly with the vehicle file, naming them."""
        n = vehicle.n_rotors
        if self.value("MAV_SYS_ID") != px4.SYSTEM_ID:
            raise self._error("MAV_SYS_ID", f"the SITL answers as system {px4.SYSTEM_ID} only")
        if self.value("CA_ROTOR_COUNT") != n:
            raise self._error("CA_ROTOR_COUNT", f"the vehicle file {vehicle.source} has {n} rotors")
        action = int(self.value("COM_OBL_RC_ACT"))
        if action not in LOSS_ACTIONS:
            raise self._error("COM_OBL_RC_ACT", "not an offboard-loss action of PX4 ("
                              + ", ".join(f"{code} {name}" for code, name in sorted(_ACTION_NAMES.items())) + ")")
        for j in range(1, n + 1):
            lo, hi = self.value(f"PWM_MAIN_MIN{j}"), self.value(f"PWM_MAIN_MAX{j}")
            if not 500 <= lo < hi <= 2500:
                raise self._error(f"PWM_MAIN_MAX{j}", f"output range {lo}..{hi} us is not a range in 500..2500 us")
        if not 0.0 <= float(self.value("THR_MDL_FAC")) <= 1.0:
            raise self._error("THR_MDL_FAC", "must lie in [0, 1]")
        if float(self.value("COM_OF_LOSS_T")) < 0.0:
            raise self._error("COM_OF_LOSS_T", "must be >= 0 s")
        effectiveness = self.effectiveness(n)
        if np.linalg.matrix_rank(effectiveness) < 4:
            raise self._error("CA_ROTOR_COUNT", "the CA_ROTORn_PX/PY/KM geometry cannot produce thrust, roll, "
                              "pitch and yaw independently (rank < 4)")

    @property
    def offboard_loss_timeout_s(self) -> float:
        """COM_OF_LOSS_T (s)."""
        return float(self.value("COM_OF_LOSS_T"))

    @property
    def loss_action(self) -> str:
        """What the emulated autopilot does when companion control is lost (COM_OBL_RC_ACT
        through `autopilot.LOSS_ACTIONS`: 'hold', 'land' or 'terminate')."""
        return LOSS_ACTIONS[int(self.value("COM_OBL_RC_ACT"))]

    @property
    def vision_horizontal(self) -> bool:
        """EKF2_EV_CTRL bit 0: forwarded vision gives a horizontal position."""
        return bool(int(self.value("EKF2_EV_CTRL")) & 1)

    def effectiveness(self, n: int) -> np.ndarray:
        """The 4 x n effectiveness (thrust, roll, pitch, yaw per newton of rotor force) PX4's
        allocator builds from CA_ROTORn_PX/PY/KM with upward thrust: the companion's mixer
        layout (`companion.models.mixer`): roll -y, pitch x, yaw KM."""
        M = np.empty((4, n))
        for j in range(n):
            M[:, j] = (1.0, -float(self.value(f"CA_ROTOR{j}_PY")), float(self.value(f"CA_ROTOR{j}_PX")),
                       float(self.value(f"CA_ROTOR{j}_KM")))
        return M

    def flight_controller_vehicle(self, vehicle: Vehicle) -> Vehicle:
        """The vehicle as PX4's own controller knows it: the vehicle file with the mixer its
        CA_ROTOR parameters give."""
        return vehicle.with_changes(mixer=self.effectiveness(vehicle.n_rotors))

    def output_stage(self, vehicle: Vehicle) -> "OutputStage":
        return OutputStage.build(self, vehicle)

    # -- the parameter protocol ----------------------------------------------------------------
    def handle(self, msg: mavlink.MAVLink_message) -> list | None:
        """PARAM_VALUE answers to a PARAM_REQUEST_LIST or PARAM_REQUEST_READ addressed to
        this flight controller; None when the message is not for us (wrong target)."""
        if msg.target_system not in (0, px4.SYSTEM_ID) or msg.target_component not in (0, px4.COMPONENT_ID):
            return None
        if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            return [self.param_value(i) for i in range(len(self._names))]
        index = int(msg.param_index)
        if index < 0:
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            name = name.rstrip("\x00")
            if name not in self._values:
                return []
            index = self._names.index(name)
        if index >= len(self._names):
            return []
        return [self.param_value(index)]

    def param_value(self, index: int) -> mavlink.MAVLink_param_value_message:
        """PARAM_VALUE of the parameter at `index` (the caller's link packs it)."""
        name = self._names[index]
        value, ptype = self._values[name]
        return _FACTORY.param_value_encode(name.encode(), encode_value(value, ptype), ptype, len(self._names), index)


@dataclass(frozen=True)
class OutputStage:
    """PX4's output stage for the motors: normalized control -> pulse per output, with the
    parameters' function map, ranges, reversible mask and thrust model.

    `pulses(pwm, armed)` takes the pulses the bridge (or the autopilot's own controller)
    applies, expressed with the vehicle file's ESC limits, and returns what the outputs
    drive (whole us). `identity`: the parameters match the vehicle file, the stage changes
    nothing (and costs nothing on the simulation's hot path)."""

    n: int
    in_min: float  # the bridge's mapping (the vehicle file's ESC limits, us, and reversibility)
    in_max: float
    in_reversible: bool
    source_motor: np.ndarray  # (n,) int: the motor index (0-based) output j drives, -1 = off
    lo: np.ndarray  # (n,) PWM_MAIN_MINn
    hi: np.ndarray  # (n,) PWM_MAIN_MAXn
    disarmed: np.ndarray  # (n,) PWM_MAIN_DISn
    reversible: np.ndarray  # (n,) bool, CA_R_REV bit of the motor
    thrust_factor: float  # THR_MDL_FAC
    identity: bool

    @classmethod
    def build(cls, params: Px4Parameters, vehicle: Vehicle) -> "OutputStage":
        n, esc = vehicle.n_rotors, vehicle.esc
        funcs = [int(params.value(f"PWM_MAIN_FUNC{j}")) - MOTOR_FUNCTION_BASE for j in range(1, n + 1)]
        source = np.array([f - 1 if 1 <= f <= n else -1 for f in funcs])
        lo = np.array([float(params.value(f"PWM_MAIN_MIN{j}")) for j in range(1, n + 1)])
        hi = np.array([float(params.value(f"PWM_MAIN_MAX{j}")) for j in range(1, n + 1)])
        dis = np.array([float(params.value(f"PWM_MAIN_DIS{j}")) for j in range(1, n + 1)])
        mask = int(params.value("CA_R_REV"))
        rev = np.array([bool(mask >> j & 1) for j in range(n)])
        factor = float(params.value("THR_MDL_FAC"))
        bridge_disarmed = (int(esc.pwm_min_us) + int(esc.pwm_max_us)) // 2 if esc.reversible else 1000
        identity = (np.array_equal(source, np.arange(n)) and np.all(lo == esc.pwm_min_us)
                    and np.all(hi == esc.pwm_max_us) and np.all(rev == esc.reversible) and factor == 0.0
                    and np.all(dis == bridge_disarmed))
        return cls(n, float(esc.pwm_min_us), float(esc.pwm_max_us), bool(esc.reversible), source, lo, hi, dis, rev, factor, bool(identity))

    def pulses(self, pwm: np.ndarray, armed: bool) -> np.ndarray:
        """The output pulses (us) for the applied pulses `pwm` ((n,), vehicle-file limits)."""
        if self.identity:
            return pwm
        if not armed:
            return self.disarmed.copy()
        u = setpoint_from_pwm(pwm, self.in_min, self.in_max, self.in_reversible)
        u = np.where(self.source_motor >= 0, u[np.maximum(self.source_motor, 0)], np.nan)
        f = self.thrust_factor
        if f > 0.0:  # PX4 FunctionMotors: rel_thrust = f u^2 + (1 - f) u, inverted
            a, b = f, 1.0 - f
            t1, t2 = b / (2.0 * a), b * b / (4.0 * a * a)
            with np.errstate(invalid="ignore"):
                u = np.where(u > 0.0, -t1 + np.sqrt(t2 + u / a), np.where(u < 0.0, t1 - np.sqrt(t2 - u / a), 0.0))
        out = np.empty(self.n)
        for j in range(self.n):
            v = u[j]
            if math.isnan(v) or (not self.reversible[j] and v < 0.0):
                out[j] = self.disarmed[j]  # NaN, or a negative command to a one-way motor: off
                continue
            v = min(v, 1.0) if not self.reversible[j] else min(max(v, -1.0), 1.0)
            out[j] = round(float(pwm_from_setpoint(v, self.lo[j], self.hi[j], bool(self.reversible[j]))))
        return out
