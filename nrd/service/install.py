"""``nrd install-service``: the system user, the unit, the config and the state directory of ``nrd@INSTANCE``.

A pure planner (:func:`plan_install`: reads ROOT, changes nothing) and an executor (:func:`apply`, its commands
through an injectable ``run``).  Rules:

* the config is validated first (:func:`nrd.app.config.load_app_config`): a bad one is one error, nothing written;
* the system user and its same-name group (useradd(8): ``--system --user-group``, home ``/var/lib/nrd`` not
  created, shell ``/usr/sbin/nologin``, supplementary group ``dialout`` for the serial port; ``--prefix ROOT``
  when ROOT is not ``/``); ``dialout`` is created first when ROOT/etc/group lacks it; a user that exists is
  only added to ``dialout`` (usermod(8) ``-a -G``);
* ``etc/systemd/system/nrd@.service`` (0644) is ``configs/systemd/nrd@.service`` with ExecStart's program
  replaced by ``--nrd-bin`` and User=/Group= by ``--user`` (systemd.service(5): the program is an absolute
  path); it is rewritten when it differs (local changes belong in a drop-in, ``systemctl edit``);
* ``etc/nrd/INSTANCE.yaml`` (0640, owner root, group USER; its directory 0750) is the config, left as it is
  when present unless ``force``;
* ``var/lib/nrd`` (0750, owner USER): the user's home and the parent of the units' StateDirectory=;
* ProtectHome= (systemd.exec(5): ``yes`` makes /home, /root and /run/user inaccessible) stays ``yes`` unless the
  program or the interpreter of its ``#!`` line lies under one of them (a venv in a home): then ``read-only`` (the
  service can run it, still cannot write there), said in the plan; on ROOT ``/`` a path the service user cannot
  reach (a home directory 0700, Debian 12's default) is refused, naming the directory and the fix (/opt/nrd/venv);
* ``--config configs/NAME.yaml`` works from any directory (a relative path missing here is looked up in the source
  tree whose configs/ nrd ships);
* ``systemctl daemon-reload`` runs only when ROOT is ``/``, systemd is running (``/run/systemd/system``,
  sd_booted(3)) and the unit changed; nothing is ever enabled or started.

Owners are looked up in ROOT/etc/passwd and ROOT/etc/group, not in the host's databases.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional, Sequence

__all__ = ["Action", "InstallError", "plan_install", "apply", "format_plan", "next_steps", "default_nrd_bin",
           "default_instance", "instance_of", "protect_home_setting", "HOME_TREES", "UNIT_TEMPLATE", "KINDS"]

#: the packaged template unit
UNIT_TEMPLATE = Path(__file__).resolve().parents[2] / "configs" / "systemd" / "nrd@.service"
KINDS = ("user", "group", "dir", "file", "command")
HOME = "/var/lib/nrd"
SERIAL_GROUP = "dialout"

# useradd(8) "CAVEATS": lower-case letters, digits, underscores and dashes, not starting with a dash, <= 32 chars
_USER_NAME = re.compile(r"[a-z_][a-z0-9_-]{0,31}")
# systemd.unit(5): an instance is made of ASCII letters, digits, ":", "-", "_", "." and "\"; here without ":" and
# "\" (it is also a file name, /etc/nrd/%i.yaml) and not starting with "." or "-"
_INSTANCE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
# an ExecStart= program path that needs neither quoting nor "%" escaping (systemd.service(5) "COMMAND LINES")
_PROGRAM = re.compile(r"/[A-Za-z0-9_./+-]*")


class InstallError(ValueError):
    """install-service cannot proceed; the message names the problem and the fix."""


@dataclass(frozen=True)
class Action:
    """One step: ``kind`` in :data:`KINDS`, ``target`` a path or name on the target system, ``detail`` for people.
    ``done``: the planner found it already in place (the executor leaves it)."""

    kind: str
    target: str
    detail: str
    done: bool = False
    argv: tuple[str, ...] = ()
    content: Optional[bytes] = field(default=None, repr=False)
    mode: Optional[int] = None
    owner: Optional[str] = None
    group: Optional[str] = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"action kind {self.kind!r}; allowed: {', '.join(KINDS)}")


# --- the target system's account databases (passwd(5), group(5)) ---------------------------------------------

def _table(root: Path, name: str) -> dict[str, list[str]]:
    """``name -> fields`` of ROOT/etc/passwd or ROOT/etc/group (absent file: empty)."""
    try:
        lines = (root / "etc" / name).read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        return {}
    rows = (line.split(":") for line in lines if line and not line.startswith("#"))
    return {r[0]: r for r in rows if len(r) >= 4}


def _uid(root: Path, user: str) -> int:
    row = _table(root, "passwd").get(user)
    if row is None:
        raise InstallError(f"user {user!r} is not in {root / 'etc/passwd'}")
    return int(row[2])


def _gid(root: Path, group: str) -> int:
    row = _table(root, "group").get(group)
    if row is None:
        raise InstallError(f"group {group!r} is not in {root / 'etc/group'}")
    return int(row[2])


def _in_group(root: Path, user: str, group: str) -> bool:
    groups, passwd = _table(root, "group"), _table(root, "passwd")
    if group not in groups:
        return False
    members = [m for m in groups[group][3].split(",") if m]
    return user in members or (user in passwd and passwd[user][3] == groups[group][2])


# --- defaults -------------------------------------------------------------------------------------------------

def default_nrd_bin() -> Optional[str]:
    """The ``nrd`` script beside the running interpreter (its venv), else ``nrd`` on PATH, else None."""
    beside = Path(sys.executable).parent / "nrd"
    if beside.is_file():
        return str(beside)
    return shutil.which("nrd")


def default_instance(config: str | Path) -> str:
    """The config file's stem when it is a valid instance name, else ``nrd``."""
    stem = Path(config).stem
    return stem if _INSTANCE.fullmatch(stem) else "nrd"


