"""``nrd bench sim``: the lockstep real-time factor, and where the time goes.

One run = :func:`nrd.app.runner.run_sim` of a whole mission (wait for the
autopilot, take-off, settle, ``duration_s`` of tracking, return, land) on the
benchmark scenario ``realistic``.  Real-time factor

    RTF = simulated mission time / wall time

with the simulated time the daemon's clock span (``summary["sim_time_s"]``) and
the wall time around the whole :func:`run_sim` call (set-up and log included).
The result is the median over ``repeat`` runs (same seed: the same mission each
time).  Target (issue 17): RTF >= 25 (:data:`RTF_TARGET`).

Machines differ 2-5x for the same code, so the same run also times a fixed CPython workload
(:mod:`nrd.bench.reference_workload`, before and after the missions): ``reference_s`` (its median
here), ``machine_factor`` = its time on the reference machine / here (> 1: a faster machine than the
reference) and ``rtf_normalized`` = RTF / machine_factor, the figure the reference machine would give.

``profile=True`` also runs the mission once under :mod:`cProfile` and groups the
own time (``tottime``) of every function by the file it lives in
(:func:`categorize`): sitl_mock physics, sitl_mock PX4 controllers, the rest of
sitl_mock, the MAVLink codec (pymavlink and ``nrd.link.codec``), the rest of
nrd's link, the daemon (loop, mission, guard, vehicle state, controllers, log), the
controller core, shared math (``nrd.core.frames``, ``nrd.core.thrust_models``), numpy, and
the rest (Python's own library, asyncio).  cProfile's overhead inflates cheap,
frequently called functions, so shares are indicative, not exact.

JSON (:func:`bench_sim`): ``{"traj", "duration_s", "scenario", "seed", "repeat",
"runs": [{"wall_s", "sim_time_s", "rtf", "loop_rtf", "outcome"}], "rtf_median",
"reference_s", "machine_factor", "rtf_normalized", "target": {"metric", "limit", "measured", "held"}}`` plus ``"profile":
{"total_s", "categories": [{"name", "seconds", "share"}], "top_files": [...],
"top_functions": [...]}`` when profiled.
"""

from __future__ import annotations

import cProfile
import pstats
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Callable, Mapping, Optional

__all__ = ["RTF_TARGET", "QUICK", "categorize", "rtf_target", "profile_breakdown", "bench_sim", "format_sim", "CATEGORIES"]

#: issue 17 (issue 5 asked 20x): a 30 s mission at least 25x faster than real time
RTF_TARGET = 25.0

#: --quick: one mission with 5 s of tracking (CI)
QUICK = {"duration_s": 5.0, "repeat": 1}

#: (category, path fragments in file order of precedence)
CATEGORIES = (
    ("sitl_mock physics", ("sitl_mock/physics.py", "sitl_mock/wind.py", "sitl_mock/battery.py",
                           "sitl_mock/vehicle.py")),
    ("sitl_mock PX4 controllers", ("sitl_mock/px4/",)),
    ("sitl_mock other (estimator, commander, streams, telemetry)", ("sitl_mock/",)),
    ("MAVLink codec (pymavlink, nrd.link.codec)", ("pymavlink/", "nrd/link/codec.py")),
    ("nrd link (session, impairments, memory link)", ("nrd/link/",)),
    ("controller core (nrd.control, trajectories)", ("nrd/control/", "nrd/trajectories/")),
    ("shared math (nrd.core.frames, nrd.core.thrust_models)", ("nrd/core/frames.py", "nrd/core/thrust_models.py")),
    ("nrd daemon (loop, mission, guard, state, controllers, log)", ("nrd/",)),
    ("numpy", ("numpy/",)),
)
OTHER = "python (asyncio, stdlib, builtins)"


def categorize(filename: str) -> str:
    """The category of a profiled function's file (first match in :data:`CATEGORIES`, else :data:`OTHER`)."""
    f = filename.replace("\\", "/")
    for name, fragments in CATEGORIES:
        if any(frag in f for frag in fragments):
            return name
    return OTHER


def rtf_target(measured: Optional[float], limit: float = RTF_TARGET) -> dict:
    """{"metric", "limit", "measured", "held"}: held iff measured >= limit (None when nothing was measured)."""
    return {"metric": "rtf", "limit": limit, "measured": measured,
            "held": None if measured is None else bool(measured >= limit)}


def profile_breakdown(stats: pstats.Stats, top: int = 12) -> dict:
    """Own time grouped by :func:`categorize`, by file and by function, largest first."""
    by_cat: dict[str, float] = {}
    by_file: dict[str, float] = {}
    funcs = []
    for (filename, line, func), (_cc, _nc, tottime, _ct, _callers) in stats.stats.items():
        cat = categorize(filename)
        by_cat[cat] = by_cat.get(cat, 0.0) + tottime
        short = _short(filename)
        by_file[short] = by_file.get(short, 0.0) + tottime
        funcs.append((tottime, f"{short}:{line}({func})"))
    total = sum(by_cat.values()) or 1.0
    cats = [{"name": k, "seconds": round(v, 3), "share": round(v / total, 4)}
            for k, v in sorted(by_cat.items(), key=lambda kv: -kv[1])]
    files = [{"name": k, "seconds": round(v, 3), "share": round(v / total, 4)}
             for k, v in sorted(by_file.items(), key=lambda kv: -kv[1])[:top]]
    funcs.sort(reverse=True)
    fns = [{"name": n, "seconds": round(t, 3), "share": round(t / total, 4)} for t, n in funcs[:top]]
    return {"total_s": round(total, 3), "categories": cats, "top_files": files, "top_functions": fns}


