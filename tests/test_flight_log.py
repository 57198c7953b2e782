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


def _columns(n: int, rng) -> dict[str, dict[str, np.ndarray]]:
    """Two channels of the carrier-platform log's shapes: float64 times and per-row
    arrays (logged as float32), float32 scalars and matrices, an integer, a flag."""
    t = np.arange(n) * 0.01
    return {
        "/carrier_platform/truth": {"t": t, "q": rng.standard_normal((n, 3)),
                                    "beta": rng.standard_normal(n).astype(np.float32),
                                    "sigma": rng.standard_normal((n, 4)).astype(np.float32)},
        "/carrier_platform/estimate": {"t": t, "states_q": rng.standard_normal((n, 3, 4)).astype(np.float32),
                                       "states_beta": rng.standard_normal((n, 3)), "sigma_beta": rng.standard_normal(n),
                                       "count": np.arange(n), "ok": np.arange(n) % 3 == 0},
    }


def test_a_series_written_at_once_is_the_same_file_as_written_tick_by_tick(tmp_path):
    """`FlightLog.write_ticks` (columns, one call) writes the bytes of `FlightLog.write` per
    channel and tick with each row, chunks closed by size at the same message included;
    the mcap reader gives back every message in order. (A channel's first message
    registers it: its schema and channel records then sit before the first tick's
    messages rather than between them, so the tick-by-tick file begins the same way.)"""
    import orjson

    from companion.flightlog.writer import FlightLog

    n = 1500
    channels = _columns(n, np.random.default_rng(4))
    t_ns = np.round(channels["/carrier_platform/truth"]["t"] * 1e9).astype(np.int64)
    paths = tmp_path / "ticks.mcap", tmp_path / "batch.mcap"

    def write(log, k):
        for topic, columns in channels.items():
            log.write(topic, int(t_ns[k]), {name: (float(c[k]) if c.ndim == 1 and c.dtype == np.float64 else
                                                   c[k].item() if c.ndim == 1 and c.dtype.kind in "ib" else c[k])
                                            for name, c in columns.items()})

    def rows(a, b):
        return {topic: {name: c[a:b] for name, c in columns.items()} for topic, columns in channels.items()}

    with FlightLog(paths[0], epoch="sim", flush_interval_s=1e9, chunk_size=50_000) as log:
        for k in range(n):
            write(log, k)
    with FlightLog(paths[1], epoch="sim", flush_interval_s=1e9, chunk_size=50_000) as log:
        write(log, 0)  # the channels registered (their records go in the chunk) as the first write does
        log.write_ticks(t_ns[1:700], rows(1, 700))
        log.write_ticks(t_ns[700:], rows(700, n))
    ticks, batch = (p.read_bytes() for p in paths)
    with open(paths[1], "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary().statistics.chunk_count > 5  # the size limit closed chunks inside each batch
        messages = [(ch.topic, m.sequence, orjson.loads(m.data)) for _, ch, m in reader.iter_messages()]
    assert ticks == batch
    assert [(topic, seq) for topic, seq, _ in messages[:4]] == [("/carrier_platform/truth", 1),
                                                                ("/carrier_platform/estimate", 1),
                                                                ("/carrier_platform/truth", 2),
                                                                ("/carrier_platform/estimate", 2)]
    last = messages[-1][2]
    est = channels["/carrier_platform/estimate"]
    assert last["t"] == est["t"][-1] and last["count"] == n - 1 and last["ok"] == bool(est["ok"][-1])
    np.testing.assert_array_equal(np.array(last["states_q"], np.float32), est["states_q"][-1])
    np.testing.assert_array_equal(np.array(last["states_beta"], np.float32), est["states_beta"][-1].astype(np.float32))


def test_rows_refuse_what_they_cannot_write():
    import pytest

    from companion.flightlog.json_rows import encode_rows

    with pytest.raises(ValueError, match="field 'q': expected 3 rows"):
        encode_rows({"t": np.zeros(3), "q": np.zeros((2, 3))})
    with pytest.raises(TypeError, match="field 'name': only numeric or boolean"):
        encode_rows({"t": np.zeros(2), "name": np.array(["a", "b"])})
