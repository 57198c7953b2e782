"""Recover a flight log cut off by a crash or power loss.

A process that dies before `FlightLog.close()` leaves an MCAP file without its summary
and footer (and usually with its last chunk half-written); mcap's seeking reader refuses
it. Every complete chunk is still there (the writer flushes one at least once a second).
`recover(src, dst)` walks the file (`companion.review.records.McapScan`) and keeps every
schema, channel, metadata record and attachment that was written and every message of
every complete chunk: the same messages as mcap's `NonSeekingReader` yields before it
hits the cut. It reports what it kept and what was lost.

The new file is the old one's bytes up to the end of its last complete record (chunks
are kept as they were written: nothing is decompressed and compressed again), then the
message indexes of the last chunk if they were cut, a DataEnd record, a summary
(schemas, channels, statistics, chunk, attachment and metadata indexes) and the footer.
Every chunk is decompressed once to check it and count its messages. If a chunk does
not decompress, the log is instead rewritten message by message through mcap's writer
without it (slower: about 15 us a message).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.records import (
    AttachmentIndex, Channel, ChunkIndex, DataEnd, Footer, Header, MessageIndex, MetadataIndex, Schema, Statistics,
)
from mcap.writer import CompressionType, Writer

from companion.flightlog.mcap_layout import MESSAGE_FIELDS
from companion.review.records import (
    MAGIC, MESSAGE_HEADER, RECORD_HEADER, Chunk, LogError, McapScan, Op, indexed_messages, map_file, read_attachment,
    read_channel, read_metadata, read_schema, walk_chunk, _stream,
)



@dataclass
class Recovery:
    """What `recover` kept and lost."""

    source: Path
    output: Path
    size: int  # bytes in the source
    readable: int  # bytes up to the end of the last complete record
    was_finished: bool  # the source already had its footer (nothing to recover)
    problem: str | None
    messages: dict[str, int] = field(default_factory=dict)  # topic -> messages kept
    chunks: int = 0
    chunks_skipped: list[str] = field(default_factory=list)  # complete chunks that did not decompress
    first_time_ns: int | None = None
    last_time_ns: int | None = None
    lost_from_ns: int | None = None  # start time of the cut-off chunk, when its header survived
    metadata: list[str] = field(default_factory=list)
    attachments: list[str] = field(default_factory=list)

    @property
    def bytes_lost(self) -> int:
        return self.size - self.readable

    @property
    def total_messages(self) -> int:
        return sum(self.messages.values())

    def report(self) -> str:
        lines = [f"{self.source} -> {self.output}"]
        if self.was_finished:
            lines.append("  the log was finished (footer present): nothing was lost; rewritten as is")
        else:
            lines.append(f"  cut off: {self.problem}")
        span = ""
        if self.last_time_ns is not None:
            span = f", log time {self.first_time_ns * 1e-9:.3f} s to {self.last_time_ns * 1e-9:.3f} s"
        lines.append(f"  recovered {self.total_messages} messages in {self.chunks} chunks{span}")
        lost = f"  not recovered: {self.bytes_lost} bytes ({100 * self.bytes_lost / max(self.size, 1):.1f} % of the file)"
        if self.lost_from_ns is not None:
            lost += f"; the cut-off chunk held messages from log time {self.lost_from_ns * 1e-9:.3f} s on"
        lines.append(lost)
        for name in self.chunks_skipped:
            lines.append(f"  skipped: {name}")
        width = max((len(t) for t in self.messages), default=0)
        for topic, n in self.messages.items():
            lines.append(f"    {topic:<{width}}  {n:>9}")
        lines.append("  metadata: " + (", ".join(self.metadata) or "none") + "; attachments: "
                     + (", ".join(self.attachments) or "none"))
        return "\n".join(lines)


def recover(src: str | Path, dst: str | Path, chunk_size: int = 1 << 20) -> Recovery:
    """Rewrite `src` (possibly cut off) into the finished log `dst`. Raises `LogError` when
    `src` is not an MCAP file or nothing in it is readable."""
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise LogError(f"{dst}: the output must be a different file from the input")
    buf, handle = map_file(src)
    try:
        result = _splice(src, dst, buf)
        if result is None:  # a chunk that does not decompress: rewrite without it
            result = _recover(src, dst, buf, chunk_size)
        return result
    finally:
        del buf
        if handle is not None:
            try:
                handle.close()
            except BufferError:
                pass


class _Skip(Exception):
    """The splice cannot keep this file as it is (fall back to rewriting it)."""


def _record(rec) -> bytes:
    b = RecordBuilder()
    rec.write(b)
    return b.end()


class _Summary:
    """What the splice has read so far and writes as the summary: schemas, channels, message
    counts and times, and the chunk, attachment and metadata indexes."""

    def __init__(self, src: Path, out: Recovery) -> None:
        self.src, self.out = src, out
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.chunk_indexes: list[ChunkIndex] = []
        self.attachments: list[AttachmentIndex] = []
        self.metadata: list[MetadataIndex] = []
        self.times: list[int] = []

    def add_channel(self, content) -> None:
        c = read_channel(content)
        self.channels.setdefault(c.id, c)
        self.counts.setdefault(c.id, 0)

    def add_schema(self, content) -> None:
        sc = read_schema(content)
        self.schemas.setdefault(sc.id, sc)

    def add_message(self, cid: int, log_time: int) -> None:
        if cid not in self.channels:
            raise LogError(f"{self.src}: a message on channel {cid}, which was never defined")
        self.counts[cid] = self.counts.get(cid, 0) + 1
        self.times.extend((log_time, log_time))

    def add_metadata(self, content, offset: int, end: int) -> None:
        m = read_metadata(content)
        self.metadata.append(MetadataIndex(offset=offset, length=end - offset, name=m.name))
        self.out.metadata.append(m.name)

    def add_attachment(self, content, offset: int, end: int) -> None:
        a = read_attachment(content)
        self.attachments.append(AttachmentIndex(offset=offset, length=end - offset, log_time=a.log_time,
                                                create_time=a.create_time, data_size=len(a.data), name=a.name,
                                                media_type=a.media_type))
        self.out.attachments.append(a.name)

    def _chunk_messages(self, chunk: Chunk) -> dict:
        """channel id -> (log times, message starts, message ends) of a chunk; raises `_Skip`
        when it does not decompress."""
        try:
            data = chunk.decompress()
        except LogError as exc:
            self.out.chunks_skipped.append(str(exc))
            raise _Skip from None
        index = indexed_messages(chunk, data)
        if index is None:  # schema/channel records inside, or no message indexes: walk it
            index = {}
            for op, cs, ce in walk_chunk(data):
                if op == Op.MESSAGE:
                    cid, _seq, log_time, _pub = MESSAGE_FIELDS.unpack_from(data, cs)
                    index.setdefault(cid, ([], [], []))
                    index[cid][0].append(log_time)
                    index[cid][1].append(cs + MESSAGE_HEADER)
                    index[cid][2].append(ce)
                elif op == Op.SCHEMA:
                    self.add_schema(data[cs:ce])
                elif op == Op.CHANNEL:
                    self.add_channel(data[cs:ce])
        return index

    def finish_chunk(self, p: dict, last: bool) -> bytes | None:
        """Check and count a chunk. Its message indexes are kept when they are all there;
        for the last chunk, whose indexes a cut may have taken, they are rebuilt and
        returned (to be written right after the chunk); a chunk elsewhere without them
        gets none (they are optional)."""
        chunk: Chunk = p["chunk"]
        index = self._chunk_messages(chunk)
        rebuilt = None
        offsets, index_bytes = dict(p["indexes"]), p["index_bytes"]
        if set(offsets) != set(index):
            offsets, index_bytes = {}, 0
            if last:
                rebuilt, pos = b"", p["end"]
                for cid, (ts, starts, _ends) in index.items():
                    rec = _record(MessageIndex(channel_id=cid, records=[
                        (int(t), int(st) - MESSAGE_HEADER - RECORD_HEADER) for t, st in zip(ts, starts)]))
                    offsets[cid] = pos
                    pos += len(rec)
                    rebuilt += rec
                index_bytes = len(rebuilt)
        for cid, (ts, _s, _e) in index.items():
            if cid not in self.channels:
                raise LogError(f"{self.src}: a message on channel {cid}, which was never defined")
            self.counts[cid] = self.counts.get(cid, 0) + len(ts)
            if len(ts):
                self.times.extend((int(min(ts)), int(max(ts))))
        self.chunk_indexes.append(ChunkIndex(
            message_start_time=chunk.start_time, message_end_time=chunk.end_time, chunk_start_offset=p["offset"],
            chunk_length=p["end"] - p["offset"], message_index_offsets=offsets, message_index_length=index_bytes,
            compression=chunk.compression, compressed_size=len(chunk.data), uncompressed_size=chunk.uncompressed_size))
        self.out.chunks += 1
        return rebuilt

    def records(self) -> bytes:
        """The summary section: schemas, channels, statistics, then the indexes."""
        counts, times = self.counts, self.times
        parts = [_record(x) for x in self.schemas.values()] + [_record(x) for x in self.channels.values()]
        parts.append(_record(Statistics(
            message_count=sum(counts.values()), schema_count=len(self.schemas), channel_count=len(self.channels),
            attachment_count=len(self.attachments), metadata_count=len(self.metadata),
            chunk_count=len(self.chunk_indexes), message_start_time=min(times) if times else 0,
            message_end_time=max(times) if times else 0, channel_message_counts=dict(counts))))
        parts += ([_record(x) for x in self.chunk_indexes] + [_record(x) for x in self.attachments]
                  + [_record(x) for x in self.metadata])
        return b"".join(parts)


def _scan_records(scan: McapScan, buf: memoryview, summary: _Summary) -> tuple[int, bytes, bool] | None:
    """Read the records of the data section into `summary`: (bytes to keep, message indexes
    rebuilt for the last chunk, whether there was a header), or None when a record does not
    parse (the rewrite keeps what it can)."""
    keep = 8
    header = False
    pending: dict | None = None  # the chunk whose message indexes are being read
    tail = b""  # message indexes rebuilt for the last chunk, when the cut took them
    try:
        for op, offset, s, e in scan.records():
            if op == Op.MESSAGE_INDEX and pending is not None:
                cid = struct.unpack_from("<H", buf, s)[0]
                pending["indexes"][cid] = offset
                pending["index_bytes"] += e - offset
                keep = e
                continue
            if pending is not None:
                summary.finish_chunk(pending, last=False)
                pending = None
            if op == Op.DATA_END:
                break
            if op == Op.HEADER:
                header = True
            elif op == Op.SCHEMA:
                summary.add_schema(buf[s:e])
            elif op == Op.CHANNEL:
                summary.add_channel(buf[s:e])
            elif op == Op.MESSAGE:
                cid, _seq, log_time, _pub = MESSAGE_FIELDS.unpack_from(buf, s)
                summary.add_message(cid, log_time)
            elif op == Op.CHUNK:
                pending = {"chunk": Chunk.parse(buf, offset, s, e), "offset": offset, "end": e, "indexes": {},
                           "index_bytes": 0}
            elif op == Op.METADATA:
                summary.add_metadata(buf[s:e], offset, e)
            elif op == Op.ATTACHMENT:
                summary.add_attachment(buf[s:e], offset, e)
            keep = e
        if pending is not None:
            rebuilt = summary.finish_chunk(pending, last=True)
            if rebuilt is not None:  # drop what is left of its own indexes, write the rebuilt ones
                keep, tail = pending["end"], rebuilt
    except _Skip:
        return None
    except LogError:
        raise
    except Exception:  # a record whose content does not parse: let the rewrite keep what it can
        return None
    return keep, tail, header


def _splice(src: Path, dst: Path, buf: memoryview) -> Recovery | None:
    """Keep the complete records, add the summary; None if a chunk is unreadable."""
    scan = McapScan(buf, name=str(src))
    scan.check_magic()
    out = Recovery(source=src, output=dst, size=len(buf), readable=0, was_finished=False, problem=None)
    summary = _Summary(src, out)
    read = _scan_records(scan, buf, summary)
    if read is None:
        return None
    keep, tail, header = read
    if not header:
        return None
    with open(dst, "wb") as fh:
        src_view = buf[:keep]
        for i in range(0, len(src_view), 64 << 20):
            fh.write(src_view[i:i + (64 << 20)])
        fh.write(tail)
        fh.write(_record(DataEnd(data_section_crc=0)))
        summary_start = keep + len(tail) + len(_record(DataEnd(data_section_crc=0)))
        fh.write(summary.records())
        fh.write(_record(Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0)))
        fh.write(MAGIC)
    for cid, c in summary.channels.items():
        out.messages[c.topic] = out.messages.get(c.topic, 0) + summary.counts.get(cid, 0)
    if summary.times:
        out.first_time_ns, out.last_time_ns = min(summary.times), max(summary.times)
    out.readable = keep
    out.was_finished = scan.finished
    out.problem = scan.problem
    if not scan.finished and scan.problem and "chunk record" in scan.problem:
        out.lost_from_ns = _cut_chunk_start(buf, scan.end)
    return out


def _recover(src: Path, dst: Path, buf: memoryview, chunk_size: int) -> Recovery:
    scan = McapScan(buf, name=str(src))
    scan.check_magic()
    out = Recovery(source=src, output=dst, size=len(buf), readable=0, was_finished=False, problem=None)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topics: dict[int, str] = {}
    pending_schemas: dict[int, tuple[str, str, bytes]] = {}
    fh = open(dst, "wb")
    writer: Writer | None = None

    def start(profile: str = "", library: str = "ehgo-companion (recovered)") -> Writer:
        w = Writer(fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile=profile, library=library)
        return w

    def schema(content) -> None:
        s = read_schema(content)
        pending_schemas[s.id] = (s.name, s.encoding, s.data)

    def channel(content) -> None:
        nonlocal writer
        c = read_channel(content)
        if c.id in channel_ids:
            return
        sid = 0
        if c.schema_id:
            if c.schema_id not in schema_ids:
                if c.schema_id not in pending_schemas:
                    raise LogError(f"{src}: channel {c.topic} refers to schema {c.schema_id}, which was never written")
                name, enc, data = pending_schemas[c.schema_id]
                schema_ids[c.schema_id] = writer.register_schema(name=name, encoding=enc, data=data)
            sid = schema_ids[c.schema_id]
        channel_ids[c.id] = writer.register_channel(topic=c.topic, message_encoding=c.message_encoding,
                                                    schema_id=sid, metadata=dict(c.metadata))
        topics[c.id] = c.topic
        out.messages.setdefault(c.topic, 0)

    def message(data, start_: int, stop: int) -> None:
        cid, seq, log_time, pub = MESSAGE_FIELDS.unpack_from(data, start_)
        if cid not in channel_ids:
            raise LogError(f"{src}: a message on channel {cid}, which was never defined")
        writer.add_message(channel_id=channel_ids[cid], log_time=log_time, publish_time=pub, sequence=seq,
                           data=bytes(data[start_ + MESSAGE_HEADER:stop]))
        out.messages[topics[cid]] += 1
        out.first_time_ns = log_time if out.first_time_ns is None else min(out.first_time_ns, log_time)
        out.last_time_ns = log_time if out.last_time_ns is None else max(out.last_time_ns, log_time)

    try:
        for op, offset, s, e in scan.records():
            if op == Op.HEADER and writer is None:
                h = Header.read(_stream(buf[s:e]))
                writer = start(h.profile, h.library)
                continue
            if writer is None:
                writer = start()
            if scan.data_end:
                continue
            if op == Op.SCHEMA:
                schema(buf[s:e])
            elif op == Op.CHANNEL:
                channel(buf[s:e])
            elif op == Op.MESSAGE:
                message(buf, s, e)
            elif op == Op.CHUNK:
                chunk = Chunk.parse(buf, offset, s, e)
                try:
                    data = chunk.decompress()
                except LogError as exc:
                    out.chunks_skipped.append(str(exc))
                    continue
                for cop, cs, ce in walk_chunk(data):
                    if cop == Op.MESSAGE:
                        message(data, cs, ce)
                    elif cop == Op.SCHEMA:
                        schema(data[cs:ce])
                    elif cop == Op.CHANNEL:
                        channel(data[cs:ce])
                out.chunks += 1
            elif op == Op.METADATA:
                m = read_metadata(buf[s:e])
                writer.add_metadata(m.name, dict(m.metadata))
                out.metadata.append(m.name)
            elif op == Op.ATTACHMENT:
                a = read_attachment(buf[s:e])
                writer.add_attachment(create_time=a.create_time, log_time=a.log_time, name=a.name,
                                      media_type=a.media_type, data=a.data)
                out.attachments.append(a.name)
        if writer is None:
            writer = start()
        writer.finish()
    except LogError:
        fh.close()
        dst.unlink(missing_ok=True)
        raise
    except Exception as exc:  # a record whose content does not parse: keep what came before
        out.chunks_skipped.append(f"stopped at a corrupt record ({type(exc).__name__}: {exc})")
        if writer is not None:
            writer.finish()
    finally:
        fh.close()
    out.readable = scan.end
    out.was_finished = scan.finished
    out.problem = scan.problem
    if not scan.finished and scan.problem and "chunk record" in scan.problem:
        out.lost_from_ns = _cut_chunk_start(buf, scan.end)
    return out


def _cut_chunk_start(buf: memoryview, offset: int) -> int | None:
    """Start time of the chunk record cut off at `offset`, if its header survived."""
    if offset + 9 + 8 <= len(buf) and buf[offset] == Op.CHUNK:
        return struct.unpack_from("<Q", buf, offset + 9)[0]
    return None
