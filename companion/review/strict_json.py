"""Metrics and summaries as JSON any strict reader accepts.

A metric that could not be computed is NaN (no track phase to score, a deck landing's
position error) and a bound never reached may be infinite; Python's `json` writes those as
`NaN` and `Infinity`, which RFC 8259 has no word for and strict readers (JavaScript's
`JSON.parse`, `jq`, most other languages) refuse. Every metrics or summary file the
command line writes (`companion sim --metrics`, `companion run --metrics`, campaigns,
`companion review --metrics`) goes through `json_text`: a non-finite number is `null`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


def strict(value: Any) -> Any:
    """`value` with every non-finite float (NaN, +-inf) inside dicts, lists and tuples
    replaced by None; everything else as it was."""
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    if isinstance(value, (float, np.floating)) and not math.isfinite(value):
        return None
    return value


def json_text(value: Any, indent: int = 2) -> str:
    """Strict JSON text of `value` (non-finite numbers as null; objects JSON has no type
    for as their `str`), newline-terminated."""
    return json.dumps(strict(value), indent=indent, default=str, allow_nan=False) + "\n"


def write_json(path: Path, value: Any, indent: int = 2) -> None:
    """Write `json_text(value)` to `path`."""
    Path(path).write_text(json_text(value, indent))
