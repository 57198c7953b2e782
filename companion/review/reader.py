"""Flight log (MCAP) -> per-channel numpy columns, tolerant of what a log lacks.

    flight = read_flight("flight.mcap", fields=REVIEW_FIELDS)
    truth = flight.get("/truth")            # None when the log has no /truth
    if truth is not None and truth.has("position"):
        p = truth.num("position")           # (n, 3) float64, NaN where a message lacks it

One sequential pass over the memory-mapped file; only the wanted channels are decoded
(`companion.review.decode`), chunk by chunk. A file cut off by a crash or power loss is
read up to its last complete chunk and says so (`FlightData.cut_off`); a file that is not
a flight log raises `LogError` with one line saying what is wrong.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from companion.flightlog.schema import CHANNELS, LOG_TOPIC, SCHEMA_VERSION
from companion.review.decode import ChannelDecoder
from companion.flightlog.mcap_layout import MESSAGE_FIELDS
from companion.review.records import (
    Chunk, LogError, McapScan, Op, indexed_messages, map_file, read_attachment, read_channel,
    read_metadata, read_schema, walk_chunk, MESSAGE_HEADER,
)
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor

KNOWN_TOPICS = frozenset(CHANNELS) | {LOG_TOPIC}


@dataclass
class Channel:
    """One channel's messages as columns (in the order of their `t`)."""

    topic: str
    schema: str
    log_time_ns: np.ndarray
    columns: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.log_time_ns)

    @property
    def t(self) -> np.ndarray:
        """Sample time (s, log epoch): the message's `t`, else its log time."""
        t = self.columns.get("t")
        if t is None or t.dtype == object:
            return self.log_time_ns * 1e-9
        return t

    def has(self, name: str) -> bool:
        """The field exists and has at least one value."""
        col = self.columns.get(name)
        if col is None or len(col) == 0:
            return False
        if col.dtype == object:
            return any(v is not None for v in col)
        if col.dtype == bool:
            return True
        return col.size > 0 and not np.isnan(col).all()

    def num(self, name: str) -> np.ndarray:
        """The field as float64 (raises `LogError` if it holds strings or objects)."""
        col = self.columns.get(name)
        if col is None:
            raise LogError(f"{self.topic}: no field {name!r}")
        if col.dtype == object:
            raise LogError(f"{self.topic}.{name}: not numeric (wrong schema)")
        return col.astype(np.float64, copy=False)

    def flag(self, name: str) -> np.ndarray:
        """The field as booleans (numbers: non-zero)."""
        col = self.columns.get(name)
        if col is None:
            return np.zeros(len(self), bool)
        if col.dtype == bool:
            return col
        if col.dtype == object:
            return np.array([bool(v) for v in col])
        return np.nan_to_num(col) != 0

    def text(self, name: str) -> list:
        """The field as a list of Python values (strings, dicts, numbers)."""
        col = self.columns.get(name)
        if col is None:
            return [None] * len(self)
        return col.tolist()


@dataclass
class Attachment:
    name: str
    media_type: str
    data: bytes = field(repr=False)


@dataclass
class FlightData:
    """What `read_flight` found in a log."""

    path: Path
    metadata: dict[str, dict[str, str]]
    attachments: list[Attachment]
    channels: dict[str, Channel]
    counts: dict[str, int]  # every topic in the file -> messages read (decoded or not)
    schemas: dict[str, str]  # topic -> schema name
    size: int = 0
    end: int = 0  # offset past the last complete record
    finished: bool = True
    cut_off: str | None = None  # why the log ends early (None for a finished log)
    warnings: list[str] = field(default_factory=list)
    label: str = ""

    def get(self, topic: str) -> Channel | None:
        ch = self.channels.get(topic)
        return ch if ch is not None and len(ch) else None

    @property
    def flight(self) -> dict[str, str]:
        return self.metadata.get("flight", {})

    @property
    def epoch(self) -> str | None:
        return self.flight.get("epoch")

    @property
    def bytes_unread(self) -> int:
        return self.size - self.end

    @property
    def last_time_ns(self) -> int | None:
        ends = [int(c.log_time_ns.max()) for c in self.channels.values() if len(c)]
        return max(ends) if ends else None


FieldSpec = Mapping[str, Iterable[str] | None]


def read_flight(path: str | Path, fields: FieldSpec | None = None, label: str | None = None) -> FlightData:
    """Read a flight log. `fields`: topic -> the fields to decode (None: all of them);
    topics not named are only counted. Without `fields`, every known channel is decoded."""
    path = Path(path)
    buf, handle = map_file(path)
    try:
        return _read(path, buf, fields, label)
    finally:
        del buf
        if handle is not None:
            try:
                handle.close()
            except BufferError:  # a numpy view still refers to it; the GC will close it
                pass


