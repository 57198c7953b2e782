"""Reading TOML configuration with errors that name the field and the reason.

Vehicle and scenario files are written by people; a typo must not become a silently
ignored key or a stack trace. `Table` wraps one TOML table, hands out typed values and,
on `finish()`, rejects keys nobody asked for (with a did-you-mean hint). A parser wrapped
in `hint_missing_keys` also names the misspelling behind a missing required key
(`body.mass_kg: missing; body.mas_kg is not a key (a misspelling of mass_kg?)`).

Errors are `ConfigError("hex550.toml: body.mass_kg: must be > 0, got -1")`.
"""

from __future__ import annotations

import copy
import difflib
import functools
import math
import tomllib
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence, TypeVar


class ConfigError(ValueError):
    """A configuration file is wrong; the message names file, field and reason."""


class MissingKey(ConfigError):
    """A required key is absent from `table` (the table's dict, at `path`); `candidates`:
    keys of that table nobody has read yet whose spelling is close to it."""

    def __init__(self, message: str, table: dict, path: str, key: str, candidates: list[str]) -> None:
        super().__init__(message)
        self.table, self.path, self.key, self.candidates = table, path, key, candidates


class UnknownKey(ConfigError):
    """`keys` of `table` (the table's dict) were read by no accessor."""

    def __init__(self, message: str, table: dict, keys: list[str]) -> None:
        super().__init__(message)
        self.table, self.keys = table, keys


_MISSING = object()


def load_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file, turning syntax errors into ConfigError naming the file."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


