"""The flight log of one run (one directory) and the summary metrics.

Files in the run directory:

* ``ticks.csv`` -- one row per control tick, header = the columns.  Rows are
  buffered and written at least every ``flush_interval_s`` of the injected clock
  (checked on every append), on :meth:`FlightLog.flush`, on :meth:`FlightLog.close`
  and when a ``with`` block exits, also through an exception; an ``atexit`` hook
  writes what is left if the interpreter exits without closing.  Floats are
  written with ``repr`` (shortest round-trip form), so reading back gives the same
  numbers; NaN is written as ``nan``.
* ``events.jsonl`` -- one JSON object a line (``{"t": ..., "kind": ..., ...}``),
  written and flushed at once.  Non-finite numbers become ``null`` (JSON has no
  NaN); numpy scalars/arrays, tuples, paths and dataclasses are converted.
* ``summary.json`` -- :meth:`FlightLog.write_summary`, atomically (temporary file
  in the same directory, fsync, ``os.replace``): a reader sees the old or the new
  summary, never half of one.

``background=True`` (the real-time daemon's logs): every file write -- the rows'
flush, each event line, the summaries -- is done in order by one writer thread, so
the control loop never waits on the disk.  Under a machine's fsync storm a write or
an fsync blocks for 100+ ms (measured: ``nrd bench loop --stress`` with two ``dd
conv=fsync`` writers; the phase-change checkpoint's fsync on the loop aborted the
flight, pose 104-164 ms stale).  A failed background write is raised as
:class:`FlightLogError` by the next call into the log (and by :meth:`FlightLog.close`,
which waits for the writer); the text that failed is kept and written again first.

Metric helpers (pure, numpy): :func:`rmse_m`, :func:`axis_rmse` (paper: RMSE of
the position error sqrt(mean |p - r|^2) over the tracking phase with the start-up
transient cut; see NR_FLOW.md "How they measured") and :func:`summarize_samples`
(median / p99).
"""

from __future__ import annotations

import atexit
import dataclasses
import json
import math
import os
import queue
import re
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence

import numpy as np

__all__ = [
    "FlightLog",
    "FlightLogError",
    "make_run_dir",
    "json_safe",
    "rmse_m",
    "axis_rmse",
    "summarize_samples",
    "TICKS_FILE",
    "EVENTS_FILE",
    "SUMMARY_FILE",
]

TICKS_FILE = "ticks.csv"
EVENTS_FILE = "events.jsonl"
SUMMARY_FILE = "summary.json"


class FlightLogError(OSError):
    """The flight log cannot be written (unwritable directory, disk full, closed log)."""


def _oserror_text(exc: OSError) -> str:
    return exc.strerror or str(exc)


