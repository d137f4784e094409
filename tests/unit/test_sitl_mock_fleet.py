"""sitl_mock fleet (issue "fleet"): several vehicles in one ``nrd-sitl`` process, one mocap server streaming every
body.  Checked from outside: the MAVLink each vehicle sends on its own UDP port (decoded by nrd's codec), the
NatNet / QTM frames decoded by hand from the protocol's layout and by nrd's own pose sources configured for one
body, the truth logs, and the command line's errors."""

from __future__ import annotations

import asyncio
import math
import re
import socket
import struct
import subprocess
import sys
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.core.frames import ned_from_mocap
from nrd.link.codec import MavCodec
from sitl_mock.__main__ import SEED_STRIDE, build_parser, main, plan_fleet
from sitl_mock.mocap.model import MocapFrame, group_captures

ANNOUNCE = re.compile(r"nrd-sitl: PX4 sys (\d+)/comp 1 on udp 0\.0\.0\.0:(\d+) -> 127\.0\.0\.1:(\d+); vehicle \S+, "
                      r"scenario \S+")


def _sockets(k):
    socks = []
    for _ in range(k):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        socks.append(s)
    return socks


def _start(args, lines):
    """The mock as a process; returns (process, its first ``lines`` stdout lines)."""
    proc = subprocess.Popen([sys.executable, "-m", "sitl_mock", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    out = [proc.stdout.readline().rstrip("\n") for _ in range(lines)]
    if not all(out):
        proc.kill()
        raise AssertionError(f"the mock printed {out!r}; stderr: {proc.stderr.read()}")
    return proc, out


def _collect(socks, seconds):
    """MAVLink messages per socket for ``seconds``: [(message, sender address)] each."""
    codecs = [MavCodec(255, 190) for _ in socks]
    got = [[] for _ in socks]
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        idle = True
        for s, c, g in zip(socks, codecs, got):
            try:
                data, addr = s.recvfrom(65536)
            except BlockingIOError:
                continue
            idle = False
            g.extend((m, addr) for m in c.feed(data, datagram=True))
        if idle:
            time.sleep(0.002)
    return got


def _fleet(tmp_path, k, extra=(), seconds=1.5, lines=None):
    """Run a K-vehicle mock sending to K sockets of ours; (announce lines, messages per socket, truth rows per
    vehicle)."""
    socks = _sockets(k)
    logs = [tmp_path / f"truth{i}.csv" for i in range(k)]
    remotes = ",".join(f"127.0.0.1:{s.getsockname()[1]}" for s in socks)
    args = ["--remote", remotes, "--local-port", "0", "--duration", str(seconds + 1.0),
            "--truth-log", ",".join(map(str, logs)), *extra]
    proc, out = _start(args, lines or k)
    try:
        got = _collect(socks, seconds)
        proc.wait(timeout=30)
    finally:
        proc.kill()
        for s in socks:
            s.close()
    truth = [[tuple(map(float, row.split(","))) for row in p.read_text().splitlines()] for p in logs]
    return out, got, truth, socks


def test_three_vehicles_three_ports_three_system_ids(tmp_path):
    out, got, truth, socks = _fleet(tmp_path, 3, ["--system-id", "7"])
    ports = []
    for i, line in enumerate(out):
        m = ANNOUNCE.fullmatch(line)
        assert m, line
        assert int(m.group(1)) == 7 + i
        ports.append(int(m.group(2)))
    assert len(set(ports)) == 3
    for i, msgs in enumerate(got):
        beats = [(m, a) for m, a in msgs if m.get_type() == "HEARTBEAT"]
        assert len(beats) >= 1, f"vehicle {i}: no HEARTBEAT"
        # every message on socket i is vehicle i's (its system id, from its announced port)
        assert {m.get_srcSystem() for m, _ in msgs} == {7 + i}
        assert {a[1] for _, a in msgs} == {ports[i]}
    assert all(len(rows) > 50 for rows in truth)


def _local_positions(msgs):
    return [(m.x, m.y, m.z) for m, _ in msgs if m.get_type() == "LOCAL_POSITION_NED"]


def test_vehicle_scenario_applies_to_its_vehicle_only(tmp_path):
    mute = tmp_path / "mute.yaml"
    mute.write_text("name: mute\nevents:\n  - {t_s: 0.0, kind: link_outage, duration_s: 30.0, direction: downlink}\n")
    out, got, _, _ = _fleet(tmp_path, 3, ["--vehicle-scenario", f"1:{mute}"], seconds=1.0)
    assert [line.rsplit("scenario ", 1)[1] for line in out] == ["default", "mute", "default"]
    assert got[1] == [] and got[0] and got[2]  # vehicle 1 says nothing, the others speak


def test_start_positions_without_mocap_local_origin_at_the_start_truth_in_the_room(tmp_path):
    starts = [(0.0, 0.0, 0.0), (2.0, -1.5, 0.0)]
    out, got, truth, _ = _fleet(tmp_path, 2, ["--start-ned", "0,0,0;2,-1.5,0"])
    for i, start in enumerate(starts):
        local = _local_positions(got[i])
        assert len(local) > 10
        # PX4: the local origin is where EKF2 initialised, the vehicle's start (it sits there, disarmed)
        assert max(abs(v) for p in local for v in p) < 1e-3
        # the truth log is in the room frame: the start, every row
        assert all(math.dist(row[1:], start) < 1e-4 for row in truth[i])


def test_start_positions_with_mocap_the_pose_is_in_the_room(tmp_path):
    starts = [(0.0, 0.0, 0.0), (2.0, -1.5, 0.0)]
    out, got, truth, _ = _fleet(tmp_path, 2, ["--start-ned", "0,0,0;2,-1.5,0", "--mocap", "natnet"], lines=3)
    assert re.fullmatch(r"nrd-sitl: mocap natnet on 127\.0\.0\.1:(\d+) \(bodies nrd_quad_1 id 1, nrd_quad_2 id 2, "
                        r"y-up, 120 Hz\)", out[2])
    assert out[2].split(" on ", 1)[1].split()[0].startswith("127.0.0.1:")  # how nrd reads the port
    for i, start in enumerate(starts):
        local = _local_positions(got[i])
        assert len(local) > 10
        assert all(math.dist(p, start) < 1e-3 for p in local)
        assert all(math.dist(row[1:], start) < 1e-4 for row in truth[i])


# --- the multi-body mocap stream ------------------------------------------------------------------------------

_STARTS = [(0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (-1.0, 3.0, 0.0)]  # the last: "--start-ned -1,..." must parse
_START_ARG = ";".join(",".join(f"{v:g}" for v in p) for p in _STARTS)


def _mocap_fleet(protocol, seconds=6.0):
    socks = _sockets(3)
    remotes = ",".join(f"127.0.0.1:{s.getsockname()[1]}" for s in socks)
    proc, out = _start(["--remote", remotes, "--local-port", "0", "--duration", str(seconds), "--mocap", protocol,
                        "--start-ned", _START_ARG], 4)
    port = int(out[3].split(" on ", 1)[1].split()[0].rpartition(":")[2])
    return proc, socks, port


def _stop(proc, socks):
    proc.kill()
    proc.wait(timeout=10)
    for s in socks:
        s.close()


class _Clock:
    def now(self):
        return time.monotonic()


class _Sink:
    def __init__(self):
        self.poses = []

    def accept_pose(self, pose):
        self.poses.append(pose)
        return True


_RB = struct.Struct("<i3f4ffh")


def _natnet_frames(port, n=40):
    """NAT_FRAMEOFDATA decoded from the NatNet 3.1 layout: [(frame number, {id: pos})]."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        s.settimeout(2.0)
        s.sendto(struct.pack("<HH", 0, 0), ("127.0.0.1", port))  # NAT_CONNECT
        frames = []
        while len(frames) < n:
            data, _ = s.recvfrom(65536)
            mid, _size = struct.unpack_from("<HH", data)
            if mid != 7:
                continue
            number, _sets, _unlabeled, count = struct.unpack_from("<iiii", data, 4)
            bodies = {}
            for j in range(count):
                rb = _RB.unpack_from(data, 20 + j * _RB.size)
                bodies[rb[0]] = (rb[1], rb[2], rb[3])
            frames.append((number, bodies))
    return frames


def _body_2_poses(protocol, source_cls, raw=None):
    """A 3-vehicle mock streaming ``protocol``; nrd's ``source_cls`` configured for body 2 (``nrd_quad_2``) listens
    for 0.4 s.  Returns (its poses, what ``raw(port)`` read first)."""
    proc, socks, port = _mocap_fleet(protocol)
    try:
        first = raw(port) if raw is not None else None
        sink = _Sink()

        async def go():
            src = source_cls(sink, _Clock(), address=f"127.0.0.1:{port}", body="nrd_quad_2", connect_timeout_s=3.0,
                             first_frame_timeout_s=3.0, velocity="filter")
            await src.start()
            await asyncio.sleep(0.4)
            await src.stop()

        asyncio.run(go())
    finally:
        _stop(proc, socks)
    assert len(sink.poses) > 20
    for pose in sink.poses:  # vehicle 2's truth (within the 0.2 mm noise), never vehicle 1's (2 m away)
        assert math.dist(pose.pos_ned_m, _STARTS[1]) < 0.005
    return sink.poses, first


def test_natnet_one_frame_carries_every_body_and_nrd_picks_body_2():
    from nrd.pose.natnet_source import NatNetPoseSource

    _, frames = _body_2_poses("natnet", NatNetPoseSource, _natnet_frames)
    numbers = [f[0] for f in frames]
    assert numbers == sorted(numbers) and len(set(numbers)) == len(numbers)  # one frame per capture
    noise = {1: [], 2: []}
    for _, bodies in frames:
        assert sorted(bodies) == [1, 2, 3]
        for body_id, pos in bodies.items():
            ned = ned_from_mocap(pos, "y-up")
            assert math.dist(ned, _STARTS[body_id - 1]) < 0.005  # 0.2 mm noise per axis
            if body_id in noise:
                noise[body_id].append(tuple(a - b for a, b in zip(ned, _STARTS[body_id - 1])))
    assert noise[1] != noise[2]  # each vehicle's own random stream


def test_qtm_nrd_picks_body_2_of_three():
    from nrd.pose.qtm_source import QtmPoseSource

    _body_2_poses("qtm", QtmPoseSource)


# --- the command line ------------------------------------------------------------------------------------------

_R3 = "127.0.0.1:1,127.0.0.1:2,127.0.0.1:3"


@pytest.mark.parametrize("argv, says", [
    (["--remote", _R3, "--start-ned", "0,0,0;1,1,0"], "--start-ned has 2 position(s) for 3 vehicle(s)"),
    (["--remote", _R3, "--start-ned", "0,0,0;1,x,0;2,2,0"], "--start-ned position 1"),
    (["--start-ned", "0,0,-1"], "give z 0"),
    (["--remote", _R3, "--vehicle-scenario", "7:link_outage"], "vehicle 7 does not exist (there are 3: 0..2"),
    (["--vehicle-scenario", "one:link_outage"], "expected I:NAME"),
    (["--system-id", "0"], "--system-id '0': expected a MAVLink system id 1..255"),
    (["--system-id", "abc"], "--system-id 'abc'"),
    (["--remote", _R3, "--system-id", "254"], "give --system-id <= 253"),
    (["--remote", _R3, "--truth-log", "a.csv,b.csv"], "--truth-log has 2 path(s) for 3 vehicles"),
    (["--remote", _R3, "--mocap-bodies", "a,b,c"], "add --mocap"),
    (["--remote", _R3, "--mocap", "qtm", "--mocap-bodies", "a,a,b"], "its own name"),
    (["--remote", "127.0.0.1:1,nowhere"], "--remote 'nowhere': expected HOST:PORT"),
    (["--remote", _R3, "--local-port", "65534"], "needs ports up to 65536"),
    (["--remote", _R3, "--vehicle-scenario", "1:no_such_scenario"], "scenario not found"),
])
def test_bad_fleet_options_one_error_line_exit_2(capsys, argv, says):
    assert main([*argv, "--duration", "0.1"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("nrd-sitl: error: "), err
    assert says in lines[0]


def test_single_vehicle_announce_line_unchanged():
    (s,) = _sockets(1)
    try:
        proc, out = _start(["--remote", f"127.0.0.1:{s.getsockname()[1]}", "--local-port", "0", "--duration", "0.3"],
                           1)
        rest, _ = proc.communicate(timeout=30)
    finally:
        s.close()
    assert re.fullmatch(r"nrd-sitl: PX4 sys 1/comp 1 on udp 0\.0\.0\.0:\d+ -> 127\.0\.0\.1:\d+; "
                        r"vehicle x500v2_paper, scenario default", out[0])
    assert rest == ""


def test_plan_vehicle_scenarios_seeds_and_ports():
    args = build_parser().parse_args(["--remote", _R3, "--local-port", "15000", "--scenario", "wind_gusts",
                                      "--vehicle-scenario", "1:link_outage", "--vehicle-scenario", "1:pose_dropout",
                                      "--system-id", "3"])
    plans = plan_fleet(args)
    assert [p.system_id for p in plans] == [3, 4, 5]
    assert [p.local_port for p in plans] == [15000, 15001, 15002]
    assert [p.remote for p in plans] == [("127.0.0.1", 1), ("127.0.0.1", 2), ("127.0.0.1", 3)]
    assert [p.scenario for p in plans] == ["wind_gusts", "wind_gusts,link_outage,pose_dropout", "wind_gusts"]
    assert SEED_STRIDE > 1000 and all(SEED_STRIDE % d for d in range(2, int(SEED_STRIDE ** 0.5) + 1))


@settings(max_examples=60, deadline=None)
@given(k=st.integers(1, 6), first=st.integers(1, 250),
       starts=st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=6, max_size=6))
def test_plan_round_trips_ids_ports_and_starts(k, first, starts):
    if first + k - 1 > 255:
        return
    remote = ",".join(f"127.0.0.1:{20000 + i}" for i in range(k))
    text = ";".join(f"{x!r},{y!r},0" for x, y in starts[:k])
    plans = plan_fleet(build_parser().parse_args(["--remote", remote, "--local-port", "0", "--system-id", str(first),
                                                  f"--start-ned={text}"]))
    assert [p.system_id for p in plans] == list(range(first, first + k))
    assert all(p.local_port == 0 for p in plans)
    assert [p.start_ned_m for p in plans] == [(x, y, 0.0) for x, y in starts[:k]]
    assert [p.remote[1] for p in plans] == [20000 + i for i in range(k)]


def _f(k, body, t_send):
    return MocapFrame(k, k / 120.0, t_send, body, f"b{body}", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), True)


@settings(max_examples=100, deadline=None)
@given(kept=st.lists(st.lists(st.booleans(), min_size=5, max_size=5), min_size=1, max_size=4))
def test_group_captures_one_group_per_capture_bodies_in_order(kept):
    per_body = [[_f(k, b + 1, k / 120.0 + 0.004 + 0.001 * b) for k in range(5) if keep[k]]
                for b, keep in enumerate(kept)]
    groups = group_captures(per_body)
    expect = [k for k in range(5) if any(keep[k] for keep in kept)]
    assert [g[0].frame_number for g in groups] == expect
    for g in groups:
        k = g[0].frame_number
        assert all(f.frame_number == k for f in g)
        assert [f.body_id for f in g] == [b + 1 for b, keep in enumerate(kept) if keep[k]]
