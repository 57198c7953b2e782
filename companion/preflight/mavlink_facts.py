"""Measuring the pre-flight facts over a MAVLink link to PX4 (and the mocap input).

`gather(...)` opens the flight-controller link (`companion.links`: the same transport,
framing and arrival stamps as the runtime) and the mocap input (`MocapInput`, the
runtime's), then for `window_s` seconds of wall time:

- sends a HEARTBEAT twice a second (so a UDP peer learns where to send), asks for ATTITUDE
  at the vehicle's control rate (MAV_CMD_SET_MESSAGE_INTERVAL, as the runtime does), for
  AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE) and for each expected parameter by name
  (PARAM_REQUEST_READ: a stock PX4 has over a thousand, the list would take seconds on a
  serial link; unanswered names are asked again), waits `SETTLE_S` for the new rate, and
  sends TIMESYNC requests every 0.2 s while it watches;
- records each ATTITUDE's sample time against its arrival stamp, releases mocap frames
  at attitude samples as the runtime does and records the newest frame's age there (with
  `target_body`, the same for a deck's body: datagrams of that body, or LANDING_TARGET).

From these: the attitude rate (arrivals per second), the arrival jitter (p95 minus
minimum of arrival - sample time, ms), the FC clock rate (sample-time span / arrival
span: 1 when its clock runs with the wall clock), the clock offset (TIMESYNC's answer
with the shortest round trip; without TIMESYNC the runtime's own estimate, the minimum of
sample time - arrival), the mocap rate and age. INT32 parameters arrive bytewise in the
float field (PX4's encoding). Nothing here judges: `companion.preflight.checks` does.
"""

from __future__ import annotations

import select
import struct
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavcommon

from companion.links.mavlink import MavlinkLink
from companion.links.mocap_input import MOCAP_MESSAGES, MocapInput
from companion.links.transport import open_endpoint, parse_connection
from companion.preflight.checks import Facts

FC_SYSID, FC_COMPID = 1, 1
OWN_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER, as the runtime
HEARTBEAT_WAIT_S = 3.0
SETTLE_S = 0.25  # after asking for the attitude rate, before measuring it
TIMESYNC_PERIOD_S = 0.2
PARAM_RETRY_WAIT_S = 0.5
PARAM_RETRIES = 2
MSG_ID_ATTITUDE, MSG_ID_ATTITUDE_QUATERNION, MSG_ID_AUTOPILOT_VERSION = 30, 31, 148
INT32 = mavcommon.MAV_PARAM_TYPE_INT32


def _param_value(value: float, ptype: int) -> int | float:
    """PARAM_VALUE.param_value decoded: INT32 (and the smaller integer types) bytewise."""
    if ptype in (mavcommon.MAV_PARAM_TYPE_INT32, mavcommon.MAV_PARAM_TYPE_UINT32):
        fmt = "<i" if ptype == INT32 else "<I"
        return struct.unpack(fmt, struct.pack("<f", value))[0]
    if ptype in (mavcommon.MAV_PARAM_TYPE_INT8, mavcommon.MAV_PARAM_TYPE_UINT8, mavcommon.MAV_PARAM_TYPE_INT16,
                 mavcommon.MAV_PARAM_TYPE_UINT16):
        return struct.unpack("<i", struct.pack("<f", value))[0]
    return float(value)


def attitude_facts(facts: Facts, attitude: list[tuple[float, float]], offset_from: str | None) -> None:
    """Rate (Hz), arrival jitter (p95 - min of arrival - sample time, ms) and FC clock rate
    from (sample time s, arrival s) pairs; with `offset_from` (the stream's name) also the
    clock offset from the arrival floor, as the runtime estimates it."""
    if len(attitude) < 2:
        return
    t = np.array([a[0] for a in attitude])
    arrival = np.array([a[1] for a in attitude])
    span = arrival[-1] - arrival[0]
    if span > 0:
        facts.attitude_rate_hz = (len(attitude) - 1) / span
        facts.fc_clock_rate = float((t[-1] - t[0]) / span)
    delay = arrival - t
    facts.attitude_jitter_ms = float(1e3 * (np.percentile(delay, 95) - delay.min()))
    if offset_from is not None:
        facts.clock_offset_ms = float(1e3 * (t - arrival).max())
        facts.clock_offset_source = f"{offset_from} arrival floor, as the runtime estimates it"


