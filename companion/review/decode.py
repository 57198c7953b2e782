"""JSON messages of one channel -> numpy columns, fast.

A flight log holds millions of small JSON messages (ten channels at 200 Hz for an hour
is over 6 million) and almost all of them have the same shape on a given channel: the
same keys in the same order, arrays of the same length, only the numbers change. So the
first message of a channel becomes a *template*: its bytes with every value (number,
true, false, null) replaced by a marker, and the layout of its values (field, shape).
A compiled kernel then checks each message byte for byte against the template and parses
its numbers straight into a (messages x values) float array, 20 to 50 times faster than
building Python objects with a JSON parser. Messages that do not fit the template (a
different array length, a new key, a string that changed) are decoded with orjson, one
by one, and merged in; channels whose template holds strings (mission phases, events,
text log) are decoded with orjson throughout. Either way the result is the same columns.

Column types: numbers and arrays of numbers -> float64 arrays (n,), (n, m), (n, r, c),
NaN where a message lacks the value or has a shorter array; booleans -> bool arrays;
strings and objects -> object arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np
import orjson

import companion._kernels.jit  # noqa: F401  (configures numba's cache directory)
import numba

from companion.review.records import LogError

_njit = numba.njit(cache=True, nogil=True)
MARK = 1  # stands for one value in a template (never a byte of valid JSON outside strings)
_POW10 = np.array([10.0 ** i for i in range(23)])


@_njit
def _parse_number(buf, pos, end):
    """JSON number at buf[pos:] -> (value, position after it, ok)."""
    neg = False
    if buf[pos] == 45:
        neg = True
        pos += 1
    mant = 0
    nd = 0
    e10 = 0
    digits = False
    while pos < end:
        c = buf[pos]
        if c < 48 or c > 57:
            break
        digits = True
        if nd < 18:
            mant = mant * 10 + (c - 48)
            if mant > 0:
                nd += 1
        else:
            e10 += 1
        pos += 1
    if pos < end and buf[pos] == 46:
        pos += 1
        while pos < end:
            c = buf[pos]
            if c < 48 or c > 57:
                break
            digits = True
            if nd < 18:
                mant = mant * 10 + (c - 48)
                e10 -= 1
                if mant > 0:
                    nd += 1
            pos += 1
    if not digits:
        return 0.0, pos, False
    if pos < end and (buf[pos] == 101 or buf[pos] == 69):
        pos += 1
        eneg = False
        if pos < end and (buf[pos] == 45 or buf[pos] == 43):
            eneg = buf[pos] == 45
            pos += 1
        ev = 0
        edigits = False
        while pos < end and 48 <= buf[pos] <= 57:
            if ev < 100000:
                ev = ev * 10 + (buf[pos] - 48)
            edigits = True
            pos += 1
        if not edigits:
            return 0.0, pos, False
        e10 += -ev if eneg else ev
    v = float(mant)
    if (e10 > 22 or e10 < -22) and mant != 0:
        # not exactly computable with one rounding: a value, but the caller decodes the
        # message with orjson instead (magnitudes below 1e-15 or above 1e22 are rare)
        return (-1.0 if neg else 1.0) * v * 10.0 ** e10, pos, False
    if e10 > 0:
        v = v * _POW10[e10]
    elif e10 < 0:
        if mant <= 9007199254740992:  # exact mantissa: one correctly rounded division
            v = v / _POW10[-e10]
        else:  # 17-18 digits: divide the exact mantissa (hi + lo) with a remainder correction
            lo = float(mant - np.int64(v))
            p = _POW10[-e10]
            q = v / p
            ph, pl = _two_prod(q, p)
            v = q + (((v - ph) - pl) + lo) / p
    return (-v if neg else v), pos, True


@_njit
def _two_prod(a, b):
    """a * b = p + e exactly (Dekker)."""
    p = a * b
    c = 134217729.0 * a
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@_njit
def _literal(buf, pos, end, c):
    """true/false/null at buf[pos:] -> (value, length, ok)."""
    if c == 116 and pos + 4 <= end and buf[pos + 1] == 114 and buf[pos + 2] == 117 and buf[pos + 3] == 101:
        return 1.0, 4, True
    if (c == 102 and pos + 5 <= end and buf[pos + 1] == 97 and buf[pos + 2] == 108 and buf[pos + 3] == 115
            and buf[pos + 4] == 101):
        return 0.0, 5, True
    if c == 110 and pos + 4 <= end and buf[pos + 1] == 117 and buf[pos + 2] == 108 and buf[pos + 3] == 108:
        return np.nan, 4, True
    return 0.0, 0, False


@_njit
def _skeleton(buf, pos, end, out):
    """Template of the message buf[pos:end] into `out`; returns (length, values, ok)."""
    j = 0
    v = 0
    in_str = False
    while pos < end:
        c = buf[pos]
        if in_str:
            out[j] = c
            j += 1
            pos += 1
            if c == 92 and pos < end:
                out[j] = buf[pos]
                j += 1
                pos += 1
            elif c == 34:
                in_str = False
            continue
        if c == 32 or c == 10 or c == 13 or c == 9:
            pos += 1
            continue
        if c == 45 or (48 <= c <= 57):
            p0 = pos
            _, pos, ok = _parse_number(buf, pos, end)
            if not ok and (pos == p0 or not (48 <= buf[pos - 1] <= 57)):
                return j, v, False
            out[j] = MARK
            j += 1
            v += 1
            continue
        if c == 116 or c == 102 or c == 110:
            _, n, ok = _literal(buf, pos, end, c)
            if not ok:
                return j, v, False
            pos += n
            out[j] = MARK
            j += 1
            v += 1
            continue
        if c == 34:
            in_str = True
        out[j] = c
        j += 1
        pos += 1
    return j, v, not in_str


@_njit
def _scan(buf, starts, ends, lit, seg_off, seg_len, vals, ok):
    """Parse each message buf[starts[i]:ends[i]] that matches a template into vals[i];
    ok[i] says whether it matched. The template is its literal bytes between values:
    segment j is lit[seg_off[j]:seg_off[j] + seg_len[j]], and a value follows every
    segment but the last."""
    k = seg_off.shape[0] - 1
    for i in range(starts.shape[0]):
        pos = starts[i]
        end = ends[i]
        good = True
        for v in range(k + 1):
            o = seg_off[v]
            n = seg_len[v]
            if pos + n > end:
                good = False
                break
            for q in range(n):
                if buf[pos + q] != lit[o + q]:
                    good = False
                    break
            if not good:
                break
            pos += n
            if v == k:
                break
            if pos >= end:
                good = False
                break
            c = buf[pos]
            if c == 45 or (48 <= c <= 57):
                x, pos, okn = _parse_number(buf, pos, end)
                if not okn:
                    good = False
                    break
            else:
                x, m, okl = _literal(buf, pos, end, c)
                if not okl:
                    good = False
                    break
                pos += m
            vals[i, v] = x
        ok[i] = good and pos == end


def _segments(skel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A template (bytes with MARK for each value) -> literal bytes, segment offsets, lengths."""
    marks = np.flatnonzero(skel == MARK)
    bounds = np.concatenate([[-1], marks, [len(skel)]])
    lengths = np.diff(bounds) - 1
    lit = skel[skel != MARK].copy()
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    return lit, offsets.astype(np.int64), lengths.astype(np.int64)


