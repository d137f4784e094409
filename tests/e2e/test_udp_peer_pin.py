"""Issue #25 row 1: on udpin the autopilot is its address:port as well as its ids.

The real daemon (``nrd fly --connect udpin:127.0.0.1:P``) flies a short hover against a sitl_mock endpoint (the
autopilot 1/1, its own UDP socket).  Once the daemon has its target, an attacker socket on 127.0.0.1 sends, from
another port, frames carrying the autopilot's ids 1/1: HEARTBEATs "armed, AUTO.LOITER", ODOMETRY 50 m away,
EXTENDED_SYS_STATE on ground, a COMMAND_ACK.  Before the fix the reply address followed them (every setpoint,
TIMESYNC and HEARTBEAT went to the attacker) and their frames were used.  Now: nothing reaches the attacker, every
attacker datagram is counted in ``transport.rx_foreign_dropped`` and none reached the parser (the codec's bytes are
the autopilot's alone), the pin never moved, and the flight completes as without the attack.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from nrd.link.codec import MavCodec
from sitl_mock.endpoint import EndpointConfig, MockEndpoint
from sitl_mock.scenarios import load_scenarios
from sitl_mock.sim import SitlMock

from .quick import quick_boot_scenario, short_config
from .test_fuzz import _Autopilot, _events, _find_run_dir, _free_udp_port, wait_bound

pytestmark = pytest.mark.slow

RATE_HZ = 100.0


class Forger:
    """Sends frames with the autopilot's ids (1/1) from its own socket at RATE_HZ until stopped or the autopilot
    disarms after having armed; keeps what it sent and what came back."""

    def __init__(self, port: int, mock: SitlMock):
        self.port, self.mock = port, mock
        self.codec = MavCodec(1, 1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.local_port = self.sock.getsockname()[1]
        self.sent: list[bytes] = []
        self.received: list[bytes] = []
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._main, daemon=True)

    def frame(self, k: int) -> bytes:
        c = self.codec
        if k % 4 == 0:
            return c.pack("HEARTBEAT", type=2, autopilot=12, base_mode=128 | 1 | 4 | 8 | 16,
                          custom_mode=(4 << 16) | (3 << 24), system_status=4, mavlink_version=3)
        if k % 4 == 1:
            return c.pack("ODOMETRY", time_usec=int(self.mock.t_s * 1e6) + 300_000, frame_id=1, child_frame_id=12,
                          x=50.0, y=-40.0, z=-20.0, q=[1.0, 0.0, 0.0, 0.0], vx=5.0, vy=5.0, vz=-3.0, rollspeed=0.0,
                          pitchspeed=0.0, yawspeed=0.0, pose_covariance=[float("nan")] * 21,
                          velocity_covariance=[float("nan")] * 21, reset_counter=0, estimator_type=6, quality=100)
        if k % 4 == 2:
            return c.pack("EXTENDED_SYS_STATE", vtol_state=0, landed_state=1)
        return c.pack("COMMAND_ACK", command=176, result=0, progress=0, result_param2=0, target_system=1,
                      target_component=191)

    def _main(self):
        t0 = time.monotonic()
        k = 0
        was_armed = False
        while not self._stop.is_set() and time.monotonic() - t0 < 60.0:
            armed = self.mock.armed
            if was_armed and not armed:
                break
            was_armed |= armed
            d = self.frame(k)
            self.sock.sendto(d, ("127.0.0.1", self.port))
            self.sent.append(d)
            self._drain()
            k += 1
            wait = t0 + k / RATE_HZ - time.monotonic()
            if wait > 0:
                time.sleep(wait)

    def _drain(self):
        while True:
            try:
                self.received.append(self.sock.recv(65536))
            except OSError:
                return

    def stop(self):
        self._stop.set()
        self.thread.join(5.0)
        self._drain()
        self.sock.close()


def test_frames_with_the_autopilots_ids_from_another_address_are_dropped(tmp_path):
    mock = SitlMock("x500v2_paper", load_scenarios(str(quick_boot_scenario(tmp_path))))
    port = _free_udp_port()
    autopilot = _Autopilot(MockEndpoint(mock, EndpointConfig(transport="udp", local_port=0,
                                                             remote_host="127.0.0.1", remote_port=port)))
    forger = Forger(port, mock)
    log_root = tmp_path / "runs"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "nrd.cli", "fly", "--config", str(short_config(tmp_path)),
                             "--traj", "hover", "--duration", "3", "--json",
                             "--connect", f"udpin:127.0.0.1:{port}", "--log-root", str(log_root)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=str(Path(__file__).resolve().parents[2]))
    try:
        wait_bound(proc, port)
        deadline = time.monotonic() + 30.0
        autopilot.start()
        run_dir = None
        while True:  # the attack starts once the daemon has its target (and so has pinned its address)
            assert proc.poll() is None and time.monotonic() < deadline, "nrd never acquired its target"
            run_dir = run_dir or _find_run_dir(log_root)
            if run_dir is not None and any(e.get("event") == "target_acquired" for e in _events(run_dir)):
                break
            time.sleep(0.02)
        forger.thread.start()
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        forger.stop()
        autopilot.stop()
    assert proc.returncode == 0, (err[-3000:], out[-3000:])
    s = json.loads(out)
    tr, link = s["transport"], s["link"]
    events = _events(Path(s["log_dir"]))
    print(f"\nforger sent {len(forger.sent)} datagrams, got {len(forger.received)} back; transport: {json.dumps(tr)}")
    assert len(forger.sent) > 300  # the attack overlapped take-off, hover and landing
    assert forger.received == [], f"{len(forger.received)} datagrams from nrd went to the forger"
    assert tr["rx_foreign_dropped"] == len(forger.sent)
    assert tr["rx_foreign_dropped_bytes"] == sum(map(len, forger.sent))
    assert tr["peer_repins"] == 0 and tr["peer_changes"] == 0
    # no attacker byte reached the parser: the codec saw exactly the autopilot's datagrams that were delivered
    assert link["bytes_received"] == tr["rx_bytes"] <= sum(map(len, autopilot.sent))
    pins = [e for e in events if e.get("kind") == "transport" and e.get("event") in ("pinned", "repinned")]
    assert [(e["event"], e["detail"].split(":")[1]) for e in pins] == [("pinned", str(autopilot.port))], pins
    dropped = [e for e in events if e.get("kind") == "transport" and e.get("event") == "foreign_dropped"]
    assert len(dropped) == 1 and dropped[0]["detail"].startswith(f"127.0.0.1:{forger.local_port} "), dropped
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"], (s["outcome"], s["abort_reason"])
    assert s["guard_events"] == [] and s["rmse_m"] < 0.03  # a forged pose 50 m away would be metres
    assert s["vehicle_state"]["foreign_heartbeats"] == 0 and s["vehicle_state"]["autopilot_reboots"] == 0


def test_the_pin_moves_only_after_the_autopilot_is_silent_and_then_heartbeats_from_the_new_address():
    """open_link's shell over real sockets: a live autopilot keeps its pin against a forger's HEARTBEATs; once it
    has been silent for guard.heartbeat_timeout_s (1.5 s here), a datagram from the new address without a
    HEARTBEAT is still refused, one with the autopilot's HEARTBEAT moves the pin (event ``repinned``), and
    replies go there from then on."""
    import asyncio
    import dataclasses

    from nrd.app.config import load_app_config
    from nrd.app.runner import _vehicle_state, open_link
    from nrd.core.clock import WallClock
    from nrd.link.transport import make_transport

    cfg = load_app_config(None)
    cfg = dataclasses.replace(cfg, guard=dataclasses.replace(cfg.guard, heartbeat_timeout_s=1.5))
    hb = dict(type=2, autopilot=12, base_mode=0, custom_mode=0, system_status=3, mavlink_version=3)

    async def main():
        clock = WallClock()
        state = _vehicle_state(cfg, clock)
        events = []
        tr, session = open_link(cfg, clock, state, "udpin:127.0.0.1:0", on_received=lambda: None,
                                on_event=events.append)
        await tr.open()
        port = tr.local_address[1]
        got = {"ap": [], "new": []}
        ap_codec, new_codec, comp = MavCodec(1, 1), MavCodec(1, 1), MavCodec(1, 191)
        ap = make_transport(f"udpout:127.0.0.1:{port}", lambda d, t: got["ap"].append(d))
        new = make_transport(f"udpout:127.0.0.1:{port}", lambda d, t: got["new"].append(d))
        await ap.open()
        await new.open()

        async def settle():
            await asyncio.sleep(0.05)

        ap.send(ap_codec.pack("HEARTBEAT", **hb))
        await settle()
        assert state.target == (1, 1) and tr.peer[1] == ap.local_address[1]
        for _ in range(5):  # the autopilot is live: the forger's HEARTBEATs are dropped unread
            new.send(new_codec.pack("HEARTBEAT", **hb))
            ap.send(ap_codec.pack("HEARTBEAT", **hb))
            await asyncio.sleep(0.2)
        assert tr.counters.rx_foreign_dropped == 5 and tr.peer[1] == ap.local_address[1]
        await asyncio.sleep(1.6)  # the autopilot silent past the bound
        new.send(new_codec.pack("EXTENDED_SYS_STATE", vtol_state=0, landed_state=1))  # no HEARTBEAT: refused
        await settle()
        assert tr.counters.rx_foreign_dropped == 6 and state.landed_state is None and tr.counters.peer_repins == 0
        new.send(new_codec.pack("HEARTBEAT", **hb))
        await settle()
        assert tr.counters.peer_repins == 1 and tr.peer[1] == new.local_address[1]
        tr.send(comp.pack("HEARTBEAT", type=18, autopilot=8, base_mode=0, custom_mode=0, system_status=4,
                          mavlink_version=3))
        await settle()
        assert len(got["new"]) == 1
        kinds = [e.kind for e in events]
        assert kinds.count("pinned") == 1 and kinds.count("repinned") == 1, kinds
        rep = next(e for e in events if e.kind == "repinned")
        assert rep.detail.startswith(f"127.0.0.1:{new.local_address[1]}: ") and "silence" in rep.detail
        for t in (tr, ap, new):
            t.close()

    asyncio.run(main())
