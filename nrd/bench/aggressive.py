"""``nrd bench aggressive``: the paper's five trajectories flown faster and faster, with the vehicle's own limits.

For each of the paper's trajectories (vertical circle, horizontal circle,
horizontal lemniscate, vertical short and tall lemniscates) the period shrinks
geometrically from the paper's, ``P_k = P_0 * ratio^k`` (rounded to 0.01 s),
until the trajectory is infeasible for the vehicle: the first period whose peak
body rate |w|, tilt or collective thrust (max or min) over the ramp plus one
period, from differential flatness (:func:`nrd.trajectories.check_feasibility`),
lies beyond the vehicle's limits.  That period is recorded with the limit(s)
it breaks and is not flown; every feasible period before it is flown by
``nr``, ``nr-plus`` and ``px4-ff`` in lockstep against sitl_mock
(:func:`nrd.app.runner.run_sim`).

The vehicle's limits replace the paper's (0.8 rad/s rate barrier, 0.5..27 N):
:func:`vehicle_limit_config` builds a copy of the app config, validated like any
other, with

* ``controller.rate_limit_radps`` = PX4 MC_ROLLRATE_MAX, MC_PITCHRATE_MAX,
  MC_YAWRATE_MAX (220, 220, 200 deg/s = 3.84, 3.84, 3.49 rad/s), the NR
  barrier box on the body rates (nr-plus inherits the limits);
* ``controller.tilt_limit_deg`` = MPC_TILTMAX_AIR (45 deg): the NR tilt barrier;
* ``controller.thrust_min_n`` / ``thrust_max_n`` = the vehicle thrust model's
  force range (x500v2_paper: 0 .. 54.04 N at throttle 1);
* the trajectory acceptance limits of the preflight (``vehicle.max_*``) the same
  limits: body rate |w| <= 3.84 rad/s, tilt 45 deg, speed MPC_XY_VEL_MAX (12 m/s,
  no stop rule: a rate-mode vehicle has no speed limit of its own), acceleration
  the thrust range allows, F_max / m + g;
* the guard admitting them: ``guard.max_command_rate_radps`` = 1.25 x the largest
  rate limit (the shipped config's margin, 1.0 for 0.8), thrust bounded by the
  controller's range (:meth:`AppConfig.make_guard`), the geofence unchanged
  (the trajectories keep their size; the preflight checks the box), and
  ``max_tracking_error_m`` 3.0 m as in ``nrd bench paper`` (measure, not abort, a
  lagging baseline).

Per flight: RMSE (the summary's ``rmse_m`` after the transient) and the max
|p - r| over the same window (ticks.csv), against the reference's peak speed
and acceleration, and the outcome (completed / aborted with the guard's reason).
The truth is reported: a controller that diverges is "aborted" in the table.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Optional, Sequence

from nrd.core.frames import GRAVITY_MPS2

__all__ = [
    "AggressiveTrajectory", "TRAJECTORIES", "QUICK_TRAJECTORIES", "CONTROLLERS", "PERIOD_RATIO", "MAX_STEPS",
    "STOP_LIMITS", "Px4Limits", "px4_limits", "vehicle_limit_config", "period_schedule", "feasibility_cell",
    "plan_trajectory", "AggressiveSettings", "PLOTS", "plot_rmse_vs_speed", "make_settings", "run_aggressive_bench",
    "render_table",
    "render_notes", "render_docs", "write_outputs",
]

#: the controllers flown on every feasible cell, in table order
CONTROLLERS = ("nr", "nr-plus", "px4-ff")
#: period shrink factor per step: P_k = P_0 * PERIOD_RATIO^k
PERIOD_RATIO = 0.8
#: at most this many periods per trajectory (the last stops the schedule even if still feasible)
MAX_STEPS = 12
#: the feasibility checks that end a trajectory's schedule (nrd.trajectories.feasibility keys)
STOP_LIMITS = ("rate", "tilt", "thrust_max", "thrust_min")
#: guard margin over the largest controller rate limit (the shipped config: 1.0 rad/s for 0.8 rad/s)
GUARD_RATE_MARGIN = 1.25
#: guard tracking bound for every run (as nrd bench paper)
GUARD_MAX_TRACKING_ERROR_M = 3.0
VEHICLE = "x500v2_paper"
FULL_DURATION_S, FULL_TRANSIENT_S = 20.0, 5.0
QUICK_DURATION_S, QUICK_TRANSIENT_S = 5.0, 2.0
QUICK_PERIODS = 2


@dataclasses.dataclass(frozen=True)
class AggressiveTrajectory:
    """A paper trajectory and the period its schedule starts from (the paper's)."""

    traj: str
    label: str
    start_period_s: float


TRAJECTORIES: tuple[AggressiveTrajectory, ...] = (
    AggressiveTrajectory("circle_vertical", "vertical circle", 3.14),
    AggressiveTrajectory("circle_horizontal", "horizontal circle", 3.14),
    AggressiveTrajectory("lemniscate_horizontal", "horizontal lemniscate", 6.28),
    AggressiveTrajectory("lemniscate_vertical_short", "vertical short lemniscate", 6.28),
    AggressiveTrajectory("lemniscate_vertical_tall", "vertical tall lemniscate", 6.28),
)
#: ``--quick``: one horizontal and one vertical trajectory
QUICK_TRAJECTORIES = ("circle_horizontal", "lemniscate_vertical_tall")


# ------------------------------------------------------------------------------------- vehicle limits


@dataclasses.dataclass(frozen=True)
class Px4Limits:
    """The PX4 parameters that bound an aggressive flight (deg/s, deg, m/s)."""

    rollrate_max_degps: float
    pitchrate_max_degps: float
    yawrate_max_degps: float
    tiltmax_air_deg: float
    xy_vel_max_mps: float

    @property
    def rate_limits_radps(self) -> tuple[float, float, float]:
        return (math.radians(self.rollrate_max_degps), math.radians(self.pitchrate_max_degps),
                math.radians(self.yawrate_max_degps))


def px4_limits(scenario: Optional[str] = None) -> Px4Limits:
    """The PX4 limits sitl_mock flies with in ``scenario`` (its ``px4`` section; PX4's defaults without one)."""
    from sitl_mock.scenarios import load_scenarios

    p = load_scenarios(scenario).px4
    return Px4Limits(p.mc_rollrate_max, p.mc_pitchrate_max, p.mc_yawrate_max, p.mpc_tiltmax_air, p.mpc_xy_vel_max)


def vehicle_limit_config(cfg, limits: Px4Limits, transient_s: Optional[float] = None):
    """A copy of app config ``cfg`` whose barriers, acceptance limits and guard are the vehicle's own.

    See the module docstring for every key.  The copy is a new :class:`AppConfig`, so
    all its cross-checks run again (guard rate bound >= controller limits, thrust range
    within the thrust model, ...): an inconsistent result raises ConfigError.
    """
    from nrd.app.config import AppConfig

    model = cfg.thrust_model()
    rates = limits.rate_limits_radps
    f_min, f_max = float(model.min_force_n), float(model.max_force_n)
    v = cfg.vehicle
    acc_max = min(f_max / v.mass_kg + GRAVITY_MPS2, 50.0)  # |a - g e3| <= F_max / m; 50 = the config's bound
    vehicle = dataclasses.replace(v, max_rate_radps=max(rates[0], rates[1]), max_tilt_deg=limits.tiltmax_air_deg,
                                  max_speed_mps=limits.xy_vel_max_mps, max_acc_mps2=round(acc_max, 3))
    controller = dataclasses.replace(cfg.controller, rate_limit_radps=rates, tilt_limit_deg=limits.tiltmax_air_deg,
                                     thrust_min_n=f_min, thrust_max_n=f_max)
    guard = dataclasses.replace(cfg.guard, max_command_rate_radps=round(GUARD_RATE_MARGIN * max(rates), 4),
                                max_tracking_error_m=GUARD_MAX_TRACKING_ERROR_M)
    mission = cfg.mission if transient_s is None else dataclasses.replace(cfg.mission, transient_s=float(transient_s))
    fields = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
    fields.update(vehicle=vehicle, controller=controller, guard=guard, mission=mission)
    return AppConfig(**fields)


# ---------------------------------------------------------------------------------- period schedule


def period_schedule(start_period_s: float, ratio: float = PERIOD_RATIO, steps: int = MAX_STEPS) -> list[float]:
    """``[P_0, P_0 r, P_0 r^2, ...]`` (``steps`` periods, each rounded to 0.01 s, strictly decreasing)."""
    if not (isinstance(start_period_s, (int, float)) and math.isfinite(start_period_s) and start_period_s > 0.0):
        raise ValueError(f"start period must be a positive number of seconds, got {start_period_s!r}")
    if not (isinstance(ratio, (int, float)) and 0.0 < ratio < 1.0):
        raise ValueError(f"period ratio must lie in (0, 1), got {ratio!r}")
    if not (isinstance(steps, int) and steps >= 1):
        raise ValueError(f"steps must be a positive whole number, got {steps!r}")
    out: list[float] = []
    for k in range(steps):
        p = round(start_period_s * ratio ** k, 2)
        if p <= 0.0 or (out and p >= out[-1]):
            break
        out.append(p)
    return out


def feasibility_cell(traj_name: str, period_s: float, limits, duration_s: Optional[float] = None) -> dict:
    """Peaks of ``traj_name`` at ``period_s`` and the stop-rule limits it breaks.

    ``limits``: :class:`nrd.trajectories.VehicleLimits`.  Keys: period_s, peak_speed_mps, peak_acc_mps2,
    peak_tilt_deg, peak_rate_radps, peak_thrust_n, min_thrust_n, feasible (no STOP_LIMITS check fails),
    violations [{limit, peak, bound, text}].
    """
    from nrd.trajectories import check_feasibility, make_trajectory

    rep = check_feasibility(make_trajectory(traj_name, period_s=period_s), limits, t_end_s=duration_s)
    c = {k: rep.check(k) for k in ("speed", "acc", "tilt", "rate", "thrust_max", "thrust_min")}
    bad = [c[k] for k in STOP_LIMITS if not c[k].ok]
    return {
        "period_s": float(period_s),
        "peak_speed_mps": round(c["speed"].peak, 4),
        "peak_acc_mps2": round(c["acc"].peak, 4),
        "peak_tilt_deg": round(c["tilt"].peak, 3),
        "peak_rate_radps": round(c["rate"].peak, 4),
        "peak_thrust_n": round(c["thrust_max"].peak, 3),
        "min_thrust_n": round(c["thrust_min"].peak, 3),
        "feasible": not bad,
        "violations": [{"limit": x.key, "peak": round(x.peak, 4), "bound": round(x.limit, 4),
                        "text": x.describe()} for x in bad],
    }


def plan_trajectory(traj_name: str, start_period_s: float, limits, *, ratio: float = PERIOD_RATIO,
                    steps: int = MAX_STEPS, duration_s: Optional[float] = None) -> dict:
    """The schedule of one trajectory up to its first infeasible period.

    {"feasible": [cells flown], "infeasible": the first infeasible cell or None (schedule exhausted)}.
    """
    feasible, stop = [], None
    for p in period_schedule(start_period_s, ratio, steps):
        cell = feasibility_cell(traj_name, p, limits, duration_s)
        if not cell["feasible"]:
            stop = cell
            break
        feasible.append(cell)
    boundary, binding = None, []
    if stop is not None and feasible:  # the shortest feasible period to 0.01 s, by bisection between the two
        lo, hi = stop["period_s"], feasible[-1]["period_s"]  # lo infeasible, hi feasible
        binding = [v["limit"] for v in stop["violations"]]
        while hi - lo > 0.01 + 1e-9:
            mid = round(0.5 * (lo + hi), 3)
            cell = feasibility_cell(traj_name, mid, limits, duration_s)
            if cell["feasible"]:
                hi = mid
            else:
                lo, binding = mid, [v["limit"] for v in cell["violations"]]
        boundary = round(hi, 3)
    return {"feasible": feasible, "infeasible": stop, "boundary_period_s": boundary, "binding_limits": binding}


# ------------------------------------------------------------------------------------------- settings


@dataclasses.dataclass(frozen=True)
class AggressiveSettings:
    """Everything that defines a run (recorded in results.json)."""

    trajectories: tuple[AggressiveTrajectory, ...]
    controllers: tuple[str, ...]
    duration_s: float
    transient_s: float
    max_periods: Optional[int]  # flown periods per trajectory at most (None: up to the infeasible one)
    seed: int
    scenario: str
    vehicle: str
    config_path: Optional[str]
    quick: bool
    ratio: float = PERIOD_RATIO


def make_settings(*, quick: bool = False, seed: int = 1, scenario: str = "realistic",
                  config_path: Optional[str] = None, trajectories: Optional[Sequence[str]] = None,
                  controllers: Optional[Sequence[str]] = None, duration_s: Optional[float] = None,
                  transient_s: Optional[float] = None, max_periods: Optional[int] = None) -> AggressiveSettings:
    """Full run (5 trajectories, every feasible period, 20 s tracking, 5 s transient) or ``--quick``
    (2 trajectories x 2 periods x 3 controllers, 5 s tracking, 2 s transient)."""
    names = trajectories if trajectories is not None else (QUICK_TRAJECTORIES if quick else None)
    if names is None:
        trajs = TRAJECTORIES
    else:
        by = {t.traj: t for t in TRAJECTORIES}
        unknown = [n for n in names if n not in by]
        if unknown:
            raise ValueError(f"unknown aggressive-bench trajectory {', '.join(unknown)}; "
                             f"choose from {', '.join(by)}")
        trajs = tuple(by[n] for n in names)
    ctrls = tuple(controllers) if controllers is not None else CONTROLLERS
    from nrd.controllers.registry import CONTROLLER_NAMES

    bad = [c for c in ctrls if c not in CONTROLLER_NAMES]
    if bad:
        raise ValueError(f"unknown controller {', '.join(bad)}; registered: {', '.join(CONTROLLER_NAMES)}")
    dur = duration_s if duration_s is not None else (QUICK_DURATION_S if quick else FULL_DURATION_S)
    tr = transient_s if transient_s is not None else (QUICK_TRANSIENT_S if quick else FULL_TRANSIENT_S)
    if not 0.0 <= tr < dur:
        raise ValueError(f"transient {tr:g} s must be shorter than the tracking duration {dur:g} s")
    mp = max_periods if max_periods is not None else (QUICK_PERIODS if quick else None)
    return AggressiveSettings(trajs, ctrls, float(dur), float(tr), mp, int(seed), scenario, VEHICLE, config_path,
                              bool(quick))


# ------------------------------------------------------------------------------------------------ runs


def _max_error(track: Mapping[str, Sequence[float]], transient_s: float) -> tuple[Optional[float], Optional[float]]:
    """(max |p - r| after the transient, max |p - r| over all tracking) from a read_track dict."""
    import numpy as np

    if not track.get("t"):
        return None, None
    t = np.asarray(track["t"], dtype=float)
    e = np.linalg.norm(np.column_stack([np.asarray(track[f"p{a}"]) - np.asarray(track[f"r{a}"]) for a in "xyz"]),
                       axis=1)
    win = e[t >= transient_s]
    return (float(np.max(win)) if len(win) else None), float(np.max(e))


#: a vehicle this close to the ground (m) during the mission's return phase has touched down before landing
RETURN_GROUND_CLEARANCE_M = 0.05


def return_phase_check(ticks_csv: str | Path, ground_z_ned_m: float = 0.0) -> dict:
    """The mission's return phase (after tracking, before NAV_LAND) from a ``ticks.csv``.

    {ref_below_ground_m: how far the return reference goes below the ground (<= 0: it stays above),
    min_height_m: the vehicle's lowest height above the ground, max_descent_mps: its fastest descent,
    hit_ground: it came within RETURN_GROUND_CLEARANCE_M of the ground before landing}; None without return rows.
    """
    import csv

    ref_z, pos_z, vz = [], [], []
    with open(ticks_csv, newline="") as fh:
        for rec in csv.DictReader(fh):
            if rec["phase"] != "return":
                continue
            vals = [float(rec[k]) for k in ("rz", "pz", "vz")]
            if math.isfinite(vals[0]):
                ref_z.append(vals[0])
            if math.isfinite(vals[1]) and math.isfinite(vals[2]):
                pos_z.append(vals[1])
                vz.append(vals[2])
    if not pos_z:
        return None
    min_h = ground_z_ned_m - max(pos_z)
    return {"ref_below_ground_m": round(max(ref_z) - ground_z_ned_m, 4) if ref_z else None,
            "min_height_m": round(min_h, 4), "max_descent_mps": round(max(vz), 3),
            "hit_ground": bool(min_h < RETURN_GROUND_CLEARANCE_M)}


def _run_one(job: Mapping[str, Any]) -> dict:
    """Fly one (trajectory, period, controller); the summary subset with the max error."""
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.bench.paper import read_track
    from nrd.trajectories import make_trajectory

    cfg = vehicle_limit_config(load_app_config(job["config_path"]), px4_limits(job["scenario"]), job["transient_s"])
    traj = make_trajectory(job["traj"], period_s=job["period_s"])
    t0 = time.perf_counter()
    try:
        summary = run_sim(cfg, traj, job["controller"], vehicle=job["vehicle"], scenario=job["scenario"],
                          duration_s=job["duration_s"], seed=job["seed"], run_root=job["run_root"])
    except Exception as exc:  # a refusal or a crash is a result of this bench, reported, not hidden
        return {"outcome": "error", "abort_reason": f"{type(exc).__name__}: {exc}", "rmse_m": None,
                "max_error_m": None, "max_error_all_m": None, "wall_s": round(time.perf_counter() - t0, 3)}
    wall = time.perf_counter() - t0
    track = read_track(Path(summary["log_dir"]) / "ticks.csv")
    max_win, max_all = _max_error(track, job["transient_s"])
    rmse = summary.get("rmse_m")
    ret = return_phase_check(Path(summary["log_dir"]) / "ticks.csv", float(cfg.mission.start_ned_m[2]))
    return {
        "outcome": summary.get("outcome"), "abort_reason": summary.get("abort_reason"),
        "rmse_m": rmse, "max_error_m": None if max_win is None else round(max_win, 4),
        "max_error_all_m": None if max_all is None else round(max_all, 4),
        "tracked_s": round(track["t"][-1], 2) if track["t"] else 0.0,
        "max_abs_rate_rad_s": summary.get("max_abs_rate_rad_s"), "thrust_range_n": summary.get("thrust_range_n"),
        "cbf_active_fraction": summary.get("cbf_active_fraction"),
        "guard_events": len(summary.get("guard_events") or []), "warnings": summary.get("warnings") or [],
        "return_phase": ret, "wall_s": round(wall, 3),
    }


def run_aggressive_bench(settings: AggressiveSettings, out_dir: str | Path, *, workers: Optional[int] = None,
                         log_root: Optional[str | Path] = None, command: str = "",
                         on_progress: Optional[Callable[[str], None]] = None) -> dict:
    """Plan every trajectory's schedule, fly every feasible cell, write results.json, table.md, PNGs."""
    from nrd.app.config import load_app_config
    from nrd.bench.matrix import run_cells
    from nrd.bench.paper import _plain, prepare_log_root
    from sitl_mock.vehicle import load_vehicle

    limits_px4 = px4_limits(settings.scenario)
    cfg = vehicle_limit_config(load_app_config(settings.config_path), limits_px4, settings.transient_s)
    load_vehicle(settings.vehicle)
    vlim = cfg.vehicle_limits()
    plans = []
    for t in settings.trajectories:
        plan = plan_trajectory(t.traj, t.start_period_s, vlim, ratio=settings.ratio)
        flown = plan["feasible"] if settings.max_periods is None else plan["feasible"][:settings.max_periods]
        plans.append({"traj": t.traj, "label": t.label, "start_period_s": t.start_period_s, "cells": flown,
                      "feasible_periods_s": [c["period_s"] for c in plan["feasible"]],
                      "infeasible": plan["infeasible"], "boundary_period_s": plan["boundary_period_s"],
                      "binding_limits": plan["binding_limits"]})
        if on_progress is not None:
            stop = plan["infeasible"]
            periods = ", ".join(f"{c['period_s']:.2f}" for c in flown)
            on_progress(f"{t.traj}: periods {periods} s; " +
                        ("infeasible at " + f"{stop['period_s']:.2f} s: " +
                         "; ".join(v["text"] for v in stop["violations"]) if stop else "feasible to the last period"))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    root, tmp = prepare_log_root(log_root, "nrd-bench-aggressive-")
    jobs = []
    for pi, plan in enumerate(plans):
        for ci, cell in enumerate(plan["cells"]):
            for c in settings.controllers:
                jobs.append({"plan": pi, "cell": ci, "traj": plan["traj"], "period_s": cell["period_s"],
                             "controller": c, "config_path": settings.config_path,
                             "transient_s": settings.transient_s, "duration_s": settings.duration_s,
                             "seed": settings.seed, "scenario": settings.scenario, "vehicle": settings.vehicle,
                             "run_root": root})
    workers = int(workers or os.cpu_count() or 1)
    t_start = time.perf_counter()
    results_by_job: list[Optional[dict]] = [None] * len(jobs)
    try:
        def record(_count: int, i: int, res: dict) -> None:
            results_by_job[i] = res
            if on_progress is not None:
                j = jobs[i]
                rmse = "-" if res.get("rmse_m") is None else f"{res['rmse_m']:.3f} m"
                mx = "-" if res.get("max_error_all_m") is None else f"{res['max_error_all_m']:.3f} m"
                done = sum(1 for r in results_by_job if r is not None)
                on_progress(f"[{done}/{len(jobs)}] {j['traj']} {j['period_s']:.2f} s {j['controller']}: RMSE {rmse}, "
                            f"max {mx}, {res['outcome']}"
                            + (f" ({res['abort_reason']})" if res.get("abort_reason") else "")
                            + f" ({res['wall_s']:.1f} s)")

        run_cells(jobs, _run_one, workers=1 if len(jobs) <= 1 else workers, on_done=record, in_order=True)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    wall = time.perf_counter() - t_start
    for plan in plans:
        for cell in plan["cells"]:
            cell["runs"] = {}
    for j, res in zip(jobs, results_by_job):
        plans[j["plan"]]["cells"][j["cell"]]["runs"][j["controller"]] = res
    from nrd import __version__

    results = {
        "benchmark": "nrd bench aggressive",
        "nrd_version": __version__,
        "command": command,
        "quick": settings.quick,
        "settings": {
            "vehicle": settings.vehicle, "scenario": settings.scenario, "seed": settings.seed,
            "duration_s": settings.duration_s, "transient_s": settings.transient_s,
            "controllers": list(settings.controllers), "config_path": settings.config_path or "configs/sim.yaml",
            "period_ratio": settings.ratio, "max_periods": settings.max_periods, "stop_limits": list(STOP_LIMITS),
            "px4": dataclasses.asdict(limits_px4),
            "limits": {
                "rate_limit_radps": [round(r, 4) for r in cfg.controller.rate_limit_radps],
                "tilt_limit_deg": cfg.controller.tilt_limit_deg,
                "thrust_range_n": [round(cfg.controller.thrust_min_n, 3), round(cfg.controller.thrust_max_n, 3)],
                "accept_max_rate_radps": round(cfg.vehicle.max_rate_radps, 4),
                "accept_max_tilt_deg": cfg.vehicle.max_tilt_deg,
                "accept_max_speed_mps": cfg.vehicle.max_speed_mps, "accept_max_acc_mps2": cfg.vehicle.max_acc_mps2,
                "guard_max_command_rate_radps": cfg.guard.max_command_rate_radps,
                "guard_max_tracking_error_m": cfg.guard.max_tracking_error_m,
                "geofence_min_ned_m": list(cfg.guard.geofence_min_ned_m),
                "geofence_max_ned_m": list(cfg.guard.geofence_max_ned_m),
            },
            "workers": workers,
        },
        "trajectories": plans,
        "flights": len(jobs),
        "all_completed": all(r is not None and r.get("outcome") == "completed" for r in results_by_job),
        "return_ground_contacts": sum(1 for r in results_by_job
                                      if ((r or {}).get("return_phase") or {}).get("hit_ground")),
        "wall_time_s": round(wall, 2),
        "config": _plain(cfg),
    }
    write_outputs(results, out)
    return results


# ---------------------------------------------------------------------------------------------- output


#: the figures: file name -> (x: cell key, x label, y: run key, y label, title)
PLOTS = {
    "rmse_vs_speed.png": ("peak_speed_mps", "peak speed [m/s]", "rmse_m", "RMSE [m]", "RMSE vs peak speed"),
    "max_error_vs_acc.png": ("peak_acc_mps2", "peak acceleration [m/s^2]", "max_error_m", "max error [m]",
                             "max error vs peak acceleration"),
}


def plot_rmse_vs_speed(results: Mapping, path: str | Path, *, dpi: int = 80, figure: str = "rmse_vs_speed.png"
                       ) -> Path:
    """A metric vs a reference peak (default RMSE vs peak speed), one line per controller, one panel per
    trajectory; flights that did not complete are crossed."""
    x_key, x_label, y_key, y_label, title_text = PLOTS[figure]
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nrd.bench.plots import _write_small_png, controller_color

    plans = [p for p in results["trajectories"] if p["cells"]]
    n = max(1, len(plans))
    cols = min(3, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    try:
        for ax in axes.flat[len(plans):]:
            ax.set_visible(False)
        for ax, plan in zip(axes.flat, plans):
            for c in results["settings"]["controllers"]:
                pts = [(cell[x_key], cell["runs"].get(c) or {}, cell["period_s"]) for cell in plan["cells"]]
                xs = [p for p, r, _ in pts if r.get(y_key) is not None]
                ys = [r[y_key] for p, r, _ in pts if r.get(y_key) is not None]
                color = controller_color(c)
                ax.plot(xs, ys, color=color, marker="o", linewidth=1.0, markersize=4, label=c)
                bad = [(p, r[y_key]) for p, r, _ in pts if r.get(y_key) is not None
                       and r.get("outcome") != "completed"]
                if bad:
                    ax.plot([b[0] for b in bad], [b[1] for b in bad], linestyle="none", marker="x", color=color,
                            markersize=8)
            stop = plan["infeasible"]
            title = f"{plan['label']}"
            if stop:
                why = ", ".join(v["limit"] for v in stop["violations"])
                title += f"\ninfeasible at {stop['period_s']:.2f} s ({why})"
            ax.set_title(title, fontsize=8)
            ax.set_xlabel(x_label)
            ax.set_ylabel(y_label)
            ax.set_yscale("log")
            ax.grid(True, which="both", linewidth=0.3)
            ax.legend(fontsize=7, loc="best")
            for cell in plan["cells"]:
                ax.annotate(f"{cell['period_s']:.2f} s", (cell[x_key], ax.get_ylim()[0]), fontsize=6,
                            color="gray", xytext=(0, 2), textcoords="offset points", ha="center")
        fig.suptitle(f"nrd bench aggressive: {title_text} (x = not completed)", fontsize=10)
        fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        fig.savefig(buf, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    _write_small_png(buf.getvalue(), path)
    return path


def write_outputs(results: dict, out_dir: str | Path) -> None:
    """results.json, table.md and the plots (:data:`PLOTS`) into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name in PLOTS:
        plot_rmse_vs_speed(results, out / name, figure=name)
    results["plot"] = "rmse_vs_speed.png"
    results["plots"] = list(PLOTS)
    (out / "results.json").write_text(json.dumps(results, indent=1, allow_nan=False) + "\n")
    (out / "table.md").write_text(render_table(results) + "\n" + render_notes(results) + "\n")


def _m(v: Optional[float]) -> str:
    return "-" if v is None else f"{v:.3f}"


def _outcome(run: Mapping) -> str:
    o = run.get("outcome") or "-"
    if o != "completed" and run.get("abort_reason"):
        o += f": {' '.join(str(run['abort_reason']).split())}"
    ret = run.get("return_phase") or {}
    if ret.get("hit_ground"):
        below = ret.get("ref_below_ground_m")
        o += (" (after tracking: the mission's return path" +
              (f" goes {below:.2f} m below the ground;" if below is not None and below > 0 else ";") +
              f" the vehicle reached the ground before landing, descending at up to {ret['max_descent_mps']:.1f} m/s)")
    return o


def table_rows(results: Mapping) -> list[list[str]]:
    """One row per flight: trajectory, period, peak speed, peak acc, controller, RMSE, max error, outcome."""
    rows = []
    for plan in results["trajectories"]:
        for cell in plan["cells"]:
            for c in results["settings"]["controllers"]:
                run = cell["runs"].get(c) or {}
                mx = run.get("max_error_m")
                if mx is None:
                    mx = run.get("max_error_all_m")
                rows.append([plan["label"], f"{cell['period_s']:.2f}", f"{cell['peak_speed_mps']:.2f}",
                             f"{cell['peak_acc_mps2']:.2f}", f"{cell['peak_rate_radps']:.2f}",
                             f"{cell['peak_tilt_deg']:.1f}", c, _m(run.get("rmse_m")), _m(mx), _outcome(run)])
    return rows


def render_table(results: Mapping) -> str:
    """The Markdown table: one line per flight."""
    head = ["trajectory", "period s", "peak speed m/s", "peak acc m/s^2", "peak rate rad/s", "peak tilt deg",
            "controller", "RMSE m", "max error m", "outcome"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * len(head)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in table_rows(results)]
    return "\n".join(lines)


def render_limits_table(results: Mapping) -> str:
    """Where each trajectory became infeasible and by which limit."""
    lines = ["| trajectory | feasible periods s | first infeasible period s | limit(s) exceeded there | "
             "shortest feasible period s |", "|---|---|---|---|---|"]
    for plan in results["trajectories"]:
        stop = plan["infeasible"]
        feas = ", ".join(f"{p:.2f}" for p in plan["feasible_periods_s"]) or "none"
        b = plan.get("boundary_period_s")
        bound = "-" if b is None else f"{b:.2f} ({', '.join(plan.get('binding_limits') or [])} just below)"
        if stop:
            why = "; ".join(v["text"].replace("|", "\\|") for v in stop["violations"])
            lines.append(f"| {plan['label']} | {feas} | {stop['period_s']:.2f} | {why} | {bound} |")
        else:
            lines.append(f"| {plan['label']} | {feas} | - | none within the schedule | {bound} |")
    return "\n".join(lines)


def render_notes(results: Mapping) -> str:
    s = results["settings"]
    lim = s["limits"]
    px = s["px4"]
    lines = [
        "",
        render_limits_table(results),
        "",
        f"- Periods P_k = P_0 x {s['period_ratio']:g}^k from the paper's (circles 3.14 s, lemniscates 6.28 s) "
        f"until the first period whose peak body rate, tilt or thrust (flatness, over the ramp and one period) "
        "exceeds the vehicle's limits; that period is not flown.  Shortest feasible period: bisection of the "
        "same check to 0.01 s between the last feasible and the first infeasible period.",
        "- Vehicle limits (barriers and acceptance): body rates "
        f"{', '.join(f'{r:.2f}' for r in lim['rate_limit_radps'])} "
        f"rad/s (MC_ROLLRATE_MAX {px['rollrate_max_degps']:g}, MC_PITCHRATE_MAX {px['pitchrate_max_degps']:g}, "
        f"MC_YAWRATE_MAX {px['yawrate_max_degps']:g} deg/s; stop rule |w| <= "
        f"{lim['accept_max_rate_radps']:.2f} rad/s), "
        f"tilt {lim['tilt_limit_deg']:g} deg (MPC_TILTMAX_AIR; the NR tilt barrier), thrust "
        f"{lim['thrust_range_n'][0]:g}..{lim['thrust_range_n'][1]:.2f} N (the vehicle thrust model's range) "
        "instead of the paper's 0.8 rad/s and 0.5..27 N.",
        f"- Guard: max_command_rate_radps {lim['guard_max_command_rate_radps']:g} rad/s, max_tracking_error_m "
        f"{lim['guard_max_tracking_error_m']:g} m, geofence {tuple(lim['geofence_min_ned_m'])}.."
        f"{tuple(lim['geofence_max_ned_m'])} m NED.",
        f"- RMSE and max error: 3D |p - r| after a {s['transient_s']:g} s transient of {s['duration_s']:g} s tracking "
        f"(RMSE: the summary's rmse_m; max: ticks.csv); an aborted flight's max error is over what it tracked. "
        "Outcome: the mission's (completed / aborted with the guard's reason); a vehicle that reaches the "
        "ground during the return phase after tracking (before NAV_LAND) is flagged as touched down. "
        f"Lockstep sitl_mock, vehicle `{s['vehicle']}`, scenario `{s['scenario']}`, seed {s['seed']}.",
    ]
    if results.get("quick"):
        lines.append("- QUICK run (2 trajectories x 2 periods, short tracking): not the benchmark's numbers.")
    return "\n".join(lines)


def render_docs(results: Mapping, docs_path: str | Path, out_dir: str | Path, command: Optional[str] = None) -> str:
    """``docs/aggressive.md``: how to regenerate, the flight table, the infeasibility table, the plot."""
    s = results["settings"]
    rel = Path(os.path.relpath(Path(out_dir).resolve(), Path(docs_path).resolve().parent))
    out = [
        "# Aggressive flight: the paper's trajectories at shrinking periods, with the vehicle's own limits",
        "",
        "Generated by `nrd bench aggressive`; do not edit by hand.  To regenerate this file, the plot and "
        f"`{Path(out_dir).as_posix()}/results.json`, run from the repository root:",
        "",
        "```sh",
        command or f"nrd bench aggressive --out {Path(out_dir).as_posix()} --write-docs {Path(docs_path).as_posix()}",
        "```",
        "",
        "Each trajectory is flown at shrinking periods by `nr` (the paper's controller), `nr-plus` and `px4-ff` "
        "with the NR barriers at the vehicle's limits (not the paper's 0.8 rad/s), until the trajectory is "
        "infeasible for the vehicle.",
        "",
        render_table(results),
        render_notes(results),
        "",
        f"This run: {results['flights']} flights, {results['wall_time_s']:.0f} s wall time with {s['workers']} "
        f"worker process(es); nrd {results['nrd_version']}.",
        "",
        "## Plots",
        "",
        "One panel per trajectory, one line per controller; a cross marks a flight that did not complete.",
        "",
    ]
    for name in results.get("plots", list(PLOTS)):
        out += [f"![{PLOTS[name][4]}]({(rel / name).as_posix()})", ""]
    return "\n".join(out)


# ------------------------------------------------------------------------------------------------- CLI


def _ratio(text: str) -> float:
    import argparse

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 < v < 1.0:
        raise argparse.ArgumentTypeError(f"{v:g} must lie strictly between 0 and 1 (the period shrinks each step)")
    return v


def _non_negative_float(text: str) -> float:
    import argparse

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (v >= 0.0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"{v:g} must be a non-negative finite number")
    return v


def _names(text: str) -> tuple[str, ...]:
    import argparse

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a comma-separated list of names")
    return names


def _cmd(args) -> int:
    """``nrd bench aggressive``: exit 0 when every flight completed, 1 when one aborted, 2 on bad input."""
    from nrd.cli_types import UserError, progress

    if args.quick and args.write_docs:
        raise UserError("--write-docs needs the full run (docs/aggressive.md holds the full table): drop --quick")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} exists and is not a directory; pass a directory")
    settings = make_settings(quick=args.quick, seed=args.seed, scenario=args.scenario, config_path=args.config,
                             trajectories=args.traj, controllers=args.controllers, duration_s=args.duration,
                             transient_s=args.transient, max_periods=args.max_periods)
    if args.ratio is not None:
        settings = dataclasses.replace(settings, ratio=args.ratio)
    cmd = f"nrd bench aggressive --out {args.out}" + (" --quick" if args.quick else "")
    for flag, val, default in (("--seed", args.seed, 1), ("--scenario", args.scenario, "realistic"),
                               ("--config", args.config, None), ("--ratio", args.ratio, None),
                               ("--duration", args.duration, None), ("--transient", args.transient, None),
                               ("--max-periods", args.max_periods, None)):
        if val != default:
            cmd += f" {flag} {val}"
    if args.traj:
        cmd += " --traj " + ",".join(args.traj)
    if args.controllers:
        cmd += " --controllers " + ",".join(args.controllers)
    if args.write_docs:
        cmd += " --write-docs" + ("" if args.write_docs == "docs/aggressive.md" else f" {args.write_docs}")
    results = run_aggressive_bench(settings, out, workers=args.workers, log_root=args.log_root, command=cmd,
                                   on_progress=None if args.json else progress)
    if args.write_docs:
        doc_path = Path(args.write_docs)
        doc_path.parent.mkdir(parents=True, exist_ok=True)
        doc_path.write_text(render_docs(results, doc_path, out, command=cmd) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(results))
    else:
        print(render_table(results))
        print(render_notes(results))
        print(f"wrote {out}/results.json, {out}/table.md, " + ", ".join(f"{out}/{n}" for n in results["plots"])
              + (f"; {args.write_docs}" if args.write_docs else "") + f" ({results['wall_time_s']:.1f} s wall)")
    return 0 if results["all_completed"] else 1


def add_parser(bench_sub) -> None:
    """Register ``nrd bench aggressive`` on the ``bench`` subparsers (called by :func:`nrd.bench.cli.add_parser`)."""
    from nrd.cli_types import positive_float, positive_int, seed

    p = bench_sub.add_parser("aggressive", help="the paper's trajectories at shrinking periods with the vehicle's own "
                                                "limits (nr, nr-plus, px4-ff) until infeasible")
    p.add_argument("--out", default="bench_out/aggressive", help="output directory (default bench_out/aggressive)")
    p.add_argument("--quick", action="store_true", help="2 trajectories x 2 periods x 3 controllers, 5 s tracking (CI)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--seed", type=seed, default=1, help="random seed, the same for every run (default 1)")
    p.add_argument("--scenario", default="realistic", help="sitl_mock scenario(s), comma-separated (default realistic)")
    p.add_argument("--workers", type=positive_int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--config", default=None, help="YAML config (default configs/sim.yaml); its limits are replaced "
                                                  "by the vehicle's")
    p.add_argument("--log-root", default=None, help="keep the flight logs here (default: a temporary directory)")
    p.add_argument("--ratio", type=_ratio, default=None,
                   help=f"period shrink factor per step, 0 < r < 1 (default {PERIOD_RATIO:g})")
    p.add_argument("--duration", type=positive_float, default=None,
                   help=f"tracking seconds per flight (default {FULL_DURATION_S:g}, quick {QUICK_DURATION_S:g})")
    p.add_argument("--transient", type=_non_negative_float, default=None,
                   help=f"seconds cut from the RMSE (default {FULL_TRANSIENT_S:g}, quick {QUICK_TRANSIENT_S:g})")
    p.add_argument("--max-periods", type=positive_int, default=None,
                   help="fly at most this many periods per trajectory (default: all feasible; quick 2)")
    p.add_argument("--traj", type=_names, default=None, help="comma-separated subset of "
                   + ", ".join(t.traj for t in TRAJECTORIES))
    p.add_argument("--controllers", type=_names, default=None,
                   help=f"comma-separated controllers (default {','.join(CONTROLLERS)})")
    p.add_argument("--write-docs", nargs="?", const="docs/aggressive.md", default=None, metavar="PATH",
                   help="also write the Markdown report (default PATH docs/aggressive.md; full run only)")
    p.set_defaults(func=_cmd)
