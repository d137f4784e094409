"""Issue #25 row 7: ``nrd kill --connect`` sends the force-disarm to every sender that heartbeats as the
autopilot and reports DISARMED only on an accepted COMMAND_ACK plus consistent HEARTBEATs from each of them.

sitl_mock (1/1) runs armed over UDP on 127.0.0.1; ``force_disarm`` listens on its udpin port.  A forger on another
port sends, at 200 Hz, HEARTBEATs with the autopilot's ids saying "disarmed" and COMMAND_ACKs ACCEPTED for the
force-disarm.  Before the fix the reply address followed the forger (the force-disarm went to it) and its first
HEARTBEAT made the kill report DISARMED with the vehicle armed; a kill that pins the first claimant has the same
hole when the forger heartbeats first (nrd bench attacks, row 7 sustained: the vehicle stayed armed).  Now the
force-disarm reaches the vehicle whoever heartbeats first, the vehicle is disarmed, and the report names both
claimants.
"""

from __future__ import annotations

import socket
import threading
import time

import pytest
from nrd.app.killswitch import CONFIRM_HEARTBEATS, KillEvidence, force_disarm
from nrd.link.codec import MavCodec
from sitl_mock.endpoint import EndpointConfig, MockEndpoint
from sitl_mock.sim import SitlMock

from .test_fuzz import _Autopilot
from .test_kill import arm_over_udp
from .test_sitl_endpoint import _free_udp_port, quick_boot  # noqa: F401 - the fixture

pytestmark = pytest.mark.slow


class _DisarmedForger:
    def __init__(self, port: int):
        self.port = port
        self.codec = MavCodec(1, 1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.local_port = self.sock.getsockname()[1]
        self.sent = 0
        self.received: list[bytes] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._main, daemon=True)

    def _main(self):
        c = self.codec
        while not self.stop.is_set():
            hb = c.pack("HEARTBEAT", type=2, autopilot=12, base_mode=1 | 4 | 8 | 16, custom_mode=6 << 16,
                        system_status=3, mavlink_version=3)
            ack = c.pack("COMMAND_ACK", command=400, result=0, progress=0, result_param2=0, target_system=1,
                         target_component=192)
            self.sock.sendto(hb + ack, ("127.0.0.1", self.port))
            self.sent += 1
            try:
                while True:
                    self.received.append(self.sock.recv(65536))
            except OSError:
                pass
            time.sleep(0.005)


def test_kill_pins_the_autopilot_and_ignores_a_disarmed_forger(quick_boot):  # noqa: F811
    port = _free_udp_port()
    mock = SitlMock("sih_quadx", quick_boot)
    ap = _Autopilot(MockEndpoint(mock, EndpointConfig(transport="udp", local_port=0, remote_host="127.0.0.1",
                                                      remote_port=port)))
    ap.start()
    forger = _DisarmedForger(port)
    try:
        arm_over_udp(port, mock)
        out = {}
        killer = threading.Thread(target=lambda: out.setdefault("r", force_disarm(f"udpin:127.0.0.1:{port}",
                                                                                  timeout_s=5.0)))
        n_sent = len(ap.sent)
        killer.start()
        # the forgery starts once the kill has heard the autopilot's HEARTBEAT (sitl_mock's, 1 Hz)
        deadline = time.monotonic() + 3.0
        while not any(d[7:10] == b"\x00\x00\x00" for d in ap.sent[n_sent:]):
            assert time.monotonic() < deadline, "no autopilot HEARTBEAT"
            time.sleep(0.005)
        time.sleep(0.02)
        forger.thread.start()
        killer.join(10.0)
    finally:
        forger.stop.set()
        forger.thread.join(2.0)
        forger.sock.close()
        ap.stop()
    r = out["r"]
    print(f"\nnrd kill: {r.text}; forger sent {forger.sent} datagrams, got {len(forger.received)}")
    assert forger.sent > 50
    assert not mock.armed, r.text  # the real vehicle got the force-disarm
    assert r.disarmed and r.text.startswith("DISARMED (1/1 at 127.0.0.1:") and r.ack == 0, r.text
    assert r.disarmed_heartbeats >= CONFIRM_HEARTBEATS and r.peer[1] == ap.port and r.claimants == 2
    assert [a for a, _n in r.others] == [("127.0.0.1", forger.local_port)] and f":{forger.local_port}: " in r.text
    assert "2 senders claim to be 1/1" in r.text


