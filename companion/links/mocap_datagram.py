"""The motion-capture datagram the companion accepts over UDP (from a mocap relay or the SITL).

One sample per datagram, little-endian, 80 bytes:

    offset size  field
    0      4     magic b"EHMC"
    4      1     version (1)
    5      1     flags: bit 0 = quaternion valid
    6      2     body, uint16: which rigid body: 0 (or 1) the multirotor itself, 2 and up
                 other bodies (a ground vehicle's deck to land on); senders from before
                 this field wrote 0 here (reserved), so their samples are the multirotor's
    8      4     seq, uint32, +1 per sample (gaps = lost samples)
    12     8     time_usec, uint64: when the sample was taken (Unix time from a real relay,
                 simulation time from the SITL)
    20     24    position, 3 x float64, NED (m)
    44     32    quaternion w, x, y, z, 4 x float64 (body -> NED); zeros when not valid
    76     4     CRC-32 (zlib) of bytes 0..75

Anything else (wrong size, magic, version, CRC, non-finite numbers, a quaternion that is
not unit length) is rejected with a reason the caller counts. VISION_POSITION_ESTIMATE
and ATT_POS_MOCAP over MAVLink are the alternative input (`companion.links.mavlink`).
"""

from __future__ import annotations

import math
import struct
import zlib
from typing import NamedTuple

import numpy as np

MAGIC = b"EHMC"
VERSION = 1
FLAG_QUATERNION = 0x01
_BODY = struct.Struct("<4sBBHIQ3d4d")
SIZE = _BODY.size + 4  # 80


class MocapDecodeError(ValueError):
    """A datagram that is not a valid sample; `reason` is a short counter key."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class MocapSample(NamedTuple):  # a NamedTuple: one is built per datagram
    seq: int
    time_usec: int
    position: np.ndarray  # (3,) NED, m
    quaternion: np.ndarray | None  # (4,) w, x, y, z or None
    body: int = 0  # rigid body id (0 or 1: the multirotor)


OWN_BODIES = (0, 1)  # body ids that mean the multirotor itself


def encode(seq: int, time_usec: int, position, quaternion=None, body: int = 0) -> bytes:
    q = (0.0, 0.0, 0.0, 0.0) if quaternion is None else np.asarray(quaternion, float).tolist()
    flags = 0 if quaternion is None else FLAG_QUATERNION
    packed = _BODY.pack(MAGIC, VERSION, flags, body, seq & 0xFFFFFFFF, time_usec, *np.asarray(position, float).tolist(), *q)
    return packed + struct.pack("<I", zlib.crc32(packed))


def decode(data: bytes) -> MocapSample:
    if len(data) != SIZE:
        raise MocapDecodeError("size", f"{len(data)} bytes, expected {SIZE}")
    body = data[:-4]
    if struct.unpack("<I", data[-4:])[0] != zlib.crc32(body):
        raise MocapDecodeError("crc")
    magic, version, flags, body_id, seq, time_usec, px, py, pz, qw, qx, qy, qz = _BODY.unpack(body)
    if magic != MAGIC:
        raise MocapDecodeError("magic")
    if version != VERSION:
        raise MocapDecodeError("version", str(version))
    if not all(math.isfinite(v) for v in (px, py, pz, qw, qx, qy, qz)):
        raise MocapDecodeError("nonfinite")
    quaternion = None
    if flags & FLAG_QUATERNION:
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if abs(norm - 1.0) > 1e-3:
            raise MocapDecodeError("quaternion", f"norm {norm:.4f}")
        quaternion = np.array([qw, qx, qy, qz]) / norm
    return MocapSample(seq, time_usec, np.array([px, py, pz]), quaternion, body_id)
