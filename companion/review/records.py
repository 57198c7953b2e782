"""MCAP records read straight from the file's bytes, tolerant of a file cut off anywhere.

`McapScan` walks the top-level records of a memory-mapped file and stops cleanly at the
first record that does not fit (a log cut off by a crash or power loss): it says where the
readable data ends, whether the file was finished (footer and closing magic), and why it
stopped. `Chunk` decodes one chunk record (header, decompressed records, its message
indexes). Small records (schema, channel, metadata, attachment) are decoded with the mcap
package's own record classes; messages are never turned into Python objects here, only
into (start, end) byte ranges, so the reader can decode a million of them in bulk.

Record layout (MCAP spec): opcode u8, length u64, content. Message content: channel id
u16, sequence u32, log time u64, publish time u64, data.
"""

from __future__ import annotations

import io
import mmap
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.records import Attachment, Channel, Metadata, Schema

from companion.flightlog.mcap_layout import CHUNK_FIELDS as _CHUNK_HEAD
from companion.flightlog.mcap_layout import MAGIC, MESSAGE_HEADER, RECORD_HEADER, Op  # noqa: F401 (re-exported)
from companion.flightlog.mcap_layout import U64 as _U64


class LogError(Exception):
    """A problem with a log file, said in one line a user can act on."""


def _stream(content: bytes | memoryview) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(content))


def read_schema(content: bytes | memoryview) -> Schema:
    return Schema.read(_stream(content))


def read_channel(content: bytes | memoryview) -> Channel:
    return Channel.read(_stream(content))


def read_metadata(content: bytes | memoryview) -> Metadata:
    return Metadata.read(_stream(content))


def read_attachment(content: bytes | memoryview) -> Attachment:
    return Attachment.read(_stream(content))


def map_file(path: str | Path) -> tuple[memoryview, object]:
    """The file's bytes (read-only memory map; an empty file gives an empty view) and the
    object to close when done. Raises `LogError` for a missing or unreadable file."""
    path = Path(path)
    try:
        fh = open(path, "rb")
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a directory, not an MCAP file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot open ({exc.strerror})") from None
    with fh:
        size = Path(path).stat().st_size
        if size == 0:
            return memoryview(b""), None
        mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    return memoryview(mm), mm


@dataclass
class McapScan:
    """Walk the top-level records of `buf` (a whole MCAP file, possibly cut off).

    After `records()` is exhausted: `end` is the offset just past the last complete record,
    `finished` says whether the footer and closing magic were there, `data_end` whether
    the data section was closed (a DataEnd record), and `problem` says why the walk stopped
    early (None for a finished file)."""

    buf: memoryview
    name: str = "log"
    end: int = 0
    finished: bool = False
    data_end: bool = False
    problem: str | None = None

    def check_magic(self) -> None:
        """Raise `LogError` unless the file starts with the MCAP magic."""
        size = len(self.buf)
        head = bytes(self.buf[:8])
        if size == 0:
            raise LogError(f"{self.name}: empty file (0 bytes), not a flight log")
        if size < 8 and head == MAGIC[:size]:
            raise LogError(f"{self.name}: cut off after {size} bytes, before any record")
        if head != MAGIC:
            raise LogError(f"{self.name}: not an MCAP file (it does not start with the MCAP magic)")

    def records(self) -> Iterator[tuple[int, int, int, int]]:
        """Yield (opcode, record offset, content start, content end) of each complete record."""
        self.check_magic()
        buf, size = self.buf, len(self.buf)
        pos = self.end = 8
        while True:
            if pos + RECORD_HEADER > size:
                if pos < size or not self.finished:
                    self.problem = f"the file ends at byte {size}" + (", inside a record header" if pos < size else ", with no footer")
                return
            op = buf[pos]
            length = _U64.unpack_from(buf, pos + 1)[0]
            start = pos + RECORD_HEADER
            stop = start + length
            if op == 0 or (Op.DATA_END < op < 0x80):
                self.problem = f"corrupt record (opcode 0x{op:02x}) at byte {pos}"
                return
            if stop > size:
                self.problem = f"the file ends at byte {size}, inside a {_op_name(op)} record of {length} bytes starting at byte {pos}"
                return
            yield op, pos, start, stop
            pos = self.end = stop
            if op == Op.DATA_END:
                self.data_end = True
            if op == Op.FOOTER:
                self.finished = bytes(buf[pos:pos + 8]) == MAGIC
                if self.finished:
                    self.end = pos + 8
                else:
                    self.problem = "the footer is not followed by the closing magic"
                return


def _op_name(op: int) -> str:
    try:
        return Op(op).name.lower().replace("_", " ")
    except ValueError:
        return f"0x{op:02x}"


