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


# -- sitl/ grouped by kind; the ports implement their contract (sitl.ports.port) ------------------

MAX_SITL_TOP_LEVEL_MODULES = 8
# every module of sitl/ports/: the class it holds and the Protocol of sitl.ports.port it implements
PORT_IMPLEMENTATIONS = {
    "sitl.ports.mavlink": ("MavlinkPort", "FlightControllerPort"),
    "sitl.ports.dds": ("DdsPort", "WaitingPort"),
    "sitl.ports.dual": ("DualPort", "WaitingPort"),
    "sitl.ports.mocap_relay": ("MavlinkMocapRelay", "MocapSender"),
}
NOT_PORTS = ("sitl.ports", "sitl.ports.port", "sitl.ports.pty_pair")  # the package, the contract, a cable


def protocol_members(protocol: type) -> tuple[dict[str, object], set[str]]:
    """(methods by name, data attributes) a Protocol asks for, its Protocol bases' included."""
    methods: dict[str, object] = {}
    data: set[str] = set()
    for base in reversed(protocol.__mro__):
        if not getattr(base, "_is_protocol", False) or base.__module__ == "typing":
            continue
        data.update(getattr(base, "__annotations__", {}))
        methods.update({k: v for k, v in vars(base).items() if callable(v) and not k.startswith("_")})
    return methods, data


def _set_on_self(cls: type) -> set[str]:
    """Attributes a class's methods assign on `self` (its instances' data, seen without making one)."""
    import inspect
    import textwrap

    names = set()
    for node in ast.walk(ast.parse(textwrap.dedent(inspect.getsource(cls)))):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(
            node, (ast.AugAssign, ast.AnnAssign)) else []
        for t in targets:
            if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id == "self":
                names.add(t.attr)
    return names


def protocol_mismatches(cls: type, protocol: type) -> list[str]:
    """What `cls` lacks of `protocol`, checked on the class (a port binds sockets or joins a DDS
    domain when made): a method it does not define or defines with other parameters (count
    and which have defaults; names may differ), a data attribute it never sets."""
    import inspect

    def params(f) -> list[inspect.Parameter]:
        return list(inspect.signature(f).parameters.values())[1:]  # without self

    def shape(f) -> list[bool]:
        return [p.default is inspect.Parameter.empty for p in params(f)]

    def spelled(f) -> str:
        return ", ".join(p.name for p in params(f))

    out = []
    methods, data = protocol_members(protocol)
    for name, wanted in sorted(methods.items()):
        got = getattr(cls, name, None)
        if not callable(got):
            out.append(f"{cls.__name__}.{name}: missing")
        elif shape(got) != shape(wanted):
            out.append(f"{cls.__name__}.{name}({spelled(got)}): {protocol.__name__} has {name}({spelled(wanted)})")
    for name in sorted(data - _set_on_self(cls) - set(dir(cls))):
        out.append(f"{cls.__name__}.{name}: never set")
    return out


def test_sitl_has_few_top_level_modules():
    """sitl/ is grouped by kind (ports/, plant/, sensing/, flight_controller/,
    carrier_platform/); only the runners, the scenario, the log and the command line stay at
    the top."""
    top = sorted(p.name for p in (ROOT / "sitl").glob("*.py"))
    assert len(top) <= MAX_SITL_TOP_LEVEL_MODULES, top


def test_each_port_module_implements_its_protocol():
    import importlib

    from sitl.ports import port

    modules = sorted(".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
                     for p in (ROOT / "sitl" / "ports").glob("*.py"))
    assert sorted(set(modules) - set(NOT_PORTS)) == sorted(PORT_IMPLEMENTATIONS), \
        "a module of sitl/ports/ that is not listed in PORT_IMPLEMENTATIONS (with the Protocol it implements)"
    for module, (cls_name, protocol_name) in PORT_IMPLEMENTATIONS.items():
        cls = getattr(importlib.import_module(module), cls_name)
        assert protocol_mismatches(cls, getattr(port, protocol_name)) == [], module


def test_the_protocol_check_sees_a_missing_or_different_member():
    from sitl.ports.mavlink import MavlinkPort
    from sitl.ports.port import FlightControllerPort, MocapSender, WaitingPort

    class Incomplete(MavlinkPort):
        flush = None  # not a method

        def deliver(self, item, now_us):  # one parameter more
            return None

    assert protocol_mismatches(Incomplete, FlightControllerPort) == [
        "Incomplete.deliver(item, now_us): FlightControllerPort has deliver(item)",
        "Incomplete.flush: missing"]
    assert protocol_mismatches(MavlinkPort, WaitingPort) == ["MavlinkPort.wait: missing"]

    class Sender:
        def send(self, datagram):
            self.sent = datagram

        def describe(self):
            return "x"

        def close(self):
            pass

    assert protocol_mismatches(Sender, MocapSender) == ["Sender.tx_dropped: never set"]


