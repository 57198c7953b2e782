"""The motion-capture stream the SITL sends the companion (`[mocap]` of the scenario).

Frame n is taken at n / rate_hz on the simulation clock (rounded up to the event grid):
its position is the true one plus noise from the shared `Sensors` (drawn when the frame
is taken, so the noise sequence is the in-process simulation's when mocap runs at the
control rate), its quaternion the true attitude plus noise from a separate generator (so
the quaternion does not consume the attitude stream's noise). A frame inside a scheduled
dropout window is not taken at all; a taken frame is lost with `loss_probability` (from
its own generator, so losses do not shift the noise either). Frames that survive are
delivered `latency_s` after they were taken, in order, as 80-byte datagrams
(`companion.links.mocap_datagram`) stamped with the frame's sample time. `seq` numbers the
frames taken: a lost frame leaves a gap, a dropout none (no frame is taken; the time
stamps show the hole).

While the simulation clock is frozen (lockstep, before the flight starts) the SITL keeps
the stream alive with `repeat_newest`: the newest frame taken, again, under a new `seq`
(a repeated `seq` would count as out of order at the receiver), with its time and
position; the latency does not apply to it (time stands still).
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np

from companion.links import mocap_datagram
from sitl.scenario import MocapConfig
from sitl.sensing.sensors import Sensors


class _Frame(NamedTuple):  # a NamedTuple: one is built per frame
    seq: int
    time_us: int
    position: np.ndarray  # NED (m), with noise
    quaternion: np.ndarray  # w, x, y, z body -> NED, with noise

    body: int = 0

    def encode(self, seq: int | None = None) -> bytes:
        return mocap_datagram.encode(self.seq if seq is None else seq, self.time_us, self.position, self.quaternion,
                                     self.body)


class MocapStream:
    def __init__(self, config: MocapConfig, position_sensor: Sensors, attitude_sensor: Sensors,
                 loss_rng: np.random.Generator, grid_us: int, body: int = 0) -> None:
        """`position_sensor`: the shared sensors (position noise); `attitude_sensor`: a
        separate instance for the quaternion's noise; `grid_us`: the event grid (us);
        `body`: the rigid body id the datagrams carry (0: the multirotor; a deck's stream
        is a second instance)."""
        self.body = body
        self.config = config
        self._position = position_sensor
        self._attitude = attitude_sensor
        self._loss_rng = loss_rng
        self._grid = grid_us
        self._period_us = 1e6 / config.rate_hz
        self._latency_us = round(config.latency_s * 1e6)
        # dropout windows [start, end) in whole us (float sums like 0.1 + 0.2 would blur the ends)
        self._dropouts_us = [(round(start * 1e6), round((start + duration) * 1e6)) for start, duration in config.dropouts]
        self._frame = 0  # next frame number (sampling instant)
        self._frame_due_us = 0  # when frame `_frame` is taken (us, on the grid)
        self._seq = 0  # next seq
        self._in_flight: deque[tuple[int, _Frame]] = deque()  # (delivery time us, frame)
        self._newest: _Frame | None = None  # the newest frame taken and not lost
        self.frames_lost = 0
        self.frames_dropped_out = 0

    def _on_grid(self, t_us: float) -> int:
        return math.ceil(t_us / self._grid - 1e-9) * self._grid

    @property
    def period_us(self) -> float:
        return self._period_us

    def next_event_us(self) -> int:
        """When the next frame is taken or the next datagram is delivered (us)."""
        t = self._frame_due_us
        return min(t, self._in_flight[0][0]) if self._in_flight else t

    def take_due(self, now_us: int, position: np.ndarray, quaternion: np.ndarray) -> list[bytes]:
        """Take the frames due at `now_us` from the true `position` (NED, m) and
        `quaternion` (body -> NED), and return the datagrams due for delivery, in order."""
        while self._frame_due_us <= now_us:
            self._take(now_us, position, quaternion)
        out = []
        while self._in_flight and self._in_flight[0][0] <= now_us:
            out.append(self._in_flight.popleft()[1].encode())
        return out

    def repeat_newest(self) -> bytes | None:
        """The newest frame again under a new seq (frozen clock), None before the first;
        copies of it still in flight are dropped (this repeat delivered it)."""
        if self._newest is None:
            return None
        while self._in_flight and self._in_flight[0][1].seq <= self._newest.seq:
            self._in_flight.popleft()
        seq = self._seq
        self._seq += 1
        return self._newest.encode(seq)

    def _take(self, now_us: int, position: np.ndarray, quaternion: np.ndarray) -> None:
        self._frame += 1
        self._frame_due_us = self._on_grid(self._frame * self._period_us)
        if any(start <= now_us < end for start, end in self._dropouts_us):
            self.frames_dropped_out += 1
            return
        p = self._position.position(position)
        q, _ = self._attitude.attitude(quaternion)
        seq = self._seq
        self._seq += 1
        if self.config.loss_probability > 0.0 and self._loss_rng.random() < self.config.loss_probability:
            self.frames_lost += 1
            return
        self._newest = _Frame(seq, now_us, p, q, self.body)
        self._in_flight.append((self._on_grid(now_us + self._latency_us), self._newest))
