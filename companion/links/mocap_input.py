"""Motion-capture input: the newest valid sample, with counters for everything rejected.

Samples come as UDP datagrams (`companion.links.mocap_datagram`) on a socket this module owns,
or as MAVLink VISION_POSITION_ESTIMATE / ATT_POS_MOCAP (the multirotor) and LANDING_TARGET (a
second body, `target_num` its id) handed in by the link. Invalid
datagrams are dropped and counted by reason; sequence gaps count as lost samples.

Sample times live on the sender's clock (Unix time from a relay, simulation time from the
SITL). `ClockMap` maps them onto the flight controller's clock (the control clock): each
sample is paired with the first attitude sample that follows its arrival
(`note_attitude`), and the smallest such offset (the delay floor) is kept. The age of the
newest sample is then judged on the control clock at every attitude sample, in real time
and in lockstep alike; it may read up to one attitude period young, never old.

Arrival is the kernel's receive stamp of the datagram (`companion.links.transport`), compared
with the attitude sample's own: a sample is released to the controller, and paired, only
at the first attitude sample that arrived after it. A process that stalls (preempted,
stopped) and then reads a backlog of attitude samples and mocap frames together
therefore still gives each tick the frame that had arrived before its sample, not one
from a later instant: fed to a high-gain observer, a frame 30 ms ahead of its tick made
the rotor-failure detector isolate a healthy rotor, and it pulled the delay floor below
zero (docs/design-notes.md). On a serial MAVLink line the attitude's arrival is when it
was read, so there a stall longer than a period can still pair a frame early.
"""

from __future__ import annotations

import socket
import time
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20.common import MAV_FRAME_LOCAL_NED

from companion.links import mocap_datagram
from companion.links.mocap_datagram import MocapDecodeError, MocapSample
from companion.models.rotation import quat_from_euler
from companion.links.transport import receive_stamped, stamp_arrivals

# the mocap samples another sender may put on the flight controller's link (`accept_mavlink`):
# the multirotor's own body, and a second body (a deck) as a landing target
MOCAP_MESSAGES = ("VISION_POSITION_ESTIMATE", "ATT_POS_MOCAP", "LANDING_TARGET")
MAX_PENDING = 256  # samples kept while no attitude sample comes to release them (the oldest go)


class ClockMap:
    """Offset from a sender's clock to the control clock: the minimum of
    `(control time at receipt) - (sample time)` over the last one to two blocks of
    `block` samples (O(1) per sample; old minima age out, so a drifting clock is followed)."""

    def __init__(self, block: int = 128) -> None:
        self._block = block
        self._n = 0
        self._current = float("inf")
        self._previous = float("inf")
        self.offset: float | None = None

    def observe(self, sample_time: float, control_time_at_receipt: float) -> None:
        self._current = min(self._current, control_time_at_receipt - sample_time)
        self._n += 1
        if self._n == self._block:
            self._previous, self._current, self._n = self._current, float("inf"), 0
        self.offset = min(self._previous, self._current)

    def to_control(self, sample_time: float) -> float:
        return sample_time + (self.offset or 0.0)


@dataclass
class MocapStats:
    rx: int = 0
    lost: int = 0
    rejected: Counter = field(default_factory=Counter)  # reason -> count

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


