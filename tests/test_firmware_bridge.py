"""MotorBridge behaviour, driven through real MAVLink 2 framing.

Every command is built with the typed helper, sent by the companion's MAVLink object
to bytes, parsed by the flight controller's MAVLink object, and only then handed to the
bridge, as the SITL flight controller does. Times are explicit (`now_s`), so every test
is deterministic.
"""

from __future__ import annotations

import io
import math
from dataclasses import fields

import numpy as np
import pytest

from firmware_bridge.bridge import BridgeConfig, MotorBridge
from firmware_bridge.protocol import (
    AGE_NONE_MS,
    MSG_ID_MOTOR_COMMAND,
    BridgeState,
    BridgeStatus,
    MotorCommand,
    MotorCommandFlags,
    make_mavlink,
    pwm_from_setpoint,
)

FC_SYS, FC_COMP = 1, 1
COMPANION_SYS, COMPANION_COMP = 1, 191
QUAD = BridgeConfig(n_motors=4, pwm_min_us=1000, pwm_max_us=2000, reversible=False)
QUAD_3D = BridgeConfig(n_motors=4, pwm_min_us=1000, pwm_max_us=2000, reversible=True)
HOVER = [0.4, 0.4, 0.4, 0.4]
COUNTER_NAMES = ("accepted", "rejected_wrong_target", "rejected_malformed", "rejected_nonfinite",
                 "rejected_not_armed", "rejected_not_in_mode", "rejected_out_of_order", "clamped",
                 "stale_handbacks")


class Link:
    """Companion -> flight controller over bytes: pack, then parse, then dispatch by message id."""

    def __init__(self, bridge: MotorBridge) -> None:
        self.bridge = bridge
        self._sink = io.BytesIO()
        self.companion = make_mavlink(self._sink, srcSystem=COMPANION_SYS, srcComponent=COMPANION_COMP)
        self.fc = make_mavlink(srcSystem=FC_SYS, srcComponent=FC_COMP)
        self._seq = 0

    def frame(self, cmd: MotorCommand) -> bytes:
        """`cmd` sent by the companion: the bytes on the wire."""
        self.companion.send(cmd.encode(self.companion))
        data = self._sink.getvalue()
        self._sink.seek(0)
        self._sink.truncate()
        return data

    def receive(self, data: bytes, now_s: float) -> list[bool]:
        """Parse `data` at the FC and hand each MOTOR_COMMAND to the bridge; the acceptances."""
        return [self.bridge.handle_message(m, now_s) for m in (self.fc.parse_buffer(data) or [])
                if m.get_msgId() == MSG_ID_MOTOR_COMMAND]

    def command(self, setpoint: list[float], now_s: float, *, pwm: list[int] | None = None,
                seq: int | None = None, flags: int = 0, target_system: int = FC_SYS,
                target_component: int = FC_COMP, time_usec: int | None = None) -> bool:
        """Send one command (seq auto-incremented unless given) and return whether it was accepted."""
        if seq is None:
            self._seq += 1
            seq = self._seq
        cmd = MotorCommand.build(target_system=target_system, target_component=target_component, seq=seq,
                                 time_usec=round(now_s * 1e6) if time_usec is None else time_usec,
                                 setpoint=setpoint, pwm=pwm, flags=flags)
        (accepted,) = self.receive(self.frame(cmd), now_s)
        return accepted

    def raw(self, now_s: float, *, setpoint: list[float], pwm: list[int], count: int, seq: int,
            flags: int = 0) -> bool:
        """Send a MOTOR_COMMAND with explicit 12-channel arrays (for malformed commands)."""
        msg = self.companion.motor_command_encode(FC_SYS, FC_COMP, seq, 0, setpoint, pwm, count, flags)
        self.companion.send(msg)
        data = self._sink.getvalue()
        self._sink.seek(0)
        self._sink.truncate()
        (accepted,) = self.receive(data, now_s)
        return accepted


def counters(status: BridgeStatus) -> dict[str, int]:
    return {name: getattr(status, name) for name in COUNTER_NAMES}


