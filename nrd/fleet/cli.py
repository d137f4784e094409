"""``nrd fleet fly | sim | plan --fleet FILE``: several vehicles, one formation (nrd.fleet); nrd.cli wires it in.

Exit status: 0 every vehicle completed, landed and disarmed; 1 the fleet aborted (every vehicle on its safe path);
2 a user error (bad fleet file, a plan that breaks the separation: refused before anything arms).
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from nrd.cli_types import duration_s, log_root, progress, seed

__all__ = ["add_parser", "fleet_inputs"]


def fleet_inputs(args: argparse.Namespace):
    """The fleet file, ``--traj`` applied to every vehicle that has no trajectory of its own."""
    from nrd.fleet.config import load_fleet

    fleet = load_fleet(args.fleet)
    if getattr(args, "traj", None):
        from nrd.trajectories import make_trajectory

        make_trajectory(args.traj)  # an unknown name: its error now
        fleet = dataclasses.replace(fleet, spec=dataclasses.replace(fleet.spec, trajectory=args.traj))
    return fleet


def _print(summary: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(summary, default=str))
        return
    print(f"fleet {summary['fleet']} ({summary['mode']}): {summary['outcome']}"
          + ("" if summary["outcome"] == "completed" else f" ({summary.get('abort_reason')})"))
    for name, r in summary["vehicles"].items():
        rmse = f"{r['rmse_m']:.3f} m" if isinstance(r.get("rmse_m"), (int, float)) else "-"
        print(f"  {name:<10} {r['outcome'] or '?':<10} RMSE {rmse:<9} landed {r['landed']}, disarmed {r['disarmed']}"
              + (f"  ({r['abort_reason']})" if r.get("abort_reason") else ""))
    ms = summary.get("min_separation_m")
    planned = summary["planned_separation_m"]
    print(f"  separation: planned {'-' if planned is None else format(planned, '.3f')} m, reached "
          + (f"{ms:.3f} m ({' / '.join(summary['min_separation_pair'])})" if ms is not None else "-")
          + f"; limit {summary['min_separation_limit_m']:g} m, guard {summary['guard_separation_m']:g} m")
    print(f"  run directory {summary.get('run_dir')}")


def _exit(summary: dict) -> int:
    ok = summary["outcome"] == "completed" and all(r["landed"] and r["disarmed"] for r in summary["vehicles"].values())
    return 0 if ok else 1


def _rerun(args: argparse.Namespace):
    """``--rerun MODE [ARG]`` checked before anything starts (one error line), as (mode, target) or None."""
    from nrd.viz.rerun_view import parse_rerun_args, require_rerun

    spec = parse_rerun_args(args.rerun)
    if spec is not None:
        require_rerun()
    return spec


def _cmd_fly(args: argparse.Namespace) -> int:
    from nrd.fleet.runner import run_fleet_fly

    rerun = _rerun(args)
    s = run_fleet_fly(fleet_inputs(args), duration_s=args.duration, run_root=args.log_root,
                      on_progress=None if args.json or args.quiet else progress, rerun=rerun,
                      control_socket=args.socket)
    _print(s, args.json)
    return _exit(s)


def _cmd_sim(args: argparse.Namespace) -> int:
    from nrd.fleet.runner import run_fleet_sim

    rerun = _rerun(args)
    s = run_fleet_sim(fleet_inputs(args), duration_s=args.duration, seed=args.seed, run_root=args.log_root,
                      on_progress=None if args.json or args.quiet else progress, rerun=rerun)
    _print(s, args.json)
    return _exit(s)


def _cmd_plan(args: argparse.Namespace) -> int:
    from nrd.fleet.formation import fleet_duration_s, plan_separation

    fleet = fleet_inputs(args)
    dur = fleet_duration_s(fleet, args.duration)
    plan = plan_separation(fleet, dur)
    out = {"fleet": fleet.spec.name, "duration_s": dur, "ok": plan.ok, **plan.to_dict(),
           "min_separation_limit_m": fleet.spec.min_separation_m}
    if args.json:
        print(json.dumps(out, default=str))
    else:
        print(f"fleet {fleet.spec.name}: {'ok' if plan.ok else 'REFUSED'}: {plan.describe()}")
    return 0 if plan.ok else 2


def _missing(parser: argparse.ArgumentParser) -> int:
    """``nrd fleet`` alone: its own help, exit 2."""
    import sys

    parser.print_help(sys.stderr)
    return 2


def add_parser(sub) -> None:
    p = sub.add_parser("fleet", help="fly several vehicles in one formation (a fleet file: configs/fleets)")
    fsub = p.add_subparsers(dest="fleet_command", metavar="fly|sim|plan")
    p.set_defaults(func=lambda args: _missing(p))
    for name, func, text in (("fly", _cmd_fly, "fly the fleet in real time (default: a built-in sitl_mock each)"),
                             ("sim", _cmd_sim, "fly the fleet in lockstep with sitl_mock, faster than real time"),
                             ("plan", _cmd_plan, "check the planned separation over the whole mission; fly nothing")):
        q = fsub.add_parser(name, help=text)
        q.add_argument("--fleet", required=True, metavar="FILE",
                       help="a fleet file (configs/fleets/NAME.yaml, or a shipped NAME: circle3, crossing3)")
        q.add_argument("--traj", default=None, help="the formation's trajectory instead of the fleet file's")
        q.add_argument("--duration", type=duration_s, default=None, help="tracking time, s (default: the file's)")
        q.add_argument("--json", action="store_true", help="print the fleet summary (fleet.json) as JSON")
        if name != "plan":
            q.add_argument("--log-root", type=log_root, default="runs", help="where the run directory goes")
            q.add_argument("--quiet", action="store_true", help="no progress lines")
            q.add_argument("--rerun", nargs="+", default=None, metavar=("MODE", "ARG"),
                           help="one live view in rerun with every vehicle: 'spawn', 'connect [URL]' or "
                                "'save FILE.rrd'")
        if name == "fly":
            q.add_argument("--socket", default=None, metavar="PATH",
                           help="a control socket: `nrd ctl --socket PATH abort` lands every vehicle")
        if name == "sim":
            q.add_argument("--seed", type=seed, default=None, help="random seed of the mocks (vehicle i: + 7919 i)")
        q.set_defaults(func=func)
