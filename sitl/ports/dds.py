"""The emulated PX4's uXRCE-DDS interface (`sitl serve --dds [DOMAIN] --px4 RELEASE`): what
PX4's `uxrce_dds_client` and the Micro XRCE-DDS Agent together put on the companion's DDS
domain, with PX4's topic and type names, QoS and rules (docs/interfaces.md, "PX4 facts").

    in  rt/fmu/in/offboard_control_mode     -> the offboard path's heartbeat (COM_OF_LOSS_T)
        rt/fmu/in/actuator_motors           -> the motors, while OFFBOARD with direct_actuator
        rt/fmu/in/vehicle_command           -> the autopilot's commands (arm, modes), acked
        rt/fmu/in/vehicle_visual_odometry   -> the autopilot's estimator (EKF2 external vision)
    out rt/fmu/out/vehicle_attitude         <- the attitude samples (100 Hz)
        rt/fmu/out/vehicle_status[_vN]      <- arming state and nav_state, on change and at 5 Hz
        rt/fmu/out/vehicle_command_ack[_vN] <- every acknowledgement

The rules are the autopilot's (`sitl.flight_controller.autopilot`) with PX4's offboard
direct-actuator path as its command source (`sitl.flight_controller.offboard`): one
implementation of the flight-controller behaviour for both links. The simulator's outputs
are MAVLink messages of the autopilot; this port renders the ones PX4 bridges over DDS
(ATTITUDE_QUATERNION as vehicle_attitude, HEARTBEAT as vehicle_status, COMMAND_ACK as
vehicle_command_ack) and counts the rest as not bridged (STATUSTEXT: PX4 has no DDS text
topic by default). Timestamps are the simulation clock in us, as PX4's with
UXRCE_DDS_SYNCT = 0; inbound 0 means "stamp on receipt".

Input that PX4 would drop is counted and dropped: samples that do not deserialize
(`rx_undecodable`: garbage or another layout under the type name, where DDS's own type
matching lets them through), ActuatorMotors with fewer controls than motors
(`rx_rejected`), non-finite commands or vision. Motor values outside [-1, 1] are clamped,
as PX4 does (`motors_out_of_range`).
"""

from __future__ import annotations

import numpy as np

from companion.links import px4_modes
from companion.links.dds import px4_msgs as msgs
from companion.links.dds.participant import QOS, QOS_QUEUE, Inbox, delete_participant, participant
from firmware_bridge.generated import ehgo_bridge as mavlink
from sitl.flight_controller import px4
from sitl.flight_controller.offboard import OFFBOARD_FLAGS
from sitl.simulator import Simulator

from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic

VEHICLE_TYPE_ROTARY_WING = 1  # vehicle_status.vehicle_type
ATTITUDE_MIN_INTERVAL_US = round(1e6 / px4_modes.DDS_OUT_TOPIC_MAX_HZ)  # PX4's uxrce_dds_client cap


