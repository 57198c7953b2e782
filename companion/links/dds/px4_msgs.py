"""The px4_msgs types the companion uses, per supported PX4 release, as Cyclone DDS
`IdlStruct`s with the exact field types of the release's `.msg` files.

Layouts (docs/interfaces.md, "uXRCE-DDS layouts"): declaration order is the XCDR1 order; every type is
final, little-endian, without a DHEADER. Python's int and float would be 64-bit in Cyclone,
so every field carries its exact type. The agent registers opaque types and endpoints match
on names only, so a wrong layout is not caught by DDS: `tests/test_dds_layouts.py` checks
every field name, type, order and array size against a digest of the px4_msgs release
branches (`tools/px4_msgs_digest.py` writes it from a px4_msgs checkout).

Type names on the wire are `px4_msgs::msg::dds_::<Name>_`. Topic names carry `_v<N>` when
the release's MESSAGE_VERSION of the message is non-zero (`Px4Release.topic`).

What differs between the supported releases, among the messages used here:
- VehicleStatus: version 1 in 1.16 and 1.17 (with `failure_detector_status`), version 4 in
  1.18 (`nav_state_display`, `accepts_offboard_setpoints`, `traffic_avoidance_system_present`;
  no `failure_detector_status`).
- VehicleCommandAck: version 0 in 1.16 and 1.17, version 1 in 1.18 (same layout).
Everything else is the same in 1.16, 1.17 and 1.18.
"""

# No `from __future__ import annotations`: Cyclone resolves the field types from the live
# annotations (a string "bool" would not resolve).
import struct
from dataclasses import dataclass
from typing import NamedTuple, get_args, get_type_hints

from companion.config.vehicle import PX4_RELEASES
from companion.links.dds import require_cyclonedds

require_cyclonedds()

from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl._support import Endianness  # noqa: E402
from cyclonedds.idl.types import array, float32, float64, int8, int32, int64, uint8, uint16, uint32, uint64  # noqa: E402


def _typename(name: str) -> str:
    return f"px4_msgs::msg::dds_::{name}_"


# enums (PX4 VehicleStatus.msg, VehicleCommand.msg, VehicleCommandAck.msg, OffboardControlMode)
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
VEHICLE_CMD_COMPONENT_ARM_DISARM = 400
VEHICLE_CMD_DO_SET_MODE = 176
VEHICLE_CMD_RESULT_ACCEPTED, VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED, VEHICLE_CMD_RESULT_DENIED = 0, 1, 2
VEHICLE_CMD_RESULT_UNSUPPORTED, VEHICLE_CMD_RESULT_FAILED = 3, 4
POSE_FRAME_NED, VELOCITY_FRAME_NED = 1, 1
ACTUATOR_MOTORS_NUM_CONTROLS = 12

_STRUCT_CODES = {"bool": "?", "uint8": "B", "int8": "b", "uint16": "H", "int16": "h", "uint32": "I", "int32": "i",
                 "uint64": "Q", "int64": "q", "float32": "f", "float64": "d"}
_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: CDR (XCDR1), little-endian, no options


class Field(NamedTuple):
    """One field of a layout as a `.msg` file writes it: `uint64 timestamp`, `float32[12] control`."""

    name: str
    type: str  # the .msg scalar type: uint8 .. uint64, int8 .. int64, float32, float64, bool
    length: int | None  # array length, None for a scalar


def layout(cls: type) -> list[Field]:
    """The fields of an IdlStruct in declaration (= wire) order, with their exact types."""
    out = []
    for name, hint in get_type_hints(cls, include_extras=True).items():
        length = None
        holder = get_args(hint)[-1] if get_args(hint) else None
        if hasattr(holder, "length") and hasattr(holder, "subtype"):  # array[T, N]
            length, hint = holder.length, holder.subtype
        if hint is bool:
            kind = "bool"
        else:
            args = get_args(hint)
            if len(args) != 2 or not isinstance(args[1], str):
                raise TypeError(f"{cls.__name__}.{name}: {hint!r} is not an exact-width type")
            kind = args[1]
        out.append(Field(name, kind, length))
    return out


