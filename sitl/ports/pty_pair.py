"""A pair of pseudo-terminals joined back to back: a null-modem serial cable in software.

The equivalent of `socat pty,raw,echo=0 pty,raw,echo=0`: two `os.openpty()` pairs, both
slaves in raw mode (no echo, no line discipline), and a relay thread copying bytes
master <-> master, so that what a program writes to one slave path the other reads from
the other. The SITL opens one end (`sitl serve --mavlink /dev/pts/N,921600`), the
companion the other, exactly as they would a UART; the baud rate each side sets is
accepted and not enforced (a PTY moves bytes as fast as they come).

    with PtyPair() as pty:
        fc_path, companion_path = pty.paths

The relay keeps a bounded backlog per direction (`BACKLOG_BYTES`); bytes beyond it,
written while nobody reads the other end, are dropped and counted in `dropped`.
"""

from __future__ import annotations

import errno
import os
import select
import threading
import tty

BACKLOG_BYTES = 1 << 20


class PtyPair:
    def __init__(self) -> None:
        self._masters: tuple[int, int] | None = None
        self._slaves: tuple[int, int] | None = None
        self._paths: tuple[str, str] | None = None
        self._wake_r = self._wake_w = -1
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.dropped = 0  # bytes dropped because the reading side did not keep up

    @property
    def paths(self) -> tuple[str, str]:
        """The two slave device paths (/dev/pts/N)."""
        if self._paths is None:
            raise RuntimeError("PtyPair is not open")
        return self._paths

    def open(self) -> "PtyPair":
        """Create the pair and start the relay."""
        a_master, a_slave = os.openpty()
        b_master, b_slave = os.openpty()
        for fd in (a_slave, b_slave):
            tty.setraw(fd)
        for fd in (a_master, b_master):
            os.set_blocking(fd, False)
        self._masters = (a_master, b_master)
        # The slaves stay open here, so a master never sees EIO while no program has the
        # path open (the relay then just accumulates, up to its backlog).
        self._slaves = (a_slave, b_slave)
        self._paths = (os.ttyname(a_slave), os.ttyname(b_slave))
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._relay, name="pty-relay", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the relay and close every descriptor."""
        if self._thread is None:
            return
        self._stop.set()
        os.write(self._wake_w, b"x")
        self._thread.join()
        self._thread = None
        for fd in (*self._masters, *self._slaves, self._wake_r, self._wake_w):
            os.close(fd)

    def __enter__(self) -> "PtyPair":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def _relay(self) -> None:
        a, b = self._masters
        pending = {a: bytearray(), b: bytearray()}  # bytes waiting to be written to that master
        other = {a: b, b: a}
        while not self._stop.is_set():
            writers = [fd for fd, buf in pending.items() if buf]
            readable, writable, _ = select.select([a, b, self._wake_r], writers, [])
            for fd in readable:
                if fd == self._wake_r:
                    continue
                data = _read(fd)
                room = BACKLOG_BYTES - len(pending[other[fd]])
                pending[other[fd]] += data[:room]
                self.dropped += max(0, len(data) - room)
            for fd in writable:
                try:
                    n = os.write(fd, pending[fd])
                except BlockingIOError:
                    continue
                del pending[fd][:n]


def _read(fd: int) -> bytes:
    try:
        return os.read(fd, 65536)
    except BlockingIOError:
        return b""
    except OSError as exc:
        if exc.errno == errno.EIO:
            return b""
        raise
