"""Writing fitted values into a vehicle file, keeping everything else as it was.

The file is edited with tomlkit: comments, key order, blank lines and the formatting of
every value not being updated stay byte for byte; an updated value keeps its trailing
comment (moved so the comment stays in its column where it fits). Numbers are written with
five significant digits, in the shipped files' style (`1.8182e-5`, `0.059`, `1528.3`).

Nothing is written unless the updated text loads with `companion.config.vehicle.load_vehicle_text`
(a file that `extends` another is merged over its base exactly as at run time): a
calibration never leaves a vehicle file that would not load. Writes are atomic (a temporary file in the same directory, then rename), so a
failure leaves the old file intact. A value a file inherits (`extends`) is written into the
file as an override, adding its table when the file has none.

    from companion.calibration.vehicle_update import write_updated_vehicle
    vehicle = write_updated_vehicle("hex550.toml", fit.vehicle_updates(), "calibrated.toml")
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping, Sequence

import tomlkit
from tomlkit.exceptions import TOMLKitError

from companion.calibration import CalibrationError
from companion.config.validated_toml import ConfigError
from companion.config.vehicle import Vehicle, load_vehicle, load_vehicle_text

DIGITS = 5

Update = float | Sequence[float | None]  # None in a sequence: keep that element as it is


def format_number(x: float, digits: int = DIGITS) -> str:
    """A float as TOML text with `digits` significant digits: 1.8182e-5, 0.059, 1528.3, 2.0."""
    x = float(x)
    if not math.isfinite(x):
        raise CalibrationError(f"cannot write a non-finite number ({x})")
    if x == 0.0:
        return "0.0"
    if abs(x) < 1e-3 or abs(x) >= 1e6:
        mant, exp = f"{x:.{digits - 1}e}".split("e")
        mant = mant.rstrip("0")
        mant = mant + "0" if mant.endswith(".") else mant
        return f"{mant}e{int(exp)}"
    s = f"{x:.{digits}g}"
    if "e" in s:  # cannot happen in the range above, but keep the output valid TOML
        return format_number(x, digits + 1)
    return s if "." in s else s + ".0"


def format_value(value: Any, digits: int = DIGITS) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_number(v, digits) for v in value) + "]"
    return format_number(value, digits)


def read_text(path: str | Path) -> str:
    path = Path(path)
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            return fh.read()
    except FileNotFoundError:
        raise CalibrationError(f"{path}: no such vehicle file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read: {exc}") from None


def parse_document(text: str, source: str) -> tomlkit.TOMLDocument:
    try:
        return tomlkit.parse(text)
    except TOMLKitError as exc:
        raise CalibrationError(f"{source}: not valid TOML: {exc}") from None


def get_value(doc: Any, key: str) -> Any:
    """The plain value at a dotted key (`esc.map_fwd`), or None when absent."""
    node = doc
    for part in key.split("."):
        if not hasattr(node, "get") or part not in node:
            return None
        node = node[part]
    return node.unwrap() if hasattr(node, "unwrap") else node


# the Vehicle attribute holding each key a calibration writes (for inherited values)
_EFFECTIVE = {
    "body.inertia_kg_m2": lambda v: v.inertia,
    "rotors.thrust_coeff_fwd": lambda v: v.thrust_coeff_fwd,
    "rotors.thrust_coeff_rev": lambda v: v.thrust_coeff_rev,
    "rotors.drag_ratio_m": lambda v: v.drag_ratio_m,
    "esc.map_fwd": lambda v: v.esc.map_fwd,
    "esc.map_rev": lambda v: v.esc.map_rev,
    "esc.time_constant_s": lambda v: v.esc.time_constant_s,
    "esc.reversal_time_s": lambda v: v.esc.reversal_time_s,
}


def effective_value(vehicle: Vehicle, key: str) -> Any:
    """The value `key` has in a loaded vehicle (own or inherited), as plain numbers; None if unknown."""
    get = _EFFECTIVE.get(key)
    if get is None:
        return None
    value = get(vehicle)
    return [float(x) for x in value] if hasattr(value, "__len__") else float(value)


def updated_text(text: str, updates: Mapping[str, Update], source: str = "<vehicle>",
                 current: Vehicle | None = None) -> str:
    """The vehicle file `text` with `updates` ({'rotors.thrust_coeff_fwd': 1.82e-5, ...}) applied.

    None elements of a sequence keep the element's present value: the file's own, else the
    one `current` (the loaded vehicle) has, e.g. inherited through `extends`."""
    doc = parse_document(text, source)
    for key, value in updates.items():
        *tables, name = key.split(".")
        node: Any = doc
        for part in tables:
            if part not in node:
                node[part] = tomlkit.table()  # an override of an inherited table
            if not hasattr(node[part], "get"):
                raise CalibrationError(f"{source}: {'.'.join(tables)} is not a table; cannot write {key}")
            node = node[part]
        old = node.get(name)
        if isinstance(value, (list, tuple)):
            if any(v is None for v in value):
                present = old.unwrap() if old is not None and hasattr(old, "unwrap") else old
                if present is None and current is not None:
                    present = effective_value(current, key)
                if not isinstance(present, list) or len(present) != len(value):
                    raise CalibrationError(f"{source}: {key}: expected {len(value)} numbers to keep the unmeasured ones")
                value = [c if v is None else v for v, c in zip(value, present)]
        raw = format_value(value)
        if old is not None:
            old_raw = old.as_string()
            comment_ws = old.trivia.comment_ws
            node[name] = tomlkit.value(raw)
            new = node[name]
            if old.trivia.comment:
                pad = len(comment_ws) - (len(raw) - len(old_raw))
                new.trivia.comment_ws = " " * max(pad, 1)
                new.trivia.comment = old.trivia.comment
        else:
            node[name] = tomlkit.value(raw)
    return tomlkit.dumps(doc)


def validate_text(text: str, path: str | Path) -> Vehicle:
    """Load vehicle-file text as `load_vehicle` would load it from `path` (ConfigError if it
    would not load); a relative `extends` base resolves as it will for the real file."""
    return load_vehicle_text(text, path)


def write_updated_vehicle(source: str | Path, updates: Mapping[str, Update], dest: str | Path | None = None) -> Vehicle:
    """Apply `updates` to the vehicle file `source` and write the result to `dest` (default:
    `source`, in place), only if it loads and validates. Returns the loaded Vehicle.

    `updates` maps dotted keys to values, e.g. the fits' `vehicle_updates()`:
    {'esc.map_fwd': [a, b, c], 'rotors.thrust_coeff_fwd': c_plus, 'body.inertia_kg_m2': [jx, None, jz]}
    (None: keep that element)."""
    source = Path(source)
    dest = source if dest is None else Path(dest)
    current = None
    if any(isinstance(v, (list, tuple)) and None in v for v in updates.values()):
        try:
            current = load_vehicle(source)
        except ConfigError:
            current = None
    text = updated_text(read_text(source), updates, str(source), current)
    try:
        vehicle = validate_text(text, dest)
    except ConfigError as exc:
        raise CalibrationError(f"not writing {dest}: the updated vehicle file would not load: {exc}") from None
    _atomic_write(dest, text)
    return vehicle


def _atomic_write(dest: Path, text: str) -> None:
    directory = dest.parent if str(dest.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise CalibrationError(f"cannot write {dest}: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        if dest.exists():
            os.chmod(tmp, dest.stat().st_mode & 0o7777)
        else:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, dest)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise CalibrationError(f"cannot write {dest}: {exc.strerror or exc}") from None
