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
from nrd.config import ConfigError

__all__ = ["main", "build_parser"]


class UserError(Exception):
    """An error caused by the user's input, reported without a traceback."""


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{v} must be a positive whole number")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0.0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{v} must be a positive finite number")
    return v


def _cmd_bench_controller(args: argparse.Namespace) -> int:
    from nrd.bench.controller import bench_controller

    result = bench_controller(n_linear=args.iterations, n_nonlinear=max(200, args.iterations // 10), seed=args.seed)
    if args.json:
        print(json.dumps(result))
    else:
        print("one full NR controller step (prediction, Jacobian solve, barriers, integration), microseconds")
        print(f"{'predictor':<12}{'median':>10}{'p99':>10}{'max':>10}{'n':>8}")
        for key, name in (("linear_step_us", "linear"), ("nonlinear_step_us", "nonlinear")):
            s = result[key]
            print(f"{name:<12}{s['median']:>10.2f}{s['p99']:>10.2f}{s['max']:>10.1f}{s['n']:>8d}")
    return 0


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nrd",
        description="Newton-Raphson flow tracking control for PX4 quadrotors.",
    )
    parser.add_argument("--version", action="version", version=f"nrd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p_traj = sub.add_parser("trajectories", help="list the built-in reference trajectories")
    p_traj.add_argument("--period", type=_positive_float, default=None, help="override every period (s)")
    p_traj.add_argument("--mass", type=_positive_float, default=1.69, help="vehicle mass for thrust/tilt (kg)")
    p_traj.add_argument("--json", action="store_true", help="machine-readable output")
    p_traj.set_defaults(func=_cmd_trajectories)

    p_bench = sub.add_parser("bench", help="benchmarks")
    bench_sub = p_bench.add_subparsers(dest="bench_command", metavar="BENCH")
    p_bc = bench_sub.add_parser("controller", help="time one full controller step (linear and nonlinear predictor)")
    p_bc.add_argument("--iterations", type=_positive_int, default=20000, help="steps timed for the linear predictor")
    p_bc.add_argument("--seed", type=int, default=1)
    p_bc.add_argument("--json", action="store_true", help="print one JSON object")
    p_bc.set_defaults(func=_cmd_bench_controller)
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
    except (ConfigError, UserError, ValueError) as exc:
        print(f"nrd: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("nrd: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
