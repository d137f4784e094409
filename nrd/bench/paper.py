"""``nrd bench paper``: the paper's tracking table, flown in lockstep against sitl_mock.

Rows: the five trajectories of the Newton-Raphson flow paper at its periods
(circles 3.14 s, lemniscates 6.28 s) and its two fast lemniscates (vertical tall
and short at 3.14 s) -- the "Results to beat" table of
NR_FLOW.md (project notes).  Each row is flown with ``nr``, ``px4``
(position setpoints only, the paper's baseline) and ``px4-ff`` (plus velocity
and acceleration feed-forward) by :func:`nrd.app.runner.run_sim` on the
``x500v2_paper`` vehicle in one scenario (default ``realistic``).

Fairness rules, the same for every run:

* one parameter set (the app config, default ``configs/sim.yaml``), no per-row tuning;
* the same seed, mission and RMSE window: the summary's ``rmse_m``, the 3D
  position RMSE sqrt(mean |p - r|^2) over the tracking phase after the
  ``mission.transient_s`` transient (5 s in the full run);
* the guard's ``max_tracking_error_m`` raised from 1.0 m to 3.0 m for all
  runs, because PX4's position-only baseline lags ~1.2 m on the 3.14 s
  horizontal circle and would otherwise be aborted instead of measured;
* the mission's trajectory acceptance limits (``vehicle.max_*``, checked by the
  preflight) widened to PX4's own multicopter limits for all runs: tilt 45 deg
  (MPC_TILTMAX_AIR), acceleration g tan 45 deg = 9.81 m/s^2 (what that tilt
  allows horizontally), body rate 220 deg/s = 3.84 rad/s (MC_ROLLRATE_MAX /
  MC_PITCHRATE_MAX).  The defaults (5 m/s^2, 35 deg, 0.8 rad/s) refuse the
  paper's fast 3.14 s lemniscates.  The controllers' own limits are untouched
  (NR keeps its 0.8 rad/s rate barrier and 0.5..27 N thrust, so it saturates
  where a reference needs more).  A row the preflight still refuses is
  reported as refused, with the reason, and not flown.

Target (the paper's central claim): ``nr`` RMSE <= 0.5 x ``px4`` RMSE on every
row.  The paper's hardware numbers are printed beside ours for reference only.
Runs are independent and deterministic given the seed, so they run in a
process pool.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence

from nrd.bench.matrix import run_cells
from nrd.controllers.registry import CONTROLLER_NAMES
from nrd.core.frames import GRAVITY_MPS2

__all__ = [
    "PaperRow", "PAPER_ROWS", "QUICK_ROW_KEYS", "CONTROLLERS", "TARGET_RATIO", "GUARD_MAX_TRACKING_ERROR_M",
    "BenchSettings", "make_settings", "bench_config", "ratio_and_target", "run_paper_bench", "write_outputs",
    "render_table", "render_notes", "render_docs", "plot_name", "read_track",
]

#: controllers of every row, in table order: every registered one (nrd.controllers.registry) but
#: ``nr-variants``, whose runs are ``nrd bench variants``'s one-variant labels
CONTROLLERS = tuple(n for n in CONTROLLER_NAMES if n != "nr-variants")
#: the paper's claim: NR RMSE at most this fraction of the position-only PX4 baseline's
TARGET_RATIO = 0.5
#: guard bound for every benchmark run (default 1.0 m aborts px4 on the 3.14 s horizontal circle)
GUARD_MAX_TRACKING_ERROR_M = 3.0
#: trajectory acceptance limits for every benchmark run: PX4 defaults MPC_TILTMAX_AIR 45 deg,
#: g tan(45 deg) horizontal acceleration, MC_ROLLRATE_MAX / MC_PITCHRATE_MAX 220 deg/s
ACCEPT_MAX_TILT_DEG = 45.0
ACCEPT_MAX_ACC_MPS2 = round(GRAVITY_MPS2 * math.tan(math.radians(ACCEPT_MAX_TILT_DEG)), 4)
ACCEPT_MAX_RATE_RADPS = round(math.radians(220.0), 4)
#: the vehicle every row flies (the paper's Holybro x500 v2)
VEHICLE = "x500v2_paper"


@dataclasses.dataclass(frozen=True)
class PaperRow:
    """One row of the paper's table: trajectory, period and the hardware RMSEs (m)."""

    traj: str
    period_s: float
    label: str
    paper_nr_m: float
    paper_px4_m: float

    @property
    def key(self) -> str:
        return f"{self.traj}_{self.period_s:.2f}"


