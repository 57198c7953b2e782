"""`sitl serve`'s loop: the simulator on a MAVLink link and a mocap destination, paced in
lockstep or in real time (docs/interfaces.md, "SITL modes"; docs/sitl.md).

All simulation logic is in `sitl.simulator.Simulator`; this module does the I/O and the
timing. One thread, one `select` on the link and a wake-up pipe:

- **Frozen** (lockstep, before the vehicle is armed with a mode selected): simulation
  time stays 0; streams and mocap repeats go out on the wall clock.
- **Lockstep** (lockstep, the companion has control): for each attitude instant t_k,
  advance to t_k (the mocap datagrams due, then the attitude messages, go out), then wait
  for the MOTOR_COMMAND with `time_usec == t_k` (everything else that arrives is handled
  at t_k). If it does not come within `lockstep_timeout_s` of wall time the loop steps on
  without it, and keeps stepping at real-time pace (waiting at most one period for each
  next answer) until an answer comes in time again or the bridge hands back. With
  `busy_wait` (`sitl serve --busy-wait`, which `companion sim` uses in lockstep) the wait
  polls the link without sleeping for up to `SPIN_WINDOW_S` first
  (`companion.runtime.busy_wait`). The step's link counters and flushes are written after its
  outputs went out, while the companion works on them; its `/truth` and `/bridge_status`
  records one at a time while the wait polls, so a command that arrives meanwhile waits
  for one record at most (a backlog of more than `MAX_DEFERRED_RECORDS` is written at
  once).
- **Real time** (`--realtime`, or lockstep while nobody is in companion control):
  simulation time follows the wall clock from an anchor set on entry; the loop sleeps
  until the next event or until a message arrives, which is handled at the current plant
  step. A loop that falls more than `MAX_LAG_S` behind re-anchors (and says so on stderr).

Usage in-process (the constructor binds the sockets, so ports are known before serving):

    server = SitlServer(ServerConfig(...))
    thread = threading.Thread(target=server.serve); thread.start()
    print(server.ready_line)
    ...
    server.stop(); thread.join()
"""

from __future__ import annotations

import os
import select
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from sitl.scenario import Scenario, airframe_for
from companion.config.vehicle import Vehicle
from firmware_bridge.generated import ehgo_bridge as mavlink
from companion.runtime.busy_wait import SPIN_WINDOW_S, busy_wait_possible
from companion.links.transport import UdpSender, parse_connection, parse_udp_destination
from sitl.ports.mavlink import MavlinkPort
from sitl.ports.port import FlightControllerPort, MocapSender
from sitl.simulator import MAVLINK, Simulator
from sitl.sitl_log import SitlLog

DEFAULT_LOCKSTEP_TIMEOUT_S = 0.25
MAX_LAG_S = 0.5  # real-time pacing re-anchors when this far behind the wall clock
LINK_LOG_INTERVAL_S = 1.0
STOP_CHECK_S = 0.05  # lockstep over DDS: longest block in the port's wait before looking at stop()
MAX_DEFERRED_RECORDS = 8  # lockstep: log records left for the waits before they are written at once


@dataclass(frozen=True)
class ServerConfig:
    """What `sitl serve` runs: the scenario and vehicle (already with any command-line
    overrides applied), the MAVLink connection string, the mocap UDP destination, the seed,
    lockstep or real time, and the flight log path (None: no log)."""

    scenario: Scenario
    vehicle: Vehicle
    mavlink: str | None  # MAVLink connection string; None with `dds`
    mocap: str  # [udpout:]HOST:PORT for the datagrams, or "mavlink": on the MAVLink link (sitl.ports.mocap_relay)
    seed: int
    lockstep: bool = True
    log_path: Path | None = None
    lockstep_timeout_s: float = DEFAULT_LOCKSTEP_TIMEOUT_S
    busy_wait: bool = False  # lockstep: poll for the motor command instead of sleeping (companion.runtime.busy_wait)
    dds_domain: int | None = None  # speak PX4's uXRCE-DDS interface on this domain instead of MAVLink
    px4_release: str = "1.16"  # with dds: the release whose topics and types the emulated PX4 has
    px4_params: object | None = None  # sitl.flight_controller.parameters.Px4Parameters (None: set up for the vehicle)


