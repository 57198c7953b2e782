"""The MCAP flight log every flight writes (real or simulated).

JSON messages with a registered jsonschema per channel (`companion.flightlog.schema.CHANNELS`), zstd
chunks, `publish_time = log_time` (PlotJuggler plots against publish time), nanosecond
stamps on an epoch recorded in the `flight` metadata record: "sim" (nanoseconds since a
simulation started), "fc-boot" (the flight controller's boot clock, which the companion
runtime uses as its control clock; in SITL that is simulation time, and the Unix time at
start is recorded too) or "unix". The writer flushes
the chunk in progress at least once a second, so a crash loses at most about a second
(`companion log recover` rewrites a cut-off file).

Writing is synchronous (~5 us a message) and done right after a tick's command has gone
out, so it overlaps the flight controller's work instead of delaying the command. (A
writer thread was tried: its GIL slices delayed ticks by up to the 5 ms switch interval,
and lockstep runs got slower.) mcap's own `Writer.add_message` costs ~15 us a message in
Python, more than the rest of a log write together, so `ChunkWriter` adds messages to the
chunk in one `struct.pack`, producing the same bytes (a test compares the files); chunks,
compression, indexes and the summary stay mcap's.

This is I/O at the edge: the controller never sees it.
"""

from __future__ import annotations

import itertools
import logging
import struct
import time
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from companion.flightlog.json_rows import encode_rows
from companion.flightlog.mcap_layout import MESSAGE_HEADER, MESSAGE_RECORD
from companion.flightlog.schema import CHANNELS, FOXGLOVE_LOG_SCHEMA, LOG_TOPIC, SCHEMA_VERSION

_OPTS = orjson.OPT_SERIALIZE_NUMPY
_F64 = np.dtype(np.float64)  # compared with, not np.float64 (a type: each comparison would build a dtype)
# a Message record's header (MESSAGE_RECORD) as a packed numpy record, for batches
_RECORD_DTYPE = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                          ("log_time", "<u8"), ("publish_time", "<u8")])