class MocapInput:
    def __init__(self, bind: str | None, target_body: int | None = None) -> None:
        """`bind` is "HOST:PORT" for the UDP datagrams (None: MAVLink input only).
        `target_body`: the id of a second rigid body in the datagrams (a deck to land on,
        mission [landing] target_body), whose samples go to `self.target`; datagrams of
        other bodies are counted and dropped. The multirotor's own are bodies 0 and 1."""
        self.target_body = target_body
        self.target: MocapInput | None = MocapInput(None) if target_body is not None else None
        self.stats = MocapStats()
        self.newest: MocapSample | None = None  # the newest sample released by an attitude sample
        self.newest_control_time: float | None = None  # newest sample's time on the control clock
        self.fresh = False  # a sample was released since the last `take()`
        self.clock = ClockMap()
        self._last_seq: int | None = None
        # (arrival time, sample) accepted and not yet released by an attitude sample
        self._pending: deque[tuple[float, MocapSample]] = deque(maxlen=MAX_PENDING)
        self.sock = None
        self._stamped = False
        if bind:
            host, _, port = bind.rpartition(":")
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self.sock.bind((host or "0.0.0.0", int(port)))
            self.sock.setblocking(False)
            self._stamped = stamp_arrivals(self.sock)

    def poll(self) -> None:
        """Read every pending datagram. The runtime calls this before each tick and from its
        housekeeping; the socket is deliberately not on the event loop, so a datagram does
        not wake the process by itself (in lockstep, the mocap datagram of a step arrives
        just before its attitude sample, and one wake-up per step is enough)."""
        if self.sock is None:
            return
        while True:
            try:
                data, _, arrival = receive_stamped(self.sock, self._stamped)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.stats.rejected["socket"] += 1
                return
            try:
                self.route(mocap_datagram.decode(data), arrival)
            except MocapDecodeError as err:
                self.stats.rejected[err.reason] += 1

    def route(self, sample: MocapSample, arrival: float) -> None:
        """A decoded datagram to the input of its body (see `__init__`)."""
        if sample.body in mocap_datagram.OWN_BODIES:
            self.accept(sample, arrival)
        elif self.target is not None and sample.body == self.target_body:
            self.target.accept(sample, arrival)
        else:
            self.stats.rejected["other_body"] += 1

    def accept(self, sample: MocapSample, arrival: float) -> None:
        """A decoded sample that arrived at `arrival` (Unix s); released at the first
        attitude sample that arrives after it."""
        if self._last_seq is not None:
            gap = (sample.seq - self._last_seq - 1) & 0xFFFFFFFF
            if gap >= 0x80000000:  # older than the newest: out of order, ignore
                self.stats.rejected["out_of_order"] += 1
                return
            self.stats.lost += gap
        self._last_seq = sample.seq
        self.stats.rx += 1
        self._pending.append((arrival, sample))

    def note_attitude(self, control_time: float, arrival: float) -> None:
        """An attitude sample of `control_time` arrived at `arrival` (Unix s): pair it
        with the samples that arrived before it, release the newest of them to `take`,
        and place that on the control clock."""
        pending = self._pending
        released = None
        while pending and pending[0][0] <= arrival:
            released = pending.popleft()[1]
            self.clock.observe(released.time_usec * 1e-6, control_time)
        if released is not None:
            self.newest, self.fresh = released, True
        if self.newest is not None:
            self.newest_control_time = self.clock.to_control(self.newest.time_usec * 1e-6)
        if self.target is not None:
            self.target.note_attitude(control_time, arrival)

    def accept_mavlink(self, msg) -> None:
        """A MAVLink mocap sample. The multirotor's own body: VISION_POSITION_ESTIMATE (usec,
        x, y, z, roll, pitch, yaw) or ATT_POS_MOCAP (time_usec, q, x, y, z). Another body (the
        deck): LANDING_TARGET, MAVLink's message for a landing target's position, with
        `target_num` its body id (so at most 255 over MAVLink), `frame` MAV_FRAME_LOCAL_NED,
        `position_valid` 1 and x, y, z (and q when it is a unit quaternion) in the mocap's NED
        frame; it goes to `self.target` when `target_num` is the target body, else it is
        counted and dropped, as a datagram of another body is. Non-finite samples, and a
        LANDING_TARGET without a valid local NED position, are rejected and counted."""
        kind = msg.get_type()
        into = self
        if kind == "LANDING_TARGET":
            if not msg.position_valid or msg.frame != MAV_FRAME_LOCAL_NED:
                self.stats.rejected["landing_target_not_local_ned"] += 1
                return
            if self.target is None or msg.target_num != self.target_body:
                self.stats.rejected["other_body"] += 1
                return
            into, t_us = self.target, msg.time_usec
            values = (msg.x, msg.y, msg.z)
        elif kind == "VISION_POSITION_ESTIMATE":
            values = (msg.x, msg.y, msg.z, msg.roll, msg.pitch, msg.yaw)
            t_us = msg.usec
        else:
            values = (msg.x, msg.y, msg.z, *msg.q)
            t_us = msg.time_usec
        if not np.all(np.isfinite(values)):
            into.stats.rejected["nonfinite"] += 1
            return
        if kind == "VISION_POSITION_ESTIMATE":
            q = quat_from_euler(msg.roll, msg.pitch, msg.yaw)
        elif kind == "LANDING_TARGET":
            q = np.array(msg.q, float)
            q = q if np.all(np.isfinite(q)) and abs(float(q @ q) - 1.0) < 1e-3 else None
        else:
            q = np.array(msg.q, float)
        seq = 0 if into._last_seq is None else (into._last_seq + 1) & 0xFFFFFFFF
        arrival = getattr(msg, "_timestamp", None) or time.time()  # set by companion.links.mavlink
        body = msg.target_num if kind == "LANDING_TARGET" else 0
        into.accept(MocapSample(seq, int(t_us), np.array([msg.x, msg.y, msg.z], float), q, body), arrival)

    def take(self) -> MocapSample | None:
        """The newest sample if it is new since the last call, else None."""
        if not self.fresh:
            return None
        self.fresh = False
        return self.newest

    def age(self, control_time: float) -> float:
        """Age (s) of the newest sample at `control_time`; infinite when there is none."""
        if self.newest_control_time is None:
            return float("inf")
        return max(0.0, control_time - self.newest_control_time)

    def age_on(self, clock: ClockMap, control_time: float) -> float:
        """Age (s) of the newest sample at `control_time`, placed on the control clock with
        another body's `clock` (the same mocap system stamps every body, so the multirotor's
        map shows a second body's extra latency); infinite when there is none."""
        if self.newest is None:
            return float("inf")
        return max(0.0, control_time - clock.to_control(self.newest.time_usec * 1e-6))

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
