"""Byte transports for MAVLink links (companion and SITL), and the connection strings that name them.

Connection strings follow pymavlink's style:

- `udpin:HOST:PORT` (or `udp:HOST:PORT`): listen on HOST:PORT; replies go to whoever
  sent the last HEARTBEAT (or, before any, the first valid message); nothing is sent
  before someone has. PORT 0 picks a free port. (pymavlink's udpin follows the last
  sender of any datagram: one stray datagram would steer the telemetry away.)
- `udpout:HOST:PORT`: send to HOST:PORT from an ephemeral port; replies are received on
  the same socket.
- `PATH[,BAUD]`, e.g. `/dev/pts/5,921600`: a serial device (default 921600 baud), raw.

All transports are non-blocking: `read()` returns what has arrived (a list of chunks:
one per UDP datagram, since a MAVLink frame never spans datagrams, or one chunk of serial
bytes) and `write()` never waits; what cannot be sent at once is dropped and counted
(a serial port keeps a bounded backlog first, as a UART's FIFO would).

Each chunk comes with its arrival time (Unix seconds, the clock of `time.time()`). On
Linux a UDP datagram carries the kernel's receive stamp (`SO_TIMESTAMPNS`), so the order
in which an attitude sample and a mocap frame arrived is known even when a stalled
process reads both at once (`companion.links.mocap_input` pairs them by it); elsewhere, and on
a serial line, the arrival time is when the bytes were read.
"""

from __future__ import annotations

import errno
import fcntl
import os
import socket
import struct
import sys
import time
from dataclasses import dataclass
from typing import Protocol

import serial

DEFAULT_BAUD = 921600
SERIAL_BACKLOG_BYTES = 64 * 1024  # bytes queued for a serial port before new writes are dropped
SOCKET_BUFFER_BYTES = 1 << 20
_MAX_DATAGRAM = 65535
# SO_TIMESTAMPNS (= SCM_TIMESTAMPNS) of asm-generic/socket.h, which x86-64 and arm use;
# Python's socket module does not export it
_SO_TIMESTAMPNS = 35 if sys.platform.startswith("linux") else None
_TIMESPEC = {16: struct.Struct("=qq"), 8: struct.Struct("=ii")}  # 64-bit and 32-bit time_t
_ANCILLARY_BYTES = 64


