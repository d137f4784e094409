"""Run directories: only make_run_dir's directories are seen, rotation deletes the oldest first and
never the newest or the run in progress (properties), a failing delete is skipped, the free-space
guard names the root and the fix."""

from __future__ import annotations

import os
import re
import shutil
from datetime import datetime
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import nrd.service.rundirs as rundirs
from nrd.records.flightlog import FlightLog, make_run_dir
from nrd.service.rundirs import RunDir, free_space_problem, plan_rotation, rotate, scan_runs

MIB = 1024 * 1024


# --- plan_rotation: properties -------------------------------------------------------------------------------

@st.composite
def rotation_cases(draw):
    n = draw(st.integers(0, 12))
    mtimes = draw(st.lists(st.floats(0, 1e9, allow_nan=False), min_size=n, max_size=n, unique=True))
    sizes = draw(st.lists(st.integers(0, 10 * MIB), min_size=n, max_size=n))
    runs = [RunDir(Path(f"/logs/run{i:02d}"), m, s) for i, (m, s) in enumerate(zip(mtimes, sizes))]
    protect = draw(st.sets(st.sampled_from([r.path for r in runs]))) if runs else set()
    keep = draw(st.integers(0, 14))
    max_total = draw(st.integers(0, 60 * MIB))
    return draw(st.permutations(runs)), keep, max_total, protect


def within(runs, keep, max_total) -> bool:
    return len(runs) <= keep and sum(r.size_bytes for r in runs) <= max_total


@settings(max_examples=500)
@given(rotation_cases())
def test_rotation_properties(case):
    runs, keep, max_total, protect = case
    plan = plan_rotation(runs, keep_runs=keep, max_total_bytes=max_total, protect=protect)
    by_path = {r.path: r for r in runs}
    assert len(set(plan)) == len(plan) and set(plan) <= set(by_path)
    if not runs:
        assert plan == []
        return
    newest = max(runs, key=lambda r: r.mtime)
    assert newest.path not in plan
    assert not set(plan) & set(protect)
    left = [r for r in runs if r.path not in plan]
    deletable_left = [r for r in left if r is not newest and r.path not in protect]
    # the limits hold, or nothing deletable is left
    assert within(left, keep, max_total) or not deletable_left
    # oldest first: in order, and every deleted run is older than every deletable run kept
    assert [by_path[p].mtime for p in plan] == sorted(by_path[p].mtime for p in plan)
    if plan and deletable_left:
        assert max(by_path[p].mtime for p in plan) < min(r.mtime for r in deletable_left)
    # no more than needed: keeping the last one deleted would break a limit
    if plan:
        assert not within(left + [by_path[plan[-1]]], keep, max_total)


def test_rotation_examples():
    runs = [RunDir(Path(f"/r/{i}"), float(i), 10) for i in range(5)]
    assert plan_rotation(runs, keep_runs=3, max_total_bytes=1000) == [Path("/r/0"), Path("/r/1")]
    assert plan_rotation(runs, keep_runs=3, max_total_bytes=1000, protect=[Path("/r/0")]) == [Path("/r/1"),
                                                                                             Path("/r/2")]
    assert plan_rotation(runs, keep_runs=10, max_total_bytes=25) == [Path("/r/0"), Path("/r/1"), Path("/r/2")]
    assert plan_rotation(runs, keep_runs=0, max_total_bytes=0) == [Path(f"/r/{i}") for i in range(4)]
    assert plan_rotation(runs[:1], keep_runs=0, max_total_bytes=0) == []
    assert plan_rotation([], keep_runs=0, max_total_bytes=0) == []
    with pytest.raises(ValueError, match="keep_runs=-1"):
        plan_rotation(runs, keep_runs=-1, max_total_bytes=0)


# --- scan_runs -----------------------------------------------------------------------------------------------

def make_run(root: Path, when: datetime, name: str, size: int = 100, files=("events.jsonl",)) -> Path:
    d = make_run_dir(root, name, now=when)
    for f in files:
        (d / f).write_bytes(b"x" * size)
    return d


