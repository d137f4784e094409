"""``nrd trajectories``, ``nrd fly``, ``nrd sim``, ``nrd kill`` and ``nrd keygen``: their argument parsers and
commands (nrd.cli wires them in), and what ``nrd bench loop`` shares with fly and sim (:func:`make_viewer`)."""

from __future__ import annotations

import argparse
import json

from nrd.cli_types import (UserError, duration_s, log_root, period_s, positive_float, progress, seconds, seed,
                           with_pose, with_schedule)

__all__ = ["add_parsers", "make_viewer", "exit_code"]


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

    cfg = with_schedule(load_app_config(args.config), args.schedule)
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


def exit_code(summary: dict) -> int:
    """0 completed; 2 refused before arming for a configuration to fix (the pose source's self-test, rate band, a
    PX4 not fusing the relayed vision); 3 completed but the flight log could not all be written (``log_degraded``,
    #25 row 9: the flight went on, its record did not); 1 any other end."""
    if summary and summary.get("refused"):
        return 2
    if not (summary and summary.get("outcome") == "completed"):
        return 1
    return 3 if summary.get("log_degraded") else 0


def make_viewer(args: argparse.Namespace, cfg, traj):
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


def _run_mission(args: argparse.Namespace, run, **extra) -> int:
    """``nrd sim`` / ``nrd fly``: a bad --rerun is one error line before anything starts; then the mission by
    ``run`` (:func:`nrd.app.runner.run_sim` or ``run_fly``) with the shared flags and ``extra``, its summary printed."""
    from nrd.viz.rerun_view import parse_rerun_args

    parse_rerun_args(args.rerun)
    cfg, traj = _mission_inputs(args)
    summary = run(cfg, traj, args.controller or cfg.loop.controller, vehicle=args.vehicle, scenario=args.scenario,
                  duration_s=args.duration, run_root=args.log_root, on_progress=None if args.json else progress,
                  viewer=make_viewer(args, cfg, traj), **extra)
    _print_summary(summary, args.json)
    return exit_code(summary)


def _cmd_sim(args: argparse.Namespace) -> int:
    from nrd.app.runner import run_sim

    return _run_mission(args, run_sim, seed=args.seed)


def _cmd_fly(args: argparse.Namespace) -> int:
    from nrd.app.runner import run_fly
    from nrd.link.connection import parse_connection

    if args.connect is not None:
        parse_connection(args.connect)  # a bad string is a clear error before anything starts
    return _run_mission(args, run_fly, connect=args.connect)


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


def add_parsers(sub) -> None:
    """``trajectories``, ``fly``, ``sim``, ``kill`` and ``keygen`` under the ``nrd`` subcommands."""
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
