"""Who holds a UDP port or a serial device: so a refused bind or open names the program and the fix (issue #25 row 13).

Pure part (text in, records or one-line messages out):

* :func:`parse_proc_net_udp` reads the kernel's ``/proc/net/udp`` / ``/proc/net/udp6`` table (proc(5), "udp"): each
  row ``sl local_address rem_address st ... uid timeout inode ...``, the local address ``HHHHHHHH:PPPP`` with the IPv4
  address as the hex of its 32-bit word in the host's byte order (IPv6: four such words) and the port in hex;
* :func:`blocks_bind`: whether a bound socket makes a bind of ``host:port`` (AF_INET, no SO_REUSEADDR: nrd sets none)
  fail with EADDRINUSE: the same port and the same address or either side the wildcard ``0.0.0.0`` (an IPv6 socket
  on ``::`` also takes IPv4 unless IPV6_V6ONLY, which the table does not show, so it counts; ``::ffff:a.b.c.d`` is
  that IPv4 address).  Checked against the kernel's own binds in the tests: ``127.0.0.1:P`` then ``0.0.0.0:P`` (or
  the reverse, or ``localhost:P``) is refused; two different specific addresses on one port are not;
* :func:`port_busy_message`, :func:`device_busy_message`, :func:`not_local_message`: the one-line errors.

Shell part: :func:`udp_port_holders` and :func:`device_holders` walk ``/proc/<pid>/fd`` (``socket:[INODE]`` links, or
links to the device; a PTY's own creator, which holds its master, ``/dev/ptmx`` with ``tty-index: N`` in fdinfo, is
not a holder of ``/dev/pts/N``).  Processes whose fds this user may not read are counted, and the message says so.
"""

from __future__ import annotations

import ipaddress
import os
import re
import sys
from dataclasses import dataclass
from typing import Iterable, Optional, Sequence

__all__ = ["UdpSocket", "Holder", "parse_proc_net_udp", "blocks_bind", "describe_holder", "port_busy_message",
           "device_busy_message", "not_local_message", "udp_port_holders", "device_holders"]

_ROW = re.compile(r"^\s*\d+:\s+([0-9A-Fa-f]{8}|[0-9A-Fa-f]{32}):([0-9A-Fa-f]{4})\s+\S+\s+[0-9A-Fa-f]{2}\s+\S+\s+\S+"
                  r"\s+\S+\s+(\d+)\s+\d+\s+(\d+)")


@dataclass(frozen=True)
class UdpSocket:
    """One row of /proc/net/udp{,6}: the bound address (dotted IPv4 or compressed IPv6), port, owner uid, inode."""

    address: str
    port: int
    uid: int
    inode: int


@dataclass(frozen=True)
class Holder:
    """A process holding the port or device: pid, ``comm`` (its command name) and its command line (may be '')."""

    pid: int
    comm: str
    cmdline: str = ""


def _address(hexaddr: str, byteorder: str) -> str:
    """The kernel prints each 32-bit word of the address as a number in the host's order: its bytes in memory,
    written back in that order, are the address's network-order bytes."""
    raw = b"".join(int(hexaddr[i:i + 8], 16).to_bytes(4, byteorder) for i in range(0, len(hexaddr), 8))
    return str(ipaddress.ip_address(raw))


def parse_proc_net_udp(text: str, byteorder: str = sys.byteorder) -> list[UdpSocket]:
    """The sockets of one /proc/net/udp or /proc/net/udp6 table (module docstring); the header and any row that is
    not in the kernel's format are skipped.  ``byteorder`` is the host's (the kernel prints its native words)."""
    out = []
    for line in text.splitlines():
        m = _ROW.match(line)
        if m is None:
            continue
        out.append(UdpSocket(_address(m.group(1), byteorder), int(m.group(2), 16), int(m.group(3)), int(m.group(4))))
    return out


