"""The emulated PX4's own flight log: a ULog file, as PX4's `logger` module writes one.

A real flight leaves two logs, PX4's ULog and the companion's MCAP. This is the encoding
the SITL's PX4 side is to write its log in, so that the review, pyulog, PlotJuggler and PX4
Flight Review treat a simulated flight as a real one (the simulator does not write one yet).

The file follows PX4's ULog format (version 1; docs.px4.io "ULog File Format"): a 16-byte
header (magic, version, start time in us), then the definitions section (the flag bits,
information, parameters, one format per topic), then the data section (a subscription per
topic instance, data, logged strings, sync markers). Every message is a 3-byte header
(uint16 size, uint8 type) and its payload, little-endian. Topics are written in the field
order of PX4's `.msg` files, without the padding PX4's logger inserts for alignment: the
format line describes the bytes, so any ULog reader decodes them. Messages are appended and
written as they come (`sitl.sitl_log.UlogFile`), so a crash leaves a file that reads up to
its last whole message.

The topic layouts are those of px4_msgs (the release's `.msg` field names, types and array
lengths; `tests/test_px4_ulog.py` checks them against `tests/data/px4_msgs_layouts.json`).
"""

from __future__ import annotations

import struct
from collections.abc import Mapping

ULOG_MAGIC = b"ULog\x01\x12\x35"
ULOG_VERSION = 1

# .msg type -> (ULog format type, struct code)
_TYPES = {
    "uint64": ("uint64_t", "Q"), "int64": ("int64_t", "q"), "uint32": ("uint32_t", "I"), "int32": ("int32_t", "i"),
    "uint16": ("uint16_t", "H"), "int16": ("int16_t", "h"), "uint8": ("uint8_t", "B"), "int8": ("int8_t", "b"),
    "float32": ("float", "f"), "float64": ("double", "d"), "bool": ("bool", "?"), "char": ("char", "c"),
}

# The layouts of px4_msgs' .msg files (constants and comments left out), "<type>[<n>] <name>"
# separated by semicolons, per release (a topic's layout changes with its MESSAGE_VERSION).
_VEHICLE_ATTITUDE_V0 = ("uint64 timestamp; uint64 timestamp_sample; float32[4] q; float32[4] delta_q_reset; uint8 "
    "quat_reset_counter")
_ACTUATOR_MOTORS_V0 = ("uint64 timestamp; uint64 timestamp_sample; uint16 reversible_flags; float32[12] control")
_ACTUATOR_OUTPUTS_V0 = ("uint64 timestamp; uint32 noutputs; float32[16] output")
_OFFBOARD_CONTROL_MODE_V0 = ("uint64 timestamp; bool position; bool velocity; bool acceleration; bool attitude; bool body_rate; "
    "bool thrust_and_torque; bool direct_actuator")
_TIMESYNC_STATUS_V0 = ("uint64 timestamp; uint8 source_protocol; uint64 remote_timestamp; int64 observed_offset; int64 "
    "estimated_offset; uint32 round_trip_time")
_BATTERY_STATUS_V0 = ("uint64 timestamp; bool connected; float32 voltage_v; float32 current_a; float32 current_average_a; "
    "float32 discharged_mah; float32 remaining; float32 scale; float32 time_remaining_s; float32 "
    "temperature; uint8 cell_count; uint8 source; uint8 priority; uint16 capacity; uint16 cycle_count; "
    "uint16 average_time_to_empty; uint16 serial_number; uint16 manufacture_date; uint16 state_of_health; "
    "uint16 max_error; uint8 id; uint16 interface_error; float32[14] voltage_cell_v; float32 "
    "max_cell_voltage_delta; bool is_powering_off; bool is_required; uint16 faults; uint8 warning; "
    "float32 full_charge_capacity_wh; float32 remaining_capacity_wh; uint16 over_discharge_count; float32 "
    "nominal_voltage; float32 internal_resistance_estimate; float32 ocv_estimate; float32 "
    "ocv_estimate_filtered; float32 volt_based_soc_estimate; float32 voltage_prediction; float32 "
    "prediction_error; float32 estimation_covariance_norm")
