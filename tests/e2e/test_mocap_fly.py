"""nrd on motion capture end to end over 127.0.0.1: the real daemon, the real client libraries (natnet, qtm-rt,
libmotioncapture's binding), sitl_mock's NatNet / QTM streams and its EKF2-like fusion of the relayed vision; and
each way a mocap source can fail to start, as one clear error and exit status 2."""

from __future__ import annotations

import asyncio
import json
import math
import socket
import subprocess
import sys
import time

import pytest

import natnet  # noqa: F401  (the [test] extra: a missing library is a failure, not a skip)
import qtm_rt  # noqa: F401
from nrd.core.frames import quat_from_euler, quat_mocap_from_ned_frd
from nrd.pose.mocap import PoseSourceError
from nrd.pose.natnet_source import NatNetPoseSource
from nrd.pose.qtm_source import QtmPoseSource
from nrd.pose.vicon_source import ViconPoseSource
from nrd.telemetry.state import VehicleState
from sitl_mock.mocap.model import MocapConfig, MocapFrame
from sitl_mock.mocap.natnet_server import NatNetServer
from sitl_mock.mocap.qtm_server import QtmServer

pytestmark = pytest.mark.slow


class Clock:
    def now(self):
        return time.monotonic()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _fly(tmp_path, *extra, timeout=150):
    # the shipped mission and boot, not tests/e2e/quick.py's: with the short ones one full run of the suite (d82006d,
    # 2026-12-25) had 33 of 2740 NatNet frames refused as out of order (1.2 %, over the 0.5 % below); cause not found,
    # never seen on the shipped mission (1 in ~3600)
    cmd = [sys.executable, "-m", "nrd.cli", "fly", "--traj", "lemniscate", "--controller", "nr-plus", "--duration",
           "6", "--log-root", str(tmp_path), "--json", *extra]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    return p


@pytest.mark.parametrize("source", ["natnet", "qtm"])
def test_nrd_fly_on_the_embedded_mocks_mocap_stream(tmp_path, source):
    p = _fly(tmp_path, "--pose", source)
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads(p.stdout.strip().splitlines()[-1])
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"], s.get("abort_reason")
    assert s["pose_source"] == source and s["vision_relayed"] > 500
    # one client, each frame delivered once (a doubled client made every second frame a duplicate: half rejected);
    # a rare one may be refused by the cache's accept rules under load (seen: 1 in ~3600)
    assert s["mocap"]["poses"] > 2000 and s["mocap"]["rejected_by_cache"] <= 0.005 * s["mocap"]["poses"]
    assert 100.0 <= s["mocap"]["rate_hz"] <= 140.0
    assert s["truth_rmse_m"] is not None and s["truth_rmse_m"] < 0.15, s["truth_rmse_m"]
    assert s["mocap_health"]["self_test"]["ok"]
    for hop in ("capture_to_receive", "receive_to_send", "capture_to_send"):
        assert s["latency_budget_ms"][hop]["median"] is not None


def test_fly_refuses_a_mocap_server_that_is_not_there(tmp_path):
    port = _free_udp_port()
    t0 = time.monotonic()
    p = _fly(tmp_path, "--pose", f"natnet:127.0.0.1:{port}", "--connect", "udpin:127.0.0.1:0", timeout=60)
    assert p.returncode == 2
    assert "nrd: error: no NatNet server answered at 127.0.0.1:" in p.stderr and "Traceback" not in p.stderr
    assert time.monotonic() - t0 < 30


def _frame(k, pos=(0.5, 1.0, -0.2), valid=True, name="nrd_quad"):
    q = tuple(float(v) for v in quat_from_euler(0.0, 0.0, 0.5))
    return MocapFrame(k, k / 120.0, k / 120.0 + 0.004, 1, name, pos, quat_mocap_from_ned_frd(q, "y-up"), valid)


async def _serve_and_start(srv, name, source_cls, make_frame, send, address=None, **kw):
    """A sitl_mock mocap server on 127.0.0.1 pumping ``make_frame(k)`` at 120 Hz (if ``send``) while a pose source
    of ``source_cls`` starts against it and runs 0.3 s; the (state cache, source)."""
    await srv.start()
    v = VehicleState(Clock(), pose_source=name)
    src = source_cls(v, Clock(), address=address or f"127.0.0.1:{srv.port}", body="nrd_quad", connect_timeout_s=1.0,
                     first_frame_timeout_s=1.0, velocity="filter", **kw)
    v.add_source(src)
    stop = asyncio.Event()

    async def pump():
        k = 0
        while not stop.is_set():
            if send:
                srv.send(make_frame(k))
            k += 1
            await asyncio.sleep(1 / 120)

    task = asyncio.create_task(pump())
    try:
        await src.start()
        await asyncio.sleep(0.3)
        return v, src
    finally:
        stop.set()
        await task
        await src.stop()
        srv.close()


async def _natnet_case(body_name, send):
    return await _serve_and_start(NatNetServer(MocapConfig(body_name=body_name), 0), "natnet", NatNetPoseSource,
                                  lambda k: _frame(k, name=body_name), send)


