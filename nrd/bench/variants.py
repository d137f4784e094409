"""``nrd bench variants``: the NR variants beyond the paper against the paper-faithful ``nr`` (issue #7).

Four tables, every run in lockstep against sitl_mock (:func:`nrd.app.runner.run_sim`)
on the paper's vehicle, same seed, same window (20 s tracking, first 5 s cut),
the guard's tracking bound raised to 3 m as in ``nrd bench paper``:

* **Side by side** -- the paper's seven rows and the helix (6.28 s) in the
  ``realistic`` scenario, flown by: ``nr`` (the paper's controller), each variant
  alone on top of it (:data:`VARIANTS`; each takes its numbers from the config's
  ``nr_plus`` section), ``nr-plus`` (all of them: the recommended set), and the
  PX4 baselines ``px4`` / ``px4-ff``.
* **Ablations** -- ``nr-plus`` with one part taken out (:data:`ABLATIONS`).
* **Horizon** -- ``nr`` and ``nr-plus`` at T = 0.3 .. 0.8 s (:data:`HORIZONS`
  adds 0.4, 0.5, 0.6 s), alpha unchanged: whether short horizons go unstable.
* **Robustness** -- ``nr``, ``nr-plus``, ``px4``, ``px4-ff`` under
  :data:`CONDITIONS` (each composed over ``realistic``: +-10 % mass, 10 % less
  thrust than the thrust curve says, 2 m/s wind, 20, 40 and 100 ms more link
  latency each way, 10 mm pose noise): the vertical tall lemniscate's RMSE and the steady
  hover offset |mean(p - r)| over the hover's tracking window.

Numbers are the summary's (pose vs the reference at the pose's own time).
Files in ``out_dir``: ``results.json`` and ``variants.md``; ``--write-docs``
puts the tables into ``docs/benchmarks.md`` between :data:`BEGIN` and :data:`END`
(``nrd bench paper --write-docs`` keeps that block).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Optional

from nrd.bench.paper import CONTROLLERS as BENCH_CONTROLLERS
from nrd.bench.paper import PAPER_ROWS, VEHICLE, PaperRow, bench_config, prepare_log_root, read_track

__all__ = ["VARIANTS", "ABLATIONS", "HORIZONS", "CONDITIONS", "ROWS", "BEGIN", "END", "run_variants", "render_markdown", "splice_block",
           "existing_block", "keep_blocks", "SPEED_BEGIN", "SPEED_END"]

BEGIN = "<!-- nrd bench variants: begin (generated; do not edit by hand) -->"
END = "<!-- nrd bench variants: end -->"

#: label -> (controller, which nr_plus keys to take over the paper's ``controller``, or explicit values for the
#: options the recommended set leaves off).  A label that switches a variant on flies ``nr-variants`` (``nr``
#: refuses variants); ``+nonlinear`` and ``+horizon`` change parameters of the paper's controller: ``nr``.
VARIANTS: dict[str, tuple[str, tuple[str, ...] | dict[str, Any]]] = {
    "nr": ("nr", ()),
    "+nonlinear": ("nr", ("predictor", "rk4_step_s")),
    "+profile": ("nr-variants", ("input_profile",)),
    "+enhanced": ("nr-variants", {"enhanced_feedforward": True}),
    "+lag": ("nr-variants", ("lag_compensation", "actuator_dead_s", "actuator_tau_s")),
    "+drag": ("nr-variants", ("drag_n_per_mps",)),
    "+offset": ("nr-variants", ("offset_ki_per_s", "offset_limit_m")),
    "+observer": ("nr-variants", {"disturbance_observer_radps": 3.0}),
    "+latency": ("nr-variants", ("latency_compensation", "latency_default_s")),
    "+horizon": ("nr", ("horizon_s",)),
    "nr-plus": ("nr-plus", ()),
    "px4": ("px4", ()),
    "px4-ff": ("px4-ff", ()),
}
#: nr-plus with one part taken out: label -> nr_plus overrides
ABLATIONS: dict[str, dict[str, Any]] = {
    "nr-plus": {},
    "-profile": {"input_profile": False},
    "-lag": {"lag_compensation": False},
    "-drag": {"drag_n_per_mps": (0.0, 0.0, 0.0)},
    "-offset": {"offset_ki_per_s": (0.0, 0.0, 0.0, 0.0)},
    "offset by observer": {"offset_ki_per_s": (0.0, 0.0, 0.0, 0.0), "disturbance_observer_radps": 3.0},
    "-latency": {"latency_compensation": False},
    "-nonlinear": {"predictor": "linear"},
    "T 0.8 s": {"horizon_s": 0.8},
}
#: horizons (s) flown by both ``nr`` and ``nr-plus`` besides the ones the tables above already fly
#: (``nr`` at 0.8 s and ``+horizon``; ``nr-plus`` and ``T 0.8 s``): the issue's "0.4-0.6 s went unstable at alpha 30"
HORIZON_SWEEP_S = (0.4, 0.5, 0.6)
HORIZON_CONTROLLERS = ("nr", "nr-plus")
#: label -> (controller, horizon_s)
HORIZONS: dict[str, tuple[str, float]] = {f"{c} T {t:g} s": (c, t) for c in HORIZON_CONTROLLERS for t in HORIZON_SWEEP_S}
#: every registered controller but ``nr-variants`` (its runs are the side-by-side ``+X`` labels)
ROBUST_CONTROLLERS = BENCH_CONTROLLERS
#: link latency each way of the ``realistic`` scenario (configs/scenarios/realistic.yaml), s; the conditions add to it
BASE_LINK_LATENCY_S = 0.0075


def _link_latency(extra_ms: int) -> dict:
    """Scenario sections for ``extra_ms`` more link latency each way than ``realistic``."""
    lat = round(BASE_LINK_LATENCY_S + extra_ms / 1000.0, 6)
    return {"link": {"uplink": {"latency_s": lat}, "downlink": {"latency_s": lat}}}


#: name -> (label, scenario sections composed over ``realistic``)
CONDITIONS: dict[str, tuple[str, dict]] = {
    "realistic": ("realistic (as the paper table)", {}),
    "mass+10": ("mass +10 %", {"vehicle": {"mass_scale": 1.1}}),
    "mass-10": ("mass -10 %", {"vehicle": {"mass_scale": 0.9}}),
    "thrust-10": ("thrust curve 10 % optimistic", {"vehicle": {"thrust_scale": 0.9}}),
    "wind2": ("2 m/s wind", {"wind": {"mean_ned_mps": [-2.0, 0.0, 0.0]}}),
    **{f"latency+{ms}": (f"+{ms} ms link latency each way", _link_latency(ms)) for ms in (20, 40, 100)},
    "noise10": ("10 mm pose noise", {"estimator": {"pos_noise_std_m": [0.01, 0.01, 0.01]}}),
}
HELIX = PaperRow("helix", 6.28, "helix", math.nan, math.nan)
ROWS: tuple[PaperRow, ...] = PAPER_ROWS + (HELIX,)
ROBUST_TRAJ = ("lemniscate_vertical_tall", 6.28)
FULL = (20.0, 5.0)
QUICK = (8.0, 3.0)


def variant_config(cfg, label: str):
    """(controller name, cfg) for a :data:`VARIANTS`, :data:`ABLATIONS` or :data:`HORIZONS` label."""
    if label in HORIZONS:
        name, t = HORIZONS[label]
        if name == "nr":
            return name, dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, horizon_s=t))
        return name, dataclasses.replace(cfg, nr_plus=dataclasses.replace(cfg.nr_plus, horizon_s=t))
    if label in ABLATIONS and label != "nr-plus":
        return "nr-plus", dataclasses.replace(cfg, nr_plus=dataclasses.replace(cfg.nr_plus, **ABLATIONS[label]))
    name, keys = VARIANTS[label]
    if keys:
        over = dict(keys) if isinstance(keys, dict) else {k: getattr(cfg.nr_plus, k) for k in keys}
        cfg = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, **over))
    return name, cfg


def _worker(job: Mapping[str, Any]) -> dict:
    """One lockstep flight; never raises (an error is a result)."""
    import yaml

    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    t0 = time.perf_counter()
    try:
        cfg = bench_config(load_app_config(job["config"]), job["transient_s"])
        name, cfg = variant_config(cfg, job["label"])
        scenario = "realistic"
        if job["overrides"]:
            path = Path(job["run_root"]) / f"cond_{job['condition']}.yaml"
            if not path.exists():
                path.write_text(yaml.safe_dump({"name": job["condition"], **job["overrides"]}), encoding="utf-8")
            scenario = f"realistic,{path}"
        traj = make_trajectory(job["traj"], period_s=job["period_s"])
        s = run_sim(cfg, traj, name, vehicle=VEHICLE, scenario=scenario, duration_s=job["duration_s"],
                    seed=job["seed"], run_root=job["run_root"])
        res = {k: s.get(k) for k in ("rmse_m", "outcome", "abort_reason", "max_abs_rate_rad_s",
                                     "cbf_active_fraction", "thrust_range_n", "rate_limit_radps", "thrust_limits_n")}
        res["compute_us_median"] = (s.get("compute_us") or {}).get("median")
        track = read_track(Path(s["log_dir"]) / "ticks.csv")
        res["offset_m"] = _steady_offset(track, job["transient_s"])
    except Exception as exc:  # reported, the bench goes on
        res = {"rmse_m": None, "outcome": "error", "abort_reason": f"{type(exc).__name__}: {exc}"}
    res["wall_s"] = round(time.perf_counter() - t0, 2)
    return {"key": job["key"], **res}


def _steady_offset(track: Mapping[str, list], transient_s: float) -> Optional[float]:
    """|mean(p - r)| over the tracking window after the transient (m)."""
    idx = [i for i, t in enumerate(track["t"]) if t >= transient_s]
    if not idx:
        return None
    m = [sum(track[f"p{a}"][i] - track[f"r{a}"][i] for i in idx) / len(idx) for a in "xyz"]
    return round(math.sqrt(sum(v * v for v in m)), 5)


def _jobs(quick: bool, config: Optional[str], seed: int, run_root: str) -> list[dict]:
    dur, cut = QUICK if quick else FULL
    rows = [r for r in ROWS if r.key in ("circle_horizontal_3.14", "lemniscate_vertical_tall_6.28")] if quick \
        else list(ROWS)
    conds = ("realistic", "mass+10") if quick else tuple(CONDITIONS)
    base = dict(config=config, seed=seed, run_root=run_root, duration_s=dur, transient_s=cut)
    jobs = []
    for r in rows:
        for label in list(VARIANTS) + [a for a in ABLATIONS if a != "nr-plus"] + list(HORIZONS):
            jobs.append({**base, "key": f"side|{r.key}|{label}", "label": label, "traj": r.traj,
                         "period_s": r.period_s, "condition": "realistic", "overrides": {}})
    for cond in conds:
        for label in ROBUST_CONTROLLERS:
            for traj, period in (("hover", None), ROBUST_TRAJ):
                key = f"robust|{cond}|{traj}|{label}"
                if cond == "realistic" and traj != "hover":
                    continue  # the side-by-side run is the same flight
                jobs.append({**base, "key": key, "label": label, "traj": traj, "period_s": period,
                             "condition": cond, "overrides": CONDITIONS[cond][1]})
    return jobs


def run_variants(*, quick: bool = False, config: Optional[str] = None, seed: int = 1, workers: Optional[int] = None,
                 out_dir: str | Path = "bench_out/variants", log_root: Optional[str] = None, command: str = "",
                 on_progress: Optional[Callable[[str], None]] = None) -> dict:
    """Fly every job in a process pool; write ``results.json`` and ``variants.md``; the results."""
    from nrd.app.config import load_app_config
    from nrd.bench.matrix import run_cells

    cfg = load_app_config(config)  # a bad config fails here, before any flight
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run_root, tmp = prepare_log_root(log_root, "nrd-variants-")
    jobs = _jobs(quick, config, seed, run_root)
    n_workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    t0 = time.perf_counter()
    done: dict[str, dict] = {}

    def record(_count: int, _i: int, r: dict) -> None:
        done[r["key"]] = r  # as they finish, as before
        if on_progress is not None:
            on_progress(f"[{len(done)}/{len(jobs)}] {r['key']}: rmse {r.get('rmse_m')} ({r.get('outcome')})")

    try:
        run_cells(jobs, _worker, workers=n_workers, on_done=record, always_pool=True)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    dur, cut = QUICK if quick else FULL
    results = {
        "command": command, "quick": quick, "seed": seed, "vehicle": VEHICLE, "duration_s": dur, "transient_s": cut,
        "nr_plus": {k: _plain(getattr(cfg.nr_plus, k)) for k in cfg.nr_plus.__dataclass_fields__},
        "variants": {k: {"controller": v[0], "set": {kk: _plain(vv) for kk, vv in v[1].items()}
                         if isinstance(v[1], dict) else list(v[1])} for k, v in VARIANTS.items()},
        "ablations": {k: {kk: _plain(vv) for kk, vv in v.items()} for k, v in ABLATIONS.items()},
        "horizons": {k: {"controller": c, "horizon_s": t} for k, (c, t) in HORIZONS.items()},
        "paper_horizon_s": cfg.controller.horizon_s,
        "conditions": {k: v[0] for k, v in CONDITIONS.items()},
        "rows": [{"key": r.key, "label": r.label, "period_s": r.period_s,
                  "paper_nr_m": None if math.isnan(r.paper_nr_m) else r.paper_nr_m}
                 for r in ROWS if any(k.startswith(f"side|{r.key}|") for k in done)],
        "runs": done, "workers": n_workers, "wall_s": round(time.perf_counter() - t0, 1),
    }
    results["targets"] = evaluate_targets(results)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    (out / "variants.md").write_text(render_markdown(results) + "\n", encoding="utf-8")
    return results


def _plain(v):
    return list(v) if isinstance(v, tuple) else v


def _rmse(results, key) -> Optional[float]:
    r = results["runs"].get(key)
    if r is None or r.get("rmse_m") is None or r.get("outcome") != "completed":
        return None
    return float(r["rmse_m"])


PAPER_FIVE = ("circle_vertical_3.14", "circle_horizontal_3.14", "lemniscate_horizontal_6.28",
              "lemniscate_vertical_short_6.28", "lemniscate_vertical_tall_6.28")
FAST_ROWS = ("lemniscate_vertical_tall_3.14", "lemniscate_vertical_short_3.14")


def evaluate_targets(results: Mapping) -> dict:
    """Issue #7's targets, each with the measured numbers (True / False / None = not measured)."""
    rows = {r["key"]: r for r in results["rows"]}
    out = {"five_rows": [], "fast_rows": [], "hover_offset": []}
    for key in PAPER_FIVE:
        if key not in rows:
            continue
        plus, nr, ff = (_rmse(results, f"side|{key}|{c}") for c in ("nr-plus", "nr", "px4-ff"))
        paper = rows[key]["paper_nr_m"]
        ok = None if None in (plus, nr, ff) else {
            "le_0.3_nr": plus <= 0.3 * nr, "le_0.5_paper_nr": plus <= 0.5 * paper, "below_px4_ff": plus < ff}
        out["five_rows"].append({"row": key, "nr_plus_m": plus, "nr_m": nr, "px4_ff_m": ff, "paper_nr_m": paper,
                                 "ratio_nr": None if None in (plus, nr) else round(plus / nr, 3), "holds": ok})
    for key in FAST_ROWS:
        if key not in rows:
            continue
        plus, nr = (_rmse(results, f"side|{key}|{c}") for c in ("nr-plus", "nr"))
        out["fast_rows"].append({"row": key, "nr_plus_m": plus, "nr_m": nr,
                                 "completed": plus is not None, "not_worse": None if None in (plus, nr) else plus <= nr})
    inside = []
    for k, r in results["runs"].items():
        if k.endswith("|nr-plus") and r.get("max_abs_rate_rad_s") is not None and r.get("thrust_range_n"):
            lim, (lo, hi) = min(r["rate_limit_radps"]), r["thrust_limits_n"]
            inside.append(r["max_abs_rate_rad_s"] <= lim + 1e-9 and lo - 1e-9 <= r["thrust_range_n"][0]
                          and r["thrust_range_n"][1] <= hi + 1e-9)
    rates = [r["max_abs_rate_rad_s"] for k, r in results["runs"].items()
             if k.endswith("|nr-plus") and r.get("max_abs_rate_rad_s") is not None]
    thr = [r["thrust_range_n"] for k, r in results["runs"].items() if k.endswith("|nr-plus") and r.get("thrust_range_n")]
    out["inside_limits"] = {"runs": len(inside), "all_inside": bool(inside) and all(inside),
                            "max_rate_radps": max(rates) if rates else None,
                            "thrust_n": [min(t[0] for t in thr), max(t[1] for t in thr)] if thr else None}
    for cond in ("mass+10", "mass-10"):
        r = results["runs"].get(f"robust|{cond}|hover|nr-plus")
        if r is not None:
            off = r.get("offset_m")
            out["hover_offset"].append({"condition": cond, "offset_m": off,
                                        "below_2cm": None if off is None else off < 0.02})
    return out


