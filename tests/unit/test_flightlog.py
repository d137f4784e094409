"""Flight log: rows survive exceptions, flushing follows the injected clock, events are strict
JSON lines, the summary is replaced atomically, closing twice is harmless, an unwritable
directory is a clear error.  Metrics against closed forms."""

from __future__ import annotations

import csv
import errno
import json
import math
import os
from datetime import datetime

import numpy as np
import pytest

import nrd.records.flightlog as flightlog
from nrd.records.flightlog import FlightLog, FlightLogError, axis_rmse, make_run_dir, rmse_m, summarize_samples

COLUMNS = ("t_s", "phase", "px", "u_thrust_n")


class FakeClock:
    def __init__(self, t: float = 0.0):
        self.t = t

    def now(self) -> float:
        return self.t


def read_rows(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.reader(f))


def strict_json(line: str):
    def no_constants(name):
        raise ValueError(f"{name} is not JSON")

    return json.loads(line, parse_constant=no_constants)


def test_rows_survive_an_exception_inside_with(tmp_path):
    clock = FakeClock()
    rows = [(0.01 * i, "track", 0.1 + 1.0 / 3.0 * i, 16.57) for i in range(3)]
    with pytest.raises(RuntimeError, match="controller blew up"):
        with FlightLog(tmp_path / "run", COLUMNS, clock) as log:
            for r in rows:
                log.append(r)
            assert log.rows_buffered == 3
            raise RuntimeError("controller blew up")
    got = read_rows(tmp_path / "run" / "ticks.csv")
    assert got[0] == list(COLUMNS)
    assert len(got) == 4
    for want, line in zip(rows, got[1:]):
        assert float(line[0]) == want[0] and line[1] == want[1]  # repr round-trips floats exactly
        assert float(line[2]) == want[2] and float(line[3]) == want[3]
    events = [strict_json(s) for s in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    assert events[-1]["kind"] == "exception" and events[-1]["type"] == "RuntimeError"
    assert log.closed


def test_flush_follows_the_clock_interval(tmp_path):
    clock = FakeClock(100.0)
    log = FlightLog(tmp_path, COLUMNS, clock, flush_interval_s=1.0)
    path = tmp_path / "ticks.csv"
    assert len(read_rows(path)) == 1  # the header is written at once
    for t in (100.0, 100.5, math.nextafter(101.0, -math.inf)):
        clock.t = t
        log.append((t, "track", 0.0, 1.0))
        assert len(read_rows(path)) == 1, t
    clock.t = 101.0  # exactly one interval after the first append
    log.append((101.0, "track", 0.0, 1.0))
    assert len(read_rows(path)) == 5 and log.rows_buffered == 0 and log.rows_written == 4
    clock.t = 101.5
    log.append((101.5, "track", 0.0, 1.0))
    assert len(read_rows(path)) == 5  # the interval restarted at the flush
    log.close()
    assert len(read_rows(path)) == 6


def test_replacing_the_clock_restarts_the_interval(tmp_path):
    log = FlightLog(tmp_path, COLUMNS, None)  # the runner's pattern: the clock comes later
    log.clock = FakeClock(0.0)  # simulated time starts at 0, far below time.monotonic()
    log.append((0.0, "stream", 0.0, 0.0))
    log.clock.t = 1.0
    log.append((1.0, "stream", 0.0, 0.0))
    assert log.rows_written == 2
    log.close()


def test_events_are_strict_json_lines(tmp_path):
    log = FlightLog(tmp_path, COLUMNS, FakeClock())
    log.event(1.0, "guard", reason='pose "old", 120 ms', action="px4_hold_land")
    log.event(2.0, "command", command=np.int64(176), params=[1.0, float("nan"), np.float32(6.0)],
              extra={"v": (math.inf, -math.inf), "arr": np.arange(3)}, path=tmp_path)
    # flushed at once: readable while the log is open
    lines = (tmp_path / "events.jsonl").read_text(encoding="utf-8").splitlines()
    assert len(lines) == 2
    a, b = (strict_json(s) for s in lines)
    assert a == {"t": 1.0, "kind": "guard", "reason": 'pose "old", 120 ms', "action": "px4_hold_land"}
    assert b["params"] == [1.0, None, 6.0] and b["command"] == 176
    assert b["extra"] == {"v": [None, None], "arr": [0, 1, 2]} and b["path"] == str(tmp_path)
    log.close()
    log.event(3.0, "after_close")  # still appended
    assert strict_json((tmp_path / "events.jsonl").read_text().splitlines()[-1])["kind"] == "after_close"


def test_event_fields_named_kind_or_t_are_prefixed(tmp_path):
    log = FlightLog(tmp_path, COLUMNS, FakeClock())
    log.event(1.0, "guard", kind="geofence", t=0.99, reason="x above 3 m")  # the daemon's call
    assert strict_json((tmp_path / "events.jsonl").read_text()) == {
        "t": 1.0, "kind": "guard", "guard_kind": "geofence", "guard_t": 0.99, "reason": "x above 3 m"}
    log.close()


def test_summary_is_written_atomically(tmp_path, monkeypatch):
    log = FlightLog(tmp_path, COLUMNS, FakeClock(), on_degraded=lambda text: None)
    p = log.write_summary({"rmse_m": 0.05, "compute_us": {"median": 20.0, "p99": math.nan}})
    assert strict_json(p.read_text()) == {"rmse_m": 0.05, "compute_us": {"median": 20.0, "p99": None}}

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(flightlog.os, "replace", broken_replace)
    monkeypatch.setattr(flightlog, "SUMMARY_RETRY_S", 0.0)
    # #25 row 9: a summary that cannot be written is said (summary_error, the log degraded), never raised
    assert log.write_summary({"rmse_m": 9.99}) is None
    assert "No space left" in log.summary_error and log.degraded["file"] == "summary.json"
    assert log.write_errors == flightlog.SUMMARY_ATTEMPTS  # tried again before giving up
    assert strict_json(p.read_text())["rmse_m"] == 0.05  # the old summary, whole
    assert sorted(os.listdir(tmp_path)) == ["events.jsonl", "summary.json", "ticks.csv"]  # no temp file left
    monkeypatch.undo()
    log.write_summary({"rmse_m": 0.04})
    assert strict_json(p.read_text())["rmse_m"] == 0.04 and log.summary_error is None
    assert sorted(os.listdir(tmp_path)) == ["events.jsonl", "summary.json", "ticks.csv"]
    log.close()


def test_close_twice_and_append_after_close(tmp_path):
    log = FlightLog(tmp_path, COLUMNS, FakeClock())
    log.append((0.0, "x", 1.0, 2.0))
    log.close()
    log.close()
    with log:  # __exit__ on a closed log is harmless too
        pass
    with pytest.raises(FlightLogError, match="closed"):
        log.append((0.0, "x", 1.0, 2.0))
    assert len(read_rows(tmp_path / "ticks.csv")) == 2


def test_bad_rows_and_columns(tmp_path):
    log = FlightLog(tmp_path, COLUMNS, FakeClock())
    with pytest.raises(ValueError, match="3 values for 4 columns"):
        log.append((0.0, "x", 1.0))
    log.close()
    with pytest.raises(ValueError, match="duplicate"):
        FlightLog(tmp_path / "b", ("t", "t"), FakeClock())


def test_strings_with_commas_and_nan_round_trip(tmp_path):
    with FlightLog(tmp_path, COLUMNS, FakeClock()) as log:
        log.append((0.25, 'hold, "pose stale"', math.nan, -0.0))
    line = read_rows(tmp_path / "ticks.csv")[1]
    assert line[1] == 'hold, "pose stale"' and math.isnan(float(line[2])) and float(line[0]) == 0.25


def test_unwritable_run_dir_is_a_clear_error(tmp_path):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("a file where the log directory should be")
    with pytest.raises(FlightLogError) as err:
        FlightLog(blocker / "run", COLUMNS, FakeClock())
    assert str(blocker / "run") in str(err.value) and "writable" in str(err.value)
    assert isinstance(err.value, OSError)
    with pytest.raises(FlightLogError, match="not_a_dir"):
        make_run_dir(blocker, "hover-nr")


def test_make_run_dir_is_timestamped_and_unique(tmp_path):
    now = datetime(2026, 3, 4, 5, 6, 7)
    a = make_run_dir(tmp_path / "runs", "hover-nr", now=now)
    b = make_run_dir(tmp_path / "runs", "hover-nr", now=now)
    c = make_run_dir(tmp_path / "runs", "../evil name", now=now)
    assert a.name == "20260304-050607-hover-nr" and b.name == "20260304-050607-hover-nr-2"
    assert a.is_dir() and b.is_dir() and c.parent == tmp_path / "runs" and "/" not in c.name and " " not in c.name


# --- metrics ------------------------------------------------------------------------------------


def test_rmse_of_a_constant_offset_and_the_transient_cut():
    t = np.arange(0.0, 20.0, 0.01)
    ref = np.column_stack([np.sin(t), np.cos(t), -1.25 + 0 * t])
    pos = ref + np.array([0.03, -0.04, 0.12])
    pos[t < 5.0] += 10.0  # the start-up transient, cut
    assert rmse_m(t, pos, ref, 5.0) == pytest.approx(0.13, rel=1e-12)  # sqrt(0.03^2 + 0.04^2 + 0.12^2)
    axes = axis_rmse(t, pos, ref, 5.0)
    assert axes == pytest.approx({"x": 0.03, "y": 0.04, "z": 0.12}, rel=1e-12)
    # absolute times: the cut is relative to the first sample unless t0 is given
    assert rmse_m(t + 1000.0, pos, ref, 5.0) == pytest.approx(0.13, rel=1e-12)
    assert rmse_m(t + 1000.0, pos, ref, 5.0, t0=995.0) > 1.0


def test_rmse_of_a_sinusoidal_error_over_whole_periods():
    # e_x = A sin(w t) sampled uniformly over whole periods: mean e^2 = A^2 / 2 exactly
    a, w, n = 0.2, 2.0 * math.pi / 3.0, 3000
    t = np.arange(n) * (3.0 * 10 / n)  # 10 periods
    ref = np.zeros((n, 3))
    pos = np.column_stack([a * np.sin(w * t), np.zeros(n), np.zeros(n)])
    assert rmse_m(t, pos, ref, 0.0) == pytest.approx(a / math.sqrt(2.0), rel=1e-12)


def test_axis_rmse_squares_sum_to_rmse_square():
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 30.0, 901)
    pos, ref = rng.normal(size=(901, 3)), rng.normal(size=(901, 3))
    ax = axis_rmse(t, pos, ref, 5.0)
    assert sum(v * v for v in ax.values()) == pytest.approx(rmse_m(t, pos, ref, 5.0) ** 2, rel=1e-12)


