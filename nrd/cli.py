"""The ``nrd`` command line: the top-level parser, each package's commands wired in, the dispatch.

Each command's arguments and handler live beside the command, in its package's ``cli`` module (``nrd.app.cli``:
trajectories, fly, sim, kill, keygen; ``nrd.records.cli``: report, replay; ``nrd.service.cli``: serve, ctl;
``nrd.service.install_cli``: install-service; ``nrd.identify.cli``; ``nrd.doctor.cli``; ``nrd.bench.cli``: bench; ``nrd.fleet.cli``: fleet);
what their parsers share is :mod:`nrd.cli_types`.

Every user error (bad flag value, bad config file, unknown trajectory) ends as
one line ``nrd: error: ...`` naming the problem and the fix, exit status 2;
never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from nrd import __version__
from nrd.app.cli import exit_code as _exit_code  # noqa: F401  (tests take it from here)
from nrd.cli_types import UserError
from nrd.core.config import ConfigError

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nrd",
        description="Newton-Raphson flow tracking control for PX4 quadrotors.",
    )
    parser.add_argument("--version", action="version", version=f"nrd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    from nrd.app.cli import add_parsers as _add_app_parsers
    _add_app_parsers(sub)  # nrd trajectories, fly, sim, kill, keygen
    from nrd.records.cli import add_parsers as _add_records_parsers
    _add_records_parsers(sub)  # nrd report, replay
    from nrd.service.cli import add_parsers as _add_service_parsers
    _add_service_parsers(sub)  # nrd serve, nrd ctl
    from nrd.service.install_cli import add_parser as _add_install_parser
    _add_install_parser(sub)  # nrd install-service
    from nrd.identify.cli import add_parser as _add_identify_parser
    _add_identify_parser(sub)  # nrd identify
    from nrd.doctor.cli import add_parser as _add_doctor_parser
    _add_doctor_parser(sub)  # nrd doctor
    from nrd.bench.cli import add_parser as _add_bench_parser
    _add_bench_parser(sub)  # nrd bench ...
    from nrd.fleet.cli import add_parser as _add_fleet_parser
    _add_fleet_parser(sub)  # nrd fleet fly | sim | plan
    return parser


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
