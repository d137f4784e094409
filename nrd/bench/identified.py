"""``nrd bench identified``: does ``nrd identify`` give nr-plus back its accuracy on a vehicle its config is wrong
about?  In lockstep against sitl_mock, the ``realistic`` scenario (pose noise, 15 ms link, wind and gusts).

1. identify the validation airframe (configs/vehicles/validation/x500v2_perturbed.yaml: +20 % mass, 3x slower
   motors, 3x drag; nothing of it told to the identifier), and the nominal x500 v2 as a control;
2. fly nr-plus on the lemniscate (20 s of tracking) on the perturbed airframe with: the shipped config (the
   nominal numbers), the identified config, and the true numbers (mass, drag from the airframe file, the lags of
   ``nrd bench identify`` on the airframe's own PX4 inner loop); and on the nominal airframe with the shipped and
   the identified config.

RMSE against the embedded truth (``truth_rmse_m``) and against the measured pose, after the 5 s transient.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Optional

__all__ = ["bench_identified", "format_identified", "add_parser", "PERTURBED"]

PERTURBED = "configs/vehicles/validation/x500v2_perturbed.yaml"


def _repo_path(rel: str) -> str:
    from nrd.app.config import CONFIGS_DIR

    return str(CONFIGS_DIR.parent / rel)


def _true_config(cfg, vehicle_path: str):
    """The config with the airframe file's own numbers (the 'true numbers' row)."""
    from nrd.bench.identify import identify_vehicle
    from sitl_mock.vehicle import load_vehicle

    model = load_vehicle(vehicle_path)
    lags = identify_vehicle(vehicle_path)
    m = float(model.mass_kg)
    drag = tuple(float(d) for d in model.drag_linear_n_per_mps)
    return dataclasses.replace(
        cfg, vehicle=dataclasses.replace(cfg.vehicle, mass_kg=m),
        controller=dataclasses.replace(cfg.controller, mass_kg=m),
        nr_plus=dataclasses.replace(cfg.nr_plus, actuator_dead_s=tuple(lags["actuator_dead_s"]),
                                    actuator_tau_s=tuple(lags["actuator_tau_s"]), drag_n_per_mps=drag))


def _identify_job(args) -> dict:
    vehicle, scenario, seed, out, run_root = args
    from nrd.app.config import load_app_config
    from nrd.identify.run import run_identify

    cfg = load_app_config()
    t0 = time.perf_counter()
    rep = run_identify(cfg, lockstep=True, vehicle=vehicle, scenario=scenario, seed=seed, out=Path(out),
                       run_root=run_root)
    rep.pop("config_text", None)
    rep["wall_s"] = round(time.perf_counter() - t0, 1)
    return rep


def _fly_job(args) -> dict:
    label, config, true_vehicle, vehicle, scenario, seed, duration_s, run_root = args
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    cfg = load_app_config(config)
    if true_vehicle:
        cfg = _true_config(cfg, vehicle)
    s = run_sim(cfg, make_trajectory("lemniscate"), "nr-plus", vehicle=vehicle, scenario=scenario, seed=seed,
                duration_s=duration_s, run_root=run_root)
    return {"row": label, "outcome": s.get("outcome"), "abort_reason": s.get("abort_reason"),
            "rmse_m": s.get("rmse_m"), "truth_rmse_m": s.get("truth_rmse_m"), "max_err_m": s.get("max_err_m")}


def bench_identified(out_dir: Path, *, scenario: str = "realistic", seed: int = 1, duration_s: float = 20.0,
                     workers: Optional[int] = None) -> dict:
    """The identification and closed-loop rows of the module docstring; configs written in ``out_dir``."""
    from nrd.bench.matrix import run_cells

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = str(out_dir / "runs")
    pert = _repo_path(PERTURBED)
    t0 = time.perf_counter()
    jobs = [(pert, scenario, seed, str(out_dir / "perturbed_identified.yaml"), runs),
            (None, scenario, seed, str(out_dir / "nominal_identified.yaml"), runs)]
    idents = run_cells(jobs, _identify_job, workers=workers, in_order=True, always_pool=True)
    flights = [("nominal airframe, shipped config", None, False, None),
               ("nominal airframe, identified config", str(out_dir / "nominal_identified.yaml"), False, None),
               ("perturbed airframe, shipped config (nominal numbers)", None, False, pert),
               ("perturbed airframe, identified config", str(out_dir / "perturbed_identified.yaml"), False, pert),
               ("perturbed airframe, true numbers", None, True, pert)]
    ok = {None: True, str(out_dir / "nominal_identified.yaml"): idents[1]["ok"],
          str(out_dir / "perturbed_identified.yaml"): idents[0]["ok"]}
    todo = [(lbl, c, tv, v, scenario, seed, duration_s, runs) for lbl, c, tv, v in flights if ok[c]]
    rows = run_cells(todo, _fly_job, workers=workers, in_order=True, always_pool=True)
    return {"scenario": scenario, "seed": seed, "duration_s": duration_s,
            "identify": {"perturbed": idents[0], "nominal": idents[1]}, "flights": rows,
            "wall_s": round(time.perf_counter() - t0, 1)}


