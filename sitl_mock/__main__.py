"""``python -m sitl_mock`` / ``nrd-sitl``: serve a mock PX4 quadrotor in real time.

    nrd-sitl --vehicle x500 --scenario pose_dropout            # UDP, PX4 SITL ports (14580 -> 14540)
    nrd-sitl --pty                                             # a serial pseudo-terminal; prints its path
    nrd-sitl --mocap natnet --mocap-port 1510                  # also an OptiTrack NatNet stream of the true pose

With ``--mocap`` one more line says where the stream is (nrd reads it from the mock's log to learn the port)::

    nrd-sitl: mocap natnet on 127.0.0.1:PORT (body nrd_quad id 1, y-up, 120 Hz)

A fleet (:mod:`sitl_mock.fleet`): K comma-separated ``--remote`` addresses serve K vehicles from this one process,
one announce line each, in order, then one mocap server streaming every body::

    nrd-sitl --remote 127.0.0.1:14541,127.0.0.1:14542 --local-port 14581 --mocap natnet --start-ned "0,0,0;2,0,0"
    nrd-sitl: PX4 sys 1/comp 1 on udp 0.0.0.0:14581 -> 127.0.0.1:14541; vehicle ..., scenario ...
    nrd-sitl: PX4 sys 2/comp 1 on udp 0.0.0.0:14582 -> 127.0.0.1:14542; vehicle ..., scenario ...
    nrd-sitl: mocap natnet on 127.0.0.1:PORT (bodies nrd_quad_1 id 1, nrd_quad_2 id 2, y-up, 120 Hz)

Vehicle i (0-based): MAVLink system id ``--system-id + i``; local port ``--local-port + i`` (0: each ephemeral);
scenario ``--scenario`` then, on top of it (merged after it, its events added), each ``--vehicle-scenario i:NAME``;
random seeds ``+ i * SEED_STRIDE`` (the mock's, the link/mocap streams' and the estimator's drift_seed: vehicle 0
keeps the single-vehicle seeds); start ``--start-ned`` triple i (room / mocap frame, z 0: on the floor); truth log
path i of ``--truth-log``; rigid body ``--mocap-bodies`` name i, id i + 1 (default ``<scenario body_name>_<i+1>``;
one vehicle: the scenario's body name and id).  Where the poses start: without ``--mocap`` each vehicle flies in its
own local frame whose origin is its start (PX4: where EKF2 initialised; LOCAL_POSITION_NED / ODOMETRY read (0, 0, 0)
there) and its truth log is in the room frame (local + start); with ``--mocap`` it flies in the room frame (the EKF
fuses the room-frame vision nrd relays: the pose reads the start position from the first message on).

Every bad argument or config file ends as one ``nrd-sitl: error: ...`` line (exit 2).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import math
import signal
import sys
from dataclasses import dataclass
from typing import Optional

from nrd.core.config import ConfigError

__all__ = ["main", "build_parser", "plan_fleet", "VehiclePlan", "SEED_STRIDE"]


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{v} is not a UDP port (0..65535)")
    return v


def build_parser() -> argparse.ArgumentParser:
    from sitl_mock.scenarios import list_scenarios
    from sitl_mock.vehicle import list_vehicles

    p = argparse.ArgumentParser(prog="nrd-sitl", description="A scripted PX4-like MAVLink autopilot with quadrotor physics.")
    p.add_argument("--vehicle", default="x500v2_paper", help=f"vehicle model: {', '.join(list_vehicles())} or a YAML path")
    p.add_argument("--scenario", default=None,
                   help=f"scenario(s), comma-separated: {', '.join(list_scenarios())} or YAML paths")
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--pty", action="store_true", help="serve on a pseudo-terminal instead of UDP")
    g.add_argument("--remote", default="127.0.0.1:14540",
                   help="UDP HOST:PORT the companion listens on (PX4 SITL: 14540); comma-separated: one vehicle each")
    p.add_argument("--local-port", type=_port, default=14580,
                   help="UDP port PX4 sends from (PX4 SITL: 14580); vehicle i: this + i (0: each ephemeral)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--signing-key-file", default=None, metavar="PATH",
                   help="MAVLink 2 signing: sign every frame and refuse unsigned ones (key from `nrd keygen`, mode 0600)")
    p.add_argument("--mocap", choices=("natnet", "qtm"), default=None,
                   help="also stream the true pose as a motion-capture system: OptiTrack NatNet (UDP) or QTM RT (TCP)")
    p.add_argument("--truth-log", default=None, metavar="PATH",
                   help="write the true position (t_s,x,y,z at 100 Hz, t on the monotonic clock) to PATH "
                        "(a fleet: PATH1,PATH2,... one per vehicle, room frame)")
    p.add_argument("--mocap-port", type=_port, default=0,
                   help="the mocap server's port on 127.0.0.1 (NatNet command / QTM RT port; 0 = any free one)")
    p.add_argument("--system-id", default="1", metavar="N",
                   help="MAVLink system id of the (first) vehicle, 1..255; vehicle i has N + i")
    p.add_argument("--start-ned", default=None, metavar="X,Y,Z;...",
                   help="each vehicle's true start position (m, NED, room / mocap frame; z 0: on the floor)")
    p.add_argument("--vehicle-scenario", action="append", default=[], metavar="I:NAME",
                   help="vehicle I (0-based) also gets scenario NAME, on top of --scenario (repeatable)")
    p.add_argument("--mocap-bodies", default=None, metavar="NAME1,NAME2,...",
                   help="the rigid bodies' names, one per vehicle (ids 1..K; default <body_name>_1..K, one "
                        "vehicle: the scenario's)")
    return p


#: vehicle i's random seeds are vehicle 0's + i * SEED_STRIDE (a prime: the streams of the fleet never coincide)
SEED_STRIDE = 7919


@dataclass(frozen=True)
class VehiclePlan:
    """One vehicle of the command line: what :func:`plan_fleet` read for it."""

    index: int
    system_id: int
    remote: Optional[tuple[str, int]]  # None: --pty
    local_port: int
    scenario: Optional[str]
    start_ned_m: tuple[float, float, float]
    truth_log: Optional[str]
    body_name: Optional[str]  # None: the scenario's (one vehicle without --mocap-bodies)


def _remote(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--remote {text!r}: expected HOST:PORT, e.g. 127.0.0.1:14540 "
                         "(several vehicles: HOST:PORT,HOST:PORT,...)")
    return host, int(port)


def _start_positions(text: Optional[str], k: int) -> list[tuple[float, float, float]]:
    if text is None:
        return [(0.0, 0.0, 0.0)] * k
    triples = text.split(";")
    if len(triples) != k:
        raise ValueError(f"--start-ned has {len(triples)} position(s) for {k} vehicle(s): give one x,y,z per "
                         "vehicle, separated by ';' (e.g. \"0,0,0;2,0,0\")")
    out = []
    for i, t in enumerate(triples):
        parts = t.split(",")
        try:
            xyz = tuple(float(v) for v in parts)
        except ValueError:
            xyz = ()
        if len(xyz) != 3 or not all(math.isfinite(v) for v in xyz):
            raise ValueError(f"--start-ned position {i} {t.strip()!r}: expected three finite numbers x,y,z (m, NED)")
        if xyz[2] != 0.0:
            raise ValueError(f"--start-ned position {i}: z {xyz[2]:g} m; the vehicles start at rest on the floor: "
                             "give z 0")
        out.append(xyz)
    return out


def plan_fleet(args) -> list[VehiclePlan]:
    """The vehicles of the command line (module docstring); ValueError naming the bad option and its fix."""
    try:
        first_id = int(args.system_id)
    except ValueError:
        first_id = -1
    if not 1 <= first_id <= 255:
        raise ValueError(f"--system-id {args.system_id!r}: expected a MAVLink system id 1..255")
    remotes = [None] if args.pty else [_remote(r.strip() if "," in args.remote else r) for r in args.remote.split(",")]
    k = len(remotes)
    if first_id + k - 1 > 255:
        raise ValueError(f"--system-id {first_id} with {k} vehicles needs ids up to {first_id + k - 1}: "
                         f"give --system-id <= {256 - k}")
    if args.local_port and args.local_port + k - 1 > 65535:
        raise ValueError(f"--local-port {args.local_port} with {k} vehicles needs ports up to "
                         f"{args.local_port + k - 1}: give a lower one (or 0: ephemeral)")
    starts = _start_positions(args.start_ned, k)
    extra: list[list[str]] = [[] for _ in range(k)]
    for item in args.vehicle_scenario:
        index, sep, name = item.partition(":")
        if not sep or not index.strip().isdigit() or not name.strip():
            raise ValueError(f"--vehicle-scenario {item!r}: expected I:NAME, e.g. 1:link_outage")
        if int(index) >= k:
            raise ValueError(f"--vehicle-scenario {item!r}: vehicle {int(index)} does not exist (there are {k}: "
                             f"0..{k - 1}, one per --remote)")
        extra[int(index)].append(name.strip())
    if args.truth_log is None:
        logs: list = [None] * k
    elif k == 1:
        logs = [args.truth_log]
    else:
        logs = args.truth_log.split(",")
        if len(logs) != k or not all(p.strip() for p in logs):
            raise ValueError(f"--truth-log has {len(logs)} path(s) for {k} vehicles: give PATH1,...,PATH{k}")
    bodies: list = [None] * k
    if args.mocap_bodies is not None:
        if not args.mocap:
            raise ValueError("--mocap-bodies names the rigid bodies of --mocap natnet|qtm: add --mocap")
        bodies = [b.strip() for b in args.mocap_bodies.split(",")]
        if len(bodies) != k:
            raise ValueError(f"--mocap-bodies has {len(bodies)} name(s) for {k} vehicle(s): give one per vehicle")
        if len(set(bodies)) != k:
            raise ValueError(f"--mocap-bodies {args.mocap_bodies!r}: every rigid body needs its own name")
    plans = []
    for i in range(k):
        spec = ",".join(([args.scenario] if args.scenario else []) + extra[i]) or None
        local = args.local_port + i if args.local_port else 0
        plans.append(VehiclePlan(i, first_id + i, remotes[i], local, spec, starts[i], logs[i], bodies[i]))
    return plans


def mocap_line(protocol: str, endpoint) -> str:
    """The one line announcing the mocap server (nrd parses ``nrd-sitl: mocap <protocol> on 127.0.0.1:PORT``)."""
    cfg, frame = endpoint.mocap_model.config, endpoint.mocap_model.frame
    return (f"nrd-sitl: mocap {protocol} on {endpoint.mocap_address} "
            f"(body {cfg.body_name} id {cfg.body_id}, {frame}, {cfg.rate_hz:g} Hz)")


def fleet_mocap_line(protocol: str, fleet) -> str:
    """:func:`mocap_line` of a fleet's one server: every body, in vehicle order."""
    models = [ep.mocap_model for ep in fleet.endpoints]
    bodies = "bodies " + ", ".join(f"{m.config.body_name} id {m.config.body_id}" for m in models)
    return (f"nrd-sitl: mocap {protocol} on {fleet.mocap_address} "
            f"({bodies}, {models[0].frame}, {models[0].config.rate_hz:g} Hz)")