_BATTERY_STATUS_V1 = ("uint64 timestamp; bool connected; float32 voltage_v; float32 current_a; float32 current_average_a; "
    "float32 discharged_mah; float32 remaining; float32 scale; float32 time_remaining_s; float32 "
    "temperature; uint8 cell_count; uint8 source; uint8 priority; uint16 capacity; uint16 cycle_count; "
    "uint16 average_time_to_empty; uint16 manufacture_date; uint16 state_of_health; uint16 max_error; "
    "uint8 id; uint16 interface_error; float32[14] voltage_cell_v; float32 max_cell_voltage_delta; bool "
    "is_powering_off; bool is_required; uint8 warning; uint16 faults; float32 full_charge_capacity_wh; "
    "float32 remaining_capacity_wh; uint16 over_discharge_count; float32 nominal_voltage; float32 "
    "internal_resistance_estimate; float32 ocv_estimate; float32 ocv_estimate_filtered; float32 "
    "volt_based_soc_estimate; float32 voltage_prediction; float32 prediction_error; float32 "
    "estimation_covariance_norm")
_VEHICLE_STATUS_V1 = ("uint64 timestamp; uint64 armed_time; uint64 takeoff_time; uint8 arming_state; uint8 "
    "latest_arming_reason; uint8 latest_disarming_reason; uint64 nav_state_timestamp; uint8 "
    "nav_state_user_intention; uint8 nav_state; uint8 executor_in_charge; uint32 valid_nav_states_mask; "
    "uint32 can_set_nav_states_mask; uint16 failure_detector_status; uint8 hil_state; uint8 vehicle_type; "
    "bool failsafe; bool failsafe_and_user_took_over; uint8 failsafe_defer_state; bool "
    "gcs_connection_lost; uint8 gcs_connection_lost_counter; bool high_latency_data_link_lost; bool "
    "is_vtol; bool is_vtol_tailsitter; bool in_transition_mode; bool in_transition_to_fw; uint8 "
    "system_type; uint8 system_id; uint8 component_id; bool safety_button_available; bool safety_off; "
    "bool power_input_valid; bool usb_connected; bool open_drone_id_system_present; bool "
    "open_drone_id_system_healthy; bool parachute_system_present; bool parachute_system_healthy; bool "
    "rc_calibration_in_progress; bool calibration_enabled; bool pre_flight_checks_pass")
_VEHICLE_STATUS_V4 = ("uint64 timestamp; uint64 armed_time; uint64 takeoff_time; uint8 arming_state; uint8 "
    "latest_arming_reason; uint8 latest_disarming_reason; uint64 nav_state_timestamp; uint8 "
    "nav_state_user_intention; uint8 nav_state; uint8 executor_in_charge; uint8 nav_state_display; bool "
    "accepts_offboard_setpoints; uint32 valid_nav_states_mask; uint32 can_set_nav_states_mask; uint8 "
    "hil_state; uint8 vehicle_type; bool failsafe; bool failsafe_and_user_took_over; uint8 "
    "failsafe_defer_state; bool gcs_connection_lost; uint8 gcs_connection_lost_counter; bool "
    "high_latency_data_link_lost; bool is_vtol; bool is_vtol_tailsitter; bool in_transition_mode; bool "
    "in_transition_to_fw; uint8 system_type; uint8 system_id; uint8 component_id; bool "
    "safety_button_available; bool safety_off; bool power_input_valid; bool usb_connected; bool "
    "open_drone_id_system_present; bool open_drone_id_system_healthy; bool parachute_system_present; bool "
    "parachute_system_healthy; bool traffic_avoidance_system_present; bool rc_calibration_in_progress; "
    "bool calibration_enabled; bool pre_flight_checks_pass")