# -- layout of a template -------------------------------------------------------------

@dataclass(frozen=True)
class Slot:
    """Where one field's values sit in a template's value vector."""

    name: str
    start: int
    shape: tuple[int, ...]
    boolean: bool

    @property
    def size(self) -> int:
        return math.prod(self.shape)


def _count_values(v: Any) -> int | None:
    """Number of template values in v, or None if v holds a string (or an object)."""
    if v is None or isinstance(v, (bool, int, float)):
        return 1
    if isinstance(v, list):
        total = 0
        for x in v:
            n = _count_values(x)
            if n is None:
                return None
            total += n
        return total
    return None


def _shape(v: Any) -> tuple[int, ...] | None:
    """Shape of a rectangular nest of lists of scalars (None if ragged)."""
    if not isinstance(v, list):
        return ()
    if not v:
        return (0,)
    inner = [_shape(x) for x in v]
    if any(s is None or s != inner[0] for s in inner):
        return None
    return (len(v), *inner[0])


def layout(message: dict) -> list[Slot] | None:
    """The slots of a template message, or None if it cannot be a template (a value is a
    string or an object, or an array is ragged)."""
    slots, pos = [], 0
    for name, value in message.items():
        n = _count_values(value)
        shape = _shape(value)
        if n is None or shape is None:
            return None
        slots.append(Slot(name, pos, shape, isinstance(value, bool)))
        pos += n
    return slots


# -- columns from Python values (the general path) ------------------------------------------

