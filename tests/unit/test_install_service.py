"""``nrd install-service`` run for real (useradd/groupadd/usermod with ``--prefix``) into a temporary ROOT.

The facts checked come from the target's own databases and the file system: passwd(5)/group(5) rows written by
shadow-utils, st_mode/st_uid/st_gid, the packaged template unit, and the host's /etc left untouched.
"""

from __future__ import annotations

import argparse
import configparser
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from nrd.app.config import CONFIGS_DIR
from nrd.service.install import InstallError, plan_install
from nrd.service.install_cli import add_parser

CONFIG = CONFIGS_DIR / "x500v2.yaml"
TEMPLATE = CONFIGS_DIR / "systemd" / "nrd@.service"
# a program outside home directories (ProtectHome=yes stays; a venv in a home is tested on its own below); the
# planner checks that it exists only on ROOT /
NRD_BIN = "/opt/nrd/venv/bin/nrd"
SYS_UID_MIN, SYS_UID_MAX = 100, 999  # the login.defs written below: where useradd --system picks ids


def _useradd_prefix_reason() -> str | None:
    if os.geteuid() != 0:
        return "needs root: useradd --prefix and chown into the temporary root"
    if shutil.which("useradd") is None:
        return "useradd not installed (the passwd package)"
    out = subprocess.run(["useradd", "--help"], capture_output=True, text=True).stdout
    if "--prefix" not in out:
        return "this useradd has no --prefix (shadow-utils < 4.8)"
    return None


needs_useradd = pytest.mark.skipif(_useradd_prefix_reason() is not None, reason=_useradd_prefix_reason() or "")


def _make_root(root: Path, *, dialout: bool = True, passwd: str = "", group: str = "") -> Path:
    """A minimal target: root's rows, optionally dialout (Debian's gid 20), and login.defs' system id range."""
    etc = root / "etc"
    etc.mkdir(parents=True)
    (etc / "passwd").write_text("root:x:0:0:root:/root:/bin/bash\n" + passwd)
    (etc / "group").write_text("root:x:0:\n" + ("dialout:x:20:\n" if dialout else "") + group)
    (etc / "shadow").write_text("root:*:19000:0:99999:7:::\n")
    (etc / "gshadow").write_text("root:*::\n" + ("dialout:*::\n" if dialout else ""))
    for name in ("shadow", "gshadow"):
        (etc / name).chmod(0o640)
    (etc / "login.defs").write_text(f"SYS_UID_MIN {SYS_UID_MIN}\nSYS_UID_MAX {SYS_UID_MAX}\n"
                                    f"SYS_GID_MIN {SYS_UID_MIN}\nSYS_GID_MAX {SYS_UID_MAX}\nUSERGROUPS_ENAB yes\n")
    return root


def _install(root: Path, *extra: str, config: Path = CONFIG, run=None, euid=lambda: 0):
    """``nrd install-service`` through a fresh parser; (exit code, printed lines)."""
    parser = argparse.ArgumentParser(prog="nrd")
    add_parser(parser.add_subparsers())
    args = parser.parse_args(["install-service", "--root", str(root), "--config", str(config),
                              "--nrd-bin", NRD_BIN, *extra])
    lines: list[str] = []
    kwargs = {} if run is None else {"run": run}
    code = args.func(args, echo=lines.append, euid=euid, **kwargs)
    return code, lines


def _rows(path: Path) -> dict[str, list[str]]:
    return {line.split(":")[0]: line.split(":") for line in path.read_text().splitlines() if line}


def _snapshot(root: Path) -> dict[str, tuple]:
    """Every path under root: mode, owner, group and (files) bytes."""
    out = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        out[str(p.relative_to(root))] = (st.st_mode, st.st_uid, st.st_gid, p.read_bytes() if p.is_file() else None)
    return out


def _recording_run(calls: list):
    def run(argv, **kw):
        calls.append(list(argv))
        return subprocess.run(argv, **kw)
    return run