def only(**nonzero: int) -> dict[str, int]:
    """All counters zero except the given ones."""
    return {name: nonzero.get(name, 0) for name in COUNTER_NAMES}


def engaged(config: BridgeConfig = QUAD, now_s: float = 0.0) -> Link:
    """A link to a bridge that is armed with companion control selected at `now_s`."""
    link = Link(MotorBridge(config))
    link.bridge.set_armed(True, now_s)
    link.bridge.set_companion_mode(True, now_s)
    return link


# -- accepting only when armed and in companion control -----------------------------


def test_disarmed_rejects_and_outputs_the_disarmed_pulse():
    link = Link(MotorBridge(QUAD))
    assert not link.command(HOVER, 0.0)
    link.bridge.set_companion_mode(True, 0.01)
    assert not link.command(HOVER, 0.02)
    st = link.bridge.status(0.03)
    assert st.state is BridgeState.DISARMED and not st.armed and st.companion_mode
    assert counters(st) == only(rejected_not_armed=2)
    np.testing.assert_array_equal(link.bridge.outputs(0.03), [1000.0] * 4)
    np.testing.assert_array_equal(st.applied_pwm, [1000] * 4 + [0] * 8)
    assert np.all(np.isnan(st.applied_setpoint))


def test_armed_without_companion_mode_rejects_and_leaves_the_fc_in_control():
    link = Link(MotorBridge(QUAD))
    link.bridge.set_armed(True, 0.0)
    assert not link.command(HOVER, 0.01)
    assert link.bridge.outputs(0.01) is None
    st = link.bridge.status(0.01)
    assert st.state is BridgeState.ARMED_FC_CONTROL
    assert counters(st) == only(rejected_not_in_mode=1)
    np.testing.assert_array_equal(st.applied_pwm, [0] * 12)


@pytest.mark.parametrize("arm_first", [True, False])
def test_armed_and_in_mode_accepts_and_applies(arm_first: bool):
    link = Link(MotorBridge(QUAD))
    if arm_first:
        link.bridge.set_armed(True, 0.0)
        link.bridge.set_companion_mode(True, 0.0)
    else:
        link.bridge.set_companion_mode(True, 0.0)
        link.bridge.set_armed(True, 0.0)
    # Selected, but no command yet: the FC keeps control.
    assert link.bridge.state(0.005) is BridgeState.ARMED_FC_CONTROL
    assert link.bridge.outputs(0.005) is None
    assert link.command([0.25, 0.5, 0.75, 1.0], 0.01)
    np.testing.assert_array_equal(link.bridge.outputs(0.01), [1250.0, 1500.0, 1750.0, 2000.0])
    st = link.bridge.status(0.01)
    assert st.state is BridgeState.COMPANION_CONTROL
    assert counters(st) == only(accepted=1)


# -- content checks ------------------------------------------------------------------


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_setpoint_on_a_used_channel_is_rejected_and_counted(bad: float):
    link = engaged()
    assert link.command(HOVER, 0.01)
    assert not link.command([0.5, bad, 0.5, 0.5], 0.02)
    # ... also when the channel's PWM is given: the setpoint must still be finite.
    assert not link.command([0.5, 0.5, 0.5, bad], 0.03, pwm=[1500, 1500, 1500, 1500])
    np.testing.assert_array_equal(link.bridge.outputs(0.03), [1400.0] * 4)  # still the last good one
    assert counters(link.bridge.status(0.03)) == only(accepted=1, rejected_nonfinite=2)


def test_nonfinite_is_counted_even_when_disarmed():
    link = Link(MotorBridge(QUAD))
    assert not link.command([math.nan] * 4, 0.0)
    assert counters(link.bridge.status(0.0)) == only(rejected_nonfinite=1)