def _as_ipv4(address: str) -> Optional[str]:
    """The IPv4 address a table address binds for AF_INET ('0.0.0.0' for '::'), or None (an IPv6-only address)."""
    ip = ipaddress.ip_address(address)
    if ip.version == 4:
        return str(ip)
    if ip == ipaddress.IPv6Address("::"):
        return "0.0.0.0"
    return str(ip.ipv4_mapped) if ip.ipv4_mapped is not None else None


def blocks_bind(sock: UdpSocket, host: str, port: int) -> bool:
    """True if ``sock`` makes an AF_INET bind of ``host:port`` (a dotted IPv4 address) fail (module docstring)."""
    if sock.port != port:
        return False
    mine = _as_ipv4(sock.address)
    if mine is None:
        return False
    return mine == host or mine == "0.0.0.0" or host == "0.0.0.0"


def describe_holder(h: Holder) -> str:
    """``pid 4242 (python: nrd fly --connect udpin:127.0.0.1:14540)``: the pid, the command name and its line."""
    words = h.cmdline.split()
    cmd = " ".join(words)
    if len(words) >= 3 and words[1] == "-m" and words[2] in ("nrd.cli", "nrd"):
        cmd = " ".join(["nrd"] + words[3:])  # python -m nrd.cli fly ... -> nrd fly ...
    elif words and os.path.basename(words[0]) == "nrd" and len(words) > 1:
        cmd = " ".join(["nrd"] + words[1:])
    elif len(words) >= 2 and os.path.basename(words[1]) == "nrd":  # python /usr/bin/nrd fly ...
        cmd = " ".join(["nrd"] + words[2:])
    if len(cmd) > 90:
        cmd = cmd[:87] + "..."
    return f"pid {h.pid} ({h.comm}: {cmd})" if cmd and cmd != h.comm else f"pid {h.pid} ({h.comm})"


def _is_nrd(h: Holder) -> bool:
    return describe_holder(h).split("(", 1)[1].split(": ", 1)[-1].startswith("nrd ")


def _advice(holders: Sequence[Holder], other: str) -> str:
    """What to do: an nrd daemon is stopped or commanded through nrd's own commands, anything else stopped."""
    nrd = [h for h in holders if _is_nrd(h)]
    serve = [h for h in nrd if " serve" in describe_holder(h)]
    if serve:
        return (f"That is an nrd serve: command it with `nrd ctl status|start|abort`, stop it "
                f"(systemctl stop nrd@NAME, or kill {serve[0].pid}), or {other}")
    if nrd:
        return (f"That is an nrd daemon: `nrd kill --pid {nrd[0].pid}` force-disarms through it, Ctrl-C in its "
                f"terminal lands it; or {other}")
    return f"Stop that program first, or {other}"


def _who(holders: Sequence[Holder], unreadable: int, uids: Iterable[int], tool: str) -> str:
    named = ", ".join(describe_holder(h) for h in holders)
    if named:
        return named
    users = sorted(set(uids))
    whose = f" of uid {', '.join(map(str, users))}" if users else ""
    if unreadable:
        return f"a process{whose} this user may not inspect ({unreadable} processes' fds unreadable; `{tool}` names it)"
    return f"a process{whose} that could not be found (it may have just exited)"


def port_busy_message(spec: str, port: int, holders: Sequence[Holder], sockets: Sequence[UdpSocket],
                      unreadable: int = 0) -> str:
    """The one-line error of a udpin bind refused with EADDRINUSE: the port, who holds it (where) and the fix."""
    where = ", ".join(sorted({f"{s.address}:{s.port}" for s in sockets})) or f"port {port}"
    who = _who(holders, unreadable, (s.uid for s in sockets), f"sudo ss -ulpn 'sport = :{port}'")
    return (f"{spec}: UDP port {port} is already bound ({where}) by {who}: one program per port, in any "
            f"spelling of the address (0.0.0.0, 127.0.0.1, localhost). "
            + _advice(holders, f"pick another port (--connect udpin:0.0.0.0:PORT)"))