class _Session:
    def __init__(self, fc: str, mocap: str | None, target_body: int | None) -> None:
        self.link = MavlinkLink(open_endpoint(parse_connection(fc)), 1, OWN_COMPID)
        try:
            self.mocap = MocapInput(mocap, target_body)
        except OSError:
            self.link.transport.close()
            raise
        self.mav = self.link.mav

    def close(self) -> None:
        self.link.transport.close()
        self.mocap.close()

    def send(self, msg) -> None:
        self.link.send(msg)
        self.link.flush()

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(mavcommon.MAV_TYPE_ONBOARD_CONTROLLER, mavcommon.MAV_AUTOPILOT_INVALID,
                                            0, 0, mavcommon.MAV_STATE_ACTIVE))

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(FC_SYSID, FC_COMPID, command, 0, *p))

    def read_param(self, name: str) -> None:
        self.send(self.mav.param_request_read_encode(FC_SYSID, FC_COMPID, name.encode(), -1))

    def receive(self, timeout_s: float) -> list:
        readable, _, _ = select.select([self.link.fileno()], [], [], max(0.0, timeout_s))
        return self.link.receive() if readable else []


def gather(fc: str, mocap: str | None, *, rate_hz: float, window_s: float = 2.0,
           param_names: list[str] | None = None, target_body: int | None = None) -> Facts:
    """Measure the facts (see the module docstring). `mocap`: HOST:PORT to receive mocap
    datagrams on, or None for VISION_POSITION_ESTIMATE / ATT_POS_MOCAP on the FC link.
    `param_names`: the parameters to read (PARAM_REQUEST_READ by name); None: none.
    `target_body`: a deck's mocap body to measure too (None: none). A link
    or mocap port that cannot be opened is a fact too (`link_error`, `mocap_error`)."""
    facts = Facts(link=fc, mocap_source=mocap or "the MAVLink link (VISION_POSITION_ESTIMATE)", window_s=window_s,
                  target_body=target_body)
    try:
        s = _Session(fc, mocap, target_body)
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        try:  # which of the two failed
            open_endpoint(parse_connection(fc)).close()
        except (OSError, ValueError):
            facts.link_error = reason
            return facts
        facts.mocap_error = reason
        return facts
    try:
        _measure(s, facts, rate_hz, window_s, param_names or [])
    finally:
        s.close()
    return facts


