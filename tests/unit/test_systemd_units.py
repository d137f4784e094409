"""The shipped systemd units: ``systemd-analyze verify`` (systemd's own parser, when it can run here) and, always,
the settings ``nrd serve`` relies on, read with configparser.

Facts from systemd.service(5), systemd.exec(5), systemd.kill(5) and systemd.unit(5): StartLimit*= belong in
[Unit]; under ProtectSystem=strict only the StateDirectory=/RuntimeDirectory= trees are writable, so the log root
must lie in /var/lib/<StateDirectory>; verify prints a warning (exit status still 0) for an unknown key or value.
"""

from __future__ import annotations

import argparse
import configparser
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from nrd.app.config import CONFIGS_DIR
from nrd.service.install import plan_install

UNITS = CONFIGS_DIR / "systemd"
TEMPLATE, SINGLE = UNITS / "nrd@.service", UNITS / "nrd.service"
PACKAGED_BIN = "/opt/nrd/venv/bin/nrd"
NRD_BIN = Path(sys.executable).parent / "nrd"
EXISTING_BIN = str(NRD_BIN) if NRD_BIN.is_file() else "/bin/true"


def _parse(text: str) -> configparser.ConfigParser:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str  # keys are case-sensitive
    unit.read_string(text)
    return unit


def _seconds(value: str) -> float:
    """A systemd time span of one number and unit (systemd.time(7)): 5s, 90s, 2min, 120."""
    units = {"ms": 1e-3, "s": 1.0, "sec": 1.0, "min": 60.0, "m": 60.0, "h": 3600.0, "": 1.0}
    num = value.rstrip("abcdefghijklmnopqrstuvwxyz")
    return float(num) * units[value[len(num):]]


@pytest.mark.parametrize("path", [TEMPLATE, SINGLE], ids=lambda p: p.name)
def test_the_unit_has_what_nrd_serve_needs(path):
    unit = _parse(path.read_text())
    svc, head = unit["Service"], unit["Unit"]
    assert svc["Type"] == "notify" and svc["NotifyAccess"] == "main"
    assert 0 < _seconds(svc["WatchdogSec"]) < _seconds(svc["TimeoutStopSec"])
    assert svc["TimeoutStartSec"] == "infinity"
    assert svc["Restart"] == "on-failure" and _seconds(svc["RestartSec"]) > 0
    assert "StartLimitIntervalSec" in head and int(head["StartLimitBurst"]) > 0
    assert "StartLimitIntervalSec" not in svc and "StartLimitBurst" not in svc
    assert (svc["KillSignal"], svc["KillMode"]) == ("SIGTERM", "mixed")
    assert (svc["User"], svc["Group"]) == ("nrd", "nrd")
    assert "dialout" in svc["SupplementaryGroups"].split()
    assert svc["ProtectSystem"] == "strict" and svc["NoNewPrivileges"] == "yes"
    assert (svc["CPUSchedulingPolicy"], svc["CPUSchedulingPriority"]) == ("fifo", "50")
    assert "measured effect: see README 'Running as a service'" in path.read_text()
    assert unit["Install"]["WantedBy"] == "multi-user.target"

    argv = shlex.split(svc["ExecStart"])
    assert argv[0] == PACKAGED_BIN and argv[1] == "serve"
    config, log_root = argv[argv.index("--config") + 1], argv[argv.index("--log-root") + 1]
    assert Path(log_root).is_relative_to(Path("/var/lib") / svc["StateDirectory"])  # writable under strict
    if path is TEMPLATE:
        assert config == "/etc/nrd/%i.yaml" and "%i" in svc["RuntimeDirectory"]
    else:
        assert config == "/etc/nrd/nrd.yaml" and "%" not in path.read_text().split("[Unit]", 1)[1]


def test_the_single_unit_is_the_template_without_the_instance():
    template, single = _parse(TEMPLATE.read_text()), _parse(SINGLE.read_text())
    assert template.sections() == single.sections()
    for section in template.sections():
        assert list(template[section]) == list(single[section])
        for key, value in template[section].items():
            if key != "Description":
                expected = value.replace("%i.yaml", "nrd.yaml").replace("/%i", "").replace("-%i", "")
                assert single[section][key] == expected, f"[{section}] {key}"


def test_exec_start_parses_as_nrd_serve():
    import nrd.cli

    argv = shlex.split(_parse(TEMPLATE.read_text())["Service"]["ExecStart"])[1:]
    parser = nrd.cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    if "serve" not in sub.choices:
        pytest.skip("`nrd serve` is not wired into nrd.cli yet")
    args = parser.parse_args(argv)
    assert (args.config, args.log_root) == ("/etc/nrd/%i.yaml", "/var/lib/nrd/%i/runs")


def _verify_reason() -> str | None:
    """Why systemd-analyze verify cannot be used here, or None."""
    exe = shutil.which("systemd-analyze")
    if exe is None:
        return "systemd-analyze is not installed"
    return None


def _verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run(["systemd-analyze", "verify", "--man=no", str(path)], capture_output=True, text=True,
                          timeout=60)


@pytest.fixture(scope="module")
def verify_works(tmp_path_factory):
    reason = _verify_reason()
    if reason:
        pytest.skip(reason)
    probe = tmp_path_factory.mktemp("probe") / "probe.service"
    probe.write_text("[Service]\nType=oneshot\nExecStart=/bin/true\n")
    proc = _verify(probe)
    if proc.returncode != 0 or proc.stderr.strip():
        pytest.skip(f"systemd-analyze verify cannot run in this container: {proc.stderr.strip()[:200]}")


def _copy(src: Path, dest: Path, program: str = EXISTING_BIN, extra: str = "") -> Path:
    """The unit with ExecStart's program replaced by one that exists here (verify checks it is executable)."""
    dest.write_text(src.read_text().replace(f"ExecStart={PACKAGED_BIN} ", f"ExecStart={program} ")
                    .replace("[Service]\n", "[Service]\n" + extra))
    return dest


@pytest.mark.parametrize("src, name", [(TEMPLATE, "nrd@.service"), (TEMPLATE, "nrd@x500v2.service"),
                                       (SINGLE, "nrd.service")])
def test_systemd_analyze_verify_passes_without_a_warning(verify_works, tmp_path, src, name):
    proc = _verify(_copy(src, tmp_path / name))
    assert (proc.returncode, proc.stderr.strip(), proc.stdout.strip()) == (0, "", "")


def test_verify_does_report_a_bad_unit(verify_works, tmp_path):
    """The check above has teeth: a bad key is a warning, a missing program an error."""
    proc = _verify(_copy(TEMPLATE, tmp_path / "nrd@a.service", extra="Restart=sometimes\n"))
    assert "restart specifier" in proc.stderr
    proc = _verify(_copy(TEMPLATE, tmp_path / "nrd@b.service", program="/nonexistent/nrd"))
    assert proc.returncode != 0 and "/nonexistent/nrd" in proc.stderr


def test_the_installed_unit_passes_verify(verify_works, tmp_path):
    root = tmp_path / "root"
    (root / "etc").mkdir(parents=True)
    plan = plan_install(root=root, nrd_bin=EXISTING_BIN, systemd_running=False)
    unit = next(a for a in plan if a.target == "/etc/systemd/system/nrd@.service")
    path = tmp_path / "nrd@x500v2.service"
    path.write_bytes(unit.content)
    proc = _verify(path)
    assert (proc.returncode, proc.stderr.strip()) == (0, "")