def json_safe(value: Any) -> Any:
    """``value`` as plain JSON types: non-finite floats -> None, numpy -> Python, tuples -> lists."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        return [json_safe(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return json_safe(dataclasses.asdict(value))
    if hasattr(value, "to_dict"):
        return json_safe(value.to_dict())
    return str(value)


def _dumps(obj: Any, **kw) -> str:
    return json.dumps(json_safe(obj), allow_nan=False, **kw)


_NEEDS_QUOTES = re.compile(r'[",\r\n]')


def _csv_field(v: Any) -> str:
    """One CSV field: floats by repr (shortest round trip), text quoted when needed (RFC 4180)."""
    if type(v) is float:
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace('"', '""') + '"' if _NEEDS_QUOTES.search(v) else v
    if v is None:
        return ""
    return str(v)


def _csv_line(row: Sequence[Any]) -> str:
    return ",".join([_csv_field(v) for v in row]) + "\n"


_SAFE_NAME = re.compile(r"[^A-Za-z0-9._+-]+")


def make_run_dir(root: str | Path = "runs", name: str = "run", *, now: Optional[datetime] = None) -> Path:
    """Create and return a new directory ``root/YYYYmmdd-HHMMSS-name`` (``-2``, ``-3``, ... if taken).

    ``name`` is reduced to letters, digits and ``._+-``.  Raises :class:`FlightLogError`
    naming the directory if it cannot be created.
    """
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    safe = _SAFE_NAME.sub("_", str(name)).strip("._") or "run"
    root = Path(root)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FlightLogError(f"cannot create the log directory {root}: {_oserror_text(exc)}; "
                             "choose a writable directory") from None
    base = f"{stamp}-{safe}"
    for i in range(1, 10000):
        candidate = root / (base if i == 1 else f"{base}-{i}")
        try:
            candidate.mkdir()  # exist_ok=False: atomic claim, safe against a concurrent run
        except FileExistsError:
            continue
        except OSError as exc:
            raise FlightLogError(f"cannot create the run directory {candidate}: {_oserror_text(exc)}; "
                                 "choose a writable directory") from None
        return candidate
    raise FlightLogError(f"no free run directory name {base}-N under {root}")


class FlightLog:
    """Buffered per-tick CSV, immediate JSONL events, atomic summary.  See the module docstring.

    ``clock`` (``.now()`` seconds) drives the flush interval; it may be None (then
    ``time.monotonic``) and may be replaced later (``log.clock = sim_clock``), which
    restarts the interval.  ``fsync=True`` also forces every flush to the storage
    (survives a power cut; costs milliseconds on an SD card, so off by default).
    """

    def __init__(self, run_dir: str | Path, columns: Sequence[str], clock: Any = None, *,
                 flush_interval_s: float = 1.0, fsync: bool = False, background: bool = False):
        if not (isinstance(flush_interval_s, (int, float)) and flush_interval_s >= 0.0 and
                math.isfinite(flush_interval_s)):
            raise ValueError(f"flush_interval_s must be a finite number >= 0, got {flush_interval_s!r}")
        self.columns = tuple(str(c) for c in columns)
        if not self.columns:
            raise ValueError("a flight log needs at least one column")
        if len(set(self.columns)) != len(self.columns):
            dup = sorted({c for c in self.columns if self.columns.count(c) > 1})
            raise ValueError(f"duplicate flight log columns: {', '.join(dup)}")
        self.run_dir = Path(run_dir)
        self.flush_interval_s = float(flush_interval_s)
        self.fsync = bool(fsync)
        self._clock = clock
        self._t_flush: Optional[float] = None
        self._buffer: list[str] = []
        self.rows_written = 0
        self.closed = False
        self._ticks = None
        self._events = None
        self._writer: Optional[_Writer] = _Writer(self) if background else None
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self._ticks = open(self.ticks_path, "w", encoding="utf-8", newline="")
            self._events = open(self.events_path, "a", encoding="utf-8")
            self._write_text(_csv_line(self.columns))
        except OSError as exc:
            self._close_files()
            raise FlightLogError(f"cannot write the flight log in {self.run_dir}: {_oserror_text(exc)}; "
                                 "choose a writable directory") from None
        atexit.register(self._atexit)

    # --- paths and clock ----------------------------------------------------------------------

    @property
    def ticks_path(self) -> Path:
        return self.run_dir / TICKS_FILE

    @property
    def events_path(self) -> Path:
        return self.run_dir / EVENTS_FILE

    @property
    def summary_path(self) -> Path:
        return self.run_dir / SUMMARY_FILE

    @property
    def clock(self) -> Any:
        return self._clock

    @clock.setter
    def clock(self, clock: Any) -> None:
        self._clock = clock
        self._t_flush = None  # a new time base: the interval restarts at the next append

    def _now(self) -> float:
        return float(self._clock.now()) if self._clock is not None else time.monotonic()

    @property
    def rows_buffered(self) -> int:
        return len(self._buffer)

    # --- rows -----------------------------------------------------------------------------------

    def append(self, row: Sequence[float | str]) -> None:
        """Buffer one row (one value per column); flush if ``flush_interval_s`` has passed.

        The row is formatted here (~10 us for 40 columns), so a flush is one write of
        ready text: no tick pays for formatting a second of rows (at 500 Hz that would
        be ~10 ms, five periods).
        """
        if self.closed:
            raise FlightLogError(f"the flight log in {self.run_dir} is closed")
        if len(row) != len(self.columns):
            raise ValueError(f"flight log row has {len(row)} values for {len(self.columns)} columns")
        self._buffer.append(_csv_line(row))
        if self._writer is not None:
            self._writer.raise_error()  # a background write failed: said here, this row kept in the buffer
        now = self._now()
        if self._t_flush is None:
            self._t_flush = now
        elif now - self._t_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows to ``ticks.csv`` now (a no-op once closed)."""
        if self._ticks is None:
            return
        if self._buffer:
            self._write_text("".join(self._buffer))
            self.rows_written += len(self._buffer)
            self._buffer = []
        self._t_flush = self._now()

    def _write_text(self, text: str) -> None:
        """One write of ticks text (to the writer thread when in the background); on a failure nothing is lost."""
        if self._writer is not None:
            self._writer.submit(self._write_ticks_now, text)
            return
        self._write_ticks_now(text)

    def _write_ticks_now(self, text: str) -> None:
        if self._ticks is None:
            raise FlightLogError(f"cannot write {self.ticks_path}: the log is closed")
        try:
            self._ticks.write(text)
            self._ticks.flush()
            if self.fsync:
                os.fsync(self._ticks.fileno())
        except OSError as exc:
            raise FlightLogError(f"cannot write {self.ticks_path}: {_oserror_text(exc)}") from None

    # --- events and summary ---------------------------------------------------------------------

    def event(self, t: float, kind: str, /, **fields: Any) -> None:
        """Append ``{"t": t, "kind": kind, **fields}`` to ``events.jsonl`` and flush it.

        A field named ``t`` or ``kind`` is stored as ``<kind>_t`` / ``<kind>_kind``
        (``event(t, "guard", kind="pose_stale")`` -> ``"guard_kind": "pose_stale"``).
        After :meth:`close` the line is still appended (the file is reopened).
        """
        record: dict[str, Any] = {"t": t, "kind": kind}
        for k, v in fields.items():
            record[f"{kind}_{k}" if k in ("t", "kind") else k] = v
        line = _dumps(record) + "\n"
        if self._writer is not None and not self.closed:
            self._writer.submit(self._write_event_now, line)
            return
        self._write_event_now(line)

    def _write_event_now(self, line: str) -> None:
        try:
            if self._events is not None:
                self._events.write(line)
                self._events.flush()
                if self.fsync:
                    os.fsync(self._events.fileno())
            else:
                with open(self.events_path, "a", encoding="utf-8") as f:
                    f.write(line)
        except OSError as exc:
            raise FlightLogError(f"cannot write {self.events_path}: {_oserror_text(exc)}") from None

    def write_summary(self, summary: Mapping[str, Any], *, wait: bool = True) -> Path:
        """Write ``summary.json`` atomically (tmp + fsync + rename); returns its path.

        In the background with ``wait=False`` (the daemon's checkpoints) the write is queued behind the
        others; otherwise everything queued is written first, then this, before returning."""
        text = _dumps(summary, indent=2) + "\n"  # serialize first: a bad value leaves the old file
        if self._writer is not None and not self.closed:
            if not wait:
                self._writer.submit(self._write_summary_now, text)
                return self.summary_path
            self._writer.drain()
        return self._write_summary_now(text)

    def _write_summary_now(self, text: str) -> Path:
        target = self.summary_path
        tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except OSError as exc:
            try:
                tmp.unlink()
            except OSError:
                pass
            raise FlightLogError(f"cannot write {target}: {_oserror_text(exc)}") from None
        return target

    # --- closing ----------------------------------------------------------------------------------

    def close(self) -> None:
        """Flush the rows and close the files.  Idempotent."""
        if self.closed:
            return
        try:
            self.flush()
        finally:
            self.closed = True
            try:
                if self._writer is not None:
                    self._writer.drain()  # every queued write done (or its error raised) before the files close
            finally:
                if self._writer is not None:
                    self._writer.stop()
                self._close_files()
                atexit.unregister(self._atexit)

    def _close_files(self) -> None:
        for name in ("_ticks", "_events"):
            f = getattr(self, name)
            setattr(self, name, None)
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass

    def _atexit(self) -> None:
        try:
            self.close()
        except OSError:
            pass

    def __enter__(self) -> "FlightLog":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is not None and self._events is not None:
                try:
                    self.event(self._now(), "exception", type=exc_type.__name__, message=str(exc))
                except OSError:
                    pass
        finally:
            self.close()

    def __repr__(self) -> str:
        state = "closed" if self.closed else f"{self.rows_written} rows written, {len(self._buffer)} buffered"
        return f"FlightLog({self.run_dir}, {state})"