def test_malformed_commands_are_rejected():
    link = engaged()
    assert not link.command([0.4, 0.4, 0.4], 0.01)  # count 3 on a 4-motor bridge
    assert not link.command([0.4] * 5, 0.02)  # count 5
    assert not link.command(HOVER, 0.03, flags=0x8000)  # undefined flag bit
    nan8 = [math.nan] * 8
    assert not link.raw(0.04, setpoint=HOVER + [0.4] + nan8[1:], pwm=[0] * 12, count=4, seq=100)
    assert not link.raw(0.05, setpoint=HOVER + nan8, pwm=[0] * 4 + [1500] + [0] * 7, count=4, seq=101)
    assert link.raw(0.06, setpoint=HOVER + nan8, pwm=[0] * 12, count=4, seq=102)
    assert counters(link.bridge.status(0.06)) == only(accepted=1, rejected_malformed=5)


def test_commands_for_another_vehicle_or_broadcast_are_rejected():
    link = engaged()
    assert not link.command(HOVER, 0.01, target_system=2)
    assert not link.command(HOVER, 0.02, target_component=0)
    assert not link.command(HOVER, 0.03, target_system=0)
    assert link.bridge.outputs(0.03) is None
    assert counters(link.bridge.status(0.03)) == only(rejected_wrong_target=3)


def test_seq_must_increase():
    link = engaged()
    assert link.command([0.1] * 4, 0.01, seq=5)
    assert not link.command([0.9] * 4, 0.02, seq=5)  # repeated
    assert not link.command([0.9] * 4, 0.03, seq=4)  # older
    np.testing.assert_array_equal(link.bridge.outputs(0.03), [1100.0] * 4)
    assert link.command([0.2] * 4, 0.04, seq=9)  # gaps are fine
    np.testing.assert_array_equal(link.bridge.outputs(0.04), [1200.0] * 4)
    st = link.bridge.status(0.04)
    assert st.last_seq == 9
    assert counters(st) == only(accepted=2, rejected_out_of_order=2)


# -- PWM: given, derived, clamped ----------------------------------------------------


def test_out_of_limit_pwm_is_clamped_and_counted():
    link = engaged()
    assert link.command(HOVER, 0.01, pwm=[900, 2100, 1500, 2000])
    np.testing.assert_array_equal(link.bridge.outputs(0.01), [1000.0, 2000.0, 1500.0, 2000.0])
    st = link.bridge.status(0.01)
    assert st.clamped == 2
    np.testing.assert_array_equal(st.applied_pwm[:4], [1000, 2000, 1500, 2000])
    np.testing.assert_array_equal(st.applied_setpoint[:4], np.float32([0.0, 1.0, 0.5, 1.0]))


def test_pwm_overrides_setpoint_per_channel():
    link = engaged()
    assert link.command([0.1, 0.2, 0.3, 0.4], 0.01, pwm=[1600, 0, 1800, 0])
    np.testing.assert_array_equal(link.bridge.outputs(0.01), [1600.0, 1200.0, 1800.0, 1400.0])


def test_unidirectional_setpoint_mapping_clamps_outside_zero_one():
    link = engaged(QUAD)
    assert link.command([0.0, 0.2504, -0.5, 1.5], 0.01)
    np.testing.assert_array_equal(link.bridge.outputs(0.01), [1000.0, 1250.0, 1000.0, 2000.0])
    assert link.bridge.status(0.01).clamped == 2


def test_reversible_setpoint_mapping_is_centred():
    link = engaged(QUAD_3D)
    assert link.command([-1.0, 0.0, 0.5, 1.0], 0.01)
    np.testing.assert_array_equal(link.bridge.outputs(0.01), [1000.0, 1500.0, 1750.0, 2000.0])
    st = link.bridge.status(0.01)
    assert st.clamped == 0
    np.testing.assert_array_equal(st.applied_setpoint[:4], np.float32([-1.0, 0.0, 0.5, 1.0]))


def test_reversible_disarmed_default_is_the_centre():
    link = Link(MotorBridge(QUAD_3D))
    np.testing.assert_array_equal(link.bridge.outputs(0.0), [1500.0] * 4)
    assert link.bridge.status(0.0).disarmed_pwm_us == 1500


