"""The ``nrd`` command line.

Every user error (bad flag value, bad config file, unknown trajectory) ends as
one line ``nrd: error: ...`` naming the problem and the fix, exit status 2;
never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from nrd import __version__
from nrd.cli_types import duration_s, log_root, period_s, seconds, seed
from nrd.cli_types import UserError, nonnegative_int, positive_float, positive_int, progress, with_pose
from nrd.core.config import ConfigError

__all__ = ["main", "build_parser"]


def _cmd_bench_controller(args: argparse.Namespace) -> int:
    from nrd.bench.controller import bench_controller

    result = bench_controller(n_linear=args.iterations, n_nonlinear=max(200, args.iterations // 10), seed=args.seed)
    if args.json:
        print(json.dumps(result))
    else:
        print("one full NR controller step (prediction, Jacobian solve, barriers, integration), microseconds")
        print(f"{'predictor':<17}{'median':>10}{'p99':>10}{'max':>10}{'n':>8}")
        for key, name in (("linear_step_us", "linear"), ("nonlinear_step_us", "nonlinear"),
                          ("nr_plus_step_us", "nr-plus"), ("nr_plus_tracking_step_us", "nr-plus tracking"),
                          ("nr_plus_python_step_us", "nr-plus python")):
            s = result[key]
            print(f"{name:<17}{s['median']:>10.2f}{s['p99']:>10.2f}{s['max']:>10.1f}{s['n']:>8d}")
        r, b = result["ratios"], result["backend"]
        print(f"nr-plus: all three ladder rungs every step (worst case); tracking: the ladder engaged on "
              f"{100 * result['nr_plus_tracking_ladder_share']:.0f} % of steps; python: the reference path")
        print(f"ratios: nr-plus / linear {r['nr_plus_over_linear']:g} (target <= 8), tracking / linear "
              f"{r['nr_plus_tracking_over_linear']:g}, nr-plus p99 / median {r['nr_plus_p99_over_median']:g} "
              f"(target <= 3), python / compiled {r['python_over_compiled']:g}")
        print(f"predictor path: {b['name']} ({b['reason']})")
    return 0


def _rate_hz(text: str) -> float:
    """A loop rate for ``bench loop``: loop.rate_hz allows 10..500 Hz."""
    v = positive_float(text)
    if not 10.0 <= v <= 500.0:
        raise argparse.ArgumentTypeError(f"{v:g} Hz is outside the loop's allowed range 10..500 Hz")
    return v


def _out_dir(path: str):
    from pathlib import Path

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} exists and is not a directory; pass a directory")
    return out


def _with_schedule(cfg, schedule):
    """``cfg`` with ``loop.schedule`` replaced when the flag is given."""
    if schedule is None:
        return cfg
    import dataclasses

    return dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, schedule=schedule))


def _cmd_bench_loop(args: argparse.Namespace) -> int:
    """``nrd bench loop``: real-time loop timing per rate; exit 1 if a mission did not complete."""
    from nrd.app.config import load_app_config
    from nrd.bench.loop import LOOP_RATES_HZ, bench_loop, format_loop

    if args.quick and args.traj is not None:
        raise UserError("--quick flies a short hover; drop --traj (or drop --quick)")
    cfg = _with_schedule(load_app_config(args.config), args.schedule)
    if args.controller is not None:
        import dataclasses

        from nrd.controllers.registry import make_controller

        cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, controller=args.controller))
        make_controller(args.controller, cfg)  # an unknown or refused controller: one error line, nothing flown
    make_viewer = None
    if args.rerun is not None:
        from nrd.viz.rerun_view import parse_rerun_args

        parse_rerun_args(args.rerun)  # a bad --rerun is one error line before anything starts

        def make_viewer(traj):
            return _make_viewer(args, cfg, traj)
    stress = None if args.stress is None else {"n_cpu": args.stress}
    result = bench_loop(cfg, args.rate or LOOP_RATES_HZ, duration_s=args.duration, quick=args.quick,
                        traj_name=args.traj or "lemniscate", run_root=args.log_root,
                        on_progress=None if args.json else progress, stress=stress, make_viewer=make_viewer)
    print(json.dumps(result) if args.json else format_loop(result))
    return 0 if all(r["outcome"] == "completed" for r in result["rates"]) else 1


def _cmd_bench_sim(args: argparse.Namespace) -> int:
    """``nrd bench sim``: lockstep real-time factor (+ --profile); exit 1 if a mission did not complete."""
    from nrd.app.config import load_app_config
    from nrd.bench.sim import QUICK, bench_sim, format_sim

    cfg = load_app_config(args.config)
    duration, repeat = args.duration, args.repeat
    if args.quick:
        duration = QUICK["duration_s"] if duration is None else duration
        repeat = QUICK["repeat"] if repeat is None else repeat
    result = bench_sim(cfg, traj_name=args.traj, duration_s=30.0 if duration is None else duration,
                       repeat=3 if repeat is None else repeat, scenario=args.scenario, seed=args.seed,
                       profile=args.profile, run_root=args.log_root, on_progress=None if args.json else progress)
    print(json.dumps(result) if args.json else format_sim(result))
    return 0 if all(r["outcome"] == "completed" for r in result["runs"]) else 1


def _cmd_bench_sweep(args: argparse.Namespace) -> int:
    """``nrd bench sweep``: one-factor-at-a-time sensitivity in a process pool; files in --out."""
    from nrd.app.config import load_app_config
    from nrd.bench.sweep import bench_sweep, format_sweep

    out = _out_dir(args.out)
    load_app_config(args.config)  # a bad config is one error line before any worker starts
    result = bench_sweep(quick=args.quick, workers=args.workers, out_dir=out, duration_s=args.duration,
                         seed=args.seed, config=args.config, keep_logs=args.keep_logs,
                         on_progress=None if args.json else progress)
    print(json.dumps(result) if args.json else format_sweep(result))
    return 0


def _add_bench_timing_parsers(bench_sub) -> None:
    """``bench loop``, ``bench sim`` and ``bench sweep``."""
    from nrd.trajectories import list_trajectories, trajectory_aliases

    names = list_trajectories() + sorted(trajectory_aliases())
    p = bench_sub.add_parser("loop", help="real-time loop jitter, compute time and pose-to-command latency "
                                          "(UDP 127.0.0.1 against sitl_mock) at 100, 250, 500 Hz")
    p.add_argument("--rate", type=_rate_hz, nargs="+", default=None, metavar="HZ",
                   help="loop rates to fly (default 100 250 500; allowed 10..500)")
    p.add_argument("--duration", type=duration_s, default=None, help="tracking time per rate, s (default from config)")
    p.add_argument("--traj", default=None, choices=names, metavar="NAME", help="trajectory (default lemniscate)")
    p.add_argument("--quick", action="store_true", help="the first rate only, a short hover (CI)")
    p.add_argument("--config", default=None, help="YAML config (default configs/sim.yaml)")
    p.add_argument("--log-root", type=log_root, default=None,
                   help="keep the flight logs here (default: a temporary directory)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--schedule", choices=("deadline", "pose"), default=None,
                   help="loop schedule (default: the config's loop.schedule): fixed deadlines, or a tick per new pose")
    p.add_argument("--controller", default=None, metavar="NAME",
                   help="controller to fly (default: the config's loop.controller); e.g. nr-plus")
    p.add_argument("--stress", type=nonnegative_int, nargs="?", const=1, default=None, metavar="N",
                   help="fly beside a busy machine: N CPU-bound numpy processes (default 1) and two fsync writers")
    p.add_argument("--rerun", nargs="+", default=None, metavar=("MODE", "ARG"),
                   help="with the live view on: 'save FILE.rrd', 'spawn' or 'connect [URL]' (its cost: stage viewer)")
    p.set_defaults(func=_cmd_bench_loop)

    p = bench_sub.add_parser("sim", help="lockstep real-time factor of a 30 s mission (target >= 20x)")
    p.add_argument("--duration", type=duration_s, default=None, help="tracking time, s (default 30)")
    p.add_argument("--repeat", type=positive_int, default=None, help="missions flown; the median counts (default 3)")
    p.add_argument("--traj", default="lemniscate", choices=names, metavar="NAME", help="trajectory (default lemniscate)")
    p.add_argument("--scenario", default="realistic", help="sitl_mock scenario(s) (default realistic)")
    p.add_argument("--seed", type=seed, default=1, help="random seed (default 1)")
    p.add_argument("--profile", action="store_true", help="also profile one run: where the time goes")
    p.add_argument("--quick", action="store_true", help="one short mission (CI)")
    p.add_argument("--config", default=None, help="YAML config (default configs/sim.yaml)")
    p.add_argument("--log-root", type=log_root, default=None,
                   help="keep the flight logs here (default: a temporary directory)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_bench_sim)

    p = bench_sub.add_parser("sweep", help="sensitivity of nr to alpha, T, latency, pose noise, mass and thrust error")
    p.add_argument("--out", default="bench_out/sweep", help="output directory (default bench_out/sweep)")
    p.add_argument("--quick", action="store_true", help="two alphas on the circle, 8 s tracking (CI)")
    p.add_argument("--workers", type=positive_int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--duration", type=duration_s, default=None, help="tracking time per run, s (default from config)")
    p.add_argument("--seed", type=seed, default=1, help="random seed, the same for every run (default 1)")
    p.add_argument("--config", default=None, help="YAML config (default configs/sim.yaml)")
    p.add_argument("--keep-logs", action="store_true", help="keep the flight logs under OUT/runs")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_bench_sweep)


def _bench_out_and_command(args: argparse.Namespace, name: str):
    """(--out as a Path, the command line that regenerates the run) for ``nrd bench paper|variants``."""
    from pathlib import Path

    if args.quick and args.write_docs:
        raise UserError("--write-docs needs the full run (docs/benchmarks.md holds the full tables): drop --quick")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} exists and is not a directory; pass a directory")
    cmd = f"nrd bench {name} --out {args.out}" + (" --quick" if args.quick else "")
    cmd += "" if args.seed == 1 else f" --seed {args.seed}"
    scenario = getattr(args, "scenario", "realistic")
    cmd += "" if scenario == "realistic" else f" --scenario {scenario}"
    cmd += "" if args.config is None else f" --config {args.config}"
    if args.write_docs:
        cmd += " --write-docs" + ("" if args.write_docs == "docs/benchmarks.md" else f" {args.write_docs}")
    return out, cmd


def _cmd_bench_paper(args: argparse.Namespace) -> int:
    """``nrd bench paper``: the paper's table (nr, px4, px4-ff) in lockstep; files in --out."""
    from pathlib import Path

    from nrd.bench.paper import make_settings, render_docs, render_notes, render_table, run_paper_bench

    out, cmd = _bench_out_and_command(args, "paper")
    settings = make_settings(quick=args.quick, seed=args.seed, scenario=args.scenario, config_path=args.config)
    results = run_paper_bench(settings, out, workers=args.workers, log_root=args.log_root, command=cmd,
                              on_progress=None if args.json else progress)
    if args.write_docs:
        from nrd.bench.variants import keep_blocks

        doc_path = Path(args.write_docs)
        doc = render_docs(results, args.write_docs, out, command=cmd) + "\n"
        old = doc_path.read_text(encoding="utf-8") if doc_path.exists() else None
        doc_path.write_text(keep_blocks(doc, old), encoding="utf-8")  # keep the variants tables and the speed figures
    if args.json:
        print(json.dumps(results))
    else:
        print(render_table(results))
        print(render_notes(results))
        print(f"wrote {out}/results.json, {out}/table.md and {sum(1 for r in results['rows'] if r['plot'])} PNGs"
              + (f"; {args.write_docs}" if args.write_docs else "") + f" ({results['wall_time_s']:.1f} s wall)")
    return 0 if results["all_completed"] else 1


