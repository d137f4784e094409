"""The package layers, checked on the source: which ``nrd`` packages each layer may import.

* ``sitl_mock`` (the mock autopilot) uses nrd only for its pure core and its link:
  ``nrd.core`` and ``nrd.link``;
* ``nrd/core`` imports nothing from nrd outside ``nrd.core``;
* ``nrd/link`` imports only ``nrd.core`` and ``nrd.link``;
* the pure layers above them stay below the shell: ``trajectories`` and ``control``
  (the maths), ``pose`` and ``telemetry`` (what the vehicle says), ``controllers``
  (the adapters; preflight's feasibility report is their one use of ``flight``) import
  nothing of the daemon, the records, the app, the benches or the live view.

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


def _imports(path: Path, root: Path = REPO) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = _module_name(path, root).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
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
