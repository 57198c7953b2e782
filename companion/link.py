"""The MAVLink link to the flight controller: the transport it owns, framing, statistics.

Connection strings follow pymavlink's style:

    udpin:0.0.0.0:14540      listen; replies go to whoever sent last
    udpout:127.0.0.1:14550   send there; replies arrive on the same socket
    /dev/ttyAMA0,921600      a serial line (also a PTY: /dev/pts/5,921600)

The link reads its socket or serial fd from the asyncio loop (`loop.add_reader`), feeds
the bytes to pymavlink's `parse_buffer` (robust parsing: a corrupt frame becomes a
BAD_DATA message, counted and dropped; the rest of the buffer still parses), and hands
every good message to the callback with the wall time it arrived. It never blocks the
loop. Received frames are also written to a pymavlink `.tlog` (8-byte big-endian Unix
microseconds + the raw frame) that `mavlogdump.py` reads.
"""

from __future__ import annotations

import asyncio
import os
import socket
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from firmware_bridge.protocol import make_mavlink


@dataclass
class LinkStats:
    rx_msgs: int = 0
    rx_bytes: int = 0
    rx_errors: int = 0  # frames that failed CRC, length or prefix checks
    rx_unknown: int = 0  # well-formed frames of message ids this dialect does not know
    rx_dropped: int = 0  # gaps in the sender's sequence numbers
    tx_msgs: int = 0
    tx_errors: int = 0
    _last_seq: dict[tuple[int, int], int] = field(default_factory=dict, repr=False)

    def count_sequence(self, src: tuple[int, int], seq: int) -> None:
        last = self._last_seq.get(src)
        if last is not None:
            gap = (seq - last - 1) % 256
            if gap < 128:  # a large negative jump is a restart, not 200 lost frames
                self.rx_dropped += gap
        self._last_seq[src] = seq


def parse_connection(conn: str) -> tuple[str, str, int]:
    """('udpin'|'udpout', host, port) or ('serial', device, baud)."""
    if conn.startswith(("udpin:", "udpout:", "udp:")):
        kind, _, rest = conn.partition(":")
        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"bad connection '{conn}': expected {kind}:HOST:PORT")
        return ("udpout" if kind == "udpout" else "udpin", host, int(port))
    if conn.startswith("/dev/") or conn.startswith("COM"):
        device, _, baud = conn.partition(",")
        if baud and not baud.isdigit():
            raise ValueError(f"bad connection '{conn}': expected DEVICE,BAUD")
        return ("serial", device, int(baud or 921600))
    raise ValueError(f"bad connection '{conn}': expected udpin:HOST:PORT, udpout:HOST:PORT or /dev/DEVICE,BAUD")


class _UdpTransport:
    def __init__(self, kind: str, host: str, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.listen = kind == "udpin"
        if self.listen:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((host, port))
            self.peer = None  # whoever sent last
        else:
            self.peer = (host, port)
        self.fd = self.sock.fileno()

    def read_all(self) -> list[bytes]:
        chunks = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return chunks
            except ConnectionRefusedError:  # ICMP from a peer not yet listening
                continue
            if self.listen:
                self.peer = addr
            chunks.append(data)

    def write(self, data: bytes) -> None:
        if self.peer is not None:
            try:
                self.sock.sendto(data, self.peer)
            except (BlockingIOError, ConnectionRefusedError):
                raise OSError("udp send failed") from None

    def close(self) -> None:
        self.sock.close()


class _SerialTransport:
    def __init__(self, device: str, baud: int) -> None:
        import serial  # pyserial

        self.port = serial.Serial(device, baud, timeout=0, write_timeout=0.05, exclusive=True)
        self.fd = self.port.fileno()

    def read_all(self) -> list[bytes]:
        try:
            data = os.read(self.fd, 65536)
        except (BlockingIOError, InterruptedError):
            return []
        return [data] if data else []

    def write(self, data: bytes) -> None:
        self.port.write(data)

    def close(self) -> None:
        self.port.close()


def open_transport(conn: str):
    kind, a, b = parse_connection(conn)
    return _SerialTransport(a, b) if kind == "serial" else _UdpTransport(kind, a, b)


class MavlinkLink:
    """A MAVLink endpoint on the asyncio loop. `on_message(msg, rx_wall_s)` is called for
    every good frame, in arrival order, from the loop's reader callback."""

    def __init__(self, conn: str, src_system: int, src_component: int,
                 on_message: Callable[[object, float], None], tlog_path: str | Path | None = None) -> None:
        self.conn = conn
        self.transport = open_transport(conn)
        self.stats = LinkStats()
        self.mav = make_mavlink(self, srcSystem=src_system, srcComponent=src_component)
        self._on_message = on_message
        self._tlog = open(tlog_path, "wb") if tlog_path else None
        self._loop: asyncio.AbstractEventLoop | None = None

    # `mav.send` writes packed frames here
    def write(self, data: bytes) -> None:
        try:
            self.transport.write(data)
            self.stats.tx_msgs += 1
        except OSError:
            self.stats.tx_errors += 1

    def send(self, msg) -> None:
        self.mav.send(msg)

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        loop.add_reader(self.transport.fd, self.poll)

    def poll(self) -> None:
        """Read and dispatch everything pending (also called before a tick to drain)."""
        for data in self.transport.read_all():
            now = time.time()
            self.stats.rx_bytes += len(data)
            for msg in self.mav.parse_buffer(data) or ():
                msg_id = msg.get_msgId()
                if msg_id < 0:
                    self.stats.rx_errors += 1
                    continue
                if msg.get_type().startswith("UNKNOWN"):
                    self.stats.rx_unknown += 1
                    continue
                self.stats.rx_msgs += 1
                self.stats.count_sequence((msg.get_srcSystem(), msg.get_srcComponent()), msg.get_seq())
                if self._tlog is not None:
                    self._tlog.write(struct.pack(">Q", int(now * 1e6)) + bytes(msg.get_msgbuf()))
                self._on_message(msg, now)

    def close(self) -> None:
        if self._loop is not None:
            self._loop.remove_reader(self.transport.fd)
        self.transport.close()
        if self._tlog is not None:
            self._tlog.close()
