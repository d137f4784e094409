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

Where each tick's time goes: the summary's per-stage breakdown (``stages_us``,
:mod:`nrd.daemon.stages`: receive, state, link, mission, guard, controller, send,
log, viewer, and the whole tick), and the ratios of :func:`tick_ratios`: the
tick's median compute minus the controller stage's median, against the linear NR
step's median measured in the same run (:func:`nrd.bench.controller.bench_controller`).
``stress``: the flights beside the CPU and fsync load of :mod:`nrd.bench.stress`;
``make_viewer``: with the live view on.

Targets (issue 5, on the 2-core reference machine, at 100 Hz):
jitter p99 <= 1 ms and latency p99 <= 2 ms (:data:`LOOP_TARGETS`); issue 17's
(:func:`targets_for`): overhead ratio <= 10, with nr-plus the whole tick's p99 <= 1 ms,
with the pose schedule latency p99 <= 1 ms (<= 2 ms under the stress load).  Shown
as held or missed with the measured number; never relaxed.  The latency has a floor the
compute time does not set: the tick is not synchronised with the pose, which PX4
publishes on its 8 ms estimator grid, so a pose waits 0..1 tick period (10 ms at
100 Hz) before a command uses it, and later ticks reuse it until the next pose.

JSON (:func:`bench_loop`): ``{"traj", "duration_s", "quick", "controller", "schedule",
"stress", "viewer", "linear_step_us", "rates": [row, ...], "targets": [target, ...]}``;
a row is ``{"rate_hz", "outcome", "abort_reason", "overruns", "ticks", "jitter_ms",
"compute_us", "latency_ms", "fresh_latency_ms", "stages_us", "ratios", "log_dir"}``
(each timing a ``{median, p99, max, n}`` dict or None); a target is ``{"rate_hz",
"metric", "stat", "limit", "measured", "held"}``.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import math
import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable, Iterable, Mapping, Optional, Sequence

from nrd.bench.stats import summarize

__all__ = ["LOOP_RATES_HZ", "LOOP_TARGETS", "tick_stats", "tick_ratios", "targets_for", "check_targets", "bench_loop",
           "format_stages", "format_loop"]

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


def targets_for(controller: Optional[str] = None, *, stressed: bool = False, schedule: Optional[str] = None):
    """The targets a run is held to: issue 5's (:data:`LOOP_TARGETS`), and issue 17's at 100 Hz: the tick's
    overhead ratio <= 10 (:func:`tick_ratios`); with nr-plus the whole tick's p99 <= 1 ms; with the pose
    schedule the latency p99 <= 1 ms (<= 2 ms under the stress load)."""
    out = list(LOOP_TARGETS)
    if schedule == "pose":
        out = [t for t in out if t[1] != "latency_ms"] + [(100.0, "latency_ms", "p99", 2.0 if stressed else 1.0)]
    out.append((100.0, "ratios", "overhead_ratio", 10.0))
    if controller == "nr-plus":
        out.append((100.0, "ratios", "tick_p99_us", 1000.0))
    return tuple(out)


def check_targets(rows: Sequence[Mapping], targets=None, *, controller: Optional[str] = None,
                  stressed: bool = False, schedule: Optional[str] = None) -> list[dict]:
    """Each target against the row of its rate: held iff measured <= limit; not measured -> held None.

    ``targets`` None: :func:`targets_for` the controller, load and schedule."""
    targets = targets_for(controller, stressed=stressed, schedule=schedule) if targets is None else targets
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