def _read(path: Path, buf: memoryview, fields: FieldSpec | None, label: str | None) -> FlightData:
    want = {t: None for t in KNOWN_TOPICS} if fields is None else {t: (None if f is None else frozenset(f)) for t, f in fields.items()}
    scan = McapScan(buf, name=str(path))
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str, str]] = {}  # id -> topic, encoding, schema name
    decoders: dict[int, ChannelDecoder] = {}
    loose: dict[int, list[tuple[int, bytes]]] = {}
    counts: dict[int, int] = {}
    metadata: dict[str, dict[str, str]] = {}
    attachments: list[Attachment] = []
    warnings: list[str] = []

    def add_channel(content) -> None:
        ch = read_channel(content)
        channels[ch.id] = (ch.topic, ch.message_encoding, schemas.get(ch.schema_id, ""))
        counts.setdefault(ch.id, 0)
        if ch.topic in want and ch.id not in decoders:
            if ch.message_encoding != "json":
                warnings.append(f"channel {ch.topic} is encoded as {ch.message_encoding!r}, not json: not read")
            else:
                decoders[ch.id] = ChannelDecoder(ch.topic, want[ch.topic])

    def decompress(chunk: Chunk) -> bytes | LogError:
        try:
            return chunk.decompress()
        except LogError as exc:
            return exc

    # chunks are decompressed one ahead, in a thread (zstd and the decoding kernel both
    # release the GIL), and decoded here in file order
    pool = ThreadPoolExecutor(max_workers=1)
    queue: deque[tuple[Chunk, Future]] = deque()

    def submit(chunk: Chunk) -> None:
        queue.append((chunk, pool.submit(decompress, chunk)))
        if len(queue) > 2:
            flush_chunk(*queue.popleft())

    def flush_chunk(chunk: Chunk, future: Future) -> None:
        data = future.result()
        if isinstance(data, LogError):
            warnings.append(f"{data}: skipped")
            return
        raw = np.frombuffer(data, dtype=np.uint8)
        index = indexed_messages(chunk, data)
        if index is None:
            index = _walk(data, schemas, add_channel)
        for cid, (times, starts, ends) in index.items():
            counts[cid] = counts.get(cid, 0) + len(times)
            dec = decoders.get(cid)
            if dec is not None:
                dec.feed(raw, starts, ends, times)
            elif cid not in channels:
                raise LogError(f"{path}: chunk at byte {chunk.offset} has messages on channel {cid}, which was never defined")

    try:
        _walk_records(scan, buf, path, schemas, add_channel, decoders, loose, counts, metadata, attachments, submit)
        while queue:
            flush_chunk(*queue.popleft())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    for cid, msgs in loose.items():
        decoders[cid].feed_bytes(msgs)
    return _finish(path, buf, scan, channels, schemas, decoders, counts, metadata, attachments, warnings, label)


def _walk_records(scan, buf, path, schemas, add_channel, decoders, loose, counts, metadata, attachments, submit) -> None:
    """The top-level records in file order; complete chunks go to `submit`."""
    pending: Chunk | None = None
    for op, offset, start, stop in scan.records():
        if pending is not None and op != Op.MESSAGE_INDEX:
            submit(pending)
            pending = None
        if scan.data_end:  # the summary section only repeats what the data section had
            continue
        content = buf[start:stop]
        try:
            if op == Op.CHUNK:
                pending = Chunk.parse(buf, offset, start, stop)
            elif op == Op.MESSAGE_INDEX:
                if pending is not None:
                    pending.add_index(buf, start, stop)
            elif op == Op.SCHEMA:
                s = read_schema(content)
                schemas[s.id] = s.name
            elif op == Op.CHANNEL:
                add_channel(content)
            elif op == Op.MESSAGE:
                cid, _seq, log_time, _pub = MESSAGE_FIELDS.unpack_from(buf, start)
                counts[cid] = counts.get(cid, 0) + 1
                if cid in decoders:
                    loose.setdefault(cid, []).append((log_time, bytes(buf[start + MESSAGE_HEADER:stop])))
            elif op == Op.METADATA:
                m = read_metadata(content)
                metadata.setdefault(m.name, {}).update(m.metadata)
            elif op == Op.ATTACHMENT:
                a = read_attachment(content)
                attachments.append(Attachment(a.name, a.media_type, a.data))
        except LogError:
            raise
        except Exception as exc:  # a record whose content does not parse
            raise LogError(f"{path}: corrupt {Op(op).name.lower()} record at byte {offset} ({exc})") from None
        del content
    if pending is not None:
        submit(pending)


