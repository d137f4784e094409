"""``nrd report`` and ``nrd replay``: their argument parsers and commands (nrd.cli wires them in)."""

from __future__ import annotations

import argparse

from nrd.cli_types import out_dir, positive_float, positive_int

__all__ = ["add_parsers"]


def _cmd_report(args: argparse.Namespace) -> int:
    """``nrd report RUN_DIR``: PNG plots and report.md of a recorded flight (nrd.records.report)."""
    from nrd.records.report import write_report

    out = None if args.out is None else out_dir(args.out)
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


def add_parsers(sub) -> None:
    """``report`` and ``replay`` under the ``nrd`` subcommands."""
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