@dataclass
class Chunk:
    """One chunk record: its header, and (after `decompress`) its records' bytes."""

    offset: int
    start_time: int
    end_time: int
    uncompressed_size: int
    compression: str
    data: memoryview = field(repr=False)
    crc: int = 0  # CRC-32 of the decompressed records (0: not recorded)
    message_index: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    @staticmethod
    def parse(buf: memoryview, offset: int, start: int, stop: int) -> "Chunk":
        t0, t1, usize, crc = _CHUNK_HEAD.unpack_from(buf, start)
        p = start + _CHUNK_HEAD.size
        (n,) = struct.unpack_from("<I", buf, p)
        compression = bytes(buf[p + 4:p + 4 + n]).decode()
        p += 4 + n
        (rlen,) = _U64.unpack_from(buf, p)
        p += 8
        if p + rlen > stop:
            raise LogError(f"chunk at byte {offset}: records overrun the chunk")
        return Chunk(offset, t0, t1, usize, compression, buf[p:p + rlen], crc)

    def add_index(self, buf: memoryview, start: int, stop: int) -> None:
        """Attach a MessageIndex record (channel id -> (log time, offset) pairs)."""
        (channel_id,) = struct.unpack_from("<H", buf, start)
        (nbytes,) = struct.unpack_from("<I", buf, start + 2)
        if start + 6 + nbytes > stop or nbytes % 16:
            return
        self.message_index[channel_id] = np.frombuffer(buf, dtype=[("t", "<u8"), ("o", "<u8")],
                                                       count=nbytes // 16, offset=start + 6)

    def decompress(self) -> bytes:
        """The chunk's records (raises `LogError` if they cannot be decompressed)."""
        try:
            if self.compression == "zstd":
                import zstandard
                out = zstandard.ZstdDecompressor().decompress(self.data, max_output_size=self.uncompressed_size)
            elif self.compression == "lz4":
                import lz4.frame
                out = lz4.frame.decompress(bytes(self.data))
            elif self.compression == "":
                out = bytes(self.data)
            else:
                raise LogError(f"chunk at byte {self.offset}: unsupported compression {self.compression!r}")
        except LogError:
            raise
        except ImportError as exc:
            raise LogError(f"chunk at byte {self.offset}: {self.compression} support is not installed ({exc.name})") from None
        except Exception as exc:  # zstd/lz4 errors have no common base class
            raise LogError(f"chunk at byte {self.offset}: cannot decompress ({exc})") from None
        if len(out) != self.uncompressed_size:
            raise LogError(f"chunk at byte {self.offset}: decompressed to {len(out)} bytes, expected {self.uncompressed_size}")
        if self.crc and zlib.crc32(out) != self.crc:
            raise LogError(f"chunk at byte {self.offset}: corrupt (its CRC does not match)")
        return out


def indexed_messages(chunk: Chunk, data: bytes) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] | None:
    """Per channel: (log times, data starts, data ends) of the chunk's messages, from its
    message indexes, in file order. None when the indexes do not account for every byte
    of the chunk (it also holds schema or channel records, or an index is missing or
    wrong): then the chunk has to be walked record by record."""
    items = [(cid, ix) for cid, ix in chunk.message_index.items() if len(ix)]
    if not items:
        return None
    offsets = np.concatenate([ix["o"] for _, ix in items]).astype(np.int64)
    times = np.concatenate([ix["t"] for _, ix in items]).astype(np.int64)
    owner = np.repeat(np.array([cid for cid, _ in items], dtype=np.int64), [len(ix) for _, ix in items])
    if offsets.min() < 0 or offsets.max() + RECORD_HEADER + MESSAGE_HEADER > len(data):
        return None
    raw = np.frombuffer(data, dtype=np.uint8)
    head = raw[offsets[:, None] + np.arange(RECORD_HEADER + 2)]
    if not (head[:, 0] == Op.MESSAGE).all():
        return None
    if not ((head[:, 9].astype(np.int64) | (head[:, 10].astype(np.int64) << 8)) == owner).all():
        return None
    lengths = np.ascontiguousarray(head[:, 1:9]).view("<u8").ravel().astype(np.int64)
    ends = offsets + RECORD_HEADER + lengths
    if ends.max() > len(data) or int((RECORD_HEADER + lengths).sum()) != len(data):
        return None
    out = {}
    i = 0
    for cid, ix in items:
        sl = slice(i, i + len(ix))
        i += len(ix)
        o, t, e = offsets[sl], times[sl], ends[sl]
        if len(o) > 1 and (np.diff(o) < 0).any():
            order = np.argsort(o, kind="stable")
            o, t, e = o[order], t[order], e[order]
        out[cid] = (t, o + RECORD_HEADER + MESSAGE_HEADER, e)
    return out


def walk_chunk(data: bytes) -> Iterator[tuple[int, int, int]]:
    """Yield (opcode, content start, content end) of each record inside a chunk."""
    pos, size = 0, len(data)
    unpack = _U64.unpack_from
    while pos + RECORD_HEADER <= size:
        op = data[pos]
        stop = pos + RECORD_HEADER + unpack(data, pos + 1)[0]
        if stop > size:
            return
        yield op, pos + RECORD_HEADER, stop
        pos = stop