def _m(v: Optional[float], digits: int = 3) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def _cell(results, key) -> str:
    r = results["runs"].get(key)
    if r is None:
        return " "
    if r.get("outcome") != "completed":
        why = r.get("abort_reason") or r.get("outcome")
        return f"{_m(r.get('rmse_m'))} ({why})" if r.get("rmse_m") is not None else f"aborted ({why})"
    return _m(r.get("rmse_m"))


def _side_table(results: Mapping, labels: list[str], *, paper: bool) -> list[str]:
    """One line per row, one column per label (and the paper's hardware NR column)."""
    first = "| trajectory | period s | " + ("paper NR | " if paper else "")
    lines = [first + " | ".join(f"`{x}`" for x in labels) + " |", "|---|---|" + ("---|" if paper else "") +
             "---|" * len(labels)]
    for r in results["rows"]:
        cells = [_cell(results, f"side|{r['key']}|{x}") for x in labels]
        lead = f"| {r['label']} | {r['period_s']:.2f} | " + (f"{_m(r['paper_nr_m'])} | " if paper else "")
        lines.append(lead + " | ".join(cells) + " |")
    return lines


def _horizon_columns(results: Mapping) -> list[tuple[str, float, str]]:
    """(controller, T, run label) for every horizon flown by ``nr`` and ``nr-plus``, sorted by T."""
    plus_t = float(results["nr_plus"]["horizon_s"])
    paper_t = float(results.get("paper_horizon_s", 0.8))
    cols = [(c, t, k) for k, (c, t) in HORIZONS.items()]
    cols += [("nr", paper_t, "nr"), ("nr", plus_t, "+horizon"), ("nr-plus", plus_t, "nr-plus"),
             ("nr-plus", float(ABLATIONS["T 0.8 s"]["horizon_s"]), "T 0.8 s")]
    return sorted(cols, key=lambda c: (HORIZON_CONTROLLERS.index(c[0]), c[1]))