class _Writer:
    """One daemon thread doing a FlightLog's writes in the order they were submitted.

    A write that fails (FlightLogError) is kept at the head and retried before the next one; its error is
    raised once by :meth:`raise_error` (the log's next call) or by :meth:`drain`."""

    def __init__(self, log: FlightLog) -> None:
        self._q: "queue.Queue" = queue.Queue()
        self._failed: list = []  # (fn, arg) that failed, written again first
        self._error: Optional[FlightLogError] = None
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name=f"nrd-log-{log.run_dir.name}", daemon=True)
        self._thread.start()

    def submit(self, fn, arg) -> None:
        self._q.put((fn, arg))

    def _run(self) -> None:
        while True:
            job = self._q.get()
            try:
                if job is None:
                    return
                self._do(job)
            finally:
                self._q.task_done()

    def _do(self, job) -> None:
        with self._lock:
            pending = self._failed + [job]
            self._failed = []
        for i, (fn, arg) in enumerate(pending):
            try:
                fn(arg)
            except FlightLogError as exc:
                with self._lock:
                    self._failed = pending[i:] + self._failed
                    if self._error is None:
                        self._error = exc
                return

    def stop(self) -> None:
        """End the thread once the queue is empty (the log is closed; later event lines are written in place)."""
        self._q.put(None)
        self._thread.join(timeout=5.0)

    def raise_error(self) -> None:
        with self._lock:
            exc, self._error = self._error, None
        if exc is not None:
            raise exc

    def drain(self) -> None:
        """Wait for every queued write; then retry what failed once more, and raise its error if it fails again."""
        self._q.join()
        with self._lock:
            failed, self._failed, self._error = self._failed, [], None
        for i, (fn, arg) in enumerate(failed):
            try:
                fn(arg)
            except FlightLogError:
                with self._lock:
                    self._failed = failed[i:]
                raise