class SitlServer:
    def __init__(self, config: ServerConfig) -> None:
        self.config = config
        if config.mavlink is None and config.dds_domain is None:
            raise ValueError("give a MAVLink connection, a DDS domain, or both (PX4 with both links)")
        if config.mavlink is not None:
            parse_connection(config.mavlink)  # a bad string fails before anything is opened
        if config.mocap == "mavlink":
            if config.mavlink is None or config.dds_domain is not None:
                raise ValueError("mocap over MAVLink needs the MAVLink link alone (--mavlink, without --dds)")
            mocap_destination = None
        else:
            mocap_destination = parse_udp_destination(config.mocap)
        self._link_kind = ("mavlink" if config.dds_domain is None else "dds" if config.mavlink is None
                           else "dds+mavlink")
        self._warm_up()  # also rejects a configuration the simulator cannot run, before anything is opened
        self.log = None
        if config.log_path:
            airframe = airframe_for(config.scenario, config.vehicle)
            self.log = SitlLog.open(config.log_path, config.scenario, config.vehicle, config.seed, airframe.path)
        self.sim = Simulator(config.vehicle, config.scenario, config.seed, frozen=config.lockstep, log=self.log,
                             link=self._link_kind, parameters=config.px4_params,
                             px4_release=None if config.dds_domain is None else config.px4_release)
        self.port: FlightControllerPort
        self.mocap: MocapSender
        if config.dds_domain is None:
            self.port = MavlinkPort(config.mavlink, self.sim)
        elif config.mavlink is None:
            from sitl.ports.dds import DdsPort

            self.port = DdsPort(config.dds_domain, config.px4_release, self.sim)
        else:
            from sitl.ports.dual import DualPort

            self.port = DualPort(config.mavlink, config.dds_domain, config.px4_release, self.sim)
        if mocap_destination is None:
            from sitl.ports.mocap_relay import MavlinkMocapRelay

            self.mocap = MavlinkMocapRelay(self.port.link)
        else:
            self.mocap = UdpSender(*mocap_destination)
        self.mocap_sent = 0
        self.handler_errors = 0
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self._wake_lock = threading.RLock()  # re-entrant: stop() may run in a signal handler
        self._boot_wall = time.monotonic()
        self._anchor: tuple[float, int] | None = None  # (wall s, sim us) of real-time pacing
        self._behind = False  # lockstep: the last answer did not come in time
        self._link_logged_at = 0.0
        # spinning suits a socket; over DDS the port's own wait blocks in C until a sample is in
        self._spin = config.busy_wait and config.lockstep and busy_wait_possible() and config.dds_domain is None
        self.sim.on_sample = self._send_outputs  # a mocap frame or attitude sample goes out as soon as it exists
        if self.log is not None:
            self.log.text(0, mavlink.MAV_SEVERITY_INFO, self.ready_line)

    @property
    def ready_line(self) -> str:
        """The line `sitl serve` prints on stdout once it serves."""
        mode = "lockstep" if self.config.lockstep else "realtime"
        return (f"sitl ready {self.port.describe()} mocap={self.mocap.describe()} mode={mode} "
                f"scenario={self.config.scenario.name} vehicle={self.config.vehicle.name} seed={self.config.seed}")

    def _warm_up(self) -> None:
        """Load (or compile) every kernel on a throwaway simulator of this configuration, so
        the first steps are not slow."""
        sim = Simulator(self.config.vehicle, self.config.scenario, self.config.seed, frozen=False, link=self._link_kind,
                        parameters=self.config.px4_params)
        sim.advance_to(sim.grid_us * 20)
        sim.plant.true_disturbances(0.0)  # what a /truth record adds

    # -- control ------------------------------------------------------------------------

    def stop(self) -> None:
        """Ask `serve` to return (thread- and signal-safe)."""
        self._stop.set()
        with self._wake_lock:
            if self._wake_w >= 0:  # not yet closed by serve()
                os.write(self._wake_w, b"x")

    def serve(self) -> None:
        """Run until `stop()`; then close the link, the mocap socket and the log."""
        try:
            while not self._stop.is_set():
                if self.sim.frozen:
                    self._frozen_step()
                    self._housekeeping()
                elif self.config.lockstep and self.sim.lockstep_session():
                    self._lockstep_step()  # does its housekeeping while the companion works
                else:
                    self._realtime_step()
                    self._housekeeping()
        finally:
            self._close()

    # -- the three paces --------------------------------------------------------------------

    def _frozen_step(self) -> None:
        self._anchor = None
        timeout = (self.sim.frozen_next_us() - self._frozen_clock_us()) * 1e-6
        _, msgs = self._receive(max(0.0, timeout))
        for msg in msgs:
            self._handle(msg)
        if self.sim.frozen:
            self.sim.frozen_tick(self._frozen_clock_us())
        self._send_outputs()

    def _lockstep_step(self) -> None:
        self._anchor = None
        t_k = self.sim.next_attitude_us()
        self.sim.advance_to(t_k)
        self._send_outputs()
        # counters and flushes while the companion works on this step; the log records in the wait
        self._housekeeping(records=self.log is not None and self.log.pending > MAX_DEFERRED_RECORDS)
        if not self.sim.lockstep_session():
            return
        period_s = (self.sim.next_attitude_us() - t_k) * 1e-6
        self._behind = not self._await_answer(t_k, period_s if self._behind else self.config.lockstep_timeout_s)

    def _await_answer(self, t_k: int, wait_s: float) -> bool:
        """Handle messages at t_k until the MOTOR_COMMAND for t_k (us) arrives (True), the
        companion session ends (True: nothing to wait for) or `wait_s` passes (False)."""
        deadline = time.monotonic() + wait_s
        spin_until = min(deadline, time.monotonic() + SPIN_WINDOW_S) if self._spin else 0.0
        while not self._stop.is_set():
            if time.monotonic() < spin_until:
                msgs = self.port.receive()
                if not msgs:
                    if self.log is not None and self.log.pending:
                        self.log.write_pending(limit=1)
                    continue
            else:
                if self.log is not None:
                    self.log.write_pending()  # before sleeping
                _, msgs = self._receive(max(0.0, deadline - time.monotonic()), answer=True)
            answered = False
            for msg in msgs:
                answered |= self._handle(msg) == t_k
            self._send_outputs()
            if answered or not self.sim.lockstep_session():
                return True
            if time.monotonic() >= deadline:
                return False
        return True

    def _realtime_step(self) -> None:
        if self._anchor is None:
            self._anchor = (time.monotonic(), self.sim.now_us)
        t_next = self.sim.next_event_us()
        woke, msgs = self._receive(max(0.0, self._wall_at(t_next) - time.monotonic()))
        if self._stop.is_set():
            return
        if woke:
            now = self.sim.floor_to_step(self._sim_at(time.monotonic()))
            self.sim.advance_to(min(max(now, self.sim.now_us), t_next))
            for msg in msgs:
                self._handle(msg)
        else:
            self.sim.advance_to(t_next)
        self._send_outputs()
        lag = time.monotonic() - self._wall_at(self.sim.now_us)
        if lag > MAX_LAG_S:
            note = f"{lag:.2f} s behind real time at t = {self.sim.now_s:.3f} s; re-anchoring"
            print(f"sitl: {note}", file=sys.stderr)
            if self.log is not None:
                self.log.text(self.sim.now_us, mavlink.MAV_SEVERITY_WARNING, note)
            self._anchor = (time.monotonic(), self.sim.now_us)

    # -- clocks -------------------------------------------------------------------------

    def _frozen_clock_us(self) -> int:
        return round((time.monotonic() - self._boot_wall) * 1e6)

    def _wall_at(self, t_us: int) -> float:
        wall0, sim0 = self._anchor
        return wall0 + (t_us - sim0) * 1e-6

    def _sim_at(self, wall: float) -> float:
        wall0, sim0 = self._anchor
        return sim0 + (wall - wall0) * 1e6

    # -- I/O ----------------------------------------------------------------------------------

    def _receive(self, timeout_s: float, answer: bool = False) -> tuple[bool, list]:
        """Wait up to `timeout_s` for input; (whether anything woke us, the messages received).
        `answer`: lockstep waiting for the companion's command; a port whose input arrives on
        threads of its own (DDS) then blocks in its own wait (no thread hop through a pipe),
        in slices short enough to see `stop()`."""
        if answer and hasattr(self.port, "wait"):  # a WaitingPort
            if self.port.wait(min(timeout_s, STOP_CHECK_S)):
                return True, self.port.receive()
            return self._stop.is_set(), []
        fds = self.port.filenos()
        readable, _, _ = select.select([*fds, self._wake_r], [], [], timeout_s)
        if self._wake_r in readable:
            os.read(self._wake_r, 4096)
        if not any(fd in readable for fd in fds):
            return bool(readable), []
        return True, self.port.receive()

    def _handle(self, msg) -> int | None:
        """Hand an input to the simulator; the sample time (us) of the motor command it
        carried, else None. A failure there is counted and reported, and the server carries
        on (one bad message must not take the vehicle down)."""
        try:
            return self.port.deliver(msg)
        except Exception as exc:  # flight software: report it and keep flying
            self.handler_errors += 1
            note = f"error handling {msg.get_type() if hasattr(msg, 'get_type') else msg[0]}: {exc!r}"
            print(f"sitl: {note}", file=sys.stderr)
            if self.log is not None:
                self.log.text(self.sim.now_us, mavlink.MAV_SEVERITY_ERROR, note)

    def _send_outputs(self) -> None:
        """Send the simulator's outputs in their order (MAVLink batched between mocap datagrams)."""
        for channel, payload in self.sim.take_outputs():
            if channel == MAVLINK:
                self.port.send(payload)
            else:
                self.port.flush()
                self.mocap.send(payload)
                self.mocap_sent += 1
        self.port.flush()

    def counters(self) -> dict[str, int]:
        """Link, message and mocap counters (also logged on /link)."""
        rx = self.sim.counters
        return {
            **self.port.counters(),
            "rx_nonfinite": rx.nonfinite, "rx_not_for_us": rx.not_for_us, "rx_ignored": rx.ignored,
            "rx_handler_errors": self.handler_errors,
            "mocap_tx": self.mocap_sent, "mocap_tx_dropped": self.mocap.tx_dropped,
            "mocap_lost": self.sim.mocap.frames_lost, "mocap_dropped_out": self.sim.mocap.frames_dropped_out,
        }

    def _housekeeping(self, records: bool = True) -> None:
        """Log the pending records (unless `records` is False), the link counters once a
        `LINK_LOG_INTERVAL_S`, and flush the log when due."""
        if self.log is None:
            return
        if records:
            self.log.write_pending()
        now = time.monotonic()
        if now - self._link_logged_at >= LINK_LOG_INTERVAL_S:
            self._link_logged_at = now
            self.log.link(self.sim.now_us, self.counters())
        self.log.tick()

    def _close(self) -> None:
        if self.log is not None:
            self.log.link(self.sim.now_us, self.counters())
            self.log.close()
        self.port.close()
        self.mocap.close()
        with self._wake_lock:
            os.close(self._wake_r)
            os.close(self._wake_w)
            self._wake_r = self._wake_w = -1