def _horizon_table(results: Mapping) -> list[str]:
    """RMSE against the horizon T for the paper's controller and nr-plus (alpha as configured)."""
    cols = _horizon_columns(results)
    if not any(k.startswith("side|") and k.split("|")[2] in HORIZONS for k in results["runs"]):
        return []
    lines = ["", "### Horizon", "",
             "RMSE against the prediction horizon T, alpha as configured (`nr`: the paper's 30 on every channel; "
             "`nr-plus`: its `alpha`); a rate-infeasible row flies nr-plus at `infeasible_horizon_s` whatever T is:",
             "", "| trajectory | period s | " + " | ".join(f"`{c}` T {t:g} s" for c, t, _ in cols) + " |",
             "|---|---|" + "---|" * len(cols)]
    for r in results["rows"]:
        cells = [_cell(results, f"side|{r['key']}|{k}") for _, _, k in cols]
        lines.append(f"| {r['label']} | {r['period_s']:.2f} | " + " | ".join(cells) + " |")
    return lines


def render_markdown(results: Mapping) -> str:
    """The four tables, the targets and the recommended set, as markdown."""
    labels = list(VARIANTS)
    lines = ["## Beyond the paper: NR variants (`nrd bench variants`)", "",
             "Regenerate (repository root; `--quick` is the CI-sized subset):", "", "```sh",
             results.get("command") or "nrd bench variants --write-docs", "```", "",
             f"Lockstep against sitl_mock, vehicle `{results['vehicle']}`, scenario `realistic` unless said, seed "
             f"{results['seed']}, {results['duration_s']:g} s tracking with the first {results['transient_s']:g} s cut; "
             "RMSE in m of the received pose against the reference at the pose's own time.  `nr` is the paper's "
             "controller exactly; `+X` is it with one variant switched on (`nr-variants`; its numbers from `nr_plus`; "
             "`+enhanced`: the flow plus J^-1 (r'(t+T) - d rho/dt); `+observer`: a 3 rad/s acceleration-disturbance "
             "observer; `+horizon`: T = nr_plus's horizon); "
             "`nr-plus` is all of them (`--controller nr-plus`, the `nr_plus` section of the config).", "",
             "### Side by side", ""]
    lines += _side_table(results, labels, paper=True)
    lines += ["", "### nr-plus with one part taken out", "",
              "Which part carries the gain: `-X` is `nr-plus` without X (`T 0.8 s`: with the paper's horizon).", ""]
    lines += _side_table(results, list(ABLATIONS), paper=False)
    lines += _horizon_table(results)
    lines += ["", "### Robustness", "",
              f"Vertical tall lemniscate ({ROBUST_TRAJ[1]:.2f} s) RMSE, and in brackets the steady hover offset "
              "|mean(p - r)| at (0, 0, -1.25) m, in m:", "",
              "| condition | " + " | ".join(f"`{c}`" for c in ROBUST_CONTROLLERS) + " |",
              "|---|" + "---|" * len(ROBUST_CONTROLLERS)]
    for cond, (label, _) in CONDITIONS.items():
        if not any(k.startswith(f"robust|{cond}|") for k in results["runs"]):
            continue
        cells = []
        for c in ROBUST_CONTROLLERS:
            tkey = f"side|{ROBUST_TRAJ[0]}_{ROBUST_TRAJ[1]:.2f}|{c}" if cond == "realistic" \
                else f"robust|{cond}|{ROBUST_TRAJ[0]}|{c}"
            h = results["runs"].get(f"robust|{cond}|hover|{c}") or {}
            cells.append(f"{_cell(results, tkey)} ({_m(h.get('offset_m'), 4)})")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    t = results["targets"]
    lines += ["", "### Targets (issue #7), measured", ""]
    for r in t["five_rows"]:
        h = r["holds"] or {}
        lines.append(f"- {r['row']}: nr-plus {_m(r['nr_plus_m'])} m = {_m(r['ratio_nr'], 2)} x nr "
                     f"(target <= 0.3: {'yes' if h.get('le_0.3_nr') else 'no'}); <= 0.5 x paper NR "
                     f"{_m(r['paper_nr_m'])}: {'yes' if h.get('le_0.5_paper_nr') else 'no'}; below px4-ff "
                     f"{_m(r['px4_ff_m'])}: {'yes' if h.get('below_px4_ff') else 'no'}")
    for r in t["fast_rows"]:
        lines.append(f"- {r['row']} (rate-infeasible for the 0.8 rad/s barrier): nr-plus "
                     f"{'completed' if r['completed'] else 'did not complete'}, {_m(r['nr_plus_m'])} m vs nr "
                     f"{_m(r['nr_m'])} m: {'not worse' if r['not_worse'] else 'worse'}")
    for r in t["hover_offset"]:
        lines.append(f"- steady hover offset, {r['condition']}: {_m(r['offset_m'], 4)} m "
                     f"(target < 0.02: {'yes' if r['below_2cm'] else 'no'})")
    il = t.get("inside_limits")
    if il and il["runs"]:
        lines.append(f"- rates and thrust inside the barrier box on every nr-plus flight ({il['runs']}): "
                     f"{'yes' if il['all_inside'] else 'no'} (largest |rate| {il['max_rate_radps']:.3f} rad/s, "
                     f"thrust {il['thrust_n'][0]:.2f}..{il['thrust_n'][1]:.2f} N)")
    plus = [r["compute_us_median"] for k, r in results["runs"].items() if k.endswith("|nr-plus")
            and r.get("compute_us_median") is not None]
    if plus:
        lines.append(f"- daemon tick compute with nr-plus (session, guard, log and controller), median of the runs' "
                     f"medians: {sorted(plus)[len(plus) // 2]:.0f} us (the controller step alone: `nrd bench controller`)")
    lines += ["", "The recommended set (`nr_plus`, " + ", ".join(
        f"`{k}: {v}`" for k, v in results["nr_plus"].items()) + ").", "",
        f"This run: {len(results['runs'])} flights, {results['wall_s']:.0f} s wall time, {results['workers']} workers."]
    return "\n".join(lines)