#: NR_FLOW.md "Results to beat (hardware, RMSE in m)"
PAPER_ROWS: tuple[PaperRow, ...] = (
    PaperRow("circle_vertical", 3.14, "vertical circle", 0.051, 0.266),
    PaperRow("circle_horizontal", 3.14, "horizontal circle", 0.168, 0.611),
    PaperRow("lemniscate_horizontal", 6.28, "horizontal lemniscate", 0.155, 0.188),
    PaperRow("lemniscate_vertical_short", 6.28, "vertical short lemniscate", 0.045, 0.148),
    PaperRow("lemniscate_vertical_tall", 6.28, "vertical tall lemniscate", 0.097, 0.225),
    PaperRow("lemniscate_vertical_tall", 3.14, "fast vertical tall lemniscate", 0.105, 0.272),
    PaperRow("lemniscate_vertical_short", 3.14, "fast vertical short lemniscate", 0.127, 0.287),
)
#: ``--quick``: one horizontal and one vertical row (the sensitivity sweep's two)
QUICK_ROW_KEYS = ("circle_horizontal_3.14", "lemniscate_vertical_tall_6.28")
FULL_DURATION_S, FULL_TRANSIENT_S = 20.0, 5.0
QUICK_DURATION_S, QUICK_TRANSIENT_S = 8.0, 3.0


@dataclasses.dataclass(frozen=True)
class BenchSettings:
    """Everything that defines a benchmark run (recorded in results.json)."""

    rows: tuple[PaperRow, ...]
    controllers: tuple[str, ...]
    duration_s: float
    transient_s: float
    seed: int
    scenario: str
    vehicle: str
    config_path: Optional[str]
    quick: bool


def make_settings(*, quick: bool = False, seed: int = 1, scenario: str = "realistic",
                  config_path: Optional[str] = None) -> BenchSettings:
    """The full paper table (20 s tracking, 5 s transient) or the ``--quick`` subset (8 s, 3 s)."""
    if quick:
        rows = tuple(r for r in PAPER_ROWS if r.key in QUICK_ROW_KEYS)
        duration, transient = QUICK_DURATION_S, QUICK_TRANSIENT_S
    else:
        rows, duration, transient = PAPER_ROWS, FULL_DURATION_S, FULL_TRANSIENT_S
    return BenchSettings(rows, CONTROLLERS, duration, transient, int(seed), scenario, VEHICLE, config_path, quick)


def bench_config(cfg, transient_s: float):
    """``cfg`` with the benchmark's overrides, the same for every run.

    Guard tracking bound 3.0 m; the RMSE transient; the trajectory acceptance
    limits widened to at least PX4's (tilt 45 deg, 9.81 m/s^2, 3.84 rad/s; a
    config that already allows more keeps its values).  Controller untouched.
    """
    v = cfg.vehicle
    return dataclasses.replace(
        cfg,
        vehicle=dataclasses.replace(v, max_tilt_deg=max(v.max_tilt_deg, ACCEPT_MAX_TILT_DEG),
                                    max_acc_mps2=max(v.max_acc_mps2, ACCEPT_MAX_ACC_MPS2),
                                    max_rate_radps=max(v.max_rate_radps, ACCEPT_MAX_RATE_RADPS)),
        guard=dataclasses.replace(cfg.guard, max_tracking_error_m=GUARD_MAX_TRACKING_ERROR_M),
        mission=dataclasses.replace(cfg.mission, transient_s=float(transient_s)),
    )


