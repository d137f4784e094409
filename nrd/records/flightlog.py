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
flight, pose 104-164 ms stale).

**A failing log never touches the flight** (#25 row 9: a full disk killed nrd ~1 s into it, the vehicle left
armed in OFFBOARD).  Once the log is open, no write raises: every write of ``ticks.csv``, ``events.jsonl`` and
``summary.json`` catches ``OSError`` (ENOSPC, EIO, EROFS, EDQUOT, ...) and the log becomes *degraded*
(:attr:`FlightLog.degraded`: the first error, the file, the counts).  The files are written unbuffered
(``write(2)`` reports how much it took), so what did not fit is kept byte-exact and written first when the disk
takes writes again (no line torn, none doubled); past :data:`MAX_PENDING_BYTES` per file new lines are dropped
whole and counted (``bytes_lost``, ``lines_lost``).  The first failure is said once on stderr
(``on_degraded``); the daemon adds ``log_degraded`` to the summary and applies ``log.on_write_error``.  The final
summary (``write_summary`` with ``wait``) is tried :data:`SUMMARY_ATTEMPTS` times; if it cannot be written that
is said on stderr and the caller still has the summary (``nrd fly`` prints it on stdout).  Only opening the log
(before anything flies) raises :class:`FlightLogError`.

Metric helpers (pure, numpy): :func:`rmse_m`, :func:`axis_rmse` (paper: RMSE of
the position error sqrt(mean |p - r|^2) over the tracking phase with the start-up
transient cut; see NR_FLOW.md "How they measured") and :func:`summarize_samples`
(median / p99).
"""

from __future__ import annotations

import atexit
import dataclasses
import errno as _errno
import json
import math
import os
import queue
import re
import sys
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence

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
    "MAX_PENDING_BYTES",
    "SUMMARY_ATTEMPTS",
]

TICKS_FILE = "ticks.csv"
EVENTS_FILE = "events.jsonl"
SUMMARY_FILE = "summary.json"
#: what a degraded log keeps per file to write when the disk takes writes again (~2 min of 100 Hz ticks)
MAX_PENDING_BYTES = 8 * 1024 * 1024
#: attempts at the final summary.json, SUMMARY_RETRY_S apart
SUMMARY_ATTEMPTS = 3
SUMMARY_RETRY_S = 0.2


class FlightLogError(OSError):
    """The flight log cannot be written (unwritable directory, disk full, closed log)."""


def _oserror_text(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _errno_name(exc: OSError) -> str:
    return _errno.errorcode.get(exc.errno, str(exc.errno)) if exc.errno is not None else type(exc).__name__


def _write_all(f, data: bytes) -> tuple[int, Optional[OSError]]:
    """``data`` to the unbuffered binary file ``f``: (bytes written, the error that stopped it or None)."""
    view = memoryview(data)
    done = 0
    while done < len(data):
        try:
            n = f.write(view[done:])
        except OSError as exc:
            return done, exc
        if not n:  # a raw write taking nothing without an error: treat as a full device
            return done, OSError(_errno.ENOSPC, os.strerror(_errno.ENOSPC))
        done += n
    return done, None


def _stderr_warning(text: str) -> None:
    try:
        print(text, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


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
                 flush_interval_s: float = 1.0, fsync: bool = False, background: bool = False,
                 on_degraded: Optional[Callable[[str], None]] = None):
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
        #: the first write failure ({file, error, errno}) once the log is degraded, else None (module docstring)
        self.degraded: Optional[dict] = None
        self.write_errors = 0
        self.bytes_lost = 0
        self.lines_lost = 0
        self.summary_error: Optional[str] = None  #: why the last final summary.json could not be written
        self._last_summary_error = ""
        self.on_degraded = on_degraded if on_degraded is not None else _stderr_warning
        self._pending: dict[str, bytes] = {TICKS_FILE: b"", EVENTS_FILE: b""}
        self._lock = threading.Lock()
        self._writer: Optional[_Writer] = _Writer(self) if background else None
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self._ticks = open(self.ticks_path, "wb", buffering=0)
            self._events = open(self.events_path, "ab", buffering=0)
            header = _csv_line(self.columns).encode("utf-8")
            n, err = _write_all(self._ticks, header)
            if err is not None:
                raise err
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

    def _write_text_pending(self) -> None:
        if any(self._pending.values()):
            if self._writer is not None:
                self._writer.submit(self._write_pending_now, None)
            else:
                self._write_pending_now(None)

    def _write_pending_now(self, _unused) -> None:
        for name, f in ((TICKS_FILE, self._ticks), (EVENTS_FILE, self._events)):
            if f is not None and self._pending[name]:
                self._write_file(name, f, "", 0)

    def _write_ticks_now(self, text: str) -> None:
        if self._ticks is not None:
            self._write_file(TICKS_FILE, self._ticks, text, text.count("\n"))

    def _write_file(self, name: str, f, text: str, lines: int) -> None:
        """What is pending for ``name`` first, then ``text``; a failure degrades the log (never raises)."""
        data = text.encode("utf-8")
        pending = self._pending[name]
        if pending and len(pending) + len(data) > MAX_PENDING_BYTES:
            self.bytes_lost += len(data)  # whole lines dropped: the file stays a sequence of whole lines
            self.lines_lost += lines
            data = b""
        buf = pending + data if pending else data
        done, err = _write_all(f, buf)
        self._pending[name] = buf[done:]
        if err is None and self.fsync and buf:
            try:
                os.fsync(f.fileno())
            except OSError as exc:
                err = exc
        if err is not None:
            self._degrade(name, err)

    def _degrade(self, name: str, exc: OSError) -> None:
        """Count a failed write; the first one is recorded and said once (module docstring)."""
        with self._lock:
            self.write_errors += 1
            first = self.degraded is None
            if first:
                self.degraded = {"file": name, "errno": _errno_name(exc), "error": _oserror_text(exc),
                                 "unix": round(time.time(), 3)}
        if first:
            self.on_degraded(f"nrd: warning: logging degraded: cannot write {self.run_dir / name}: "
                             f"{_oserror_text(exc)} [{_errno_name(exc)}]; the log keeps what it can, the mission "
                             "follows log.on_write_error (continue or land); the summary says how much was lost")

    def degradation(self) -> dict:
        """The summary's fields: ``log_degraded``, and when degraded the first error, the counts and the bytes
        lost or still waiting for the disk."""
        if self.degraded is None:
            return {"log_degraded": False}
        d = self.degraded
        pending = sum(len(v) for v in self._pending.values())
        return {"log_degraded": True, "log_write_error": f"{d['file']}: {d['error']} [{d['errno']}]",
                "log_write_errors": self.write_errors, "log_bytes_lost": self.bytes_lost + pending,
                "log_lines_lost": self.lines_lost, "log_bytes_pending": pending}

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
        if self._events is not None:
            self._write_file(EVENTS_FILE, self._events, line, 1)
            return
        try:  # after close: appended in place
            with open(self.events_path, "ab", buffering=0) as f:
                self._write_file(EVENTS_FILE, f, line, 1)
        except OSError as exc:
            self._degrade(EVENTS_FILE, exc)

    def write_summary(self, summary: Mapping[str, Any], *, wait: bool = True) -> Optional[Path]:
        """Write ``summary.json`` atomically (tmp + fsync + rename); its path, or None if it could not be written.

        In the background with ``wait=False`` (the daemon's checkpoints) the write is queued behind the
        others; otherwise everything queued is written first, then this, before returning: the final summary,
        tried :data:`SUMMARY_ATTEMPTS` times; if it fails :attr:`summary_error` says why (and stderr)."""
        text = _dumps(summary, indent=2) + "\n"  # serialize first: a bad value leaves the old file
        if self._writer is not None and not self.closed:
            if not wait:
                self._writer.submit(self._write_summary_now, text)
                return self.summary_path
            self._writer.drain()
        if not wait:
            return self._write_summary_now(text)
        for attempt in range(SUMMARY_ATTEMPTS):
            if attempt:
                time.sleep(SUMMARY_RETRY_S)
            path = self._write_summary_now(text)
            if path is not None:
                self.summary_error = None
                return path
        self.summary_error = f"cannot write {self.summary_path}: {self._last_summary_error}"
        _stderr_warning(f"nrd: warning: {self.summary_error} (tried {SUMMARY_ATTEMPTS} times); the summary is on "
                        "stdout only (nrd fly --json prints all of it)")
        return None

    def _write_summary_now(self, text: str) -> Optional[Path]:
        target = self.summary_path
        tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "wb", buffering=0) as f:
                done, err = _write_all(f, text.encode("utf-8"))
                if err is not None:
                    raise err
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except OSError as exc:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            self._last_summary_error = f"{_oserror_text(exc)} [{_errno_name(exc)}]"
            self._degrade(SUMMARY_FILE, exc)
            return None
        return target

    # --- closing ----------------------------------------------------------------------------------

    def close(self) -> None:
        """Flush the rows and close the files.  Idempotent."""
        if self.closed:
            return
        try:
            self.flush()
            self._write_text_pending()  # what a full disk held back, once more before the files close
        finally:
            self.closed = True
            try:
                if self._writer is not None:
                    self._writer.drain()  # every queued write done before the files close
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
    """One daemon thread doing a FlightLog's writes in the order they were submitted (the writes never raise:
    a failure degrades the log and what did not fit is written first next time, :meth:`FlightLog._write_file`)."""

    def __init__(self, log: FlightLog) -> None:
        self._q: "queue.Queue" = queue.Queue()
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
        fn, arg = job
        try:
            fn(arg)
        except Exception as exc:  # never reached by an OSError (the writes catch it); a bug must not stop the log
            _stderr_warning(f"nrd: warning: the flight log's writer failed: {type(exc).__name__}: {exc}")

    def stop(self) -> None:
        """End the thread once the queue is empty (the log is closed; later event lines are written in place)."""
        self._q.put(None)
        self._thread.join(timeout=5.0)

    def drain(self) -> None:
        """Wait for every queued write."""
        self._q.join()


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
