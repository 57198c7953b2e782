"""Periodic MAVLink streams: which message is due when (PX4's `MavlinkStream` intervals).

Pure bookkeeping on an integer-microsecond clock. Each stream has a default interval and
the interval a client set with MAV_CMD_SET_MESSAGE_INTERVAL (0 = back to the default,
-1 = off). A stream's nominal instants advance by exactly its interval; it fires at the
first grid instant at or after a nominal instant (the grid is the simulation's event
grid: whole plant steps and whole milliseconds, since ATTITUDE stamps whole ms), so
the average rate is the requested one even when the interval is not a whole number of
grid steps. A stream that could not fire on time (a clock that jumped) fires once, not
in a burst.
"""

from __future__ import annotations

from dataclasses import dataclass

INTERVAL_DEFAULT = 0  # SET_MESSAGE_INTERVAL param2 values with a special meaning
INTERVAL_OFF = -1
_UNKNOWN = object()


@dataclass
class _Stream:
    default_us: int
    interval_us: int | None  # None: off
    nominal_us: int  # next nominal instant


class StreamSchedule:
    def __init__(self, default_intervals_us: dict[int, int], grid_us: int, min_interval_us: int) -> None:
        """`default_intervals_us`: message id -> default interval (us), in firing priority
        order (streams due at the same instant come out in this order). `grid_us`: the
        event grid (us). `min_interval_us`: the shortest interval granted (faster requests
        are clamped to it)."""
        if grid_us <= 0 or min_interval_us < grid_us:
            raise ValueError(f"grid {grid_us} us and minimum interval {min_interval_us} us are inconsistent")
        self._grid = grid_us
        self._min = min_interval_us
        self._streams = {mid: _Stream(us, us, 0) for mid, us in default_intervals_us.items()}
        self._next_due: dict[tuple[int, ...] | None, int | None] = {}  # next_due_us answers until a stream changes

    def __contains__(self, msg_id: int) -> bool:
        return msg_id in self._streams

    def set_interval(self, msg_id: int, interval_us: float, now_us: int) -> None:
        """Apply SET_MESSAGE_INTERVAL (`interval_us`: > 0 interval, 0 default, -1 off) at
        `now_us`; the stream, if on, fires next one new interval after `now_us` (so an
        instant already sent is not sent again). KeyError for a message this schedule has
        no stream for."""
        s = self._streams[msg_id]
        self._next_due.clear()
        if interval_us == INTERVAL_OFF:
            s.interval_us = None
            return
        s.interval_us = s.default_us if interval_us == INTERVAL_DEFAULT else max(self._min, round(interval_us))
        s.nominal_us = now_us + s.interval_us

    def interval_us(self, msg_id: int) -> int | None:
        """The stream's interval (us), None when off."""
        return self._streams[msg_id].interval_us

    def restart(self, now_us: int) -> None:
        """Every stream that is on fires next at `now_us` (a new clock origin)."""
        self._next_due.clear()
        for s in self._streams.values():
            s.nominal_us = now_us

    def next_due_us(self, msg_ids: tuple[int, ...] | None = None) -> int | None:
        """The earliest firing instant of the given streams (all when None) that are on; None if none is."""
        best = self._next_due.get(msg_ids, _UNKNOWN)
        if best is not _UNKNOWN:
            return best
        best = None
        for mid, s in self._streams.items():
            if s.interval_us is None or (msg_ids is not None and mid not in msg_ids):
                continue
            t = self._fire_time(s)
            if best is None or t < best:
                best = t
        self._next_due[msg_ids] = best
        return best

    def pop_due(self, now_us: int) -> list[int]:
        """The streams due at or before `now_us`, in priority order; each is advanced to its
        next nominal instant."""
        first = self.next_due_us()
        if first is None or first > now_us:
            return []
        due = []
        for mid, s in self._streams.items():
            if s.interval_us is not None and self._fire_time(s) <= now_us:
                self._next_due.clear()
                due.append(mid)
                s.nominal_us += s.interval_us
                if self._fire_time(s) <= now_us:  # fell behind a jumped clock: no burst
                    s.nominal_us = now_us + s.interval_us
        return due

    def _fire_time(self, s: _Stream) -> int:
        return -(-s.nominal_us // self._grid) * self._grid
