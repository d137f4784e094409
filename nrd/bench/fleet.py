"""``nrd bench fleet [--quick] [--json] [--write-docs]``: fleets flown on every plant, into docs/fleet.md.

Runs (each a row of ``runs`` with ``vehicles`` {name: outcome, landed, disarmed, rmse_m, tick_p99_ms},
``min_separation_m``, ``planned_separation_m``, ``single_vehicle_rmse_m``):

* sitl_mock in lockstep: circle3 and crossing3 nominal; a link loss, a pose loss and a geofence breach (an upward
  push) on bravo; a plan that breaks the separation (refused before anything arms);
* sitl_mock in real time (one mock process for the fleet): circle3, crossing3, circle3 on motion capture; the
  circle with N = 1, 2, 3, 4 vehicles (per-vehicle tick p99: one vehicle's load never stalls another's tick), and
  N = 3 with bravo's link lossy (link_lossy: 5 % loss, duplicates, reordering, garbage);
* real PX4 SITL (three SIH instances side by side, where ``NRD_PX4_SITL`` names it): circle3 and crossing3.

Every fleet's per-vehicle RMSE stands beside the single-vehicle figure of the same trajectory on the same plant
(``nrd sim`` / ``nrd fly`` of it alone).  ``--quick``: 6 s of tracking and no PX4 (and N up to 3).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Optional

import yaml

__all__ = ["run_fleet_bench", "render_docs", "add_parser"]

DOCS = Path(__file__).resolve().parents[2] / "docs" / "fleet.md"
BEGIN, END = "<!-- nrd bench fleet: begin -->", "<!-- nrd bench fleet: end -->"


def _row(name: str, plant: str, s: Optional[dict], *, single: Optional[float] = None, fault: str = "",
         refused: Optional[str] = None, n: Optional[int] = None) -> dict:
    if s is None:
        return {"name": name, "plant": plant, "fault": fault, "outcome": "refused", "refused": refused,
                "vehicles": {}, "min_separation_m": None, "planned_separation_m": None, "single_vehicle_rmse_m": single,
                "n": n}
    keep = ("outcome", "landed", "disarmed", "rmse_m", "truth_rmse_m", "tick_p99_ms", "abort_reason")
    return {"name": name, "plant": plant, "fault": fault, "outcome": s["outcome"],
            "vehicles": {k: {f: v.get(f) for f in keep} for k, v in s["vehicles"].items()},
            "min_separation_m": s["min_separation_m"], "planned_separation_m": s["planned_separation_m"],
            "breach": s.get("breach"), "aborted_by": s.get("aborted_by"), "single_vehicle_rmse_m": single,
            "n": n or len(s["vehicles"]), "run_dir": s.get("run_dir")}


def _fault_file(out: Path, name: str, bravo: dict) -> Path:
    from nrd.app.config import CONFIGS_DIR
    from nrd.fleet.config import FLEETS_DIR

    data = yaml.safe_load((FLEETS_DIR / "circle3.yaml").read_text())
    data["name"] = name
    for v in data["vehicles"]:
        v["config"] = str(CONFIGS_DIR / f"{v['config']}.yaml")
        if v["name"] == "bravo":
            v.update(bravo)
    path = out / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def ring_file(out: Path, n: int, *, bravo: Optional[dict] = None) -> Path:
    """N vehicles on circle_horizontal at phases i/N, each powered up 1.0 m outside the circle on its own radius."""
    from nrd.app.config import CONFIGS_DIR

    names = ["alpha", "bravo", "charlie", "delta", "echo", "foxtrot"]
    vehicles = []
    for i in range(n):
        a = 2.0 * math.pi * i / n
        v = {"name": names[i], "config": str(CONFIGS_DIR / "sim.yaml"), "target_system": i + 1,
             "origin_room_ned_m": [round(1.8 * math.cos(a), 4), round(1.8 * math.sin(a), 4), 0.0], "phase": i / n}
        if i == 1 and bravo:
            v.update(bravo)
        vehicles.append(v)
    data = {"name": f"ring{n}" + ("_link" if bravo else ""), "trajectory": "circle_horizontal", "controller": "nr",
            "min_separation_m": 0.5, "guard_separation_m": 0.3, "vehicles": vehicles}
    path = out / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _push_up(out: Path) -> str:
    path = out / "push_up.yaml"
    path.write_text(yaml.safe_dump({"name": "push_up", "description": "a 3 m/s upward push 18 s after boot",
                                    "expects": "the vehicle leaves its geofence", "outcome": "guard_geofence",
                                    "events": [{"t_s": 18.0, "kind": "push", "dv_mps": [0.0, 0.0, -3.0],
                                                "duration_s": 0.1}]}))
    return str(path)


def _single_sim(traj_name: str, scale: float, dur: float, out: Path) -> float:
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    return run_sim(load_app_config("sim"), make_trajectory(traj_name, scale=scale), "nr", duration_s=dur,
                   run_root=out / "single")["rmse_m"]


def _single_fly(traj_name: str, scale: float, dur: float, out: Path, *, config: str = "sim",
                connect: Optional[str] = None) -> float:
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_fly
    from nrd.trajectories import make_trajectory

    return run_fly(load_app_config(config), make_trajectory(traj_name, scale=scale), "nr", connect=connect,
                   duration_s=dur, run_root=out / "single")["rmse_m"]


def _sim_rows(out: Path, dur: float, progress) -> list[dict]:
    from nrd.fleet.config import load_fleet
    from nrd.fleet.plan import SeparationPlanError
    from nrd.fleet.runner import run_fleet_sim

    plant = "sitl_mock (lockstep)"
    single = {"circle3": _single_sim("circle_horizontal", 1.0, dur, out),
              "crossing3": _single_sim("lemniscate_horizontal", 2.0, dur, out)}
    rows = []
    for name in ("circle3", "crossing3"):
        progress(f"sim {name}")
        rows.append(_row(name, plant, run_fleet_sim(load_fleet(name), duration_s=dur, run_root=out),
                         single=single[name]))
    faults = [("link loss (link_blackout on bravo)", {"scenario": "link_blackout"}),
              ("pose loss (pose_dropout on bravo)", {"scenario": "pose_dropout"}),
              ("geofence (bravo pushed up through its fence)",
               {"scenario": _push_up(out), "overrides": {"guard": {"geofence_min_ned_m": [-3.0, -3.0, -1.45]}}})]
    for i, (fault, bravo) in enumerate(faults):
        progress(f"sim circle3 + {fault}")
        s = run_fleet_sim(load_fleet(_fault_file(out, f"circle3_fault{i}", bravo)), duration_s=max(dur, 8.0),
                          run_root=out)
        rows.append(_row("circle3", plant, s, single=single["circle3"], fault=fault))
    bad = _fault_file(out, "circle3_too_close", {"origin_room_ned_m": [1.8, 0.3, 0.0]})
    try:
        run_fleet_sim(load_fleet(bad), duration_s=dur, run_root=out)
        rows.append(_row("circle3_too_close", plant, None, fault="plan: bravo's ground 0.3 m from alpha's",
                         refused="NOT REFUSED"))
    except SeparationPlanError as exc:
        rows.append(_row("circle3_too_close", plant, None, fault="plan: bravo's ground 0.3 m from alpha's",
                         refused=str(exc)))
    return rows


def _realtime_rows(out: Path, dur: float, quick: bool, progress) -> list[dict]:
    from nrd.fleet.config import load_fleet
    from nrd.fleet.runner import run_fleet_fly

    plant = "sitl_mock (real time)"
    single = _single_fly("circle_horizontal", 1.0, dur, out)
    rows = []
    for name, sv in (("circle3", single), ("crossing3", _single_fly("lemniscate_horizontal", 2.0, dur, out)),
                     ("circle3_mocap", None)):
        progress(f"real time {name}")
        rows.append(_row(name, plant, run_fleet_fly(load_fleet(name), duration_s=dur, run_root=out), single=sv))
    for n in ((1, 3) if quick else (1, 2, 3, 4)):
        progress(f"real time ring of {n}")
        rows.append(_row(f"ring{n}", plant, run_fleet_fly(load_fleet(ring_file(out, n)), duration_s=dur,
                                                          run_root=out), single=single, n=n))
    progress("real time ring of 3, bravo's link lossy")
    s = run_fleet_fly(load_fleet(ring_file(out, 3, bravo={"scenario": "link_lossy"})), duration_s=dur,
                      run_root=out)
    rows.append(_row("ring3", plant, s, single=single, n=3, fault="bravo's link lossy (link_lossy)"))
    return rows


def _px4_rows(out: Path, dur: float, progress) -> list[dict]:
    from nrd.bench.px4_sitl import Px4Sitl, px4_instances, px4_sitl_unavailable
    from nrd.fleet.config import load_fleet
    from nrd.fleet.runner import run_fleet_fly

    why = px4_sitl_unavailable()
    if why:
        return [{"name": "px4", "plant": "PX4 SITL (SIH)", "skipped": why}]
    plant = "PX4 SITL (SIH), three instances"
    rows = []
    singles = {}
    with Px4Sitl(run_dir=out / "px4-single") as px4:
        px4.wait_ready()
        progress("px4 single vehicle")
        singles["circle3_px4"] = _single_fly("circle_horizontal", 1.0, dur, out, config="sih", connect=px4.connect)
        singles["crossing3_px4"] = _single_fly("lemniscate_horizontal", 2.0, dur, out, config="sih",
                                               connect=px4.connect)
    for name in ("circle3_px4", "crossing3_px4"):
        with px4_instances(3, out / f"px4-{name}") as px4s:
            links = {v: (p.connect, p.system_id) for v, p in zip(("alpha", "bravo", "charlie"), px4s)}
            progress(f"px4 {name} on instances {', '.join(str(p.instance) for p in px4s)}")
            s = run_fleet_fly(load_fleet(name, links=links), duration_s=dur, run_root=out)
        rows.append(_row(name, plant, s, single=singles[name]))
    return rows


def run_fleet_bench(*, quick: bool = False, out_dir="bench_out/fleet", px4: bool = True, progress=None) -> dict:
    """Every run above; the results dict (``runs``, ``quick``, ``duration_s``, ``wall_time_s``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda text: None)
    dur = 6.0 if quick else 20.0
    t0 = time.monotonic()
    runs = _sim_rows(out, dur, say) + _realtime_rows(out, dur, quick, say)
    if px4 and not quick:
        runs += _px4_rows(out, dur, say)
    return {"runs": runs, "quick": quick, "duration_s": dur, "wall_time_s": round(time.monotonic() - t0, 1)}


