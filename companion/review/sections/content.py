"""What a review section holds (figures, tables, notes, key lines) and how its text spells
numbers and events; `companion.review.html` renders it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.review.views import FlightView


MAX_TABLE_ROWS = 400


@dataclass
class Figure:
    """One rendered figure."""

    name: str  # file-name stem (the PNG is <section>-<name>.png)
    title: str
    png: bytes = field(repr=False)
    caption: str = ""
    media_type: str = "image/png"  # or "image/svg+xml" (an animation), embedded the same way


@dataclass
class Table:
    title: str
    header: list[str]
    rows: list[list[str]]
    note: str = ""


@dataclass
class Section:
    id: str
    title: str
    figures: list[Figure] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # what is missing, where data came from
    lines: list[str] = field(default_factory=list)  # a few key numbers

    @property
    def empty(self) -> bool:
        return not self.figures and not self.tables and not self.lines


def missing_notes(views: list[FlightView], topic: str, what: str = "") -> list[str]:
    """Notes for the flights whose log lacks `topic`."""
    out = []
    for v in views:
        if v.get(topic) is None:
            who = f"{v.label}: " if len(views) > 1 else ""
            out.append(f"{who}no {topic} channel in this log" + (f" ({what})" if what else "") + ".")
    return out


def event_detail(d: dict) -> str:
    """An event's detail, numbers to 4 significant digits."""
    def one(x):
        if isinstance(x, float):
            return f"{x:.4g}"
        if isinstance(x, list):
            return "[" + ", ".join(one(y) for y in x) + "]"
        return str(x)
    return ", ".join(f"{k}={one(v)}" for k, v in d.items())


def fmt(x, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, float) and math.isnan(x):
        return "-"
    if isinstance(x, float):
        if x.is_integer() and abs(x) < 1e15:
            return str(int(x))
        return f"{x:.{digits}g}" if abs(x) < 1e-3 or abs(x) >= 1e5 else f"{x:.{digits}f}"
    return str(x)


def limited(table: Table) -> Table:
    if len(table.rows) > MAX_TABLE_ROWS:
        n = len(table.rows)
        keep = MAX_TABLE_ROWS // 2
        table.rows = table.rows[:keep] + [["..."] * len(table.header)] + table.rows[-keep:]
        table.note = (table.note + " " if table.note else "") + f"{n} rows; the first and last {keep} shown."
    return table