def _run_rate(cfg, traj, rate_hz: float, duration_s: Optional[float], run_root: Path, on_progress,
              make_viewer=None) -> dict:
    from nrd.app.runner import run_fly

    from nrd.controllers.registry import make_controller

    cfg_r = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, rate_hz=float(rate_hz)))
    viewer = make_viewer(traj) if make_viewer is not None else None
    controller = make_controller(cfg.loop.controller, cfg_r)
    in_flight = _time_linear_steps(controller)
    summary = run_fly(cfg_r, traj, controller, connect=None, duration_s=duration_s, run_root=run_root,
                      on_progress=on_progress, viewer=viewer)
    stats = tick_stats(Path(summary["log_dir"]) / "ticks.csv")
    return {"rate_hz": float(rate_hz), "outcome": summary["outcome"], "abort_reason": summary.get("abort_reason"),
            "overruns": summary["overruns"], "ticks": stats["ticks"],
            **{m: stats[m] for m in _METRICS + ("fresh_latency_ms",)},
            "stages_us": summary.get("tick_stages_us"),
            "linear_step_in_flight_us": summarize(in_flight) if in_flight else None, "log_dir": summary["log_dir"]}


def _time_linear_steps(controller) -> list:
    """With ``nr`` (the paper's linear predictor): the wall time (us) of each NR step inside the flight, the
    ticks' own conditions (caches, scheduling), beside the hot-loop figure of :mod:`nrd.bench.controller`."""
    flow = getattr(controller, "controller", None)
    if getattr(controller, "name", None) != "nr" or flow is None or not hasattr(flow, "step"):
        return []
    samples: list = []
    step, perf = flow.step, time.perf_counter

    def timed(*args, **kw):
        t0 = perf()
        out = step(*args, **kw)
        samples.append((perf() - t0) * 1e6)
        return out

    flow.step = timed
    return samples


def tick_ratios(row: Mapping, linear_step_us: Optional[float]) -> dict:
    """Issue 17's ratios of one flown rate: the tick's cost beside the controller's.

    ``overhead_us`` = median compute (tick start to setpoint written) - median controller stage (its whole
    ``track`` call); ``overhead_ratio`` = that / the linear NR step's median (``linear_step_us``, measured in
    the same run by :func:`nrd.bench.controller.bench_controller`); ``tick_p99_us``: the whole tick's p99
    (compute + link + log + viewer)."""
    stages = row.get("stages_us") or {}
    compute = (row.get("compute_us") or {}).get("median")
    ctl = (stages.get("controller") or {}).get("median")
    overhead = None if compute is None or ctl is None else round(compute - ctl, 2)
    ratio = None if overhead is None or not linear_step_us else round(overhead / linear_step_us, 2)
    return {"overhead_us": overhead, "linear_step_us": linear_step_us, "overhead_ratio": ratio,
            "controller_us": ctl, "tick_p99_us": (stages.get("tick") or {}).get("p99")}


