"""The package layers, checked on the source: which ``nrd`` packages each layer may import.

* ``sitl_mock`` (the mock autopilot) uses nrd only for its pure core and its link:
  ``nrd.core`` and ``nrd.link``;
* ``nrd/core`` imports nothing from nrd outside ``nrd.core``;
* ``nrd/link`` imports only ``nrd.core`` and ``nrd.link``;
* the pure layers above them stay below the shell: ``trajectories`` and ``control``
  (the maths), ``pose`` and ``telemetry`` (what the vehicle says), ``controllers``
  (the adapters; preflight's feasibility report is their one use of ``flight``) import
  nothing of the daemon, the records, the app, the benches or the live view.

Across the whole of ``nrd`` and ``sitl_mock``:

* no import cycle among their modules;
* no module takes a ``_private`` name from another top-level package (``nrd.app``,
  ``nrd.service``, ``nrd.cli``, ``sitl_mock``, ...), neither by ``from X import _name``
  nor as ``X._name`` after ``import X``; inside one package is allowed.

Every import counts, also those inside functions; relative imports are resolved
against the module's package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _from_module(node: ast.ImportFrom, path: Path, root: Path) -> str:
    """The absolute module a ``from ... import`` names, relative imports resolved."""
    if not node.level:
        return node.module or ""
    package = _module_name(path, root).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(path: Path, root: Path = REPO) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            module = _from_module(node, path, root)
            if module == "nrd":  # from nrd import core -> nrd.core
                found += [(node.lineno, f"nrd.{alias.name}") for alias in node.names]
            else:
                found.append((node.lineno, module))
    return found


def _violations(folder: str, allowed: tuple[str, ...], root: Path = REPO) -> list[str]:
    files = sorted((root / folder).rglob("*.py"))
    assert files, f"no modules under {folder}"
    bad = []
    for path in files:
        for line, module in _imports(path, root):
            if module != "nrd" and not module.startswith("nrd."):
                continue
            if not any(module == a or module.startswith(a + ".") for a in allowed):
                bad.append(f"{path.relative_to(root).as_posix()}:{line} imports {module}")
    return bad


@pytest.mark.parametrize(
    "folder, allowed",
    [
        ("sitl_mock", ("nrd.core", "nrd.link")),
        ("nrd/core", ("nrd.core",)),
        ("nrd/link", ("nrd.core", "nrd.link")),
        ("nrd/trajectories", ("nrd.core", "nrd.trajectories")),
        ("nrd/control", ("nrd.core", "nrd.trajectories", "nrd.control")),
        ("nrd/pose", ("nrd.core", "nrd.link", "nrd.pose")),
        ("nrd/telemetry", ("nrd.core", "nrd.link", "nrd.pose", "nrd.telemetry")),
        ("nrd/controllers", ("nrd.core", "nrd.link", "nrd.trajectories", "nrd.control", "nrd.flight.preflight",
                             "nrd.controllers")),
        # the fleet sits on the daemon and the app's wiring; nothing below it imports it, and it imports no command
        ("nrd/fleet", ("nrd.core", "nrd.link", "nrd.trajectories", "nrd.control", "nrd.pose", "nrd.telemetry",
                       "nrd.records", "nrd.flight", "nrd.controllers", "nrd.daemon", "nrd.app", "nrd.cli_types",
                       "nrd.service.control", "nrd.viz", "nrd.fleet")),
    ],
)
def test_layer_imports_only_what_it_may(folder, allowed):
    bad = _violations(folder, allowed)
    assert not bad, f"{folder} may import from nrd only {', '.join(allowed)}:\n" + "\n".join(bad)


def test_the_checker_sees_relative_and_nested_imports(tmp_path):
    pkg = tmp_path / "nrd" / "link"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .codec import MavCodec\n", encoding="utf-8")
    (pkg / "x.py").write_text("import json\nfrom .memory import MemoryLink\n\n\ndef f():\n"
                              "    from ..flight import mission\n    from nrd import daemon\n", encoding="utf-8")
    assert _imports(pkg / "__init__.py", tmp_path) == [(1, "nrd.link.codec")]
    assert _violations("nrd/link", ("nrd.core", "nrd.link"), tmp_path) == [
        "nrd/link/x.py:6 imports nrd.flight", "nrd/link/x.py:7 imports nrd.daemon"]


# --- the whole-tree checks: cycles and private names across packages ---------------------------------------------

def _modules(root: Path = REPO, folders: tuple[str, ...] = ("nrd", "sitl_mock")) -> dict[str, Path]:
    """Every module of the checked folders, by its dotted name."""
    return {_module_name(path, root): path for folder in folders for path in sorted((root / folder).rglob("*.py"))}


def _known(name: str, modules: dict[str, Path]) -> str | None:
    """The longest dotted prefix of ``name`` that is one of ``modules`` (None: not ours)."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        if ".".join(parts[:end]) in modules:
            return ".".join(parts[:end])
    return None


