"""``nrd bench loop``: timing of the real-time control loop at several tick rates.

Each rate flies one real-time mission (:func:`nrd.app.runner.run_fly` with no
connection string: UDP on 127.0.0.1 against the built-in sitl_mock process) with
``loop.rate_hz`` set to that rate and everything else from the config.  From the
run's ``ticks.csv`` (rows of the streaming phases, :data:`nrd.flight.mission.Phase.STREAMING`)
it reports, as median / p99 / max (:func:`nrd.bench.stats.summarize`):

* ``jitter_ms`` -- deadline jitter, wake-up time minus the absolute deadline;
* ``compute_us`` -- tick start to setpoint written;
* ``latency_ms`` -- pose-to-command latency, ODOMETRY receive time to
  SET_ATTITUDE_TARGET written (every tick that sent a command);
* ``fresh_latency_ms`` -- the same, for only the first command after each new
  pose (wait for the next tick plus compute).

Targets (issue 5, on the 2-core reference machine, at 100 Hz):
jitter p99 <= 1 ms and latency p99 <= 2 ms (:data:`LOOP_TARGETS`), shown as held or
missed with the measured number; never relaxed.  The latency has a floor the
compute time does not set: the tick is not synchronised with the pose, which PX4
publishes on its 8 ms estimator grid, so a pose waits 0..1 tick period (10 ms at
100 Hz) before a command uses it, and later ticks reuse it until the next pose.

JSON (:func:`bench_loop`): ``{"traj", "duration_s", "quick", "rates": [row, ...],
"targets": [target, ...]}``; a row is ``{"rate_hz", "outcome", "abort_reason",
"overruns", "ticks", "jitter_ms", "compute_us", "latency_ms", "fresh_latency_ms",
"log_dir"}`` (each timing a ``{median, p99, max, n}`` dict or None); a target
is ``{"rate_hz", "metric", "stat", "limit", "measured", "held"}``.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Iterable, Mapping, Optional, Sequence

from nrd.bench.stats import summarize

__all__ = ["LOOP_RATES_HZ", "LOOP_TARGETS", "tick_stats", "check_targets", "bench_loop", "format_loop"]

#: the rates the issue asks for (loop.rate_hz allows 10..500)
LOOP_RATES_HZ = (100.0, 250.0, 500.0)

#: (rate_hz, metric, statistic, upper limit): issue 5's targets on this machine
LOOP_TARGETS = (
    (100.0, "jitter_ms", "p99", 1.0),
    (100.0, "latency_ms", "p99", 2.0),
)

_METRICS = ("jitter_ms", "compute_us", "latency_ms")
_POSE_COLUMNS = ("px", "py", "pz", "vx", "vy", "vz")
_STREAMING = frozenset(("stream", "offboard", "arm", "takeoff", "settle", "track", "return", "hold"))

#: --quick: a short hover with shortened take-off / settle / return phases
QUICK_DURATION_S = 3.0
QUICK_MISSION = {"takeoff_duration_s": 2.0, "settle_s": 1.0, "return_duration_s": 2.0}


def tick_stats(ticks_csv: str | Path, phases: Iterable[str] = _STREAMING) -> dict:
    """{metric: {median, p99, max, n} or None} over the finite values of the rows in ``phases``.

    Also ``fresh_latency_ms``: the latency of only the first command computed from
    each new pose (a row whose pose columns px..vz differ from the previous row's).
    ``latency_ms`` counts every command, so when the loop runs faster than the pose
    arrives it measures the pose's age (bounded by the pose interval); the fresh
    latency is the wait for the next tick plus the compute time.
    """
    wanted = frozenset(phases)
    values: dict[str, list[float]] = {m: [] for m in _METRICS + ("fresh_latency_ms",)}
    n_rows = 0
    prev_pose = None
    with open(ticks_csv, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            pose = tuple(row[c] for c in _POSE_COLUMNS)
            fresh = pose != prev_pose
            prev_pose = pose
            if row["phase"] not in wanted:
                continue
            n_rows += 1
            for m in _METRICS:
                try:
                    v = float(row[m])
                except (TypeError, ValueError):
                    continue
                if math.isfinite(v):
                    values[m].append(v)
                    if fresh and m == "latency_ms":
                        values["fresh_latency_ms"].append(v)
    out: dict = {m: (summarize(v) if v else None) for m, v in values.items()}
    out["ticks"] = n_rows
    return out


def check_targets(rows: Sequence[Mapping], targets=LOOP_TARGETS) -> list[dict]:
    """Each target against the row of its rate: held iff measured <= limit; not measured -> held None."""
    out = []
    for rate, metric, stat, limit in targets:
        row = next((r for r in rows if math.isclose(float(r["rate_hz"]), rate)), None)
        measured = None
        if row is not None and row.get(metric):
            measured = row[metric].get(stat)
        held = None if measured is None else bool(measured <= limit)
        out.append({"rate_hz": rate, "metric": metric, "stat": stat, "limit": limit, "measured": measured,
                    "held": held})
    return out


def _run_rate(cfg, traj, rate_hz: float, duration_s: Optional[float], run_root: Path, on_progress) -> dict:
    from nrd.app.runner import run_fly

    cfg_r = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, rate_hz=float(rate_hz)))
    summary = run_fly(cfg_r, traj, cfg.loop.controller, connect=None, duration_s=duration_s, run_root=run_root,
                      on_progress=on_progress)
    stats = tick_stats(Path(summary["log_dir"]) / "ticks.csv")
    return {"rate_hz": float(rate_hz), "outcome": summary["outcome"], "abort_reason": summary.get("abort_reason"),
            "overruns": summary["overruns"], "ticks": stats["ticks"],
            **{m: stats[m] for m in _METRICS + ("fresh_latency_ms",)}, "log_dir": summary["log_dir"]}


def bench_loop(cfg=None, rates: Sequence[float] = LOOP_RATES_HZ, *, duration_s: Optional[float] = None,
               quick: bool = False, traj_name: str = "lemniscate", run_root: Optional[str | Path] = None,
               on_progress: Optional[Callable[[str], None]] = None) -> dict:
    """Fly one real-time mission per rate and measure the loop; the JSON-ready result (module docstring).

    ``quick``: the first rate only, a hover of :data:`QUICK_DURATION_S` with the
    take-off, settle and return phases shortened (:data:`QUICK_MISSION`).
    ``run_root`` None: the flight logs go to a temporary directory that is removed
    (``log_dir`` then names a deleted directory).
    """
    from nrd.app.config import load_app_config
    from nrd.trajectories import make_trajectory

    cfg = cfg if cfg is not None else load_app_config(None)
    rates = [float(r) for r in rates] or list(LOOP_RATES_HZ)
    for r in rates:  # every rate is validated before the first flight
        dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, rate_hz=r))
    if quick:
        rates = rates[:1]
        traj_name = "hover"
        duration_s = duration_s if duration_s is not None else QUICK_DURATION_S
        cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, **QUICK_MISSION))
    traj = make_trajectory(traj_name)
    tmp = None
    if run_root is None:
        tmp = Path(tempfile.mkdtemp(prefix="nrd-bench-loop-"))
    root = Path(run_root) if run_root is not None else tmp
    try:
        rows = []
        for r in rates:
            if on_progress is not None:
                on_progress(f"bench loop: {r:g} Hz, {traj.name}, real time")
            rows.append(_run_rate(cfg, traj, r, duration_s, root, on_progress))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return {"traj": traj.name, "duration_s": duration_s if duration_s is not None else cfg.mission.default_duration_s,
            "quick": bool(quick), "rates": rows, "targets": check_targets(rows)}


def _fmt(stats: Optional[Mapping], key: str, digits: int) -> str:
    if not stats or stats.get(key) is None:
        return "-"
    return f"{stats[key]:.{digits}f}"


def format_loop(result: Mapping) -> str:
    """The human-readable table of :func:`bench_loop`'s result."""
    lines = [f"real-time loop over UDP 127.0.0.1 against sitl_mock: {result['traj']}, "
             f"{result['duration_s']:g} s tracking; statistics over the streaming phases",
             f"{'rate Hz':>8} | {'jitter ms med/p99/max':>22} | {'compute us med/p99/max':>24} | "
             f"{'latency ms med/p99/max':>23} | {'fresh-pose latency ms':>23} | {'overruns':>8} | outcome"]
    lines.append("-" * len(lines[-1]))
    for r in result["rates"]:
        j, c, la, fr = r["jitter_ms"], r["compute_us"], r["latency_ms"], r.get("fresh_latency_ms")
        outcome = r["outcome"] + (f" ({r['abort_reason']})" if r.get("abort_reason") else "")
        lines.append(f"{r['rate_hz']:>8g} | {_fmt(j, 'median', 3):>6} {_fmt(j, 'p99', 3):>7} {_fmt(j, 'max', 2):>7} | "
                     f"{_fmt(c, 'median', 0):>7} {_fmt(c, 'p99', 0):>7} {_fmt(c, 'max', 0):>8} | "
                     f"{_fmt(la, 'median', 2):>7} {_fmt(la, 'p99', 2):>7} {_fmt(la, 'max', 2):>7} | "
                     f"{_fmt(fr, 'median', 2):>7} {_fmt(fr, 'p99', 2):>7} {_fmt(fr, 'max', 2):>7} | "
                     f"{r['overruns']:>8d} | {outcome}")
    lines.append("targets:")
    for t in result["targets"]:
        if t["held"] is None:
            verdict = "not measured (rate not flown)"
        else:
            verdict = f"{'held' if t['held'] else 'MISSED'}: {t['measured']:.3f}"
        lines.append(f"  {t['metric'].replace('_ms', '')} {t['stat']} at {t['rate_hz']:g} Hz <= {t['limit']:g} ms: "
                     f"{verdict}")
    lines.append("latency = now - receive time of the pose each command was computed from (every command); "
                 "fresh-pose latency = the same for the first command after each new pose only")
    if any(t["metric"] == "latency_ms" and t["held"] is False for t in result["targets"]):
        lines.append("  (floor: the tick is not synchronised with the pose, which PX4 publishes on its 8 ms "
                     "estimator grid, so a pose waits up to one tick period before a command uses it and "
                     "stays in use until the next pose arrives)")
    return "\n".join(lines)