def _measure(s: _Session, facts: Facts, rate_hz: float, window_s: float, param_names: list[str]) -> None:
    attitude: list[tuple[float, float]] = []  # (sample time s, arrival s)
    ages: list[float] = []
    target_ages: list[float] = []
    params: dict[str, tuple[int | float, int]] = {}
    timesync: list[tuple[float, float]] = []  # (round trip s, offset s)
    last_beat = last_sync = -1.0
    measuring = False  # attitude is recorded once the requested rate is in force

    def handle(msg) -> None:
        if msg.get_srcSystem() != FC_SYSID or msg.get_srcComponent() != FC_COMPID:
            if msg.get_type() in MOCAP_MESSAGES and s.mocap.sock is None:
                s.mocap.accept_mavlink(msg)
            return
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            facts.heartbeat, facts.autopilot = True, msg.autopilot
            facts.armed = bool(msg.base_mode & mavcommon.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "ATTITUDE":
            t, arrival = msg.time_boot_ms * 1e-3, msg._timestamp
            s.mocap.poll()
            s.mocap.note_attitude(t, arrival)
            if measuring:
                attitude.append((t, arrival))
                if s.mocap.newest is not None:
                    ages.append(s.mocap.age(t))
                if s.mocap.target is not None and s.mocap.target.newest is not None:
                    target_ages.append(s.mocap.target.age_on(s.mocap.clock, t))
        elif kind == "AUTOPILOT_VERSION":
            v = msg.flight_sw_version
            facts.px4_release = (v >> 24 & 0xFF, v >> 16 & 0xFF, v >> 8 & 0xFF)
        elif kind == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            params[name.rstrip("\x00")] = (_param_value(msg.param_value, msg.param_type), msg.param_type)
        elif kind == "TIMESYNC" and msg.tc1 != 0:
            now_ns = time.time_ns()
            rtt = (now_ns - msg.ts1) * 1e-9
            if 0 <= rtt < 5.0:
                timesync.append((rtt, (msg.tc1 - (msg.ts1 + (now_ns - msg.ts1) / 2)) * 1e-9))
        elif kind in MOCAP_MESSAGES and s.mocap.sock is None:
            s.mocap.accept_mavlink(msg)

    def pump(seconds: float) -> None:
        nonlocal last_beat, last_sync
        end = time.monotonic() + seconds
        while (now := time.monotonic()) < end:
            if now - last_beat >= 0.5:
                s.heartbeat()
                last_beat = now
            if measuring and now - last_sync >= TIMESYNC_PERIOD_S:
                s.send(s.mav.timesync_encode(0, time.time_ns()))
                last_sync = now
            for msg in s.receive(min(0.02, end - now)):
                handle(msg)

    # 1. the link: a heartbeat from the flight controller
    deadline = time.monotonic() + HEARTBEAT_WAIT_S
    while not facts.heartbeat and time.monotonic() < deadline:
        pump(0.05)
    if not facts.heartbeat:
        return
    # 2. ask for what is measured, let the new rate take effect, then watch
    s.command(mavcommon.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_ID_ATTITUDE, round(1e6 / rate_hz))
    s.command(mavcommon.MAV_CMD_REQUEST_MESSAGE, MSG_ID_AUTOPILOT_VERSION)
    for name in param_names:
        s.read_param(name)
    pump(SETTLE_S)
    measuring = True
    rx0 = s.mocap.stats.rx
    target_rx0 = s.mocap.target.stats.rx if s.mocap.target is not None else 0
    window_start = time.monotonic()
    pump(window_s / 2)
    if facts.px4_release is None:
        s.command(mavcommon.MAV_CMD_REQUEST_MESSAGE, MSG_ID_AUTOPILOT_VERSION)  # UDP may lose one
    for name in param_names:
        if name not in params:
            s.read_param(name)
    pump(window_start + window_s - time.monotonic())
    s.mocap.poll()
    facts.window_s = time.monotonic() - window_start
    facts.mocap_rate_hz = (s.mocap.stats.rx - rx0) / facts.window_s
    if s.mocap.target is not None:
        facts.target_rate_hz = (s.mocap.target.stats.rx - target_rx0) / facts.window_s
    measuring = False
    # 3. parameters that did not answer: once more
    for _ in range(PARAM_RETRIES):
        missing = [name for name in param_names if name not in params]
        if not missing:
            break
        for name in missing:
            s.read_param(name)
        pump(PARAM_RETRY_WAIT_S)
    if param_names:
        facts.params = params
        answered = sum(name in params for name in param_names)
        facts.params_note = f"{answered} of {len(param_names)} read by name"
    # 4. what the samples say
    attitude_facts(facts, attitude, None if timesync else "attitude")
    if timesync:
        rtt, offset = min(timesync)
        facts.timesync_rtt_ms, facts.clock_offset_ms = 1e3 * rtt, 1e3 * offset
        facts.clock_offset_source = f"TIMESYNC, best of {len(timesync)}"
    if ages:
        facts.mocap_age_ms = float(1e3 * np.percentile(ages, 95))
    if target_ages:
        facts.target_age_ms = float(1e3 * np.percentile(target_ages, 95))