def _finish(path, buf, scan, channels, schemas, decoders, counts, metadata, attachments, warnings, label) -> FlightData:
    if not scan.finished and not channels and not metadata:
        raise LogError(f"{path}: {scan.problem or 'no records'}; nothing readable in it")
    out: dict[str, Channel] = {}
    for cid, dec in decoders.items():
        topic, _, schema = channels[cid]
        times, cols = dec.finish()
        if topic in out:  # two channels with one topic: join them
            prev = out[topic]
            times = np.concatenate([prev.log_time_ns, times])
            cols = {k: np.concatenate([prev.columns[k], cols[k]]) for k in cols if k in prev.columns}
        out[topic] = _sorted(_checked(Channel(topic, schema, times, cols), path), path)
    version = metadata.get("flight", {}).get("schema_version")
    if version is not None and version.isdigit() and int(version) > SCHEMA_VERSION:
        warnings.append(f"log schema version {version} is newer than this reader's ({SCHEMA_VERSION}); some fields may be ignored")
    by_topic: dict[str, int] = {}
    for cid, n in counts.items():
        if cid in channels:
            by_topic[channels[cid][0]] = by_topic.get(channels[cid][0], 0) + n
    return FlightData(
        path=path, metadata=metadata, attachments=attachments, channels=out, counts=by_topic,
        schemas={t: s for t, _, s in channels.values()}, size=len(buf), end=scan.end, finished=scan.finished,
        cut_off=None if scan.finished else (scan.problem or "no footer"), warnings=warnings,
        label=label or path.stem,
    )


def _walk(data: bytes, schemas: dict[int, str], add_channel) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per channel (log times, data starts, data ends) by walking a chunk's records
    (registering the schemas and channels defined in it on the way)."""
    found: dict[int, tuple[list, list, list]] = {}
    unpack = MESSAGE_FIELDS.unpack_from
    for op, start, stop in walk_chunk(data):
        if op == Op.MESSAGE:
            cid, _seq, log_time, _pub = unpack(data, start)
            lists = found.get(cid)
            if lists is None:
                lists = found[cid] = ([], [], [])
            lists[0].append(log_time)
            lists[1].append(start + MESSAGE_HEADER)
            lists[2].append(stop)
        elif op == Op.SCHEMA:
            s = read_schema(data[start:stop])
            schemas[s.id] = s.name
        elif op == Op.CHANNEL:
            add_channel(data[start:stop])
    return {cid: tuple(np.array(x, dtype=np.int64) for x in lists) for cid, lists in found.items()}


def _kind(spec: dict) -> str:
    """The column kind a field of the contract must decode to."""
    t = spec.get("type")
    if t == "array":
        inner = spec.get("items", {})
        return "matrix" if inner.get("type") == "array" else "vector"
    return {"number": "number", "integer": "number", "boolean": "boolean", "string": "string", "object": "object"}.get(t, "any")


def _checked(ch: Channel, path: Path) -> Channel:
    """Check each decoded field of a contract channel against its JSON schema type
    (`companion.flightlog.schema`); raise `LogError` naming the first that does not fit."""
    props = (CHANNELS.get(ch.topic) or {}).get("properties", {})
    for name, col in ch.columns.items():
        spec = props.get(name)
        if spec is None or len(col) == 0:
            continue
        kind = _kind(spec)
        unset = col.dtype.kind == "f" and col.ndim == 1 and np.isnan(col).all()
        if kind == "any" or unset:
            continue
        if col.dtype == object:
            values = [v for v in col if v is not None]
            if kind == "string" and all(isinstance(v, str) for v in values):
                continue
            if kind == "object" and all(isinstance(v, dict) for v in values):
                continue
            bad = next((v for v in values if not isinstance(v, str if kind == "string" else dict)), values[0] if values else None)
            found = f"{type(bad).__name__} {str(bad)[:40]!r}"
        elif kind in ("number", "boolean") and col.ndim == 1:
            continue
        elif kind == "vector" and col.ndim == 2 and col.dtype != bool:
            continue
        elif kind == "matrix" and col.ndim in (2, 3) and col.dtype != bool:
            continue
        else:
            found = "an array" if col.ndim > 1 else ("a boolean" if col.dtype == bool else "a number")
        want = {"number": "a number", "boolean": "a boolean", "string": "a string", "object": "an object",
                "vector": "an array of numbers", "matrix": "an array of arrays of numbers"}[kind]
        raise LogError(f"{path}: {ch.topic}.{name} should be {want} but is {found} (wrong schema)")
    return ch


def _sorted(ch: Channel, path: Path) -> Channel:
    """Require `t` on a channel of the contract and put the messages in time order."""
    t = ch.columns.get("t")
    if ch.topic in CHANNELS and len(ch):
        if t is None or t.dtype == object or t.ndim != 1:
            raise LogError(f"{path}: messages on {ch.topic} have no numeric 't' (wrong schema)")
        if np.isnan(t).any():
            bad = int(np.argmax(np.isnan(t)))
            raise LogError(f"{path}: message {bad + 1} on {ch.topic} has no 't' (wrong schema)")
    key = ch.t
    if len(key) > 1 and (np.diff(key) < 0).any():
        order = np.argsort(key, kind="stable")
        ch = Channel(ch.topic, ch.schema, ch.log_time_ns[order], {k: v[order] for k, v in ch.columns.items()})
    return ch