TOPIC_LAYOUTS: dict[str, dict[str, str]] = {
    "1.16": {"vehicle_attitude": _VEHICLE_ATTITUDE_V0, "actuator_motors": _ACTUATOR_MOTORS_V0, "actuator_outputs": _ACTUATOR_OUTPUTS_V0, "offboard_control_mode": _OFFBOARD_CONTROL_MODE_V0, "timesync_status": _TIMESYNC_STATUS_V0, "battery_status": _BATTERY_STATUS_V0, "vehicle_status": _VEHICLE_STATUS_V1},
    "1.17": {"vehicle_attitude": _VEHICLE_ATTITUDE_V0, "actuator_motors": _ACTUATOR_MOTORS_V0, "actuator_outputs": _ACTUATOR_OUTPUTS_V0, "offboard_control_mode": _OFFBOARD_CONTROL_MODE_V0, "timesync_status": _TIMESYNC_STATUS_V0, "battery_status": _BATTERY_STATUS_V1, "vehicle_status": _VEHICLE_STATUS_V1},
    "1.18": {"vehicle_attitude": _VEHICLE_ATTITUDE_V0, "actuator_motors": _ACTUATOR_MOTORS_V0, "actuator_outputs": _ACTUATOR_OUTPUTS_V0, "offboard_control_mode": _OFFBOARD_CONTROL_MODE_V0, "timesync_status": _TIMESYNC_STATUS_V0, "battery_status": _BATTERY_STATUS_V1, "vehicle_status": _VEHICLE_STATUS_V4},
}


def topic_fields(release: str, topic: str) -> list[tuple[str, str, int | None]]:
    """The fields of `topic` in PX4 `release`: (name, .msg type, array length or None)."""
    try:
        text = TOPIC_LAYOUTS[release][topic]
    except KeyError:
        raise ValueError(f"no ULog layout of {topic!r} for PX4 {release!r}") from None
    fields = []
    for item in text.split(";"):
        kind, name = item.split()
        length = None
        if "[" in kind:
            kind, n = kind[:-1].split("[")
            length = int(n)
        fields.append((name, kind, length))
    return fields


class _Format:
    """One topic's format line and its packer."""

    def __init__(self, topic: str, fields: list[tuple[str, str, int | None]]) -> None:
        if not fields or fields[0][:2] != ("timestamp", "uint64"):
            raise ValueError(f"{topic}: a ULog topic starts with 'uint64 timestamp'")
        self.topic = topic
        self.fields = fields
        parts, codes = [], "<"
        for name, kind, length in fields:
            ulog_type, code = _TYPES[kind]
            parts.append(f"{ulog_type}[{length}] {name}" if length else f"{ulog_type} {name}")
            codes += f"{length}{code}" if length else code
        self.line = f"{topic}:" + ";".join(parts) + ";"
        self.struct = struct.Struct(codes)

    def pack(self, values: Mapping[str, object]) -> bytes:
        """The topic's bytes; fields not given are zero (as an uORB message PX4 did not fill)."""
        flat: list = []
        for name, kind, length in self.fields:
            v = values.get(name)
            if length:
                seq = list(v) if v is not None else []
                if len(seq) > length:
                    raise ValueError(f"{self.topic}.{name}: {len(seq)} values for {length}")
                flat.extend(_cast(kind, x) for x in seq)
                flat.extend(_cast(kind, 0) for _ in range(length - len(seq)))
            else:
                flat.append(_cast(kind, 0 if v is None else v))
        return self.struct.pack(*flat)


def _cast(kind: str, v):
    if kind in ("float32", "float64"):
        return float(v)
    if kind == "bool":
        return bool(v)
    if kind == "char":
        return bytes([int(v)]) if not isinstance(v, bytes) else v
    return int(v)


