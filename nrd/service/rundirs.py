"""The run directories under the log root: which ones are nrd's, rotation, and a free-space guard.

A run directory is what :func:`nrd.records.flightlog.make_run_dir` creates: ``ROOT/YYYYmmdd-HHMMSS-name``
(a real date and time; ``name`` of letters, digits and ``._+-``; ``-2``, ``-3``... when taken) holding at
least one of ``ticks.csv``, ``events.jsonl``, ``summary.json``.  Nothing else under the root is ever
listed or deleted: no other name, no symbolic link, no directory without those files.

Rotation deletes the oldest runs first (last modification, then name) until at most ``keep_runs``
remain and their total size is within the limit, never the newest run and never a protected one (the
run in progress).  Sizes are the files' apparent sizes; MB means MiB (2**20 bytes), as ``du -m`` and
``df -m`` count.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Collection, Optional, Sequence

from nrd.records.flightlog import EVENTS_FILE, SUMMARY_FILE, TICKS_FILE

__all__ = ["RunDir", "scan_runs", "plan_rotation", "rotate", "free_space_problem", "MB"]

MB = 1 << 20

_RUN_NAME = re.compile(r"(\d{8}-\d{6})-[A-Za-z0-9._+-]+")
_RUN_FILES = (TICKS_FILE, EVENTS_FILE, SUMMARY_FILE)


@dataclass(frozen=True)
class RunDir:
    """One run directory: its path, last modification (the directory or one of its log files, s since the
    epoch) and the total size of the files in it (bytes)."""

    path: Path
    mtime: float
    size_bytes: int


def _is_run_name(name: str) -> bool:
    m = _RUN_NAME.fullmatch(name)
    if m is None:
        return False
    try:
        datetime.strptime(m.group(1), "%Y%m%d-%H%M%S")
    except ValueError:
        return False
    return True


def _tree_size(path: Path) -> int:
    """Apparent size of the regular files under ``path``, links not followed, unreadable parts skipped."""
    total = 0
    for top, _dirs, files in os.walk(path):
        for name in files:
            try:
                st = os.lstat(os.path.join(top, name))
            except OSError:
                continue
            if stat.S_ISREG(st.st_mode):
                total += st.st_size
    return total


def _scan_one(path: Path) -> Optional[RunDir]:
    try:
        st = os.lstat(path)
        if not stat.S_ISDIR(st.st_mode):
            return None
        mtime, found = st.st_mtime, False
        for name in _RUN_FILES:
            try:
                fst = os.lstat(path / name)
            except FileNotFoundError:
                continue
            if stat.S_ISREG(fst.st_mode):
                found = True
                mtime = max(mtime, fst.st_mtime)
    except OSError:
        return None
    return RunDir(path, mtime, _tree_size(path)) if found else None


def scan_runs(root: str | Path) -> list[RunDir]:
    """The nrd run directories directly under ``root``, oldest first; ``[]`` if ``root`` is missing or unreadable."""
    root = Path(root)
    try:
        names = os.listdir(root)
    except OSError:
        return []
    runs = [r for r in (_scan_one(root / n) for n in names if _is_run_name(n)) if r is not None]
    return sorted(runs, key=_age_key)


def _age_key(run: RunDir) -> tuple[float, str, str]:
    return (run.mtime, run.path.name, str(run.path))


def plan_rotation(runs: Sequence[RunDir], *, keep_runs: int, max_total_bytes: int,
                  protect: Collection[Path] = ()) -> list[Path]:
    """The runs to delete, oldest first, for at most ``keep_runs`` runs of at most ``max_total_bytes`` in all.

    Pure.  Never the newest run nor a path in ``protect``; when only those would be left the limits may
    stay exceeded.  Raises ValueError for a negative limit.
    """
    if keep_runs < 0 or max_total_bytes < 0:
        raise ValueError(f"rotation limits must be >= 0, got keep_runs={keep_runs}, "
                         f"max_total_bytes={max_total_bytes}")
    if not runs:
        return []
    protected = {Path(p) for p in protect}
    ordered = sorted(runs, key=_age_key)
    count, total = len(ordered), sum(r.size_bytes for r in ordered)
    doomed: list[Path] = []
    for run in ordered[:-1]:  # the newest is never a candidate
        if count <= keep_runs and total <= max_total_bytes:
            break
        if Path(run.path) in protected:
            continue
        doomed.append(run.path)
        count -= 1
        total -= run.size_bytes
    return doomed


def rotate(root: str | Path, *, keep_runs: int, max_total_mb: float, protect: Collection[str | Path] = ()) \
        -> list[Path]:
    """Delete the runs :func:`plan_rotation` names under ``root``; returns those deleted.

    ``protect`` paths are compared after resolving (symbolic links, ``..``).  A directory that cannot be
    deleted (OSError) is skipped and left out of the result.
    """
    base = Path(root).resolve()
    runs = scan_runs(base)
    protected = [Path(p).resolve() for p in protect]
    plan = plan_rotation(runs, keep_runs=keep_runs, max_total_bytes=int(max_total_mb * MB), protect=protected)
    deleted = []
    for path in plan:
        try:
            shutil.rmtree(path)
        except OSError:
            continue
        deleted.append(path)
    return deleted


def _nearest_existing(path: Path) -> Path:
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _mb_text(mb: float) -> str:
    return f"{mb:.1f}" if mb < 10 else f"{mb:.0f}"


def free_space_problem(root: str | Path, min_free_mb: float) -> Optional[str]:
    """None if the file system holding ``root`` (or its nearest existing parent) has ``min_free_mb`` free
    for us (statvfs f_bavail, the blocks an unprivileged process may use), else one sentence saying so."""
    if min_free_mb <= 0:
        return None
    try:
        vfs = os.statvfs(_nearest_existing(Path(root)))
    except OSError as exc:
        return (f"cannot check the free space for the log root {root}: {exc.strerror or exc}; "
                "fix the path or set service.min_free_mb to 0")
    free_mb = vfs.f_bavail * vfs.f_frsize / MB
    if free_mb >= min_free_mb:
        return None
    return (f"only {_mb_text(free_mb)} MB free for the log root {root}, {_mb_text(min_free_mb)} MB required: "
            "free space or lower service.min_free_mb")