def _default(obj: Any) -> Any:
    """orjson serialises contiguous numpy arrays itself; everything else numpy goes here."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot log a {type(obj).__name__}")



class _MessageIndex(MessageIndex):
    """mcap's MessageIndex, its entries written in one `struct.pack` instead of two
    library calls each (the same bytes; a chunk of a flight log indexes thousands)."""

    def write(self, stream) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        n = len(self.records)
        stream.write4(n * 16)
        stream.write(struct.pack(f"<{2 * n}Q", *itertools.chain.from_iterable(self.records)))
        stream.finish_record()


class ChunkWriter(Writer):
    """mcap's chunked `Writer` with a faster `add_message`: the same bookkeeping (file
    statistics, the chunk's time range and message index) and the same record bytes as
    `Writer.add_message` + `ChunkBuilder.add_message` + `Message.write` of mcap 1.6,
    without their dozen Python calls a message. Should a later mcap rename the state it
    reaches into, the writer falls back to the library's own method."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        try:
            self._stats = self._Writer__statistics
            self._chunk = self._Writer__chunk_builder
            self._chunk_size = self._Writer__chunk_size
            self._finalize = self._Writer__finalize_chunk
            self._chunk.record_writer._buffer.tell
        except AttributeError:
            self._chunk = None

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        cb = self._chunk
        if cb is None:
            return super().add_message(channel_id, log_time, data, publish_time, sequence)
        st = self._stats
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        buf = cb.record_writer._buffer
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = _MessageIndex(channel_id=channel_id, records=[])
        index.records.append((log_time, buf.tell()))
        cb.num_messages += 1
        buf.write(MESSAGE_RECORD.pack(Opcode.MESSAGE, MESSAGE_HEADER + len(data), channel_id, sequence,
                                      log_time, publish_time))
        buf.write(data)
        if buf.tell() > self._chunk_size:
            self._finalize()

    def add_messages(self, channel_ids: np.ndarray, log_times: np.ndarray, datas: list[bytes],
                     sequences: np.ndarray) -> None:
        """`add_message` for a batch (publish time = log time; one array entry per message):
        the same bytes, the chunk closed after the same message, with the per-message work
        in numpy or C: the record headers packed as one structured array, one buffer write
        per chunk, the index extended per channel."""
        cb = self._chunk
        n = len(datas)
        if cb is None:
            for ch, t, data, seq in zip(np.asarray(channel_ids).tolist(), np.asarray(log_times).tolist(), datas,
                                        np.asarray(sequences).tolist()):
                super().add_message(ch, t, data, t, seq)
            return
        headers = np.empty(n, _RECORD_DTYPE)
        sizes = np.fromiter(map(len, datas), np.int64, n)
        headers["op"] = Opcode.MESSAGE
        headers["length"] = sizes + MESSAGE_HEADER
        headers["channel"] = channel_ids
        headers["sequence"] = sequences
        headers["log_time"] = headers["publish_time"] = log_times
        raw = headers.tobytes()
        size = MESSAGE_RECORD.size
        start = 0
        while start < n:
            buf = cb.record_writer._buffer
            base = buf.tell()
            ends = base + np.cumsum(sizes[start:] + size)
            # the chunk closes after the first record that ends past chunk_size, as add_message does
            stop = start + min(int(np.searchsorted(ends, self._chunk_size, side="right")) + 1, n - start)
            buf.write(b"".join(itertools.chain.from_iterable(
                zip([raw[i * size:(i + 1) * size] for i in range(start, stop)], datas[start:stop]))))
            times = headers["log_time"][start:stop]
            offsets = np.concatenate(([base], ends[:stop - start - 1]))
            lo, hi = int(times.min()), int(times.max())
            st = self._stats
            if st.message_count == 0 or lo < st.message_start_time:
                st.message_start_time = lo
            st.message_end_time = max(st.message_end_time, hi)
            st.message_count += stop - start
            if cb.num_messages == 0 or lo < cb.message_start_time:
                cb.message_start_time = lo
            cb.message_end_time = max(cb.message_end_time, hi)
            cb.num_messages += stop - start
            ch = headers["channel"][start:stop]
            for c in dict.fromkeys(ch.tolist()):  # in order of first appearance, as add_message creates them
                sel = ch == c
                st.channel_message_counts[c] += int(sel.sum())
                index = cb.message_indices.get(c)
                if index is None:
                    index = cb.message_indices[c] = _MessageIndex(channel_id=c, records=[])
                index.records.extend(zip(times[sel].tolist(), offsets[sel].tolist()))
            if buf.tell() > self._chunk_size:
                self._finalize()
            start = stop


EPOCHS = ("sim", "fc-boot", "unix")
LEVELS = {logging.DEBUG: 1, logging.INFO: 2, logging.WARNING: 3, logging.ERROR: 4, logging.CRITICAL: 5}


