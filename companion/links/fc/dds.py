"""The flight controller over PX4's uXRCE-DDS interface (`companion run --fc dds[:DOMAIN]`).

PX4 (v1.16+, stock) with its `uxrce_dds_client`, the Micro XRCE-DDS Agent on the companion,
and this link as a plain DDS participant (Cyclone DDS) on the agent's domain (docs/interfaces.md, "PX4 facts").

    in  (PX4 reads)   rt/fmu/in/offboard_control_mode    direct_actuator only, from the tick
                      rt/fmu/in/actuator_motors          only while PX4 reports OFFBOARD
                      rt/fmu/in/vehicle_command          arm, disarm, OFFBOARD (acks below)
                      rt/fmu/in/vehicle_visual_odometry  mocap, capture time in timestamp_sample
    out (PX4 writes)  rt/fmu/out/vehicle_attitude        the tick's sample (100 Hz at most)
                      rt/fmu/out/vehicle_status[_vN]     arming state, nav_state
                      rt/fmu/out/vehicle_command_ack[_vN]

Rules kept here, so the runtime needs no DDS knowledge:
- OffboardControlMode goes out at `KEEPALIVE_HZ` from the start (PX4 wants it for about a
  second before OFFBOARD: `prepare_companion_control` waits for that), then with the motor
  commands and only with them, once per `MODE_PERIOD_US` of the flight controller's clock
  (PX4 asks for more than 2 Hz; one DDS write per tick instead of two); `stop_motors` ends it for good, so PX4 leaves OFFBOARD after COM_OF_LOSS_T
  (PX4 judges offboard loss from this stream only: a motor stream that stalls with a live
  heartbeat would hold the last command, so both stop together).
- ActuatorMotors only while the last VehicleStatus said armed in OFFBOARD (outside it the
  command would fight PX4's allocator); the rest are counted in `motors_withheld`.
- Motor values: the tick's pulses (from the calibrated ESC map) -> normalized control with
  PX4's output mapping of the vehicle's range (`firmware_bridge.protocol.output_scale`:
  PWM_MAIN_MIN/MAX, reversible or not), so the ESC sees the pulse the calibration asked
  for; unused channels NaN (off); `reversible_flags` from the vehicle.
- Release: the link subscribes to the versioned status topic of every supported release;
  a PX4 that publishes another release's topic is refused by name.
- Clock: timestamps of PX4's out topics are taken as the flight controller's clock (with
  UXRCE_DDS_SYNCT = 1, the agent's); vision goes back on the same clock. Inbound
  keep-alives carry 0 ("stamp on receipt").

Samples arrive on Cyclone's listener threads; they are queued and handed to the runtime
on the event-loop thread (a pipe wakes the loop), or by `poll()` when busy-waiting.
"""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np

from companion.config.vehicle import Vehicle
from companion.links import px4_modes
from companion.links.dds import px4_msgs as msgs
from companion.links.dds.participant import QOS, QOS_QUEUE, Inbox, delete_participant, participant
from companion.links.fc.interface import FC_COMPID, OWN_COMPID, OWN_SYSID, FcEvents, FcLinkStats
from companion.models.rotation import euler_from_quat
from firmware_bridge.protocol import output_scale

from cyclonedds.core import Qos
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic

KEEPALIVE_HZ = 10.0  # OffboardControlMode while no tick sends it (PX4 needs > 2 Hz)
MODE_PERIOD_US = 50_000  # OffboardControlMode with the ticks: 20 Hz, on the tick's clock (the FC's)
OFFBOARD_LEAD_S = 1.0  # OffboardControlMode runs this long before the switch to OFFBOARD
LEAD_MARGIN_S = 0.2  # ... and this much more: the first samples after matching may still be lost
NAN = float("nan")