class MalformedSample(ValueError):
    """Bytes under a px4_msgs type name that are not a sample of it."""


def _check_xcdr1(cls: type, data: bytes, size: int) -> None:
    """Refuse anything but an XCDR1 encapsulation (CDR, either byte order; the options' two low
    bits count end padding) of exactly `size` bytes plus at most 3 of padding. Cyclone's own
    deserializer reads whatever bytes it is given as long as there are enough: random bytes
    under the ActuatorMotors type name would come out as motor commands."""
    extra = len(data) - 4 - size
    if len(data) < 4 or data[0] != 0 or data[1] > 1 or data[2] != 0 or data[3] > 3 or not 0 <= extra <= 3:
        raise MalformedSample(f"{len(data)} bytes (header {data[:4].hex()}) are not an XCDR1 {cls.__name__} "
                              f"of {size} bytes")


def fixed_cdr(cls: type) -> type:
    """XCDR1 little-endian (de)serialization of a fixed-size final struct with one precompiled
    `struct.Struct`, installed on `cls` (a decorator, not a base class: Cyclone reads a base
    as IDL inheritance). Cyclone's pure-Python serializer takes 30-100 us a message, which a
    100 Hz control tick pays three or four times (companion.links.fc.dds). Each primitive is
    aligned to its own size (at most 8) from the start of the payload, arrays by their
    element, as XCDR1 lays out a final struct without a DHEADER. Reading refuses what is not
    an XCDR1 sample of the struct's size (`MalformedSample`). Anything else (XCDR2,
    big-endian, a caller's buffer) goes to Cyclone's implementation;
    `tests/test_dds_layouts.py` checks the bytes against it for every type."""
    fmt, offset, shape = "<", 0, []
    for f in layout(cls):
        size = struct.calcsize("<" + _STRUCT_CODES[f.type])
        align = min(size, 8)
        pad = -offset % align
        fmt += "x" * pad + f"{f.length or ''}{_STRUCT_CODES[f.type]}"
        offset += pad + size * (f.length or 1)
        shape.append((f.name, f.length))
    codec, shape = struct.Struct(fmt), tuple(shape)

    def serialize(self, buffer=None, endianness=None, use_version_2=None) -> bytes:
        if buffer is not None or use_version_2 or endianness not in (None, Endianness.Little):
            return IdlStruct.serialize(self, buffer=buffer, endianness=endianness, use_version_2=use_version_2)
        values = []
        for name, length in shape:
            if length:
                values.extend(getattr(self, name))
            else:
                values.append(getattr(self, name))
        return _CDR_LE + codec.pack(*values)

    def deserialize(klass, data: bytes, has_header: bool = True, use_version_2=None):
        if not has_header or use_version_2:
            return klass.__idl__.deserialize(data, has_header=has_header, use_version_2=use_version_2)
        _check_xcdr1(klass, data, codec.size)
        if data[1] != _CDR_LE[1]:  # big-endian: Cyclone's implementation
            return klass.__idl__.deserialize(data, has_header=has_header)
        flat = codec.unpack_from(data, 4)
        kwargs, i = {}, 0
        for name, length in shape:
            if length:
                kwargs[name] = list(flat[i:i + length])
                i += length
            else:
                kwargs[name] = flat[i]
                i += 1
        return klass(**kwargs)

    cls.serialize = serialize
    cls.deserialize = classmethod(deserialize)
    return cls


@fixed_cdr
@dataclass
class ActuatorMotors(IdlStruct, typename=_typename("ActuatorMotors")):
    timestamp: uint64
    timestamp_sample: uint64
    reversible_flags: uint16
    control: array[float32, 12]


@fixed_cdr
@dataclass
class OffboardControlMode(IdlStruct, typename=_typename("OffboardControlMode")):
    timestamp: uint64
    position: bool
    velocity: bool
    acceleration: bool
    attitude: bool
    body_rate: bool
    thrust_and_torque: bool
    direct_actuator: bool


