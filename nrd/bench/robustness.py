"""``nrd bench robustness``: every controller against disturbances and a vehicle that differs from its config (issue #11).

Each cell is one full mission in lockstep (:func:`nrd.app.runner.run_sim`: stream, OFFBOARD, arm, take-off,
settle, track, return, land, disarm) against sitl_mock's ``x500v2_paper`` in the ``realistic`` scenario with the
cell's sections composed over it, flown by ``nr``, ``nr-plus`` and ``px4-ff``.  The expected outcome of every cell
is the same: **completed, landed, disarmed** (:data:`EXPECTED`); anything else is reported as it happened (outcome,
abort reason, the errors up to then), never hidden.

Choices (and why):

* **Trajectories.**  Hover cells fly ``hover`` (0, 0, -1.25); mid-trajectory cells and every plant, link and
  pose condition fly the horizontal circle at the paper's 3.14 s period (0.8 m radius, 1.6 m/s): it moves at
  constant speed and turn rate, so a disturbance meets the same flight state whenever it lands, and its
  un-ramped start is the most demanding of the paper's rows (full 1.6 m/s from rest).
* **Disturbance time.**  Pushes, reference steps and the pose jump happen :data:`DISTURB_AFTER_S` s into the
  tracking phase (tracking starts at 14.0 s of sim time in this mission; the push is a scenario event on
  PX4's clock at :data:`T_TRACK_S` + that, and the measured time from the start of tracking is reported).
* **Position step = a step in the reference** (the hover point, or the circle's centre, jumps by 0.2 / 0.5 /
  1.0 m North): the classic step response, the same input for every controller, and it stays physical (the
  push already covers "the vehicle was moved"); the controllers see it T early through r(t+T), as they would
  a commanded jump.
* **Velocity kick = a push on the TRUE body** (scenario event ``push``, ``dv_mps`` North: impulse J = m dv on
  the true mass, spread over :data:`PUSH_DURATION_S` as a constant force, in the physics).
* **Un-ramped start**: the circle with ``ramp_s = 0`` (``make_trajectory(..., ramp_s=0)``): at the start of
  tracking the reference jumps from rest to the full 1.6 m/s.  **Start 0.5 m off**: the reference of the
  take-off and the settle is the start + 0.5 m North, so tracking begins with the vehicle 0.5 m off.
* **Actuators: the PLANT differs from the config** (the config's identified numbers, ``nr_plus.actuator_dead_s``
  / ``actuator_tau_s`` [thrust, p, q, r], stay as they are; ``nr`` and ``px4-ff`` have no lag model at all).
  Thrust-channel lag x0.5 / x2: ``vehicle.motor_tau_scale`` (the motor time constants: the thrust lag IS the
  motor's; the rate channels change with it, as identified by ``nrd bench identify`` on the scaled vehicle and
  reported).  Rate-channel dead time x2 and lag x2: an added dead time / first-order lag of the configured size
  between PX4's rate setpoint and its rate controller (``vehicle.actuator_dead_s`` / ``actuator_lag_s``), which
  every controller meets, px4-ff through PX4's own attitude loop.  Not flown: thrust dead time (configured 0, so
  x0.5 and x2 are the nominal plant) and rate channels x0.5 (a mock with less dead time or lag than PX4's own
  loop needs a different PX4 rate tuning, not an added element).
* Drag x0 / x3: ``vehicle.drag_scale``; mass +-20 %: ``vehicle.mass_scale``; thrust curve +-15 %:
  ``vehicle.thrust_scale``; unmodelled one-way latency 0 / 20 / 40 / 80 ms (both directions, jitter 1.5 ms as
  ``realistic``; 0 ms has none) and asymmetric (pose fresh: downlink 0; command late: uplink 80 ms); pose noise
  5 mm and 0.5 deg (1 sigma; velocity and rate noise as ``realistic``); a 10 cm pose jump North (scenario event
  ``pose_jump``: the reported position steps, the truth does not -- so the errors here, of the reported pose,
  show the jump and its recovery while the truth ends 10 cm off).

Numbers: RMSE (the summary's ``rmse_m``, of the received pose against the reference at the pose's own time) over
the WHOLE tracking phase (no transient cut: the start cells' error is the point), and the largest tick error
|p - r| in it (``ticks.csv`` ``err_m``).  The guard's tracking bound is 3 m as in ``nrd bench paper``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Optional

import numpy as np

from nrd.trajectories.base import output_at

__all__ = ["Cell", "CELLS", "QUICK_CELLS", "CONTROLLERS", "EXPECTED", "StepTrajectory", "cell_trajectory",
           "cell_scenario", "run_cell", "run_robustness", "render_markdown"]

CONTROLLERS = ("nr", "nr-plus", "px4-ff")
EXPECTED = "completes, landed, disarmed"
VEHICLE = "x500v2_paper"
HOVER = ("hover", None)
BASE = ("circle_horizontal", 3.14)
#: start of the tracking phase in sim (PX4 boot) time for this mission and config (measured: 14.01 s)
T_TRACK_S = 14.0
DISTURB_AFTER_S = 4.0
PUSH_DURATION_S = 0.1
FULL = 12.0  # tracking s
QUICK = 5.0
QUICK_DISTURB_AFTER_S = 2.0
#: the larger room of the ``kick2_circle_room`` cell (guard geofence, NED; height limits as configs/sim.yaml)
ROOM_6M = {"geofence_min_ned_m": (-6.0, -6.0, -3.0), "geofence_max_ned_m": (6.0, 6.0, 0.3)}
#: PX4's body-rate limit (MC_ROLLRATE_MAX / MC_PITCHRATE_MAX 220 deg/s), the box px4-ff flies in
PX4_RATE_LIMIT_RADPS = math.radians(220.0)
#: the realistic scenario's link latency each way (s) and jitter
REALISTIC_LATENCY_S, REALISTIC_JITTER_S = 0.0075, 0.0015


@dataclass(frozen=True)
class Cell:
    """One row of the matrix: what is different from the nominal flight."""

    key: str
    label: str
    group: str
    traj: tuple = BASE
    scenario: Mapping[str, Any] = field(default_factory=dict)  # sections composed over realistic
    step_ned_m: Optional[tuple] = None  # reference step at the disturbance time
    offset_start_ned_m: Optional[tuple] = None  # reference of take-off + settle shifted
    push_dv_mps: Optional[tuple] = None
    pose_jump_ned_m: Optional[tuple] = None
    ramp_s: Optional[float] = None  # None: the registry's ramp
    guard: Mapping[str, Any] = field(default_factory=dict)  # GuardConfig overrides (the room, for one cell)


def _latency(up_s: float, down_s: float) -> dict:
    def one(lat):
        return {"latency_s": lat, "jitter_s": REALISTIC_JITTER_S if lat > 0 else 0.0}
    return {"link": {"uplink": one(up_s), "downlink": one(down_s)}}


def _cells(nr_plus_dead: tuple, nr_plus_tau: tuple) -> dict[str, Cell]:
    rate_dead = (0.0, *nr_plus_dead[1:])
    rate_lag = (0.0, *nr_plus_tau[1:])
    cells = [Cell("nominal_hover", "nominal (realistic)", "nominal", HOVER),
             Cell("nominal_circle", "nominal (realistic)", "nominal", BASE)]
    for where, traj in (("hover", HOVER), ("circle", BASE)):
        for d in (0.2, 0.5, 1.0):
            cells.append(Cell(f"step{d:g}_{where}", f"reference step {d:g} m N", f"position step ({where})", traj,
                              step_ned_m=(d, 0.0, 0.0)))
        for v in (0.5, 1.0, 2.0):
            cells.append(Cell(f"kick{v:g}_{where}", f"push {v:g} m/s N", f"velocity kick ({where})", traj,
                              push_dv_mps=(v, 0.0, 0.0)))
    # the 2 m/s push mid-circle lands on the vehicle moving North at 1.58 m/s: inside the paper's 0.8 rad/s box even
    # the ideal stop (push_physics: 2.37 m, no reaction time) uses most of the 2.89 m to the 3 m fence; in a room
    # twice as large the same push shows whether the flow recovers, apart from whether it stops short enough
    cells.append(Cell("kick2_circle_room", "push 2 m/s N, geofence +-6 m N/E", "velocity kick (circle)", BASE,
                      push_dv_mps=(2.0, 0.0, 0.0), guard=ROOM_6M))
    cells += [
        Cell("unramped", "un-ramped start (1.6 m/s from rest)", "start", BASE, ramp_s=0.0),
        Cell("offset_start", "start 0.5 m off the reference", "start", BASE, offset_start_ned_m=(0.5, 0.0, 0.0)),
        Cell("motor_tau_x0.5", "motor time constants x0.5 (thrust lag x0.5)", "actuators", BASE,
             {"vehicle": {"motor_tau_scale": 0.5}}),
        Cell("motor_tau_x2", "motor time constants x2 (thrust lag x2)", "actuators", BASE,
             {"vehicle": {"motor_tau_scale": 2.0}}),
        Cell("rate_dead_x2", "rate dead time x2 (+{} ms p, q; +{} ms r)".format(
            *(round(v * 1000) for v in rate_dead[2:])), "actuators", BASE,
             {"vehicle": {"actuator_dead_s": list(rate_dead)}}),
        Cell("rate_lag_x2", "rate lag x2 (+{} ms p, q; +{} ms r first-order)".format(
            *(round(v * 1000) for v in rate_lag[2:])), "actuators", BASE,
             {"vehicle": {"actuator_lag_s": list(rate_lag)}}),
        Cell("drag_x0", "drag x0", "plant", BASE, {"vehicle": {"drag_scale": 0.0}}),
        Cell("drag_x3", "drag x3", "plant", BASE, {"vehicle": {"drag_scale": 3.0}}),
        Cell("mass+20", "mass +20 %", "plant", BASE, {"vehicle": {"mass_scale": 1.2}}),
        Cell("mass-20", "mass -20 %", "plant", BASE, {"vehicle": {"mass_scale": 0.8}}),
        Cell("thrust+15", "thrust curve +15 % (rotors stronger)", "plant", BASE, {"vehicle": {"thrust_scale": 1.15}}),
        Cell("thrust-15", "thrust curve -15 % (rotors weaker)", "plant", BASE, {"vehicle": {"thrust_scale": 0.85}}),
    ]
    for ms in (0, 20, 40, 80):
        cells.append(Cell(f"latency{ms}", f"one-way latency {ms} ms", "link", BASE, _latency(ms / 1e3, ms / 1e3)))
    cells += [
        Cell("latency_asym", "fresh pose (0 ms), late command (80 ms)", "link", BASE, _latency(0.08, 0.0)),
        Cell("noise", "pose noise 5 mm, 0.5 deg", "pose", BASE,
             {"estimator": {"pos_noise_std_m": [0.005] * 3, "att_noise_std_rad": [round(math.radians(0.5), 6)] * 3}}),
        Cell("pose_jump_hover", "pose jump 10 cm N", "pose", HOVER, pose_jump_ned_m=(0.1, 0.0, 0.0)),
        Cell("pose_jump_circle", "pose jump 10 cm N", "pose", BASE, pose_jump_ned_m=(0.1, 0.0, 0.0)),
    ]
    return {c.key: c for c in cells}


def _config_lags(cfg) -> tuple[tuple, tuple]:
    return tuple(cfg.nr_plus.actuator_dead_s), tuple(cfg.nr_plus.actuator_tau_s)


CELLS: dict[str, Cell] = _cells((0.0, 0.007, 0.007, 0.103), (0.013, 0.019, 0.019, 0.107))
#: ``--quick`` (CI): a hover push, a hover reference step, the un-ramped start, 40 ms latency, +20 % mass
QUICK_CELLS = ("kick1_hover", "step0.5_hover", "unramped", "latency40", "mass+20")


class StepTrajectory:
    """``inner`` with its position offset by ``before`` for t < ``t_step_s`` and by ``after`` from then on.

    Derivatives are the inner's (a step has none); every other attribute is the inner's.
    """

    def __init__(self, inner, t_step_s: float, after_ned_m=(0.0, 0.0, 0.0), before_ned_m=(0.0, 0.0, 0.0)):
        self.inner = inner
        self.t_step_s = float(t_step_s)
        self.after = np.asarray(after_ned_m, dtype=float)
        self.before = np.asarray(before_ned_m, dtype=float)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def _offset(self, t_s: float) -> np.ndarray:
        return self.after if t_s >= self.t_step_s else self.before

    def derivative_stack(self, t_s: float) -> np.ndarray:
        f = getattr(self.inner, "derivative_stack", None)
        out = np.array(f(t_s) if f is not None else self.inner.sample(t_s).stack(), dtype=float)
        out[0, :3] += self._offset(t_s)
        return out

    def sample(self, t_s: float):
        s = self.inner.sample(t_s)
        return dataclasses.replace(s, pos_ned_m=np.asarray(s.pos_ned_m, dtype=float) + self._offset(t_s))

    def output_at(self, t_s: float) -> tuple[float, float, float, float]:
        """r(t) with the step (the inner's ``output_at`` would be found through ``__getattr__`` without it: the
        tracking error measured against the un-stepped reference)."""
        x, y, z, yaw = output_at(self.inner, t_s)
        o = self._offset(t_s)
        return (x + float(o[0]), y + float(o[1]), z + float(o[2]), yaw)


def cell_trajectory(cell: Cell, disturb_after_s: float = DISTURB_AFTER_S):
    """The reference the cell flies (the registry's, un-ramped, stepped or shifted at the start)."""
    from nrd.trajectories import make_trajectory

    name, period = cell.traj
    traj = make_trajectory(name, period_s=period, ramp_s=cell.ramp_s)
    if cell.step_ned_m is not None:
        traj = StepTrajectory(traj, disturb_after_s, after_ned_m=cell.step_ned_m)
    if cell.offset_start_ned_m is not None:
        # the mission takes off to and settles at sample(0); tracking's first tick samples 0 too, the next > 0
        traj = StepTrajectory(traj, 1e-6, before_ned_m=cell.offset_start_ned_m)
    return traj


def cell_scenario(cell: Cell, disturb_after_s: float = DISTURB_AFTER_S) -> dict:
    """The scenario sections composed over ``realistic`` (events at T_TRACK_S + the disturbance time)."""
    sc = json.loads(json.dumps(dict(cell.scenario)))
    t = round(T_TRACK_S + disturb_after_s, 6)
    events = []
    if cell.push_dv_mps is not None:
        events.append({"t_s": t, "kind": "push", "dv_mps": list(cell.push_dv_mps), "duration_s": PUSH_DURATION_S})
    if cell.pose_jump_ned_m is not None:
        events.append({"t_s": t, "kind": "pose_jump", "offset_ned_m": list(cell.pose_jump_ned_m)})
    if events:
        sc["events"] = events
    return sc


def _write_cell_scenarios(cells, disturb_after_s: float, run_root: str) -> list:
    """Each cell's scenario file in ``run_root`` (written once, atomically: parallel flights read them)."""
    import os

    import yaml

    paths = []
    for cell in cells:
        sc = cell_scenario(cell, disturb_after_s)
        path = Path(run_root) / f"cell_{cell.key}.yaml"
        if sc and not path.exists():
            tmp = path.with_name(f".{path.name}.{os.getpid()}")
            tmp.write_text(yaml.safe_dump({"name": cell.key, **sc}), encoding="utf-8")
            os.replace(tmp, path)
        paths.append(path)
    return paths


def _read_ticks(path: Path) -> dict:
    """t of the first tracking tick (sim time) and the largest |p - r| while tracking."""
    import csv

    t0, emax = None, 0.0
    with open(path, newline="") as fh:
        for rec in csv.DictReader(fh):
            if rec["phase"] != "track":
                continue
            if t0 is None:
                t0 = float(rec["t_s"])
            e = float(rec["err_m"])
            if math.isfinite(e):
                emax = max(emax, e)
    return {"t_track_s": t0, "max_err_m": round(emax, 4) if t0 is not None else None}


def run_cell(cell: Cell, controller: str, *, duration_s: float, disturb_after_s: float, run_root: str,
             config: Optional[str] = None, seed: int = 1, app_cfg=None) -> dict:
    """Fly one (cell, controller); never raises (an error is a result).  ``app_cfg``: the loaded app config
    (the matrix loads it once, so every flight flies the same parameters), else ``config`` is loaded."""
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.bench.paper import bench_config

    t0 = time.perf_counter()
    res: dict = {"cell": cell.key, "controller": controller}
    try:
        cfg = bench_config(app_cfg if app_cfg is not None else load_app_config(config), 0.0)
        if cell.guard:
            cfg = dataclasses.replace(cfg, guard=dataclasses.replace(cfg.guard, **dict(cell.guard)))
        scenario = "realistic"
        sc = cell_scenario(cell, disturb_after_s)
        if sc:
            path = _write_cell_scenarios([cell], disturb_after_s, run_root)[0]
            scenario = f"realistic,{path}"
        s = run_sim(cfg, cell_trajectory(cell, disturb_after_s), controller, vehicle=VEHICLE, scenario=scenario,
                    duration_s=duration_s, seed=seed, run_root=run_root)
        res.update({k: s.get(k) for k in ("rmse_m", "outcome", "abort_reason", "landed", "disarmed",
                                          "max_abs_rate_rad_s")})
        res.update(_read_ticks(Path(s["log_dir"]) / "ticks.csv"))
        if res.get("t_track_s") is not None and (cell.push_dv_mps or cell.pose_jump_ned_m):
            res["disturbance_after_track_s"] = round(T_TRACK_S + disturb_after_s - res["t_track_s"], 3)
    except Exception as exc:  # reported, the bench goes on
        res.update({"rmse_m": None, "outcome": "error", "abort_reason": f"{type(exc).__name__}: {exc}"})
    res["passed"] = bool(res.get("outcome") == "completed" and res.get("landed") and res.get("disarmed"))
    res["wall_s"] = round(time.perf_counter() - t0, 2)
    return res


def _fly_cell(kw: dict, cell_controller: tuple) -> dict:
    cell, controller = cell_controller
    return run_cell(cell, controller, **kw)


def _ray_to_box_m(p, d, lo, hi) -> float:
    """Distance from ``p`` (inside the box [lo, hi]) along the unit vector ``d`` to the box's boundary."""
    t = math.inf
    for i in range(3):
        if d[i] > 1e-12:
            t = min(t, (hi[i] - p[i]) / d[i])
        elif d[i] < -1e-12:
            t = min(t, (lo[i] - p[i]) / d[i])
    return t


def push_physics(cell: Cell, app_cfg, disturb_after_s: float = DISTURB_AFTER_S) -> Optional[dict]:
    """What physics allows after the cell's push (None for other cells): the speed right after it (the reference's
    velocity at the push time, which the vehicle tracks to ~1 cm, plus dv), the shortest level stop from there
    (:func:`nrd.control.stopping.min_stop_distance_m`) inside the NR barrier box (the config's smallest rate limit,
    its thrust_max_n and mass) and inside PX4's 220 deg/s, and the room to the geofence along that velocity."""
    from nrd.control.stopping import min_stop_distance_m

    if cell.push_dv_mps is None:
        return None
    ref = cell_trajectory(cell, disturb_after_s).sample(disturb_after_s)
    v = np.asarray(ref.vel_ned_mps, dtype=float) + np.asarray(cell.push_dv_mps, dtype=float)
    speed = float(np.linalg.norm(v))
    c = app_cfg.controller
    guard = dataclasses.replace(app_cfg.guard, **dict(cell.guard)) if cell.guard else app_cfg.guard
    room = _ray_to_box_m(np.asarray(ref.pos_ned_m, dtype=float), v / speed, guard.geofence_min_ned_m,
                         guard.geofence_max_ned_m) if speed > 0 else math.inf
    nr_stop = min_stop_distance_m(speed, min(c.rate_limit_radps), c.mass_kg, c.thrust_max_n, c.gravity_mps2)
    px4_stop = min_stop_distance_m(speed, PX4_RATE_LIMIT_RADPS, c.mass_kg, c.thrust_max_n, c.gravity_mps2)
    return {"speed_after_mps": round(speed, 3), "room_to_fence_m": round(float(room), 3),
            "min_stop_nr_box_m": round(nr_stop, 3), "min_stop_px4_rates_m": round(px4_stop, 3),
            "nr_box_rate_radps": round(min(c.rate_limit_radps), 4)}


def identify_lag_plants(scales=(0.5, 2.0), work_dir: Optional[str] = None) -> dict:
    """``nrd bench identify`` on the x500v2_paper with its motor time constants scaled: {scale: fits}."""
    import tempfile

    import yaml

    from nrd.bench.identify import identify_vehicle
    from sitl_mock.vehicle import VEHICLES_DIR

    base = yaml.safe_load((VEHICLES_DIR / f"{VEHICLE}.yaml").read_text(encoding="utf-8"))
    out = {}
    with tempfile.TemporaryDirectory(dir=work_dir) as tmp:
        for s in (1.0, *scales):
            v = dict(base, motor_tau_up_s=base["motor_tau_up_s"] * s, motor_tau_down_s=base["motor_tau_down_s"] * s)
            p = Path(tmp) / f"{VEHICLE}_tau{s:g}.yaml"
            p.write_text(yaml.safe_dump(v), encoding="utf-8")
            r = identify_vehicle(str(p))
            out[f"{s:g}"] = {"dead_s": r["actuator_dead_s"], "tau_s": r["actuator_tau_s"]}
    return out


def run_robustness(*, quick: bool = False, config: Optional[str] = None, seed: int = 1,
                   cells: Optional[list[str]] = None, controllers=CONTROLLERS, out_dir: str | Path = "bench_out/robustness",
                   log_root: Optional[str] = None, command: str = "", identify: Optional[bool] = None,
                   on_progress: Optional[Callable[[str], None]] = None, workers: int = 1) -> dict:
    """Fly the matrix (``workers`` processes; 1: one flight after another); write ``results.json`` and
    ``robustness.md``."""
    from nrd.app.config import load_app_config
    from nrd.bench.matrix import run_cells
    from nrd.bench.paper import prepare_log_root

    app_cfg = load_app_config(config)  # once: a bad config fails here, and a file edited mid-run changes nothing
    dead, tau = _config_lags(app_cfg)
    table = _cells(dead, tau)
    keys = list(cells) if cells is not None else (list(QUICK_CELLS) if quick else list(table))
    unknown = [k for k in keys if k not in table]
    if unknown:
        raise ValueError(f"unknown cell(s) {', '.join(unknown)}; cells: {', '.join(table)}")
    duration, after = (QUICK, QUICK_DISTURB_AFTER_S) if quick else (FULL, DISTURB_AFTER_S)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run_root, tmp = prepare_log_root(log_root, "nrd-robustness-")
    t0 = time.perf_counter()
    jobs = [(key, c) for key in keys for c in controllers]
    n = len(jobs)

    def done(count: int, i: int, r: dict) -> None:
        if on_progress is not None:
            key, c = jobs[i]
            on_progress(f"[{count}/{n}] {key} {c}: {r.get('outcome')} rmse {r.get('rmse_m')} "
                        f"max {r.get('max_err_m')} ({r['wall_s']} s)")

    try:
        _write_cell_scenarios([table[k] for k in keys], after, run_root)  # before any worker reads them
        kw = dict(duration_s=duration, disturb_after_s=after, run_root=run_root, config=config, seed=seed,
                  app_cfg=app_cfg)
        # lockstep flights are independent and deterministic: the same results in any order; kept in table order
        flown = run_cells([(table[key], c) for key, c in jobs], functools.partial(_fly_cell, kw), workers=workers,
                          on_done=done)
        runs = {f"{key}|{c}": r for (key, c), r in zip(jobs, flown)}
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    flights_s = round(time.perf_counter() - t0, 1)
    ident = identify_lag_plants() if (identify if identify is not None else not quick) and \
        any(k.startswith("motor_tau") for k in keys) else None
    results = {
        "command": command, "quick": quick, "seed": seed, "vehicle": VEHICLE, "scenario_base": "realistic",
        "tracking_s": duration, "disturb_after_s": after, "t_track_s": T_TRACK_S, "push_duration_s": PUSH_DURATION_S,
        "hover": list(HOVER), "base": list(BASE), "expected": EXPECTED, "controllers": list(controllers),
        "configured_lag": {"actuator_dead_s": list(dead), "actuator_tau_s": list(tau)},
        "identified_motor_tau_plants": ident,
        "cells": {k: {"label": table[k].label, "group": table[k].group, "traj": list(table[k].traj),
                      "scenario": cell_scenario(table[k], after), "step_ned_m": table[k].step_ned_m,
                      "offset_start_ned_m": table[k].offset_start_ned_m, "ramp_s": table[k].ramp_s,
                      "guard": {g: list(v) for g, v in table[k].guard.items()},
                      "push_physics": push_physics(table[k], app_cfg, after)} for k in keys},
        "runs": runs, "workers": max(1, workers), "flights": len(runs), "flights_wall_s": flights_s,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    results["passed"] = sum(1 for r in runs.values() if r["passed"])
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    (out / "robustness.md").write_text(render_markdown(results) + "\n", encoding="utf-8")
    return results


def _m(v, digits: int = 3) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def _cell_text(r: Optional[Mapping]) -> str:
    if r is None:
        return " "
    head = f"{_m(r.get('rmse_m'))} / {_m(r.get('max_err_m'))}"
    if r.get("passed"):
        return f"{head} ok"
    why = r.get("abort_reason") or r.get("outcome")
    landed = "landed" if r.get("landed") else "not landed"
    armed = "disarmed" if r.get("disarmed") else "ARMED"
    return f"{head} **{r.get('outcome')}** ({why}; {landed}, {armed})"


def render_markdown(results: Mapping) -> str:
    """The matrix as markdown: one row per cell, per controller RMSE / max error (m) and the outcome."""
    ctrl = results["controllers"]
    base = results["base"]
    lines = ["# Robustness (`nrd bench robustness`)", "",
             "Regenerate (repository root; `--quick` is the CI-sized subset):", "", "```sh",
             results.get("command") or "nrd bench robustness --write-docs", "```", "",
             f"Every cell is one full mission in lockstep (take-off, settle, {results['tracking_s']:g} s tracking, "
             f"return, land, disarm) against sitl_mock's `{results['vehicle']}` in the `realistic` scenario with the "
             f"cell's change composed over it, seed {results['seed']}.  Expected outcome of every cell: "
             f"**{results['expected']}**.  Hover cells fly `hover`; the others the horizontal circle "
             f"({base[1]:g} s period, 0.8 m, 1.6 m/s).  Pushes, reference steps and pose jumps come "
             f"{results['disturb_after_s']:g} s into tracking.  Each entry: RMSE / max |p - r| in m over the whole "
             "tracking phase (no transient cut), then `ok` (= completed, landed, disarmed) or the outcome with "
             "the reason.  What each cell changes, and why it is done that way: `nrd/bench/robustness.py`.", "",
             "| group | cell | " + " | ".join(f"`{c}`" for c in ctrl) + " |", "|---|---|" + "---|" * len(ctrl)]
    for key, cell in results["cells"].items():
        where = "hover" if cell["traj"][0] == "hover" else "circle"
        cells = [_cell_text(results["runs"].get(f"{key}|{c}")) for c in ctrl]
        lines.append(f"| {cell['group']} | {cell['label']} ({where}) | " + " | ".join(cells) + " |")
    n = len(results["runs"])
    lines += ["", f"Passed (completed, landed, disarmed): {results['passed']} of {n} flights; per controller: " +
              ", ".join(f"`{c}` {sum(1 for k, r in results['runs'].items() if k.endswith('|' + c) and r['passed'])}"
                        f"/{sum(1 for k in results['runs'] if k.endswith('|' + c))}" for c in ctrl) + "."]
    pushes = {k: c for k, c in results["cells"].items() if c.get("push_physics")}
    if pushes:
        rate = next(iter(pushes.values()))["push_physics"]["nr_box_rate_radps"]
        lines += ["", "## Pushes: what physics allows", "",
                  "The shortest level stop from the speed right after the push (the reference's velocity at the push "
                  "time plus the kick; the vehicle tracks it to ~1 cm) when the body rate is bounded "
                  f"(`nrd.control.stopping`: bang-hold-bang tilt, thrust up to the NR box's, no reaction time), "
                  f"inside the NR barrier box ({rate:g} rad/s, which `nr` and `nr-plus` keep) and inside PX4's "
                  "220 deg/s (which `px4-ff` flies in), against the room to the geofence along that velocity.  "
                  "A stop longer than the room ends in the geofence abort for any controller kept in that box.", "",
                  "| cell | speed after m/s | room to fence m | min stop, NR box m | min stop, PX4 rates m |",
                  "|---|---|---|---|---|"]
        for k, c in pushes.items():
            pp = c["push_physics"]
            where = "hover" if c["traj"][0] == "hover" else "circle"
            flag = " **(> room)**" if pp["min_stop_nr_box_m"] > pp["room_to_fence_m"] else ""
            lines.append(f"| {c['label']} ({where}) | {pp['speed_after_mps']:.2f} | {pp['room_to_fence_m']:.2f} | "
                         f"{pp['min_stop_nr_box_m']:.2f}{flag} | {pp['min_stop_px4_rates_m']:.2f} |")
    lag = results["configured_lag"]
    lines += ["", "## Actuator cells: the plant, not the config",  "",
              f"The config's identified numbers (`nr_plus`, [thrust, p, q, r]): dead time "
              f"{[round(v * 1e3) for v in lag['actuator_dead_s']]} ms, lag {[round(v * 1e3) for v in lag['actuator_tau_s']]} "
              "ms; they stay as configured, the vehicle differs.  The thrust lag is the motors': the motor time "
              "constants are scaled (`vehicle.motor_tau_scale`).  Rate channels x2: an added dead time / first-order lag "
              "of the configured size before PX4's rate controller (`vehicle.actuator_dead_s` / `actuator_lag_s`), "
              "met by every controller.  Not flown: thrust dead time (configured 0 ms, so x0.5 and x2 are the "
              "nominal plant) and the rate channels at x0.5 (less lag than PX4's own loop would need a different "
              "PX4 rate tuning, not an added element)."]
    ident = results.get("identified_motor_tau_plants")
    if ident:
        lines += ["", "`nrd bench identify` on the vehicle with its motor time constants scaled (dead / lag, ms):", "",
                  "| motor tau | thrust | p | q | r |", "|---|---|---|---|---|"]
        for s, f in ident.items():
            lines.append(f"| x{s} | " + " | ".join(f"{d * 1e3:.0f} / {t * 1e3:.0f}"
                                                   for d, t in zip(f["dead_s"], f["tau_s"])) + " |")
    w = results.get("workers", 1)
    lines += ["", f"This run: {n} flights on {w} worker process(es), {results['wall_s']:.0f} s wall time."]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------- CLI


def _cmd(args) -> int:
    """``nrd bench robustness``: the matrix one flight after another; exit 1 if a flight errored."""
    import sys

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"nrd: error: --out {out} exists and is not a directory; pass a directory", file=sys.stderr)
        return 2
    if args.quick and args.write_docs:
        print("nrd: error: --write-docs needs the full matrix (docs/robustness.md holds it): drop --quick",
              file=sys.stderr)
        return 2
    cmd = f"nrd bench robustness --out {args.out}" + (" --quick" if args.quick else "")
    cmd += "" if args.seed == 1 else f" --seed {args.seed}"
    cmd += "" if args.config is None else f" --config {args.config}"
    if args.write_docs:
        cmd += " --write-docs" + ("" if args.write_docs == "docs/robustness.md" else f" {args.write_docs}")
    from nrd.cli_types import default_workers as _default_workers

    cells = [c.strip() for c in args.cells.split(",") if c.strip()] if args.cells else None
    try:
        results = run_robustness(quick=args.quick, config=args.config, seed=args.seed, cells=cells, out_dir=out,
                                 log_root=args.log_root, command=cmd, workers=_default_workers(args.workers),
                                 on_progress=None if args.json else (lambda s: print(s, file=sys.stderr, flush=True)))
    except ValueError as exc:
        print(f"nrd: error: {exc}", file=sys.stderr)
        return 2
    md = render_markdown(results)
    if args.write_docs:
        doc = Path(args.write_docs)
        doc.parent.mkdir(parents=True, exist_ok=True)
        doc.write_text(md + "\n", encoding="utf-8")
        doc.with_name(doc.stem + "_results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(results))
    else:
        print(md)
        print(f"wrote {out}/results.json and {out}/robustness.md" +
              (f"; {args.write_docs} and its _results.json" if args.write_docs else ""))
    return 1 if any(r.get("outcome") == "error" for r in results["runs"].values()) else 0


def add_parser(bench_sub) -> None:
    """``nrd bench robustness [--quick] [--json] [--out DIR] [--write-docs [PATH]]``."""
    from nrd.cli_types import add_matrix_arguments

    p = bench_sub.add_parser("robustness", help="disturbances, un-ramped/offset starts, actuator/plant/link/pose "
                                                "errors: nr, nr-plus, px4-ff, each a full mission (issue #11)")
    add_matrix_arguments(p, "robustness", quick_cells=len(QUICK_CELLS), quick_s=QUICK)
    p.set_defaults(func=_cmd)
