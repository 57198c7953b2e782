"""The flight log's MCAP writer: its fast message path writes what mcap's own writer writes."""

from __future__ import annotations

import io

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from companion.flightlog.writer import ChunkWriter


def _write(writer_class) -> bytes:
    fh = io.BytesIO()
    w = writer_class(fh, chunk_size=4096, compression=CompressionType.ZSTD)
    w.start(profile="", library="test")
    schema = w.register_schema(name="s", encoding="jsonschema", data=b"{}")
    channels = [w.register_channel(topic=f"/t{i}", message_encoding="json", schema_id=schema) for i in range(3)]
    rng = np.random.default_rng(1)
    for k in range(3000):
        # times out of order within a chunk, payloads of every size, chunks closed by size,
        # by flush and around metadata records
        t = int(k * 1e7) + int(rng.integers(0, 3e7))
        data = bytes(rng.integers(0, 255, int(rng.integers(1, 300)), dtype=np.uint8))
        w.add_message(channel_id=channels[k % 3], log_time=t, publish_time=t + 1, sequence=k, data=data)
        if k % 700 == 0:
            w.add_metadata("m", {"k": str(k)})
        if k % 1000 == 999:
            w.flush()
    w.finish()
    return fh.getvalue()


def test_fast_writer_writes_the_same_bytes_as_mcaps_writer():
    ours, theirs = _write(ChunkWriter), _write(Writer)
    assert ours == theirs
    messages = list(make_reader(io.BytesIO(ours)).iter_messages())
    assert len(messages) == 3000
    assert sorted(m.sequence for _, _, m in messages) == list(range(3000))
    times = [m.log_time for _, _, m in messages]
    assert times == sorted(times)  # the reader's index put them back in time order
