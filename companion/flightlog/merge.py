"""Merge flight logs of one flight into one MCAP file (the companion's and the SITL's).

Both processes of a simulated flight log on the same clock (the SITL's simulation time is
the companion's flight-controller clock), so their messages interleave by log time. The
SITL's channels keep their names when the companion has no channel of that name
(`/truth`); the others are prefixed (`/sitl/event`, `/sitl/log`, ...) so both sides stay
distinguishable. Metadata records are kept (the SITL's under a `sitl:` prefix) and
attachments are copied once per name.
"""

from __future__ import annotations

import heapq
from operator import itemgetter
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType

from companion.flightlog.writer import ChunkWriter


def merge_logs(primary: str | Path, secondary: str | Path, output: str | Path, prefix: str = "/sitl") -> int:
    """Write `output` with every message of both logs in log-time order; returns the count."""
    with open(primary, "rb") as fa, open(secondary, "rb") as fb, open(output, "wb") as out:
        ra, rb = make_reader(fa), make_reader(fb)
        topics_a = {c.topic for c in ra.get_summary().channels.values()}
        writer = ChunkWriter(out, compression=CompressionType.ZSTD)
        writer.start(profile="", library="ehgo-companion")
        schema_ids: dict[tuple[int, int], int] = {}
        channel_ids: dict[tuple[int, int], int] = {}

        def tagged(reader, side):
            # read in file order and sort (stable: equal times keep their file order); a log is
            # nearly in time order already, which mcap's own log-time heap does not exploit
            items = [(message.log_time, side, schema, channel, message)
                     for schema, channel, message in reader.iter_messages(log_time_order=False)]
            items.sort(key=itemgetter(0))
            return items

        count = 0
        for log_time, side, schema, channel, message in heapq.merge(tagged(ra, 0), tagged(rb, 1), key=itemgetter(0, 1)):
            key = (side, channel.id)
            if key not in channel_ids:
                skey = (side, schema.id)
                if skey not in schema_ids:
                    schema_ids[skey] = writer.register_schema(schema.name, schema.encoding, schema.data)
                topic = channel.topic if side == 0 or channel.topic not in topics_a else prefix + channel.topic
                channel_ids[key] = writer.register_channel(topic, channel.message_encoding, schema_ids[skey], channel.metadata)
            writer.add_message(channel_ids[key], log_time, message.data, message.publish_time, message.sequence)
            count += 1
        for side, reader in ((0, ra), (1, rb)):
            for meta in reader.iter_metadata():
                writer.add_metadata(meta.name if side == 0 else f"sitl:{meta.name}", dict(meta.metadata))
        seen = set()
        for reader in (ra, rb):
            for att in reader.iter_attachments():
                if att.name not in seen:
                    seen.add(att.name)
                    writer.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)
        writer.finish()
    return count