def _graph(modules: dict[str, Path], root: Path = REPO) -> dict[str, dict[str, int]]:
    """module -> {imported module: first line}; ``from P import m`` of a submodule ``m`` counts as ``P.m``."""
    graph: dict[str, dict[str, int]] = {name: {} for name in modules}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [_known(alias.name, modules) for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                module = _from_module(node, path, root)
                targets = [_known(f"{module}.{alias.name}", modules) or _known(module, modules)
                           for alias in node.names]
            else:
                continue
            for target in targets:
                if target is not None and target != name:
                    graph[name].setdefault(target, node.lineno)
    return graph


def _cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module, as the modules in import order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(node: str) -> None:  # Tarjan; the graph is a few hundred modules deep at most
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph[node]):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    cycles = set()
    for component in components:
        for start in component:  # the shortest cycle through each member, so none of them goes unnamed
            cycle = _shortest_cycle(graph, start, set(component))
            first = cycle.index(min(cycle[:-1]))
            cycles.add(tuple(cycle[first:-1] + cycle[:first + 1]))
    return sorted(list(cycle) for cycle in cycles)


def _shortest_cycle(graph: dict[str, dict[str, int]], start: str, members: set[str]) -> list[str]:
    """start -> ... -> start by the fewest imports, within one strongly connected component."""
    paths = {start: [start]}
    frontier = [start]
    while True:
        for node in frontier:
            if start in graph[node]:
                return paths[node] + [start]
        nxt_frontier = []
        for node in frontier:
            for nxt in sorted(graph[node]):
                if nxt in members and nxt not in paths:
                    paths[nxt] = paths[node] + [nxt]
                    nxt_frontier.append(nxt)
        frontier = nxt_frontier


def test_no_import_cycle_among_nrd_modules():
    graph = _graph(_modules())
    cycles = _cycles(graph)
    assert not cycles, "import cycles (each: a module, the line of its import of the next, ... back to the first):\n" \
        + "\n".join(" -> ".join(f"{a} (line {graph[a][b]})" for a, b in zip(cycle, cycle[1:])) + f" -> {cycle[0]}"
                     for cycle in cycles)


def _package(module: str) -> str:
    """The top-level package a module belongs to: ``nrd.app``, ``nrd.cli``, ``sitl_mock``."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "nrd" else parts[0]


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _dotted(node: ast.expr) -> str | None:
    """``a.b.c`` for an attribute chain on a plain name, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return ".".join([node.id] + parts[::-1])


def _private_uses(modules: dict[str, Path], root: Path = REPO) -> list[str]:
    """``path:line takes X._name`` for every private name one package takes from another."""
    bad = []
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        bound: dict[str, str] = {}  # local name -> module it is bound to (by import)
        uses: list[tuple[int, str, str]] = []  # (line, module, name taken from it)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.asname:
                        bound[alias.asname] = alias.name
                    else:
                        head = alias.name.split(".")[0]
                        bound[head] = head
            elif isinstance(node, ast.ImportFrom):
                module = _from_module(node, path, root)
                for alias in node.names:
                    if _private(alias.name):
                        uses.append((node.lineno, module, alias.name))
                    if f"{module}.{alias.name}" in modules:
                        bound[alias.asname or alias.name] = f"{module}.{alias.name}"
        for node in ast.walk(tree):
            if not isinstance(node, ast.Attribute):
                continue
            dotted = _dotted(node)
            if dotted is None or dotted.split(".")[0] not in bound:
                continue
            head, _, rest = dotted.partition(".")
            full = ".".join([bound[head]] + ([rest] if rest else []))
            module = _known(full, modules)
            taken = full[len(module) + 1:].split(".")[0] if module and full != module else ""
            if taken and _private(taken):
                uses.append((node.lineno, module, taken))
        rel = path.relative_to(root).as_posix()
        for line, module, taken in sorted(set(uses)):
            if _known(module, modules) and _package(module) != _package(name):
                bad.append(f"{rel}:{line} takes {module}.{taken}")
    return bad


def test_no_private_name_taken_from_another_package():
    bad = _private_uses(_modules())
    assert not bad, "private names taken across packages (make them public in their module):\n" + "\n".join(bad)


def test_the_cycle_and_private_checks_see_what_they_should(tmp_path):
    def write(rel, text):
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")

    write("nrd/__init__.py", "")
    write("nrd/app/__init__.py", "")
    write("nrd/app/a.py", "import json\nfrom nrd.app import b\n_X = 1\n")
    write("nrd/app/b.py", "def f():\n    from .c import g\n")
    write("nrd/app/c.py", "from nrd.app.a import _X\ng = 1\n")  # same package: allowed
    write("nrd/service/__init__.py", "")
    write("nrd/service/s.py", "import nrd.app.a\nfrom nrd.app import a as alias\n\n\ndef h():\n"
                              "    from ..app.a import _X\n    return nrd.app.a._X, alias._X, alias.__name__\n")
    write("sitl_mock/__init__.py", "")
    write("sitl_mock/m.py", "from nrd.service.s import h\n")
    modules = _modules(tmp_path)
    assert _cycles(_graph(modules, tmp_path)) == [["nrd.app.a", "nrd.app.b", "nrd.app.c", "nrd.app.a"]]
    assert _private_uses(modules, tmp_path) == [
        "nrd/service/s.py:6 takes nrd.app.a._X", "nrd/service/s.py:7 takes nrd.app.a._X"]