def column(values: list, where: str) -> np.ndarray:
    """One field's values (one per message, None where absent) -> an array."""
    first = next((v for v in values if v is not None), None)
    if first is None:
        return np.full(len(values), np.nan)
    if isinstance(first, bool) and all(v is None or isinstance(v, bool) for v in values):
        return np.array([v is True for v in values], dtype=bool)
    if isinstance(first, (bool, int, float, list)):
        try:
            return np.array(values, dtype=np.float64)
        except (ValueError, TypeError):
            pass
        if isinstance(first, list):
            padded = _pad(values)
            if padded is not None:
                return padded
        odd = next((v for v in values if v is not None and not isinstance(v, type(first))
                    and not (isinstance(v, (int, float)) and isinstance(first, (int, float)))), None)
        if odd is not None:
            raise LogError(f"{where}: {type(first).__name__} values mixed with {type(odd).__name__} "
                           f"{str(odd)[:30]!r} (wrong schema)")
    out = np.empty(len(values), dtype=object)
    out[:] = values
    return out


def _pad(values: list) -> np.ndarray | None:
    """Ragged arrays of numbers (one or two levels) -> NaN-padded float array."""
    if any(v is not None and not isinstance(v, list) for v in values):
        return None
    rows = [v if isinstance(v, list) else [] for v in values]
    if any(isinstance(x, list) for r in rows for x in r):
        r = max(len(x) for x in rows)
        c = max((len(y) for x in rows for y in x if isinstance(y, list)), default=0)
        out = np.full((len(rows), r, c), np.nan)
        for i, x in enumerate(rows):
            for j, y in enumerate(x):
                if isinstance(y, list) and y:
                    try:
                        out[i, j, :len(y)] = y
                    except (ValueError, TypeError):
                        return None
        return out
    m = max((len(x) for x in rows), default=0)
    out = np.full((len(rows), m), np.nan)
    for i, x in enumerate(rows):
        if x:
            try:
                out[i, :len(x)] = x
            except (ValueError, TypeError):
                return None
    return out


def concat(parts: list[np.ndarray | None], lengths: list[int], where: str) -> np.ndarray:
    """Concatenate one field's blocks (None: the field is absent from that block), padding
    trailing dimensions with NaN."""
    present = [p for p in parts if p is not None]
    if all(p.dtype == bool for p in present) and len(present) == len(parts):
        return np.concatenate(present) if len(present) > 1 else present[0]
    if any(p.dtype == object for p in present):
        out = np.empty(sum(lengths), dtype=object)
        i = 0
        for p, n in zip(parts, lengths):
            if p is not None:
                if p.dtype == object:
                    out[i:i + n] = p
                else:
                    for j in range(n):
                        out[i + j] = p[j].tolist() if p.ndim > 1 else p[j].item()
            i += n
        return out
    ndim = max(p.ndim for p in present)
    trailing = [0] * (ndim - 1)
    for p in present:
        if p.ndim != ndim:
            raise LogError(f"{where}: arrays of different nesting on one channel (wrong schema)")
        trailing = [max(a, b) for a, b in zip(trailing, p.shape[1:])]
    if len(present) == len(parts) and all(list(p.shape[1:]) == trailing for p in present):
        return (np.concatenate(present) if len(present) > 1 else present[0]).astype(np.float64, copy=False)
    out = np.full((sum(lengths), *trailing), np.nan)
    i = 0
    for p, n in zip(parts, lengths):
        if p is not None:
            out[(slice(i, i + n), *(slice(0, s) for s in p.shape[1:]))] = p
        i += n
    return out


# -- one channel ---------------------------------------------------------------------