class Transport(Protocol):
    """A non-blocking byte link (see the module docstring)."""

    packet_oriented: bool  # True: each chunk `read` returns is one datagram (frames never span chunks)
    tx_dropped: int  # writes dropped (no peer yet, buffer full, send error)

    def fileno(self) -> int: ...

    def read(self) -> list[tuple[bytes, object, float]]:
        """What has arrived: (chunk, source, arrival time) triples; source is the
        sender's address on UDP, the arrival time Unix seconds (module docstring)."""
        ...

    def adopt(self, source: object) -> None:
        """The link found a valid message in a chunk from `source` (udpin replies there)."""
        ...

    def write(self, data: bytes) -> None: ...

    def flush(self) -> None: ...

    def close(self) -> None: ...

    def describe(self) -> str: ...


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection string."""

    kind: str  # "udpin" | "udpout" | "serial"
    host: str = ""
    port: int = 0
    path: str = ""
    baud: int = DEFAULT_BAUD


def parse_connection(text: str) -> Endpoint:
    """Parse a MAVLink connection string (module docstring); ValueError if malformed."""
    for prefix, kind in (("udpin:", "udpin"), ("udp:", "udpin"), ("udpout:", "udpout")):
        if text.startswith(prefix):
            host, port = _host_port(text[len(prefix):], text)
            return Endpoint(kind, host=host, port=port)
    if text.startswith("/"):
        path, _, baud = text.partition(",")
        if baud and not baud.isdigit():
            raise ValueError(f"{text!r}: baud rate must be a whole number")
        return Endpoint("serial", path=path, baud=int(baud) if baud else DEFAULT_BAUD)
    raise ValueError(f"{text!r}: expected udpin:HOST:PORT, udpout:HOST:PORT or a serial device PATH[,BAUD]")


def parse_udp_destination(text: str) -> tuple[str, int]:
    """`udpout:HOST:PORT` or `HOST:PORT` -> (host, port)."""
    body = text[len("udpout:"):] if text.startswith("udpout:") else text
    return _host_port(body, text)


def _host_port(body: str, text: str) -> tuple[str, int]:
    host, sep, port = body.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"{text!r}: expected HOST:PORT")
    return host, int(port)


def open_endpoint(ep: Endpoint) -> Transport:
    """Open the transport an endpoint names."""
    if ep.kind == "udpin":
        return UdpIn(ep.host, ep.port)
    if ep.kind == "udpout":
        return UdpOut(ep.host, ep.port)
    return SerialPort(ep.path, ep.baud)


def _udp_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, SOCKET_BUFFER_BYTES)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SOCKET_BUFFER_BYTES)
    sock.setblocking(False)
    return sock


def stamp_arrivals(sock: socket.socket) -> bool:
    """Ask the kernel to stamp each datagram `sock` receives with its arrival time;
    False where it cannot (then `receive_stamped` uses the time of reading)."""
    if _SO_TIMESTAMPNS is None or not hasattr(sock, "recvmsg"):
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def receive_stamped(sock: socket.socket, stamped: bool) -> tuple[bytes, object, float]:
    """One datagram from a non-blocking `sock`: (data, sender, arrival time in Unix
    seconds). Raises BlockingIOError when there is none."""
    if not stamped:
        data, addr = sock.recvfrom(_MAX_DATAGRAM)
        return data, addr, time.time()
    data, ancillary, _, addr = sock.recvmsg(_MAX_DATAGRAM, _ANCILLARY_BYTES)
    for level, kind, payload in ancillary:
        timespec = _TIMESPEC.get(len(payload))
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and timespec is not None:
            sec, nsec = timespec.unpack(payload)
            return data, addr, sec + 1e-9 * nsec
    return data, addr, time.time()


class _Udp:
    packet_oriented = True

    def __init__(self, sock: socket.socket, peer: tuple[str, int] | None) -> None:
        self._sock = sock
        self._stamped = stamp_arrivals(sock)
        self.peer = peer
        self.tx_dropped = 0

    def fileno(self) -> int:
        return self._sock.fileno()

    @property
    def local_address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def read(self) -> list[tuple[bytes, object, float]]:
        chunks = []
        while True:
            try:
                chunks.append(receive_stamped(self._sock, self._stamped))
            except (BlockingIOError, InterruptedError):
                return chunks
            except OSError:  # e.g. ECONNREFUSED reported for an earlier send: nothing to read
                return chunks

    def adopt(self, source: object) -> None:
        """udpout keeps its destination."""

    def write(self, data: bytes) -> None:
        if self.peer is None:
            self.tx_dropped += 1
            return
        try:
            self._sock.sendto(data, self.peer)
        except OSError:  # buffer full, peer unreachable: a datagram link loses it
            self.tx_dropped += 1

    def flush(self) -> None:
        """Datagrams are sent (or dropped) at once."""

    def close(self) -> None:
        self._sock.close()


class UdpIn(_Udp):
    """Listen on (host, port); reply to the peer the link adopts (see the module docstring)."""

    def __init__(self, host: str, port: int) -> None:
        sock = _udp_socket()
        sock.bind((host, port))
        super().__init__(sock, None)

    def adopt(self, source: object) -> None:
        self.peer = source

    def describe(self) -> str:
        host, port = self.local_address
        return f"udpin:{host}:{port}"


class UdpOut(_Udp):
    """Send to (host, port) from an ephemeral port; receive replies on it."""

    def __init__(self, host: str, port: int) -> None:
        sock = _udp_socket()
        sock.bind(("0.0.0.0", 0))
        super().__init__(sock, (host, port))

    def describe(self) -> str:
        return f"udpout:{self.peer[0]}:{self.peer[1]}"


class UdpSender:
    """A datagram destination (the mocap stream): send-only, losses counted."""

    def __init__(self, host: str, port: int) -> None:
        self._sock = _udp_socket()
        self.destination = (host, port)
        self.tx_dropped = 0

    def send(self, datagram: bytes) -> None:
        try:
            self._sock.sendto(datagram, self.destination)
        except OSError:
            self.tx_dropped += 1

    def describe(self) -> str:
        return f"{self.destination[0]}:{self.destination[1]}"

    def close(self) -> None:
        self._sock.close()


class SerialPort:
    """A serial device opened raw (pyserial), read and written without blocking."""

    packet_oriented = False

    def __init__(self, path: str, baud: int) -> None:
        self.path = path
        self.baud = baud
        self._port = serial.Serial(path, baudrate=baud, timeout=0, write_timeout=0)
        self._fd = self._port.fileno()
        flags = fcntl.fcntl(self._fd, fcntl.F_GETFL)
        fcntl.fcntl(self._fd, fcntl.F_SETFL, flags | os.O_NONBLOCK)
        self._backlog = bytearray()
        self.tx_dropped = 0

    def fileno(self) -> int:
        return self._fd

    def read(self) -> list[tuple[bytes, None, float]]:
        data = bytearray()
        while True:
            try:
                chunk = os.read(self._fd, 65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # EIO: the other end of a pseudo-terminal is closed
                if exc.errno != errno.EIO:
                    raise
                break
            if not chunk:
                break
            data += chunk
        return [(bytes(data), None, time.time())] if data else []

    def adopt(self, source: object) -> None:
        """A serial line has one peer."""

    def write(self, data: bytes) -> None:
        if len(self._backlog) + len(data) > SERIAL_BACKLOG_BYTES:
            self.tx_dropped += 1
        else:
            self._backlog += data
        self.flush()

    def flush(self) -> None:
        while self._backlog:
            try:
                n = os.write(self._fd, self._backlog)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise
                self._backlog.clear()  # nobody at the other end: the bytes are lost
                self.tx_dropped += 1
                return
            del self._backlog[:n]

    def close(self) -> None:
        self._port.close()

    def describe(self) -> str:
        return f"{self.path},{self.baud}"