# -- staleness and handback ----------------------------------------------------------


@pytest.mark.parametrize("timeout_s", [0.1, 0.25])
def test_stale_stream_hands_back_within_the_timeout(timeout_s: float):
    cfg = BridgeConfig(n_motors=4, pwm_min_us=1000, pwm_max_us=2000, reversible=False,
                       stale_timeout_s=timeout_s)
    link = engaged(cfg, now_s=1.0)
    assert link.command(HOVER, 1.0)
    # Exactly the timeout old: still applied. One microsecond later: handed back.
    np.testing.assert_array_equal(link.bridge.outputs(1.0 + timeout_s), [1400.0] * 4)
    assert link.bridge.outputs(1.0 + timeout_s + 1e-6) is None
    st = link.bridge.status(1.0 + timeout_s + 0.002)
    assert st.state is BridgeState.HANDED_BACK_STALE
    assert st.stale_handbacks == 1
    assert st.stale_timeout_ms == round(timeout_s * 1000)
    assert st.last_command_age_ms == round(timeout_s * 1000) + 2
    np.testing.assert_array_equal(st.applied_pwm, [0] * 12)
    # Polling again does not count again.
    link.bridge.outputs(5.0)
    assert link.bridge.status(5.0).stale_handbacks == 1


def test_a_late_command_is_refused_even_without_polling_in_between():
    link = engaged(now_s=1.0)
    assert link.command(HOVER, 1.0)
    assert not link.command(HOVER, 1.3)  # nothing observed the gap, the command still finds it
    st = link.bridge.status(1.3)
    assert st.state is BridgeState.HANDED_BACK_STALE
    assert counters(st) == only(accepted=1, stale_handbacks=1, rejected_not_in_mode=1)
    assert st.last_seq == 1  # the refused command is not recorded


def test_no_resume_until_companion_mode_is_reselected():
    link = engaged(now_s=1.0)
    assert link.command(HOVER, 1.0)
    assert link.bridge.outputs(1.2) is None
    # The link comes back and streams at 200 Hz: every command is refused.
    for k in range(20):
        assert not link.command(HOVER, 1.2 + 0.005 * k)
    assert link.bridge.outputs(1.3) is None
    assert link.bridge.state(1.3) is BridgeState.HANDED_BACK_STALE
    # The operator re-selects companion control: a new session; the first command takes control.
    link.bridge.set_companion_mode(False, 1.31)
    assert link.bridge.state(1.31) is BridgeState.ARMED_FC_CONTROL
    link.bridge.set_companion_mode(True, 1.32)
    assert link.bridge.state(1.32) is BridgeState.ARMED_FC_CONTROL
    assert link.command([0.6] * 4, 1.33, seq=1)  # seq ordering restarts with the session
    np.testing.assert_array_equal(link.bridge.outputs(1.33), [1600.0] * 4)
    st = link.bridge.status(1.33)
    assert st.state is BridgeState.COMPANION_CONTROL
    assert counters(st) == only(accepted=2, stale_handbacks=1, rejected_not_in_mode=20)


def test_flapping_link_never_toggles_control():
    link = engaged()
    now, states = 0.0, []
    for _ in range(5):
        for _ in range(10):  # 50 ms of commands at 200 Hz ...
            link.command(HOVER, now)
            states.append(link.bridge.state(now))
            now += 0.005
        now += 0.15  # ... then 150 ms of silence
        states.append(link.bridge.state(now))
    first_handback = states.index(BridgeState.HANDED_BACK_STALE)
    assert set(states[:first_handback]) == {BridgeState.COMPANION_CONTROL}
    assert set(states[first_handback:]) == {BridgeState.HANDED_BACK_STALE}
    assert link.bridge.status(now).stale_handbacks == 1


def test_no_first_command_after_mode_entry_hands_back():
    link = engaged(now_s=2.0)
    assert link.bridge.state(2.1) is BridgeState.ARMED_FC_CONTROL
    assert link.bridge.state(2.100001) is BridgeState.HANDED_BACK_STALE
    assert not link.command(HOVER, 2.2)
    assert counters(link.bridge.status(2.2)) == only(stale_handbacks=1, rejected_not_in_mode=1)


