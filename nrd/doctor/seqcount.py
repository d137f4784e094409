"""Every MAVLink frame on the link, decoded by nrd or not, and the frames lost by their senders' sequence numbers.
Pure: bytes in, counts out.

Why: PX4 streams message ids that nrd's dialect (pymavlink's common.xml) lacks -- on PX4 main (2026-08) SITL ids 8,
290, 291, 380, 410, 411, 436, 441 and 514, about one frame in ten.  They take sequence numbers like any
other frame, so a loss count over the decoded frames alone calls each of them lost (nrd doctor said "84 of 962
frames lost (8.7 %)" on 127.0.0.1, where a raw capture shows no gap at all).

:class:`FrameScanner` cuts the byte stream into frames by their headers (MAVLink serialization: v2 ``0xFD len
incompat compat seq sysid compid msgid[3]``, 10 header bytes + ``len`` payload + 2 CRC, + 13 signature bytes when
incompat bit 0 is set; v1 ``0xFE len seq sysid compid msgid``, 6 + ``len`` + 2).  A frame of an id the dialect knows is
*verified* by its CRC-16/MCRF4XX seeded with the id's CRC_EXTRA; one of an unknown id cannot be, and is taken when
the byte after it starts a frame or the chunk ends there (the rule nrd's codec applies); anything else is skipped a
byte at a time.

:func:`count_frames` counts per sender (sysid, compid), whose sequence number goes up by one per frame mod 256
(MAVLink: "used to detect packet loss"): from the last verified frame, a verified frame d = (seq - last) mod 256 ahead
(1 <= d <= 128) means d - 1 frames in between, less those unverified frames seen with a sequence number in between;
d = 0 is a duplicate; d > 128 a late (reordered) frame, one of those counted lost arriving after all.  An unverified
frame moves the reference on only when it is exactly the next one (so a run of unknown ids keeps it current), and
otherwise only fills a slot: a damaged one (its sysid or sequence byte wrong, nothing to tell) never adds a loss.
The count starts at a sender's first verified frame, and a loss shows when the next verified frame arrives (a gap
followed only by unverified frames at the end is not counted yet).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Iterable

from pymavlink.dialects.v20 import common as _mavlink

__all__ = ["FrameScanner", "FrameHeader", "count_frames", "REORDER_SPAN"]

_STX2, _STX1 = 0xFD, 0xFE
#: sequence steps of at most this many ahead are forward (losses); more is behind (a late frame)
REORDER_SPAN = 128
#: a stream's unfinished tail is kept up to this many bytes (a MAVLink 2 frame is at most 280)
_MAX_TAIL = 4096
_CRC = struct.Struct("<H")


@dataclass(frozen=True)
class FrameHeader:
    """One frame as its header says: sender, sequence number, message id, and whether its CRC was checked."""

    sysid: int
    compid: int
    seq: int
    msgid: int
    verified: bool


def _crc_ok(frame: memoryview, body_end: int, crc_extra: int) -> bool:
    crc = _mavlink.x25crc(bytes(frame[1:body_end]))
    crc.accumulate(bytes((crc_extra,)))
    return crc.crc == _CRC.unpack_from(frame, body_end)[0]


class FrameScanner:
    """The frames in a byte stream fed in chunks (``datagram=True``: the chunk holds whole frames, as UDP does)."""

    def __init__(self) -> None:
        self._tail = b""
        self.skipped_bytes = 0  #: bytes outside any frame taken

    def feed(self, data: bytes, datagram: bool = False) -> list:
        """The :class:`FrameHeader` of each frame completed by ``data``, in order."""
        buf = self._tail + bytes(data) if self._tail else bytes(data)
        view = memoryview(buf)
        n, i, out = len(buf), 0, []
        known = _mavlink.mavlink_map
        while i < n:
            stx = buf[i]
            if stx != _STX2 and stx != _STX1:
                i += 1
                self.skipped_bytes += 1
                continue
            if n - i < 3:
                if datagram:
                    i += 1
                    self.skipped_bytes += 1
                    continue
                break
            length = buf[i + 1]
            if stx == _STX2:
                flags = buf[i + 2]
                if flags & ~0x01:  # an incompat flag MAVLink 2 does not define: not a frame start
                    i += 1
                    self.skipped_bytes += 1
                    continue
                hdr, sig = 10, (13 if flags & 0x01 else 0)
            else:
                hdr, sig = 6, 0
            end = i + hdr + length + 2 + sig
            if end > n:
                if datagram:
                    i += 1
                    self.skipped_bytes += 1
                    continue
                break
            if stx == _STX2:
                seq, sysid, compid = buf[i + 4], buf[i + 5], buf[i + 6]
                msgid = buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16
            else:
                seq, sysid, compid, msgid = buf[i + 2], buf[i + 3], buf[i + 4], buf[i + 5]
            cls = known.get(msgid)
            if cls is not None:
                if not _crc_ok(view[i:end], hdr + length, cls.crc_extra):
                    i += 1
                    self.skipped_bytes += 1
                    continue
                verified = True
            else:
                if end < n and buf[end] != _STX2 and buf[end] != _STX1:
                    i += 1
                    self.skipped_bytes += 1
                    continue
                if end == n and not datagram:
                    break  # wait for the byte after it
                verified = False
            out.append(FrameHeader(sysid, compid, seq, msgid, verified))
            i = end
        tail = b"" if datagram else buf[i:]
        if len(tail) > _MAX_TAIL:
            self.skipped_bytes += len(tail) - _MAX_TAIL
            tail = tail[-_MAX_TAIL:]
        self._tail = tail
        return out


@dataclass
class _Sender:
    ref: int = -1  #: the last verified (or contiguous) sequence number; -1: none yet
    pending: set = field(default_factory=set)  #: unverified sequence numbers seen ahead of ref
    lost: int = 0

    def _ahead(self, seq: int) -> int:
        return (seq - self.ref) & 0xFF

    def _absorb(self) -> None:
        while (self.ref + 1) & 0xFF in self.pending:
            self.ref = (self.ref + 1) & 0xFF
            self.pending.discard(self.ref)

    def add(self, seq: int, verified: bool) -> None:
        if self.ref < 0:
            if verified:
                self.ref = seq
            return
        d = self._ahead(seq)
        if d == 0:
            return  # a duplicate
        if d > REORDER_SPAN:  # behind: a late frame, counted lost before
            if verified and self.lost > 0:
                self.lost -= 1
            return
        if not verified:
            if d == 1:
                self.ref = seq
                self._absorb()
            else:
                self.pending.add(seq)
            return
        filled = sum(1 for p in self.pending if self._ahead(p) < d)
        self.lost += d - 1 - filled
        self.ref = seq
        self.pending = {p for p in self.pending if 1 <= self._ahead(p) <= REORDER_SPAN}
        self._absorb()


def count_frames(frames: Iterable) -> tuple:
    """(received, lost) over ``frames``: (sender, seq, verified) triples in arrival order (module docstring)."""
    senders: dict = {}
    received = 0
    for sender, seq, verified in frames:
        received += 1
        s = senders.get(sender)
        if s is None:
            s = senders[sender] = _Sender()
        s.add(int(seq) & 0xFF, bool(verified))
    return received, sum(s.lost for s in senders.values())