def _cmd_bench_variants(args: argparse.Namespace) -> int:
    """``nrd bench variants``: nr vs each variant vs nr-plus vs PX4 (side by side, robustness)."""
    from pathlib import Path

    from nrd.bench.variants import render_markdown, run_variants, splice_block

    out, cmd = _bench_out_and_command(args, "variants")
    results = run_variants(quick=args.quick, config=args.config, seed=args.seed, workers=args.workers, out_dir=out,
                           log_root=args.log_root, command=cmd, on_progress=None if args.json else progress)
    md = render_markdown(results)
    if args.write_docs:
        doc_path = Path(args.write_docs)
        doc = doc_path.read_text(encoding="utf-8") if doc_path.exists() else "# Benchmarks\n"
        doc_path.write_text(splice_block(doc, md), encoding="utf-8")
    if args.json:
        print(json.dumps(results))
    else:
        print(md)
        print(f"wrote {out}/results.json and {out}/variants.md" + (f"; {args.write_docs}" if args.write_docs else ""))
    failed = [k for k, r in results["runs"].items() if r.get("outcome") == "error"]
    return 1 if failed else 0


def _cmd_bench_identify(args: argparse.Namespace) -> int:
    """``nrd bench identify``: FOPDT of PX4's rate loop and thrust path on a sitl_mock vehicle (nr_plus numbers)."""
    from nrd.bench.identify import identify_vehicle
    from sitl_mock.vehicle import load_vehicle

    try:
        load_vehicle(args.vehicle)
    except (ValueError, OSError) as exc:
        raise UserError(f"--vehicle {args.vehicle}: {exc}") from None
    r = identify_vehicle(args.vehicle, amp_radps=args.amp)
    if args.json:
        print(json.dumps(r))
        return 0
    print(f"{args.vehicle}: PX4 inner loop as sitl_mock runs it (default gains), dead time + first-order lag fits")
    print(f"{'channel':<9}{'dead ms':>9}{'tau ms':>9}{'gain':>8}{'rms':>10}")
    for name, f in r["channels"].items():
        print(f"{name:<9}{f['dead_s'] * 1e3:>9.1f}{f['tau_s'] * 1e3:>9.1f}{f['gain']:>8.3f}{f['rms']:>10.4f}")
    print("for the config's nr_plus section:")
    print(f"  actuator_dead_s: {r['actuator_dead_s']}  # [thrust, p, q, r]")
    print(f"  actuator_tau_s: {r['actuator_tau_s']}")
    return 0