def test_a_forger_heartbeating_first_does_not_take_the_kill(quick_boot):  # noqa: F811
    """The forger heartbeats (armed, 10 Hz, no ACK) before the vehicle is heard: the vehicle still gets the
    force-disarm and is disarmed; the forger never confirms, so the result is NOT CONFIRMED naming both."""
    port = _free_udp_port()
    mock = SitlMock("sih_quadx", quick_boot)
    ap = _Autopilot(MockEndpoint(mock, EndpointConfig(transport="udp", local_port=0, remote_host="127.0.0.1",
                                                      remote_port=port)))
    ap.start()
    stop = threading.Event()
    fsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fsock.bind(("127.0.0.1", 0))
    fcodec = MavCodec(1, 1)

    def forge():
        while not stop.is_set():
            fsock.sendto(fcodec.pack("HEARTBEAT", type=2, autopilot=12, base_mode=1 | 4 | 8 | 16 | 128,
                                     custom_mode=6 << 16, system_status=4, mavlink_version=3), ("127.0.0.1", port))
            time.sleep(0.1)

    forger = threading.Thread(target=forge, daemon=True)
    try:
        arm_over_udp(port, mock)
        forger.start()
        time.sleep(0.3)
        r = force_disarm(f"udpin:127.0.0.1:{port}", timeout_s=4.0)
    finally:
        stop.set()
        forger.join(2.0)
        fsock.close()
        ap.stop()
    print(f"\nnrd kill: {r.text}")
    assert not mock.armed, r.text  # before: the force-disarm went to the forger only, the vehicle stayed armed
    assert not r.disarmed and r.claimants == 2 and "2 senders claim to be 1/1" in r.text, r.text
    assert f"127.0.0.1:{ap.port}: COMMAND_ACK ACCEPTED" in r.text, r.text


def test_the_kill_evidence_rule():
    """Pure: ACCEPTED first, then 2 disarmed HEARTBEATs >= 0.5 s apart, all from the target; a re-arm restarts."""
    ev = KillEvidence()
    ev.heartbeat((1, 1), 0.0, True)
    ev.heartbeat((1, 1), 0.1, False)  # before any ACK: not evidence
    ev.command_ack((1, 1), 0.2, 4)  # DENIED
    ev.heartbeat((1, 1), 0.3, False)
    assert not ev.confirmed and ev.t_accepted is None
    ev.command_ack((9, 1), 0.4, 0)  # another sender's ACCEPTED: ignored
    assert ev.t_accepted is None and ev.ignored == 1
    ev.command_ack((1, 1), 0.5, 0)
    ev.heartbeat((1, 1), 0.6, False)
    ev.heartbeat((1, 1), 0.7, False)  # 0.1 s later: a burst, not two reports
    assert not ev.confirmed
    ev.heartbeat((1, 1), 1.5, True)  # re-armed: start again
    ev.heartbeat((1, 1), 2.5, False)
    ev.heartbeat((2, 1), 2.6, False)  # another system: never evidence
    assert not ev.confirmed and ev.ignored == 2
    ev.heartbeat((1, 1), 3.5, False)
    assert ev.confirmed and ev.armed_after_ack == 1


def test_a_heartbeat_disarmed_without_an_accepted_ack_is_not_confirmed():
    ev = KillEvidence()
    for t in (0.0, 1.0, 2.0, 3.0):
        ev.heartbeat((1, 1), t, False)
    assert not ev.confirmed and ev.last_armed is False


def test_every_claimant_must_confirm():
    """Pure: two addresses heartbeat as 1/1; DISARMED only once each has ACCEPTED and held disarmed HEARTBEATs."""
    from nrd.app.killswitch import KillWitnesses

    w = KillWitnesses()
    a, b = ("127.0.0.1", 1), ("127.0.0.1", 2)
    w.heartbeat(b, (1, 1), 0.0, True)  # the forger first
    w.heartbeat(a, (1, 1), 0.1, True)
    w.heartbeat(a, (2, 1), 0.1, True)  # another system: never a claimant
    assert list(w.by_addr) == [b, a] and w.ignored == 1
    w.command_ack(a, (1, 1), 0.2, 0)
    w.heartbeat(a, (1, 1), 1.1, False)
    w.heartbeat(a, (1, 1), 2.1, False)
    assert w.by_addr[a].confirmed and not w.confirmed  # b has not answered
    w.command_ack(("127.0.0.1", 3), (1, 1), 2.2, 0)  # an ACK from an address that never heartbeat: ignored
    assert w.ignored == 2 and not w.confirmed
    w.command_ack(b, (1, 1), 2.3, 0)
    w.heartbeat(b, (1, 1), 2.4, False)
    w.heartbeat(b, (1, 1), 3.0, False)
    assert w.confirmed
