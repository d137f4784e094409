"""Read a recorded flight log back and replay it into a :class:`nrd.viz.RerunView`.

A run directory holds ``ticks.csv`` (header = :data:`nrd.records.ticks_schema.LOG_COLUMNS`),
``events.jsonl`` and ``summary.json`` (:mod:`nrd.records.flightlog`).  Replay keeps the
original timestamps on the ``flight_time`` timeline; ``save`` writes as fast as
possible, ``spawn``/``connect`` are paced by the recorded time divided by ``speed``.

Measured body rates are not in ``ticks.csv``; replay derives them from the
logged Z-Y-X Euler angles: (p, q, r) = W(roll, pitch)^-1 d(roll, pitch, yaw)/dt
(:func:`nrd.core.frames.euler_rates_from_body_rates_matrix`), central differences
with yaw unwrapped by :func:`nrd.core.frames.wrap_pi`.
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from nrd.records.ticks_schema import LOG_COLUMNS
from nrd.records.flightlog import EVENTS_FILE, SUMMARY_FILE, TICKS_FILE
from nrd.core.frames import euler_rates_from_body_rates_matrix, wrap_pi

__all__ = ["FlightLogReadError", "load_flight_log", "replay", "body_rates_from_euler"]

_TEXT = {"phase", "mode", "guard"}


class FlightLogReadError(ValueError):
    """A run directory that cannot be replayed (missing, or a corrupt file): names file and line."""


def load_flight_log(run_dir) -> tuple[list[dict], list[dict], dict]:
    """(tick rows as dicts of floats/str, events, summary) of ``run_dir``; FlightLogReadError if unusable."""
    d = Path(run_dir)
    if not d.exists():
        raise FlightLogReadError(f"run directory {d} does not exist")
    if not d.is_dir():
        raise FlightLogReadError(f"{d} is not a run directory (expected a directory with {TICKS_FILE})")
    ticks = d / TICKS_FILE
    if not ticks.is_file():
        raise FlightLogReadError(f"{d} has no {TICKS_FILE}: not a flight log directory")
    rows: list[dict] = []
    with ticks.open(newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            raise FlightLogReadError(f"{ticks} is empty (no header)")
        if tuple(header) != LOG_COLUMNS:
            missing = [c for c in LOG_COLUMNS if c not in header]
            raise FlightLogReadError(f"{ticks}: the header does not match this nrd's flight log columns"
                                     + (f" (missing {', '.join(missing[:5])})" if missing else ""))
        for lineno, rec in enumerate(reader, start=2):
            if not rec:
                continue
            if len(rec) != len(LOG_COLUMNS):
                raise FlightLogReadError(f"{ticks} line {lineno}: {len(rec)} values for {len(LOG_COLUMNS)} columns "
                                         "(corrupt or truncated log)")
            row = {}
            for key, val in zip(LOG_COLUMNS, rec):
                if key in _TEXT:
                    row[key] = val
                else:
                    try:
                        row[key] = float(val) if val != "" else math.nan
                    except ValueError:
                        raise FlightLogReadError(f"{ticks} line {lineno}: column {key} = {val!r} is not a number "
                                                 "(corrupt log)") from None
            if not math.isfinite(row["t_s"]):
                raise FlightLogReadError(f"{ticks} line {lineno}: t_s is not a finite time")
            if rows and row["t_s"] < rows[-1]["t_s"]:
                raise FlightLogReadError(f"{ticks} line {lineno}: time goes backwards ({row['t_s']} after "
                                         f"{rows[-1]['t_s']})")
            rows.append(row)
    if not rows:
        raise FlightLogReadError(f"{ticks} has a header but no rows: nothing to replay")
    events: list[dict] = []
    ev_path = d / EVENTS_FILE
    if ev_path.is_file():
        for lineno, line in enumerate(ev_path.read_text().splitlines(), start=1):
            if not line.strip():
                continue
            try:
                ev = json.loads(line)
            except json.JSONDecodeError as exc:
                raise FlightLogReadError(f"{ev_path} line {lineno}: not JSON ({exc.msg})") from None
            if not isinstance(ev, dict) or not isinstance(ev.get("t"), (int, float)) or "kind" not in ev:
                raise FlightLogReadError(f"{ev_path} line {lineno}: an event needs a numeric 't' and a 'kind'")
            events.append(ev)
    summary: dict = {}
    s_path = d / SUMMARY_FILE
    if s_path.is_file():
        try:
            summary = json.loads(s_path.read_text())
        except json.JSONDecodeError as exc:
            raise FlightLogReadError(f"{s_path}: not JSON ({exc.msg} at line {exc.lineno})") from None
        if not isinstance(summary, dict):
            raise FlightLogReadError(f"{s_path}: expected a JSON object")
    return rows, events, summary


def body_rates_from_euler(t, roll, pitch, yaw) -> np.ndarray:
    """N x 3 body rates (p, q, r) from Euler angle histories: W^-1 times central-difference Euler rates."""
    t = np.asarray(t, float)
    n = len(t)
    out = np.full((n, 3), np.nan)
    if n < 3:
        return out
    ang = np.column_stack([roll, pitch, yaw]).astype(float)
    for i in range(1, n - 1):
        dt = t[i + 1] - t[i - 1]
        a0, a1 = ang[i - 1], ang[i + 1]
        if not (dt > 0 and np.all(np.isfinite(a0)) and np.all(np.isfinite(a1)) and np.all(np.isfinite(ang[i]))):
            continue
        d = np.array([wrap_pi(float(a1[k] - a0[k])) for k in range(3)]) / dt
        W = euler_rates_from_body_rates_matrix(float(ang[i, 0]), float(ang[i, 1]))
        out[i] = np.linalg.solve(W, d)
    return out


def replay(run_dir, mode: str, target: Optional[str] = None, *, speed: float = 1.0, config=None, decimate: int = 4,
           sleep: Callable[[float], None] = time.sleep, monotonic: Callable[[], float] = time.monotonic) -> dict:
    """Replay ``run_dir`` into rerun; {'ticks', 'events', 'samples', 'duration_s', 'target'}.

    ``config``: an AppConfig for the geofence and limits drawn (default configs/sim.yaml).
    """
    from nrd.app.config import load_app_config
    from nrd.viz.rerun_view import RerunView

    if not speed > 0 or not math.isfinite(speed):
        raise ValueError(f"--speed {speed} must be a positive finite number")
    rows, events, summary = load_flight_log(run_dir)
    cfg = config if config is not None else load_app_config(None)
    t = np.array([r["t_s"] for r in rows])
    rates = body_rates_from_euler(t, [r["roll"] for r in rows], [r["pitch"] for r in rows], [r["yaw"] for r in rows])
    ref_path = np.array([(r["rx"], r["ry"], r["rz"]) for r in rows])
    ctl = cfg.controller
    limits = {"rate_limit_radps": ctl.rate_limit_radps, "thrust_min_n": ctl.thrust_min_n,
              "thrust_max_n": ctl.thrust_max_n}
    view = RerunView(mode, target, geofence=(cfg.guard.geofence_min_ned_m, cfg.guard.geofence_max_ned_m),
                     limits=limits, reference_path=ref_path, decimate=decimate)
    paced = mode != "save"
    t0, wall0 = float(t[0]), monotonic()
    ei = 0
    try:
        for i, row in enumerate(rows):
            ti = row["t_s"]
            while ei < len(events) and events[ei]["t"] <= ti:
                ev = events[ei]
                view.on_event(float(ev["t"]), ev["kind"], {k: v for k, v in ev.items() if k not in ("t", "kind")})
                ei += 1
            if paced:
                wait = (ti - t0) / speed - (monotonic() - wall0)
                if wait > 0:
                    sleep(wait)
            row = dict(row)
            row["p_meas"], row["q_meas"], row["r_meas"] = rates[i]
            view.on_tick(ti, row)
        for ev in events[ei:]:
            view.on_event(float(ev["t"]), ev["kind"], {k: v for k, v in ev.items() if k not in ("t", "kind")})
        if summary:
            view.on_event(float(t[-1]), "summary", {k: summary.get(k) for k in ("traj", "controller", "outcome",
                                                                                 "rmse_m") if k in summary})
    finally:
        view.close()
    return {"ticks": len(rows), "events": len(events), "samples": view.samples,
            "duration_s": round(float(t[-1] - t0), 3), "target": target}