@needs_useradd
def test_install_creates_the_user_groups_and_files(tmp_path):
    root = _make_root(tmp_path / "root", dialout=False)
    host_passwd, host_group = Path("/etc/passwd").read_bytes(), Path("/etc/group").read_bytes()
    code, lines = _install(root)
    assert code == 0
    etc = root / "etc"
    passwd, group, shadow = _rows(etc / "passwd"), _rows(etc / "group"), _rows(etc / "shadow")

    _, _, uid, gid, _, home, shell = passwd["nrd"]
    assert SYS_UID_MIN <= int(uid) <= SYS_UID_MAX  # a system account
    assert (home, shell) == ("/var/lib/nrd", "/usr/sbin/nologin")
    assert group["nrd"][2] == gid  # its own group is its primary group
    assert "nrd" in group["dialout"][3].split(",")  # dialout created, nrd a member
    assert shadow["nrd"][1].startswith("!")  # no password: a locked account
    assert not (root / "var/lib/nrd/.bashrc").exists()  # --no-create-home: no skeleton copied
    assert Path("/etc/passwd").read_bytes() == host_passwd and Path("/etc/group").read_bytes() == host_group

    def mode_owner(rel):
        st = (root / rel).stat()
        return stat.S_IMODE(st.st_mode), st.st_uid, st.st_gid

    uid, gid = int(uid), int(gid)
    assert mode_owner("etc/nrd") == (0o750, 0, gid)
    assert mode_owner("etc/nrd/x500v2.yaml") == (0o640, 0, gid)
    assert mode_owner("etc/systemd/system/nrd@.service") == (0o644, 0, 0)
    assert mode_owner("var/lib/nrd") == (0o750, uid, gid)
    assert (root / "etc/nrd/x500v2.yaml").read_bytes() == CONFIG.read_bytes()

    unit_text = (root / "etc/systemd/system/nrd@.service").read_text()
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str
    unit.read_string(unit_text)
    assert unit["Service"]["ExecStart"] == (f"{NRD_BIN} serve --config /etc/nrd/%i.yaml "
                                           "--log-root /var/lib/nrd/%i/runs")
    changed = set(unit_text.splitlines()) ^ set(TEMPLATE.read_text().splitlines())
    assert all(line.startswith("ExecStart=") for line in changed)  # only the program differs from the template

    assert any("useradd" in line for line in lines) and any("groupadd" in line for line in lines)
    assert "  systemctl daemon-reload && systemctl enable --now nrd@x500v2" in lines
    assert "  journalctl -u nrd@x500v2 -f" in lines


@needs_useradd
def test_a_second_run_changes_nothing_and_says_exists(tmp_path):
    root = _make_root(tmp_path / "root")
    _install(root)
    before = _snapshot(root)
    calls: list = []
    code, lines = _install(root, run=_recording_run(calls))
    assert code == 0
    assert calls == []  # no useradd, no usermod
    assert _snapshot(root) == before
    actions = [line for line in lines if not line.startswith("  ") and not line.startswith("next steps")]
    assert len(actions) == 6 and all("exists" in line for line in actions)


@needs_useradd
def test_an_existing_user_is_only_added_to_dialout(tmp_path):
    root = _make_root(tmp_path / "root", passwd="nrd:x:321:321::/var/lib/nrd:/usr/sbin/nologin\n",
                      group="nrd:x:321:\n")
    (root / "etc/shadow").write_text((root / "etc/shadow").read_text() + "nrd:!:19000::::::\n")
    (root / "etc/gshadow").write_text((root / "etc/gshadow").read_text() + "nrd:!::\n")
    calls: list = []
    _install(root, run=_recording_run(calls))
    assert [c[0] for c in calls] == ["usermod"]
    assert _rows(root / "etc/passwd")["nrd"][2] == "321"  # the same account
    assert _rows(root / "etc/group")["dialout"][3].split(",") == ["nrd"]
    assert (root / "var/lib/nrd").stat().st_uid == 321