# -- no import cycle ------------------------------------------------------------------

CYCLE_PACKAGES = ("companion", "sitl", "firmware_bridge")


def module_name(path: Path, root: Path) -> str:
    """The dotted name of the module at `path` (a package's `__init__.py`: the package)."""
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def project_imports(path: Path, root: Path, modules: set[str]) -> set[str]:
    """The project's modules `path` imports, at the top or inside a function: `from P import x`
    is an import of the module P.x when there is one, and of P (whose `__init__` runs) too."""
    tree = ast.parse(path.read_text(), filename=str(path))
    own = module_name(path, root)
    package = own if path.name == "__init__.py" else own.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
    found = set()
    for name in names:
        while name and name not in modules:  # `import a.b.c` of a function or class name: its module
            name = name.rpartition(".")[0]
        if name and name != own:
            found.add(name)
    return found


def import_graph(root: Path, packages: tuple[str, ...]) -> dict[str, set[str]]:
    """module -> the project's modules it imports, over every module of `packages` under `root`."""
    files = [p for pkg in packages for p in sorted((root / pkg).rglob("*.py")) if "generated" not in p.parts]
    modules = {module_name(p, root) for p in files}
    return {module_name(p, root): project_imports(p, root, modules) for p in files}


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in graph:
                    continue
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1:
                    cycles.append(sorted(component))
    return sorted(cycles)


def test_no_import_cycle_anywhere():
    """No module of the product reaches itself through its imports, at the top or inside a
    function (a cycle means two modules that are one concept, or a shared part not yet its own)."""
    graph = import_graph(ROOT, CYCLE_PACKAGES)
    assert len(graph) > 120
    assert import_cycles(graph) == []


def test_the_cycle_checker_sees_a_cycle_wherever_it_is(tmp_path):
    """The check above can fail: a cycle through an import inside a function, through
    `from package import module` and through a relative import is reported; a package whose
    `__init__` imports its modules is not a cycle by itself."""
    pkg = tmp_path / "companion" / "review"
    (pkg / "sections").mkdir(parents=True)
    (tmp_path / "companion" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "figures.py").write_text("import math\n\nfrom companion.review.metrics import match\n")
    (pkg / "metrics.py").write_text("def f():\n    from companion.review import deck\n    return deck.g\n")
    (pkg / "deck.py").write_text("from companion.review.figures import Figure\n")
    (pkg / "sections" / "__init__.py").write_text("from companion.review.sections.a import section_a\n")
    (pkg / "sections" / "a.py").write_text("from companion.review.sections.b import helper\n")
    (pkg / "sections" / "b.py").write_text("from . import a\n")
    (pkg / "sections" / "c.py").write_text("from companion.review.sections.a import section_a\n")
    graph = import_graph(tmp_path, ("companion",))
    assert graph["companion.review.figures"] == {"companion.review.metrics"}
    assert graph["companion.review.metrics"] == {"companion.review", "companion.review.deck"}
    assert import_cycles(graph) == [["companion.review.deck", "companion.review.figures", "companion.review.metrics"],
                                    ["companion.review.sections", "companion.review.sections.a",
                                     "companion.review.sections.b"]]
    (pkg / "sections" / "b.py").write_text("helper = 1\n")
    (pkg / "metrics.py").write_text("def f():\n    return 1\n")
    assert import_cycles(import_graph(tmp_path, ("companion",))) == []


MAX_FUNCTION_LINES = 120


def long_functions(root: Path, packages: tuple[str, ...], limit: int) -> list[str]:
    """Functions (and methods) longer than `limit` lines, generated code aside."""
    found = []
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            if "generated" in path.parts:
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    length = node.end_lineno - node.lineno + 1
                    if length > limit:
                        found.append(f"{path.relative_to(root)}:{node.lineno} {node.name}: {length} lines")
    return found


def test_no_function_is_longer_than_a_screenful_or_two():
    assert long_functions(ROOT, CYCLE_PACKAGES, MAX_FUNCTION_LINES) == []


def test_the_length_check_sees_a_long_function(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "long.py").write_text("def f():\n" + "    x = 1\n" * 130 + "\n\ndef g():\n    return 1\n")
    assert long_functions(tmp_path, ("pkg",), MAX_FUNCTION_LINES) == ["pkg/long.py:1 f: 131 lines"]