def test_scan_sees_only_nrd_run_dirs(tmp_path):
    root = tmp_path / "runs"
    a = make_run(root, datetime(2026, 1, 2, 3, 4, 5), "lemniscate", files=("events.jsonl", "ticks.csv"))
    b = make_run(root, datetime(2026, 1, 2, 3, 4, 5), "lemniscate", files=("summary.json",))  # the -2 one
    c = make_run(root, datetime(2026, 2, 1, 0, 0, 0), "odd name!", files=("ticks.csv",))
    with FlightLog(make_run_dir(root, "real", now=datetime(2026, 3, 1)), ["t_s"]) as log:  # the real writer
        log.append([0.5])
        log.event(0.5, "phase", name="track")
        real = log.run_dir
    assert b.name.endswith("-2") and re.fullmatch(r"20260201-000000-odd_name", c.name)
    # foreign things with and without log files
    (root / "photos").mkdir()
    (root / "photos" / "events.jsonl").write_text("{}")
    (root / "20261301-000000-badmonth").mkdir()
    (root / "20261301-000000-badmonth" / "events.jsonl").write_text("{}")
    (root / "20260101-000000-empty").mkdir()  # the right name, no log files
    (root / "20260101-000000-justafile").write_text("not a directory")
    (root / "20260101-000000-dironly").mkdir()
    (root / "20260101-000000-dironly" / "events.jsonl").mkdir()  # not a file
    outside = make_run(tmp_path / "elsewhere", datetime(2025, 1, 1), "x")
    (root / "20250101-000000-link").symlink_to(outside)
    (root / "notes.txt").write_text("hi")

    runs = scan_runs(root)
    names = {r.path.name for r in runs}
    expected = {a.name, b.name, c.name, "20260301-000000-real"}  # not the symlink, the foreign or empty ones
    assert names == expected
    assert real.name in names
    sizes = {r.path.name: r.size_bytes for r in runs}
    assert sizes[a.name] == 200 and sizes[b.name] == 100
    assert [r.mtime for r in runs] == sorted(r.mtime for r in runs)
    assert all(r.path.parent == root for r in runs)


def test_scan_of_a_missing_root_is_empty(tmp_path):
    assert scan_runs(tmp_path / "nothing") == []
    (tmp_path / "file").write_text("x")
    assert scan_runs(tmp_path / "file") == []


def test_mtime_follows_the_newest_log_file(tmp_path):
    d = make_run(tmp_path, datetime(2026, 1, 1), "r", files=("events.jsonl", "summary.json"))
    os.utime(d, (1000, 1000))
    os.utime(d / "events.jsonl", (2000, 2000))
    os.utime(d / "summary.json", (1500, 1500))
    (run,) = scan_runs(tmp_path)
    assert run.mtime == 2000


# --- rotate --------------------------------------------------------------------------------------------------

def aged_runs(root: Path, count: int, size: int) -> list[Path]:
    out = []
    for i in range(count):
        d = make_run(root, datetime(2026, 1, 1, 0, 0, i), f"r{i}", size=size)
        for p in (d, d / "events.jsonl"):
            os.utime(p, (1_000_000 + i, 1_000_000 + i))
        out.append(d)
    return out


def test_rotate_deletes_oldest_and_spares_the_rest(tmp_path):
    root = tmp_path / "runs"
    dirs = aged_runs(root, 6, size=MIB // 2)
    (root / "keepme").mkdir()
    (root / "keepme" / "events.jsonl").write_text("{}")
    deleted = rotate(root, keep_runs=4, max_total_mb=100.0, protect=[dirs[0]])
    assert deleted == [dirs[1].resolve(), dirs[2].resolve()]
    assert sorted(p.name for p in root.iterdir()) == sorted([d.name for d in (dirs[0], *dirs[3:])] + ["keepme"])
    # by size: 4 runs of 0.5 MiB, at most 1.2 MiB -> keep the newest two (the protected one stays too)
    deleted = rotate(root, keep_runs=100, max_total_mb=1.2, protect=[str(dirs[0])])
    assert deleted == [dirs[3].resolve(), dirs[4].resolve()]
    assert {p.name for p in root.iterdir()} == {dirs[0].name, dirs[5].name, "keepme"}


def test_rotate_skips_a_directory_it_cannot_delete(tmp_path, monkeypatch):
    root = tmp_path / "runs"
    dirs = aged_runs(root, 4, size=10)
    real_rmtree = shutil.rmtree

    def flaky(path, *a, **kw):
        if Path(path).name == dirs[0].name:
            raise PermissionError(13, "Permission denied", str(path))
        return real_rmtree(path, *a, **kw)

    monkeypatch.setattr(rundirs.shutil, "rmtree", flaky)
    assert rotate(root, keep_runs=1, max_total_mb=100) == [dirs[1].resolve(), dirs[2].resolve()]
    assert {p.name for p in root.iterdir()} == {dirs[0].name, dirs[3].name}


def test_rotate_of_a_missing_root_does_nothing(tmp_path):
    assert rotate(tmp_path / "none", keep_runs=1, max_total_mb=1) == []


# --- free_space_problem --------------------------------------------------------------------------------------

def test_free_space_guard(tmp_path):
    assert free_space_problem(tmp_path, 0) is None
    msg = free_space_problem(tmp_path, 1e12)
    assert msg is not None and str(tmp_path) in msg
    assert "1000000000000 MB" in msg and "free space or lower service.min_free_mb" in msg
    assert "\n" not in msg and msg.count(". ") == 0
    free_mb = float(re.search(r"only ([0-9.]+) MB free", msg).group(1))
    assert free_mb == pytest.approx(shutil.disk_usage(tmp_path).free / MIB, abs=200)


def test_free_space_guard_uses_the_nearest_existing_parent(tmp_path):
    missing = tmp_path / "not" / "yet"
    assert free_space_problem(missing, 0.001) is None
    msg = free_space_problem(missing, 1e12)
    assert msg is not None and str(missing) in msg