@needs_useradd
def test_an_installed_config_is_kept_unless_force(tmp_path):
    root = _make_root(tmp_path / "root")
    _install(root)
    installed = root / "etc/nrd/x500v2.yaml"
    installed.write_text("# edited on the vehicle\n")
    _, lines = _install(root)
    assert installed.read_text() == "# edited on the vehicle\n"
    assert any("x500v2.yaml: exists" in line for line in lines)
    _install(root, "--force")
    assert installed.read_bytes() == CONFIG.read_bytes()
    assert stat.S_IMODE(installed.stat().st_mode) == 0o640


def test_dry_run_writes_nothing_and_needs_no_root(tmp_path):
    root = _make_root(tmp_path / "root", dialout=False)
    before = _snapshot(root)
    code, lines = _install(root, "--dry-run", run=lambda *a, **k: pytest.fail("dry run ran a command"),
                           euid=lambda: 1000)
    assert code == 0
    assert _snapshot(root) == before
    assert any("groupadd --system --prefix" in line for line in lines)
    assert any("useradd --system --user-group" in line for line in lines)


@pytest.mark.parametrize("text, key", [("vehicle:\n  mass_kg: -1.0\n", "vehicle.mass_kg"),
                                       ("vehicle: {}\nbogus_section: 1\n", "bogus_section")])
def test_a_bad_config_is_one_error_and_nothing_is_written(tmp_path, text, key):
    root = _make_root(tmp_path / "root")
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    before = _snapshot(root)
    with pytest.raises(ValueError) as err:  # nrd.cli.main prints ValueError as `nrd: error: ...`
        _install(root, config=bad, run=lambda *a, **k: pytest.fail("ran a command"))
    assert str(bad) in str(err.value) and key in str(err.value) and "\n" not in str(err.value)
    assert _snapshot(root) == before


def test_a_missing_config_is_one_error(tmp_path):
    with pytest.raises(InstallError, match="no such file"):
        _install(_make_root(tmp_path / "root"), config=tmp_path / "absent.yaml")


def test_without_root_it_refuses_before_changing_anything(tmp_path):
    root = _make_root(tmp_path / "root")
    before = _snapshot(root)
    with pytest.raises(InstallError, match="run it as root"):
        _install(root, euid=lambda: 1000, run=lambda *a, **k: pytest.fail("ran a command"))
    assert _snapshot(root) == before


@pytest.mark.parametrize("flags, match", [(("--instance", "../x"), "--instance"), (("--user", "Root!"), "--user"),
                                          (("--nrd-bin", "bin/nrd"), "--nrd-bin")])
def test_bad_names_are_refused(tmp_path, flags, match):
    with pytest.raises(InstallError, match=match):
        _install(_make_root(tmp_path / "root"), *flags, "--dry-run")


def test_a_failing_command_is_one_error_with_its_message(tmp_path):
    root = _make_root(tmp_path / "root", dialout=False)

    def fail(argv, **kw):
        return subprocess.CompletedProcess(argv, 10, "", "groupadd: cannot lock /etc/group; try again later.\n")

    with pytest.raises(InstallError, match=r"groupadd .* failed \(exit 10\): groupadd: cannot lock"):
        _install(root, run=fail)
    assert not (root / "etc/nrd").exists()  # the first step failed: nothing after it ran


def test_defaults_and_daemon_reload_rule(tmp_path):
    parser = argparse.ArgumentParser(prog="nrd")
    add_parser(parser.add_subparsers())
    args = parser.parse_args(["install-service"])
    assert (args.user, args.instance, args.config, args.root, args.dry_run, args.force) == \
        ("nrd", None, None, "/", False, False)
    root = _make_root(tmp_path / "root")
    plan = plan_install(root=root, nrd_bin=NRD_BIN, systemd_running=True)
    assert [a.target for a in plan if a.kind == "file"] == ["/etc/nrd/x500v2.yaml", "/etc/systemd/system/nrd@.service"]
    assert not [a for a in plan if a.kind == "command"]  # ROOT is not /: never systemctl
    plan = plan_install(root="/", nrd_bin=shutil.which("true"), systemd_running=True)  # an executable on ROOT /
    reload = [a.argv for a in plan if a.kind == "command"]
    unit_current = next(a for a in plan if a.target.endswith("nrd@.service")).done
    assert reload == ([] if unit_current else [("systemctl", "daemon-reload")])
    assert not any("enable" in " ".join(a.argv) or "start" in " ".join(a.argv) for a in plan)


