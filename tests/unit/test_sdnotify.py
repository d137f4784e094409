"""sd_notify(3): datagrams received byte-exact on a real AF_UNIX socket (path and abstract), status
de-duplicated, the watchdog paced at half of WATCHDOG_USEC and only for our PID, no socket -> a
silent no-op, a closed receiver -> counted, never raised."""

from __future__ import annotations

import os
import socket
import tempfile
import uuid
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.service.sdnotify import MAX_DATAGRAM_BYTES, SystemdNotifier


@pytest.fixture
def sock_dir(tmp_path):
    """A directory whose socket paths fit sun_path (108 bytes): tmp_path, or a short temporary one."""
    if len(str(tmp_path)) < 80:
        yield tmp_path
        return
    with tempfile.TemporaryDirectory(prefix="nrd-sd-") as d:
        yield Path(d)


def bound_receiver(address):
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(address)
    rx.settimeout(2.0)
    return rx


def nothing_pending(rx) -> bool:
    rx.setblocking(False)
    try:
        rx.recv(65536)
    except BlockingIOError:
        return True
    finally:
        rx.settimeout(2.0)
    return False


@pytest.fixture
def receiver(sock_dir):
    path = str(sock_dir / "notify.sock")
    rx = bound_receiver(path)
    yield path, rx
    rx.close()


def test_ready_and_status_arrive_byte_exact_on_a_path_socket(receiver):
    path, rx = receiver
    n = SystemdNotifier(env={"NOTIFY_SOCKET": path})
    assert n.enabled
    assert n.ready() is True
    assert rx.recv(4096) == b"READY=1"
    assert n.ready("flying the lemniscate") is True
    assert rx.recv(4096) == b"READY=1\nSTATUS=flying the lemniscate"
    assert n.stopping("bye") is True
    assert rx.recv(4096) == b"STOPPING=1\nSTATUS=bye"
    assert n.errno_status("no link", 2) is True
    assert rx.recv(4096) == b"ERRNO=2\nSTATUS=no link"
    assert n.send("A=1", "B=x\ny") is True
    assert rx.recv(4096) == b"A=1\nB=x y"
    assert n.errors == 0
    n.close()
    n.close()


def test_abstract_namespace_address():
    name = f"nrd-test-{uuid.uuid4().hex}"
    rx = bound_receiver("\0" + name)
    try:
        n = SystemdNotifier(env={"NOTIFY_SOCKET": "@" + name})
        assert n.ready("idle")
        assert rx.recv(4096) == b"READY=1\nSTATUS=idle"
        n.close()
    finally:
        rx.close()


def test_explicit_socket_path_overrides_the_environment(receiver):
    path, rx = receiver
    n = SystemdNotifier(path, env={})
    assert n.status("x") and rx.recv(4096) == b"STATUS=x"


def test_status_is_not_resent_when_unchanged(receiver):
    path, rx = receiver
    n = SystemdNotifier(env={"NOTIFY_SOCKET": path})
    assert n.status("idle") is True
    assert n.status("idle") is False
    assert n.status("armed") is True
    assert n.ready("armed") is True  # READY always goes out
    assert n.status("armed") is False  # ready's status counts as the last one sent
    assert [rx.recv(4096) for _ in range(3)] == [b"STATUS=idle", b"STATUS=armed", b"READY=1\nSTATUS=armed"]
    assert nothing_pending(rx)


def test_watchdog_paced_at_half_the_timeout(receiver):
    path, rx = receiver
    n = SystemdNotifier(env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "4000000"}, pid=1234)
    assert n.watchdog_interval_s == pytest.approx(2.0)
    sent = [t for t in (10.0, 10.5, 11.99, 12.0, 13.0, 14.1, 100.0) if n.watchdog(t)]
    assert sent == [10.0, 12.0, 14.1, 100.0]
    assert [rx.recv(4096) for _ in sent] == [b"WATCHDOG=1"] * 4
    assert nothing_pending(rx)


def test_watchdog_pid_must_be_ours(receiver):
    path, _ = receiver
    ours = SystemdNotifier(env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "77"}, pid=77)
    assert ours.watchdog_interval_s == pytest.approx(0.5)
    other = SystemdNotifier(env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "78"}, pid=77)
    assert other.watchdog_interval_s is None and other.watchdog(0.0) is False
    default_pid = SystemdNotifier(env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000",
                                       "WATCHDOG_PID": str(os.getpid())})
    assert default_pid.watchdog_interval_s == pytest.approx(0.5)
    for bad in ("", "0", "-5", "soon"):
        assert SystemdNotifier(env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": bad}).watchdog_interval_s is None
    assert SystemdNotifier(env={"NOTIFY_SOCKET": path}).watchdog(0.0) is False


@pytest.mark.parametrize("env", [{}, {"NOTIFY_SOCKET": ""}, {"NOTIFY_SOCKET": "vsock:2:1234"},
                                 {"NOTIFY_SOCKET": "relative.sock"}, {"NOTIFY_SOCKET": "@"}])
def test_no_usable_notify_socket_is_a_silent_no_op(env):
    n = SystemdNotifier(env={**env, "WATCHDOG_USEC": "1000000"})
    assert n.enabled is False and n.watchdog_interval_s is None
    assert [n.ready("x"), n.status("y"), n.watchdog(0.0), n.stopping(), n.errno_status("z", 5), n.send("A=1")] \
        == [False] * 6
    assert n.errors == 0
    n.close()


def test_closed_receiver_is_counted_not_raised(receiver):
    path, rx = receiver
    n = SystemdNotifier(env={"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"})
    assert n.ready()
    rx.close()
    assert n.status("lost") is False  # the socket file still exists, nobody listens: ECONNREFUSED
    os.unlink(path)
    assert n.watchdog(0.0) is False  # no socket file at all: ENOENT
    assert n.errors == 2
    assert n.status("lost") is False and n.errors == 3  # a failed status is not remembered as sent


def test_an_oversized_datagram_is_cut_to_systemds_buffer_on_a_character_boundary(receiver):
    path, rx = receiver
    n = SystemdNotifier(env={"NOTIFY_SOCKET": path})
    text = "é" * 5000  # 2 bytes each
    assert n.ready(text)
    got = rx.recv(65536)
    assert len(got) <= 4096 and MAX_DATAGRAM_BYTES == 4096
    decoded = got.decode("utf-8")  # strict: no half character
    assert decoded.startswith("READY=1\nSTATUS=é") and set(decoded[len("READY=1\nSTATUS="):]) == {"é"}


@settings(max_examples=150, deadline=None)
@given(text=st.text(max_size=600))
def test_any_status_text_arrives_as_one_line(text):
    d = tempfile.mkdtemp(prefix="nrd-sd-")
    path = os.path.join(d, "n.sock")
    rx = bound_receiver(path)
    try:
        n = SystemdNotifier(env={"NOTIFY_SOCKET": path})
        assert n.status(text)
        got = rx.recv(65536)
        assert b"\n" not in got and b"\0" not in got
        expected = "STATUS=" + "".join(" " if c in "\n\0" else c for c in text)
        assert got.decode("utf-8") == expected
        n.close()
    finally:
        rx.close()
        os.unlink(path)
        os.rmdir(d)
