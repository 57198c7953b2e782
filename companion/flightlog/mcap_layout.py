"""The byte layout of the MCAP records this project reads and writes by hand (MCAP spec,
"Records"): the one definition the flight-log writer's fast path, the review's reader and
the log recovery share. Everything else about the format is left to the `mcap` library.
"""

from __future__ import annotations

import struct
from enum import IntEnum

MAGIC = b"\x89MCAP0\r\n"
RECORD_HEADER = 9  # opcode (u8) + record length (u64)
MESSAGE_FIELDS = struct.Struct("<HIQQ")  # Message record: channel id, sequence, log time, publish time
MESSAGE_HEADER = MESSAGE_FIELDS.size  # 22 bytes before a message's data
MESSAGE_RECORD = struct.Struct("<BQHIQQ")  # opcode, record length, then MESSAGE_FIELDS
CHUNK_FIELDS = struct.Struct("<QQQI")  # Chunk record: start time, end time, uncompressed size, crc
U64 = struct.Struct("<Q")


class Op(IntEnum):
    HEADER = 0x01
    FOOTER = 0x02
    SCHEMA = 0x03
    CHANNEL = 0x04
    MESSAGE = 0x05
    CHUNK = 0x06
    MESSAGE_INDEX = 0x07
    CHUNK_INDEX = 0x08
    ATTACHMENT = 0x09
    ATTACHMENT_INDEX = 0x0A
    STATISTICS = 0x0B
    METADATA = 0x0C
    METADATA_INDEX = 0x0D
    SUMMARY_OFFSET = 0x0E
    DATA_END = 0x0F
