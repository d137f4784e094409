"""Runtime records of running daemons: one lock per link, so two daemons never fly one vehicle, and a record that
``nrd kill`` checks before it signals.  Light imports only: ``nrd kill`` must act at once.

Directory (:func:`runtime_dir`, mode 0700): ``$NRD_RUNTIME_DIR``, else ``$XDG_RUNTIME_DIR/nrd``, else ``/run/nrd``
when writable (the systemd service's ``RuntimeDirectory=nrd``), else ``/tmp/nrd-<uid>``.  Per link (its connection
string, made a file name by :func:`link_key`):

* ``<key>.lock``: ``flock(LOCK_EX)`` held by the daemon for its whole life (the kernel drops it when the process
  dies, however it dies: no stale lock);
* ``<key>.json``: ``{pid, start_ticks, connect, log_dir, t_start_unix}``, written atomically once the daemon's signal
  handlers are installed, removed at exit.  ``start_ticks`` is field 22 of ``/proc/<pid>/stat``: a pid the kernel
  has reused for another process does not match it.

A record counts as a live daemon only while its lock is held and its pid still has that start time
(:func:`running_daemons`); anything else is stale and is removed when it is read.
"""

from __future__ import annotations

import json
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

__all__ = ["LinkBusy", "DaemonRecord", "DaemonLock", "runtime_dir", "link_key", "process_start_ticks",
           "running_daemons"]


class LinkBusy(OSError):
    """Another live daemon holds this link (an OSError: the resource is busy)."""


def runtime_dir() -> Path:
    """Where the locks and records live (module docstring); created with mode 0700."""
    env = os.environ.get("NRD_RUNTIME_DIR")
    if env:
        d = Path(env)
    elif os.environ.get("XDG_RUNTIME_DIR"):
        d = Path(os.environ["XDG_RUNTIME_DIR"]) / "nrd"
    elif os.access("/run/nrd", os.W_OK):
        d = Path("/run/nrd")
    else:
        d = Path("/tmp") / f"nrd-{os.getuid()}"
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    return d


def link_key(connect: str) -> str:
    """A file name for the link a connection string names, one per link whatever its spelling (issue #25 row 13):
    udpin by its port (``udpin_14540``: Linux refuses two binds of one port that cover one address, so 0.0.0.0,
    127.0.0.1 and localhost are one link), udpout by its resolved destination (``udpout_127.0.0.1_14580`` for
    localhost too: two daemons would both stream to that autopilot), a serial device by its real path (a
    /dev/serial/by-id link is its tty); anything else as spelled."""
    canon = connect
    try:
        from nrd.link.connection import parse_connection

        spec = parse_connection(connect)
    except ValueError:
        spec = None
    if spec is not None and spec.kind == "udpin" and spec.port:
        canon = f"udpin:{spec.port}"
    elif spec is not None and spec.kind == "udpout":
        import socket

        try:
            host = socket.gethostbyname(spec.host)
        except OSError:
            host = spec.host
        canon = f"udpout:{host}:{spec.port}"
    elif spec is not None and spec.kind == "serial":
        canon = f"serial:{os.path.realpath(spec.device)}"
    key = re.sub(r"[^A-Za-z0-9._-]+", "_", canon).strip("_.")
    return key[:120] or "link"


def process_start_ticks(pid: int) -> Optional[int]:
    """Field 22 of /proc/<pid>/stat (start time in clock ticks since boot), or None if there is no such process."""
    try:
        text = Path(f"/proc/{int(pid)}/stat").read_text()
    except (OSError, ValueError):
        return None
    try:
        return int(text[text.rindex(")") + 2:].split()[19])  # fields after "(comm)" start at field 3
    except (ValueError, IndexError):
        return None


@dataclass(frozen=True)
class DaemonRecord:
    pid: int
    start_ticks: Optional[int]
    connect: str
    log_dir: str
    t_start_unix: float
    path: Path


def _flock(fd: int) -> bool:
    """flock(LOCK_EX | LOCK_NB): True if taken, False if another open file holds it."""
    import fcntl

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False


def _read_record(path: Path) -> Optional[DaemonRecord]:
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        return DaemonRecord(int(d["pid"]), d.get("start_ticks"), str(d.get("connect", "")), str(d.get("log_dir", "")),
                            float(d.get("t_start_unix", 0.0)), path)
    except (OSError, ValueError, KeyError, TypeError):
        return None


class DaemonLock:
    """The lock and the record of one daemon on one link (module docstring)."""

    def __init__(self, connect: str, *, key: Optional[str] = None, directory: Optional[Path] = None) -> None:
        self.connect = connect
        self.dir = directory if directory is not None else runtime_dir()
        self.key = key or link_key(connect)
        self.lock_path = self.dir / f"{self.key}.lock"
        self.record_path = self.dir / f"{self.key}.json"
        self._fd: Optional[int] = None

    def acquire(self) -> None:
        """Take the link's lock, or raise :class:`LinkBusy` naming the daemon that has it."""
        fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        if not _flock(fd):
            os.close(fd)
            rec = _read_record(self.record_path)
            who = (f"nrd pid {rec.pid} on {rec.connect} (since "
                   f"{time.strftime('%H:%M:%S', time.localtime(rec.t_start_unix))}, logging to {rec.log_dir or '?'})"
                   ) if rec is not None else "another nrd that is starting"
            kill = f"nrd kill --pid {rec.pid}" if rec is not None else "nrd kill"
            raise LinkBusy(f"{self.connect} is in use by {who}: one daemon per link, in any spelling of it. Stop it "
                           f"first ({kill} force-disarms it; Ctrl-C in its terminal lands it; an nrd serve takes "
                           "missions through nrd ctl) or use another link")
        self._fd = fd

    def publish(self, log_dir: str = "") -> None:
        """Write the record (atomically): from now on ``nrd kill`` finds this daemon."""
        rec = {"pid": os.getpid(), "start_ticks": process_start_ticks(os.getpid()), "connect": self.connect,
               "log_dir": log_dir, "t_start_unix": time.time()}
        tmp = self.record_path.with_name(f".{self.record_path.name}.{os.getpid()}")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(rec, fh)
        os.replace(tmp, self.record_path)

    def release(self) -> None:
        """Remove the record and drop the lock (the lock file stays: unlinking it would race a new daemon)."""
        if self._fd is None:
            return
        rec = _read_record(self.record_path)
        if rec is not None and rec.pid == os.getpid():
            try:
                self.record_path.unlink()
            except OSError:
                pass
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> "DaemonLock":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def running_daemons(directory: Optional[Path] = None) -> tuple[list[DaemonRecord], list[DaemonRecord]]:
    """(live daemons, stale records removed): live = its link's lock is held and its pid has the recorded start."""
    d = directory if directory is not None else runtime_dir()
    live, stale = [], []
    for path in sorted(d.glob("*.json")):
        rec = _read_record(path)
        if rec is None:
            continue
        held = False
        lock = path.with_suffix(".lock")
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CLOEXEC)
        except OSError:
            fd = None
        if fd is not None:
            held = not _flock(fd)  # we got it: nobody holds it
            os.close(fd)
        if held and rec.start_ticks is not None and process_start_ticks(rec.pid) == rec.start_ticks:
            live.append(rec)
        else:
            stale.append(rec)
            try:
                path.unlink()
            except OSError:
                pass
    return live, stale