def ratio_and_target(nr_m: Optional[float], px4_m: Optional[float], *, nr_ok: bool = True, px4_ok: bool = True,
                     target: float = TARGET_RATIO) -> tuple[Optional[float], Optional[bool]]:
    """(nr / px4, nr <= target * px4).

    The ratio is None when either RMSE is missing or px4's is not positive.  The
    target is None (undecided) without both numbers, False when the nr run did
    not complete (an aborted nr run never meets it), None when only the px4 run
    failed (no baseline to compare against).
    """
    if nr_m is None or px4_m is None or not (math.isfinite(nr_m) and math.isfinite(px4_m)) or px4_m <= 0.0:
        return None, (False if not nr_ok else None)
    ratio = nr_m / px4_m
    if not nr_ok:
        return ratio, False
    if not px4_ok:
        return ratio, None
    return ratio, bool(nr_m <= target * px4_m)


# ----------------------------------------------------------------------------------------------- runs


_SUMMARY_KEYS = ("rmse_m", "rmse_axes_m", "transient_s", "duration_s", "max_abs_rate_rad_s", "cbf_active_fraction",
                 "outcome", "abort_reason", "landed", "disarmed", "overruns", "compute_us", "sim_time_s",
                 "realtime_factor", "warnings")
_TRACK_COLS = ("t_s", "px", "py", "pz", "rx", "ry", "rz")


def read_track(ticks_csv: str | Path) -> dict[str, list[float]]:
    """The tracking phase of a ``ticks.csv``: {t (s since the first track tick), px..pz, rx..rz} lists."""
    out: dict[str, list[float]] = {k: [] for k in ("t", "px", "py", "pz", "rx", "ry", "rz")}
    with open(ticks_csv, newline="") as fh:
        reader = csv.DictReader(fh)
        for rec in reader:
            if rec["phase"] != "track":
                continue
            vals = [float(rec[c]) for c in _TRACK_COLS]
            if not all(math.isfinite(v) for v in vals):
                continue
            out["t"].append(vals[0])
            for k, v in zip(("px", "py", "pz", "rx", "ry", "rz"), vals[1:]):
                out[k].append(v)
    if out["t"]:
        t0 = out["t"][0]
        out["t"] = [round(t - t0, 6) for t in out["t"]]
    return out


def _run_one(job: Mapping[str, Any]) -> dict:
    """Worker: fly one (row, controller) with :func:`nrd.app.runner.run_sim`; summary subset and the track."""
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    cfg = bench_config(load_app_config(job["config_path"]), job["transient_s"])
    traj = make_trajectory(job["traj"], period_s=job["period_s"])
    t0 = time.perf_counter()
    summary = run_sim(cfg, traj, job["controller"], vehicle=job["vehicle"], scenario=job["scenario"],
                      duration_s=job["duration_s"], seed=job["seed"], run_root=job["run_root"])
    wall = time.perf_counter() - t0
    run = {k: summary.get(k) for k in _SUMMARY_KEYS}
    run["guard_events"] = len(summary.get("guard_events") or [])
    run["wall_s"] = round(wall, 3)
    run["log_dir"] = summary.get("log_dir")
    track = read_track(Path(summary["log_dir"]) / "ticks.csv")
    return {"index": job["index"], "run": run, "track": track}


def _jobs(settings: BenchSettings, run_root: str) -> list[dict]:
    jobs = []
    for row in settings.rows:
        for c in settings.controllers:
            jobs.append({"index": len(jobs), "row": row.key, "traj": row.traj, "period_s": row.period_s,
                         "controller": c, "config_path": settings.config_path, "transient_s": settings.transient_s,
                         "duration_s": settings.duration_s, "seed": settings.seed, "scenario": settings.scenario,
                         "vehicle": settings.vehicle, "run_root": run_root})
    return jobs