@fixed_cdr
@dataclass
class VehicleCommand(IdlStruct, typename=_typename("VehicleCommand")):
    timestamp: uint64
    param1: float32
    param2: float32
    param3: float32
    param4: float32
    param5: float64
    param6: float64
    param7: float32
    command: uint32
    target_system: uint8
    target_component: uint8
    source_system: uint8
    source_component: uint16
    confirmation: uint8
    from_external: bool


@fixed_cdr
@dataclass
class VehicleCommandAck(IdlStruct, typename=_typename("VehicleCommandAck")):
    timestamp: uint64
    command: uint32
    result: uint8
    result_param1: uint8
    result_param2: int32
    target_system: uint8
    target_component: uint16
    from_external: bool


@fixed_cdr
@dataclass
class VehicleStatusV1(IdlStruct, typename=_typename("VehicleStatus")):
    """VehicleStatus, MESSAGE_VERSION 1 (PX4 1.16, 1.17)."""

    timestamp: uint64
    armed_time: uint64
    takeoff_time: uint64
    arming_state: uint8
    latest_arming_reason: uint8
    latest_disarming_reason: uint8
    nav_state_timestamp: uint64
    nav_state_user_intention: uint8
    nav_state: uint8
    executor_in_charge: uint8
    valid_nav_states_mask: uint32
    can_set_nav_states_mask: uint32
    failure_detector_status: uint16
    hil_state: uint8
    vehicle_type: uint8
    failsafe: bool
    failsafe_and_user_took_over: bool
    failsafe_defer_state: uint8
    gcs_connection_lost: bool
    gcs_connection_lost_counter: uint8
    high_latency_data_link_lost: bool
    is_vtol: bool
    is_vtol_tailsitter: bool
    in_transition_mode: bool
    in_transition_to_fw: bool
    system_type: uint8
    system_id: uint8
    component_id: uint8
    safety_button_available: bool
    safety_off: bool
    power_input_valid: bool
    usb_connected: bool
    open_drone_id_system_present: bool
    open_drone_id_system_healthy: bool
    parachute_system_present: bool
    parachute_system_healthy: bool
    rc_calibration_in_progress: bool
    calibration_enabled: bool
    pre_flight_checks_pass: bool


@fixed_cdr
@dataclass
class VehicleStatusV4(IdlStruct, typename=_typename("VehicleStatus")):
    """VehicleStatus, MESSAGE_VERSION 4 (PX4 1.18)."""

    timestamp: uint64
    armed_time: uint64
    takeoff_time: uint64
    arming_state: uint8
    latest_arming_reason: uint8
    latest_disarming_reason: uint8
    nav_state_timestamp: uint64
    nav_state_user_intention: uint8
    nav_state: uint8
    executor_in_charge: uint8
    nav_state_display: uint8
    accepts_offboard_setpoints: bool
    valid_nav_states_mask: uint32
    can_set_nav_states_mask: uint32
    hil_state: uint8
    vehicle_type: uint8
    failsafe: bool
    failsafe_and_user_took_over: bool
    failsafe_defer_state: uint8
    gcs_connection_lost: bool
    gcs_connection_lost_counter: uint8
    high_latency_data_link_lost: bool
    is_vtol: bool
    is_vtol_tailsitter: bool
    in_transition_mode: bool
    in_transition_to_fw: bool
    system_type: uint8
    system_id: uint8
    component_id: uint8
    safety_button_available: bool
    safety_off: bool
    power_input_valid: bool
    usb_connected: bool
    open_drone_id_system_present: bool
    open_drone_id_system_healthy: bool
    parachute_system_present: bool
    parachute_system_healthy: bool
    traffic_avoidance_system_present: bool
    rc_calibration_in_progress: bool
    calibration_enabled: bool
    pre_flight_checks_pass: bool


