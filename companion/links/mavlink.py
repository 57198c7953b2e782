"""The MAVLink link: MAVLink 2 framing over a transport (`companion.links.transport`), with
counters for what is dropped (`MavlinkLink`, used as is by the SITL), and the same link on
an asyncio loop for the companion (`AsyncLink`).

Received bytes go to pymavlink's `parse_buffer` with robust parsing (a frame that fails
its prefix, length, flags or CRC checks comes out as BAD_DATA instead of raising), chunk
by chunk. A well-framed message of an id the dialect does not know comes out as
UNKNOWN_<id>; both are counted and dropped here, so the caller only ever sees messages it
can decode. On a datagram link a frame never spans datagrams, so bytes left in the parser
at the end of a datagram are a truncated frame: counted and discarded, so they cannot eat
the start of the next datagram. Gaps in each sender's sequence numbers count as lost
frames. Each message carries its arrival time (Unix seconds, from the transport) in
`_timestamp`, where pymavlink's `mavutil` keeps its receive time. Received frames can
be written to a pymavlink `.tlog` (8-byte big-endian Unix microseconds of arrival + the
raw frame), which `mavlogdump.py` reads. Messages are sent with
`msg.pack(mav)` under this end's system and component ids, one sequence number each, and go out together at `flush()`:
on UDP as one datagram of up to `MAX_BATCH_BYTES` (as PX4's mavlink module batches its
UDP output), so an instant's telemetry costs one system call.

`AsyncLink` puts a `MavlinkLink` on the event loop: the loop's reader callback drains the
transport, every decodable message goes to `on_message(msg, arrival_s)` in arrival order,
and `send` writes at once (a motor command must not wait for a batch). It never blocks
the loop. Received frames go to a pymavlink `.tlog` when one is given.
"""

from __future__ import annotations

import asyncio
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Callable

from companion.links.transport import Transport, open_endpoint, parse_connection
from firmware_bridge.generated import ehgo_bridge as mavlink
from firmware_bridge.protocol import make_mavlink

MAX_BATCH_BYTES = 1400  # fits an Ethernet MTU with IP and UDP headers


@dataclass
class LinkCounters:
    rx_bytes: int = 0
    rx_msgs: int = 0  # decodable messages handed on
    rx_bad_data: int = 0  # BAD_DATA: bad prefix, length, flags or CRC
    rx_unknown_id: int = 0  # well-framed, but a message id the dialect does not know
    rx_truncated: int = 0  # a datagram ending inside a frame
    rx_lost: int = 0  # gaps in the senders' sequence numbers
    tx_msgs: int = 0
    tx_bytes: int = 0


class MavlinkLink:
    def __init__(self, transport: Transport, src_system: int, src_component: int, tlog: BinaryIO | None = None) -> None:
        self.transport = transport
        self.mav = make_mavlink(srcSystem=src_system, srcComponent=src_component)
        self.counters = LinkCounters()
        self._batch = bytearray()
        self._tlog = tlog
        self._last_seq: dict[tuple[int, int], int] = {}
        self._first = True

    def fileno(self) -> int:
        return self.transport.fileno()

    def receive(self) -> list[mavlink.MAVLink_message]:
        """Every decodable message that has arrived, in order."""
        out = []
        c = self.counters
        for chunk, source, arrival in self.transport.read():
            c.rx_bytes += len(chunk)
            steer = False
            for msg in self.mav.parse_buffer(chunk) or ():
                msg_id = msg.get_msgId()
                if msg_id == mavlink.MAVLINK_MSG_ID_BAD_DATA:
                    c.rx_bad_data += 1
                elif msg_id == mavlink.MAVLINK_MSG_ID_UNKNOWN:
                    c.rx_unknown_id += 1
                else:
                    c.rx_msgs += 1
                    # the reply address follows heartbeats (and the first message of all):
                    # a stray frame, even a well-formed one, must not steer the telemetry
                    steer |= msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT or self._first
                    self._first = False
                    self._count_sequence(msg)
                    msg._timestamp = arrival
                    if self._tlog is not None:
                        self._tlog.write(struct.pack(">Q", int(arrival * 1e6)) + bytes(msg.get_msgbuf()))
                    out.append(msg)
            if self.transport.packet_oriented and self.mav.buf_len() > 0:
                c.rx_truncated += 1
                self._reset_parser()
            if steer:
                self.transport.adopt(source)
        return out

    def send(self, msg: mavlink.MAVLink_message, now: bool = False, source=None) -> None:
        """Queue `msg` for the next `flush()` (which happens first if the batch is full);
        with `now`, send it and whatever is queued at once. `source`: the encoder (system,
        component, sequence) of another component sharing this link, as a router merges
        them (default: this link's own)."""
        source = source or self.mav
        data = msg.pack(source)
        source.seq = (source.seq + 1) % 256
        self.counters.tx_msgs += 1
        self.counters.tx_bytes += len(data)
        if now and not self._batch:  # the common case of a command: no copy into the batch
            self.transport.write(data)
            self.transport.flush()
            return
        if len(self._batch) + len(data) > MAX_BATCH_BYTES:
            self.flush()
        self._batch += data
        if now:
            self.flush()

    def flush(self) -> None:
        """Write what `send` queued, and whatever the transport still holds."""
        if self._batch:
            self.transport.write(bytes(self._batch))
            self._batch.clear()
        self.transport.flush()

    def _count_sequence(self, msg: mavlink.MAVLink_message) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        last = self._last_seq.get(src)
        if last is not None:
            gap = (msg.get_seq() - last - 1) % 256
            if gap < 128:  # a large jump back is the sender restarting, not 200 lost frames
                self.counters.rx_lost += gap
        self._last_seq[src] = msg.get_seq()

    def _reset_parser(self) -> None:
        """Drop a partial frame (pymavlink keeps it in its buffer awaiting more bytes)."""
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2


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