def _plain(obj: Any) -> Any:
    """A config dataclass tree as JSON-able dicts/lists (mappingproxy and tuples included)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return str(obj)


def prepare_log_root(log_root: Optional[str | Path], prefix: str) -> tuple[str, Optional[str]]:
    """(directory for the flight logs, the temporary directory to remove afterwards or None)."""
    if log_root is None:
        tmp = tempfile.mkdtemp(prefix=prefix)
        return tmp, tmp
    Path(log_root).mkdir(parents=True, exist_ok=True)
    return str(log_root), None


def plot_name(row: PaperRow) -> str:
    """``<traj>_<period>.png``, e.g. ``circle_horizontal_3.14.png``."""
    return f"{row.key}.png"


def run_paper_bench(settings: BenchSettings, out_dir: str | Path, *, workers: Optional[int] = None,
                    log_root: Optional[str | Path] = None, command: str = "",
                    on_progress: Optional[Callable[[str], None]] = None) -> dict:
    """Fly every (row, controller), write results.json, table.md and the PNGs to ``out_dir``; the results.

    Flight logs go to ``log_root`` (kept) or to a temporary directory removed
    once the plots are drawn.  Config, scenario and trajectories are checked
    before any run starts (a bad one raises ConfigError / ValueError).
    """
    from nrd.app.config import load_app_config
    from nrd.flight.preflight import PreflightError, preflight
    from nrd.trajectories import make_trajectory
    from sitl_mock.scenarios import load_scenarios
    from sitl_mock.vehicle import load_vehicle

    cfg = bench_config(load_app_config(settings.config_path), settings.transient_s)
    load_scenarios(settings.scenario)
    load_vehicle(settings.vehicle)
    refused: dict[str, str] = {}
    for row in settings.rows:
        try:
            preflight(cfg, make_trajectory(row.traj, period_s=row.period_s), settings.duration_s)
        except PreflightError as exc:
            refused[row.key] = str(exc)
            if on_progress is not None:
                on_progress(f"{row.traj} {row.period_s:.2f} s: not flown, " + " ".join(str(exc).split()))
    workers = int(workers or os.cpu_count() or 1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    root, tmp = prepare_log_root(log_root, "nrd-bench-paper-")
    jobs = [j for j in _jobs(settings, root) if j["row"] not in refused]
    for i, j in enumerate(jobs):
        j["index"] = i
    t_start = time.perf_counter()
    done: dict[int, dict] = {}
    try:
        def record(_count: int, _i: int, res: dict) -> None:
            done[res["index"]] = res
            if on_progress is not None:
                j, r = jobs[res["index"]], res["run"]
                rmse = "-" if r["rmse_m"] is None else f"{r['rmse_m']:.3f} m"
                on_progress(f"[{len(done)}/{len(jobs)}] {j['traj']} {j['period_s']:.2f} s {j['controller']}: "
                            f"RMSE {rmse}, {r['outcome']} ({r['wall_s']:.1f} s)")

        run_cells(jobs, _run_one, workers=1 if len(jobs) <= 1 else workers, on_done=record, in_order=True)
        wall = time.perf_counter() - t_start
        results = _assemble(settings, jobs, done, cfg, wall, workers, command, refused, kept_logs=tmp is None)
        write_outputs(results, {i: done[i]["track"] for i in done}, out)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return results


def _assemble(settings: BenchSettings, jobs: list[dict], done: dict[int, dict], cfg, wall_s: float, workers: int,
              command: str, refused: Mapping[str, str], *, kept_logs: bool) -> dict:
    from nrd import __version__

    rows = []
    for row in settings.rows:
        runs = {}
        for j in jobs:
            if j["row"] == row.key:
                r = dict(done[j["index"]]["run"])
                if not kept_logs:
                    r["log_dir"] = None
                r["track_index"] = j["index"]
                runs[j["controller"]] = r
        nr, px4 = runs.get("nr", {}), runs.get("px4", {})
        ratio, holds = ratio_and_target(nr.get("rmse_m"), px4.get("rmse_m"),
                                        nr_ok=nr.get("outcome") == "completed",
                                        px4_ok=px4.get("outcome") == "completed")
        rows.append({"key": row.key, "traj": row.traj, "period_s": row.period_s, "label": row.label,
                     "paper": {"nr_m": row.paper_nr_m, "px4_m": row.paper_px4_m,
                               "ratio": round(row.paper_nr_m / row.paper_px4_m, 4)},
                     "runs": runs, "refused": refused.get(row.key),
                     "nr_px4_ratio": None if ratio is None else round(ratio, 4),
                     "target_holds": holds, "plot": None if row.key in refused else plot_name(row)})
    n_hold = sum(1 for r in rows if r["target_holds"] is True)
    return {
        "benchmark": "nrd bench paper",
        "nrd_version": __version__,
        "command": command,
        "quick": settings.quick,
        "settings": {
            "vehicle": settings.vehicle, "scenario": settings.scenario, "seed": settings.seed,
            "duration_s": settings.duration_s, "transient_s": settings.transient_s,
            "controllers": list(settings.controllers), "config_path": settings.config_path or "configs/sim.yaml",
            "guard_max_tracking_error_m": GUARD_MAX_TRACKING_ERROR_M,
            "accept_limits": {"max_tilt_deg": cfg.vehicle.max_tilt_deg, "max_acc_mps2": cfg.vehicle.max_acc_mps2,
                              "max_rate_radps": cfg.vehicle.max_rate_radps,
                              "source": "PX4 MPC_TILTMAX_AIR 45 deg, g tan 45 deg, MC_ROLLRATE_MAX 220 deg/s"},
            "rmse": ("3D position RMSE sqrt(mean |p - r|^2) over the tracking phase after the transient "
                     "(the run summary's rmse_m)"),
            "target": f"nr RMSE <= {TARGET_RATIO:g} x px4 RMSE on every row",
            "workers": workers,
        },
        "paper_hardware": [{"traj": r.traj, "period_s": r.period_s, "label": r.label, "nr_m": r.paper_nr_m,
                            "px4_m": r.paper_px4_m} for r in PAPER_ROWS],
        "rows": rows,
        "targets": {"nr_le_half_px4": {"holds": n_hold, "rows": len(rows),
                                       "all_hold": n_hold == len(rows),
                                       "missed": [r["key"] for r in rows if r["target_holds"] is not True]}},
        "all_completed": all(run["outcome"] == "completed" for r in rows for run in r["runs"].values()),
        "wall_time_s": round(wall_s, 2),
        "config": _plain(cfg),
    }


def write_outputs(results: dict, tracks: Mapping[int, Mapping[str, Sequence[float]]], out_dir: str | Path) -> None:
    """results.json, table.md and one PNG per row (:func:`nrd.bench.plots.plot_row`) into ``out_dir``."""
    from nrd.bench.plots import plot_row

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for row in results["rows"]:
        if row["plot"] is None:
            continue
        row_tracks = {c: tracks[run["track_index"]] for c, run in row["runs"].items()
                      if run.get("track_index") in tracks}
        plot_row(row, row_tracks, out / row["plot"], transient_s=results["settings"]["transient_s"])
    (out / "results.json").write_text(json.dumps(results, indent=1, allow_nan=False) + "\n")
    (out / "table.md").write_text(render_table(results) + "\n" + render_notes(results) + "\n")


# ----------------------------------------------------------------------------------------------- text


def _m(v: Optional[float]) -> str:
    return "-" if v is None else f"{v:.3f}"


def _cell(run: Optional[Mapping]) -> str:
    if not run:
        return "-"
    s = _m(run.get("rmse_m"))
    if run.get("outcome") != "completed":
        s += f" ({run.get('outcome')}: {run.get('abort_reason')})"
    return s


def _verdict(row: Mapping) -> str:
    if row.get("refused"):
        return "n/a (refused)"
    h = row["target_holds"]
    return "yes" if h is True else ("no" if h is False else "n/a")


def render_table(results: Mapping) -> str:
    """The Markdown table in the paper's layout, one line per row."""
    c = results["settings"]["controllers"]
    head = (["trajectory", "period s"] + [f"{x} RMSE m" for x in c] +
            ["nr/px4", "paper NR", "paper PX4", f"nr <= {TARGET_RATIO:g} px4?"])
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * len(head)) + "|"]
    for row in results["rows"]:
        ratio = "-" if row["nr_px4_ratio"] is None else f"{row['nr_px4_ratio']:.2f}"
        runs = [("refused" if row.get("refused") else _cell(row["runs"].get(x))) for x in c]
        cells = ([row["label"], f"{row['period_s']:.2f}"] + runs +
                 [ratio, _m(row["paper"]["nr_m"]), _m(row["paper"]["px4_m"]), _verdict(row)])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render_notes(results: Mapping) -> str:
    """The conditions under the table (a Markdown bullet list): window, vehicle, overrides, targets."""
    s = results["settings"]
    t = results["targets"]["nr_le_half_px4"]
    a = s["accept_limits"]
    lines = [
        "",
        f"- RMSE: 3D position RMSE sqrt(mean \\|p - r\\|^2) over {s['duration_s']:g} s of tracking after a "
        f"{s['transient_s']:g} s transient (the run summary's `rmse_m`); lockstep sitl_mock, vehicle "
        f"`{s['vehicle']}`, scenario `{s['scenario']}`, seed {s['seed']} for every run; one parameter set "
        f"(`{s['config_path']}`) for every row, no per-trajectory tuning.",
        f"- Guard `max_tracking_error_m` raised from 1.0 m to {s['guard_max_tracking_error_m']:g} m for every run "
        "(the default aborts PX4's position-only baseline on the horizontal circle instead of measuring it).",
        f"- Trajectory acceptance limits (preflight, `vehicle.max_*`) at least PX4's for every run: tilt "
        f"{a['max_tilt_deg']:g} deg, acceleration {a['max_acc_mps2']:.2f} m/s^2, body rate {a['max_rate_radps']:.2f} "
        "rad/s (MPC_TILTMAX_AIR, g tan 45 deg, MC_ROLLRATE_MAX), as the shipped configs have them.  "
        "Controller limits unchanged: NR keeps its 0.8 rad/s rate barrier and 27 N thrust cap, so on the fast "
        "lemniscates (3.1 rad/s needed) it saturates.",
        "- px4 = PX4 position setpoints only (the paper's baseline); px4-ff = plus velocity and acceleration "
        "feed-forward.  Paper columns: the paper's hardware RMSE, for reference, not a target for the mock.",
        f"- Target nr <= {TARGET_RATIO:g} x px4 holds on {t['holds']} of {t['rows']} rows.",
    ]
    for row in results["rows"]:
        if row.get("refused"):
            lines.append(f"- {row['label']} ({row['period_s']:.2f} s) refused by the preflight, not flown: "
                         + " ".join(row["refused"].split()))
    if results.get("quick"):
        lines.append("- QUICK run (reduced rows and duration): not the benchmark's numbers.")
    return "\n".join(lines)


