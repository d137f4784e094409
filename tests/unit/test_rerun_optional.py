"""rerun-sdk is optional where it has no wheel (32-bit ARM, issue #26): the marker, the one-line error, a flight.

The missing package is simulated on x86 by ``sys.modules['rerun'] = None`` (Python then raises ImportError on
``import rerun``, exactly what an install without the package gives).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement

from nrd.viz import rerun_view

ROOT = Path(__file__).resolve().parents[2]


def _rerun_requirement() -> Requirement:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    (req,) = [Requirement(d) for d in deps if Requirement(d).name == "rerun-sdk"]
    return req


@pytest.mark.parametrize("machine, wanted", [("x86_64", True), ("aarch64", True), ("arm64", True),
                                             ("armv7l", False), ("armv6l", False)])
def test_the_marker_installs_rerun_only_where_it_has_wheels(machine, wanted):
    req = _rerun_requirement()
    assert req.marker is not None
    assert req.marker.evaluate({"platform_machine": machine}) is wanted


def test_no_flag_needs_no_rerun(monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)
    assert rerun_view.parse_rerun_args(None) is None


@pytest.mark.parametrize("spec", [["spawn"], ["connect"], ["save", "x.rrd"]])
def test_a_rerun_flag_without_rerun_is_one_clear_line(monkeypatch, spec):
    monkeypatch.setitem(sys.modules, "rerun", None)
    monkeypatch.setattr("platform.machine", lambda: "armv7l")
    with pytest.raises(rerun_view.RerunUnavailable) as err:
        rerun_view.parse_rerun_args(spec)
    msg = str(err.value)
    assert "\n" not in msg and "armv7l" in msg and "--rerun" in msg and "nrd replay" in msg
    assert "pip install rerun-sdk" in msg  # the fix
    assert isinstance(err.value, ValueError)  # the CLI's one-line error path (nrd.cli.main)


def test_the_view_itself_says_so_too(monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(rerun_view.RerunUnavailable):
        rerun_view.RerunView("spawn")


def _run_blocked(code: str) -> subprocess.CompletedProcess:
    prog = "import sys; sys.modules['rerun'] = None\n" + code
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)


@pytest.mark.slow
def test_cli_errors_and_a_flight_runs_without_rerun(tmp_path):
    """`nrd sim --rerun spawn` is exit 2 with one line; `nrd sim` (no flag) flies to completion, rerun never imported."""
    r = _run_blocked("from nrd.cli import main\n"
                     "sys.exit(main(['sim', '--traj', 'hover', '--duration', '2', '--rerun', 'spawn', "
                     f"'--log-root', {str(tmp_path)!r}]))")
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("nrd: error: rerun-sdk is not installed") and "Traceback" not in r.stderr
    r = _run_blocked("from nrd.cli import main\n"
                     f"rc = main(['sim', '--traj', 'hover', '--duration', '2', '--log-root', {str(tmp_path)!r}])\n"
                     "assert sys.modules.get('rerun') is None\n"
                     "sys.exit(rc)")
    assert r.returncode == 0, r.stderr[-2000:]
