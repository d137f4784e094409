"""Issue #25 row 13: a port or a serial device another program holds is one error line naming the port (device),
the holder (pid and command) and the fix; before, a second daemon on the same UDP port spelled 0.0.0.0 or
localhost, and ``nrd kill --connect`` on a daemon's port, printed a bare "[Errno 98] Address already in use", and a
serial device another program had open (no lock) was opened a second time, the bytes split between the two.

Real sockets and a real nrd daemon (``nrd fly --connect udpin:127.0.0.1:P``, waiting for an autopilot) on 127.0.0.1.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from nrd.app.runtime import running_daemons
from nrd.cli import main
from nrd.link.port_owner import parse_proc_net_udp

pytestmark = pytest.mark.slow


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _bound(port: int) -> bool:
    with open("/proc/net/udp", encoding="ascii") as fh:
        return any(s.port == port for s in parse_proc_net_udp(fh.read()))


@pytest.fixture
def first_daemon(tmp_path, monkeypatch):
    """A live ``nrd fly`` holding udpin:127.0.0.1:PORT (it waits up to 15 s for an autopilot)."""
    monkeypatch.setenv("NRD_RUNTIME_DIR", str(tmp_path / "rt"))
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=os.getcwd() + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "nrd.cli", "fly", "--connect", f"udpin:127.0.0.1:{port}",
                             "--duration", "2", "--log-root", str(tmp_path / "first")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.monotonic() + 10.0
    while not (_bound(port) and proc.pid in [r.pid for r in running_daemons()[0]]):
        assert proc.poll() is None and time.monotonic() < deadline, "the first daemon did not bind its port"
        time.sleep(0.05)
    yield port, proc
    proc.kill()
    proc.wait()


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert lines[0].startswith("nrd: error: ")
    return lines[0]


@pytest.mark.parametrize("host", ["0.0.0.0", "localhost"])
def test_a_second_daemon_on_the_same_port_in_another_spelling_names_the_first(first_daemon, host, tmp_path, capsys):
    """The link's lock is keyed by the port (nrd.app.runtime.link_key), so the second stops before binding."""
    port, proc = first_daemon
    spec = f"udpin:{host}:{port}"
    assert main(["fly", "--connect", spec, "--duration", "2", "--log-root", str(tmp_path / "second")]) == 2
    line = _one_error_line(capsys)
    for needle in (spec, f"nrd pid {proc.pid} on udpin:127.0.0.1:{port}", "one daemon per link, in any spelling",
                   f"nrd kill --pid {proc.pid}", "another link"):
        assert needle in line, line
    assert proc.poll() is None  # the first daemon is untouched


def test_kill_over_a_link_a_daemon_holds_says_to_signal_the_daemon(first_daemon, capsys):
    """nrd kill --connect takes no lock (it must act even beside a hung daemon): the refused bind names the holder."""
    port, proc = first_daemon
    assert main(["kill", "--connect", f"udpin:0.0.0.0:{port}", "--timeout", "0.5"]) == 2
    line = _one_error_line(capsys)
    for needle in (f"UDP port {port}", f"pid {proc.pid}", f"nrd kill --pid {proc.pid}"):
        assert needle in line, line


def test_a_serial_device_another_program_has_open_is_refused_naming_it(tmp_path, capsys, monkeypatch):
    """The holder takes no lock (as cat, screen or a GCS): flock alone let nrd open it too."""
    monkeypatch.setenv("NRD_RUNTIME_DIR", str(tmp_path / "rt"))
    master, slave = os.openpty()  # this process is the PTY's creator, as PtyBridge is: not a holder
    path = os.ttyname(slave)
    code = f"import os, time\nfd = os.open({path!r}, os.O_RDWR | os.O_NOCTTY)\nprint('ready', flush=True)\n" \
           "time.sleep(30)"
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "ready"
        assert main(["kill", "--connect", f"{path}:57600", "--timeout", "0.3"]) == 2
        line = _one_error_line(capsys)
        for needle in (path, f"pid {holder.pid}", "python", "one program per serial port", "another device"):
            assert needle in line, line
    finally:
        holder.kill()
        holder.wait()
        os.close(slave)
        os.close(master)