def _f(v, fmt=".4f") -> str:
    return "-" if v is None else f"{v:{fmt}}"


def format_identified(r: dict) -> str:
    """Markdown: the identified numbers against the truth, then the closed-loop table."""
    from nrd.bench.identify import identify_vehicle

    lines = [f"Lockstep, scenario `{r['scenario']}`, seed {r['seed']}, nr-plus on the lemniscate, "
             f"{r['duration_s']:g} s of tracking after the 5 s transient.", "",
             "| airframe | number | identified (95 % interval) | truth |", "|---|---|---|---|"]
    truth = {"perturbed": identify_vehicle(_repo_path(PERTURBED)), "nominal": identify_vehicle("x500v2_paper")}
    mass = {"perturbed": 2.03, "nominal": 1.69}
    drag = {"perturbed": 0.75, "nominal": 0.248}
    for key in ("perturbed", "nominal"):
        rep = r["identify"][key]
        if not rep.get("ok"):
            lines.append(f"| {key} | refused | {'; '.join(rep.get('problems') or [])} | |")
            continue
        s = rep["thrust_scale"]
        lines.append(f"| {key} | thrust scale s (mass given 1.69 kg) | {s['value']:.4f} [{s['lo']:.4f}, {s['hi']:.4f}] "
                     f"| {1.69 / mass[key]:.4f} (1.69 / {mass[key]:g} kg) |")
        for i, c in enumerate(("thrust", "p", "q", "r")):
            d, t = rep["dead_s"].get(c), rep["tau_s"].get(c)
            if d is None:
                continue
            lines.append(f"| {key} | {c}: dead time / lag (ms) | {d['value'] * 1e3:.1f} [{d['lo'] * 1e3:.1f}, "
                         f"{d['hi'] * 1e3:.1f}] / {t['value'] * 1e3:.1f} [{t['lo'] * 1e3:.1f}, {t['hi'] * 1e3:.1f}] "
                         f"| {truth[key]['actuator_dead_s'][i] * 1e3:.0f} / {truth[key]['actuator_tau_s'][i] * 1e3:.0f} |")
        for a, dd in (rep.get("drag_per_s") or {}).items():
            lines.append(f"| {key} | drag {a} d (1/s) | {dd['value']:.3f} [{dd['lo']:.3f}, {dd['hi']:.3f}] | "
                         f"{drag[key] / mass[key]:.3f} |")
    lines += ["", "| airframe and config | outcome | RMSE vs truth (m) | RMSE vs measured (m) |", "|---|---|---|---|"]
    for row in r["flights"]:
        oc = row["outcome"] + (f" ({row['abort_reason']})" if row.get("abort_reason") else "")
        lines.append(f"| {row['row']} | {oc} | {_f(row['truth_rmse_m'])} | {_f(row['rmse_m'])} |")
    lines += ["", f"Wall time {r['wall_s']:g} s (two identifications, {len(r['flights'])} flights, in a process pool)."]
    return "\n".join(lines)