def _info_value(value) -> tuple[str, bytes]:
    """ULog's key type and the value's bytes for an information message."""
    if isinstance(value, str):
        data = value.encode()
        return f"char[{len(data)}]", data
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"ULog information values are str, int or float, not {type(value).__name__}")
    if isinstance(value, int):
        return "uint32_t" if 0 <= value < 2 ** 32 else "int64_t", struct.pack("<I" if 0 <= value < 2 ** 32 else "<q", value)
    return "float", struct.pack("<f", value)


class UlogEncoder:
    """The bytes of a ULog file, message by message (pure: the caller writes them, in order;
    `sitl.sitl_log.UlogFile` writes them to a file as the flight goes).

    `topics`: the topics that will be logged (their formats are part of the definitions,
    which precede all data). `info`: information messages ("sys_name", "ver_sw", ...);
    `parameters`: PX4 parameter values (int -> int32_t, float -> float). Times are the
    emulated PX4's boot clock in microseconds, as every PX4 timestamp is."""

    def __init__(self, release: str, topics: list[str], start_us: int, info: Mapping[str, object] | None = None,
                 parameters: Mapping[str, int | float] | None = None) -> None:
        self._formats = {t: _Format(t, topic_fields(release, t)) for t in topics}
        self._ids: dict[tuple[str, int], int] = {}
        self._start_us = start_us
        self._info = dict(info or {})
        self._parameters = dict(parameters or {})
        for name, value in self._parameters.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"parameter {name}: {value!r} is neither int nor float")
        for key, value in self._info.items():
            _info_value(value)  # (refused now, not when the definitions are written)

    def definitions(self) -> bytes:
        """The file's start: the header and the definitions section. First, once."""
        out = [ULOG_MAGIC + bytes([ULOG_VERSION]) + struct.pack("<Q", self._start_us),
               # flag bits: no compatible or incompatible flags, no appended data
               _message("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))]
        for key, value in self._info.items():
            ulog_type, data = _info_value(value)
            out.append(_keyed("I", f"{ulog_type} {key}", data))
        for name, value in self._parameters.items():
            if isinstance(value, int):
                out.append(_keyed("P", f"int32_t {name}", struct.pack("<i", value)))
            else:
                out.append(_keyed("P", f"float {name}", struct.pack("<f", value)))
        out.extend(_message("F", fmt.line.encode()) for fmt in self._formats.values())
        return b"".join(out)

    def data(self, topic: str, values: Mapping[str, object], instance: int = 0) -> bytes:
        """One sample of `topic` (`values` by PX4 field name; `timestamp` in us), preceded by
        the topic instance's subscription the first time."""
        fmt = self._formats.get(topic)
        if fmt is None:
            raise KeyError(f"{topic!r} was not declared when the log was opened")
        body = fmt.pack(values)  # (packed first: a bad sample subscribes nothing)
        key = (topic, instance)
        msg_id = self._ids.get(key)
        first = b""
        if msg_id is None:
            msg_id = self._ids[key] = len(self._ids)
            first = _message("A", struct.pack("<BH", instance, msg_id) + topic.encode())
        return first + _message("D", struct.pack("<H", msg_id) + body)

    @staticmethod
    def logged(level: int, timestamp_us: int, text: str) -> bytes:
        """A logged string (PX4's console message: level 0 emergency .. 7 debug; 3 error,
        4 warning, 6 info), as PX4 logs its failsafe and mode messages."""
        return _message("L", struct.pack("<BQ", ord("0") + level, timestamp_us) + text.encode())

    @staticmethod
    def sync() -> bytes:
        return _message("S", bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12]))


def _keyed(kind: str, key: str, data: bytes) -> bytes:
    k = key.encode()
    return _message(kind, bytes([len(k)]) + k + data)


def _message(kind: str, payload: bytes) -> bytes:
    if len(payload) > 0xFFFF:
        raise ValueError(f"ULog message of {len(payload)} bytes (at most 65535)")
    return struct.pack("<HB", len(payload), ord(kind)) + payload