class FlightLog:
    def __init__(self, path: str | Path, epoch: str, metadata: dict[str, str] | None = None,
                 flush_interval_s: float = 1.0, chunk_size: int = 1 << 20) -> None:
        if epoch not in EPOCHS:
            raise ValueError(f"epoch must be one of {EPOCHS}")
        self.path = Path(path)
        self._fh = open(self.path, "wb")
        self._writer = ChunkWriter(self._fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="ehgo-companion")
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._flush_interval = flush_interval_s
        self._last_flush = time.monotonic()
        self.messages = 0
        meta = {"epoch": epoch, "schema_version": str(SCHEMA_VERSION)}
        meta.update({k: str(v) for k, v in (metadata or {}).items()})
        self._writer.add_metadata("flight", meta)
        self._closed = False

    # -- channels ------------------------------------------------------------------
    def _channel(self, topic: str) -> int:
        ch = self._channels.get(topic)
        if ch is None:
            schema = FOXGLOVE_LOG_SCHEMA if topic == LOG_TOPIC else CHANNELS[topic]
            sid = self._writer.register_schema(name=schema["title"], encoding="jsonschema", data=orjson.dumps(schema))
            ch = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[topic] = ch
            self._seq[ch] = 0
        return ch

    # -- writing -------------------------------------------------------------------
    def write(self, topic: str, t_ns: int, message: dict[str, Any]) -> None:
        """Write one message on a channel of `companion.flightlog.schema.CHANNELS` (registered on first use).
        float64 arrays in `message` are replaced by float32 copies (in the dict itself)."""
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._channel(topic)
        seq = self._seq[ch] = self._seq[ch] + 1
        for key, value in message.items():
            # float32 keeps 7 significant digits (0.1 um at 1 m, 1e-7 rad): ample for a
            # flight log, and the log is a third the size of float64's 17 digits
            if type(value) is np.ndarray and value.dtype == _F64:
                message[key] = value.astype(np.float32)
        self._writer.add_message(ch, t_ns, orjson.dumps(message, default=_default, option=_OPTS), t_ns, seq)
        self.messages += 1
        if time.monotonic() - self._last_flush >= self._flush_interval:
            self.flush()

    def write_ticks(self, t_ns: np.ndarray, channels: dict[str, dict[str, np.ndarray]]) -> None:
        """Write a recorded series at once: for each tick k (log time `t_ns[k]`), one message
        on each channel of `channels` in its order, the message's fields row k of the
        channel's columns (`companion.flightlog.json_rows`). The same file as `write` tick by
        tick with those rows (a per-row float64 array logged as float32; a per-row scalar as
        its dtype), in a third of the time (docs/carrier-platform.md)."""
        n = len(t_ns)
        ids, first_seq, encoded = [], [], []
        for topic, columns in channels.items():
            ch = self._channels.get(topic)
            if ch is None:
                ch = self._channel(topic)
            ids.append(ch)
            first_seq.append(self._seq[ch] + 1)
            self._seq[ch] += n
            encoded.append(encode_rows(columns))
        m = len(ids)
        # tick-major: tick k's message on every channel, then tick k + 1's
        seqs = np.add.outer(np.arange(n), first_seq).ravel()
        self._writer.add_messages(np.tile(ids, n), np.repeat(np.asarray(t_ns, np.int64), m),
                                  list(itertools.chain.from_iterable(zip(*encoded))), seqs)
        self.messages += n * m
        if time.monotonic() - self._last_flush >= self._flush_interval:
            self.flush()

    def text(self, t_ns: int, level: int, message: str, name: str = "companion") -> None:
        """A text line on `/log` (Foxglove Log schema); `level` is a `logging` level."""
        self.write(LOG_TOPIC, t_ns, {"timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
                                      "level": LEVELS.get(level, 2), "message": message, "name": name, "file": "", "line": 0})

    def event(self, t_ns: int, kind: str, **detail: Any) -> None:
        self.write("/event", t_ns, {"t": t_ns * 1e-9, "kind": kind, "detail": detail})

    def attach(self, t_ns: int, name: str, data: bytes, media_type: str = "text/plain") -> None:
        """Attach a file (the vehicle and scenario files a flight used)."""
        self._writer.add_attachment(create_time=t_ns, log_time=t_ns, name=name, media_type=media_type, data=data)

    def attach_files(self, **files: Path | None) -> None:
        """Attach the TOML files a flight was made of, each as `ROLE/NAME` (a vehicle file
        and its airframe may share a name): `attach_files(vehicle=..., mission=...)`."""
        for role, path in files.items():
            if path is not None:
                self.attach(0, f"{role}/{path.name}", path.read_bytes(), "application/toml")

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        self._writer.add_metadata(name, {k: str(v) for k, v in data.items()})

    def flush(self) -> None:
        self._writer.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._fh.close()

    def __enter__(self) -> "FlightLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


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
