"""Which UDP address is the autopilot: the peer-pinning rule of ``udpin``, pure (time injected).

On a UDP link anyone on the network can send frames carrying the autopilot's system/component ids, so on udpin
the autopilot is its address:port as well as its ids (issue #25 row 1):

* **Unpinned** (no frame of the autopilot yet): every datagram is delivered and the reply address follows the last
  sender (PX4 SITL talks first to a companion's udpin port; the target is not known yet).
* **Pinned**: the first datagram holding the autopilot's frames pins its address (:meth:`PeerPin.heard`).  From then
  on a datagram from any other address is ``drop`` -- counted, never parsed, never answered -- while the autopilot
  has been heard within ``silence_s`` (the link-loss time, ``guard.heartbeat_timeout_s``: PX4 heartbeats at 1 Hz, so
  a live autopilot is never that long silent).  The pinned address never moves while the autopilot is heard.
* **Re-pin**: once the autopilot has been silent for more than ``silence_s`` a datagram from another address is a
  ``candidate``: the shell parses it without applying it, and only if it holds a HEARTBEAT of the autopilot's ids
  (a rebooted or re-routed autopilot heartbeats anew) does :meth:`heard` move the pin there (``"repinned"``).
  Anything else from it is dropped like the rest.

The caller reports, per datagram: :meth:`classify` before parsing (``deliver`` / ``drop`` / ``candidate``), then
:meth:`heard` when the datagram held frames of the autopilot (a HEARTBEAT for a candidate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Hashable, Optional

__all__ = ["DELIVER", "DROP", "CANDIDATE", "PeerPin", "has_heartbeat"]

DELIVER, DROP, CANDIDATE = "deliver", "drop", "candidate"


@dataclass
class PeerPin:
    """The rule of the module docstring; ``addr`` is any hashable (``(host, port)`` on UDP)."""

    silence_s: float = 3.0
    peer: Optional[Hashable] = None  #: where replies go: the last sender until pinned, then the autopilot's address
    pinned: bool = False
    t_heard: float = -math.inf  #: the last datagram from the pinned address that held the autopilot's frames
    dropped: int = 0  #: datagrams from another address refused (``drop`` and candidates that were not the autopilot)
    dropped_bytes: int = 0
    repins: int = 0
    dropped_by_addr: dict = field(default_factory=dict)  #: the first addresses refused -> datagrams (bounded)

    def __post_init__(self) -> None:
        if not (isinstance(self.silence_s, (int, float)) and 0.0 < self.silence_s < math.inf):
            raise ValueError(f"silence_s must be a positive number of seconds, got {self.silence_s!r}")

    def silent(self, t: float) -> bool:
        """The pinned autopilot has not been heard for more than ``silence_s`` at ``t``."""
        return t - self.t_heard > self.silence_s

    def classify(self, addr: Hashable, t: float) -> str:
        """``deliver`` (unpinned, or the pinned address), ``drop`` (counted) or ``candidate`` (module docstring)."""
        if not self.pinned:
            self.peer = addr  # follow the last sender until the autopilot is known
            return DELIVER
        if addr == self.peer:
            return DELIVER
        return CANDIDATE if self.silent(t) else DROP

    def refuse(self, addr: Hashable, t: float, nbytes: int = 0) -> None:
        """Count one datagram from ``addr`` that was not used (a ``drop``, or a candidate without a HEARTBEAT)."""
        self.dropped += 1
        self.dropped_bytes += int(nbytes)
        key = addr if addr in self.dropped_by_addr or len(self.dropped_by_addr) < 16 else "other"
        self.dropped_by_addr[key] = self.dropped_by_addr.get(key, 0) + 1

    def heard(self, addr: Hashable, t: float, heartbeat: bool = False) -> Optional[str]:
        """A datagram from ``addr`` held the autopilot's frames (``heartbeat``: one of them a HEARTBEAT).

        ``"pinned"`` (first time), ``"repinned"`` (a new address after silence, on a HEARTBEAT), or None (nothing
        changed: the pinned address heard again, or another address while the autopilot is live or without a
        HEARTBEAT: refused, the pin stays)."""
        if not self.pinned:
            self.pinned, self.peer, self.t_heard = True, addr, t
            return "pinned"
        if addr == self.peer:
            self.t_heard = max(self.t_heard, t)
            return None
        if heartbeat and self.silent(t):
            self.peer, self.t_heard = addr, t
            self.repins += 1
            return "repinned"
        return None


def has_heartbeat(data: bytes) -> bool:
    """Does a datagram hold a MAVLink 2 frame with message id 0 (HEARTBEAT)?  By the headers alone (STX 0xFD, len,
    incompat flags, ..., msgid bytes 7-9; 12 + len bytes, + 13 when signed), no CRC: a cheap filter for diagnostics
    on datagrams that are otherwise dropped unread."""
    pos, n = 0, len(data)
    while pos + 12 <= n and data[pos] == 0xFD:
        if data[pos + 7] == 0 and data[pos + 8] == 0 and data[pos + 9] == 0:
            return True
        pos += 12 + data[pos + 1] + (13 if data[pos + 2] & 1 else 0)
    return False