#: docs/benchmarks.md's speed figures (issue 17), kept as they are when the generated parts are rewritten
SPEED_BEGIN = "<!-- nrd speed: begin (measured with the commands it names; kept by nrd bench paper/variants) -->"
SPEED_END = "<!-- nrd speed: end -->"


def splice_block(doc: str, block: str, begin: str = BEGIN, end: str = END) -> str:
    """``doc`` with the text between ``begin`` and ``end`` (default the variants markers) replaced by ``block``
    (appended if absent)."""
    from nrd.bench.matrix import replace_docs_block

    new = replace_docs_block(doc, begin, end, block.rstrip())
    return new if new is not None else doc.rstrip() + "\n\n" + f"{begin}\n{block.rstrip()}\n{end}" + "\n"


def existing_block(doc: str, begin: str = BEGIN, end: str = END) -> Optional[str]:
    """The block of ``doc`` between ``begin`` and ``end`` (markers excluded; default the variants'), or None."""
    if begin in doc and end in doc:
        return doc[doc.index(begin) + len(begin): doc.index(end)].strip("\n")
    return None


def keep_blocks(new_doc: str, old_doc: Optional[str], keep_variants: bool = True) -> str:
    """``new_doc`` with the variants block (if ``keep_variants``) and the speed block of ``old_doc`` carried over."""
    if not old_doc:
        return new_doc
    pairs = ([(BEGIN, END)] if keep_variants else []) + [(SPEED_BEGIN, SPEED_END)]
    for begin, end in pairs:
        old = existing_block(old_doc, begin, end)
        if old:
            new_doc = splice_block(new_doc, old, begin, end)
    return new_doc
