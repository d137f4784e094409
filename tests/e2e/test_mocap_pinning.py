"""Issue #25 "Also": the NatNet pose source admits only the server's datagrams.

sitl_mock's NatNet server streams the true pose at 120 Hz to nrd's NatNetPoseSource (the real ``natnet`` library)
on 127.0.0.1 while a forger on another port sends NAT_FRAMEOFDATA of the same rigid body, 5 cm off, straight to the
client's socket.  Before: the library decoded the forger's frames as Motive's.  Now they are dropped undecoded and
counted (``counters['foreign_dropped']``, the summary's ``mocap``), one event names the sender, and every frame the
source took is the server's.  The pure rule (ServerPin, the NAT_SERVERINFO data port) is tested below; QTM's RT
stream is one TCP connection to the configured server (nothing else can write into it): its source checks the
connected peer.
"""

from __future__ import annotations

import asyncio
import socket

import pytest

from nrd.pose.natnet_source import NatNetPoseSource, ServerPin, server_data_port
from nrd.telemetry.state import VehicleState
from sitl_mock.mocap.model import MocapConfig
from sitl_mock.mocap.natnet_server import NatNetServer, pack_frame_of_data, pack_server_info

from .test_mocap_fly import Clock, _frame

pytestmark = pytest.mark.slow


async def _natnet_with_a_forger():
    srv = NatNetServer(MocapConfig(body_name="nrd_quad"), 0)
    await srv.start()
    v = VehicleState(Clock(), pose_source="natnet")
    events = []
    src = NatNetPoseSource(v, Clock(), address=f"127.0.0.1:{srv.port}", body="nrd_quad", connect_timeout_s=1.0,
                           first_frame_timeout_s=1.0, velocity="filter",
                           on_event=lambda t, kind, **f: events.append((kind, f)))
    v.add_source(src)
    forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    forger.bind(("127.0.0.1", 0))
    forged = 0
    stop = asyncio.Event()

    async def pump():
        nonlocal forged
        k = 0
        while not stop.is_set():
            srv.send(_frame(k))
            if srv.clients:  # the client's socket, as anyone on the network could learn it
                f = _frame(k, pos=(0.5, 1.0, -0.25))
                forger.sendto(pack_frame_of_data(f, f.pos, f.quat_wxyz, 0.0, srv.config.clock_hz), srv.clients[0])
                forged += 1
            k += 1
            await asyncio.sleep(1 / 120)

    task = asyncio.create_task(pump())
    try:
        await src.start()
        await asyncio.sleep(0.5)
    finally:
        stop.set()
        await task
        await src.stop()
        srv.close()
        port = forger.getsockname()[1]
        forger.close()
    return v, src, srv.frames_sent, forged, events, port


def test_natnet_drops_a_forgers_frames():
    v, src, sent, forged, events, port = asyncio.run(_natnet_with_a_forger())
    c = src.counters
    print(f"\nserver frames {sent}, forged {forged}; source: {c}")
    assert forged > 40 and c["frames"] <= sent, c  # every frame taken is the server's
    assert c["foreign_dropped"] >= forged - 2 and c["foreign_dropped"] <= forged  # (the last may be in flight)
    assert v.pose.pos_ned_m == pytest.approx((0.5, -0.2, -1.0), abs=1e-6)  # the server's pose, never 5 cm off
    dropped = [f for kind, f in events if kind == "mocap_foreign_dropped"]
    assert len(dropped) == 1 and dropped[0]["sender"] == f"127.0.0.1:{port}", events


def test_server_pin_rule():
    p = ServerPin("10.0.0.5", {1510, 1511})
    assert p.admit(("10.0.0.5", 1510)) and p.admit(("10.0.0.5", 1511))
    assert not p.admit(("10.0.0.5", 4000)) and not p.admit(("10.0.0.6", 1510))
    assert p.dropped == 2 and set(p.dropped_by_addr) == {("10.0.0.5", 4000), ("10.0.0.6", 1510)}
    first = ServerPin("10.0.0.5")  # the data socket: the first port of the server that streams
    assert not first.admit(("10.0.0.9", 1511)) and first.admit(("10.0.0.5", 50000)) and first.ports == {50000}
    assert not first.admit(("10.0.0.5", 50001))
    anyone = ServerPin(None)  # a server name that did not resolve: the first sender
    assert anyone.admit(("10.0.0.7", 1510)) and not anyone.admit(("10.0.0.8", 1510))
    for i in range(40):
        p.admit(("10.1.0.1", i))
    assert len(p.dropped_by_addr) == 16 and p.dropped == 42


def test_server_info_data_port():
    assert server_data_port(pack_server_info(1_000_000, 1511)) == 1511
    assert server_data_port(pack_server_info(1_000_000, 1511)[:200]) is None
    assert server_data_port(b"\x07\x00" + bytes(300)) is None  # not NAT_SERVERINFO


def test_qtm_frames_come_over_the_one_connection_to_the_configured_server():
    from .test_mocap_fly import _qtm_case

    v, src = asyncio.run(_qtm_case("nrd_quad", True))
    assert src.server is not None and src.server[0] == "127.0.0.1" and src.counters["foreign_dropped"] == 0
    assert src.counters["poses"] > 20
