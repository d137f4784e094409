"""Sharing the vehicle with a ground station (issue #15): nrd flies through a router that also serves a GCS.

The README's choice is mavlink-router beside nrd (the GCS keeps the vehicle when nrd restarts).  mavlink-router is a
C daemon not installable from PyPI, so a stand-in with its routing rule for these messages runs here on 127.0.0.1:
every datagram from one endpoint goes to all the others (the autopilot's telemetry to nrd and the GCS; nrd's and the
GCS's messages to the autopilot and to each other).  A fake QGroundControl (system 255, MAV_TYPE_GCS) sends its
HEARTBEAT at 1 Hz and asks the autopilot for a parameter while nrd flies a mission: nrd completes it, never takes
the GCS for the autopilot (its messages are counted as foreign), and the GCS sees the vehicle's and nrd's HEARTBEATs
and the vehicle's telemetry the whole time and gets its parameter answered.
"""

from __future__ import annotations

import json
import select
import socket
import subprocess
import sys
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from .quick import quick_boot_scenario, short_config

pytestmark = pytest.mark.slow


def _udp(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.setblocking(False)
    return s


class StandInRouter:
    """Three UDP endpoints on 127.0.0.1: the autopilot (learnt from its first datagram), nrd (we send to its udpin
    port), the GCS (we send to its port); each datagram is copied to the other two."""

    def __init__(self, nrd_port: int, gcs_port: int) -> None:
        self.ap = _udp()  # the mock's --remote
        self.to_nrd = _udp()
        self.to_gcs = _udp()
        self.ap_addr = None
        self.dest = {self.to_nrd: ("127.0.0.1", nrd_port), self.to_gcs: ("127.0.0.1", gcs_port)}
        self.routed = 0
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    @property
    def ap_port(self) -> int:
        return self.ap.getsockname()[1]

    def _send(self, sock, addr, data) -> None:
        try:
            sock.sendto(data, addr)
            self.routed += 1
        except OSError:
            pass

    def _run(self) -> None:
        socks = [self.ap, self.to_nrd, self.to_gcs]
        while not self._stop:
            ready, _, _ = select.select(socks, [], [], 0.1)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                if s is self.ap:
                    self.ap_addr = addr
                    self._send(self.to_nrd, self.dest[self.to_nrd], data)
                    self._send(self.to_gcs, self.dest[self.to_gcs], data)
                else:
                    if self.ap_addr is not None:
                        self._send(self.ap, self.ap_addr, data)
                    other = self.to_gcs if s is self.to_nrd else self.to_nrd
                    self._send(other, self.dest[other], data)

    def close(self) -> None:
        self._stop = True
        self.thread.join(2)
        for s in (self.ap, self.to_nrd, self.to_gcs):
            s.close()


class FakeGcs:
    """QGroundControl's part: HEARTBEAT at 1 Hz, one PARAM_REQUEST_READ per second until answered; counts what
    arrives by (system, component, message)."""

    def __init__(self) -> None:
        self.sock = _udp()
        self.mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.router_addr = None
        self.seen: dict = {}
        self.first: dict = {}
        self.last: dict = {}
        self.param = None
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def _run(self) -> None:
        t_hb = 0.0
        while not self._stop:
            ready, _, _ = select.select([self.sock], [], [], 0.05)
            now = time.monotonic()
            if ready:
                try:
                    data, addr = self.sock.recvfrom(65536)
                except OSError:
                    continue
                self.router_addr = addr
                for m in self.mav.parse_buffer(data) or []:
                    key = (m.get_srcSystem(), m.get_srcComponent(), m.get_type())
                    self.seen[key] = self.seen.get(key, 0) + 1
                    self.first.setdefault(key, now)
                    self.last[key] = now
                    if m.get_type() == "PARAM_VALUE" and m.param_id.startswith("COM_OF_LOSS_T"):
                        self.param = m.param_value
            if self.router_addr is not None and now - t_hb >= 1.0:
                t_hb = now
                self.sock.sendto(self.mav.heartbeat_encode(6, 8, 0, 0, 4).pack(self.mav), self.router_addr)
                if self.param is None:
                    msg = self.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1)
                    self.sock.sendto(msg.pack(self.mav), self.router_addr)

    def close(self) -> None:
        self._stop = True
        self.thread.join(2)
        self.sock.close()


def test_nrd_flies_through_a_router_shared_with_a_ground_station(tmp_path):
    probe = _udp()
    nrd_port = probe.getsockname()[1]
    probe.close()
    gcs = FakeGcs()
    router = StandInRouter(nrd_port, gcs.port)
    mock = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--remote", f"127.0.0.1:{router.ap_port}",
                             "--local-port", "0", "--scenario", str(quick_boot_scenario(tmp_path)), "--duration", "120"],
                            stdout=subprocess.DEVNULL,
                            stderr=subprocess.STDOUT)
    try:
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "nrd.cli", "fly", "--connect", f"udpin:127.0.0.1:{nrd_port}",
                            "--config", str(short_config(tmp_path)), "--traj", "hover", "--duration", "5", "--log-root", str(tmp_path), "--json"],
                           capture_output=True, text=True, timeout=120)
        t1 = time.monotonic()
    finally:
        mock.kill()
        mock.wait()
        router.close()
        gcs.close()
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout)
    assert summary["outcome"] == "completed" and summary["landed"] and summary["disarmed"]
    # nrd pinned the autopilot and only counted the GCS
    assert any(k.startswith("255/190") or "255" in k.split("/")[0] for k in summary["foreign_messages"]), \
        summary["foreign_messages"]
    # the GCS saw the vehicle and the companion the whole flight, and its own request was answered
    hb = gcs.seen.get((1, 1, "HEARTBEAT"), 0)
    assert hb >= int(t1 - t0) - 3, (hb, t1 - t0)
    assert gcs.last[(1, 1, "HEARTBEAT")] > t1 - 2.0
    assert gcs.seen.get((1, 191, "HEARTBEAT"), 0) >= int(t1 - t0) - 5  # nrd's own heartbeat reaches the GCS
    assert gcs.seen.get((1, 1, "ATTITUDE"), 0) + gcs.seen.get((1, 1, "ODOMETRY"), 0) > 100
    assert gcs.param == pytest.approx(1.0)  # PX4's COM_OF_LOSS_T default, answered to the GCS through the router