def _vehicle(plan: VehiclePlan, args, k: int, key, ts):
    """Vehicle ``plan``'s SitlMock and MockEndpoint (not started)."""
    from sitl_mock.endpoint import EndpointConfig, MockEndpoint
    from sitl_mock.scenarios import load_scenarios
    from sitl_mock.sim import SitlMock

    i = plan.index
    scenario = load_scenarios(plan.scenario)
    seed, ep_seed = args.seed, None
    if i > 0:  # independent noise; vehicle 0 keeps the single-vehicle seeds
        seed = (scenario.seed if args.seed is None else args.seed) + i * SEED_STRIDE
        ep_seed = scenario.seed + 104729 + i * SEED_STRIDE  # MockEndpoint's own default is scenario.seed + 104729
        est = scenario.estimator
        scenario = dataclasses.replace(scenario, estimator=dataclasses.replace(
            est, drift_seed=(est.drift_seed + i * SEED_STRIDE) % 2**31))
    # with --mocap the vehicle flies in the room frame (its EKF fuses the room-frame vision); without, in its own
    # local frame from its start (EKF2's origin), the room offset added to its truth only
    start, offset = (plan.start_ned_m, (0.0, 0.0, 0.0)) if args.mocap else ((0.0, 0.0, 0.0), plan.start_ned_m)
    kw = dict(start_pos_ned_m=start) if any(start) else {}
    mock = SitlMock(args.vehicle, scenario, seed=seed, system_id=plan.system_id, signing_key=key,
                    signing_timestamp=ts or 0, **kw)
    # a lab's PX4 fuses the relayed motion capture (EKF2 external vision): on with --mocap
    if args.mocap:
        mock.set_up_for_vision()
    mocap_config = None
    if args.mocap and (plan.body_name is not None or k > 1):
        name = plan.body_name if plan.body_name is not None else f"{scenario.mocap.body_name}_{i + 1}"
        mocap_config = dataclasses.replace(scenario.mocap, body_name=name,
                                           body_id=i + 1 if k > 1 else scenario.mocap.body_id)
    if plan.remote is None:
        cfg = EndpointConfig(transport="pty", mocap=args.mocap, mocap_port=args.mocap_port)
    else:
        cfg = EndpointConfig(transport="udp", local_port=plan.local_port, remote_host=plan.remote[0],
                             remote_port=plan.remote[1], mocap=args.mocap, mocap_port=args.mocap_port)
    endpoint = MockEndpoint(mock, cfg, seed=ep_seed, mocap_config=mocap_config, serve_mocap=k == 1,
                            room_offset_ned_m=offset)
    return mock, endpoint