def test_rearming_starts_a_new_session():
    link = engaged()
    assert link.command(HOVER, 0.01)
    assert link.bridge.outputs(0.5) is None  # handed back
    link.bridge.set_armed(False, 0.6)
    link.bridge.set_armed(True, 0.7)  # companion mode is still selected
    assert link.command(HOVER, 0.71, seq=1)
    assert link.bridge.state(0.71) is BridgeState.COMPANION_CONTROL


# -- disarming -----------------------------------------------------------------------


def test_disarming_clears_the_command_state():
    link = engaged()
    assert link.command(HOVER, 0.01, seq=40, flags=MotorCommandFlags.FAILURE_RECOVERY)
    link.bridge.set_armed(False, 0.02)
    np.testing.assert_array_equal(link.bridge.outputs(0.02), [1000.0] * 4)
    st = link.bridge.status(0.02)
    assert st.state is BridgeState.DISARMED
    assert (st.last_seq, st.last_command_time_usec, st.last_command_age_ms, st.last_command_flags) == \
        (0, 0, AGE_NONE_MS, 0)
    assert counters(st) == only(accepted=1)  # counters are kept
    # Re-armed with the mode still selected: the FC keeps control until a new command arrives.
    link.bridge.set_armed(True, 0.03)
    assert link.bridge.outputs(0.03) is None
    assert link.command(HOVER, 0.04, seq=40)  # seq 40 is new in the new session


# -- status --------------------------------------------------------------------------


def assert_same_status(a: BridgeStatus, b: BridgeStatus) -> None:
    for f in fields(BridgeStatus):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype, f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert type(x) is type(y) and x == y, f.name


def test_status_round_trips_through_pack_and_parse():
    link = engaged(QUAD_3D, now_s=10.0)
    link.command([0.1, -0.2, 0.3, 0.0], 10.001, pwm=[0, 0, 0, 2400], time_usec=123_456_789_012,
                 flags=MotorCommandFlags.FAILURE_RECOVERY)
    link.command([0.1, 0.1, 0.1, 0.1], 10.002, seq=1)  # out of order
    link.command([math.inf, 0.1, 0.1, 0.1], 10.003)  # non-finite
    link.command(HOVER, 10.004, target_system=7)  # wrong target
    status = link.bridge.status(10.0425)
    expected = {
        "time_usec": 10_042_500, "state": BridgeState.COMPANION_CONTROL, "armed": True, "companion_mode": True,
        "last_seq": 1, "last_command_time_usec": 123_456_789_012, "last_command_age_ms": 41,
        "last_command_flags": 1, "stale_timeout_ms": 100, "n_motors": 4, "reversible": True,
        "pwm_min_us": 1000, "pwm_max_us": 2000, "disarmed_pwm_us": 1500,
        **only(accepted=1, rejected_out_of_order=1, rejected_nonfinite=1, rejected_wrong_target=1, clamped=1),
    }
    assert {k: getattr(status, k) for k in expected} == expected
    np.testing.assert_array_equal(status.applied_pwm, [1550, 1400, 1650, 2000] + [0] * 8)
    np.testing.assert_array_equal(status.applied_setpoint[:4], np.float32([0.1, -0.2, 0.3, 1.0]))
    assert np.all(np.isnan(status.applied_setpoint[4:]))

    fc_mav = make_mavlink(srcSystem=FC_SYS, srcComponent=FC_COMP)
    companion_mav = make_mavlink(srcSystem=COMPANION_SYS, srcComponent=COMPANION_COMP)
    (msg,) = companion_mav.parse_buffer(link.bridge.status_message(fc_mav, 10.0425).pack(fc_mav))
    assert msg.get_type() == "BRIDGE_STATUS"
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == (FC_SYS, FC_COMP)
    assert_same_status(BridgeStatus.from_message(msg), status)


