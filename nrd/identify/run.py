"""``nrd identify``: fly the identification mission, fit, write the vehicle's config (the imperative shell).

Real time over ``connect`` (PX4 SITL, hardware), or the embedded sitl_mock when there is none (as ``nrd fly``);
``lockstep``: sitl_mock in-process, faster than real time (benchmarks and tests).  The flight is an ordinary
mission (take-off, settle, the sequence of :mod:`nrd.identify.plan` as its tracking part, return, land) under the
ordinary guard; its record goes to ``identify.csv`` beside the flight log.  A flight that did not complete, or one
that identified nothing, writes no config (the result says why); a number whose fit fails its quality gate keeps
the base config's value, said in the result's warnings and in the config's comments, the others are written.
"""

from __future__ import annotations

import csv
import datetime as _dt
from pathlib import Path
from typing import Callable, Optional

import yaml

__all__ = ["run_identify", "IDENTIFY_CSV"]

IDENTIFY_CSV = "identify.csv"


def _flight(cfg, *, connect, lockstep, vehicle, scenario, seed, run_root, on_progress):
    from nrd.app.runner import run_fly, run_sim
    from nrd.controllers.registry import make_controller
    from nrd.identify.excite import ExcitationController
    from nrd.identify.plan import HOVER_HEIGHT_M, excitations, reference

    s = cfg.identify
    st = cfg.mission.start_ned_m
    traj = reference(s, (st[0], st[1], st[2] - HOVER_HEIGHT_M))
    ctl = ExcitationController(make_controller(s.controller, cfg), excitations(s))
    kw = dict(duration_s=traj.duration_s, run_root=run_root, vehicle=vehicle, scenario=scenario,
              on_progress=on_progress)
    if lockstep:
        summary = run_sim(cfg, traj, ctl, seed=seed, **kw)
    else:
        summary = run_fly(cfg, traj, ctl, connect=connect, **kw)
    return summary, ctl


def _write_record(path: Path, rows) -> None:
    from nrd.identify.excite import RECORD_COLUMNS

    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(RECORD_COLUMNS)
        w.writerows(rows)


def run_identify(cfg, *, config_path: Optional[str] = None, out: Optional[Path] = None,
                 connect: Optional[str] = None, lockstep: bool = False, vehicle: Optional[str] = None,
                 scenario: Optional[str] = None, seed: Optional[int] = None, mass_kg: Optional[float] = None,
                 thrust_known: bool = False, run_root="runs",
                 on_progress: Optional[Callable[[str], None]] = None) -> dict:
    """Fly, fit, and write ``out`` when every number passes; the report dict (``ok``, ``problems``, numbers)."""
    from nrd.identify.analyze import analyze
    from nrd.identify.writer import identified_sections, render_config

    if thrust_known and mass_kg is not None:
        raise ValueError("give one of --mass (then the thrust curve's scale is identified) or --thrust-known (then "
                         "the mass is), not both")
    mass = float(mass_kg) if mass_kg is not None else float(cfg.vehicle.mass_kg)
    summary, ctl = _flight(cfg, connect=connect, lockstep=lockstep, vehicle=vehicle, scenario=scenario, seed=seed,
                           run_root=run_root, on_progress=on_progress)
    log_dir = Path(summary.get("log_dir") or run_root)
    if ctl.rows:
        _write_record(log_dir / IDENTIFY_CSV, ctl.rows)
    report = {"ok": False, "flight": {k: summary.get(k) for k in ("outcome", "abort_reason", "landed", "disarmed",
                                                                  "log_dir", "vehicle", "connect", "refused")},
              "record": str(log_dir / IDENTIFY_CSV), "records": len(ctl.rows), "out": None}
    if summary.get("outcome") != "completed":
        report["problems"] = [f"the identification flight did not complete ({summary.get('outcome')}: "
                              f"{summary.get('abort_reason')}); nothing was fitted or written"]
        return report
    result = analyze(ctl.rows, cfg.identify, cfg.thrust_model(), mass, thrust_known=thrust_known)
    report.update(result.to_dict())
    report["problems"] = list(result.problems)
    if result.problems:
        return report
    base = yaml.safe_load(Path(config_path).read_text(encoding="utf-8")) if config_path else _default_base()
    data, notes = identified_sections(base, result, cfg, mass_kg=mass, thrust_known=thrust_known)
    when = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    header = (f"Identified by nrd identify on {when}\n"
              f"vehicle: {summary.get('vehicle')} over {summary.get('connect') or 'lockstep sitl_mock'}; "
              f"base config: {config_path or 'configs/sim.yaml'}\n"
              f"flight log: {log_dir} (record {IDENTIFY_CSV}); numbers with their 95 % intervals in the comments"
              + "".join(f"\nnot identified, the base config's value kept: {w}" for w in result.warnings))
    text = render_config(data, notes, header)
    from nrd.app.config import AppConfig
    from nrd.core.config import from_mapping

    from_mapping(AppConfig, yaml.safe_load(text), source=str(out or "identified config"))  # it must load
    if out is not None:
        Path(out).write_text(text, encoding="utf-8")
        report["out"] = str(out)
    report["ok"] = True
    report["config_text"] = text
    return report


def _default_base() -> dict:
    from nrd.app.config import DEFAULT_CONFIG

    return yaml.safe_load(DEFAULT_CONFIG.read_text(encoding="utf-8"))
