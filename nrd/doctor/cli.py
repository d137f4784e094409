"""``nrd doctor``: the argparse wiring and the output (one line per check, a summary; or one JSON object).

Exit codes: 0 no FAIL, 1 any FAIL, 2 a user error (bad config, no HEARTBEAT, a bad --connect): one line
``nrd: error: ...`` on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import sys
from typing import Any, Optional

__all__ = ["add_parser", "cmd_doctor", "render"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``doctor`` to ``subparsers`` (its ``func`` is :func:`cmd_doctor`)."""
    from nrd.cli_types import seconds

    p = subparsers.add_parser("doctor", help="check PX4's parameters, the link and the vehicle against the config "
                                             "(read-only: never arms or commands)")
    p.add_argument("--connect", default=None, help="MAVLink connection (default: the config's link.connect, else the "
                                                   "built-in sitl_mock)")
    p.add_argument("--config", default=None, help="YAML config (default: configs/sim.yaml)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object")
    p.add_argument("--timeout", type=seconds(0.1, 3600.0), default=8.0, help="wait this long for the HEARTBEAT, s (default 8)")
    p.add_argument("--vehicle", default=None, help="sitl_mock vehicle (without --connect)")
    p.add_argument("--scenario", default=None, help="sitl_mock scenario(s), comma-separated (without --connect)")
    p.set_defaults(func=cmd_doctor)
    return p


def render(results, link, as_json: bool) -> str:
    """The report: human lines ``PASS|WARN|FAIL name: detail`` + ``  fix: ...`` and a summary, or JSON."""
    counts = {lvl: sum(1 for r in results if r.level == lvl) for lvl in ("pass", "warn", "fail")}
    if as_json:
        return json.dumps({"ok": counts["fail"] == 0, "connect": link.connect, "counts": counts,
                           "checks": [dataclasses.asdict(r) for r in results]})
    lines = []
    for r in results:
        lines.append(f"{r.level.upper()} {r.name}: {r.detail}")
        if r.fix and r.level != "pass":
            lines.append(f"  fix: {r.fix}")
    verdict = "FAIL" if counts["fail"] else "OK"
    lines.append(f"nrd doctor on {link.connect}: {verdict}: {counts['pass']} pass, {counts['warn']} warn, "
                 f"{counts['fail']} fail")
    return "\n".join(lines)


def cmd_doctor(args: argparse.Namespace) -> int:
    """Run the doctor; 0 no fail, 1 a fail, 2 a user error (printed as one line)."""
    from nrd.app.config import load_app_config
    from nrd.core.config import ConfigError
    from nrd.doctor.checks import run_checks
    from nrd.doctor.probe import probe

    try:
        cfg = load_app_config(args.config)
        connect: Optional[str] = args.connect if args.connect is not None else cfg.link.connect
        if connect is not None and (args.vehicle or args.scenario):
            raise ValueError("--vehicle and --scenario are for the built-in sitl_mock: drop them or --connect")
        params, link, vehicle = asyncio.run(probe(cfg, connect, timeout_s=args.timeout, vehicle=args.vehicle,
                                                  scenario=args.scenario))
    except (ConfigError, ValueError, OSError) as exc:
        print(f"nrd: error: {exc}", file=sys.stderr)
        return 2
    from nrd.control.compiled import backend
    from nrd.doctor.checks import compiled_kernels, pose_sources
    from nrd.pose import pose_source_availability

    name = cfg.loop.controller
    predictor = cfg.nr_plus.apply(cfg.controller).predictor if name == "nr-plus" else cfg.controller.predictor
    results = run_checks(params, cfg, link, vehicle) + [pose_sources(pose_source_availability(), cfg.pose.source),
                                                        compiled_kernels(backend().as_dict(), name, predictor)]
    print(render(results, link, args.json))
    return 1 if any(r.level == "fail" for r in results) else 0