#: the trees ProtectHome=yes hides from the service (systemd.exec(5) ProtectHome=)
HOME_TREES = ("/home", "/root", "/run/user")


def _under_home(path: str) -> Optional[str]:
    """The ProtectHome= tree ``path`` lies under (:data:`HOME_TREES`), else None."""
    norm = os.path.normpath(path)
    return next((h for h in HOME_TREES if norm == h or norm.startswith(h + "/")), None)


def _interpreter(root: Path, program: str) -> Optional[str]:
    """The absolute interpreter path of ``program``'s ``#!`` line (a venv's console script), else None."""
    try:
        with open(_on(root, program), "rb") as f:
            head = f.read(256)
    except OSError:
        return None
    if not head.startswith(b"#!"):
        return None
    words = head[2:].split(b"\n", 1)[0].split()
    return words[0].decode("utf-8", "replace") if words and words[0].startswith(b"/") else None


def _unreachable_dir(path: str) -> Optional[str]:
    """The first directory above ``path`` that other users cannot enter (no o+x), else None (ROOT ``/`` only)."""
    parts = Path(path).parent.parts
    for i in range(2, len(parts) + 1):
        d = Path(*parts[:i])
        try:
            if not d.stat().st_mode & 0o001:
                return str(d)
        except OSError:
            return str(d)
    return None


def protect_home_setting(root: Path, nrd_bin: str) -> tuple[str, Optional[str]]:
    """(ProtectHome= value, why it is not ``yes`` or None) for a unit that runs ``nrd_bin`` (module docstring).

    Raises InstallError on ROOT ``/`` when the service user could not reach the program or its interpreter."""
    paths = [nrd_bin] + [p for p in (_interpreter(root, nrd_bin),) if p]
    homes = [(p, _under_home(p)) for p in paths if _under_home(p)]
    if not homes:
        return "yes", None
    if root == Path("/"):
        for p, _ in homes:
            blocked = _unreachable_dir(p)
            if blocked is not None:
                raise InstallError(f"the service user cannot reach {p}: {blocked} is closed to other users (a home "
                                   f"directory, mode 0700 on Debian 12). Install nrd outside home directories: "
                                   f"python3 -m venv /opt/nrd/venv && /opt/nrd/venv/bin/pip install /path/to/nrd, "
                                   f"then run /opt/nrd/venv/bin/nrd install-service (README 'Running as a service')")
    p, tree = homes[0]
    return "read-only", (f"ProtectHome=read-only, not yes: {p} lies under {tree}, which ProtectHome=yes hides from "
                         f"the service (it could not start); /opt/nrd/venv keeps the full protection")


