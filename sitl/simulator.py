"""The simulated flight controller and vehicle on the simulation clock: no I/O, no wall clock.

`Simulator` composes the plant (`SimulatedVehicle`), the sensors and the mocap stream,
the emulated autopilot with its motor-command bridge, the autopilot's own estimator and
position controller, and routes received MAVLink messages to them. It advances in
integer microseconds on an event grid (whole plant steps and whole milliseconds); at
each event instant, in this order:

1. the autopilot's decisions (handback, failsafe, touchdown disarm);
2. mocap frames due are taken and datagrams due delivered;
3. telemetry streams due go out (the attitude streams from one attitude sample per
   instant: noise drawn once, `/truth` logged once);
4. the autopilot's own controller, when it flies the vehicle, computes new pulses (at
   `FC_RATE_HZ`) that are held until its next update.

Between instants the plant integrates with the pulses in force: the bridge's outputs
(companion command, or the disarmed pulse) when it has them, else the autopilot's.
Outputs (MAVLink messages, mocap datagrams) queue in order for the caller (`take_outputs`);
a caller that sets `on_sample` is called as soon as a mocap datagram or an attitude
message is queued, so it can send what is queued at once (in lockstep the companion
waits for that sample, not for the rest of the instant's work, and it decodes the mocap
datagram while the attitude message is being built).

The clock can start *frozen* (lockstep): time stays at 0 and the caller keeps the
streams alive with `frozen_tick` on a clock of its own (the wall clock) until the
vehicle is armed with a flight mode selected by a client; from then on time runs.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

import numpy as np

from companion.config.vehicle import Vehicle
from companion.models.rotation import euler_from_quat, quat_from_euler
from firmware_bridge.bridge import BridgeConfig, MotorBridge
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import MSG_ID_BRIDGE_STATUS, MSG_ID_MOTOR_COMMAND
from sitl.flight_controller import px4
from sitl.flight_controller.autopilot import (ATTITUDE_STREAMS, DEFAULT_STREAM_INTERVALS_US, Autopilot, FlightTask, Outputs,
                                            RxCounters, VehicleContext)
from sitl.flight_controller.offboard import DirectActuatorOffboard, OutputRange
from sitl.flight_controller.position_control import LAND_SPEED_M_S, FailsafeController, Setpoint
from sitl.flight_controller.estimator import FcEstimate, FcEstimator
from sitl.flight_controller.parameters import Px4Parameters
from sitl.flight_controller.timesync import timesync_answer
from sitl.sensing.mocap_stream import MocapStream
from sitl.plant.vehicle import SimulatedVehicle
from sitl.scenario import MocapConfig, Scenario, airframe_for, start_state
from sitl.sensing.sensors import Sensors
from sitl.sitl_log import SitlLog

MAVLINK, MOCAP = "mavlink", "mocap"  # output channels
FC_RATE_HZ = 250.0  # the autopilot's own control loop


# The streams of the emulated PX4 on each link. Over uXRCE-DDS, PX4 publishes vehicle_attitude
# (rendered from the quaternion stream, 100 Hz: the client's cap) and vehicle_status (on every
# change, and here at 5 Hz besides: rendered from HEARTBEAT); BRIDGE_STATUS does not exist.
DDS_STREAM_INTERVALS_US: dict[int, int] = {mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10_000,
                                           mavlink.MAVLINK_MSG_ID_HEARTBEAT: 200_000}
# PX4 with both links ("dds+mavlink", `sitl.ports.dual`): the DDS streams and the MAVLink
# instance's own (ATTITUDE at the rate the companion asks, up to the grid), no BRIDGE_STATUS
DUAL_STREAM_INTERVALS_US: dict[int, int] = {
    **DDS_STREAM_INTERVALS_US,
    **{mid: us for mid, us in DEFAULT_STREAM_INTERVALS_US.items()
       if mid not in DDS_STREAM_INTERVALS_US and mid != MSG_ID_BRIDGE_STATUS}}
STREAM_INTERVALS_US = {"mavlink": None, "dds": DDS_STREAM_INTERVALS_US, "dds+mavlink": DUAL_STREAM_INTERVALS_US}
LINKS = tuple(STREAM_INTERVALS_US)


class Simulator:
    def __init__(self, vehicle: Vehicle, scenario: Scenario, seed: int, *, frozen: bool,
                 log: SitlLog | None = None, link: str = "mavlink", offboard_loss_timeout_s: float | None = None,
                 loss_action: str | None = None, parameters: Px4Parameters | None = None,
                 px4_release: str | None = None) -> None:
        """`link`: which flight-controller interface the emulated PX4 has: "mavlink" (the
        motor-command dialect's bridge), "dds" (PX4's offboard direct-actuator path,
        `offboard_loss_timeout_s` = COM_OF_LOSS_T) or "dds+mavlink" (that, and the streams
        of a MAVLink instance). `loss_action`: what it does when companion
        control is lost (`autopilot.LOSS_ACTIONS`). `parameters`: the emulated PX4's parameters
        (`sitl.flight_controller.parameters`; default: set up for `vehicle`); the two before
        default to its COM_OF_LOSS_T and COM_OBL_RC_ACT. `px4_release`: the release whose DDS
        interface is emulated, reported in AUTOPILOT_VERSION (None: the MAVLink bridge firmware's)."""
        if link not in LINKS:
            raise ValueError(f"link must be one of {LINKS}, not {link!r}")
        self.link = link
        step_us = 1e6 / scenario.plant_rate_hz
        if abs(step_us - round(step_us)) > 1e-9:
            raise ValueError(f"{scenario.source}: plant.rate_hz {scenario.plant_rate_hz:g} is not a whole number of us a step")
        self.step_us = round(step_us)
        self.grid_us = math.lcm(self.step_us, 1000)
        self.fc_period_us = max(1, round(1e6 / FC_RATE_HZ / self.step_us)) * self.step_us
        self.vehicle, self.scenario, self.seed, self.log = vehicle, scenario, seed, log

        self.plant = SimulatedVehicle(airframe_for(scenario, vehicle), scenario)
        p0, v0, yaw0, on_ground = start_state(scenario)
        if on_ground:
            self.plant.reset_landed(p0, yaw0)
        else:
            self.plant.reset_hover(p0, v0, yaw0)
            if scenario.start_attitude_deg is not None or any(scenario.start_body_rates):
                roll, pitch, yaw = np.radians(scenario.start_attitude_deg or (0.0, 0.0, math.degrees(yaw0)))
                self.plant.tumble(quat_from_euler(roll, pitch, yaw), np.array(scenario.start_body_rates, float))

        mocap_attitude_seed, loss_seed, fc_seed, gyro_seed = np.random.SeedSequence(seed).spawn(4)
        self.sensors = Sensors(scenario.position_noise_m, scenario.attitude_noise_rad, np.random.default_rng(seed),
                               scenario.gyro_noise_rad_s, np.random.default_rng(gyro_seed))
        self.mocap = MocapStream(scenario.mocap, self.sensors,
                                 Sensors(0.0, scenario.attitude_noise_rad, np.random.default_rng(mocap_attitude_seed)),
                                 np.random.default_rng(loss_seed), self.grid_us)
        self.deck_mocap = _deck_stream(scenario, seed, self.grid_us) if scenario.deck is not None else None
        self.parameters = parameters if parameters is not None else Px4Parameters.for_vehicle(vehicle)
        self.parameters.check_for(vehicle)
        self.outputs = self.parameters.output_stage(vehicle)  # PWM_MAIN_*, CA_R_REV: control -> pulses
        if log is not None:
            log.text(0, mavlink.MAV_SEVERITY_INFO, f"PX4 parameters: {self.parameters.describe()}")
        self.estimator = FcEstimator(np.random.default_rng(fc_seed), self.parameters.vision_horizontal)
        esc = vehicle.esc
        config = BridgeConfig(n_motors=vehicle.n_rotors, pwm_min_us=round(esc.pwm_min_us),
                              pwm_max_us=round(esc.pwm_max_us), reversible=esc.reversible)
        if link != "mavlink":
            bridge = DirectActuatorOffboard(OutputRange(vehicle.n_rotors, config.pwm_min_us, config.pwm_max_us,
                                                        config.disarmed_us, esc.reversible),
                                            self.parameters.offboard_loss_timeout_s if offboard_loss_timeout_s is None
                                            else offboard_loss_timeout_s)
        else:
            bridge = MotorBridge(config)
        self.counters = RxCounters()
        self.autopilot = Autopilot(vehicle.n_rotors, bridge, armed=not on_ground,
                                   land_after_s=scenario.failsafe_land_after_s, stream_grid_us=self.grid_us,
                                   min_interval_us=self.grid_us, counters=self.counters,
                                   stream_intervals_us=STREAM_INTERVALS_US[link],
                                   loss_action=self.parameters.loss_action if loss_action is None else loss_action,
                                   firmware_version=px4.firmware_version(px4_release))
        # The autopilot flies on what a real flight controller knows: its own parameters (set
        # from the vehicle file), never the simulated airframe's truth; its velocity
        # integrator takes up the difference.
        self.failsafe = FailsafeController(self.parameters.flight_controller_vehicle(vehicle))

        self.now_us = 0
        self.frozen = frozen
        self._outbox: list[tuple[str, object]] = []
        self.on_sample: Callable[[], None] | None = None  # see the module docstring
        self._fc_task: FlightTask | None = None
        self._fc_next_us: int | None = None
        self._fc_pwm: np.ndarray | None = None
        self._setpoint: Setpoint | None = None
        self._attitude_time_us: int | None = None
        self._attitude: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._failures = sorted(scenario.failures, key=lambda f: f.time_s)
        self._was_landed = self.plant.landed
        self._deck_touched = False
        self._frozen_mocap_due_us = 0
        self._frozen_clock_us = 0  # the caller's clock at the last frozen_tick
        self._commanded = False  # a command arrived since the last event instant was run
        self._fire_due()  # the samples at t = 0

    # -- clock ------------------------------------------------------------------------

    @property
    def now_s(self) -> float:
        return self.now_us / 1e6

    def floor_to_step(self, t_us: float) -> int:
        """The plant step at or before `t_us`."""
        return int(t_us // self.step_us) * self.step_us

    def next_event_us(self) -> int:
        """The next event instant after now (mocap, stream, the autopilot's controller)."""
        t = self.mocap.next_event_us()
        if self.deck_mocap is not None:
            t = min(t, self.deck_mocap.next_event_us())
        s = self.autopilot.streams.next_due_us()
        if s is not None:
            t = min(t, s)
        if self._fc_next_us is not None:
            t = min(t, self._fc_next_us)
        return t

    def next_attitude_us(self) -> int | None:
        """When the next attitude sample is taken; None while both attitude streams are off."""
        return self.autopilot.streams.next_due_us(ATTITUDE_STREAMS)

    def lockstep_session(self) -> bool:
        """The companion has (or is about to take) the motors and attitude samples flow:
        a lockstep SITL waits for its commands."""
        return self.autopilot.companion_session(self.now_s) and self.next_attitude_us() is not None

    def advance_to(self, t_us: int) -> None:
        """Integrate to `t_us` (a plant step instant, >= now), running every event on the way
        and at `t_us` itself."""
        if t_us < self.now_us or t_us % self.step_us:
            raise ValueError(f"cannot advance from {self.now_us} us to {t_us} us (plant step {self.step_us} us)")
        if self._commanded:  # a command since the last instant may have made something due now
            self._fire_due()
        while self.now_us < t_us:
            t_next = min(self.next_event_us(), t_us)
            self.plant.advance(self._motor_pwm(), (t_next - self.now_us) / 1e6)
            self.now_us = t_next
            self._fire_due()

    # -- frozen clock -------------------------------------------------------------------

    def frozen_next_us(self) -> int:
        """Next frozen-phase event on the caller's clock (us)."""
        t = self._frozen_mocap_due_us
        s = self.autopilot.streams.next_due_us()
        return t if s is None else min(t, s)

    def frozen_tick(self, clock_us: int) -> None:
        """While frozen: the streams due on the caller's clock `clock_us` (samples of t = 0)
        and the newest mocap frame again, at the mocap rate."""
        ctx = self._context()
        self._frozen_clock_us = clock_us
        if clock_us >= self._frozen_mocap_due_us:
            for stream in (self.mocap, self.deck_mocap):
                datagram = stream.repeat_newest() if stream is not None else None
                if datagram is not None:
                    self._outbox.append((MOCAP, datagram))
            self._frozen_mocap_due_us = max(self._frozen_mocap_due_us + self.mocap.period_us, clock_us)
        for msg_id in self.autopilot.streams.pop_due(clock_us):
            self._outbox.append((MAVLINK, self._stream_message(msg_id, ctx)))

    def _release(self) -> None:
        self.frozen = False
        self.autopilot.streams.restart(self.now_us)
        if self.link != "mavlink":
            self.autopilot.bridge.restart_lead_clock(self.now_s)

    # -- input --------------------------------------------------------------------------

    def handle(self, msg: mavlink.MAVLink_message) -> None:
        """A received MAVLink message, at the current simulation time."""
        t = self.now_s
        msg_id = msg.get_msgId()
        if msg_id == MSG_ID_MOTOR_COMMAND:
            self.autopilot.bridge.handle_message(msg, t)
        elif msg_id in (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT):
            self._after_command(self.autopilot.command(msg, t, self._context()))
        elif msg_id == mavlink.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE:
            if _finite(msg.roll, msg.pitch, msg.yaw):
                self.handle_vision(np.array([msg.x, msg.y, msg.z]))
            else:
                self.counters.nonfinite += 1
        elif msg_id in (mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ):
            answers = self.parameters.handle(msg)
            if answers is None:
                self.counters.not_for_us += 1
            else:
                self._outbox += [(MAVLINK, m) for m in answers]
        elif msg_id == mavlink.MAVLINK_MSG_ID_TIMESYNC:
            answer = timesync_answer(msg, self.now_us)
            if answer is not None:
                self._outbox.append((MAVLINK, answer))
        elif msg_id == mavlink.MAVLINK_MSG_ID_ATT_POS_MOCAP:
            # accepted and dropped, as PX4 does: EKF2 does not read ATT_POS_MOCAP
            if not _finite(msg.x, msg.y, msg.z, *msg.q):
                self.counters.nonfinite += 1
        elif msg_id != mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self.counters.ignored += 1

    # the same inputs as PX4 takes them on any link (uXRCE-DDS calls these directly)
    def handle_vehicle_command(self, command: int, params: tuple[float, float, float, float], target_system: int,
                               target_component: int, source_system: int, source_component: int) -> None:
        """A vehicle command (its acknowledgement is queued as a COMMAND_ACK)."""
        self._after_command(self.autopilot.vehicle_command(command, params, target_system, target_component,
                                                           source_system, source_component, self.now_s,
                                                           self._context()))

    def handle_vision(self, position: np.ndarray) -> None:
        """An external-vision position (NED m) for the autopilot's estimator, received now."""
        if np.isfinite(position).all():
            self.estimator.vision(np.asarray(position, float), self.now_s)
        else:
            self.counters.nonfinite += 1

    def handle_offboard_control_mode(self, flags: dict[str, bool]) -> None:
        """DDS: an OffboardControlMode sample, received now."""
        self.autopilot.bridge.offboard_control_mode(flags, self.now_s,
                                                    self._frozen_clock_us / 1e6 if self.frozen else None)

    def handle_actuator_motors(self, control: list[float], reversible_flags: int) -> bool:
        """DDS: an ActuatorMotors sample, received now; False when rejected."""
        return self.autopilot.bridge.actuator_motors(control, reversible_flags, self.now_s)

    def _after_command(self, out: Outputs) -> None:
        self._commanded = True
        self._emit(out)
        if self.autopilot.companion_session(self.now_s):
            self.estimator.end_boot_fix()
        if self.frozen and self.autopilot.armed and self.autopilot.mode_selected:
            self._release()

    # -- output -------------------------------------------------------------------------

    def take_outputs(self) -> list[tuple[str, object]]:
        """Everything queued since the last call, in order: (MAVLINK, message) or (MOCAP, datagram)."""
        out, self._outbox = self._outbox, []
        return out

    # -- internals ------------------------------------------------------------------------

    def _context(self) -> VehicleContext:
        # standing on a deck is landed too (its land detector sees no thrust and no climb)
        landed = self.plant.landed or (self.deck_mocap is not None and self.plant.on_deck)
        return VehicleContext(landed=landed, position_valid=self.estimator.position_valid(self.now_s))

    def _emit(self, out: Outputs) -> None:
        self._outbox += [(MAVLINK, m) for m in out.messages]
        if self.log is not None:
            for e in out.events:
                self.log.event(self.now_us, e.kind, e.detail)
            for severity, text in out.texts:
                self.log.text(self.now_us, severity, text)

    def _fire_due(self) -> None:
        self._commanded = False
        now, t = self.now_us, self.now_s
        ctx = self._context()
        self._emit(self.autopilot.update(t, ctx))
        self._physical_events()
        datagrams = self.mocap.take_due(now, self.plant.position, self.plant.quaternion)
        if self.deck_mocap is not None:
            datagrams += self.deck_mocap.take_due(now, self.plant.deck_truth()[0], _LEVEL)
        if datagrams:
            self._outbox += [(MOCAP, d) for d in datagrams]
            if self.on_sample is not None:
                self.on_sample()
        for msg_id in self.autopilot.streams.pop_due(now):
            self._outbox.append((MAVLINK, self._stream_message(msg_id, ctx)))
            if msg_id in ATTITUDE_STREAMS and self.on_sample is not None:
                self.on_sample()
        self._fc_control(ctx)

    def _stream_message(self, msg_id: int, ctx: VehicleContext) -> mavlink.MAVLink_message:
        if msg_id in ATTITUDE_STREAMS:
            q, euler, rates = self._attitude_sample()
            return self.autopilot.attitude_message(msg_id, self.now_us, q, euler, rates)
        msg = self.autopilot.telemetry(msg_id, self.now_s, ctx)
        if msg_id == MSG_ID_BRIDGE_STATUS and self.log is not None and not self.frozen:
            self.log.bridge_status(self.now_us, msg)
        return msg

    def _attitude_sample(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The attitude sample of this instant: (quaternion, Euler angles, body rates) with
        noise, drawn once."""
        if self._attitude_time_us != self.now_us:
            self._attitude = (*self.sensors.attitude(self.plant.quaternion), self.sensors.body_rates(self.plant.body_rates))
            self._attitude_time_us = self.now_us
            if self.log is not None:
                self.log.truth(self.now_us, self.plant)
                if self.deck_mocap is not None:
                    self.log.deck(self.now_us, self.plant)
        return self._attitude

    def _physical_events(self) -> None:
        landed = self.plant.landed
        if self.log is not None and landed and not self._was_landed:
            self.log.event(self.now_us, "touchdown", {"speed_m_s": self.plant.touchdown_speed})
        self._was_landed = landed
        if self.deck_mocap is not None and not self._deck_touched:
            touch = self.plant.deck_touchdown()
            if touch is not None:
                self._deck_touched = True
                if self.log is not None:
                    self.log.event(round(touch["time_s"] * 1e6), "deck_touchdown", touch)
        while self._failures and round(self._failures[0].time_s * 1e6) <= self.now_us:
            f = self._failures.pop(0)
            if self.log is not None:
                self.log.event(round(f.time_s * 1e6), "rotor_failure_injected", {"rotor": f.rotor})

    def _fc_control(self, ctx: VehicleContext) -> None:
        """Run the autopilot's own controller if it flies the vehicle and is due."""
        task = self.autopilot.flight_task(self.now_s, ctx)
        if task is FlightTask.NONE:
            self._fc_task = self._fc_next_us = self._fc_pwm = None
            return
        if task is self._fc_task and self.now_us < self._fc_next_us:
            return
        if task is not self._fc_task:  # it takes over, or its task changed: start afresh
            self.failsafe.reset()
            self._setpoint = None
            self._fc_task = task
        self._fc_next_us = self.now_us + self.fc_period_us
        if task is FlightTask.IDLE:
            self._fc_pwm = self.failsafe.idle()
            return
        p = self.plant
        est = self.estimator.estimate(self.now_s, p.position, p.velocity, p.quaternion, p.body_rates)
        self._fc_pwm = self.failsafe.update(self.fc_period_us / 1e6, est, self._setpoint_for(task, est))

    def _setpoint_for(self, task: FlightTask, est: FcEstimate) -> Setpoint:
        """Hold where the task started (heading included); a horizontal position that
        becomes known later is held from then on."""
        if self._setpoint is None:
            self._setpoint = Setpoint(est.position.copy(), float(euler_from_quat(est.quaternion)[2]),
                                      LAND_SPEED_M_S if task is FlightTask.LAND else None)
        elif est.horizontal_valid and np.isnan(self._setpoint.position[0]):
            position = self._setpoint.position.copy()
            position[:2] = est.position[:2]
            self._setpoint = replace(self._setpoint, position=position)
        return self._setpoint

    def _motor_pwm(self) -> np.ndarray:
        """The pulses the outputs drive: the bridge's or the autopilot's own, through PX4's
        output stage (`self.outputs`)."""
        pwm = self.autopilot.bridge.outputs(self.now_s)
        if pwm is None:
            assert self._fc_pwm is not None, "the autopilot's controller has not run at this instant"
            pwm = self._fc_pwm
        return self.outputs.pulses(pwm, self.autopilot.armed)


_LEVEL = np.array([1.0, 0.0, 0.0, 0.0])  # the deck's attitude: level, heading north


def _deck_stream(scenario: Scenario, seed: int, grid_us: int) -> MocapStream:
    """The deck's mocap body: its own rate, latency, losses and noise, from generators of
    its own (so a deck leaves the multirotor's noise sequences as they are)."""
    m = scenario.deck.mocap
    noise_seed, attitude_seed, loss_seed = np.random.SeedSequence([seed, m.body]).spawn(3)
    return MocapStream(MocapConfig(m.rate_hz, m.latency_s, m.loss_probability, m.dropouts),
                       Sensors(m.position_std_m, 0.0, np.random.default_rng(noise_seed)),
                       Sensors(0.0, 0.0, np.random.default_rng(attitude_seed)),
                       np.random.default_rng(loss_seed), grid_us, body=m.body)


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)