def _announce(plan: VehiclePlan, args, mock, endpoint) -> str:
    remote = args.remote if plan.remote is None or "," not in args.remote else f"{plan.remote[0]}:{plan.remote[1]}"
    where = endpoint.address if args.pty else f"udp {endpoint.address} -> {remote}"
    return (f"nrd-sitl: PX4 sys {plan.system_id}/comp 1 on {where}; vehicle {mock.nominal_model.name}, "
            f"scenario {mock.scenario.name}")


async def _serve(args) -> int:
    from sitl_mock.fleet import FleetEndpoint

    plans = plan_fleet(args)
    key = ts = None
    if args.signing_key_file is not None:
        import time

        from nrd.link.codec import signing_timestamp_from_unix
        from nrd.link.signing import load_key

        key, ts = load_key(args.signing_key_file), signing_timestamp_from_unix(time.time())
    vehicles = [_vehicle(plan, args, len(plans), key, ts) for plan in plans]
    fleet = None
    if len(vehicles) == 1:
        runner = endpoint = vehicles[0][1]
    else:
        runner = fleet = FleetEndpoint([ep for _, ep in vehicles], mocap=args.mocap, mocap_port=args.mocap_port)
    try:
        await runner.start()
        for plan, (_, ep) in zip(plans, vehicles):
            if plan.truth_log:
                ep.open_truth_log(plan.truth_log)
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, runner.stop)
        for plan, (mock, ep) in zip(plans, vehicles):
            print(_announce(plan, args, mock, ep), flush=True)
        if fleet is None:
            if endpoint.mocap_server is not None:
                print(mocap_line(args.mocap, endpoint), flush=True)
        elif fleet.mocap_server is not None:
            print(fleet_mocap_line(args.mocap, fleet), flush=True)
        await runner.run(args.duration)
    finally:
        runner.close()
    return 0


def _attach_values(argv: list, options=("--start-ned",)) -> list:
    """``--start-ned -1,0,0`` as ``--start-ned=-1,0,0``: argparse takes a value starting with '-' for an option."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in options and i + 1 < len(argv):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def main(argv=None) -> int:
    args = build_parser().parse_args(_attach_values(list(sys.argv[1:] if argv is None else argv)))
    try:
        return asyncio.run(_serve(args))
    except (ConfigError, ValueError, OSError) as exc:
        print(f"nrd-sitl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