def _resolve_config(config: str | Path) -> Path:
    """The config file: a path, or the bare name of a shipped config (``x500v2`` -> configs/x500v2.yaml); a
    relative path missing from here is looked up beside the shipped configs' tree (``configs/x500v2.yaml`` from
    any directory)."""
    from nrd.app.config import CONFIGS_DIR

    p = Path(config)
    if p.is_dir():
        raise InstallError(f"--config {config} is a directory; pass the vehicle's YAML file (e.g. "
                           f"{CONFIGS_DIR / 'x500v2.yaml'})")
    if p.is_file():
        return p.resolve()
    if p.exists():
        raise InstallError(f"--config {config} is not a regular file (a device, a FIFO or a socket); pass the "
                           "vehicle's YAML file")
    if not p.is_absolute() and (CONFIGS_DIR.parent / p).is_file():
        return (CONFIGS_DIR.parent / p).resolve()
    shipped = CONFIGS_DIR / f"{config}.yaml"
    if os.sep not in str(config) and shipped.is_file():
        return shipped
    raise InstallError(f"--config {config}: no such file; pass the path of the vehicle's YAML config")


# --- the planner ----------------------------------------------------------------------------------------------

def _unit_text(template: str, nrd_bin: str, user: str, protect_home: str = "yes") -> str:
    """The template with ExecStart's program replaced by ``nrd_bin``, User=/Group= by ``user`` and ProtectHome=
    by ``protect_home``."""
    exec_lines = re.findall(r"(?m)^ExecStart=\S+", template)
    if len(exec_lines) != 1:
        raise InstallError(f"{UNIT_TEMPLATE}: expected one ExecStart= line, found {len(exec_lines)}")
    text = re.sub(r"(?m)^ExecStart=\S+", lambda m: f"ExecStart={nrd_bin}", template)
    text = re.sub(r"(?m)^User=.*$", f"User={user}", text)
    text = re.sub(r"(?m)^ProtectHome=.*$", f"ProtectHome={protect_home}", text)
    return re.sub(r"(?m)^Group=.*$", f"Group={user}", text)


def _on(root: Path, target: str) -> Path:
    return root / target.lstrip("/")


def _dir_state_ok(root: Path, target: str, mode: int, owner: str, group: str) -> bool:
    p = _on(root, target)
    if not p.is_dir():
        return False
    try:
        uid = 0 if owner == "root" else _uid(root, owner)
        gid = _gid(root, group)
    except InstallError:
        return False
    st = p.stat()
    return (st.st_mode & 0o7777, st.st_uid, st.st_gid) == (mode, uid, gid)


def _account_actions(root: Path, user: str) -> list[Action]:
    prefix = () if root == Path("/") else ("--prefix", str(root))
    groups, passwd = _table(root, "group"), _table(root, "passwd")
    out = []
    if SERIAL_GROUP in groups:
        out.append(Action("group", SERIAL_GROUP, "exists", done=True))
    else:
        argv = ("groupadd", "--system", *prefix, SERIAL_GROUP)
        out.append(Action("group", SERIAL_GROUP, "create the serial port's group: " + " ".join(argv), argv=argv))
    if user in passwd:
        if _in_group(root, user, SERIAL_GROUP):
            out.append(Action("user", user, f"exists, in group {SERIAL_GROUP}", done=True))
        else:
            argv = ("usermod", "-a", "-G", SERIAL_GROUP, *prefix, user)
            out.append(Action("user", user, f"exists; add to group {SERIAL_GROUP}: " + " ".join(argv), argv=argv))
        return out
    primary = ("--gid", user) if user in groups else ("--user-group",)  # useradd -U refuses an existing group
    argv = ("useradd", "--system", *primary, "--home-dir", HOME, "--no-create-home", "--shell", "/usr/sbin/nologin",
            "--groups", SERIAL_GROUP, *prefix, user)
    out.append(Action("user", user, "create system user: " + " ".join(argv), argv=argv))
    return out


