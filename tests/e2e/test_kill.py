"""``nrd kill``: over a real UDP link (127.0.0.1) against sitl_mock in real time, and the daemon records it signals
(issue #14: it signalled the idle daemon of two, sent the disarm once, and printed "[Errno 3]" for a stale pid)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

from nrd.app.killswitch import KILL_COMPONENT, force_disarm
from nrd.app.runtime import DaemonLock, LinkBusy, process_start_ticks, running_daemons
from sitl_mock.endpoint import EndpointConfig, MockEndpoint
from sitl_mock.sim import SitlMock
from tests.e2e.test_sitl_endpoint import _Background, _free_udp_port, quick_boot  # noqa: F401 - the fixture

pytestmark = pytest.mark.slow


def arm_over_udp(port: int, mock: SitlMock) -> None:
    """Arm ``mock`` (streaming to udpin ``port``) as a GCS would, and let go of the port."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        assert conn.wait_heartbeat(timeout=5) is not None
        time.sleep(0.6)  # past the quick boot's standby
        conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and not mock.armed:
            time.sleep(0.02)
        assert mock.armed
    finally:
        conn.close()


def test_kill_over_the_link_resends_until_a_heartbeat_says_disarmed(quick_boot):  # noqa: F811
    port = _free_udp_port()
    mock = SitlMock("sih_quadx", quick_boot)
    endpoint = MockEndpoint(mock, EndpointConfig(transport="udp", local_port=0, remote_host="127.0.0.1",
                                                 remote_port=port))
    with _Background(endpoint, duration_s=30.0):
        arm_over_udp(port, mock)
        result = force_disarm(f"udpin:127.0.0.1:{port}", timeout_s=5.0)
    assert result.disarmed and result.text.startswith("DISARMED") and not mock.armed, result
    assert result.ack == 0 and result.target == (1, 1) and result.sends >= 1


def test_kill_with_no_autopilot_says_so_and_fails():
    port = _free_udp_port()
    r = force_disarm(f"udpin:127.0.0.1:{port}", timeout_s=0.5)
    assert not r.disarmed and r.text.startswith("NO AUTOPILOT") and r.sends == 0
    assert KILL_COMPONENT != 191  # never the daemon's component


def test_one_daemon_per_link_and_kill_signals_only_live_verified_daemons(tmp_path, monkeypatch):
    monkeypatch.setenv("NRD_RUNTIME_DIR", str(tmp_path))
    child = subprocess.Popen([sys.executable, "-c", (
        "import signal, sys, time\n"
        "from nrd.app.runtime import DaemonLock\n"
        "got = []\n"
        "signal.signal(signal.SIGUSR1, lambda *a: got.append(1))\n"
        "lock = DaemonLock('udpin:0.0.0.0:14540'); lock.acquire(); lock.publish('/tmp/run')\n"
        "print('ready', flush=True)\n"
        "t = time.monotonic()\n"
        "while not got and time.monotonic() - t < 20: time.sleep(0.01)\n"
        "print('signalled' if got else 'timeout', flush=True)\n"
        "lock.release()\n")], stdout=subprocess.PIPE, text=True, env={**os.environ, "NRD_RUNTIME_DIR": str(tmp_path)})
    try:
        assert child.stdout.readline().strip() == "ready"
        with pytest.raises(LinkBusy, match=f"in use by nrd pid {child.pid}"):
            DaemonLock("udpin:0.0.0.0:14540").acquire()  # a second daemon on the same link is refused
        DaemonLock("udpin:0.0.0.0:14541").acquire()  # another link is free
        # a stale record (a daemon killed with SIGKILL leaves one) and a reused pid are not signalled
        (tmp_path / "dead.json").write_text('{"pid": %d, "start_ticks": 1, "connect": "x"}' % os.getpid())
        (tmp_path / "dead.lock").write_text("")
        live, stale = running_daemons()
        assert [r.pid for r in live] == [child.pid] and [r.connect for r in stale] == ["x"]
        assert live[0].start_ticks == process_start_ticks(child.pid)
        t0 = time.monotonic()
        out = subprocess.run([sys.executable, "-m", "nrd.cli", "kill"], capture_output=True, text=True,
                             env={**os.environ, "NRD_RUNTIME_DIR": str(tmp_path)}, timeout=30)
        elapsed = time.monotonic() - t0
        assert out.returncode == 0 and f"daemon pid {child.pid} on udpin:0.0.0.0:14540" in out.stdout, out
        assert child.stdout.readline().strip() == "signalled"
        print(f"nrd kill: {elapsed:.2f} s from start to exit")  # measured, not asserted (a busy machine)
    finally:
        child.kill()
        child.wait()
    live, _ = running_daemons()
    assert live == []  # the dead child's lock went with it: its record is stale now
