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
"""

from __future__ import annotations

import errno
import fcntl
import os
import socket
from dataclasses import dataclass
from typing import Protocol

import serial

DEFAULT_BAUD = 921600
SERIAL_BACKLOG_BYTES = 64 * 1024  # bytes queued for a serial port before new writes are dropped
SOCKET_BUFFER_BYTES = 1 << 20
_MAX_DATAGRAM = 65535


class Transport(Protocol):
    """A non-blocking byte link (see the module docstring)."""

    packet_oriented: bool  # True: each chunk `read` returns is one datagram (frames never span chunks)
    tx_dropped: int  # writes dropped (no peer yet, buffer full, send error)

    def fileno(self) -> int: ...

    def read(self) -> list[tuple[bytes, object]]:
        """What has arrived: (chunk, source) pairs; source is the sender's address on UDP."""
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


class _Udp:
    packet_oriented = True

    def __init__(self, sock: socket.socket, peer: tuple[str, int] | None) -> None:
        self._sock = sock
        self.peer = peer
        self.tx_dropped = 0

    def fileno(self) -> int:
        return self._sock.fileno()

    @property
    def local_address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    def read(self) -> list[tuple[bytes, object]]:
        chunks = []
        while True:
            try:
                data, addr = self._sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return chunks
            except OSError:  # e.g. ECONNREFUSED reported for an earlier send: nothing to read
                return chunks
            chunks.append((data, addr))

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

    def read(self) -> list[bytes]:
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
        return [(bytes(data), None)] if data else []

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
