"""SIGKILL mid-track (issue #14: summary.json missing every time, the embedded mock orphaned, 0.07-0.84 s of ticks
lost): a valid partial summary remains, at most the flush interval of ticks is lost, and the mock dies with nrd."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .quick import short_config

pytestmark = pytest.mark.slow


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
                if int(stat[stat.rindex(")") + 2:].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, ValueError, IndexError):
                continue
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2:].split()[0] != "Z"


def test_sigkill_mid_track_leaves_a_valid_summary_and_no_orphan(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "nrd.cli", "fly", "--config", str(short_config(tmp_path)), "--traj",
                          "hover", "--duration", "30", "--log-root", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    run_dir = None
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            dirs = [d for d in tmp_path.iterdir() if d.is_dir()]
            if dirs and (dirs[0] / "summary.json").is_file():
                s = json.loads((dirs[0] / "summary.json").read_text())
                if s.get("phase") == "track":
                    run_dir = dirs[0]
                    break
            time.sleep(0.1)
        assert run_dir is not None, "never reached track"
        time.sleep(2.0)  # well into tracking
        mocks = _children(p.pid)
        assert mocks, "the embedded mock is nrd's child"
        t_kill = time.monotonic()
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    # the mock dies with nrd (PR_SET_PDEATHSIG)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and any(_alive(m) for m in mocks):
        time.sleep(0.05)
    assert not any(_alive(m) for m in mocks)
    # a valid partial summary of the flight so far
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["partial"] is True and s["phase"] == "track"
    # ticks: intact rows up to within the flush interval of the kill
    with open(run_dir / "ticks.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and all(r["t_s"] not in (None, "") for r in rows)
    # ticks.csv's t_s is the daemon's WallClock: CLOCK_MONOTONIC, the same clock as this test's time.monotonic()
    lost = t_kill - float(rows[-1]["t_s"])
    print(f"SIGKILL: the last tick on disk is {lost:.2f} s before the kill (flush interval 1 s)")
    assert 0.0 <= lost < 1.5  # FlightLog flush_interval_s 1 s, plus a tick and scheduling on a busy machine
    events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    assert any(e.get("kind") == "phase" and e.get("phase") == "track" for e in events)