class DdsFcLink:
    def __init__(self, domain: int, vehicle: Vehicle, px4_release: str | None = None,
                 foreign_clock: bool = False) -> None:
        """PX4 on DDS `domain`, speaking release `px4_release` (default: the vehicle file's).
        `foreign_clock`: the ticks' times are not PX4's DDS clock (attitude from MAVLink, on
        PX4's boot clock: `companion.links.fc.split`): OffboardControlMode and ActuatorMotors
        then carry timestamp 0 (PX4 stamps them on receipt); ActuatorMotors.timestamp_sample,
        which PX4 only logs, keeps the tick's sample time."""
        self.release = msgs.release(px4_release or vehicle.px4_release)
        self.domain = domain
        self.conn = f"dds:{domain} (PX4 {self.release.name})"
        self._dp = participant(domain)
        esc = vehicle.esc
        # PX4's output range for the motors (PWM_MAIN_MIN/MAX, what `companion px4-params` writes):
        # normalized with it, the calibrated pulse is the pulse the ESC sees
        out = vehicle.px4.resolved(esc.reversible, esc.pwm_min_us, esc.pwm_max_us)
        self._n = vehicle.n_rotors
        self._offset, self._scale = output_scale(esc.reversible, out.pwm_min_us, out.pwm_max_us)
        self._target_system = out.sys_id
        self._reversible_flags = (1 << self._n) - 1 if esc.reversible else 0
        self._pad = [NAN] * (msgs.ACTUATOR_MOTORS_NUM_CONTROLS - self._n)
        r = self.release

        def writer(name: str, message: str, qos: Qos = QOS) -> DataWriter:
            return DataWriter(self._dp, Topic(self._dp, r.topic(name, "in"), r.types[message], qos=qos), qos=qos)

        self._w_mode = writer("offboard_control_mode", "OffboardControlMode")
        self._w_motors = writer("actuator_motors", "ActuatorMotors")
        self._w_command = writer("vehicle_command", "VehicleCommand", QOS_QUEUE)
        self._w_vision = writer("vehicle_visual_odometry", "VehicleOdometry")
        self._inbox = Inbox(self._dp)
        if not foreign_clock:  # (with attitude from MAVLink its samples would only be dropped)
            self._subscribe("vehicle_attitude", "VehicleAttitude", self._attitude)
        self._subscribe("vehicle_status", "VehicleStatus", self._status)
        self._subscribe("vehicle_command_ack", "VehicleCommandAck", self._ack)
        # the status topic of every other release, to name a mismatch
        others = {other.topic("vehicle_status", "out"): other for other in msgs.RELEASES.values()}
        for name, other in others.items():
            if name != r.topic("vehicle_status", "out"):
                self._inbox.subscribe(name, other.types["VehicleStatus"], self._mismatch(other.name, name))
        self._events: FcEvents | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._offboard = False  # the last VehicleStatus: armed in OFFBOARD
        self._last_mode_sent = -math.inf
        self._last_mode_tick_us: int | None = None  # FC time of the last tick that sent it
        self._stopped = False
        self._ticking = False  # a tick has sent a motor command: the keep-alive is the tick's from now on
        self._refused: str | None = None
        self._foreign_clock = foreign_clock
        self.counters = FcLinkStats()
        self.motors_withheld = 0  # motor commands not sent: PX4 was not (yet) reporting OFFBOARD

    def _subscribe(self, name: str, message: str, handler) -> None:
        # a busy-waiting tick wakes for the attitude sample; the rest is drained along. Every
        # attitude sample is a tick: queued (QOS_QUEUE), so two that arrive before a drain (a
        # loaded companion, a late burst) are both ticked, as MAVLink's socket queues them;
        # with KEEP_LAST(1) the first was overwritten, the ticks came 20-30 ms apart on the
        # sample clock and the stale-attitude watchdog stopped the flight (issue 29)
        attitude = name == "vehicle_attitude"
        self._inbox.subscribe(self.release.topic(name, "out"), self.release.types[message], handler,
                              QOS_QUEUE if attitude else QOS, wakes=attitude)

    # -- FcLink ---------------------------------------------------------------------------
    def start(self, loop: asyncio.AbstractEventLoop, events: FcEvents) -> None:
        self._loop, self._events = loop, events
        loop.add_reader(self._inbox.fileno(), self.poll)

    def poll(self, wait_s: float = 0.0) -> None:
        if wait_s > 0.0:
            self._inbox.wait(wait_s)
        self._inbox.drain()

    def stream_requests(self, period_s: float) -> list[tuple[int, tuple[float, ...], str]]:
        if period_s < 1.0 / px4_modes.DDS_OUT_TOPIC_MAX_HZ - 1e-9:
            raise ValueError(f"a control rate of {1 / period_s:.0f} Hz needs attitude faster than the "
                             f"{px4_modes.DDS_OUT_TOPIC_MAX_HZ:.0f} Hz PX4's uXRCE-DDS client sends: use a MAVLink attitude link")
        return []  # PX4's DDS topics and rates are fixed by its client configuration

    async def verify_streams(self, period_s: float) -> str | None:
        """Nothing to ask: vehicle_attitude is PX4's only attitude topic here (one tick per
        sample) and its rate is the client's (`stream_requests` refuses a faster control rate)."""
        return None

    async def prepare_companion_control(self) -> None:
        """Wait until OffboardControlMode has been reaching PX4 for OFFBOARD_LEAD_S: counted
        from when its writer matched PX4's reader (samples sent before were lost)."""
        matched_at = None
        while matched_at is None or time.monotonic() - matched_at < OFFBOARD_LEAD_S + LEAD_MARGIN_S:
            if matched_at is None and self._w_mode.get_publication_matched_status().current_count > 0:
                matched_at = time.monotonic()
            self.keepalive()
            await asyncio.sleep(0.01)

    def send_command(self, command: int, params: tuple[float, ...]) -> None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self._w_command.write(msgs.VehicleCommand(
            timestamp=0, param1=p[0], param2=p[1], param3=p[2], param4=p[3], param5=p[4], param6=p[5], param7=p[6],
            command=command, target_system=self._target_system, target_component=FC_COMPID, source_system=OWN_SYSID,
            source_component=OWN_COMPID, confirmation=0, from_external=True))
        self.counters.tx_msgs += 1

    def send_motors(self, pwm: np.ndarray, t_us: int, recovery: bool) -> None:
        if self._stopped:
            return
        self._ticking = True
        stamp = 0 if self._foreign_clock else t_us
        last = self._last_mode_tick_us
        if last is None or not 0 <= t_us - last < MODE_PERIOD_US:  # (a clock that went back: send)
            self._send_mode(stamp)
            self._last_mode_tick_us = t_us
        if not self._offboard:
            self.motors_withheld += 1
            return
        control = [(p - self._offset) / self._scale for p in pwm.tolist()] + self._pad
        self._w_motors.write(msgs.ActuatorMotors(timestamp=stamp, timestamp_sample=t_us,
                                                 reversible_flags=self._reversible_flags, control=control))
        self.counters.tx_msgs += 1

    def keepalive(self) -> None:
        """OffboardControlMode at KEEPALIVE_HZ until the first motor command; from then on only
        the ticks send it, so a stalled tick stops both streams (PX4 then leaves OFFBOARD
        after COM_OF_LOSS_T) instead of a live heartbeat holding the last motor command."""
        if not self._stopped and not self._ticking and time.monotonic() - self._last_mode_sent >= 1.0 / KEEPALIVE_HZ:
            self._send_mode(0)

    def stop_motors(self) -> None:
        self._stopped = True

    def send_vision(self, position: np.ndarray, quaternion: np.ndarray | None, t_us: int) -> None:
        q = [float(x) for x in quaternion] if quaternion is not None else [NAN] * 4
        self._w_vision.write(msgs.VehicleOdometry(
            timestamp=0, timestamp_sample=t_us, pose_frame=msgs.POSE_FRAME_NED,
            position=[float(x) for x in position], q=q, velocity_frame=msgs.VELOCITY_FRAME_NED,
            velocity=[NAN] * 3, angular_velocity=[NAN] * 3, position_variance=[NAN] * 3,
            orientation_variance=[NAN] * 3, velocity_variance=[NAN] * 3, reset_counter=0, quality=0))
        self.counters.tx_msgs += 1

    def stats(self) -> FcLinkStats:
        c = self.counters
        return FcLinkStats(c.rx_msgs, 0, c.rx_errors + self._inbox.undecodable, 0, c.tx_msgs)

    def no_peer_hint(self) -> str:
        return (f"no PX4 on DDS domain {self.domain}: is the Micro XRCE-DDS Agent (v2.x) running, and PX4's "
                f"uxrce_dds_client connected to it (`uxrce_dds_client status` in the PX4 shell; UXRCE_DDS_DOM_ID "
                f"= {self.domain})?")

    def close(self) -> None:
        if self._loop is not None:
            self._loop.remove_reader(self._inbox.fileno())
        self._inbox.close()
        delete_participant(self._dp)  # (not at interpreter shutdown: see delete_participant)

    # -- received samples (event-loop thread) ----------------------------------------------
    def _send_mode(self, t_us: int) -> None:
        self._w_mode.write(msgs.OffboardControlMode(timestamp=t_us, position=False, velocity=False, acceleration=False,
                                                    attitude=False, body_rate=False, thrust_and_torque=False,
                                                    direct_actuator=True))
        self._last_mode_sent = time.monotonic()
        self.counters.tx_msgs += 1

    def _attitude(self, s, rx_wall: float) -> None:
        q = np.array(s.q, float)
        if not np.isfinite(q).all() or abs(np.linalg.norm(q) - 1.0) > 1e-3:
            self.counters.rx_errors += 1  # not a rotation
            return
        self.counters.rx_msgs += 1
        self._events.on_attitude(s.timestamp_sample * 1e-6, euler_from_quat(q), rx_wall, q)

    def _status(self, s, rx_wall: float) -> None:
        self.counters.rx_msgs += 1
        armed = s.arming_state == msgs.ARMING_STATE_ARMED
        offboard = s.nav_state == px4_modes.NAV_STATE_OFFBOARD
        self._offboard = armed and offboard
        self._events.on_status(armed, offboard, f"vehicle_status: {px4_modes.nav_state_name(s.nav_state)}", rx_wall)

    def _ack(self, s, rx_wall: float) -> None:
        if s.target_component not in (0, OWN_COMPID):
            return  # another client's command
        self.counters.rx_msgs += 1
        self._events.on_ack(s.command, s.result)

    def _mismatch(self, other: str, topic: str):
        def handler(s, rx_wall: float) -> None:
            if self._refused is None:
                self._refused = (f"PX4 publishes {topic} (release {other}) but this link speaks release "
                                 f"{self.release.name}: give --px4 {other} (or fix the vehicle file's px4_release)")
                self.stop_motors()
                self._events.on_link_fault(self._refused)
        return handler
