"""``nrd serve`` and ``nrd ctl``: their argument parsers and commands (nrd.cli wires them in)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from nrd.cli_types import progress, with_pose

__all__ = ["add_parsers", "format_status"]


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.1 <= v <= 3600.0:
        raise argparse.ArgumentTypeError(f"{v:g} s is out of range; allowed: 0.1..3600 s")
    return v


def _cmd_serve(args: argparse.Namespace) -> int:
    from nrd.app.config import load_app_config
    from nrd.link.connection import parse_connection
    from nrd.service.serve import run_serve

    if args.connect is not None:
        parse_connection(args.connect)  # a bad string is one clear error before anything starts
    cfg = load_app_config(args.config)
    if args.pose:
        cfg = with_pose(cfg, args.pose)
    connect = args.connect if args.connect is not None else cfg.link.connect
    run_serve(cfg, connect=connect, run_root=args.log_root, vehicle=args.vehicle, scenario=args.scenario,
              on_progress=None if args.quiet else progress,
              socket_path=Path(args.socket) if args.socket else None)
    return 0


def _socket(args: argparse.Namespace) -> Path:
    from nrd.service.control import control_socket_path, instance_socket_path

    if args.socket:
        return Path(args.socket)
    if args.instance:
        return instance_socket_path(args.instance)
    import os

    if os.environ.get("NRD_CTL_SOCKET"):
        return Path(os.environ["NRD_CTL_SOCKET"])
    path = control_socket_path(None)
    if not path.exists():  # one systemd instance running: its socket
        found = sorted(Path("/run/nrd").glob("*/ctl.sock")) if Path("/run/nrd").is_dir() else []
        if len(found) == 1:
            return found[0]
    return path


def _cmd_ctl(args: argparse.Namespace) -> int:
    from nrd.service.control import ctl_request

    req: dict = {"cmd": args.ctl_command}
    if args.ctl_command == "start":
        req.update(traj=args.traj, controller=args.controller, period_s=args.period, duration_s=args.duration)
    answer = ctl_request(_socket(args), req, timeout_s=args.timeout)
    if getattr(args, "json", False):
        print(json.dumps(answer))
        return 0 if answer.get("ok") else 1
    if not answer.get("ok"):
        print(f"nrd ctl {args.ctl_command}: refused: {answer.get('error')}", file=sys.stderr)
        return 1
    if args.ctl_command == "status":
        print(format_status(answer))
    elif args.ctl_command == "start":
        s = answer["started"]
        print(f"nrd ctl start: {s['traj']} with {s['controller']} accepted; `nrd ctl status` follows it")
        for w in s.get("warnings") or ():
            print(f"  warning: {w}")
    else:
        print(f"nrd ctl abort: {answer.get('aborted')}")
    return 0


def format_status(a: dict) -> str:
    """The human-readable ``nrd ctl status``."""
    s, ln, v, p, rc = a["service"], a["link"], a["vehicle"], a["pose"], a["rc"]
    relay = p.get("relay")
    lines = [f"nrd serve pid {s['pid']}, up {s['uptime_s']:.0f} s on {s['connect']}; {s['missions']} mission(s) flown",
             f"  link: {'up' if ln['up'] else 'DOWN'}"
             + (f" (HEARTBEAT {ln['heartbeat_age_s']:.1f} s ago)" if ln["heartbeat_age_s"] is not None else ""),
             f"  vehicle: {v['mode'] or '?'}, {'armed' if v['armed'] else 'disarmed'}, landed state "
             f"{v['landed_state'] or '?'}, battery {v['battery_pct'] if v['battery_pct'] is not None else '?'} %",
             f"  pose: {p['source']}, " + (f"{p['rate_hz']:.0f} Hz, {p['age_ms']:.0f} ms old" if p["age_ms"] is not None
                                           else "none yet")
             + (f"; {p['mocap']} relayed to PX4: {relay.get('vision_relayed')} sent" if relay else ""),
             f"  RC: " + (f"offboard switch (channel {rc['channel']}) {rc['switch']} ({rc['switch_us']:.0f} us)"
                          if rc["present"] else "no RC")
             + ("" if s["rc_start"] else "; RC start off")]
    if s.get("refusing"):
        lines.append(f"  REFUSING starts: {s['refusing']}")
    if s.get("rc_start_refused"):
        lines.append(f"  RC start REFUSED: {s['rc_start_refused']}")
    m = a.get("mission")
    lines.append(f"  mission: {m['traj']} with {m['controller']} (by {m['source']}), phase {m['phase']}, "
                 f"{m['t_s']:.1f} s" if m else "  mission: none (idle)")
    last = a.get("last_mission")
    if last:
        rmse = last.get("rmse_m")
        lines.append(f"  last mission: {last.get('traj')} {last.get('outcome')}"
                     + (f" ({last['abort_reason']})" if last.get("abort_reason") else "")
                     + (f", RMSE {rmse:.3f} m" if isinstance(rmse, (int, float)) else "")
                     + f"; log {last.get('log_dir')}")
    if s.get("last_error") and not s.get("refusing"):
        lines.append(f"  last error: {s['last_error']}")
    return "\n".join(lines)


def add_parsers(sub) -> None:
    """``serve`` and ``ctl`` under the ``nrd`` subcommands."""
    from nrd.cli_types import log_root
    from nrd.controllers.registry import CONTROLLER_NAMES
    from nrd.trajectories import list_trajectories, trajectory_aliases

    p = sub.add_parser("serve", help="the long-running service: holds the link, flies a mission when the RC "
                                     "offboard switch or `nrd ctl start` asks (systemd: Type=notify)")
    p.add_argument("--config", default=None, help="YAML config (default configs/sim.yaml)")
    p.add_argument("--connect", default=None, help="MAVLink link (default: link.connect, else the built-in "
                                                   "sitl_mock on 127.0.0.1)")
    p.add_argument("--log-root", type=log_root, default="runs", help="run directories and the service's events (default ./runs)")
    p.add_argument("--socket", default=None, help="control socket path (default: service.control_socket, "
                                                  "$RUNTIME_DIRECTORY/ctl.sock, nrd's runtime directory)")
    p.add_argument("--vehicle", default=None, help="sitl_mock vehicle (without --connect)")
    p.add_argument("--scenario", default=None, help="sitl_mock scenario(s) (without --connect)")
    p.add_argument("--pose", default=None, metavar="SOURCE[:ADDRESS]",
                   help="pose source (pose.source / pose.address): px4, or natnet, qtm, vicon with HOST[:PORT]; a "
                        "mocap source is relayed to PX4 all the time; no address and no --connect: the embedded "
                        "sitl_mock's stream")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=_cmd_serve)

    c = sub.add_parser("ctl", help="command a running `nrd serve`: status, start, abort")
    c.add_argument("--socket", default=None, help="the service's control socket")
    c.add_argument("--instance", default=None, help="the systemd instance nrd@INSTANCE (/run/nrd/INSTANCE/ctl.sock)")
    c.add_argument("--timeout", type=_seconds, default=5.0, help="seconds to wait for the answer (default 5)")
    csub = c.add_subparsers(dest="ctl_command", metavar="COMMAND", required=True)
    st = csub.add_parser("status", help="link, mode, armed and landed state, pose, mission, last summary")
    st.add_argument("--json", action="store_true", help="print the answer as one JSON object")
    names = list_trajectories() + sorted(trajectory_aliases())
    s = csub.add_parser("start", help="start a mission (refused with the reason when one runs or it is unsafe)")
    s.add_argument("--traj", default=None, choices=names, metavar="NAME",
                   help="trajectory (default: service.traj)")
    s.add_argument("--period", type=_seconds, default=None, help="trajectory period, s")
    s.add_argument("--controller", default=None, choices=CONTROLLER_NAMES, metavar="NAME",
                   help=f"controller: {', '.join(CONTROLLER_NAMES)} (default: loop.controller)")
    s.add_argument("--duration", type=_seconds, default=None, help="tracking time, s")
    s.add_argument("--json", action="store_true", help="print the answer as one JSON object")
    a = csub.add_parser("abort", help="the mission in progress takes its safe path now: hold, land, disarm")
    a.add_argument("--json", action="store_true", help="print the answer as one JSON object")
    c.set_defaults(func=_cmd_ctl)
