"""``nrd bench sweep``: sensitivity of the NR controller, one factor at a time.

Around the defaults -- the controller of ``configs/sim.yaml`` (the paper's: alpha
30 on every channel, T = 0.8 s) flying in the benchmark scenario ``realistic``
(2 mm pose noise, 7.5 ms +- 1.5 ms link latency each way, light wind) -- one
factor at a time takes the values of :data:`FACTORS`:

* ``alpha`` -- NR speed-up, the same on all four channels (``controller.alpha``);
* ``T_s`` -- prediction horizon (``controller.horizon_s``);
* ``latency_ms`` -- one-way link latency, both directions (scenario
  ``link.uplink/downlink.latency_s``; the scenario's 1.5 ms jitter is kept);
* ``pose_noise_mm`` -- position noise std of the reported pose (scenario
  ``estimator.pos_noise_std_m``, all three axes);
* ``mass_error_pct`` -- the real vehicle heavier/lighter than the model the
  controller uses (scenario ``vehicle.mass_scale`` = 1 + pct/100);
* ``thrust_scale`` -- the rotors give this times the thrust the thrust curve says
  (scenario ``vehicle.thrust_scale``).

Scenario factors are a small YAML file (:func:`write_scenario`) composed after the
base scenario (``load_scenarios("realistic,<file>")``: later keys override).  Each
setting flies the two trajectories of :data:`TRAJECTORIES` (horizontal circle at
3.14 s, vertical tall lemniscate at 6.28 s) with ``nr``, in lockstep
(:func:`nrd.app.runner.run_sim`), every run with the same seed, in a process pool.
A setting equal to the default reuses the default run.  The guard's
``max_tracking_error_m`` is raised to :data:`GUARD_TRACKING_ERROR_M` (as in
``nrd bench paper``) so a poor setting shows its error instead of an early abort;
a run that still aborts (guard, geofence) is marked with its reason.

Reported per setting and trajectory: RMSE (m, after the mission's transient),
the largest commanded body rate ``max |p|, |q|, |r|`` over tracking (rad/s), the
outcome and abort reason.  Files in ``out_dir``: ``results.json`` (every
number) and ``table.md``.

JSON (:func:`bench_sweep`): ``{"quick", "base_scenario", "seed", "duration_s",
"guard_max_tracking_error_m", "trajectories": [{"name", "period_s"}],
"factors": [{"name", "label", "unit", "default", "values"}], "rows": [row],
"runs", "workers", "wall_s", "files"}``; a row is ``{"factor", "value",
"default", "results": {traj: {"rmse_m", "max_abs_rate_rad_s",
"cbf_active_fraction", "outcome", "abort_reason", "status"}}}``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence

import yaml

__all__ = ["Factor", "FACTORS", "TRAJECTORIES", "QUICK", "GUARD_TRACKING_ERROR_M", "BASE_SCENARIO",
           "scenario_overrides", "write_scenario", "factor_defaults", "plan_settings", "bench_sweep", "render_table", "format_sweep"]

#: the benchmark scenario the sweep varies around
BASE_SCENARIO = "realistic"
#: guard.max_tracking_error_m during the sweep (the config's 1.0 m would stop poor settings early)
GUARD_TRACKING_ERROR_M = 3.0


@dataclass(frozen=True)
class Factor:
    name: str
    label: str
    unit: str
    values: tuple[float, ...]
    target: str  # "controller" or "scenario"


FACTORS = (
    Factor("alpha", "alpha (all channels)", "", (15.0, 30.0, 45.0, 60.0), "controller"),
    Factor("T_s", "horizon T", "s", (0.5, 0.8, 1.2), "controller"),
    Factor("latency_ms", "link latency, one way", "ms", (0.0, 10.0, 20.0, 40.0), "scenario"),
    Factor("pose_noise_mm", "pose noise std", "mm", (0.0, 2.0, 5.0, 10.0), "scenario"),
    Factor("mass_error_pct", "mass error", "%", (-10.0, 0.0, 10.0), "scenario"),
    Factor("thrust_scale", "thrust-model error (real/model)", "x", (0.9, 1.0, 1.1), "scenario"),
)
_BY_NAME = {f.name: f for f in FACTORS}

#: (trajectory, period s): the paper's horizontal circle and vertical tall lemniscate
TRAJECTORIES = (("circle_horizontal", 3.14), ("lemniscate_vertical_tall", 6.28))

#: --quick: two alphas around the default on the circle, 8 s of tracking (3 s of RMSE after the 5 s transient)
QUICK = {"factor": "alpha", "values": (15.0, 45.0), "trajectory": ("circle_horizontal", 3.14), "duration_s": 8.0}


def scenario_overrides(factor: str, value: float) -> dict:
    """The scenario sections a scenario factor sets (composed over the base scenario)."""
    v = float(value)
    if factor == "latency_ms":
        d = {"latency_s": round(v / 1000.0, 12)}
        return {"link": {"uplink": dict(d), "downlink": dict(d)}}
    if factor == "pose_noise_mm":
        return {"estimator": {"pos_noise_std_m": [round(v / 1000.0, 12)] * 3}}
    if factor == "mass_error_pct":
        return {"vehicle": {"mass_scale": round(1.0 + v / 100.0, 12)}}
    if factor == "thrust_scale":
        return {"vehicle": {"thrust_scale": v}}
    raise ValueError(f"{factor!r} is not a scenario factor; scenario factors: "
                     f"{', '.join(f.name for f in FACTORS if f.target == 'scenario')}")


def write_scenario(directory: str | Path, name: str, overrides: Mapping[str, Any]) -> Path:
    """Write ``directory/name.yaml``: a scenario file of ``overrides`` (to compose after a base scenario)."""
    path = Path(directory) / f"{name}.yaml"
    doc = {"name": name, "description": f"nrd bench sweep setting {name}", **overrides}
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def _apply_controller(cfg, factor: str, value: float):
    if factor == "alpha":
        return dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, alpha=(float(value),) * 4))
    if factor == "T_s":
        return dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, horizon_s=float(value)))
    raise ValueError(f"{factor!r} is not a controller factor")


def factor_defaults(cfg, base) -> dict[str, Optional[float]]:
    """The default value of each factor in the config ``cfg`` and the base :class:`Scenario` ``base``."""
    alpha = cfg.controller.alpha
    up, down = base.link.uplink.latency_s, base.link.downlink.latency_s
    noise = base.estimator.pos_noise_std_m
    return {
        "alpha": float(alpha[0]) if len(set(alpha)) == 1 else None,
        "T_s": float(cfg.controller.horizon_s),
        "latency_ms": round(up * 1000.0, 9) if up == down else None,
        "pose_noise_mm": round(noise[0] * 1000.0, 9) if len(set(noise)) == 1 else None,
        "mass_error_pct": round((base.vehicle.mass_scale - 1.0) * 100.0, 9),
        "thrust_scale": float(base.vehicle.thrust_scale),
    }


@dataclass(frozen=True)
class _Job:
    key: str
    traj: str
    period_s: float
    factor: Optional[str]
    value: Optional[float]
    scenario: str
    config: Optional[str]
    duration_s: float
    seed: int
    run_root: str


def _base_cfg(config: Optional[str]):
    from nrd.app.config import load_app_config

    cfg = load_app_config(config)
    return dataclasses.replace(cfg, guard=dataclasses.replace(cfg.guard, max_tracking_error_m=GUARD_TRACKING_ERROR_M))


def _run_job(job: _Job) -> dict:
    """One lockstep run in a worker process; never raises (an error is a result)."""
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    t0 = time.perf_counter()
    try:
        cfg = _base_cfg(job.config)
        if job.factor is not None and _BY_NAME[job.factor].target == "controller":
            cfg = _apply_controller(cfg, job.factor, job.value)
        traj = make_trajectory(job.traj, period_s=job.period_s)
        s = run_sim(cfg, traj, "nr", scenario=job.scenario, duration_s=job.duration_s, seed=job.seed,
                    run_root=job.run_root)
        res = {"rmse_m": s["rmse_m"], "max_abs_rate_rad_s": s["max_abs_rate_rad_s"],
               "cbf_active_fraction": s["cbf_active_fraction"], "outcome": s["outcome"],
               "abort_reason": s["abort_reason"]}
    except Exception as exc:  # a failed setting is reported, the sweep goes on
        res = {"rmse_m": None, "max_abs_rate_rad_s": None, "cbf_active_fraction": None, "outcome": "error",
               "abort_reason": f"{type(exc).__name__}: {exc}"}
    res["status"] = _status(res)
    res["wall_s"] = round(time.perf_counter() - t0, 2)
    return res


def _status(res: Mapping) -> str:
    if res["outcome"] == "completed":
        return "ok"
    return f"{res['outcome']}: {res.get('abort_reason') or 'no reason given'}"


def plan_settings(factors: Sequence[Factor], defaults: Mapping[str, Optional[float]]):
    """(runs, rows): the distinct settings to fly -- ``(None, None)`` for the defaults first, then every
    (factor, value) that differs from its default -- and every table row ``(factor, value, is_default)``."""
    runs: list[tuple[Optional[str], Optional[float]]] = [(None, None)]
    rows = []
    for f in factors:
        for v in f.values:
            d = defaults.get(f.name)
            is_default = d is not None and math.isclose(float(v), d, rel_tol=0.0, abs_tol=1e-9)
            rows.append((f.name, float(v), is_default))
            if not is_default and (f.name, float(v)) not in runs:
                runs.append((f.name, float(v)))
    return runs, rows


def _setting_key(factor: Optional[str], value: Optional[float]) -> str:
    return "default" if factor is None else f"{factor}={value:g}"


def bench_sweep(*, quick: bool = False, workers: Optional[int] = None, out_dir: str | Path = "bench_out/sweep",
                duration_s: Optional[float] = None, seed: int = 1, config: Optional[str] = None,
                keep_logs: bool = False, factors: Optional[Sequence[Factor]] = None,
                trajectories: Optional[Sequence[tuple[str, float]]] = None,
                on_progress: Optional[Callable[[str], None]] = None) -> dict:
    """Run the sweep in a process pool, write ``results.json`` and ``table.md``; the result (module docstring).

    ``workers`` None: all cores.  ``config``: the YAML config path (None = configs/sim.yaml).
    ``keep_logs``: flight logs under ``out_dir/runs`` (else a temporary directory, removed).
    """
    from nrd.bench.matrix import run_cells
    from sitl_mock.scenarios import load_scenarios

    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if quick:
        factors = [dataclasses.replace(_BY_NAME[QUICK["factor"]], values=QUICK["values"])]
        trajectories = [QUICK["trajectory"]]
        duration_s = duration_s if duration_s is not None else QUICK["duration_s"]
    factors = list(factors if factors is not None else FACTORS)
    trajectories = [(str(n), float(p)) for n, p in (trajectories if trajectories is not None else TRAJECTORIES)]
    cfg = _base_cfg(config)  # config errors surface here, before any process starts
    base = load_scenarios(BASE_SCENARIO)
    duration_s = float(duration_s if duration_s is not None else cfg.mission.default_duration_s)
    if not duration_s > cfg.mission.transient_s:
        raise ValueError(f"--duration {duration_s:g} s leaves no RMSE window after the {cfg.mission.transient_s:g} s "
                         "transient; choose a longer one")
    defaults = factor_defaults(cfg, base)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tmp = None
    if keep_logs:
        log_root = out / "runs"
        log_root.mkdir(exist_ok=True)
    else:
        tmp = Path(tempfile.mkdtemp(prefix="nrd-bench-sweep-"))
        log_root = tmp / "runs"
    scen_dir = Path(tempfile.mkdtemp(prefix="nrd-sweep-scenarios-"))
    t_wall = time.perf_counter()
    try:
        settings, rows_spec = plan_settings(factors, defaults)
        scen_spec = {}
        for factor, value in settings:
            if factor is not None and _BY_NAME[factor].target == "scenario":
                key = _setting_key(factor, value)
                path = write_scenario(scen_dir, _file_name(key), scenario_overrides(factor, value))
                load_scenarios(f"{BASE_SCENARIO},{path}")  # a bad value is an error now, not in a worker
                scen_spec[key] = f"{BASE_SCENARIO},{path}"
        jobs = []
        for name, period in trajectories:
            for factor, value in settings:
                key = _setting_key(factor, value)
                jobs.append(_Job(key=key, traj=name, period_s=period, factor=factor, value=value,
                                 scenario=scen_spec.get(key, BASE_SCENARIO), config=config, duration_s=duration_s,
                                 seed=int(seed), run_root=str(log_root)))
        n_workers = min(workers or os.cpu_count() or 1, len(jobs))
        results: dict[tuple[str, str], dict] = {}

        def record(i: int, k: int, r: dict) -> None:
            j = jobs[k]
            results[(j.traj, j.key)] = r
            if on_progress is not None:
                rmse = "-" if r["rmse_m"] is None else f"{r['rmse_m']:.3f} m"
                on_progress(f"[{i}/{len(jobs)}] {j.traj} {j.key}: RMSE {rmse}, {r['status']} ({r['wall_s']:.1f} s)")

        run_cells(jobs, _run_job, workers=n_workers, on_done=record, always_pool=True)
    finally:
        shutil.rmtree(scen_dir, ignore_errors=True)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    wall = time.perf_counter() - t_wall
    rows = [{"factor": None, "value": None, "default": True,
             "results": {n: results[(n, "default")] for n, _ in trajectories}}]
    for factor, value, is_default in rows_spec:
        key = "default" if is_default else _setting_key(factor, value)
        rows.append({"factor": factor, "value": value, "default": is_default,
                     "results": {n: results[(n, key)] for n, _ in trajectories}})
    result = {
        "quick": bool(quick), "base_scenario": BASE_SCENARIO, "seed": int(seed), "duration_s": duration_s,
        "guard_max_tracking_error_m": GUARD_TRACKING_ERROR_M,
        "rate_limit_radps": list(cfg.controller.rate_limit_radps),
        "trajectories": [{"name": n, "period_s": p} for n, p in trajectories],
        "factors": [{"name": f.name, "label": f.label, "unit": f.unit, "default": defaults.get(f.name),
                     "values": list(f.values)} for f in factors],
        "rows": rows, "runs": len(jobs), "workers": n_workers, "wall_s": round(wall, 1),
    }
    files = {"results": str(out / "results.json"), "table": str(out / "table.md")}
    result["files"] = files
    Path(files["table"]).write_text(render_table(result), encoding="utf-8")
    Path(files["results"]).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return result


def _file_name(key: str) -> str:
    return key.replace("=", "_").replace("-", "m").replace(".", "p")


def _num(v: Optional[float], digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _setting_label(result: Mapping, row: Mapping) -> tuple[str, str]:
    if row["factor"] is None:
        return "defaults", "-"
    f = next(x for x in result["factors"] if x["name"] == row["factor"])
    unit = f" {f['unit']}" if f["unit"] else ""
    value = f"{row['value']:+g}" if f["name"] == "mass_error_pct" else f"{row['value']:g}"
    return f["label"], value + unit + (" (default)" if row["default"] else "")


def render_table(result: Mapping) -> str:
    """``table.md``: one row per setting, RMSE / largest commanded rate / status per trajectory."""
    trajs = [t["name"] for t in result["trajectories"]]
    head = "| factor | setting | " + " | ".join(
        f"{t['name']} ({t['period_s']:g} s) RMSE m | max rate rad/s | status" for t in result["trajectories"]) + " |"
    lines = [
        "# nrd bench sweep: sensitivity of the NR controller",
        "",
        f"One factor at a time around the defaults (configs/sim.yaml controller, scenario `{result['base_scenario']}`); "
        f"`nr` controller, lockstep, {result['duration_s']:g} s of tracking, RMSE after the mission's transient "
        "(the pose the companion receives against the reference at the time that pose describes: "
        "TIMESYNC, or receive time minus half the round trip), "
        f"seed {result['seed']} for every run. max rate = largest commanded |p|, |q|, |r| during tracking "
        f"(controller limit {max(result['rate_limit_radps']):g} rad/s). The guard's max_tracking_error_m is raised "
        f"to {result['guard_max_tracking_error_m']:g} m for the sweep; a run that aborts anyway is marked with "
        "its reason. Latency settings keep the scenario's 1.5 ms jitter.",
        "",
        head,
        "|" + "---|" * (2 + 3 * len(trajs)),
    ]
    for row in result["rows"]:
        label, value = _setting_label(result, row)
        cells = [label, value]
        for t in trajs:
            r = row["results"][t]
            status = r["status"] if r["status"] == "ok" else f"**{r['status']}**"
            cells += [_num(r["rmse_m"]), _num(r["max_abs_rate_rad_s"]), status]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", f"{result['runs']} runs on {result['workers']} worker processes in {result['wall_s']:g} s "
              f"(regenerate: `nrd bench sweep{' --quick' if result['quick'] else ''}`)."]
    return "\n".join(lines) + "\n"


def format_sweep(result: Mapping) -> str:
    """The plain-text report: the Markdown table and where the files are."""
    return render_table(result) + f"\nwrote {result['files']['results']} and {result['files']['table']}"
