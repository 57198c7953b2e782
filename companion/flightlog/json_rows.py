"""JSON messages of a whole series at once: columns in, one message per row out.

A recorded flight (the in-process simulators) has every message of a channel ready as
columns: field -> an array whose first axis is the tick. `encode_rows` turns them into the
per-tick JSON messages `FlightLog.write` would write for each row, with a constant number
of library calls per field instead of one serialisation per message: orjson serialises a
field's whole column in one call (C), the column's text is cut into its rows at the
separators the nesting depth dictates (numbers never contain brackets or commas), and each
message is one `bytes %` of a per-channel template.

The values are those `FlightLog.write` logs for the same row: a per-row array in float64
is logged in float32 (7 significant digits); a per-row scalar keeps its dtype (a float64
column writes what a Python float would, a float32 column what an np.float32 would).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import orjson

_OPTS = orjson.OPT_SERIALIZE_NUMPY


def _column_rows(name: str, column: np.ndarray, n: int) -> list[bytes]:
    """The JSON text of each row of one column (n rows)."""
    a = np.asarray(column)
    if a.ndim == 0 or a.shape[0] != n:
        raise ValueError(f"field {name!r}: expected {n} rows, got shape {a.shape}")
    if a.dtype.kind not in "fiub":
        raise TypeError(f"field {name!r}: only numeric or boolean columns can be written as rows, got {a.dtype}")
    if a.ndim > 1 and a.dtype == np.float64:
        a = a.astype(np.float32)  # as FlightLog.write logs a float64 array
    if n == 0:
        return []
    text = orjson.dumps(np.ascontiguousarray(a), option=_OPTS)
    depth = a.ndim - 1  # brackets of one row
    body = text[a.ndim:-a.ndim]  # without the column's own brackets and the first/last row's
    if depth == 0:
        return body.split(b",")
    # keep each row's brackets: mark the commas between rows (the only ones after `depth` closing brackets)
    close, open_ = b"]" * depth, b"[" * depth
    return (open_ + body + close).replace(close + b"," + open_, close + b"\n" + open_).split(b"\n")


def encode_rows(columns: Mapping[str, np.ndarray]) -> list[bytes]:
    """One JSON object per row: `{"field": row value, ...}` in the order of `columns`; the
    bytes `orjson.dumps` gives for the row's dict (a test compares them)."""
    names = list(columns)
    if not names:
        raise ValueError("no fields to write")
    n = len(np.asarray(columns[names[0]]))
    template = b"{" + b",".join(orjson.dumps(name).replace(b"%", b"%%") + b":%b" for name in names) + b"}"
    rows = [_column_rows(name, columns[name], n) for name in names]
    return [template % values for values in zip(*rows)]
