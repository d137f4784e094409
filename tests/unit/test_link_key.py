"""One daemon per link whatever the link's spelling (issue #25 row 13): nrd.app.runtime's lock is keyed by the link,
not by the string.  Before, ``udpout:localhost:P`` and ``udpout:127.0.0.1:P`` took two locks, and two daemons both
streamed setpoints to the one autopilot on P (nothing else refuses that: each binds an ephemeral port)."""

from __future__ import annotations

import os

import pytest

from nrd.app.runtime import DaemonLock, LinkBusy, link_key


@pytest.mark.parametrize("a,b", [
    ("udpout:localhost:14580", "udpout:127.0.0.1:14580"),
    ("udpin:0.0.0.0:14540", "udpin:127.0.0.1:14540"),
    ("udpin:localhost:14540", "udp:127.0.0.1:14540"),
])
def test_spellings_of_one_link_are_one_lock(a, b, tmp_path):
    assert link_key(a) == link_key(b)
    first = DaemonLock(a, directory=tmp_path)
    first.acquire()
    try:
        with pytest.raises(LinkBusy, match="one daemon per link"):
            DaemonLock(b, directory=tmp_path).acquire()
    finally:
        first.release()


def test_a_serial_device_is_its_real_path(tmp_path):
    target = tmp_path / "ttyUSB0"
    target.write_text("")
    alias = tmp_path / "usb-Holybro_Pixhawk-if00"
    os.symlink(target, alias)
    assert link_key(f"{alias}:57600") == link_key(f"{target}:921600")


@pytest.mark.parametrize("a,b", [
    ("udpout:127.0.0.1:14580", "udpout:127.0.0.1:14581"),
    ("udpin:0.0.0.0:14540", "udpin:0.0.0.0:14541"),
    ("udpin:127.0.0.1:0", "udpin:127.0.0.1:0x"),
])
def test_different_links_stay_apart(a, b):
    assert link_key(a) != link_key(b)


def test_keys_are_file_names():
    for connect in ("udpin:0.0.0.0:14540", "/dev/ttyAMA0:921600", "pty", "not a link at all", "../../etc"):
        key = link_key(connect)
        assert key and "/" not in key and not key.startswith(".")