def test_rmse_without_samples_after_the_transient_is_nan():
    t = np.linspace(0.0, 4.0, 5)
    z = np.zeros((5, 3))
    assert math.isnan(rmse_m(t, z, z, 5.0))
    assert all(math.isnan(v) for v in axis_rmse(t, z, z, 5.0).values())
    with pytest.raises(ValueError):
        rmse_m(t, z[:, :2], z[:, :2], 0.0)


def test_summarize_samples_percentiles():
    assert summarize_samples(range(101)) == {"median": 50.0, "p99": 99.0}
    # 1..100, linear interpolation: p99 at rank 0.99 * 99 = 98.01 -> 99 + 0.01 = 99.01
    s = summarize_samples(np.arange(1.0, 101.0))
    assert s["median"] == pytest.approx(50.5) and s["p99"] == pytest.approx(99.01)
    assert summarize_samples([1e-6, 2e-6, math.nan, 3e-6], scale=1e6) == pytest.approx({"median": 2.0, "p99": 2.98})
    assert summarize_samples([]) == {"median": None, "p99": None}


# --- background writes (the real-time daemon's logs) -------------------------------------------------------


def test_background_log_writes_everything_in_order_and_close_waits(tmp_path):
    log = FlightLog(tmp_path / "run", ["t", "x"], background=True, flush_interval_s=0.0)
    for k in range(50):
        log.append((float(k), 0.5 * k))
        log.event(float(k), "mark", k=k)
        if k % 10 == 0:
            log.write_summary({"partial": True, "k": k}, wait=False)
    log.close()
    rows = (tmp_path / "run" / "ticks.csv").read_text().splitlines()
    assert rows[0] == "t,x" and rows[1:] == [f"{float(k)!r},{0.5 * k!r}" for k in range(50)]
    events = [json.loads(ln) for ln in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    assert [e["k"] for e in events] == list(range(50))
    assert json.loads((tmp_path / "run" / "summary.json").read_text()) == {"partial": True, "k": 40}
    assert log._writer._thread.is_alive() is False  # the thread ended with the log


def test_background_final_summary_comes_after_the_queued_checkpoints(tmp_path):
    log = FlightLog(tmp_path / "run", ["t"], background=True)
    for k in range(20):
        log.write_summary({"k": k}, wait=False)
    log.write_summary({"final": True})  # waits for the queue, then writes: the last word
    assert json.loads((tmp_path / "run" / "summary.json").read_text()) == {"final": True}
    log.close()


class _Disk:
    """A device that takes ``room`` bytes, then refuses with ENOSPC (a partial write first, as write(2) does)
    until ``room`` is raised again."""

    def __init__(self, room: int) -> None:
        self.room = room
        self.refused = 0

    def wrap(self, f):
        disk = self

        class _F:
            def write(self, data):
                if disk.room <= 0:
                    disk.refused += 1
                    raise OSError(errno.ENOSPC, "No space left on device")
                n = f.write(bytes(data)[:disk.room])
                disk.room -= n
                return n

            def __getattr__(self, name):
                return getattr(f, name)

        return _F()


def _degraded_log(tmp_path, room, background, **kw):
    warnings = []
    log = FlightLog(tmp_path / "run", ["t", "x"], background=background, flush_interval_s=0.0,
                    on_degraded=warnings.append, **kw)
    disk = _Disk(room)
    log._ticks = disk.wrap(log._ticks)
    log._events = disk.wrap(log._events)
    return log, disk, warnings


@pytest.mark.parametrize("background", [False, True])
def test_a_full_disk_degrades_the_log_never_raises_and_resumes_byte_exact(tmp_path, background):
    """#25 row 9: writes failing with ENOSPC mid-line raise nothing; the first is said once; what did not fit is
    written first when the disk takes writes again: every row once, in order, no torn line."""
    log, disk, warnings = _degraded_log(tmp_path, room=25, background=background)
    for k in range(10):
        log.append((float(k), 0.5 * k))  # ~10 bytes a row: the disk fills inside the 3rd row
    log.event(1.0, "mark", k=1)
    if background:
        log._writer.drain()
    assert log.degraded is not None and log.degraded["errno"] == "ENOSPC" and log.degraded["file"] == "ticks.csv"
    assert len(warnings) == 1 and "logging degraded" in warnings[0] and "No space left" in warnings[0]
    d = log.degradation()
    assert d["log_degraded"] is True and d["log_bytes_pending"] > 0 and d["log_lines_lost"] == 0
    disk.room = 10**9  # space again (a file deleted)
    for k in range(10, 12):
        log.append((float(k), 0.5 * k))
    log.event(2.0, "mark", k=2)
    log.close()
    rows = (tmp_path / "run" / "ticks.csv").read_text().splitlines()
    assert rows[0] == "t,x" and rows[1:] == [f"{float(k)!r},{0.5 * k!r}" for k in range(12)]
    events = [json.loads(ln) for ln in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    assert [e["k"] for e in events] == [1, 2]
    assert log.degradation()["log_bytes_lost"] == 0 and len(warnings) == 1


def test_past_the_pending_bound_whole_lines_are_dropped_and_counted(tmp_path, monkeypatch):
    monkeypatch.setattr(flightlog, "MAX_PENDING_BYTES", 40)
    log, disk, _ = _degraded_log(tmp_path, room=15, background=False)
    lines = [f"{float(k)!r},{0.5 * k!r}\n" for k in range(20)]
    for k in range(20):
        log.append((float(k), 0.5 * k))
    d = log.degradation()
    assert d["log_lines_lost"] > 0 and d["log_bytes_lost"] >= d["log_bytes_pending"]
    disk.room = 10**9
    log.close()
    rows = (tmp_path / "run" / "ticks.csv").read_text().splitlines(keepends=True)[1:]
    assert all(r in lines for r in rows)  # whole lines only, none torn
    assert [lines.index(r) for r in rows] == sorted(lines.index(r) for r in rows)  # in order, once each
    lost = [ln for ln in lines if ln not in rows]
    assert len(lost) == log.lines_lost and sum(len(ln) for ln in lost) == log.bytes_lost


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_an_events_file_on_dev_full_degrades_and_the_rest_is_written(tmp_path):
    """Path level: events.jsonl is /dev/full (every write ENOSPC); ticks and the summary are still written."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "events.jsonl").symlink_to("/dev/full")
    warnings = []
    log = FlightLog(run, ["t"], flush_interval_s=0.0, background=True, on_degraded=warnings.append)
    log.event(0.5, "phase", phase="track")
    log.append((1.0,))
    log.append((2.0,))
    summary = {"outcome": "completed", **log.degradation()}
    log._writer.drain()
    summary.update(log.degradation())
    assert log.write_summary(summary) is not None
    log.close()
    assert (run / "ticks.csv").read_text().splitlines() == ["t", "1.0", "2.0"]
    s = json.loads((run / "summary.json").read_text())
    assert s["log_degraded"] is True and s["log_write_error"].startswith("events.jsonl: No space left")
    assert len(warnings) == 1