# --- summary metrics (pure) ----------------------------------------------------------------------


def _tracking_errors(t, pos, ref, transient_s: float, t0: Optional[float]) -> np.ndarray:
    """Position errors p - r of the samples with t - t0 >= transient_s (t0 default: the first t)."""
    tt = np.asarray(t, dtype=float).reshape(-1)
    p = np.asarray(pos, dtype=float)
    r = np.asarray(ref, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or r.shape != p.shape or p.shape[0] != tt.shape[0]:
        raise ValueError(f"need t (N,), pos (N, 3), ref (N, 3); got {tt.shape}, {p.shape}, {r.shape}")
    if not math.isfinite(transient_s) or transient_s < 0.0:
        raise ValueError(f"transient_s must be a finite number >= 0, got {transient_s!r}")
    if tt.size == 0:
        return np.zeros((0, 3))
    start = float(tt[0]) if t0 is None else float(t0)
    keep = (tt - start) >= transient_s
    return p[keep] - r[keep]


def rmse_m(t, pos, ref, transient_s: float = 5.0, *, t0: Optional[float] = None) -> float:
    """3D position RMSE sqrt(mean_k |p_k - r_k|^2) over samples with ``t - t0 >= transient_s``.

    NaN if no sample is left (a flight shorter than the transient): report it, do not invent one.
    """
    e = _tracking_errors(t, pos, ref, transient_s, t0)
    if e.shape[0] == 0:
        return math.nan
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


def axis_rmse(t, pos, ref, transient_s: float = 5.0, *, t0: Optional[float] = None) -> dict[str, float]:
    """Per-axis RMSE {x, y, z} over the same samples as :func:`rmse_m` (their squares sum to its square)."""
    e = _tracking_errors(t, pos, ref, transient_s, t0)
    if e.shape[0] == 0:
        return {"x": math.nan, "y": math.nan, "z": math.nan}
    m = np.sqrt(np.mean(e * e, axis=0))
    return {"x": float(m[0]), "y": float(m[1]), "z": float(m[2])}


def summarize_samples(values, *, scale: float = 1.0) -> dict[str, Optional[float]]:
    """{median, p99} of the finite ``values`` times ``scale`` (numpy's linear-interpolation
    percentiles); None for both when there is no finite value (JSON-ready)."""
    v = np.asarray(list(values) if not isinstance(values, np.ndarray) else values, dtype=float).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": None, "p99": None}
    med, p99 = np.percentile(v * float(scale), [50.0, 99.0])
    return {"median": float(med), "p99": float(p99)}
