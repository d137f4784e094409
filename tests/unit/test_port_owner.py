"""nrd.link.port_owner: who holds a UDP port or a serial device (issue #25 row 13).

The parser is checked against rows written the way proc(5) says the kernel prints them (each 32-bit word of the
address as a hex number in the host's byte order, here built from the address's network bytes independently of the
parser), and against the kernel's own table for a socket bound here; the bind rule against the kernel's own binds.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import subprocess
import sys
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.link.port_owner import (Holder, UdpSocket, blocks_bind, describe_holder, device_busy_message,
                                 device_holders, not_local_message, parse_proc_net_udp, port_busy_message,
                                 udp_port_holders)

HEADER = ("   sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode ref "
          "pointer drops")


def _kernel_hex(address: str, byteorder: str) -> str:
    """proc(5): every 32-bit word of the address, as the host reads it from memory, printed %08X."""
    raw = ipaddress.ip_address(address).packed
    words = [raw[i:i + 4] for i in range(0, len(raw), 4)]
    return "".join(f"{int.from_bytes(w, byteorder):08X}" for w in words)


def _row(sl: int, address: str, port: int, uid: int, inode: int, byteorder: str) -> str:
    return (f"{sl:5d}: {_kernel_hex(address, byteorder)}:{port:04X} {'0' * len(_kernel_hex(address, byteorder))}:0000 "
            f"07 00000000:00000000 00:00000000 00000000 {uid:5d}        0 {inode} 2 0000000000000000 0")


addresses = st.one_of(st.ip_addresses(v=4).map(str), st.ip_addresses(v=6).map(str))


@settings(max_examples=200, deadline=None)
@given(rows=st.lists(st.tuples(addresses, st.integers(0, 65535), st.integers(0, 2**31 - 1),
                               st.integers(1, 2**40)), max_size=6),
       byteorder=st.sampled_from(["little", "big"]))
def test_parser_reads_the_kernels_rows(rows, byteorder):
    text = "\n".join([HEADER] + [_row(i, a, p, u, n, byteorder) for i, (a, p, u, n) in enumerate(rows)]) + "\n"
    got = parse_proc_net_udp(text, byteorder)
    assert got == [UdpSocket(str(ipaddress.ip_address(a)), p, u, n) for a, p, u, n in rows]


@given(junk=st.text(max_size=200))
def test_parser_skips_what_is_not_a_row(junk):
    assert all(isinstance(s, UdpSocket) for s in parse_proc_net_udp(HEADER + "\n" + junk))


def test_a_socket_bound_here_is_in_the_kernels_table():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        with open("/proc/net/udp", encoding="ascii") as fh:
            rows = parse_proc_net_udp(fh.read())
        assert UdpSocket("127.0.0.1", port, os.getuid(), os.fstat(s.fileno()).st_ino) in rows
    finally:
        s.close()


@pytest.mark.parametrize("first", ["127.0.0.1", "0.0.0.0", "127.0.0.2"])
@pytest.mark.parametrize("second", ["127.0.0.1", "0.0.0.0", "127.0.0.2"])
def test_the_bind_rule_is_the_kernels(first, second):
    """Linux, no SO_REUSEADDR (nrd sets none): the same port in any two spellings that cover one address conflicts
    (127.0.0.1 then 0.0.0.0 and the reverse too); two different specific addresses do not."""
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        a.bind((first, 0))
        port = a.getsockname()[1]
        try:
            b.bind((second, port))
            kernel_refused = False
        except OSError:
            kernel_refused = True
        with open("/proc/net/udp", encoding="ascii") as fh:
            row = next(r for r in parse_proc_net_udp(fh.read()) if r.inode == os.fstat(a.fileno()).st_ino)
        assert blocks_bind(row, second, port) is kernel_refused
        assert not blocks_bind(row, second, port + 1 if port < 65535 else port - 1)
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize("address,blocks", [("::", True), ("::ffff:127.0.0.1", True), ("::1", False),
                                            ("fe80::1", False)])
def test_ipv6_rows(address, blocks):
    assert blocks_bind(UdpSocket(address, 14540, 0, 1), "127.0.0.1", 14540) is blocks


def test_the_holder_of_a_udp_port_is_named():
    code = ("import socket, sys, time\ns = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
            "s.bind(('127.0.0.1', 0)); sys.stderr.write(str(s.getsockname()[1]) + '\\n'); sys.stderr.flush()\n"
            "print('ready', flush=True); time.sleep(30)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = int(proc.stderr.readline())
        assert proc.stdout.readline().strip() == "ready"
        for host in ("0.0.0.0", "127.0.0.1"):
            holders, sockets, unreadable = udp_port_holders(host, port)
            assert [h.pid for h in holders] == [proc.pid]
            assert holders[0].comm.startswith("python")
            assert [(s.address, s.port) for s in sockets] == [("127.0.0.1", port)]
        assert udp_port_holders("127.0.0.2", port)[0] == []  # another specific address: no conflict
    finally:
        proc.kill()
        proc.wait()


def test_the_holder_of_a_pty_is_named_but_not_its_creator():
    master, slave = os.openpty()  # this process created it (it holds the master): never a holder
    path = os.ttyname(slave)
    try:
        assert device_holders(path)[0] == []
        code = f"import os, time\nfd = os.open({path!r}, os.O_RDWR | os.O_NOCTTY)\nprint('ready', flush=True)\n" \
               "time.sleep(30)"
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        try:
            assert proc.stdout.readline().strip() == "ready"
            holders, _ = device_holders(path)
            assert [h.pid for h in holders] == [proc.pid]
            assert os.getpid() in [h.pid for h in device_holders(path, skip_pty_creator=False)[0]]
        finally:
            proc.kill()
            proc.wait()
        deadline = time.monotonic() + 5
        while device_holders(path)[0] and time.monotonic() < deadline:
            time.sleep(0.02)
        assert device_holders(path)[0] == []
    finally:
        os.close(slave)
        os.close(master)


FLY = Holder(4242, "python3", "/usr/bin/python3 -m nrd.cli fly --connect udpin:127.0.0.1:14540 --traj lemniscate")
SERVE = Holder(77, "nrd", "/usr/bin/python3 /usr/local/bin/nrd serve --config configs/sih.yaml")
OTHER = Holder(9, "mavlink-routerd", "mavlink-routerd -e 127.0.0.1:14550")


def test_holders_are_described_by_pid_command_name_and_line():
    assert describe_holder(FLY) == "pid 4242 (python3: nrd fly --connect udpin:127.0.0.1:14540 --traj lemniscate)"
    assert describe_holder(SERVE) == "pid 77 (nrd: nrd serve --config configs/sih.yaml)"
    assert describe_holder(Holder(5, "cat", "")) == "pid 5 (cat)"
    assert len(describe_holder(Holder(5, "x", "y " * 200))) < 120
    assert describe_holder(Holder(6, "python", "python -c import os\n  os.open(p)")) == \
        "pid 6 (python: python -c import os os.open(p))"  # one line whatever the command line holds


@pytest.mark.parametrize("holder,advice", [(FLY, "nrd kill --pid 4242"), (SERVE, "nrd ctl"),
                                           (OTHER, "Stop that program")])
def test_port_busy_names_the_port_the_holder_and_the_fix(holder, advice):
    msg = port_busy_message("udpin:0.0.0.0:14540", 14540, [holder], [UdpSocket("127.0.0.1", 14540, 0, 1)])
    assert "\n" not in msg
    for needle in ("udpin:0.0.0.0:14540", "port 14540", "127.0.0.1:14540", f"pid {holder.pid}", holder.comm, advice,
                   "another port"):
        assert needle in msg


def test_an_owner_that_cannot_be_read_is_said_so():
    msg = port_busy_message("udpin:127.0.0.1:14540", 14540, [], [UdpSocket("0.0.0.0", 14540, 1000, 1)], unreadable=3)
    assert "uid 1000" in msg and "may not inspect" in msg and "another port" in msg
    msg = device_busy_message("/dev/ttyUSB0", [], unreadable=2)
    assert "/dev/ttyUSB0" in msg and "may not inspect" in msg


def test_device_busy_and_not_local_messages():
    msg = device_busy_message("/dev/ttyUSB0", [OTHER], how="an exclusive lock")
    assert msg.startswith("/dev/ttyUSB0: ") and "pid 9 (mavlink-routerd" in msg and "another device" in msg
    msg = not_local_message("udpin:1.2.3.4:14540", "1.2.3.4")
    assert "1.2.3.4 is not an address of this host" in msg and "udpin:0.0.0.0" in msg and "udpin:127.0.0.1" in msg