_DOC_HEAD = """# nrd identify: validation

`nrd identify` flies a short mission on the vehicle (take-off, hover, a +-rate pulse per body axis, two throttle
steps, constant-velocity legs along x and y, return, land; `identify:` in the config), fits each number from the
vehicle's own telemetry with a 95 % interval, and writes a config with `vehicle`, `controller` and `nr_plus`
filled in and commented. Dead times are measured from when PX4 received the command (send time + half the
TIMESYNC round trip) to PX4's own stamp of the response, so they are the vehicle's, not the link's.

**Truth** here: the airframe file's mass and drag; for the lags, `nrd bench identify` on the airframe's own PX4
inner loop (500 Hz, true body rates and rotor thrust: what nr-plus's model stands for). What telemetry adds on top
is PX4's estimator output and its 100 Hz ODOMETRY: +3 to +13 ms of dead time on roll and pitch, and a thrust lag
measured on the vehicle's acceleration (8-16 ms longer than the rotor thrust's). Stated tolerances (tested on the
`nominal` scenario in `tests/unit/test_identify_lockstep.py`): thrust scale 0.5 %, drag 3 %, roll/pitch dead time
-3..+10 ms and lag +-8 ms, yaw dead time +-15 ms and lag +-50 %, thrust dead time +10 ms and lag 0..+22 ms. Under
`realistic` conditions (below) the drag is biased by the gusts (the fit sees ground, not air, velocity): about 17 %,
high on x and low on y on both airframes; its interval does not cover that bias (longer legs average it down).

**Model choice**: the rate loop's response is fitted both first order with dead time and underdamped second order;
BIC's choice is reported (`nrd identify` prints it), the first-order numbers are written because nr-plus's lag
model is a dead time and a first-order lag. On the PX4 SIH recording in the tests' data (a real PX4's roll-rate
pulses, `tests/unit/test_identify_fits.py`) the first-order fit gives a dead time of 32.5-40 ms and a lag of
50-56 ms (R^2 0.993); BIC prefers the second order there too (zeta 0.70-0.73, wn 19.4 rad/s).

**Fall-backs**: a number the flight does not identify -- its channel not excited (no legs flown: no drag), a fit
below `identify.min_r2`, an interval wider than `identify.max_rel_ci` of it, or an interval that reaches the edge
of the search grid -- keeps the base config's value; `nrd identify` says so in a warning and in the written
config's comment (`r base (not identified: ...)`), and every number it did identify is written. Only a flight that
did not complete, or one that identified nothing, writes no config. The search grids are wide enough for PX4's
real loops (`nrd.identify.fits`): dead time 0-300 ms, first-order lag 4 ms-1.5 s, second-order wn 1-250 rad/s.

**On real PX4 firmware** (PX4 SITL, SIH quadx, PX4 main 2026-08; `configs/sih.yaml`, the full flight,
`--thrust-known` since SIH's thrust curve is the config's 4 x 5 N; truth: the simulator's parameters). The old
0.3 s lag grid refused both vehicles ("r lag: 95 % CI of tau_s reaches the edge of the search grid": PX4's yaw loop
is a 120 ms + ~300 ms first order); now:

| number | nominal PX4 | truth | SIH_MASS 1.15, MC_ROLL/PITCHRATE_K 0.6 | truth |
|---|---|---|---|---|
| mass (kg) | 1.0003 [1.000, 1.001] | 1.0 | 1.1503 [1.150, 1.151] | 1.15 |
| drag x / y (N/(m/s), d m) | 1.005 / 1.001 | 1.0 (SIH_KDV) | 1.0015 / 0.983 | 1.0 |
| thrust: dead / lag (ms) | 0 [0, 2.5] / 30 [24, 34] | motors 50 (*) | 0 [0, 5] / 30 [24, 36] | motors 50 (*) |
| p: dead / lag (ms) | 27.5 [22.5, 30] / 52 [50, 56] | | 35 [32.5, 40] / 90 [84, 92] | ~52 / 0.6 = 87 |
| q: dead / lag (ms) | 27.5 [25, 35] / 54 [46, 56] | | 32.5 [30, 37.5] / 92 [86, 96] | ~54 / 0.6 = 90 |
| r: dead / lag (ms) | 120 [110, 125] / 298 [284, 318] | | 120 [112.5, 130] / 298 [280, 314] | (yaw not perturbed) |

(*) SIH's motor time constant SIH_T_TAU; the fit, on EKF2's vertical acceleration, finds 30 ms: not
resolved here. The roll/pitch lag has no exact truth (PX4's rate loop is not a first order); it scales with
1 / MC_ROLLRATE_K as its gain does (52-54 ms x 1 / 0.6 = 87-90 ms, measured 90-92 ms).

The fit takes 6-7 s for a flight (13.7 s before, on a narrower grid: the second order's dead time is now searched
only up to the first order's upper bound + 50 ms, where it must lie). Reproduce (one PX4 at a time):
`NRD_PX4_SITL=../shared/px4-sitl`, start PX4 with `nrd.bench.px4_sitl.Px4Sitl(run_dir, params={...})`, then
`nrd identify --config configs/sih.yaml --connect udpin:127.0.0.1:<14540+N> --thrust-known --out sih_identified.yaml`.
A record of the perturbed flight is `tests/data/px4_identify/` (`tests/unit/test_identify_px4_record.py`); the short
flight of `tests/px4/test_px4_doctor_identify.py` (no legs) gives 1.147 kg, p/q lag 92 / 88 ms on it.

Reproduce: `nrd bench identified --write-docs` (the numbers below are that run's).

"""


def _cmd(args) -> int:
    r = bench_identified(Path(args.out), scenario=args.scenario, seed=args.seed, duration_s=args.duration,
                         workers=args.workers)
    text = format_identified(r)
    if args.write_docs:
        from nrd.app.config import CONFIGS_DIR

        doc = CONFIGS_DIR.parent / "docs" / "identify.md"
        head = _DOC_HEAD
        doc.write_text(head + text + "\n", encoding="utf-8")
    print(json.dumps(r, default=str) if args.json else text)
    return 0 if all(row["outcome"] == "completed" for row in r["flights"]) else 1


def add_parser(bench_sub) -> None:
    from nrd.cli_types import duration_s, seed

    p = bench_sub.add_parser("identified", help="nrd identify on a perturbed airframe: identified numbers vs "
                                                "truth, and nr-plus flown with them vs the nominal numbers")
    p.add_argument("--out", default="bench_out/identified", help="output directory (configs, logs)")
    p.add_argument("--scenario", default="realistic", help="sitl_mock scenario (default realistic)")
    p.add_argument("--seed", type=seed, default=1, help="random seed (default 1)")
    p.add_argument("--duration", type=duration_s, default=20.0, help="tracking time of each flight, s (default 20)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--write-docs", action="store_true", help="write docs/identify.md")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd)
