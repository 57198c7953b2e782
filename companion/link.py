"""The companion's MAVLink link to the flight controller, on the asyncio loop.

The transport (`companion.transport`: UDP `udpin:`/`udpout:` or a serial device) and the
framing with its counters (`companion.mavlink_link`) are shared with the SITL; this
module puts them on the event loop: the loop's reader callback drains the transport,
every decodable message goes to `on_message(msg, arrival_s)` in arrival order (its
arrival time, Unix seconds: the kernel's receive stamp on UDP), and
`send` writes at once (a motor command must not wait for a batch). It never blocks the
loop. Received frames go to a pymavlink `.tlog` when one is given.
"""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Callable

from companion.mavlink_link import LinkCounters, MavlinkLink
from companion.transport import open_endpoint, parse_connection


class AsyncLink:
    def __init__(self, conn: str, src_system: int, src_component: int,
                 on_message: Callable[[object, float], None], tlog_path: str | Path | None = None) -> None:
        self.conn = conn
        self._tlog = open(tlog_path, "wb") if tlog_path else None
        self.transport = open_endpoint(parse_connection(conn))
        self._link = MavlinkLink(self.transport, src_system, src_component, self._tlog)
        self.mav = self._link.mav
        self._on_message = on_message
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def stats(self) -> LinkCounters:
        return self._link.counters

    @property
    def rx_errors(self) -> int:
        """Everything received that was not a usable message (bad frames, unknown ids, truncated)."""
        c = self._link.counters
        return c.rx_bad_data + c.rx_unknown_id + c.rx_truncated

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        loop.add_reader(self.transport.fileno(), self.poll)

    def poll(self) -> None:
        """Dispatch everything that has arrived."""
        for msg in self._link.receive():
            self._on_message(msg, msg._timestamp)

    def send(self, msg) -> None:
        self._link.send(msg, now=True)

    def close(self) -> None:
        if self._loop is not None:
            self._loop.remove_reader(self.transport.fileno())
        self.transport.close()
        if self._tlog is not None:
            self._tlog.close()
