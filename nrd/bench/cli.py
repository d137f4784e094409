"""``nrd bench ...``: the ``bench`` command and its subcommands' argument parsers (nrd.cli wires it in); the
handlers of ``bench controller``, ``loop``, ``sim``, ``sweep``, ``paper``, ``variants`` and ``identify`` here, each
other bench's parser and handler in its own module (``nrd.bench.aggressive``, ``robustness``, ...)."""

from __future__ import annotations

import argparse
import json
import sys

from nrd.cli_types import (UserError, duration_s, log_root, nonnegative_int, out_dir, positive_float, positive_int,
                           progress, seed, with_schedule)

__all__ = ["add_parser"]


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
        print(f"ratios (median over {result['rounds']['n']} interleaved rounds): nr-plus / linear {r['nr_plus_over_linear']:g} (target <= 8), tracking / linear "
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


def _cmd_bench_loop(args: argparse.Namespace) -> int:
    """``nrd bench loop``: real-time loop timing per rate; exit 1 if a mission did not complete."""
    from nrd.app.config import load_app_config
    from nrd.bench.loop import LOOP_RATES_HZ, bench_loop, format_loop

    if args.quick and args.traj is not None:
        raise UserError("--quick flies a short hover; drop --traj (or drop --quick)")
    cfg = with_schedule(load_app_config(args.config), args.schedule)
    if args.controller is not None:
        import dataclasses

        from nrd.controllers.registry import make_controller

        cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, controller=args.controller))
        make_controller(args.controller, cfg)  # an unknown or refused controller: one error line, nothing flown
    make_viewer = None
    if args.rerun is not None:
        from nrd.app import cli as app_cli
        from nrd.viz.rerun_view import parse_rerun_args

        parse_rerun_args(args.rerun)  # a bad --rerun is one error line before anything starts

        def make_viewer(traj):
            return app_cli.make_viewer(args, cfg, traj)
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

    out = out_dir(args.out)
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


def add_parser(sub) -> None:
    """``bench`` and its subcommands under the ``nrd`` subcommands."""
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
    from nrd.bench.fleet import add_parser as _add_bench_fleet_parser
    _add_bench_fleet_parser(bench_sub)  # nrd bench fleet
    p_bench.set_defaults(func=lambda a: _missing_sub(p_bench))


def _missing_sub(parser: argparse.ArgumentParser) -> int:
    parser.print_help(sys.stderr)
    return 2