def _add_bench_variants_parser(bench_sub) -> None:
    """``bench identify`` and ``bench variants`` (issue #7's two benches)."""
    p = bench_sub.add_parser("identify", help="actuator dead time + lag of a sitl_mock vehicle (nr_plus numbers)")
    p.add_argument("--vehicle", default="x500v2_paper", help="configs/vehicles/NAME.yaml or a path (default x500v2_paper)")
    p.add_argument("--amp", type=positive_float, default=0.3, help="rate pulse amplitude, rad/s (default 0.3)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_bench_identify)

    p = bench_sub.add_parser("variants", help="NR variants beyond the paper vs nr, nr-plus and PX4 (side by side, "
                                              "robustness) in lockstep")
    p.add_argument("--out", default="bench_out/variants", help="output directory (default bench_out/variants)")
    p.add_argument("--quick", action="store_true", help="2 rows, 2 conditions, 8 s tracking (CI)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--seed", type=seed, default=1, help="random seed, the same for every run (default 1)")
    p.add_argument("--workers", type=positive_int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--config", default=None, help="YAML config (default configs/sim.yaml; its nr_plus section)")
    p.add_argument("--log-root", type=log_root, default=None,
                   help="keep the flight logs here (default: a temporary directory)")
    p.add_argument("--write-docs", nargs="?", const="docs/benchmarks.md", default=None, metavar="PATH",
                   help="put the tables into PATH (default docs/benchmarks.md) between its variants markers")
    p.set_defaults(func=_cmd_bench_variants)


def _add_bench_paper_parser(bench_sub) -> None:
    p = bench_sub.add_parser("paper", help="the paper's tracking table: nr vs px4 vs px4-ff in lockstep (sitl_mock)")
    p.add_argument("--out", default="bench_out/paper", help="output directory (default bench_out/paper)")
    p.add_argument("--quick", action="store_true", help="2 rows, 8 s tracking, 3 s transient (CI)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--seed", type=seed, default=1, help="random seed, the same for every run (default 1)")
    p.add_argument("--scenario", default="realistic", help="sitl_mock scenario(s), comma-separated (default realistic)")
    p.add_argument("--workers", type=positive_int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--config", default=None, help="YAML config, one parameter set for all rows (default configs/sim.yaml)")
    p.add_argument("--log-root", type=log_root, default=None,
                   help="keep the flight logs here (default: a temporary directory)")
    p.add_argument("--write-docs", nargs="?", const="docs/benchmarks.md", default=None, metavar="PATH",
                   help="also write the Markdown report (default PATH docs/benchmarks.md; full run only)")
    p.set_defaults(func=_cmd_bench_paper)


def _cmd_trajectories(args: argparse.Namespace) -> int:
    from nrd.trajectories import trajectory_table

    rows = trajectory_table(period_s=args.period, mass_kg=args.mass)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"built-in trajectories (NED; peaks over one period after the ramp; mass {args.mass:g} kg)")
    head = f"{'name':<36}{'period s':>9}{'speed m/s':>10}{'acc m/s2':>10}{'tilt deg':>9}{'rate rad/s':>11}{'thrust N':>14}"
    print(head)
    print("-" * len(head))
    for r in rows:
        name = r["name"] + (f" ({', '.join(r['aliases'])})" if r["aliases"] else "")
        period = "-" if r["period_s"] is None else f"{r['period_s']:.2f}"
        thrust = f"{r['min_thrust_n']:.1f}-{r['peak_thrust_n']:.1f}"
        print(f"{name:<36}{period:>9}{r['peak_speed_mps']:>10.2f}{r['peak_acc_mps2']:>10.2f}"
              f"{r['peak_tilt_deg']:>9.1f}{r['peak_rate_radps']:>11.2f}{thrust:>14}")
    return 0


def _mission_inputs(args: argparse.Namespace):
    """(config, trajectory) from the common flags, with every check before anything starts."""
    from nrd.app.config import load_app_config
    from nrd.trajectories import make_trajectory

    cfg = _with_schedule(load_app_config(args.config), args.schedule)
    if getattr(args, "takeover", False):
        import dataclasses

        cfg = dataclasses.replace(cfg, mission=dataclasses.replace(cfg.mission, takeover=True))
    if getattr(args, "pose", None):
        cfg = with_pose(cfg, args.pose)
    traj = make_trajectory(args.traj, period_s=args.period)
    return cfg, traj


def _print_summary(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, default=_jsonable))
        return
    ok = summary.get("outcome") == "completed"
    print(f"{summary['traj']} with {summary['controller']} on {summary.get('vehicle')}: {summary['outcome']}"
          + ("" if ok else f" ({summary.get('abort_reason')})"))
    if summary.get("rmse_m") is not None:
        ax = summary["rmse_axes_m"]
        print(f"  tracking RMSE {summary['rmse_m']:.3f} m (x {ax['x']:.3f}, y {ax['y']:.3f}, z {ax['z']:.3f}) "
              f"after a {summary['transient_s']:g} s transient")
    if summary.get("max_abs_rate_rad_s") is not None:
        print(f"  max |rate| {summary['max_abs_rate_rad_s']:.3f} rad/s, barrier active "
              f"{100 * (summary.get('cbf_active_fraction') or 0):.1f} % of ticks")
    for key, label, unit in (("compute_us", "compute", "us"), ("loop_jitter_ms", "loop jitter", "ms"),
                             ("latency_ms", "pose-to-command latency", "ms")):
        s = summary.get(key) or {}
        if s.get("median") is not None:
            print(f"  {label}: median {s['median']:.3f} {unit}, p99 {s['p99']:.3f} {unit}")
    stages = summary.get("tick_stages_us")
    if stages:  # where a tick's time goes (nrd.daemon.stages), medians
        parts = ", ".join(f"{k} {v['median']:.0f}" for k, v in stages.items() if k != "tick" and v.get("median"))
        print(f"  tick stages, median us: {parts}; whole tick {stages['tick']['median']:.0f} "
              f"(p99 {stages['tick']['p99']:.0f})")
    print(f"  landed {summary.get('landed')}, disarmed {summary.get('disarmed')}; "
          f"real-time factor {summary.get('realtime_factor')}; log {summary.get('log_dir')}")
    if summary.get("log_degraded"):
        print(f"  LOG DEGRADED: {summary.get('log_write_error')}; {summary.get('log_bytes_lost')} bytes not written")


def _jsonable(o):
    if isinstance(o, float) and o != o:
        return None
    return str(o)


def _exit_code(summary: dict) -> int:
    """0 completed; 2 refused before arming for a configuration to fix (the pose source's self-test, rate band, a
    PX4 not fusing the relayed vision); 3 completed but the flight log could not all be written (``log_degraded``,
    #25 row 9: the flight went on, its record did not); 1 any other end."""
    if summary and summary.get("refused"):
        return 2
    if not (summary and summary.get("outcome") == "completed"):
        return 1
    return 3 if summary.get("log_degraded") else 0


def _make_viewer(args: argparse.Namespace, cfg, traj):
    """The rerun live view of ``--rerun MODE [ARG]`` (None without the flag)."""
    from nrd.viz.rerun_view import parse_rerun_args

    spec = parse_rerun_args(args.rerun)
    if spec is None:
        return None
    from nrd.viz.rerun_view import RerunView

    ctl = cfg.controller
    return RerunView(spec[0], spec[1], traj=traj, geofence=(cfg.guard.geofence_min_ned_m, cfg.guard.geofence_max_ned_m),
                     limits={"rate_limit_radps": ctl.rate_limit_radps, "thrust_min_n": ctl.thrust_min_n,
                             "thrust_max_n": ctl.thrust_max_n},
                     path_duration_s=args.duration or cfg.mission.default_duration_s)


def _cmd_sim(args: argparse.Namespace) -> int:
    from nrd.app.runner import run_sim
    from nrd.viz.rerun_view import parse_rerun_args

    parse_rerun_args(args.rerun)  # a bad --rerun is one error line before anything starts
    cfg, traj = _mission_inputs(args)
    summary = run_sim(cfg, traj, args.controller or cfg.loop.controller, vehicle=args.vehicle, scenario=args.scenario,
                      duration_s=args.duration, seed=args.seed, run_root=args.log_root,
                      on_progress=None if args.json else progress, viewer=_make_viewer(args, cfg, traj))
    _print_summary(summary, args.json)
    return _exit_code(summary)


def _cmd_fly(args: argparse.Namespace) -> int:
    from nrd.link.connection import parse_connection
    from nrd.app.runner import run_fly

    from nrd.viz.rerun_view import parse_rerun_args

    if args.connect is not None:
        parse_connection(args.connect)  # a bad string is a clear error before anything starts
    parse_rerun_args(args.rerun)
    cfg, traj = _mission_inputs(args)
    summary = run_fly(cfg, traj, args.controller or cfg.loop.controller, connect=args.connect, duration_s=args.duration,
                      run_root=args.log_root, vehicle=args.vehicle, scenario=args.scenario,
                      on_progress=None if args.json else progress, viewer=_make_viewer(args, cfg, traj))
    _print_summary(summary, args.json)
    return _exit_code(summary)


def _cmd_report(args: argparse.Namespace) -> int:
    """``nrd report RUN_DIR``: PNG plots and report.md of a recorded flight (nrd.records.report)."""
    from nrd.records.report import write_report

    out = None if args.out is None else _out_dir(args.out)
    result = write_report(args.run_dir, out)
    print(f"wrote {result['report']} and {len(result['plots'])} PNGs "
          f"({', '.join(p.name for p in result['plots'])})")
    for note in result["notes"]:
        print(f"  note: {note}")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    """``nrd replay RUN_DIR --rerun ...``: a recorded flight into rerun with its original timing."""
    from nrd.app.config import load_app_config
    from nrd.records.replay import replay
    from nrd.viz.rerun_view import parse_rerun_args

    mode, target = parse_rerun_args(args.rerun)
    cfg = load_app_config(args.config)
    result = replay(args.run_dir, mode, target, speed=args.speed, config=cfg, decimate=args.every)
    print(f"nrd replay: {result['ticks']} ticks ({result['duration_s']:g} s), {result['events']} events, "
          f"{result['samples']} samples -> rerun {mode}" + (f" {target}" if target else ""))
    return 0


def _cmd_keygen(args: argparse.Namespace) -> int:
    """``nrd keygen --out PATH``: a new signing key (nrd.link.signing), and how to give it to PX4."""
    from nrd.link.signing import write_new_key

    write_new_key(args.out, force=args.force)
    print(f"nrd keygen: wrote a new MAVLink 2 signing key to {args.out} (mode 0600).\n"
          f"  nrd: set link.signing_key_file: {args.out} in the config (nrd kill --connect: --signing-key-file).\n"
          "  PX4: send it once over USB with SETUP_SIGNING (MAVLink message 256), then set MAV_SIGN_CFG = 1;\n"
          "  see the README, \"MAVLink 2 signing\".")
    return 0


def _cmd_kill(args: argparse.Namespace) -> int:
    """Force-disarm: signal every running daemon (SIGUSR1; or ``--pid``), or send MAV_CMD_COMPONENT_ARM_DISARM
    (0, 21196) over ``--connect`` until PX4 confirms.  Imports only what it needs: it must act at once."""
    import os
    import signal as _signal

    if args.connect is None:
        from nrd.app.runtime import running_daemons, runtime_dir

        live, stale = running_daemons()
        for rec in stale:
            print(f"nrd kill: removed the stale record of pid {rec.pid} ({rec.connect}): that daemon is gone")
        if args.pid is not None:
            live = [r for r in live if r.pid == args.pid]
        if not live:
            which = f"daemon pid {args.pid}" if args.pid is not None else "nrd daemon"
            raise UserError(f"no running {which} (records in {runtime_dir()}); pass --connect URL to send the "
                            "force-disarm command over a MAVLink link yourself")
        for rec in live:
            os.kill(rec.pid, _signal.SIGUSR1)
            print(f"nrd kill: force-disarm requested from daemon pid {rec.pid} on {rec.connect} "
                  f"(log {rec.log_dir or '?'})")
        return 0
    from nrd.app.killswitch import force_disarm

    result = force_disarm(args.connect, timeout_s=args.timeout, signing_key_file=args.signing_key_file)
    print(f"nrd kill: force-disarm over {args.connect}: {result.text}")
    return 0 if result.disarmed else 1


def _add_mission_flags(p: argparse.ArgumentParser) -> None:
    from nrd.controllers.registry import CONTROLLER_NAMES, controller_help
    from nrd.trajectories import list_trajectories, trajectory_aliases

    names = list_trajectories() + sorted(trajectory_aliases())
    p.add_argument("--traj", default="lemniscate", choices=names, metavar="NAME",
                   help="trajectory (nrd trajectories lists them; default lemniscate)")
    p.add_argument("--config", default=None, help="YAML config (default: configs/sim.yaml)")
    p.add_argument("--duration", type=duration_s, default=None, help="tracking time, s (default from config)")
    p.add_argument("--period", type=period_s, default=None, help="trajectory period, s (its speed; 0.1..3600)")
    p.add_argument("--controller", default=None, choices=CONTROLLER_NAMES, metavar="NAME",
                   help="; ".join(f"{n}: {controller_help(n)}" for n in CONTROLLER_NAMES)
                        + " (default: the config's loop.controller, nr in the shipped configs)")
    p.add_argument("--vehicle", default=None, help="sitl_mock vehicle (sim, or fly without --connect)")
    p.add_argument("--scenario", default=None, help="sitl_mock scenario(s), comma-separated")
    p.add_argument("--log-root", type=log_root, default="runs", help="directory for flight logs (default ./runs)")
    p.add_argument("--schedule", choices=("deadline", "pose"), default=None,
                   help="loop schedule: fixed-rate deadlines (default) or one tick per new pose (lowest latency)")
    p.add_argument("--takeover", action="store_true",
                   help="fly a vehicle that is already armed or in the air, starting from a hold where it is "
                        "(default: refuse it and send nothing; mission.takeover)")
    p.add_argument("--pose", default=None, metavar="SOURCE[:ADDRESS]",
                   help="pose source: px4 (PX4's estimate), natnet, qtm or vicon (motion capture, relayed to PX4 as "
                        "vision), with the server's HOST[:PORT]; no address with nrd fly and no --connect: the "
                        "embedded sitl_mock's stream (pose.source / pose.address)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")
    p.add_argument("--rerun", nargs="+", default=None, metavar=("MODE", "ARG"),
                   help="live view in rerun: 'spawn' (local viewer), 'connect [URL]' (a viewer elsewhere, "
                        "default rerun+http://127.0.0.1:9876/proxy) or 'save FILE.rrd'")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nrd",
        description="Newton-Raphson flow tracking control for PX4 quadrotors.",
    )
    parser.add_argument("--version", action="version", version=f"nrd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p_traj = sub.add_parser("trajectories", help="list the built-in reference trajectories")
    p_traj.add_argument("--period", type=period_s, default=None, help="override every period (s; 0.1..3600)")
    p_traj.add_argument("--mass", type=positive_float, default=1.69, help="vehicle mass for thrust/tilt (kg)")
    p_traj.add_argument("--json", action="store_true", help="machine-readable output")
    p_traj.set_defaults(func=_cmd_trajectories)

    p_fly = sub.add_parser("fly", help="fly a mission in real time (default: against the built-in sitl_mock)")
    _add_mission_flags(p_fly)
    p_fly.add_argument("--connect", default=None,
                       help="MAVLink link, e.g. udpin:0.0.0.0:14540 (PX4 SITL), /dev/ttyAMA0:921600; "
                            "default: start the built-in sitl_mock on 127.0.0.1")
    p_fly.set_defaults(func=_cmd_fly)

    p_sim = sub.add_parser("sim", help="fly a mission in lockstep with sitl_mock, faster than real time")
    _add_mission_flags(p_sim)
    p_sim.add_argument("--seed", type=seed, default=None, help="random seed (default: the scenario's)")
    p_sim.set_defaults(func=_cmd_sim)

    p_kill = sub.add_parser("kill", help="force-disarm the vehicle now (in flight too)")
    p_kill.add_argument("--connect", default=None, help="send the command over this link instead of signalling the daemon")
    p_kill.add_argument("--timeout", type=seconds(0.1, 3600.0), default=3.0,
                        help="--connect: seconds to keep re-sending until PX4 confirms (default 3)")
    p_kill.add_argument("--pid", type=int, default=None, help="signal only this daemon (default: every running one)")
    p_kill.add_argument("--signing-key-file", default=None, metavar="PATH",
                        help="--connect: sign the command (MAVLink 2 signing; the key of link.signing_key_file)")
    p_kill.set_defaults(func=_cmd_kill)
    p_keygen = sub.add_parser("keygen", help="make a MAVLink 2 signing key file (64 hex digits, mode 0600)")
    p_keygen.add_argument("--out", required=True, metavar="PATH", help="the key file to write")
    p_keygen.add_argument("--force", action="store_true", help="replace an existing key file")
    p_keygen.set_defaults(func=_cmd_keygen)

    p_report = sub.add_parser("report", help="PNG plots and a Markdown summary of a recorded flight log")
    p_report.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (holds ticks.csv, events.jsonl, summary.json)")
    p_report.add_argument("--out", default=None, help="output directory (default: RUN_DIR itself)")
    p_report.set_defaults(func=_cmd_report)

    p_replay = sub.add_parser("replay", help="replay a recorded flight log into rerun with its original timing")
    p_replay.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (ticks.csv, events.jsonl, summary.json)")
    p_replay.add_argument("--rerun", nargs="+", required=True, metavar=("MODE", "ARG"),
                          help="'save FILE.rrd' (as fast as possible), 'spawn' or 'connect [URL]' (paced)")
    p_replay.add_argument("--speed", type=positive_float, default=1.0, help="pace factor for spawn/connect (default 1)")
    p_replay.add_argument("--every", type=positive_int, default=4, help="log every N-th tick (default 4)")
    p_replay.add_argument("--config", default=None, help="YAML config for the geofence and limits drawn "
                                                        "(default configs/sim.yaml)")
    p_replay.set_defaults(func=_cmd_replay)

    from nrd.service.cli import add_parsers as _add_service_parsers
    _add_service_parsers(sub)  # nrd serve, nrd ctl
    from nrd.service.install_cli import add_parser as _add_install_parser
    _add_install_parser(sub)  # nrd install-service
    from nrd.identify.cli import add_parser as _add_identify_parser
    _add_identify_parser(sub)  # nrd identify
    from nrd.doctor.cli import add_parser as _add_doctor_parser
    _add_doctor_parser(sub)  # nrd doctor

    p_bench = sub.add_parser("bench", help="benchmarks")
    bench_sub = p_bench.add_subparsers(dest="bench_command", metavar="BENCH")
    p_bc = bench_sub.add_parser("controller", help="time one full controller step (linear and nonlinear predictor, "
                                                          "nr-plus)")
    p_bc.add_argument("--iterations", type=positive_int, default=20000, help="steps timed for the linear predictor")
    p_bc.add_argument("--seed", type=seed, default=1)
    p_bc.add_argument("--json", action="store_true", help="print one JSON object")
    p_bc.set_defaults(func=_cmd_bench_controller)
    _add_bench_paper_parser(bench_sub)
    _add_bench_variants_parser(bench_sub)
    _add_bench_timing_parsers(bench_sub)
    from nrd.bench.aggressive import add_parser as _add_bench_aggressive_parser
    _add_bench_aggressive_parser(bench_sub)  # nrd bench aggressive
    from nrd.bench.robustness import add_parser as _add_bench_robustness_parser
    _add_bench_robustness_parser(bench_sub)  # nrd bench robustness
    from nrd.bench.faults import add_parser as _add_bench_faults_parser
    _add_bench_faults_parser(bench_sub)  # nrd bench faults
    from nrd.bench.attacks import add_parser as _add_bench_attacks_parser
    _add_bench_attacks_parser(bench_sub)  # nrd bench attacks
    from nrd.bench.soak import add_parser as _add_bench_soak_parser
    _add_bench_soak_parser(bench_sub)  # nrd bench soak
    from nrd.bench.mocap import add_parser as _add_bench_mocap_parser
    _add_bench_mocap_parser(bench_sub)  # nrd bench mocap
    from nrd.bench.identified import add_parser as _add_bench_identified_parser
    _add_bench_identified_parser(bench_sub)  # nrd bench identified
    from nrd.bench.px4 import add_parser as _add_bench_px4_parser
    _add_bench_px4_parser(bench_sub)  # nrd bench px4
    p_bench.set_defaults(func=lambda a: _missing_sub(p_bench))
    return parser


def _missing_sub(parser: argparse.ArgumentParser) -> int:
    parser.print_help(sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except (ConfigError, UserError, ValueError, OSError) as exc:
        print(f"nrd: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("nrd: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
