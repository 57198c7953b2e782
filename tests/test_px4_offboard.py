"""PX4's offboard direct-actuator path as the SITL emulates it (sitl.flight_controller.offboard),
and the companion's DDS link keeping PX4's rules (companion.links.fc.dds)."""

import math
import time

import numpy as np

from firmware_bridge.protocol import BridgeState
from sitl.flight_controller.offboard import DirectActuatorOffboard, OutputRange

DIRECT = {"direct_actuator": True}
UNI = OutputRange(n_motors=6, pwm_min_us=1100, pwm_max_us=1900, disarmed_us=1000, reversible=False)
REV = OutputRange(n_motors=6, pwm_min_us=1000, pwm_max_us=2000, disarmed_us=1500, reversible=True)


def flying(outputs=UNI, t0=0.0):
    """Heartbeat for 1 s, armed, OFFBOARD selected at t0 + 1."""
    ob = DirectActuatorOffboard(outputs, loss_timeout_s=1.0, lead_s=1.0)
    for k in range(11):
        ob.offboard_control_mode(DIRECT, t0 + 0.1 * k)
    ob.set_armed(True, t0 + 1.0)
    assert ob.may_enter(t0 + 1.0)
    ob.set_companion_mode(True, t0 + 1.0)
    return ob


def test_offboard_needs_a_second_of_heartbeat_and_the_direct_flag_first():
    ob = DirectActuatorOffboard(UNI)
    ob.offboard_control_mode(DIRECT, 0.0)
    ob.offboard_control_mode(DIRECT, 0.5)
    assert not ob.may_enter(0.5)
    ob.offboard_control_mode(DIRECT, 1.0)
    assert ob.may_enter(1.0)
    # a gap longer than COM_OF_LOSS_T restarts the lead-in
    ob.offboard_control_mode(DIRECT, 2.5)
    assert not ob.may_enter(2.5)
    # another mode's flag first: not a direct-actuator heartbeat
    other = DirectActuatorOffboard(UNI)
    for k in range(20):
        other.offboard_control_mode({"position": True, "direct_actuator": True}, 0.1 * k)
    assert not other.may_enter(2.0) and other.counters.other_modes == 20


def test_unidirectional_mapping_nan_and_negative_are_off():
    ob = flying(UNI)
    assert ob.actuator_motors([0.0, 0.5, 1.0, math.nan, -0.5, 0.25] + [math.nan] * 6, 0, 1.01)
    pwm = ob.outputs(1.01)
    np.testing.assert_allclose(pwm, [1100, 1500, 1900, 1000, 1000, 1300])


def test_reversible_mapping_is_linear_over_the_range():
    ob = flying(REV)
    assert ob.actuator_motors([-1.0, 0.0, 1.0, 0.5, -0.5, math.nan], 0b111111, 1.01)
    np.testing.assert_allclose(ob.outputs(1.01), [1000, 1500, 2000, 1750, 1250, 1500])
    assert ob.counters.reversible_mismatch == 0
    ob.actuator_motors([0.0] * 6, 0, 1.02)
    assert ob.counters.reversible_mismatch == 1  # flags disagreeing with CA_R_REV are counted


def test_out_of_range_values_are_clamped_as_px4_does_and_short_samples_dropped():
    ob = flying(UNI)
    ob.actuator_motors([0.5] * 6, 0, 1.01)
    assert not ob.actuator_motors([0.5] * 3, 0, 1.02)  # fewer controls than motors: dropped
    assert ob.counters.rejected == 1
    np.testing.assert_allclose(ob.outputs(1.02), [1500] * 6)
    assert ob.actuator_motors([5.0, -5.0, 1.5, 0.2, 0.2, 0.2], 0, 1.03)  # PX4 trusts its bus: clamped
    assert ob.counters.out_of_range == 1
    np.testing.assert_allclose(ob.outputs(1.03), [1900, 1000, 1900, 1260, 1260, 1260])


def test_a_stalled_motor_stream_with_a_live_heartbeat_holds_the_last_command():
    """PX4 has no staleness timeout on actuator_motors: only the heartbeat ends companion control."""
    ob = flying(UNI)
    ob.actuator_motors([0.5] * 6, 0, 1.01)
    for k in range(1, 30):
        ob.offboard_control_mode(DIRECT, 1.0 + 0.1 * k)
    assert ob.state(3.9) is BridgeState.COMPANION_CONTROL
    np.testing.assert_allclose(ob.outputs(3.9), [1500] * 6)
    # heartbeat gone: after COM_OF_LOSS_T the autopilot's own controller takes over
    assert ob.state(4.85) is BridgeState.COMPANION_CONTROL
    assert ob.state(4.95) is BridgeState.HANDED_BACK_STALE and ob.outputs(4.95) is None
    assert ob.handback_detail(4.95)["stale_handbacks"] == 1


def test_disarmed_outputs_are_the_disarmed_pulse():
    ob = DirectActuatorOffboard(REV)
    np.testing.assert_allclose(ob.outputs(0.0), [1500] * 6)


def test_the_companion_link_streams_the_heartbeat_only_with_its_ticks_once_it_commands():
    """Before the first motor command the link keeps OffboardControlMode alive on its own; after
    it, only a tick sends it, so a stalled tick stops both streams together."""
    from companion.config.vehicle import load_vehicle
    from companion.links.dds import px4_msgs as msgs
    from companion.links.fc.dds import DdsFcLink
    from companion.links.dds.participant import Inbox, participant

    domain = 231
    vehicle = load_vehicle("hex550")
    link = DdsFcLink(domain, vehicle, "1.16")
    inbox = Inbox(participant(domain))
    modes, motors = [], []
    inbox.subscribe("rt/fmu/in/offboard_control_mode", msgs.OffboardControlMode, lambda s, t: modes.append(s))
    inbox.subscribe("rt/fmu/in/actuator_motors", msgs.ActuatorMotors, lambda s, t: motors.append(s))

    def keep(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            link.keepalive()
            time.sleep(0.01)
            inbox.drain()

    keep(1.5)  # discovery, then about 10 Hz
    assert len(modes) >= 3 and all(m.direct_actuator and not m.position for m in modes)
    link._offboard = True  # as after a VehicleStatus saying armed in OFFBOARD
    link.send_motors(np.full(6, 1500.0), 123_000, recovery=False)
    before = len(modes)
    keep(0.6)
    assert len(motors) == 1 and motors[0].timestamp_sample == 123_000
    assert len(modes) == before + 1  # the tick's own, then nothing while no tick comes
    assert all(math.isnan(c) for c in motors[0].control[6:]) and motors[0].reversible_flags == (0b111111 if vehicle.esc.reversible else 0)
    link.close()
    inbox.close()