def plan_install(config: str | Path | None = None, *, instance: Optional[str] = None, user: str = "nrd",
                 root: str | Path = "/", nrd_bin: Optional[str] = None, force: bool = False,
                 systemd_running: Optional[bool] = None) -> list[Action]:
    """The actions that install ``nrd@INSTANCE`` into ROOT (module docstring); reads ROOT, changes nothing.
    ``systemd_running`` None: ``/run/systemd/system`` exists."""
    from nrd.app.config import CONFIGS_DIR, load_app_config

    root = Path(root).resolve()
    if not _USER_NAME.fullmatch(user) or user.isdigit():
        raise InstallError(f"--user {user!r} is not a valid user name (useradd(8): lower-case letters, digits, "
                           "'_' and '-', not starting with '-', at most 32 characters)")
    cfg_path = _resolve_config(CONFIGS_DIR / "x500v2.yaml" if config is None else config)
    load_app_config(cfg_path)  # a ConfigError (ValueError) naming the file and key; nothing is written before
    instance = default_instance(cfg_path) if instance is None else instance
    if not _INSTANCE.fullmatch(instance):
        raise InstallError(f"--instance {instance!r}: use letters, digits, '_', '.' and '-' (not first), at most 64")
    nrd_bin = default_nrd_bin() if nrd_bin is None else nrd_bin
    if nrd_bin is None:
        raise InstallError("no nrd script found beside this Python nor on PATH; pass --nrd-bin /path/to/nrd")
    if not _PROGRAM.fullmatch(nrd_bin):
        raise InstallError(f"--nrd-bin {nrd_bin!r}: give an absolute path of letters, digits and '_./+-' only "
                           "(it becomes ExecStart='s program, unquoted)")
    if root == Path("/") and not (os.path.isfile(nrd_bin) and os.access(nrd_bin, os.X_OK)):
        raise InstallError(f"--nrd-bin {nrd_bin}: not an executable file")
    try:
        template = UNIT_TEMPLATE.read_text(encoding="utf-8")
    except OSError as exc:
        raise InstallError(f"cannot read the unit template {UNIT_TEMPLATE} ({exc.strerror or exc})") from None

    actions = _account_actions(root, user)

    etc_nrd = "/etc/nrd"
    ok = _dir_state_ok(root, etc_nrd, 0o750, "root", user)
    actions.append(Action("dir", etc_nrd, "exists" if ok else f"mode 0750, owner root:{user}", done=ok,
                          mode=0o750, owner="root", group=user))

    cfg_target = f"{etc_nrd}/{instance}.yaml"
    if _on(root, cfg_target).exists() and not force:
        actions.append(Action("file", cfg_target, "exists, left as it is (--force replaces it)", done=True))
    else:
        verb = "replace" if _on(root, cfg_target).exists() else "copy"
        actions.append(Action("file", cfg_target, f"{verb} from {cfg_path}, mode 0640, owner root:{user}",
                              content=cfg_path.read_bytes(), mode=0o640, owner="root", group=user))

    unit_target = "/etc/systemd/system/nrd@.service"
    protect_home, why_home = protect_home_setting(root, nrd_bin)
    unit = _unit_text(template, nrd_bin, user, protect_home).encode("utf-8")
    unit_path = _on(root, unit_target)
    same = unit_path.is_file() and unit_path.read_bytes() == unit and unit_path.stat().st_mode & 0o7777 == 0o644
    verb = "replace (it differs; local changes belong in `systemctl edit`)" if unit_path.exists() else "write"
    actions.append(Action("file", unit_target, "exists, unchanged" if same else
                          f"{verb}: ExecStart={nrd_bin} serve ..., mode 0644"
                          + (f"; {why_home}" if why_home else ""), done=same,
                          content=unit, mode=0o644, owner="root", group="root"))

    ok = _dir_state_ok(root, HOME, 0o750, user, user)
    actions.append(Action("dir", HOME, "exists" if ok else f"mode 0750, owner {user}:{user}", done=ok,
                          mode=0o750, owner=user, group=user))

    if systemd_running is None:
        systemd_running = os.path.isdir("/run/systemd/system")
    if root == Path("/") and systemd_running and not same:
        actions.append(Action("command", "systemctl", "systemctl daemon-reload (load the new unit)",
                              argv=("systemctl", "daemon-reload")))
    return actions