def _row_line(r: Mapping) -> str:
    nr, px4, ff = (r["runs"].get(c, {}) for c in ("nr", "px4", "px4-ff"))
    if r.get("refused"):
        return f"- {r['label']} ({r['period_s']:.2f} s): not flown, refused by the preflight: " + \
            " ".join(r["refused"].split())
    ratio = "-" if r["nr_px4_ratio"] is None else f"{r['nr_px4_ratio']:.2f}"
    text = (f"- {r['label']} ({r['period_s']:.2f} s): nr {_m(nr.get('rmse_m'))} m vs px4 {_m(px4.get('rmse_m'))} m, "
            f"ratio {ratio} (target <= {TARGET_RATIO:g}); px4-ff {_m(ff.get('rmse_m'))} m; paper "
            f"{r['paper']['nr_m']:.3f} vs {r['paper']['px4_m']:.3f} m, ratio {r['paper']['ratio']:.2f}")
    bad = [f"{c} {run.get('outcome')} ({run.get('abort_reason')})" for c, run in r["runs"].items()
           if run.get("outcome") != "completed"]
    if bad:
        text += "; " + ", ".join(bad)
    if nr.get("max_abs_rate_rad_s") is not None:
        text += (f"; nr max rate {nr['max_abs_rate_rad_s']:.2f} rad/s, rate barrier active "
                 f"{100 * (nr.get('cbf_active_fraction') or 0):.0f} % of ticks")
    for w in nr.get("warnings") or ():
        text += "; preflight warning: " + " ".join(str(w).split())
    return text


