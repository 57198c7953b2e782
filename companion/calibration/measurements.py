"""Measurement files: CSV, one sample a row, units in the header (docs/calibration.md).

A header names each column as `<quantity>_<unit>`, e.g. `pwm_us,speed_rad_s`. A few
alternative units are accepted and converted to SI on reading (`speed_rpm`, `force_g`,
`time_ms`, ...); the canonical names are the keys of `QUANTITIES`. Extra columns (voltage,
current, temperature, ...) are ignored. Lines starting with `#` and blank lines are skipped;
the delimiter is a comma (a tab or semicolon header works too). Every problem is one
`CalibrationError` line naming the file and, where it applies, the line and the column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from companion.calibration import CalibrationError

RPM = 2.0 * math.pi / 60.0
DEG = math.pi / 180.0
GRAM_FORCE = 9.80665e-3  # N


@dataclass(frozen=True)
class Quantity:
    key: str  # canonical header (SI units)
    label: str
    units: dict[str, float]  # accepted header -> factor to the canonical unit
    prefix: str  # a header starting with this names the quantity (in an unknown unit)
    text: bool = False
    refused: dict[str, str] = field(default_factory=dict)  # header -> why it is not accepted


QUANTITIES: dict[str, Quantity] = {q.key: q for q in [
    Quantity("pwm_us", "pulse width", {"pwm_us": 1.0}, "pwm"),
    Quantity("speed_rad_s", "rotor speed", {"speed_rad_s": 1.0, "speed_rpm": RPM}, "speed",
             refused={"speed_erpm": "electrical rpm; divide by the motor's pole pairs and name the column speed_rpm"}),
    Quantity("command_rad_s", "commanded rotor speed", {"command_rad_s": 1.0, "command_rpm": RPM}, "command",
             refused={"command_erpm": "electrical rpm; divide by the motor's pole pairs and name the column command_rpm"}),
    Quantity("force_n", "rotor force", {"force_n": 1.0, "force_g": GRAM_FORCE, "force_gf": GRAM_FORCE,
                                         "force_kgf": 1000.0 * GRAM_FORCE}, "force"),
    Quantity("torque_n_m", "rotor torque", {"torque_n_m": 1.0, "torque_n_mm": 1e-3}, "torque"),
    Quantity("time_s", "time", {"time_s": 1.0, "time_ms": 1e-3, "time_us": 1e-6}, "time"),
    Quantity("angle_rad", "swing angle", {"angle_rad": 1.0, "angle_deg": DEG}, "angle"),
    Quantity("rate_rad_s", "swing rate", {"rate_rad_s": 1.0, "rate_deg_s": DEG}, "rate"),
    Quantity("mass_kg", "suspended mass", {"mass_kg": 1.0, "mass_g": 1e-3}, "mass"),
    Quantity("cable_length_m", "cable length", {"cable_length_m": 1.0, "cable_length_cm": 1e-2,
                                                 "cable_length_mm": 1e-3}, "cable_length"),
    Quantity("radius_m", "attachment radius", {"radius_m": 1.0, "radius_cm": 1e-2, "radius_mm": 1e-3}, "radius"),
    Quantity("cable_length_sd_m", "cable length uncertainty", {"cable_length_sd_m": 1.0, "cable_length_sd_cm": 1e-2,
                                                               "cable_length_sd_mm": 1e-3}, "cable_length_sd"),
    Quantity("radius_sd_m", "attachment radius uncertainty", {"radius_sd_m": 1.0, "radius_sd_cm": 1e-2,
                                                              "radius_sd_mm": 1e-3}, "radius_sd"),
    Quantity("period_s", "swing period", {"period_s": 1.0, "period_ms": 1e-3}, "period"),
    Quantity("axis", "body axis (x, y or z)", {"axis": 1.0}, "axis", text=True),
    Quantity("trace_file", "trace file", {"trace_file": 1.0}, "trace", text=True),
]}


@dataclass(frozen=True)
class Measurements:
    """Columns of one CSV file in SI units (text columns as lists of strings)."""

    path: Path
    columns: dict[str, np.ndarray | list[str]]
    headers: dict[str, str]  # canonical key -> the header as written in the file
    lines: np.ndarray  # line number (1-based, in the file) of each row

    def __len__(self) -> int:
        return int(self.lines.shape[0])

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]  # type: ignore[return-value]

    def has(self, key: str) -> bool:
        return key in self.columns

    def where(self, row: int, key: str | None = None) -> str:
        col = f", column {self.headers[key]}" if key else ""
        return f"{self.path}: line {int(self.lines[row])}{col}"

    def error(self, reason: str, row: int | None = None, key: str | None = None) -> CalibrationError:
        where = self.where(row, key) if row is not None else (f"{self.path}: column {self.headers[key]}" if key else str(self.path))
        return CalibrationError(f"{where}: {reason}")


Required = str | tuple[str, ...]  # one canonical key, or alternatives of which exactly one must be present


def read_csv(path: str | Path, required: Sequence[Required], optional: Sequence[str] = (), *,
             allow_empty: Sequence[str] = (), min_rows: int = 1) -> Measurements:
    """Read `path`, finding each required quantity (or one of a tuple of alternatives) and
    any optional ones, converted to SI. Numeric cells must be finite numbers; cells of keys in
    `allow_empty` may be empty (NaN, or '' for text)."""
    path = Path(path)
    try:
        raw = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise CalibrationError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise CalibrationError(f"{path}: is a directory, expected a CSV file") from None
    except UnicodeDecodeError:
        raise CalibrationError(f"{path}: not a text (UTF-8) CSV file") from None
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read: {exc.strerror}") from None

    rows: list[tuple[int, list[str]]] = []
    header: list[str] | None = None
    delimiter = ","
    for lineno, line in enumerate(raw.splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        if header is None:
            delimiter = next((d for d in (",", "\t", ";") if d in text), ",")
            header = [h.strip().lower() for h in text.split(delimiter)]
            continue
        rows.append((lineno, [c.strip() for c in text.split(delimiter)]))
    expected = _describe_required(required)
    if header is None:
        raise CalibrationError(f"{path}: empty file (expected a header row such as {expected})")

    def find(key: str) -> str | None:
        q = QUANTITIES[key]
        hits = [h for h in header if h in q.units]
        if len(hits) > 1:
            raise CalibrationError(f"{path}: columns {' and '.join(hits)} both give the {q.label}; keep one")
        return hits[0] if hits else None

    headers: dict[str, str] = {}
    for req in required:
        alts = (req,) if isinstance(req, str) else tuple(req)
        found = [(k, h) for k in alts if (h := find(k)) is not None]
        if len(found) > 1:
            raise CalibrationError(f"{path}: give only one of the columns {', '.join(h for _, h in found)}")
        if not found:
            raise CalibrationError(f"{path}: missing column for {_missing(alts, header)}")
        headers[found[0][0]] = found[0][1]
    for key in optional:
        h = find(key)
        if h is not None:
            headers[key] = h
    dup = sorted({h for h in header if header.count(h) > 1 and h})
    if dup:
        raise CalibrationError(f"{path}: column {dup[0]} appears twice in the header")
    if not rows:
        raise CalibrationError(f"{path}: no data rows (only the header {','.join(header)})")
    if len(rows) < min_rows:
        raise CalibrationError(f"{path}: too few rows ({len(rows)}); need at least {min_rows}")

    index = {h: i for i, h in enumerate(header)}
    columns: dict[str, np.ndarray | list[str]] = {}
    for key, h in headers.items():
        q = QUANTITIES[key]
        col = index[h]
        factor = q.units[h]
        values: list = []
        for lineno, cells in rows:
            if len(cells) != len(header):
                raise CalibrationError(f"{path}: line {lineno}: {len(cells)} field{'s' * (len(cells) != 1)}, "
                                       f"the header has {len(header)}")
            cell = cells[col]
            if cell == "":
                if key not in allow_empty:
                    raise CalibrationError(f"{path}: line {lineno}, column {h}: empty cell")
                values.append("" if q.text else math.nan)
                continue
            if q.text:
                values.append(cell)
                continue
            try:
                v = float(cell)
            except ValueError:
                raise CalibrationError(f"{path}: line {lineno}, column {h}: not a number: '{cell}'") from None
            if not math.isfinite(v):
                raise CalibrationError(f"{path}: line {lineno}, column {h}: {cell} (every value must be a finite number)")
            values.append(v * factor)
        columns[key] = values if q.text else np.array(values, float)
    return Measurements(path, columns, headers, np.array([ln for ln, _ in rows], int))


def require_increasing(m: Measurements, key: str = "time_s") -> None:
    """Timestamps must increase strictly; the error names the first offending line."""
    t = m[key]
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise m.error(f"not increasing ({t[i]:.6g} after {t[i - 1]:.6g}); rows must be in time order", i, key)


def _describe_required(required: Sequence[Required]) -> str:
    parts = []
    for req in required:
        alts = (req,) if isinstance(req, str) else tuple(req)
        parts.append("|".join(alts))
    return ",".join(parts)


def _missing(alts: tuple[str, ...], header: list[str]) -> str:
    names = [h for k in alts for h in QUANTITIES[k].units]
    labels = " or ".join(QUANTITIES[k].label for k in alts)
    msg = f"{labels} ({', '.join(names)})"
    for k in alts:
        q = QUANTITIES[k]
        for h in header:
            if h in q.refused:
                return f"{msg}: {h} is {q.refused[h]}"
            if h.startswith(q.prefix) and h not in q.units:
                return f"{msg}: unknown unit in '{h}'"
    return f"{msg}; the header has {', '.join(header) or 'nothing'}"
