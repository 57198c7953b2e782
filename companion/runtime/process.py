"""The companion process: asyncio edge around the pure flight session.

    FC link (companion.links.fc: MAVLink over serial or UDP, or PX4 uXRCE-DDS)
        --attitude sample--> tick: drain mocap -> CompanionStep.on_attitude -> motor pulses -> flight log
    mocap (UDP datagrams or MAVLink vision) -> newest sample -> vision to the flight controller

One control tick runs per attitude sample, inside the link's reader callback, with the
newest mocap sample; nothing else runs between receiving the sample and sending the
command. Around it: the handshake (request streams, wait for the flight controller and
mocap, arm, select companion control = PX4 OFFBOARD), the mission (`FlightSession`),
disarm after landing, heartbeat, vision forwarding, link statistics and the flight log.

With `busy_wait` (`companion run --busy-wait`, which `companion sim` uses in lockstep) the
runtime polls the link in a tight loop while it commands, yielding to the event loop after
each command and at least every millisecond, instead of sleeping until the next sample
arrives (`companion.runtime.busy_wait`: for lockstep simulation, never for a real flight). The
work of a tick that does not shape its command (failure detection, the next reference,
vision forwarding, the flight log) is done after the command has gone out.

When the session stops commanding (watchdog) or the flight controller leaves companion
control (BRIDGE_STATUS or HEARTBEAT says so: a handback, its failsafe, a pilot), the
companion sends nothing more to the motors, says why (log, STATUSTEXT-free: it is the
flight controller that announces its failsafe), and keeps logging until the flight
controller disarms.

Control clock: the flight controller's sample time (`ATTITUDE.time_boot_ms`), which is
simulation time in SITL. The flight log uses it as its epoch ("fc-boot").
"""

from __future__ import annotations

import asyncio
import logging
import math
import signal
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavcommon

from companion.runtime.busy_wait import SPIN_WINDOW_S, busy_wait_possible
from companion.control.controller import ControllerOptions
from companion.flightlog.writer import FlightLog, LogHandler
from companion.flightlog.recorder import FlightRecorder, bridge_status_message
from companion.flight.session import ATTITUDE_GAP_PERIODS, MOCAP_TIMEOUT_S, FlightSession
from companion.flight.step import VISION_RATE_HZ, CompanionStep
from companion.links import px4_modes
from companion.links.fc.factory import open_fc_link
from companion.links.fc.interface import FcLink
from companion.flight.plan import Phase
from companion.links.mocap_input import MocapInput
from companion.config.mission import Mission
from companion.config.vehicle import Vehicle
from firmware_bridge.protocol import BridgeState, BridgeStatus

log = logging.getLogger("companion")

VISION_IDLE_S = 0.05  # no tick for this long (wall clock): vision is forwarded from housekeeping
RETRY_S = 1.0
RETRIES = 5
NO_FC_WARN_S = 5.0  # nothing from the flight controller for this long: say what to check
STREAM_LOST_WARN_S = 0.1  # no attitude sample for this long (wall clock): say so (no command goes out anyway)
STREAM_LOST_ABORT_S = 1.0  # ... for this long: stop for good
HOUSEKEEPING_S = 0.01  # mocap polling (vision forwarding at 40 Hz) and the stream watchdog
BUSY_SLICE_S = 0.001  # --busy-wait: longest stretch the link is polled without yielding to the event loop


@dataclass
class RunResult:
    exit_code: int
    phase: str
    reason: str | None
    stats: dict