def bench_loop(cfg=None, rates: Sequence[float] = LOOP_RATES_HZ, *, duration_s: Optional[float] = None,
               quick: bool = False, traj_name: str = "lemniscate", run_root: Optional[str | Path] = None,
               on_progress: Optional[Callable[[str], None]] = None, stress: Optional[Mapping] = None,
               make_viewer: Optional[Callable] = None, measure_step: bool = True) -> dict:
    """Fly one real-time mission per rate and measure the loop; the JSON-ready result (module docstring).

    ``quick``: the first rate only, a hover of :data:`QUICK_DURATION_S` with the
    take-off, settle and return phases shortened (:data:`QUICK_MISSION`).
    ``run_root`` None: the flight logs go to a temporary directory that is removed
    (``log_dir`` then names a deleted directory).  ``stress``: the keyword arguments of
    :func:`nrd.bench.stress.cpu_and_fsync_load`, run beside every flight (None: no load);
    ``make_viewer(traj)``: a live view per flight (its cost is the ``viewer`` stage).
    ``measure_step``: the linear NR step timed in this run too (:func:`tick_ratios`).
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
        load = contextlib.nullcontext(None)
        if stress is not None:
            from nrd.bench.stress import cpu_and_fsync_load

            load = cpu_and_fsync_load(**stress)
        with load as load_info:
            for r in rates:
                if on_progress is not None:
                    on_progress(f"bench loop: {r:g} Hz, {traj.name}, real time"
                                + (f", beside {load_info}" if load_info else ""))
                rows.append(_run_rate(cfg, traj, r, duration_s, root, on_progress, make_viewer))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    linear = None
    if measure_step:  # on the quiet machine, after the load is gone: the reference the ratio divides by
        from nrd.bench.controller import bench_controller

        linear = bench_controller(n_linear=20000, n_nonlinear=200)["linear_step_us"]["median"]
    for row in rows:
        row["ratios"] = tick_ratios(row, linear)
    return {"traj": traj.name, "duration_s": duration_s if duration_s is not None else cfg.mission.default_duration_s,
            "quick": bool(quick), "controller": cfg.loop.controller, "schedule": cfg.loop.schedule,
            "stress": load_info, "viewer": make_viewer is not None, "linear_step_us": linear, "rates": rows,
            "targets": check_targets(rows, controller=cfg.loop.controller, stressed=stress is not None,
                                     schedule=cfg.loop.schedule)}


def _fmt(stats: Optional[Mapping], key: str, digits: int) -> str:
    if not stats or stats.get(key) is None:
        return "-"
    return f"{stats[key]:.{digits}f}"


def format_stages(result: Mapping) -> list[str]:
    """The per-stage breakdown (median / p99 us, :mod:`nrd.daemon.stages`) and the ratios, one block per rate."""
    from nrd.daemon.stages import STAGES

    lines = []
    for r in result["rates"]:
        st = r.get("stages_us")
        if not st:
            continue
        lines.append(f"where a tick's time goes at {r['rate_hz']:g} Hz ({result.get('controller', '?')}, "
                     f"schedule {result.get('schedule', '?')}), us median / p99:")
        for name in STAGES + ("tick",):
            s = st.get(name) or {}
            note = " (between ticks)" if name in ("receive", "state") else ""
            lines.append(f"  {name:<10} {_fmt(s, 'median', 1):>8} {_fmt(s, 'p99', 1):>8}{note}")
        q = r.get("ratios") or {}
        if q.get("overhead_us") is not None:
            lin = q.get("linear_step_us")
            lines.append(f"  compute - controller = {q['overhead_us']:.1f} us"
                         + (f" = {q['overhead_ratio']:.1f}x the linear NR step ({lin:.2f} us, hot loop, same run)"
                            if q.get("overhead_ratio") is not None else ""))
            fl = r.get("linear_step_in_flight_us")
            if fl and fl.get("median"):
                lines.append(f"  the linear NR step inside this flight: {fl['median']:.1f} us median, so compute - "
                             f"controller = {q['overhead_us'] / fl['median']:.1f}x it")
    return lines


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
    lines += format_stages(result)
    lines.append("targets:")
    for t in result["targets"]:
        if t["held"] is None:
            verdict = "not measured (rate not flown)"
        else:
            verdict = f"{'held' if t['held'] else 'MISSED'}: {t['measured']:.3f}"
        if t["metric"] == "ratios":
            unit = " us" if t["stat"].endswith("_us") else "x"
            lines.append(f"  {t['stat']} at {t['rate_hz']:g} Hz <= {t['limit']:g}{unit}: {verdict}")
            continue
        lines.append(f"  {t['metric'].replace('_ms', '')} {t['stat']} at {t['rate_hz']:g} Hz <= {t['limit']:g} ms: "
                     f"{verdict}")
    lines.append("latency = now - receive time of the pose each command was computed from (every command); "
                 "fresh-pose latency = the same for the first command after each new pose only")
    if any(t["metric"] == "latency_ms" and t["held"] is False for t in result["targets"]):
        lines.append("  (floor: the tick is not synchronised with the pose, which PX4 publishes on its 8 ms "
                     "estimator grid, so a pose waits up to one tick period before a command uses it and "
                     "stays in use until the next pose arrives)")
    return "\n".join(lines)