class DdsPort:  # a WaitingPort (sitl.ports.port)
    def __init__(self, domain: int, release: str, sim: Simulator) -> None:
        self.release = msgs.release(release)
        self.domain = domain
        self.sim = sim
        self._dp = participant(domain)
        r = self.release
        self._inbox = Inbox(self._dp)
        self._items: list = []

        def collect(kind: str):
            return lambda sample, arrival: self._items.append((kind, sample))

        for name, message in (("offboard_control_mode", "OffboardControlMode"), ("actuator_motors", "ActuatorMotors"),
                              ("vehicle_command", "VehicleCommand"),
                              ("vehicle_visual_odometry", "VehicleOdometry")):
            # lockstep waits for the motor command (or a command): the keep-alive sent just before
            # the motors must not wake it on its own. Queued, not keep-last 1: PX4's agent hands
            # the client every sample in arrival order, so a sample that is not one (another
            # writer's garbage) arriving just after a command must not displace it.
            self._inbox.subscribe(r.topic(name, "in", message), r.types[message], collect(name), QOS_QUEUE,
                                  wakes=name in ("actuator_motors", "vehicle_command"))

        def writer(name: str, message: str) -> DataWriter:
            return DataWriter(self._dp, Topic(self._dp, r.topic(name, "out", message), r.types[message], qos=QOS),
                              qos=QOS)

        self._w_attitude = writer("vehicle_attitude", "VehicleAttitude")
        self._w_status = writer("vehicle_status", "VehicleStatus")
        self._w_ack = writer("vehicle_command_ack", "VehicleCommandAck")
        self._status_type = r.types["VehicleStatus"]
        self._status_fields = {f.name for f in msgs.layout(self._status_type)}
        self._nav_state_since_us = 0
        self._attitude_sent_us = -ATTITUDE_MIN_INTERVAL_US
        self._last_nav_state: int | None = None
        self.rx_samples = 0
        self.rx_rejected = 0
        self.tx_samples = 0
        self.tx_not_bridged = 0

    # -- input -------------------------------------------------------------------------
    def filenos(self) -> list[int]:
        return [self._inbox.fileno()]

    def wait(self, timeout_s: float) -> bool:
        """Block until input is waiting or `timeout_s` passes (see `Inbox.wait`)."""
        return self._inbox.wait(timeout_s)

    def receive(self) -> list:
        self._inbox.drain()
        items, self._items = self._items, []
        self.rx_samples += len(items)
        return items

    def deliver(self, item) -> int | None:
        kind, s = item
        sim = self.sim
        if kind == "actuator_motors":
            if not sim.handle_actuator_motors(list(s.control), s.reversible_flags):
                self.rx_rejected += 1
                return None
            return s.timestamp_sample
        if kind == "offboard_control_mode":
            sim.handle_offboard_control_mode({name: bool(getattr(s, name)) for name in OFFBOARD_FLAGS})
        elif kind == "vehicle_command":
            sim.handle_vehicle_command(s.command, (s.param1, s.param2, s.param3, s.param4), s.target_system, s.target_component, s.source_system,
                                       s.source_component)
        elif kind == "vehicle_visual_odometry":
            if s.pose_frame != msgs.POSE_FRAME_NED:
                sim.counters.ignored += 1  # the emulated EKF2 fuses NED poses only
            else:
                sim.handle_vision(np.array(s.position, float))
        return None

    # -- output -------------------------------------------------------------------------
    def send(self, msg) -> None:
        msg_id = msg.get_msgId()
        now_us = self.sim.now_us
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            t_us = msg.time_boot_ms * 1000
            # only samples less than the cap's interval after the last one are dropped: a frozen
            # SITL repeats its newest sample (same time) until a companion takes it, and a time
            # that went back (the frozen clock handing over to the simulation's) is a new start
            if 0 < t_us - self._attitude_sent_us < ATTITUDE_MIN_INTERVAL_US:
                self.tx_not_bridged += 1  # PX4's client caps the topic (MAVLink may stream it faster)
                return
            self._attitude_sent_us = t_us
            self._w_attitude.write(msgs.VehicleAttitude(timestamp=now_us, timestamp_sample=t_us,
                                                        q=[msg.q1, msg.q2, msg.q3, msg.q4],
                                                        delta_q_reset=[0.0] * 4, quat_reset_counter=0))
        elif msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self._w_status.write(self._status(now_us))
        elif msg_id == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            self._w_ack.write(msgs.VehicleCommandAck(timestamp=now_us, command=msg.command, result=msg.result,
                                                     result_param1=0, result_param2=0,
                                                     target_system=msg.target_system,
                                                     target_component=msg.target_component, from_external=False))
        else:
            self.tx_not_bridged += 1
            return
        self.tx_samples += 1

    def _status(self, now_us: int):
        ap = self.sim.autopilot
        nav_state = ap.mode.nav_state
        if nav_state != self._last_nav_state:
            self._last_nav_state, self._nav_state_since_us = nav_state, now_us
        values = msgs.default_sample(self._status_type).__dict__
        values.update(timestamp=now_us, arming_state=msgs.ARMING_STATE_ARMED if ap.armed else msgs.ARMING_STATE_DISARMED,
                      nav_state_timestamp=self._nav_state_since_us, nav_state_user_intention=nav_state,
                      nav_state=nav_state, vehicle_type=VEHICLE_TYPE_ROTARY_WING,
                      system_type=px4.mav_type(self.sim.vehicle.n_rotors),
                      system_id=px4.SYSTEM_ID, component_id=px4.COMPONENT_ID, safety_off=True, power_input_valid=True,
                      pre_flight_checks_pass=True)
        if "nav_state_display" in self._status_fields:
            values.update(nav_state_display=nav_state, accepts_offboard_setpoints=True)
        return self._status_type(**values)

    def flush(self) -> None:
        """Nothing is batched: each sample went out at send()."""

    def describe(self) -> str:
        return f"dds=domain:{self.domain} px4={self.release.name}"

    def counters(self) -> dict[str, int]:
        return {"rx_msgs": self.rx_samples, "rx_errors": self._inbox.undecodable + self.rx_rejected,
                "rx_undecodable": self._inbox.undecodable, "rx_rejected": self.rx_rejected,
                "motors_out_of_range": self.sim.autopilot.bridge.counters.out_of_range,
                "tx_msgs": self.tx_samples, "tx_not_bridged": self.tx_not_bridged}

    def close(self) -> None:
        self._inbox.close()
        delete_participant(self._dp)  # (not at interpreter shutdown: see delete_participant)