_REPO_ROOT = str(Path(__file__).resolve().parents[2]).replace("\\", "/") + "/"


def _short(filename: str) -> str:
    if filename == "~":  # cProfile's name for built-in functions
        return "(built-in functions)"
    f = filename.replace("\\", "/")
    for root in ("site-packages/", _REPO_ROOT, "lib/python3"):
        if root in f:
            f = f.split(root, 1)[1]
            break
    for pkg in ("sitl_mock/", "nrd/", "pymavlink/", "numpy/"):
        i = f.find(pkg)
        if i > 0:
            return f[i:]
    return f


def _one_run(cfg, traj, duration_s, scenario, seed, run_root) -> dict:
    from nrd.app.runner import run_sim

    t0 = time.perf_counter()
    s = run_sim(cfg, traj, cfg.loop.controller, scenario=scenario, duration_s=duration_s, seed=seed,
                run_root=run_root)
    wall = time.perf_counter() - t0
    return {"wall_s": round(wall, 3), "sim_time_s": s["sim_time_s"], "rtf": round(s["sim_time_s"] / wall, 2),
            "loop_rtf": s["realtime_factor"], "outcome": s["outcome"]}


def bench_sim(cfg=None, *, traj_name: str = "lemniscate", duration_s: float = 30.0, repeat: int = 3,
              scenario: Optional[str] = "realistic", seed: int = 1, profile: bool = False,
              run_root: Optional[str | Path] = None, on_progress: Optional[Callable[[str], None]] = None) -> dict:
    """Median lockstep RTF over ``repeat`` whole missions (+ a cProfile breakdown); module docstring."""
    from nrd.app.config import load_app_config
    from nrd.trajectories import make_trajectory

    if repeat < 1:
        raise ValueError(f"repeat must be >= 1, got {repeat}")
    from sitl_mock.scenarios import load_scenarios

    cfg = cfg if cfg is not None else load_app_config(None)
    traj = make_trajectory(traj_name)
    load_scenarios(scenario)  # a bad scenario is an error before the first run
    tmp = Path(tempfile.mkdtemp(prefix="nrd-bench-sim-")) if run_root is None else None
    root = Path(run_root) if run_root is not None else tmp
    from nrd.bench.reference_workload import REFERENCE_S_2026_12_18, time_reference

    ref_times = [time_reference()]
    try:
        runs = []
        for i in range(repeat):
            if on_progress is not None:
                on_progress(f"bench sim: run {i + 1}/{repeat}, {traj.name}, {duration_s:g} s tracking")
            runs.append(_one_run(cfg, traj, duration_s, scenario, seed, root))
        prof = None
        if profile:
            if on_progress is not None:
                on_progress("bench sim: profiling one more run")
            pr = cProfile.Profile()
            pr.enable()
            try:
                _one_run(cfg, traj, duration_s, scenario, seed, root)
            finally:
                pr.disable()
            prof = profile_breakdown(pstats.Stats(pr))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    ref_times.append(time_reference())
    ref_s = statistics.median(ref_times)
    factor = REFERENCE_S_2026_12_18 / ref_s
    med = round(statistics.median(r["rtf"] for r in runs), 2)
    out = {"traj": traj.name, "duration_s": duration_s, "scenario": scenario, "seed": seed, "repeat": repeat,
           "runs": runs, "rtf_median": med, "reference_s": round(ref_s, 4), "machine_factor": round(factor, 3),
           "rtf_normalized": round(med / factor, 2), "target": rtf_target(med)}
    if prof is not None:
        out["profile"] = prof
    return out


def format_sim(result: Mapping) -> str:
    """The human-readable report of :func:`bench_sim`'s result."""
    lines = [f"lockstep mission: {result['traj']}, {result['duration_s']:g} s tracking, scenario "
             f"{result['scenario'] or 'nominal'}, seed {result['seed']}"]
    for i, r in enumerate(result["runs"], 1):
        lines.append(f"  run {i}: {r['sim_time_s']:.1f} s simulated in {r['wall_s']:.2f} s wall -> RTF {r['rtf']:.1f}x "
                     f"(control loop alone {r['loop_rtf']}x), {r['outcome']}")
    t = result["target"]
    lines.append(f"real-time factor (median of {result['repeat']}): {result['rtf_median']:.1f}x; target >= "
                 f"{t['limit']:g}x: {'held' if t['held'] else 'MISSED'}")
    if result.get("reference_s") is not None:
        lines.append(f"this machine: the fixed reference workload in {1000 * result['reference_s']:.1f} ms, "
                     f"{result['machine_factor']:.2f}x the reference machine's speed; RTF on the reference "
                     f"machine: {result['rtf_normalized']:.1f}x")
    prof = result.get("profile")
    if prof:
        lines.append(f"where the time goes (cProfile own time, {prof['total_s']:.2f} s profiled):")
        for c in prof["categories"]:
            lines.append(f"  {100 * c['share']:5.1f} %  {c['seconds']:7.3f} s  {c['name']}")
        lines.append("top files:")
        for c in prof["top_files"]:
            lines.append(f"  {100 * c['share']:5.1f} %  {c['name']}")
        lines.append("top functions:")
        for c in prof["top_functions"]:
            lines.append(f"  {100 * c['share']:5.1f} %  {c['name']}")
    return "\n".join(lines)