class CompanionRuntime:
    def __init__(self, *, fc: str | FcLink, mocap: str | None, vehicle: Vehicle, mission: Mission,
                 options: ControllerOptions, log_path: str | Path | None = None, tlog_path: str | Path | None = None,
                 timeout_s: float = 600.0, progress=None, busy_wait: bool = False,
                 px4_release: str | None = None, attitude_conn: str | None = None) -> None:
        """`fc`: a connection string (`open_fc_link`) or a link; `mocap`: the mocap datagrams'
        UDP address, or None for MAVLink vision; `log_path`: the flight log (MCAP, None: none);
        `tlog_path`: the MAVLink telemetry log; `timeout_s`: the longest flight; `progress`: a
        text stream for progress lines; `busy_wait`: see the module docstring; `px4_release`:
        for `dds`; `attitude_conn`: with `dds`, PX4's MAVLink link the attitude comes from."""
        self.vehicle = vehicle
        self.mission = mission
        self.session = FlightSession(vehicle, mission, options)
        self.step = CompanionStep(self.session)
        self.period_s = self.session.period_s
        self.link = open_fc_link(fc, vehicle, tlog_path, px4_release, attitude_conn) if isinstance(fc, str) else fc
        self.mocap = MocapInput(mocap, mission.landing.target_body if mission.landing is not None else None)
        self.timeout_s = timeout_s
        self.busy_wait = busy_wait and busy_wait_possible()
        self.progress = progress  # a text stream for 'progress' lines, or None
        self.flight_log = None
        self.recorder = None
        if log_path is not None:
            self.flight_log = FlightLog(log_path, epoch="fc-boot", metadata={
                "vehicle": vehicle.name, "mission": mission.name, "runner": "companion",
                "n_rotors": vehicle.n_rotors, "control_rate_hz": 1.0 / self.period_s,
                "fc": self.link.conn, "mocap": mocap or "mavlink", "unix_time_at_start": time.time(),
            })
            self.flight_log.attach_files(vehicle=vehicle.path, mission=mission.path)
            self.recorder = FlightRecorder(self.flight_log, self.session)
        # flight-controller state as last heard
        self.fc_heartbeat_wall: float | None = None
        self.fc_armed = False
        self.fc_mode = ""
        self.link_fault: str | None = None  # the link refused its peer (FcEvents.on_link_fault)
        self._bridge_took_commands = False  # BRIDGE_STATUS has said COMPANION_CONTROL this flight
        self._fc_offboard_seen = False  # a HEARTBEAT has shown OFFBOARD this flight
        self._disarming = False  # we asked for the disarm: leaving companion control is expected
        self.acks: dict[int, int] = {}
        # attitude samples
        self._t_sample: float | None = None  # newest sample time (s, FC clock)
        self._t_sample_wall: float | None = None
        self._newest_attitude: tuple | None = None  # (t, eta, rx wall time, quaternion or None) of _t_sample
        self._stamp_ns: int | None = None  # see _t_ns
        self._fc_clock_running = False  # the last sample was newer than the one before
        # bookkeeping
        self.phase = Phase.PREFLIGHT
        self.reason: str | None = None
        self.seq = 0
        self.commands_sent = 0
        self.watchdog_events = 0
        self.handler_errors = 0
        self.out_of_order_samples = 0
        self._last_vision_wall = 0.0
        self._deferred: deque[tuple[Callable, tuple]] = deque()  # see _later
        self._last_tick_wall: float | None = None
        self._logged_phase: Phase | None = None
        self._stream_lost_logged = False
        self._control_wall: tuple[float, float] | None = None  # (wall, sample time) when control began

    # -- clocks ---------------------------------------------------------------------
    def _fc_time_now(self) -> float | None:
        """Best estimate of the flight controller's clock now (s)."""
        if self._t_sample is None:
            return None
        if not self._fc_clock_running:  # a frozen lockstep SITL repeats its t = 0 sample
            return self._t_sample
        return self._t_sample + (time.time() - self._t_sample_wall)

    def _t_ns(self) -> int:
        """The log time of what happens now: the sample time while a sample is handled
        (so a phase change or event of a tick is stamped with its tick, whatever the wall
        clock did), else the extrapolated flight-controller clock."""
        if self._stamp_ns is not None:
            return self._stamp_ns
        t = self._fc_time_now()
        return 0 if t is None else round(t * 1e9)

    # -- logging helpers --------------------------------------------------------------
    def _event(self, kind: str, level: int = logging.INFO, message: str | None = None, **detail) -> None:
        if message:
            log.log(level, message)
        if self.flight_log is not None:
            self.flight_log.event(self._t_ns(), kind, **detail)

    def _set_phase(self, phase: Phase) -> None:
        if phase != self.phase:
            log.info("phase %s -> %s", self.phase.value, phase.value)
            self.phase = phase
        if self.flight_log is not None and self._logged_phase != phase:
            self._logged_phase = phase
            self.flight_log.write("/mission", self._t_ns(), {"t": self._t_ns() * 1e-9, "phase": phase.value})

    def _stop_commanding(self, reason: str) -> None:
        if self.phase == Phase.FAILSAFE:
            return
        self.reason = reason
        self.watchdog_events += 1
        self._event("watchdog", logging.ERROR, f"stopped commanding: {reason}; the flight controller's failsafe takes over",
                    reason=reason)
        self._set_phase(Phase.FAILSAFE)
        self.link.stop_motors()

    # -- what the flight controller says (FcEvents) -----------------------------------------
    def _guarded(self, what: str, fn: Callable, *args) -> None:
        try:
            fn(*args)
        except Exception:  # one bad message must not stop the flight
            self.handler_errors += 1
            log.exception("error handling %s", what)

    def on_attitude(self, t: float, eta: np.ndarray, rx_wall: float, quaternion: np.ndarray | None = None) -> None:
        self._guarded("an attitude sample", self._on_attitude, t, eta, rx_wall, quaternion)

    def on_status(self, armed: bool, companion_control: bool, mode: str, rx_wall: float) -> None:
        self.fc_heartbeat_wall = rx_wall
        self.fc_armed = armed
        self.fc_mode = mode
        self._guarded("the flight controller's status", self._on_fc_mode, companion_control)

    def on_ack(self, command: int, result: int) -> None:
        self.acks[command] = result

    def on_bridge_status(self, status: BridgeStatus, msg) -> None:
        self._guarded("BRIDGE_STATUS", self._on_bridge_status, status)

    def on_text(self, severity: int, text: str) -> None:
        self._event("fc_statustext", logging.INFO, f"FC: {text}", text=text, severity=severity)

    def on_vision(self, msg) -> None:
        self.mocap.accept_mavlink(msg)

    def on_link_fault(self, reason: str) -> None:
        self.link_fault = reason
        if self.phase.commanding:
            self._stop_commanding(reason)
        else:
            log.error("flight-controller link: %s", reason)

    def _on_bridge_status(self, status: BridgeStatus) -> None:
        """Stop commanding once the bridge no longer applies our commands: it handed back
        (stale stream), or the flight controller left companion control (its failsafe,
        a pilot, a disarm), which it reports as ARMED_FC_CONTROL or DISARMED at once, so
        HANDED_BACK_STALE alone may never be seen. Before the first command is taken the
        state is ARMED_FC_CONTROL too; that is not a departure. (Logging the status can wait.)"""
        state = status.state
        if self.flight_log is not None:
            self._later(self._log_bridge_status, status, self._t_ns())
        if state == BridgeState.COMPANION_CONTROL:
            self._bridge_took_commands = self.phase.commanding
        elif self.phase.commanding and not self._disarming and \
                (state == BridgeState.HANDED_BACK_STALE or self._bridge_took_commands):
            self._stop_commanding(f"the flight controller left companion control (bridge state {state.name})")

    def _log_bridge_status(self, status: BridgeStatus, t_ns: int) -> None:
        self.flight_log.write("/bridge_status", t_ns, bridge_status_message(t_ns * 1e-9, status))

    def _on_fc_mode(self, companion_control: bool) -> None:
        """The same from the flight controller's status (HEARTBEAT at 1 Hz, VehicleStatus):
        disarmed, or out of OFFBOARD after it had been in it."""
        if companion_control and self.fc_armed:  # (disarmed, PX4 keeps showing the mode it was in)
            self._fc_offboard_seen = self.phase.commanding
        elif self.phase.commanding and not self._disarming and (not self.fc_armed or self._fc_offboard_seen):
            self._stop_commanding("the flight controller left companion control ("
                                  + (f"{self.fc_mode.split(':')[0]}: disarmed" if not self.fc_armed else self.fc_mode) + ")")

    # -- the tick ---------------------------------------------------------------------
    def _on_attitude(self, t: float, eta: np.ndarray, rx_wall: float, quaternion: np.ndarray | None = None) -> None:
        self._stamp_ns = round(t * 1e9) if math.isfinite(t) else None
        try:
            self._attitude_sample(t, eta, rx_wall, quaternion)
        finally:
            self._stamp_ns = None

    def _attitude_sample(self, t: float, eta: np.ndarray, rx_wall: float, quaternion: np.ndarray | None = None) -> None:
        if not (math.isfinite(t) and np.isfinite(eta).all()):
            self.session.dropped_samples += 1  # never a tick, never the clock
            return
        if self._t_sample is not None and t < self._t_sample:
            self.out_of_order_samples += 1  # older than the newest: a stale or forged frame
            return
        # the newest sample anchors the flight controller's clock (a repeat, as a frozen SITL
        # sends before the flight, re-anchors it: that clock is not running)
        self._fc_clock_running = self._t_sample is not None and t > self._t_sample
        self._t_sample, self._t_sample_wall = t, rx_wall
        self._newest_attitude = (t, eta, rx_wall, quaternion)
        self._stream_lost_logged = False
        self.mocap.poll()  # the datagram sent with this sample is already in the socket
        self.mocap.note_attitude(t, rx_wall)  # releases the frames that arrived before the sample
        if not self.phase.commanding or not self.step.wants(t):
            return  # not flying, or a repeat of a sample already used (frozen SITL clock)
        tick_start = time.perf_counter()
        period = t - self.step.t_ticked if self.step.t_ticked is not None else self.period_s
        mocap, target_input = self.mocap, self.mocap.target
        sample = mocap.take()
        target = target_input.take() if target_input is not None else None
        res = self.step.on_attitude(t, eta, quaternion, sample.position if sample is not None else None, mocap.age(t),
                                    mocap.newest.position if mocap.newest is not None else None,
                                    target=target.position if target is not None else None,
                                    target_age_s=target_input.age_on(mocap.clock, t) if target_input is not None
                                    else math.inf)
        if res.pwm is not None:
            self._send_command(res.pwm, round(t * 1e6), res.recovery)
        latency = time.time() - rx_wall  # from the sample's arrival to the command's sending
        compute = time.perf_counter() - tick_start
        phase = self.step.finish()
        self._last_tick_wall = time.time()
        if res.vision_due:
            self._later(self._forward_vision, self._last_tick_wall, mocap.newest, mocap.newest_control_time)
        for _, kind, detail in res.events:  # the landing manoeuvre's steps
            self._event(kind, logging.INFO, f"landing: {kind} {detail}", **detail)
        if res.reason is not None:
            if res.stopped:
                self._stop_commanding(res.reason)
            else:
                self._event("sample_dropped", logging.WARNING, res.reason, reason=res.reason)
        if self.flight_log is not None and res.log is not None:
            self.recorder.record(res.log, self.seq, attitude_age_s=latency)
            self.flight_log.write("/timing", round(t * 1e9), {"t": t, "period_s": period, "latency_s": latency,
                                                               "compute_s": compute,
                                                               "overrun": period > 1.5 * self.period_s})
        if phase != self.phase and self.phase.commanding:
            self._set_phase(phase)

    def _send_command(self, pwm: np.ndarray, time_usec: int, recovery: bool) -> None:
        """The pulses (whole us, checked by the session) of the sample taken at `time_usec`."""
        self.seq += 1
        self.link.send_motors(pwm, time_usec, recovery=recovery)
        self.commands_sent += 1

    # -- sending helpers ---------------------------------------------------------------
    async def _command(self, command: int, *params: float, what: str) -> bool:
        """Send a command until it is acknowledged; True when accepted."""
        for _ in range(RETRIES):
            self.acks.pop(command, None)
            self.link.send_command(command, params)
            deadline = time.monotonic() + RETRY_S
            while time.monotonic() < deadline:
                result = self.acks.get(command)
                if result is not None:
                    if result == mavcommon.MAV_RESULT_ACCEPTED:
                        return True
                    self._event("command_refused", logging.ERROR,
                                f"{what}: refused by the flight controller (result {result} {_result_name(result)})",
                                command=command, result=result)
                    return False
                await asyncio.sleep(0.005)
        self._event("command_timeout", logging.ERROR, f"{what}: no acknowledgement", command=command)
        return False

    # -- background tasks --------------------------------------------------------------
    async def _housekeeping(self) -> None:
        """Mocap polling and vision forwarding, stream-loss watchdog, link statistics (1 Hz)."""
        last_stats = last_progress = 0.0
        while True:
            self.mocap.poll()
            self.link.keepalive()
            now = time.time()
            # while ticking, vision goes out from the tick on the sample clock; otherwise
            # (before control, in failsafe, with the attitude stream stalled) from here
            ticking = self._last_tick_wall is not None and now - self._last_tick_wall < VISION_IDLE_S
            if not ticking and now - self._last_vision_wall >= 1.0 / VISION_RATE_HZ and self._t_sample is not None:
                self._forward_vision(now, self.mocap.newest, self.mocap.newest_control_time)
            if self.phase.commanding and self._t_sample_wall is not None:
                silent = now - self._t_sample_wall
                if silent > max(STREAM_LOST_WARN_S, 3 * self.period_s) and not self._stream_lost_logged:
                    self._stream_lost_logged = True
                    self._event("attitude_stream_lost", logging.WARNING,
                                f"no attitude sample for {1e3 * silent:.0f} ms: no commands are being sent")
                if silent > STREAM_LOST_ABORT_S:
                    self._stop_commanding(f"attitude stream lost for {silent:.1f} s")
            if now - last_stats >= 1.0:
                last_stats = now
                self._log_stats()
            if self.progress is not None and now - last_progress >= 0.5:
                last_progress = now
                ticked = self.step.t_ticked
                t = ticked - self.session.t_start if ticked is not None and self.session.t_start is not None else 0.0
                print(f"progress t={t:.2f} phase={self.phase.value} commands={self.commands_sent}", file=self.progress, flush=True)
            await asyncio.sleep(HOUSEKEEPING_S)

    async def _busy_poll(self) -> None:
        """While commanding, and until no sample has come for SPIN_WINDOW_S, poll the link
        in a tight loop until a command has gone out or BUSY_SLICE_S has passed, then let
        the event loop run its other tasks once (they are late by at most the slice).

        The mocap socket is polled in the same loop: a lockstep SITL sends the step's mocap
        frame just before its attitude sample, and decoding it while that sample is on its
        way takes the decode off the sample-to-command path (the tick pairs it with the
        sample exactly as if it had been read then: it arrived before the sample). The
        work `_later` deferred is done here too, an item before each poll."""
        while True:
            if (self.phase.commanding and self._t_sample_wall is not None
                    and time.time() - self._t_sample_wall < SPIN_WINDOW_S):
                until, sent = time.perf_counter() + BUSY_SLICE_S, self.commands_sent
                while self.commands_sent == sent and time.perf_counter() < until:
                    if self._deferred:
                        self._run_deferred(1)
                    self.mocap.poll()
                    self.link.poll(wait_s=BUSY_SLICE_S if not self._deferred else 0.0)
                await asyncio.sleep(0)
            else:
                self._run_deferred()
                await asyncio.sleep(0.001)

    def _later(self, fn: Callable, *args) -> None:
        """Work that does not shape a command (vision forwarding, logging a status): with
        busy_wait, the busy loop does it, an item before each poll, so a sample that arrives
        meanwhile waits for one item at most instead of all of it; otherwise it is done now."""
        if self.busy_wait:
            self._deferred.append((fn, args))
        else:
            fn(*args)

    def _run_deferred(self, limit: int | None = None) -> None:
        for _ in range(len(self._deferred) if limit is None else min(limit, len(self._deferred))):
            fn, args = self._deferred.popleft()
            try:
                fn(*args)
            except Exception:  # as a message handler's: counted, reported, and the flight goes on
                self.handler_errors += 1
                log.exception("error in %s", fn.__name__)

    def _forward_vision(self, wall: float, sample, control_time: float | None) -> None:
        """A mocap sample, taken at `control_time` on the control clock, as
        VISION_POSITION_ESTIMATE, for PX4's own estimator (nothing while there is none)."""
        if sample is None:
            return
        self._last_vision_wall = wall
        t_us = round(control_time * 1e6) if control_time else 0
        self.link.send_vision(sample.position, sample.quaternion, t_us)

    def _log_stats(self) -> None:
        if self.flight_log is None:
            return
        s, m = self.link.stats(), self.mocap.stats
        self.flight_log.write("/link", self._t_ns(), {
            "t": self._t_ns() * 1e-9, "rx_msgs": s.rx_msgs, "rx_bytes": s.rx_bytes, "rx_errors": s.rx_errors,
            "rx_dropped": s.rx_dropped, "tx_msgs": s.tx_msgs, "mocap_rx": m.rx, "mocap_rejected": m.rejected_total,
            "commands_sent": self.commands_sent, "watchdog_events": self.watchdog_events,
        })

    # -- the flight --------------------------------------------------------------------
    async def _fly(self) -> None:
        self._set_phase(Phase.PREFLIGHT)
        try:
            requests = self.link.stream_requests(self.period_s)
        except ValueError as e:
            return self._abort(str(e))
        log.info("waiting for the flight controller on %s", self.link.conn)
        waited = time.monotonic()
        while self.fc_heartbeat_wall is None or self.link_fault:
            if self.link_fault:
                return self._abort(self.link_fault)
            if waited is not None and time.monotonic() - waited > NO_FC_WARN_S:
                waited = None
                log.warning("nothing from the flight controller on %s after %.0f s: %s", self.link.conn, NO_FC_WARN_S,
                            self.link.no_peer_hint())
            await asyncio.sleep(0.01)
        for command, params, what in requests:
            if not await self._command(command, *params, what=what):
                return self._abort(f"the flight controller refused {what}")
        problem = await self.link.verify_streams(self.period_s)
        if problem:
            return self._abort(problem)
        log.info("waiting for attitude and mocap")
        while self._t_sample is None or self.mocap.newest is None or self.mocap.age(self._fc_time_now()) > MOCAP_TIMEOUT_S:
            await asyncio.sleep(0.01)
        self._set_phase(Phase.ARMING)
        if not await self._command(mavcommon.MAV_CMD_COMPONENT_ARM_DISARM, 1, what="arm"):
            return self._abort("arming refused")
        while not self.fc_armed:
            await asyncio.sleep(0.005)
        self._set_phase(Phase.ENTERING_CONTROL)
        on_ground = self.mission.phases.start_on_ground
        await self.link.prepare_companion_control()
        if not await self._command(mavcommon.MAV_CMD_DO_SET_MODE, mavcommon.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                   px4_modes.MAIN_OFFBOARD, 0, what="companion control (OFFBOARD)"):
            return self._abort("companion control (OFFBOARD) refused")
        self.step.begin(self._t_sample, self.mocap.newest.position)
        self._control_wall = (time.perf_counter(), self._t_sample)
        self._stamp_ns = round(self._t_sample * 1e9)
        self._event("control_started", logging.INFO, "companion in control", on_ground=on_ground)
        self._set_phase(self.session.phase)
        self._stamp_ns = None
        # Control begins at the newest sample: answer it now, as the first tick (tau = 0),
        # rather than wait for the next (a lockstep flight controller is waiting for the
        # command of exactly that sample), unless it is already stale on the FC clock.
        if self._fc_time_now() - self._t_sample <= ATTITUDE_GAP_PERIODS * self.period_s:
            self.on_attitude(*self._newest_attitude)
        while self.phase.commanding and not self.session.ready_to_disarm and not self.session.finished:
            await asyncio.sleep(0.005)
        if self.session.ready_to_disarm:
            self._disarming = True
            if await self._command(mavcommon.MAV_CMD_COMPONENT_ARM_DISARM, 0, what="disarm"):
                self.session.disarmed()
                self._set_phase(Phase.DONE)
                self._event("mission_complete", logging.INFO, "landed and disarmed")
                return
            self._stop_commanding("disarm refused after landing")
        await self._request_failsafe()
        while self.fc_armed:  # the flight controller's failsafe flies until it disarms
            await asyncio.sleep(0.05)

    FORCE_DISARM_PARAM2 = 21196  # PX4 commander: MAV_CMD_COMPONENT_ARM_DISARM param2 forcing a disarm in the air

    async def _request_failsafe(self) -> None:
        """Stopped with a rotor out (FlightSession.failsafe_request): the flight controller's
        position hold cannot fly it, so tell it to terminate (forced disarm) or land."""
        request = self.session.failsafe_request
        if request == "terminate":
            await self._command(mavcommon.MAV_CMD_COMPONENT_ARM_DISARM, 0, self.FORCE_DISARM_PARAM2,
                                what="flight termination (rotor out)")
        elif request == "land":
            await self._command(mavcommon.MAV_CMD_DO_SET_MODE, mavcommon.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                px4_modes.MAIN_AUTO, px4_modes.SUB_AUTO_LAND, what="land (rotor out)")

    def _abort(self, reason: str) -> None:
        self.reason = reason
        log.error("mission aborted before control: %s", reason)
        self._event("aborted", logging.ERROR, reason=reason)

    async def run(self) -> RunResult:
        loop = asyncio.get_running_loop()
        log.info("loading the flight kernels")
        self.session.warm_up()  # before any link traffic: the first tick must be on time
        if self.flight_log is not None:
            handler = LogHandler(self.flight_log, self._t_ns)
            logging.getLogger().addHandler(handler)
        self.link.start(loop, self)
        stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, stop.set)
            except (NotImplementedError, RuntimeError):
                pass
        tasks = [asyncio.create_task(self._housekeeping())]
        if self.busy_wait:
            tasks.append(asyncio.create_task(self._busy_poll()))
        fly = asyncio.create_task(self._fly())
        stopper = asyncio.create_task(stop.wait())
        done, _ = await asyncio.wait({fly, stopper}, timeout=self.timeout_s, return_when=asyncio.FIRST_COMPLETED)
        if fly not in done:
            fly.cancel()
            self._stop_commanding("interrupted" if stopper in done else f"timeout after {self.timeout_s:.0f} s")
        for task in tasks + [stopper]:
            task.cancel()
        self._run_deferred()
        self._log_stats()
        if self.flight_log is not None:
            logging.getLogger().removeHandler(handler)
            self.flight_log.close()
        self.link.close()
        self.mocap.close()
        code = 0 if self.phase == Phase.DONE else 3
        return RunResult(code, self.phase.value, self.reason, self.stats())

    def stats(self) -> dict:
        s, m = self.link.stats(), self.mocap.stats
        flight = {}
        if self._control_wall is not None and self.step.t_ticked is not None:
            wall = time.perf_counter() - self._control_wall[0]
            flown = self.step.t_ticked - self._control_wall[1]
            flight = {"flight_s": flown, "flight_wall_s": wall, "realtime_factor": flown / wall if wall > 0 else None}
        return {"link_rx_msgs": s.rx_msgs, "link_rx_errors": s.rx_errors, "link_rx_dropped": s.rx_dropped,
                "commands_sent": self.commands_sent, "watchdog_events": self.watchdog_events,
                "mocap_rx": m.rx, "mocap_rejected": m.rejected_total, "mocap_lost": m.lost,
                "handler_errors": self.handler_errors, "attitude_samples_dropped": self.session.dropped_samples,
                "attitude_samples_out_of_order": self.out_of_order_samples, **flight}


def _result_name(result: int) -> str:
    """PX4's name of a command result (MAV_RESULT and vehicle_command_ack share the codes)."""
    return {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED", 5: "IN_PROGRESS",
            6: "CANCELLED"}.get(result, "?")
