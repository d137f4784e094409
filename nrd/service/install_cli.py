"""``nrd install-service``: the command line of :mod:`nrd.service.install` (``add_parser`` wires it into ``nrd``).

Changing users and system files needs root: without it (and without ``--dry-run``) it is one error line.
``--dry-run`` prints the plan and changes nothing.  Errors are ValueError/OSError: ``nrd: error: ...``.
"""

from __future__ import annotations

import argparse
import os
from typing import Callable

from nrd.service.install import InstallError, apply, format_plan, instance_of, next_steps, plan_install

__all__ = ["add_parser", "run_install_service"]


def run_install_service(args: argparse.Namespace, *, run=None, echo: Callable[[str], None] = print,
                        euid: Callable[[], int] = os.geteuid) -> int:
    """The command: plan, then print it (``--dry-run``) or carry it out; exit status 0."""
    actions = plan_install(args.config, instance=args.instance, user=args.user, root=args.root,
                           nrd_bin=args.nrd_bin, force=args.force)
    if args.dry_run:
        echo("dry run, nothing changed; install-service would do:")
        for line in format_plan(actions, args.root):
            echo("  " + line)
    else:
        if euid() != 0:
            raise InstallError("install-service creates a system user and writes /etc: run it as root "
                               "(sudo nrd install-service ...), or add --dry-run to see the plan")
        apply(actions, args.root, echo=echo, **({} if run is None else {"run": run}))
    echo("next steps (nothing was enabled or started):")
    for step in next_steps(instance_of(actions)):
        echo("  " + step)
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """``nrd install-service [--user U] [--instance NAME] [--config PATH] [--root DIR] [--nrd-bin PATH]
    [--dry-run] [--force]``."""
    from nrd.cli_types import directory

    p = subparsers.add_parser("install-service", help="install nrd as the systemd service nrd@INSTANCE "
                                                      "(user, unit, config, state directory; as root)")
    p.add_argument("--user", default="nrd", help="the system user the service runs as (default nrd)")
    p.add_argument("--instance", default=None, metavar="NAME",
                   help="the unit's instance, nrd@NAME, config /etc/nrd/NAME.yaml (default: the config file's stem)")
    p.add_argument("--config", default=None, metavar="PATH",
                   help="the vehicle's YAML config to install (default configs/x500v2.yaml)")
    p.add_argument("--root", type=directory, default="/", metavar="DIR",
                   help="install into this root directory (default /)")
    p.add_argument("--nrd-bin", default=None, metavar="PATH",
                   help="the nrd program ExecStart runs (default: the nrd script of this Python's environment)")
    p.add_argument("--dry-run", action="store_true", help="print the plan, change nothing")
    p.add_argument("--force", action="store_true", help="replace an installed /etc/nrd/NAME.yaml")
    p.set_defaults(func=run_install_service)
    return p