def render_docs(results: Mapping, docs_path: str | Path, out_dir: str | Path, command: Optional[str] = None) -> str:
    """``docs/benchmarks.md``: the table, targets with the measured numbers, plots, how to regenerate.

    Plot links are relative to ``docs_path``'s directory.  ``command`` is the
    regenerating command shown (default ``nrd bench paper --out OUT --write-docs DOCS``).
    """
    s = results["settings"]
    rel = Path(os.path.relpath(Path(out_dir).resolve(), Path(docs_path).resolve().parent))
    t = results["targets"]["nr_le_half_px4"]
    flown = sum(len(r["runs"]) for r in results["rows"])
    holds = [r for r in results["rows"] if r["target_holds"] is True]
    missed = [r for r in results["rows"] if r["target_holds"] is not True]
    out = [
        "# Benchmarks: the paper's tracking table",
        "",
        "Generated by `nrd bench paper`; do not edit by hand.  To regenerate this file, the plots, "
        f"`{Path(out_dir).as_posix()}/results.json` (every number, the config used) and "
        f"`{Path(out_dir).as_posix()}/table.md`, run from the repository root:",
        "",
        "```sh",
        command or f"nrd bench paper --out {Path(out_dir).as_posix()} --write-docs {Path(docs_path).as_posix()}",
        "```",
        "",
        "(`nrd bench paper --quick` is the CI-sized version: two rows, 8 s of tracking, 3 s transient.)",
        "",
        "The paper's five trajectories at its periods and its two fast lemniscates, each flown in lockstep "
        f"against sitl_mock on the `{s['vehicle']}` vehicle (airframe data, never tuned toward a result) in the "
        f"`{s['scenario']}` scenario (`configs/scenarios/realistic.yaml`: 2 mm / 0.2 deg pose noise, 5 ms "
        "estimator delay, 10-20 ms link latency, 0.5 m/s wind with 0.3 m/s gusts) with `nr` (the paper's "
        "Newton-Raphson flow controller, exactly), `nr-plus` (the same flow with the variants beyond the paper, "
        "`nr_plus` in the config; see \"Beyond the paper\" below), `px4` (PX4 position setpoints only, the "
        "paper's baseline) and `px4-ff` (PX4 with velocity and acceleration feed-forward, the strongest fair "
        "baseline).  RMSE in m of the received pose against the reference at the time that pose describes.",
        "",
        render_table(results),
        render_notes(results),
        "",
        f"This run: {flown} flights, {results['wall_time_s']:.0f} s wall time with {s['workers']} worker "
        f"processes; nrd {results['nrd_version']}.",
        "",
        "## Targets",
        "",
        f"The paper's central claim, `nr` RMSE at most {TARGET_RATIO:g} x `px4` (position only) on every row: "
        f"holds on {t['holds']} of {t['rows']} rows"
        + ("." if t["all_hold"] else ", so it does not hold on every row."),
        "",
    ]
    if holds:
        out += ["Holds:", ""] + [_row_line(r) for r in holds] + [""]
    if missed:
        out += ["Does not hold (measured numbers, nothing tuned away):", ""] + [_row_line(r) for r in missed] + [""]
    out += ["## Plots", "",
            "Left: flown vs reference paths in the trajectory's plane (top view east-north for horizontal "
            "trajectories, east-height for vertical ones; height = -z, NED).  Right: the 3D tracking error "
            "\\|p - r\\| over tracking time; the RMSE window starts at the dotted line.", ""]
    for r in results["rows"]:
        if r["plot"] is None:
            continue
        out += [f"### {r['label']} ({r['period_s']:.2f} s)", "",
                f"![{r['label']}, {r['period_s']:.2f} s]({(rel / r['plot']).as_posix()})", ""]
    return "\n".join(out)
