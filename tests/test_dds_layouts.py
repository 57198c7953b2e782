"""The companion's px4_msgs types against the px4_msgs release branches.

`tests/data/px4_msgs_layouts.json` is `tools/px4_msgs_digest.py`'s digest of the `.msg` files
of PX4/px4_msgs `release/1.16`, `release/1.17` and `release/1.18` (commits inside). A wrong
field name, type, order or array size, or a wrong MESSAGE_VERSION (hence topic name), fails
here: DDS itself would not notice (the agent matches on names only)."""

import json
from pathlib import Path

import numpy as np
import pytest

from companion.links.dds import px4_msgs  # cyclonedds is a declared test dependency: missing, it fails

DIGEST = json.loads((Path(__file__).parent / "data/px4_msgs_layouts.json").read_text())
CASES = [(rel, name) for rel in px4_msgs.RELEASES for name in px4_msgs.RELEASES[rel].types]


def test_every_supported_release_is_in_the_digest():
    assert set(px4_msgs.RELEASES) == set(DIGEST)
    for rel, r in px4_msgs.RELEASES.items():
        # (the digest also holds topics only the SITL's ULog writes: tests/test_px4_ulog.py)
        assert set(r.types) <= set(DIGEST[rel]["messages"]), rel


@pytest.mark.parametrize("rel,name", CASES, ids=[f"{r}-{n}" for r, n in CASES])
def test_layout_matches_the_msg_file(rel, name):
    expected = [tuple(f) for f in DIGEST[rel]["messages"][name]["fields"]]
    assert [tuple(f) for f in px4_msgs.layout(px4_msgs.RELEASES[rel].types[name])] == expected


@pytest.mark.parametrize("rel,name", CASES, ids=[f"{r}-{n}" for r, n in CASES])
def test_message_version_and_topic_name(rel, name):
    r = px4_msgs.RELEASES[rel]
    version = DIGEST[rel]["messages"][name]["version"]
    assert r.versions.get(name, 0) == version
    snake = "".join("_" + c.lower() if c.isupper() else c for c in name).lstrip("_")
    assert r.topic(snake, "out", name).endswith(snake + (f"_v{version}" if version else ""))


def test_wire_size_of_actuator_motors_is_xcdr1_final():
    """4-byte encapsulation header (CDR little-endian) + 8 + 8 + 2 + 2 padding + 12 x 4."""
    sample = px4_msgs.default_sample(px4_msgs.ActuatorMotors)
    data = sample.serialize()
    assert data[:2] == b"\x00\x01" and len(data) == 4 + 8 + 8 + 2 + 2 + 48


def test_type_names_are_px4s():
    for r in px4_msgs.RELEASES.values():
        for name, cls in r.types.items():
            assert cls.__idl_typename__ == f"px4_msgs::msg::dds_::{name}_"


def test_unknown_release_is_refused_by_name():
    with pytest.raises(ValueError, match="1.14.*1.16, 1.17, 1.18"):
        px4_msgs.release("1.14")


def _random_sample(cls, rng):
    values = {}
    ints = {"uint8": (0, 255), "int8": (-128, 127), "uint16": (0, 65535), "int16": (-32768, 32767),
            "uint32": (0, 2**32 - 1), "int32": (-2**31, 2**31 - 1), "uint64": (0, 2**64 - 1), "int64": (-2**63, 2**63 - 1)}

    def one(kind):
        if kind == "bool":
            return bool(rng.integers(2))
        if kind.startswith("float"):
            x = float(rng.normal() * 1e3)
            return float(np.float32(x)) if kind == "float32" else x
        lo, hi = ints[kind]
        return int(rng.integers(lo, hi, endpoint=True, dtype=np.int64 if lo < 0 else np.uint64))

    for f in px4_msgs.layout(cls):
        values[f.name] = [one(f.type) for _ in range(f.length)] if f.length else one(f.type)
    return cls(**values)


@pytest.mark.parametrize("rel,name", CASES, ids=[f"{r}-{n}" for r, n in CASES])
def test_fast_serializer_writes_cyclones_bytes_and_reads_them_back(rel, name):
    """The precompiled XCDR1 codec (fixed_cdr) against Cyclone's own serializer."""
    from cyclonedds.idl import IdlStruct

    cls = px4_msgs.RELEASES[rel].types[name]
    rng = np.random.default_rng(7)
    for _ in range(20):
        sample = _random_sample(cls, rng)
        data = sample.serialize()
        assert data == IdlStruct.serialize(sample)
        assert cls.deserialize(data) == sample == IdlStruct.deserialize.__func__(cls, data)