# --- ProtectHome= and a venv in a home directory (issue #26) -------------------------------------------------

def _unit_of(root: Path) -> configparser.ConfigParser:
    unit = configparser.ConfigParser(strict=False, interpolation=None)
    unit.optionxform = str
    unit.read_string((root / "etc/systemd/system/nrd@.service").read_text())
    return unit


@needs_useradd
def test_a_program_in_a_home_gets_protect_home_read_only_and_says_why(tmp_path):
    root = _make_root(tmp_path / "root")
    code, lines = _install(root, "--nrd-bin", "/home/pi/venv/bin/nrd")
    assert code == 0
    assert _unit_of(root)["Service"]["ProtectHome"] == "read-only"  # systemd.exec(5): yes would hide /home
    assert any("ProtectHome=read-only" in ln and "/home/pi/venv/bin/nrd" in ln and "/opt/nrd/venv" in ln
               for ln in lines)


@needs_useradd
def test_a_script_whose_interpreter_is_in_a_home_counts_too(tmp_path):
    root = _make_root(tmp_path / "root")
    script = root / "usr/local/bin/nrd"
    script.parent.mkdir(parents=True, exist_ok=True)
    script.write_text("#!/home/pi/venv/bin/python3 -s\nimport sys\n")
    code, _ = _install(root, "--nrd-bin", "/usr/local/bin/nrd")
    assert code == 0 and _unit_of(root)["Service"]["ProtectHome"] == "read-only"


@needs_useradd
def test_a_program_outside_homes_keeps_protect_home_yes(tmp_path):
    root = _make_root(tmp_path / "root")
    assert _install(root)[0] == 0
    assert _unit_of(root)["Service"]["ProtectHome"] == "yes"


def test_a_home_the_service_user_cannot_enter_is_refused_naming_it(monkeypatch):
    import tempfile

    from nrd.service import install

    top = Path(tempfile.mkdtemp(dir="/tmp"))  # pytest's tmp_path sits in a 0700 directory: not what is tested
    top.chmod(0o755)
    home = top / "home"
    venv_bin = home / "pi" / "venv" / "bin"
    venv_bin.mkdir(parents=True)
    prog = venv_bin / "nrd"
    prog.write_text("#!/bin/sh\n")
    prog.chmod(0o755)
    (home / "pi").chmod(0o700)  # Debian 12's adduser default
    monkeypatch.setattr(install, "HOME_TREES", (str(home),))
    with pytest.raises(InstallError) as err:
        install.protect_home_setting(Path("/"), str(prog))
    msg = str(err.value)
    assert f"{home / 'pi'} is closed to other users" in msg and "/opt/nrd/venv" in msg
    (home / "pi").chmod(0o755)
    try:
        assert install.protect_home_setting(Path("/"), str(prog))[0] == "read-only"
    finally:
        shutil.rmtree(top)


def test_the_readme_config_path_works_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # not the source tree: configs/x500v2.yaml is not here
    plan = plan_install("configs/x500v2.yaml", root=_make_root(tmp_path / "root"), nrd_bin=NRD_BIN,
                        systemd_running=False)
    cfg = next(a for a in plan if a.target == "/etc/nrd/x500v2.yaml")
    assert cfg.content == CONFIG.read_bytes()


def test_a_config_directory_is_one_clear_error(tmp_path):
    with pytest.raises(InstallError, match=r"--config .* is a directory; pass the vehicle's YAML file"):
        plan_install(tmp_path, root=_make_root(tmp_path / "root"), nrd_bin=NRD_BIN, systemd_running=False)