class Table:
    """A TOML table being read. Every accessor records the key as known."""

    def __init__(self, data: dict[str, Any], source: str, path: str = "") -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: {path or '<top>'}: expected a table, got {type(data).__name__}")
        self._data = data
        self._source = source
        self._path = path
        self._seen: set[str] = set()

    # -- error helpers -------------------------------------------------------------
    def where(self, key: str) -> str:
        return f"{self._path}.{key}" if self._path else key

    def error(self, key: str, reason: str) -> ConfigError:
        return ConfigError(f"{self._source}: {self.where(key)}: {reason}")

    def has(self, key: str) -> bool:
        return key in self._data

    def _get(self, key: str, default: Any) -> Any:
        self._seen.add(key)
        if key in self._data:
            return self._data[key]
        if default is _MISSING:
            unread = [k for k in self._data if k not in self._seen and isinstance(k, str)]
            raise MissingKey(str(self.error(key, "missing")), self._data, self._path, key,
                             difflib.get_close_matches(key, unread, n=3))
        return default

    # -- accessors -----------------------------------------------------------------
    def table(self, key: str, optional: bool = False) -> "Table":
        value = self._get(key, {} if optional else _MISSING)
        if not isinstance(value, dict):
            raise self.error(key, f"expected a table, got {_kind(value)}")
        return Table(value, self._source, self.where(key))

    def tables(self, key: str) -> list["Table"]:
        """An array of tables (`[[key]]`), possibly empty."""
        value = self._get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(key, f"expected an array of tables ([[{key}]]), got {_kind(value)}")
        return [Table(v, self._source, f"{self.where(key)}[{i}]") for i, v in enumerate(value)]

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        lo: float | None = None,
        hi: float | None = None,
    ) -> float:
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"expected a number, got {_kind(value)}")
        value = float(value)
        self._check_number(key, value, positive, nonnegative, lo, hi)
        return value

    def integer(self, key: str, default: Any = _MISSING, *, lo: int | None = None, hi: int | None = None) -> int:
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {_kind(value)}")
        if lo is not None and value < lo:
            raise self.error(key, f"must be >= {lo}, got {value}")
        if hi is not None and value > hi:
            raise self.error(key, f"must be <= {hi}, got {value}")
        return value

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        value = self._get(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {_kind(value)}")
        return value

    def string(self, key: str, default: Any = _MISSING, *, choices: Iterable[str] | None = None) -> str:
        value = self._get(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {_kind(value)}")
        if choices is not None:
            options = list(choices)
            if value not in options:
                hint = difflib.get_close_matches(value, options, n=1)
                extra = f" (did you mean '{hint[0]}'?)" if hint else ""
                raise self.error(key, f"unknown value '{value}'{extra}; expected one of {', '.join(options)}")
        return value

    def vector(
        self,
        key: str,
        length: int | None = None,
        default: Any = _MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        min_length: int = 1,
    ) -> tuple[float, ...]:
        value = self._get(key, default)
        if not isinstance(value, (list, tuple)):
            raise self.error(key, f"expected an array of numbers, got {_kind(value)}")
        if length is not None and len(value) != length:
            raise self.error(key, f"expected {length} numbers, got {len(value)}")
        if len(value) < min_length:
            raise self.error(key, f"expected at least {min_length} numbers, got {len(value)}")
        out = []
        for i, item in enumerate(value):
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise self.error(key, f"element {i}: expected a number, got {_kind(item)}")
            item = float(item)
            self._check_number(f"{key}[{i}]", item, positive, nonnegative, None, None)
            out.append(item)
        return tuple(out)

    def finish(self) -> None:
        """Reject keys that no accessor asked for: a typo must not be ignored."""
        unknown = [k for k in self._data if k not in self._seen]
        if unknown:
            key = unknown[0]
            hint = difflib.get_close_matches(key, sorted(self._seen), n=1)
            extra = f" (did you mean '{hint[0]}'?)" if hint else ""
            raise UnknownKey(str(self.error(key, f"unknown key{extra}")), self._data, unknown)

    def _check_number(self, key, value, positive, nonnegative, lo, hi) -> None:
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, got {value}")
        if positive and value <= 0:
            raise self.error(key, f"must be > 0, got {value:g}")
        if nonnegative and value < 0:
            raise self.error(key, f"must be >= 0, got {value:g}")
        if lo is not None and value < lo:
            raise self.error(key, f"must be >= {lo:g}, got {value:g}")
        if hi is not None and value > hi:
            raise self.error(key, f"must be <= {hi:g}, got {value:g}")


Parse = TypeVar("Parse", bound=Callable[..., Any])


def hint_missing_keys(parse: Parse) -> Parse:
    """`parse(data, ...)` whose "missing" error also names the misspelling behind it.

    A key can be told to be a misspelling only once it is known that no accessor of its
    table reads it, so the parse is run again on a copy with the missing key given the
    close key's value: if that table then refuses the close key as unknown, the error names
    it (`body.mass_kg: missing; body.mas_kg is not a key (a misspelling of mass_kg?)`). A
    legitimate key of close spelling (`pwm_max_us` beside a missing `pwm_min_us`) is read,
    so it is never named. Only on the error path; the parse itself is unchanged."""

    @functools.wraps(parse)
    def parse_with_hints(data: dict, *args: Any, **kwargs: Any) -> Any:
        try:
            return parse(data, *args, **kwargs)
        except MissingKey as exc:
            misspelt = _misspelling(parse, data, args, kwargs, exc)
            if misspelt is None:
                raise
            where = f"{exc.path}.{misspelt}" if exc.path else misspelt
            raise ConfigError(f"{exc}; {where} is not a key (a misspelling of {exc.key}?)") from None

    return parse_with_hints  # type: ignore[return-value]


def _misspelling(parse: Callable[..., Any], data: dict, args: tuple, kwargs: dict, exc: MissingKey) -> str | None:
    """The candidate of `exc` that the parse refuses as an unknown key once the missing key
    is given its value (None: none is, or the missing key is not in `data`'s tables)."""
    for candidate in exc.candidates:
        memo: dict = {}
        probe = copy.deepcopy(data, memo)
        table = memo.get(id(exc.table))
        if table is None:  # a table of another file (a mission read by a scenario): its own parser hints
            return None
        table[exc.key] = table[candidate]
        try:
            parse(probe, *args, **kwargs)
        except UnknownKey as refused:
            if refused.table is table and candidate in refused.keys:
                return candidate
        except Exception:  # noqa: BLE001 -- the probe failed elsewhere first: no verdict on the candidate
            pass
    return None


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"string '{value}'"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return f"{type(value).__name__} {value!r}"


def resolve_named_file(name_or_path: str, builtin_dir: Path, kind: str) -> Path:
    """A shipped file by name (`hex550`) or any file by path (`./my.toml`)."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.exists() or "/" in name_or_path:
        if not candidate.exists():
            raise ConfigError(f"{name_or_path}: no such {kind} file")
        return candidate
    builtin = builtin_dir / f"{name_or_path}.toml"
    if builtin.exists():
        return builtin
    names: Sequence[str] = sorted(p.stem for p in builtin_dir.glob("*.toml"))
    # a subfolder (multibody/) holds the files of another vehicle kind: shipped too, so
    # listed, but flown only by `companion sim` (the carrier-platform, docs/carrier-platform.md)
    other_kind = {p.stem: p for p in sorted(builtin_dir.glob("*/*.toml"))}
    if name_or_path in other_kind:
        folder = other_kind[name_or_path].parent.name
        raise ConfigError(f"{name_or_path}: a {folder} {kind} ({folder}/{name_or_path}.toml): that vehicle kind flies "
                          f"in-process only, by `companion sim` with a {folder} scenario (docs/carrier-platform.md)")
    hint = difflib.get_close_matches(name_or_path, [*names, *other_kind], n=1)
    extra = f" (did you mean '{hint[0]}'?)" if hint else ""
    others = "".join(f"; {folder} (in-process, `companion sim`): {', '.join(sorted(n for n, p in other_kind.items() if p.parent.name == folder))}"
                     for folder in sorted({p.parent.name for p in other_kind.values()}))
    raise ConfigError(f"{name_or_path}: no such {kind}{extra}; shipped: {', '.join(names)}{others}")


def load_toml_extending(name_or_path: str, builtin_dir: Path, kind: str) -> tuple[Path, dict[str, Any]]:
    """A shipped file by name or any file by path, with its `extends` chain merged in:
    `extends = "NAME"` (a shipped file, or a path relative to the file) loads the base first
    and merges this file's tables over it key by key; `drop = ["esc.map_rev", ...]` removes
    keys (or whole tables) of the base first, so a file can leave out what its base has (a
    one-way ESC has no reverse map). Returns (path, merged data)."""
    path = resolve_named_file(name_or_path, builtin_dir, kind)
    return path, with_base(load_toml(path), path, builtin_dir, kind)


def with_base(data: dict[str, Any], path: Path, builtin_dir: Path, kind: str,
              chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """`data` (read from `path`) merged over the file its `extends` names, recursively."""
    base_name = data.pop("extends", None)
    drop = data.pop("drop", None)
    if base_name is None:
        if drop is not None:
            raise ConfigError(f"{path.name}: drop: only with extends (it removes keys the file would inherit)")
        return data
    if not isinstance(base_name, str):
        raise ConfigError(f"{path.name}: extends: expected a {kind} name or path, got {base_name!r}")
    relative = path.parent / base_name
    base_path = relative if relative.suffix == ".toml" and relative.exists() else resolve_named_file(base_name, builtin_dir, kind)
    if base_path.resolve() in chain or base_path.resolve() == path.resolve():
        raise ConfigError(f"{path.name}: extends: '{base_name}' extends itself (cycle)")
    base = with_base(load_toml(base_path), base_path, builtin_dir, kind, chain + (path.resolve(),))
    return merge_tables(without(base, drop, f"{path.name}: drop", base_name), data)


def without(base: dict[str, Any], drop: Any, where: str, base_name: str) -> dict[str, Any]:
    """A copy of `base` without the dotted keys of `drop` (`"esc.map_rev"`, a whole table
    `"observer.translation"`, a top-level `"description"`); each must be in the base."""
    if drop is None:
        return base
    if not isinstance(drop, list) or not all(isinstance(k, str) and k for k in drop):
        raise ConfigError(f"{where}: expected an array of dotted key names (\"esc.map_rev\"), got {drop!r}")
    out = copy.deepcopy(base)
    for dotted in drop:
        table = out
        parts = dotted.split(".")
        for depth, part in enumerate(parts):
            if not isinstance(table, dict) or part not in table:
                known = sorted(table) if isinstance(table, dict) else []
                hint = difflib.get_close_matches(part, known, n=1)
                prefix = ".".join(parts[:depth])
                extra = f" (did you mean '{prefix + '.' if prefix else ''}{hint[0]}'?)" if hint else ""
                raise ConfigError(f"{where}: '{dotted}' is not in the base '{base_name}'{extra}")
            if depth == len(parts) - 1:
                del table[part]
            else:
                table = table[part]
    return out


def merge_tables(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """`over` merged into a copy of `base`: tables key by key, anything else replaced."""
    out = dict(base)
    for key, value in over.items():
        out[key] = merge_tables(base[key], value) if isinstance(value, dict) and isinstance(base.get(key), dict) else value
    return out
