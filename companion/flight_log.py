"""The MCAP flight log every flight writes (real or simulated).

JSON messages with a registered jsonschema per channel (`log_schema.CHANNELS`), zstd
chunks, `publish_time = log_time` (PlotJuggler plots against publish time), nanosecond
stamps on an epoch recorded in the `flight` metadata record: "sim" (nanoseconds since a
simulation started), "fc-boot" (the flight controller's boot clock, which the companion
runtime uses as its control clock; in SITL that is simulation time, and the Unix time at
start is recorded too) or "unix". The writer flushes
the chunk in progress at least once a second, so a crash loses at most about a second
(`companion log recover` rewrites a cut-off file). Serialisation and writing happen on a
thread of the log's own (see `FlightLog`).

This is I/O at the edge: the controller never sees it.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from mcap.writer import CompressionType, Writer

from companion.log_schema import CHANNELS, FOXGLOVE_LOG_SCHEMA, LOG_TOPIC, SCHEMA_VERSION

_OPTS = orjson.OPT_SERIALIZE_NUMPY


def _default(obj: Any) -> Any:
    """orjson serialises contiguous numpy arrays itself; everything else numpy goes here."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot log a {type(obj).__name__}")

EPOCHS = ("sim", "fc-boot", "unix")
LEVELS = {logging.DEBUG: 1, logging.INFO: 2, logging.WARNING: 3, logging.ERROR: 4, logging.CRITICAL: 5}


class FlightLog:
    """The writer. `write`, `text`, `event`, `attach` and `metadata` only queue: a thread
    of the log's own serialises and writes (orjson, mcap), so a control tick pays for a
    few array copies, not for JSON and compression; in lockstep the thread runs while the
    other process computes. Queued top-level arrays are copied at once (float64 as
    float32), so the caller may reuse its buffers. The queue is bounded: a producer far
    ahead of the disk waits. `close()` drains it and finishes the file."""

    MAX_QUEUED = 50_000
    POLL_S = 0.02  # the writer thread looks at the queue this often (producers do not signal it)

    def __init__(self, path: str | Path, epoch: str, metadata: dict[str, str] | None = None,
                 flush_interval_s: float = 1.0, chunk_size: int = 1 << 20) -> None:
        if epoch not in EPOCHS:
            raise ValueError(f"epoch must be one of {EPOCHS}")
        self.path = Path(path)
        self._fh = open(self.path, "wb")
        self._writer = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="ehgo-companion")
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._flush_interval = flush_interval_s
        self._last_flush = time.monotonic()
        self.messages = 0
        self.error: BaseException | None = None  # what stopped the writer thread, if anything
        meta = {"epoch": epoch, "schema_version": str(SCHEMA_VERSION)}
        meta.update({k: str(v) for k, v in (metadata or {}).items()})
        self._writer.add_metadata("flight", meta)
        self._queue: collections.deque = collections.deque()
        self._wake = threading.Event()
        self._closing = False
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"flight-log:{self.path.name}", daemon=True)
        self._thread.start()

    # -- the producer side (any thread) ----------------------------------------------
    def write(self, topic: str, t_ns: int, message: dict[str, Any]) -> None:
        """Queue one message on a channel of `log_schema.CHANNELS` (registered on first use).
        Top-level float64 arrays become float32 copies (in the dict itself): 7 significant
        digits (0.1 um at 1 m, 1e-7 rad) are ample for a flight log, and a third the size."""
        for key, value in message.items():
            if isinstance(value, np.ndarray):
                message[key] = value.astype(np.float32) if value.dtype == np.float64 else value.copy()
        self._put(("msg", topic, t_ns, message))

    def text(self, t_ns: int, level: int, message: str, name: str = "companion") -> None:
        """A text line on `/log` (Foxglove Log schema); `level` is a `logging` level."""
        self.write(LOG_TOPIC, t_ns, {"timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
                                      "level": LEVELS.get(level, 2), "message": message, "name": name, "file": "", "line": 0})

    def event(self, t_ns: int, kind: str, **detail: Any) -> None:
        self.write("/event", t_ns, {"t": t_ns * 1e-9, "kind": kind, "detail": detail})

    def attach(self, t_ns: int, name: str, data: bytes, media_type: str = "text/plain") -> None:
        """Attach a file (the vehicle and scenario files a flight used)."""
        self._put(("attach", t_ns, name, media_type, bytes(data)))

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        self._put(("meta", name, {k: str(v) for k, v in data.items()}))

    def flush(self) -> None:
        """Ask the writer to write out the chunk in progress (it also does, every second)."""
        self._put(("flush",))

    def _put(self, item: tuple) -> None:
        if self._closing:
            raise ValueError("flight log is closed")
        while len(self._queue) > self.MAX_QUEUED and self._thread.is_alive():
            time.sleep(0.001)
        self._queue.append(item)  # deque.append is atomic; no signal: waking a thread costs the producer

    def close(self) -> None:
        """Write everything queued and finish the file."""
        if self._closed:
            return
        self._closing = True
        self._wake.set()
        self._thread.join()
        self._closed = True
        if self.error is None:
            self._writer.finish()
        self._fh.close()

    def __enter__(self) -> "FlightLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the writer thread --------------------------------------------------------------
    def _run(self) -> None:
        try:
            while True:
                self._wake.wait(self.POLL_S)
                while self._queue:
                    self._apply(self._queue.popleft())
                    if time.monotonic() - self._last_flush >= self._flush_interval:
                        self._flush_now()
                if time.monotonic() - self._last_flush >= self._flush_interval:
                    self._flush_now()
                if self._closing and not self._queue:
                    return
        except BaseException as exc:  # keep it for close(); the flight itself carries on
            self.error = exc
            self._queue.clear()

    def _apply(self, item: tuple) -> None:
        kind = item[0]
        if kind == "msg":
            _, topic, t_ns, message = item
            ch = self._channel(topic)
            self._seq[ch] += 1
            self._writer.add_message(channel_id=ch, log_time=t_ns, publish_time=t_ns, sequence=self._seq[ch],
                                     data=orjson.dumps(message, default=_default, option=_OPTS))
            self.messages += 1
        elif kind == "attach":
            _, t_ns, name, media_type, data = item
            self._writer.add_attachment(create_time=t_ns, log_time=t_ns, name=name, media_type=media_type, data=data)
        elif kind == "meta":
            self._writer.add_metadata(item[1], item[2])
        elif kind == "flush":
            self._flush_now()

    def _flush_now(self) -> None:
        self._writer.flush()
        self._last_flush = time.monotonic()

    def _channel(self, topic: str) -> int:
        ch = self._channels.get(topic)
        if ch is None:
            schema = FOXGLOVE_LOG_SCHEMA if topic == LOG_TOPIC else CHANNELS[topic]
            sid = self._writer.register_schema(name=schema["title"], encoding="jsonschema", data=orjson.dumps(schema))
            ch = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[topic] = ch
            self._seq[ch] = 0
        return ch


class LogHandler(logging.Handler):
    """Mirror Python `logging` records into the flight log's `/log` channel."""

    def __init__(self, log: FlightLog, clock) -> None:
        super().__init__()
        self._log, self._clock = log, clock

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self._log.text(self._clock(), record.levelno, record.getMessage(), record.name)
        except Exception:  # a logging failure must never take the flight down
            self.handleError(record)