@dataclass
class ChannelDecoder:
    """Accumulates one channel's messages (fed chunk by chunk) into columns.

    `fields`: the fields to keep (None: all). `feed` takes a uint8 view of a buffer and
    the message data ranges in it; `finish` returns (log times, columns)."""

    topic: str
    fields: frozenset[str] | None = None
    count: int = 0
    _template: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    _slots: list[Slot] | None = None
    _k: int = 0
    _generic: bool = False
    _blocks: list[dict[str, np.ndarray]] = field(default_factory=list)
    _lengths: list[int] = field(default_factory=list)
    _times: list[np.ndarray] = field(default_factory=list)

    def _parse_one(self, data: bytes, index: int, log_time: int) -> dict:
        try:
            obj = orjson.loads(data)
        except orjson.JSONDecodeError as exc:
            raise LogError(f"{self.topic}: message {index + 1} (log time {log_time * 1e-9:.3f} s) "
                           f"is not valid JSON ({exc.msg})") from None
        if not isinstance(obj, dict):
            raise LogError(f"{self.topic}: message {index + 1} (log time {log_time * 1e-9:.3f} s) "
                           f"is a JSON {type(obj).__name__}, not an object")
        return obj

    def _set_template(self, buf: np.ndarray, start: int, end: int, obj: dict) -> None:
        slots = layout(obj)
        if slots is None:
            self._generic = True
            return
        out = np.empty(end - start, dtype=np.uint8)
        n, k, ok = _skeleton(buf, start, end, out)
        if not ok or k != sum(s.size for s in slots):
            self._generic = True
            return
        self._template, self._slots, self._k = _segments(out[:n]), slots, k

    def _wanted(self, name: str) -> bool:
        return self.fields is None or name in self.fields or name == "t"

    def feed(self, buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, log_times: np.ndarray) -> None:
        n = len(starts)
        if n == 0:
            return
        base = self.count
        if self._template is None and not self._generic:
            first = self._parse_one(bytes(buf[starts[0]:ends[0]]), base, int(log_times[0]))
            self._set_template(buf, int(starts[0]), int(ends[0]), first)
        if self._generic:
            rows = [self._parse_one(bytes(buf[s:e]), base + i, int(lt))
                    for i, (s, e, lt) in enumerate(zip(starts.tolist(), ends.tolist(), log_times.tolist()))]
            block = self._columns(rows)
        else:
            vals, ok = self._scan(buf, starts, ends)
            if (~ok).sum() > n // 2:
                # the channel changed shape (say, an array grew): take a new template
                i = int(np.argmin(ok))
                saved = self._template, self._slots, self._k
                obj = self._parse_one(bytes(buf[starts[i]:ends[i]]), base + i, int(log_times[i]))
                self._set_template(buf, int(starts[i]), int(ends[i]), obj)
                vals2, ok2 = self._scan(buf, starts, ends) if self._template is not None and not self._generic else (None, None)
                if ok2 is not None and ok2.sum() > ok.sum():
                    vals, ok = vals2, ok2
                else:
                    self._template, self._slots, self._k = saved
                    self._generic = False
            block = {}
            for s in self._slots:
                if self._wanted(s.name):
                    col = vals[:, s.start:s.start + s.size].reshape((n, *s.shape))
                    block[s.name] = col > 0.5 if s.boolean else col.copy()
            if not ok.all():
                self._merge_misfits(block, buf, starts, ends, log_times, np.flatnonzero(~ok), base)
        self._blocks.append(block)
        self._lengths.append(n)
        self._times.append(np.asarray(log_times, dtype=np.int64))
        self.count += n

    def _scan(self, buf, starts, ends) -> tuple[np.ndarray, np.ndarray]:
        vals = np.empty((len(starts), self._k))
        ok = np.empty(len(starts), dtype=np.bool_)
        lit, off, lens = self._template
        _scan(buf, starts, ends, lit, off, lens, vals, ok)
        return vals, ok

    def _merge_misfits(self, block: dict, buf, starts, ends, log_times, bad: np.ndarray, base: int) -> None:
        """Decode the messages that did not fit the template and put their values in."""
        rows = [self._parse_one(bytes(buf[starts[i]:ends[i]]), base + int(i), int(log_times[i])) for i in bad]
        n = len(starts)
        names = list(block) + [k for r in rows for k in r if k not in block and self._wanted(k)]
        for name in dict.fromkeys(names):
            values: list = [None] * n
            col = block.get(name)
            if col is not None:
                mask = np.ones(n, bool)
                mask[bad] = False
                good = np.flatnonzero(mask)
                if col.dtype == bool:
                    for i in good:
                        values[i] = bool(col[i])
                else:
                    for i in good:
                        values[i] = col[i].tolist() if col.ndim > 1 else float(col[i])
            for i, r in zip(bad, rows):
                values[i] = r.get(name)
            block[name] = column(values, f"{self.topic}.{name}")

    def _columns(self, rows: list[dict]) -> dict[str, np.ndarray]:
        names = dict.fromkeys(k for r in rows for k in r if self._wanted(k))
        return {name: column([r.get(name) for r in rows], f"{self.topic}.{name}") for name in names}

    def feed_bytes(self, messages: Iterable[tuple[int, bytes]]) -> None:
        """Feed (log time, data) pairs (messages outside chunks)."""
        messages = list(messages)
        if not messages:
            return
        joined = b"".join(d for _, d in messages)
        buf = np.frombuffer(joined, dtype=np.uint8)
        lens = np.array([len(d) for _, d in messages], dtype=np.int64)
        ends = np.cumsum(lens)
        self.feed(buf, ends - lens, ends, np.array([t for t, _ in messages], dtype=np.int64))

    def finish(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(log times ns, columns); blocks are merged field by field."""
        times = np.concatenate(self._times) if self._times else np.zeros(0, np.int64)
        names = dict.fromkeys(k for b in self._blocks for k in b)
        cols = {name: concat([b.get(name) for b in self._blocks], self._lengths, f"{self.topic}.{name}")
                for name in names}
        self._blocks.clear()
        return times, cols