def _fmt(v, spec=".3f") -> str:
    return "-" if v is None else format(v, spec)


def render_docs(results: dict, command: str) -> str:
    """The generated block of docs/fleet.md: one table row per vehicle of every run."""
    lines = [f"Generated by `{command}` ({results['wall_time_s']:.0f} s wall, {results['duration_s']:g} s of "
             "tracking per flight, controller nr).  RMSE after the 5 s transient, each vehicle against its own "
             "reference; single = the same trajectory flown alone on the same plant.", "",
             "| plant | fleet | fault | outcome | vehicle | RMSE m | single m | landed / disarmed | tick p99 ms | "
             "min sep. m | planned m |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results["runs"]:
        if r.get("skipped"):
            lines.append(f"| {r['plant']} | - | - | skipped: {r['skipped']} | | | | | | | |")
            continue
        if not r["vehicles"]:
            lines.append(f"| {r['plant']} | {r['name']} | {r['fault']} | **{r['outcome']}**: "
                         f"{(r.get('refused') or '').split(': ', 2)[-1]} | - | | | nothing armed | | | |")
            continue
        for i, (name, v) in enumerate(r["vehicles"].items()):
            first = i == 0
            lines.append(
                f"| {r['plant'] if first else ''} | {r['name'] if first else ''} | {r['fault'] if first else ''} | "
                f"{v['outcome']}{' (' + v['abort_reason'].split(':')[0] + ')' if v.get('abort_reason') else ''} | "
                f"{name} | {_fmt(v.get('rmse_m'))} | {_fmt(r['single_vehicle_rmse_m']) if first else ''} | "
                f"{v.get('landed')} / {v.get('disarmed')} | {_fmt(v.get('tick_p99_ms'), '.2f')} | "
                f"{_fmt(r['min_separation_m']) if first else ''} | {_fmt(r['planned_separation_m']) if first else ''} |")
    return "\n".join(lines)


def write_docs(results: dict, command: str, path: Path = DOCS) -> Path:
    from nrd.bench.matrix import replace_docs_block

    block = render_docs(results, command)
    text = path.read_text(encoding="utf-8") if path.exists() else "# Fleets\n\n"
    new = replace_docs_block(text, BEGIN, END, block)
    path.write_text(new if new is not None else f"{text.rstrip()}\n\n{BEGIN}\n{block}\n{END}\n", encoding="utf-8")
    return path


def _cmd(args) -> int:
    from nrd.cli_types import progress

    results = run_fleet_bench(quick=args.quick, out_dir=args.out, px4=not args.no_px4,
                              progress=None if args.json else progress)
    (Path(args.out) / "results.json").write_text(json.dumps(results, indent=2, default=str))
    if args.write_docs:
        cmd = "nrd bench fleet" + (" --quick" if args.quick else "") + " --write-docs"
        write_docs(results, cmd)
    if args.json:
        print(json.dumps(results, default=str))
    else:
        print(render_docs(results, "nrd bench fleet"))
    ok = all(r.get("skipped") or r["outcome"] == "refused" or all(
        v["landed"] and v["disarmed"] for v in r["vehicles"].values()) for r in results["runs"])
    return 0 if ok else 1


def add_parser(bench_sub) -> None:
    p = bench_sub.add_parser("fleet", help="fleets on sitl_mock (lockstep, real time) and three PX4 SITL instances: "
                                           "completion, landing, RMSE beside one vehicle's, separation, tick p99")
    p.add_argument("--quick", action="store_true", help="6 s flights, no PX4, N up to 3")
    p.add_argument("--no-px4", action="store_true", help="skip the PX4 SITL runs")
    p.add_argument("--out", default="bench_out/fleet", help="output directory (runs, results.json)")
    p.add_argument("--write-docs", action="store_true", help="write the table into docs/fleet.md")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd)