@fixed_cdr
@dataclass
class VehicleAttitude(IdlStruct, typename=_typename("VehicleAttitude")):
    """q: w, x, y, z, FRD body to NED."""

    timestamp: uint64
    timestamp_sample: uint64
    q: array[float32, 4]
    delta_q_reset: array[float32, 4]
    quat_reset_counter: uint8


@fixed_cdr
@dataclass
class VehicleOdometry(IdlStruct, typename=_typename("VehicleOdometry")):
    """Frames: pose_frame 1 NED, 2 FRD; velocity_frame 1 NED, 2 FRD, 3 body FRD. NaN = unknown."""

    timestamp: uint64
    timestamp_sample: uint64
    pose_frame: uint8
    position: array[float32, 3]
    q: array[float32, 4]
    velocity_frame: uint8
    velocity: array[float32, 3]
    angular_velocity: array[float32, 3]
    position_variance: array[float32, 3]
    orientation_variance: array[float32, 3]
    velocity_variance: array[float32, 3]
    reset_counter: uint8
    quality: int8


@fixed_cdr
@dataclass
class TimesyncStatus(IdlStruct, typename=_typename("TimesyncStatus")):
    timestamp: uint64
    source_protocol: uint8
    remote_timestamp: uint64
    observed_offset: int64
    estimated_offset: int64
    round_trip_time: uint32


class Px4Release(NamedTuple):
    """The message set of one PX4 release: the type of each message and its MESSAGE_VERSION."""

    name: str  # "1.16"
    types: dict[str, type]  # message name (as in px4_msgs, e.g. "VehicleStatus") -> type
    versions: dict[str, int]  # message name -> MESSAGE_VERSION (0: unversioned topic)

    def topic(self, name: str, direction: str, message: str | None = None, namespace: str = "") -> str:
        """The DDS topic name of PX4 topic `name` ("vehicle_visual_odometry") on `direction`
        ("in" or "out") carrying `message` (default: `name` in CamelCase):
        rt/[namespace/]fmu/<direction>/<name>[_v<N>], N the message's version in this release."""
        if direction not in ("in", "out"):
            raise ValueError(f"direction must be 'in' or 'out', not {direction!r}")
        message = message or "".join(part.capitalize() for part in name.split("_"))
        version = self.versions.get(message, 0)
        prefix = f"rt/{namespace.strip('/')}/" if namespace.strip("/") else "rt/"
        return f"{prefix}fmu/{direction}/{name}" + (f"_v{version}" if version else "")


_COMMON = {"ActuatorMotors": ActuatorMotors, "OffboardControlMode": OffboardControlMode,
           "VehicleCommand": VehicleCommand, "VehicleCommandAck": VehicleCommandAck,
           "VehicleAttitude": VehicleAttitude, "VehicleOdometry": VehicleOdometry, "TimesyncStatus": TimesyncStatus}

RELEASES: dict[str, Px4Release] = {
    "1.16": Px4Release("1.16", {**_COMMON, "VehicleStatus": VehicleStatusV1}, {"VehicleStatus": 1}),
    "1.17": Px4Release("1.17", {**_COMMON, "VehicleStatus": VehicleStatusV1}, {"VehicleStatus": 1}),
    "1.18": Px4Release("1.18", {**_COMMON, "VehicleStatus": VehicleStatusV4},
                       {"VehicleStatus": 4, "VehicleCommandAck": 1}),
}
assert tuple(RELEASES) == PX4_RELEASES, "the vehicle file's [px4] release choices are the releases defined here"


def release(name: str) -> Px4Release:
    """The message set of PX4 release `name` ("1.16", "1.17" or "1.18")."""
    try:
        return RELEASES[name]
    except KeyError:
        raise ValueError(f"PX4 release {name!r} is not supported over DDS: use one of "
                         + ", ".join(RELEASES)) from None


def default_sample(cls: type):
    """A sample of `cls` with every field zero (arrays of zeros, False)."""
    values = {}
    for f in layout(cls):
        zero = False if f.type == "bool" else 0.0 if f.type.startswith("float") else 0
        values[f.name] = [zero] * f.length if f.length else zero
    return cls(**values)