def instance_of(actions: Sequence[Action]) -> str:
    """The instance the plan installs (from its /etc/nrd/INSTANCE.yaml action)."""
    for a in actions:
        if a.kind == "file" and a.target.startswith("/etc/nrd/"):
            return Path(a.target).stem
    raise ValueError("the plan installs no config")


def format_plan(actions: Sequence[Action], root: str | Path = "/") -> list[str]:
    """One line per action: ``kind  target  what``."""
    root = Path(root)
    return [f"{a.kind:<8}{_shown(root, a)}: {'nothing to do, ' if a.done else ''}{a.detail}" for a in actions]


def next_steps(instance: str) -> list[str]:
    """What the operator runs next (nothing is enabled or started by install-service)."""
    return [f"systemctl daemon-reload && systemctl enable --now nrd@{instance}",
            f"nrd ctl --instance {instance} status",
            f"journalctl -u nrd@{instance} -f"]


def _shown(root: Path, a: Action) -> str:
    return str(_on(root, a.target)) if a.kind in ("dir", "file") else a.target


# --- the executor ---------------------------------------------------------------------------------------------

def _run(run: Callable, argv: Sequence[str]) -> None:
    try:
        proc = run(list(argv), capture_output=True, text=True, check=False)
    except FileNotFoundError:
        raise InstallError(f"{argv[0]} not found: install the passwd package (useradd, groupadd, usermod) "
                           "or systemd") from None
    if proc.returncode != 0:
        err = (proc.stderr or proc.stdout or "").strip().splitlines()
        raise InstallError(f"{' '.join(argv)} failed (exit {proc.returncode})" + (f": {err[-1]}" if err else ""))


def _ids(root: Path, a: Action) -> tuple[int, int]:
    uid = 0 if a.owner in (None, "root") else _uid(root, a.owner)
    gid = 0 if a.group in (None, "root") else _gid(root, a.group)
    return uid, gid


def _write_file(root: Path, a: Action) -> None:
    path = _on(root, a.target)
    path.parent.mkdir(mode=0o755, parents=True, exist_ok=True)
    uid, gid = _ids(root, a)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(a.content or b"")
        os.chown(tmp, uid, gid)
        os.chmod(tmp, a.mode if a.mode is not None else 0o644)
        os.replace(tmp, path)  # atomic: a reader sees the old file or the new one
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _make_dir(root: Path, a: Action) -> None:
    path = _on(root, a.target)
    path.mkdir(mode=0o755, parents=True, exist_ok=True)
    os.chown(path, *_ids(root, a))
    os.chmod(path, a.mode if a.mode is not None else 0o755)


def apply(actions: Sequence[Action], root: str | Path = "/", run: Callable = subprocess.run,
          echo: Callable[[str], None] = print) -> list[str]:
    """Carry out ``actions`` in order, echoing one line per action (done or already in place); returns the lines.
    A failing step raises :class:`InstallError` (the steps before it stay done)."""
    root = Path(root).resolve()
    lines = []
    for a in actions:
        if a.done:
            line = f"{a.kind:<8}{_shown(root, a)}: exists, nothing changed"
        else:
            if a.kind in ("user", "group", "command"):
                _run(run, a.argv)
            elif a.kind == "file":
                _write_file(root, a)
            else:
                _make_dir(root, a)
            line = f"{a.kind:<8}{_shown(root, a)}: done ({a.detail})"
        lines.append(line)
        echo(line)
    return lines
