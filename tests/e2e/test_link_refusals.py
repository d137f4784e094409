"""Issue #25 rows 11 and 12: a refusal before take-off names who was heard on the link.

Row 11: a foreign PX4 (system 2, its own address) heartbeats first and the config is unpinned: nrd targets it and
refuses with "no pose after 10 s" -- the refusal now names every autopilot heard (system, component, address) and
the fix ``link.target_system: 1``.  Row 12: nrd has a signing key, the autopilot (sitl_mock) does not sign: the
refusal says "heard N unsigned frames from system 1: the autopilot does not sign (or uses another key)" instead of
only "no autopilot HEARTBEAT within 15 s".  Both over real UDP on 127.0.0.1 against sitl_mock, unit tests of the
message builder below.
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
from nrd.link.peer_pin import has_heartbeat
from nrd.link.signing import write_new_key
from nrd.telemetry.foreign import AutopilotRoster, link_refusal_note
from sitl_mock.endpoint import EndpointConfig, MockEndpoint
from sitl_mock.scenarios import load_scenarios
from sitl_mock.sim import SitlMock

from .quick import quick_boot_scenario, short_config
from .test_fuzz import _Autopilot, _free_udp_port, wait_bound

ROOT = Path(__file__).resolve().parents[2]
#: the refusal waits shortened from 15 s / 10 s (mission.autopilot_wait_s, pose_wait_s): the same refusals, 17 s sooner
WAITS = (("  autopilot_wait_s: 15.0 ", "  autopilot_wait_s: 4.0 "), ("  pose_wait_s: 10.0 ", "  pose_wait_s: 4.0 "))


def _fly(tmp_path: Path, port: int, cfg: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "nrd.cli", "fly", "--config", str(cfg), "--traj", "hover",
                             "--duration", "3", "--json", "--connect", f"udpin:127.0.0.1:{port}", "--log-root",
                             str(tmp_path / "runs")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=str(ROOT))


def _autopilot(tmp_path: Path, port: int) -> _Autopilot:
    return _Autopilot(MockEndpoint(SitlMock("x500v2_paper", load_scenarios(str(quick_boot_scenario(tmp_path)))),
                                   EndpointConfig(transport="udp", local_port=0, remote_host="127.0.0.1",
                                                  remote_port=port)))


@pytest.mark.slow
def test_a_foreign_px4_heartbeating_first_is_named_with_the_fix(tmp_path):
    port = _free_udp_port()
    proc = _fly(tmp_path, port, short_config(tmp_path, WAITS))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    foreign_port = sock.getsockname()[1]
    codec = MavCodec(2, 1)
    stop = threading.Event()

    def heartbeat():  # another PX4 vehicle (system 2) at 1 Hz, nothing else
        while not stop.is_set():
            sock.sendto(codec.pack("HEARTBEAT", type=2, autopilot=12, base_mode=0, custom_mode=0, system_status=3,
                                   mavlink_version=3), ("127.0.0.1", port))
            stop.wait(1.0)

    ap = _autopilot(tmp_path, port)
    thread = threading.Thread(target=heartbeat, daemon=True)
    try:
        wait_bound(proc, port)
        thread.start()
        time.sleep(0.3)
        ap.start()
        out, err = proc.communicate(timeout=60)
    finally:
        stop.set()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        thread.join(2.0)
        sock.close()
        ap.stop()
    s = json.loads(out)
    reason = s["abort_reason"]
    print("\nrefusal:", reason)
    assert reason.startswith("preflight: no pose after 4 s; autopilots heard: "), reason
    assert f"system 2 component 1 at 127.0.0.1:{foreign_port} (the target)" in reason
    assert f"system 1 component 1 at 127.0.0.1:{ap.port}, " in reason
    assert "if the vehicle is not system 2, set link.target_system: 1" in reason
    assert s["link_diagnosis"] in reason and s["transport"]["rx_foreign_dropped"] > 100


@pytest.mark.slow
def test_a_signing_nrd_against_an_unsigned_autopilot_says_so(tmp_path):
    key = tmp_path / "nrd.key"
    write_new_key(key)
    cfg = short_config(tmp_path, (("  signing_key_file: null ", f"  signing_key_file: {key} "),) + WAITS)
    port = _free_udp_port()
    proc = _fly(tmp_path, port, cfg)
    ap = _autopilot(tmp_path, port)
    try:
        wait_bound(proc, port)
        ap.start()
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        ap.stop()
    s = json.loads(out)
    reason = s["abort_reason"]
    print("\nrefusal:", reason)
    n = s["link"]["unsigned_rejected"]
    assert n > 250  # 4 s of sitl_mock's streams
    assert reason.startswith("no autopilot HEARTBEAT within 4 s"), reason
    assert f"heard {n} unsigned frames from system 1: the autopilot does not sign (or uses another key)" in reason
    assert "link.signing_key_file" in reason


# ------------------------------------------------------------------ the message builder (pure)

A, B = ("127.0.0.1", 14580), ("127.0.0.1", 40000)


def test_one_autopilot_heard_adds_nothing():
    assert link_refusal_note((1, 1), A, {(A, 1, 1): 10}, {}, {}, None) is None
    assert link_refusal_note(None, None, {}, {}, {}, None) is None


def test_unsigned_and_badly_signed_frames_are_named_by_system():
    note = link_refusal_note(None, None, {}, {1: 7519, 42: 3}, {7: 12}, None)
    assert note.startswith("heard 7519 unsigned frames from system 1: the autopilot does not sign (or uses another "
                           "key)"), note
    assert "heard 3 unsigned frames from system 42" in note
    assert "heard 12 frames from system 7 signed with another key" in note
    # once a target is known the link works: the unsigned strangers are not the refusal's cause
    assert link_refusal_note((1, 1), A, {(A, 1, 1): 3}, {42: 3}, {}, None) is None


def test_every_autopilot_is_named_and_the_fix_given():
    roster = {(B, 2, 1): 12, (A, 1, 1): 9}
    note = link_refusal_note((2, 1), B, roster, {}, {}, None)
    assert note == ("autopilots heard: system 1 component 1 at 127.0.0.1:14580, 9 HEARTBEATs; system 2 component 1 "
                    "at 127.0.0.1:40000 (the target), 12 HEARTBEATs; if the vehicle is not system 2, set "
                    "link.target_system: 1")
    # pinned already: the fix is not to pin again
    assert "stop the other sender" in link_refusal_note((2, 1), B, roster, {}, {}, 2)
    # the same system id from two addresses (a forger): said so
    note = link_refusal_note((1, 1), A, {(A, 1, 1): 9, (B, 1, 1): 50}, {}, {}, None)
    assert "system 1 is claimed from more than one address" in note
    # no target at all, two systems: both fixes
    note = link_refusal_note(None, None, {(A, 1, 1): 1, (B, 3, 1): 1}, {}, {}, None)
    assert note.endswith("set link.target_system: 1 or link.target_system: 3")


def test_the_roster_is_bounded_and_its_peeks_rate_limited():
    r = AutopilotRoster()
    for i in range(100):
        r.heard(("10.0.0.1", i), 1, 1)
    assert len(r.heartbeats) == 16
    assert r.wants_peek(A, 0.0) and not r.wants_peek(A, 0.2) and r.wants_peek(A, 0.6)
    assert all(r.wants_peek(("h", i), 0.0) for i in range(15)) and not r.wants_peek(("h", 99), 0.0)


def test_has_heartbeat_reads_headers_only():
    c = MavCodec(1, 1)
    hb = c.pack("HEARTBEAT", type=2, autopilot=12, base_mode=0, custom_mode=0, system_status=3, mavlink_version=3)
    ess = c.pack("EXTENDED_SYS_STATE", vtol_state=0, landed_state=1)
    assert has_heartbeat(hb) and has_heartbeat(ess + hb) and not has_heartbeat(ess) and not has_heartbeat(b"\xfd\x09")
    assert not has_heartbeat(b"junk" + hb)  # a datagram that does not start with a frame is not looked at
