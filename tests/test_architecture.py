"""The package boundaries the design keeps, checked on the import statements of every module
(top-level and inside functions alike):

- the flight application (`companion`) never imports the simulator (`sitl`), except its
  command-line entry (`companion/cli/`, `companion/__main__.py`), which starts simulations;
- `firmware_bridge` is a leaf: it imports neither `companion` nor `sitl`;
- estimation, control, fault handling, the models and the flight logic are pure: no
  sockets, clocks, threads, event loops, files or logs.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CLI_ENTRY = ("companion/cli/", "companion/__main__.py")
PURE_PACKAGES = ("companion/models", "companion/estimation", "companion/control", "companion/fault", "companion/flight")
IMPURE_MODULES = {"socket", "select", "asyncio", "threading", "time", "serial", "subprocess", "mcap", "pymavlink",
                  "companion.links", "companion.runtime", "companion.flightlog", "logging"}


def imported_modules(path: Path) -> set[str]:
    """Every module `path` imports (absolute names; relative imports resolved to the package)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                names.add(f"{base}.{node.module}" if node.module else base)
            elif node.module:
                names.add(node.module)
                names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def violations(files: list[Path], forbidden: tuple[str, ...]) -> list[str]:
    """`file: module` for every import of a forbidden package (or one of its modules)."""
    out = []
    for f in files:
        for name in sorted(imported_modules(f)):
            if any(name == bad or name.startswith(bad + ".") for bad in forbidden):
                out.append(f"{f.relative_to(ROOT)}: imports {name}")
    return out


def python_files(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*.py") if "generated" not in p.parts)


def test_the_flight_application_never_imports_the_simulator():
    files = [f for f in python_files("companion")
             if not str(f.relative_to(ROOT)).startswith(CLI_ENTRY)]
    assert len(files) > 40
    assert violations(files, ("sitl",)) == []


def test_firmware_bridge_is_a_leaf():
    assert violations(python_files("firmware_bridge"), ("companion", "sitl")) == []


@pytest.mark.parametrize("package", PURE_PACKAGES)
def test_estimation_and_control_are_pure(package):
    assert violations(python_files(package), tuple(sorted(IMPURE_MODULES))) == []


def test_the_checker_sees_a_forbidden_import_wherever_it_is(tmp_path, monkeypatch):
    """The checks above can fail: a module that reaches the simulator from inside a
    function, or with `from sitl import ...`, is reported."""
    monkeypatch.setattr(f"{__name__}.ROOT", tmp_path)
    mod = tmp_path / "companion" / "flight" / "sneaky.py"
    mod.parent.mkdir(parents=True)
    mod.write_text("import math\n\ndef f():\n    from sitl.inprocess import simulate\n    return simulate\n")
    other = tmp_path / "companion" / "flight" / "other.py"
    other.write_text("from sitl import scenario\nimport time\n")
    found = violations([mod, other], ("sitl",))
    assert found == ["companion/flight/sneaky.py: imports sitl.inprocess",
                     "companion/flight/sneaky.py: imports sitl.inprocess.simulate",
                     "companion/flight/other.py: imports sitl", "companion/flight/other.py: imports sitl.scenario"]
    assert violations([other], ("time",)) == ["companion/flight/other.py: imports time"]