def test_status_counters_and_age_saturate_to_the_wire_range():
    link = engaged()
    assert link.command(HOVER, 0.0)
    link.bridge._counters.rejected_not_armed = 2**40  # as after a very long uptime
    st = link.bridge.status(5.0e6)  # ~58 days after the last command
    assert st.rejected_not_armed == 0xFFFF_FFFF
    assert st.last_command_age_ms == 0xFFFF_FFFE  # UINT32_MAX itself means "none"
    mav = make_mavlink(srcSystem=FC_SYS, srcComponent=FC_COMP)
    (msg,) = make_mavlink(srcSystem=2, srcComponent=1).parse_buffer(st.encode(mav).pack(mav))
    assert_same_status(BridgeStatus.from_message(msg), st)


# -- framing -------------------------------------------------------------------------


def test_corrupted_frames_never_reach_the_bridge():
    link = engaged()
    good = link.frame(MotorCommand.build(target_system=FC_SYS, target_component=FC_COMP, seq=1, time_usec=7,
                                         setpoint=HOVER, pwm=[1400, 1500, 1600, 1700]))
    assert good[0] == 0xFD  # MAVLink 2
    # Every payload or checksum byte flipped: pymavlink's CRC turns the frame into BAD_DATA,
    # and the intact frame behind it still parses.
    for i in range(10, len(good)):
        bad = bytearray(good)
        bad[i] ^= 0xFF
        parsed = make_mavlink(srcSystem=FC_SYS, srcComponent=FC_COMP).parse_buffer(bytes(bad) + good)
        assert [m.get_type() for m in parsed] == ["BAD_DATA", "MOTOR_COMMAND"], i
        assert "CRC" in parsed[0].reason
    # Any byte flipped: whatever comes out, no MOTOR_COMMAND with altered content reaches the bridge.
    for i in range(len(good)):
        bad = bytearray(good)
        bad[i] ^= 0xFF
        bridge = engaged().bridge
        fc = make_mavlink(srcSystem=FC_SYS, srcComponent=FC_COMP)
        for m in fc.parse_buffer(bytes(bad)) or []:
            if m.get_msgId() == MSG_ID_MOTOR_COMMAND:
                bridge.handle_message(m, 0.01)
        assert counters(bridge.status(0.01)) == only(), i
        assert bridge.outputs(0.01) is None, i


def test_handle_message_refuses_other_messages():
    link = engaged()
    good = link.frame(MotorCommand.build(target_system=FC_SYS, target_component=FC_COMP, seq=1, time_usec=7,
                                         setpoint=HOVER))
    bad = bytearray(good)
    bad[20] ^= 0x01
    (bad_data,) = link.fc.parse_buffer(bytes(bad))
    heartbeat = link.companion.heartbeat_encode(18, 8, 0, 0, 0)
    for msg in (bad_data, heartbeat):
        with pytest.raises(ValueError, match="MOTOR_COMMAND"):
            link.bridge.handle_message(msg, 0.01)
    assert counters(link.bridge.status(0.01)) == only()


def test_command_fields_survive_framing():
    link = engaged()
    cmd = MotorCommand.build(target_system=FC_SYS, target_component=FC_COMP, seq=4_000_000_000,
                             time_usec=2**63 + 5, setpoint=[0.1, -0.3, 1 / 3, 0.7], pwm=[0, 1234, 0, 1999],
                             flags=MotorCommandFlags.FAILURE_RECOVERY)
    (msg,) = link.fc.parse_buffer(link.frame(cmd))
    got = MotorCommand.from_message(msg)
    for name in ("target_system", "target_component", "seq", "time_usec", "count", "flags"):
        assert getattr(got, name) == getattr(cmd, name), name
    np.testing.assert_array_equal(got.setpoint, cmd.setpoint)
    np.testing.assert_array_equal(got.pwm, cmd.pwm)
    assert got.setpoint.dtype == np.float32 and got.pwm.dtype == np.uint16