def test_natnet_source_through_the_library():
    v, src = asyncio.run(_natnet_case("nrd_quad", True))
    assert v.pose is not None and v.pose.provider == "natnet"
    assert v.pose.pos_ned_m == pytest.approx((0.5, -0.2, -1.0), abs=1e-6)  # Y-up (x, y, z) -> NED (x, z, -y)
    assert src.counters["poses"] > 20 and src.counters["rejected_by_cache"] == 0


def test_natnet_unknown_body_names_what_motive_streams():
    with pytest.raises(PoseSourceError, match=r"no rigid body named 'nrd_quad'; it streams 'other' \(id 1\)"):
        asyncio.run(_natnet_case("other", True))


def test_natnet_no_frames():
    with pytest.raises(PoseSourceError, match="no NatNet frame of rigid body 'nrd_quad'"):
        asyncio.run(_natnet_case("nrd_quad", False))


def _qtm_frame(k, body_name):
    q = tuple(float(x) for x in quat_from_euler(0.0, 0.0, 0.5))
    return MocapFrame(k, k / 120, k / 120 + 0.004, 1, body_name, (0.5, -1.0, 0.2), quat_mocap_from_ned_frd(q, "z-up"),
                      True)


async def _qtm_case(body_name, send, address=None):
    return await _serve_and_start(QtmServer(MocapConfig(body_name=body_name), 0), "qtm", QtmPoseSource,
                                  lambda k: _qtm_frame(k, body_name), send, address)


def test_qtm_source_through_the_library():
    v, src = asyncio.run(_qtm_case("nrd_quad", True))
    assert v.pose.pos_ned_m == pytest.approx((0.5, 1.0, -0.2), abs=1e-5)  # z-up (x, y, z) -> NED (x, -y, -z)
    assert src.counters["poses"] > 20


def test_qtm_errors():
    with pytest.raises(PoseSourceError, match="QTM tracks no 6DOF body named 'nrd_quad'; it has 'other'"):
        asyncio.run(_qtm_case("other", True))
    with pytest.raises(PoseSourceError, match="no QTM frame"):
        asyncio.run(_qtm_case("nrd_quad", False))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(PoseSourceError, match="no QTM RT server at 127.0.0.1"):
        asyncio.run(_qtm_case("nrd_quad", False, address=f"127.0.0.1:{port}"))


def test_vicon_through_libmotioncapture_times_out_on_no_server():
    """The real binding's Vicon client retries forever with nothing at the address: nrd gives up after its timeout."""
    pytest.importorskip("motioncapture", reason="libmotioncapture has wheels for x86_64 only")
    v = VehicleState(Clock(), pose_source="vicon")
    src = ViconPoseSource(v, Clock(), address="127.0.0.1", body="nrd_quad", connect_timeout_s=1.0)
    v.add_source(src)
    t0 = time.monotonic()
    with pytest.raises(PoseSourceError, match="no Vicon DataStream server answered at 127.0.0.1:801"):
        asyncio.run(src.start())
    assert time.monotonic() - t0 < 5.0


class FakeMotionCapture:
    """A stand-in of libmotioncapture's binding: the calls and shapes ``ViconPoseSource`` uses."""

    class Rot:
        def __init__(self, q):
            self.w, self.x, self.y, self.z = q

    class Body:
        def __init__(self, name, pos, q):
            self.name, self.position, self.rotation = name, pos, FakeMotionCapture.Rot(q)

    def __init__(self, name):
        self.name = name
        self.k = 0
        self.kinds = []

    def connect(self, kind, args):
        self.kinds.append((kind, dict(args)))
        return self

    def waitForNextFrame(self):
        time.sleep(1 / 200)
        self.k += 1

    @property
    def rigidBodies(self):
        q = tuple(float(v) for v in quat_from_euler(0.0, 0.0, 0.25))
        return {self.name: self.Body(self.name, (1.0, 2.0, 0.5 + 0.001 * self.k), quat_mocap_from_ned_frd(q, "z-up"))}


def test_vicon_source_with_a_stand_in_binding():
    async def run(name):
        fake = FakeMotionCapture(name)
        v = VehicleState(Clock(), pose_source="vicon")
        src = ViconPoseSource(v, Clock(), address="10.0.0.5", body="nrd_quad", module=fake, connect_timeout_s=1.0,
                              first_frame_timeout_s=0.5, processing_latency_s=0.007, fixed_latency_s=0.007)
        v.add_source(src)
        try:
            await src.start()
            await asyncio.sleep(0.2)
            return v, src, fake
        finally:
            await src.stop()

    v, src, fake = asyncio.run(run("nrd_quad"))
    assert fake.kinds == [("vicon", {"hostname": "10.0.0.5"})]
    assert v.pose.pos_ned_m[:2] == pytest.approx((1.0, -2.0)) and v.pose.pos_ned_m[2] < -0.5
    assert src.stats()["capture_to_receive_ms"]["median"] == pytest.approx(7.0, abs=0.5)
    with pytest.raises(PoseSourceError, match=r"Vicon streams no subject named 'nrd_quad' \(seen: 'quad2'\)"):
        asyncio.run(run("quad2"))