def device_busy_message(device: str, holders: Sequence[Holder], unreadable: int = 0, how: str = "") -> str:
    """The one-line error of a serial device another program holds: the device, the holders and the fix."""
    who = _who(holders, unreadable, (), f"sudo fuser -v {device}")
    how = f" ({how})" if how else ""
    return (f"{device}: the serial device is held by {who}{how}: one program per serial port. "
            + _advice(holders, "pick another device"))


def not_local_message(spec: str, host: str) -> str:
    """The one-line error of a udpin bind refused with EADDRNOTAVAIL: ``host`` is no address of this machine."""
    return (f"{spec}: {host} is not an address of this host, so nrd cannot listen on it; listen on every "
            f"interface with udpin:0.0.0.0:PORT, on this machine only with udpin:127.0.0.1:PORT (udpout:HOST:PORT "
            f"sends to a remote autopilot)")


# --- the shell: /proc ---------------------------------------------------------------------------------------------

def _holder(pid: int) -> Holder:
    try:
        comm = open(f"/proc/{pid}/comm", encoding="utf-8", errors="replace").read().strip()
    except OSError:
        comm = "?"
    try:
        raw = open(f"/proc/{pid}/cmdline", "rb").read()
        cmdline = raw.replace(b"\0", b" ").decode("utf-8", "replace").strip()
    except OSError:
        cmdline = ""
    return Holder(pid, comm, cmdline)


def _fd_links(exclude_pid: Optional[int]):
    """(pid, fd, link target) of every readable fd of every process, and how many processes were unreadable."""
    links: list[tuple[int, str, str]] = []
    unreadable = 0
    try:
        entries = [e.name for e in os.scandir("/proc") if e.name.isdigit()]
    except OSError:
        return links, 0
    for name in entries:
        pid = int(name)
        if pid == exclude_pid:
            continue
        try:
            fds = os.listdir(f"/proc/{name}/fd")
        except PermissionError:
            unreadable += 1
            continue
        except OSError:
            continue  # exited meanwhile
        for fd in fds:
            try:
                links.append((pid, fd, os.readlink(f"/proc/{name}/fd/{fd}")))
            except OSError:
                continue
    return links, unreadable


def udp_port_holders(host: str, port: int, exclude_pid: Optional[int] = None
                     ) -> tuple[list[Holder], list[UdpSocket], int]:
    """(holders, the blocking sockets, processes not inspectable) of the sockets that block binding ``host:port``."""
    sockets: list[UdpSocket] = []
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table, encoding="ascii", errors="replace") as fh:
                sockets += [s for s in parse_proc_net_udp(fh.read()) if blocks_bind(s, host, port)]
        except OSError:
            continue
    inodes = {f"socket:[{s.inode}]" for s in sockets}
    if not inodes:
        return [], [], 0
    links, unreadable = _fd_links(exclude_pid)
    pids = sorted({pid for pid, _, target in links if target in inodes})
    return [_holder(p) for p in pids], sockets, unreadable


def _pty_index(device: str) -> Optional[int]:
    m = re.fullmatch(r"/dev/pts/(\d+)", device)
    return int(m.group(1)) if m else None


def device_holders(device: str, exclude_pid: Optional[int] = None, *, skip_pty_creator: bool = True
                   ) -> tuple[list[Holder], int]:
    """(processes with ``device`` open, processes not inspectable); with ``skip_pty_creator`` a PTY slave's creator
    (it holds the master and keeps a slave fd so the master never reads EIO) is not counted."""
    real = os.path.realpath(device)
    links, unreadable = _fd_links(exclude_pid)
    pids = {pid for pid, _, target in links if target == real}
    index = _pty_index(real)
    if skip_pty_creator and index is not None and pids:
        creators = set()
        for pid, fd, target in links:
            if pid in pids and os.path.basename(target) == "ptmx":
                try:
                    info = open(f"/proc/{pid}/fdinfo/{fd}", encoding="ascii").read()
                except OSError:
                    continue
                if re.search(rf"^tty-index:\s*{index}\s*$", info, re.M):
                    creators.add(pid)
        pids -= creators
    return [_holder(p) for p in sorted(pids)], unreadable