# -- inputs and configuration --------------------------------------------------------


def test_time_must_not_go_backwards():
    bridge = MotorBridge(QUAD)
    bridge.set_armed(True, 1.0)
    with pytest.raises(ValueError, match="backwards"):
        bridge.outputs(0.999)
    for bad in (math.nan, -1.0):
        with pytest.raises(ValueError, match="now_s"):
            bridge.status(bad)


@pytest.mark.parametrize("changes, match", [
    ({"n_motors": 0}, "n_motors"),
    ({"n_motors": 13}, "n_motors"),
    ({"pwm_min_us": 1000.5}, "pwm_min_us"),
    ({"pwm_max_us": 1000}, "must exceed"),
    ({"stale_timeout_s": 0.0}, "stale_timeout_s"),
    ({"stale_timeout_s": math.inf}, "stale_timeout_s"),
    ({"pwm_min_us": 900}, "unidirectional ESC exceeds"),  # default disarmed 1000 would spin it
    ({"disarmed_pwm_us": 1100}, "unidirectional ESC exceeds"),
    ({"reversible": True, "disarmed_pwm_us": 900}, "reversible ESC"),
    ({"system_id": 0}, "system_id"),
])
def test_invalid_configurations_are_refused(changes: dict, match: str):
    args = {"n_motors": 4, "pwm_min_us": 1000, "pwm_max_us": 2000, "reversible": False, **changes}
    with pytest.raises(ValueError, match=match):
        BridgeConfig(**args)


def test_configuration_defaults():
    assert QUAD.disarmed_us == 1000 and QUAD.stale_timeout_s == 0.1
    assert QUAD_3D.disarmed_us == 1500
    assert BridgeConfig(6, 1100, 1901, True).disarmed_us == 1500
    assert BridgeConfig(4, 900, 2100, False, disarmed_pwm_us=900).disarmed_us == 900


def test_build_refuses_what_the_wire_cannot_carry():
    base = {"target_system": 1, "target_component": 1, "seq": 1, "time_usec": 0}
    with pytest.raises(ValueError, match="1..12"):
        MotorCommand.build(**base, setpoint=[0.5] * 13)
    with pytest.raises(ValueError, match="pwm has"):
        MotorCommand.build(**base, setpoint=[0.5] * 4, pwm=[1500] * 3)
    with pytest.raises(ValueError, match="whole microseconds"):
        MotorCommand.build(**base, setpoint=[0.5] * 4, pwm=[1500.5] * 4)
    with pytest.raises(ValueError, match="seq"):
        MotorCommand.build(**{**base, "seq": 2**32}, setpoint=[0.5] * 4)


@pytest.mark.parametrize("reversible", [True, False])
def test_derived_pulses_equal_the_protocol_mapping_rounded_and_clamped(reversible):
    # the bridge maps setpoints with scalar arithmetic; it must agree with protocol.pwm_from_setpoint
    # to the microsecond, rounding half to even, on both sides of the limits
    rng = np.random.default_rng(7)
    lo, hi = 1100, 1941
    bridge = MotorBridge(BridgeConfig(n_motors=8, pwm_min_us=lo, pwm_max_us=hi, reversible=reversible))
    bridge.set_armed(True, 0.0)
    bridge.set_companion_mode(True, 0.0)
    for k in range(400):
        sp = rng.uniform(-1.2, 1.2, 8)
        if k % 2:  # land on half microseconds
            sp = (np.round(rng.uniform(lo, hi, 8)) + 0.5 - (0.5 * (lo + hi) if reversible else lo)) / (
                0.5 * (hi - lo) if reversible else hi - lo)
        cmd = MotorCommand.build(target_system=1, target_component=1, seq=k + 1, time_usec=k, setpoint=sp)
        assert bridge.handle_command(cmd, k * 1e-3)
        want = np.clip(np.rint(pwm_from_setpoint(cmd.setpoint[:8], lo, hi, reversible)), lo, hi)
        np.testing.assert_array_equal(bridge.outputs(k * 1e-3), want)
