"""``nrd identify``: its parser and command (nrd.cli wires it in)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["add_parser", "format_report"]


def _mass(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.05 <= v <= 100.0:
        raise argparse.ArgumentTypeError(f"{v:g} kg is out of range; allowed: 0.05..100 kg")
    return v


def format_report(rep: dict) -> str:
    """The human-readable result of ``nrd identify``."""
    f = rep["flight"]
    lines = [f"identification flight: {f.get('outcome')}" + (f" ({f.get('abort_reason')})" if f.get("abort_reason")
                                                           else "") + f"; log {f.get('log_dir')}"]
    e = lambda d, k=1.0, u="": "-" if not d else f"{d['value'] * k:.4g}{u} [{d['lo'] * k:.4g}, {d['hi'] * k:.4g}]"  # noqa
    if rep.get("hover_throttle"):
        lines.append(f"  hover throttle {e(rep['hover_throttle'])}"
                     + (f"; thrust scale {e(rep['thrust_scale'])}" if rep.get("thrust_scale") else "")
                     + (f"; effective mass {e(rep['mass_kg'], u=' kg')}" if rep.get("mass_kg") else ""))
    for c in ("thrust", "p", "q", "r"):
        if c in (rep.get("dead_s") or {}):
            lines.append(f"  {c:>6}: dead {e(rep['dead_s'][c], 1e3, ' ms')}, lag {e(rep['tau_s'].get(c), 1e3, ' ms')}"
                         f" (first order, R^2 {rep['fits'][f'fopdt_{c}']['r2']:.3f}; BIC prefers {rep['models'].get(c)})")
    for a, d in (rep.get("drag_per_s") or {}).items():
        lines.append(f"  drag {a}: {e(d, u=' 1/s')}")
    if rep.get("link_rtt_ms") is not None:
        lines.append(f"  link round trip {rep['link_rtt_ms']:.1f} ms (taken out of the dead times)")
    for w in rep.get("warnings") or ():
        lines.append(f"  warning: {w}")
    for p in rep.get("problems") or ():
        lines.append(f"  REFUSED: {p}")
    lines.append(f"wrote {rep['out']}" if rep.get("out") else "nothing written")
    return "\n".join(lines)


def _cmd_identify(args: argparse.Namespace) -> int:
    from nrd.app.config import load_app_config
    from nrd.identify.run import run_identify
    from nrd.link.connection import parse_connection

    if args.connect is not None:
        parse_connection(args.connect)
    out = Path(args.out)
    if out.exists() and not args.force:
        raise ValueError(f"--out {out} exists; pass --force to replace it, or another path")
    if out.parent and not out.parent.exists():
        raise ValueError(f"--out {out}: the directory {out.parent} does not exist")
    cfg = load_app_config(args.config)
    config_path = args.config if args.config is None or Path(args.config).exists() else None
    if args.config is not None and config_path is None:
        from nrd.app.config import CONFIGS_DIR

        config_path = str(CONFIGS_DIR / f"{args.config}.yaml")
    rep = run_identify(cfg, config_path=config_path, out=out, connect=args.connect, lockstep=args.lockstep,
                       vehicle=args.vehicle, scenario=args.scenario, seed=args.seed, mass_kg=args.mass,
                       thrust_known=args.thrust_known, run_root=args.log_root,
                       on_progress=None if args.json else (lambda ln: print(ln, file=sys.stderr, flush=True)))
    rep.pop("config_text", None)
    print(json.dumps(rep, default=str) if args.json else format_report(rep))
    return 0 if rep.get("ok") else 1


def add_parser(sub) -> None:
    from nrd.cli_types import log_root, seed

    p = sub.add_parser("identify", help="fly a short identification mission and write the vehicle's config "
                                        "(hover thrust, rate-loop and thrust lags, drag)")
    p.add_argument("--connect", default=None, help="MAVLink link (default: the built-in sitl_mock on 127.0.0.1)")
    p.add_argument("--config", default=None, help="the base YAML config (default configs/sim.yaml)")
    p.add_argument("--out", required=True, metavar="VEHICLE.yaml", help="the config to write")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.add_argument("--mass", type=_mass, default=None, metavar="KG",
                   help="the vehicle's mass (default: the config's vehicle.mass_kg); the thrust curve's scale is "
                        "identified")
    p.add_argument("--thrust-known", action="store_true",
                   help="trust the config's thrust curve and identify the (effective) mass instead")
    p.add_argument("--lockstep", action="store_true", help="sitl_mock in-process, faster than real time")
    p.add_argument("--vehicle", default=None, help="sitl_mock vehicle (no --connect)")
    p.add_argument("--scenario", default=None, help="sitl_mock scenario(s) (no --connect)")
    p.add_argument("--seed", type=seed, default=None, help="--lockstep: random seed")
    p.add_argument("--log-root", type=log_root, default="runs", help="flight logs (default ./runs)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_identify)
