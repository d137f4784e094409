"""MAVLink 2 codec around pymavlink's generated ``pymavlink.dialects.v20.common``.

Encoding and parsing are pymavlink's own (``MAVLink_message.pack`` and
``MAVLink.parse_char`` with ``robust_parsing``); this module only drives them and
keeps link statistics.  What it adds on top of pymavlink:

* **No I/O and no clock.**  The ``MAVLink`` object gets ``file=None`` and
  ``MAVLink.send`` (which writes to the file) is never called: :meth:`MavCodec.encode`
  packs with ``msg.pack(mav)`` and advances the sequence number itself
  (``seq = (seq + 1) mod 256``, as ``MAVLink.send``).  No callbacks are installed.
  (pymavlink's constructor stores ``time.time()`` in ``startup_time``; nothing
  here uses it.)
  CRC-16/MCRF4XX comes from ``fastcrc`` when installed (pymavlink picks it up at
  import; :data:`FAST_CRC` says whether it did).  ``mavutil`` is not imported.
* **Resynchronisation.**  pymavlink consumes a whole candidate frame when its CRC
  fails; a ``0xFD``/``0xFE`` byte inside garbage would then swallow the real frames
  that follow.  On a CRC or header error the codec rewinds the parser to the byte
  after the false start marker, so the bytes are scanned again.  Frames whose message id is not in
  the dialect cannot have their CRC checked (no CRC_EXTRA); they are accepted
  only when the byte after them is a start marker (or the datagram ends there),
  else rescanned like a CRC failure.  Accepted ones are counted in
  ``unknown_msgid`` and kept in the sequence bookkeeping (PX4 streams ids 8, 290,
  291, 380, 410, 411, 436, 441, 514 that pymavlink 2.4.50's common.xml lacks), and
  are not returned unless ``deliver_unknown``.  An unknown-id frame at the end of a
  stream chunk waits for the next byte (known frames never wait).
* **Buffer compaction.**  pymavlink only frees its input buffer when it is fully
  consumed; with arbitrary chunking it is compacted here, so memory stays bounded.
* **Sequence gaps** per sender ``(sysid, compid)``: with ``d = (seq - last) mod 256``,
  ``d == 1`` is in order, ``d == 0`` or ``d > 256 - REORDER_WINDOW`` is a duplicate or
  late frame (``out_of_order``, the reference is kept), otherwise ``d - 1`` frames
  were dropped.
* **Signing** (MAVLink 2 message signing, SHA-256, 32-byte key, 48-bit timestamp in
  10 us units since 2015-01-01): with a key, outgoing frames are signed and
  incoming unsigned or badly signed frames are rejected and counted.  pymavlink
  records a stream's timestamp *before* verifying its signature, so one frame with
  a damaged signature block could lock a stream out; the codec restores the
  stream's timestamp when the signature fails.

Counter invariant (tested): ``bytes_received == bytes of accepted frames (known
and unknown ids) + bytes of signature-rejected frames + garbage_bytes +
pending_bytes``.
"""

from __future__ import annotations

import inspect
import struct
from dataclasses import asdict, dataclass
from typing import Any, Optional

from pymavlink.dialects.v20 import common as mavlink

__all__ = [
    "MavCodec",
    "CodecCounters",
    "MAVLink_message",
    "mavlink",
    "message_class",
    "message_names",
    "signing_timestamp_from_unix",
    "FAST_CRC",
    "REORDER_WINDOW",
    "SIGNING_EPOCH_UNIX_S",
]

MAVLink_message = mavlink.MAVLink_message

#: True when pymavlink computes CRCs with the ``fastcrc`` C extension.
FAST_CRC = mavlink.mcrf4xx is not None

#: Sequence numbers up to this many behind the last one are duplicates/late frames, not a wrap.
REORDER_WINDOW = 32

#: MAVLink signing timestamps count 10 us units from 2015-01-01T00:00:00Z.
SIGNING_EPOCH_UNIX_S = 1420070400

_STX_V2 = mavlink.PROTOCOL_MARKER_V2
_STX_V1 = mavlink.PROTOCOL_MARKER_V1
_STX = (_STX_V2, _STX_V1)
_COMPACT_AT = 4096
_NAME_TO_CLASS: dict[str, type] = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}
_FIELD_INFO: dict[type, tuple[frozenset, frozenset, dict[str, tuple[str, int]]]] = {}


def signing_timestamp_from_unix(t_unix_s: float) -> int:
    """MAVLink signing timestamp for a UNIX time: ``floor((t - 1420070400 s) / 10 us)``, >= 0."""
    return max(0, int((t_unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


def message_names() -> tuple[str, ...]:
    """Names of all messages in the dialect (e.g. ``'SET_ATTITUDE_TARGET'``)."""
    return tuple(sorted(_NAME_TO_CLASS))


def message_class(name: str) -> type:
    """pymavlink class of message ``name`` (case-insensitive); ValueError if the dialect lacks it."""
    try:
        return _NAME_TO_CLASS[name.upper()]
    except (KeyError, AttributeError):
        raise ValueError(
            f"MAVLink message {name!r} is not in pymavlink's {mavlink.DIALECT} dialect"
        ) from None


def _field_info(cls: type) -> tuple[frozenset, frozenset, dict[str, tuple[str, int]]]:
    """(all fields, required fields, {array field: (type, length)}) of a message class."""
    info = _FIELD_INFO.get(cls)
    if info is None:
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        names = frozenset(p.name for p in params)
        required = frozenset(p.name for p in params if p.default is inspect.Parameter.empty)
        types = dict(zip(cls.fieldnames, cls.fieldtypes))
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
        arrays = {n: (types[n], lengths[n]) for n in cls.fieldnames if lengths.get(n, 0) > 0}
        info = (names, required, arrays)
        _FIELD_INFO[cls] = info
    return info


@dataclass
class CodecCounters:
    """Link statistics of one :class:`MavCodec` (monotonic; ``as_dict`` for logs)."""

    frames_received: int = 0  #: decoded frames of known message ids, returned by feed()
    bytes_received: int = 0  #: every byte fed
    frames_sent: int = 0
    bytes_sent: int = 0
    unknown_msgid: int = 0  #: frames whose id the dialect lacks (consumed, CRC not checkable)
    bad_crc: int = 0  #: candidate frames (start marker found) failing the CRC
    parse_errors: int = 0  #: other malformed candidates (invalid incompat flags, bad payload)
    garbage_bytes: int = 0  #: bytes skipped outside any accepted frame
    dropped: int = 0  #: frames missing according to sender sequence numbers
    out_of_order: int = 0  #: duplicate or late frames (sequence at or behind the last)
    unsigned_rejected: int = 0  #: unsigned frames refused because a signing key is set
    bad_signature: int = 0  #: signed frames with a wrong signature or an old timestamp

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass
class _Sender:
    last_seq: int
    dropped: int = 0
    out_of_order: int = 0
    frames: int = 1


def _count_sysid(counts: dict, raw) -> None:
    """Count a refused frame under the system id of its header (MAVLink 2: byte 5, MAVLink 1: byte 3), at most 64
    ids (the rest under -1): diagnostics only, the header is unverified."""
    i = 5 if raw[0] == _STX_V2 else 3
    if len(raw) > i:
        key = raw[i] if raw[i] in counts or len(counts) < 64 else -1
        counts[key] = counts.get(key, 0) + 1


class MavCodec:
    """Encode and parse MAVLink 2 for one local (sysid, compid).

    ``signing_key`` (32 bytes) enables signing with ``link_id`` and an initial
    ``signing_timestamp`` (10 us units since 2015, see
    :func:`signing_timestamp_from_unix`; the shell passes the wall clock, the codec
    never reads one).  pymavlink then increments the timestamp by one per signed
    frame and raises it to the newest one received.
    """

    def __init__(
        self,
        source_system: int,
        source_component: int,
        *,
        signing_key: Optional[bytes] = None,
        link_id: int = 0,
        signing_timestamp: int = 0,
        deliver_unknown: bool = False,
    ) -> None:
        for name, v in (("source_system", source_system), ("source_component", source_component), ("link_id", link_id)):
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255:
                raise ValueError(f"{name} must be an integer 0..255, got {v!r}")
        if mavlink.MAVLINK_IGNORE_CRC:
            raise RuntimeError("MAV_IGNORE_CRC is set in the environment: pymavlink would accept corrupted frames; unset it")
        self.mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self.counters = CodecCounters()
        self.senders: dict[tuple[int, int], _Sender] = {}
        #: signing: refused frames by the system id in their (unverified) header: who is there but not signing
        self.unsigned_by_system: dict[int, int] = {}
        self.bad_signature_by_system: dict[int, int] = {}
        self.deliver_unknown = deliver_unknown
        self._signing = False
        if signing_key is not None:
            if not isinstance(signing_key, (bytes, bytearray)) or len(signing_key) != 32:
                raise ValueError("signing_key must be 32 bytes (MAVLink 2 signing uses a 32-byte secret key)")
            if isinstance(signing_timestamp, bool) or not isinstance(signing_timestamp, int) or not 0 <= signing_timestamp < 2**48:
                raise ValueError(f"signing_timestamp must be an integer 0..2**48-1 (10 us units), got {signing_timestamp!r}")
            sig = self.mav.signing
            sig.secret_key = bytes(signing_key)
            sig.link_id = link_id
            sig.timestamp = signing_timestamp
            sig.sign_outgoing = True
            # a callback that refuses everything makes pymavlink count unsigned rejects
            sig.allow_unsigned_callback = lambda _mav, _msgid: False
            self._signing = True

    # ------------------------------------------------------------------ encoding
    @property
    def source_system(self) -> int:
        return self.mav.srcSystem

    @property
    def source_component(self) -> int:
        return self.mav.srcComponent

    @property
    def seq(self) -> int:
        """Sequence number the next encoded frame will carry."""
        return self.mav.seq

    @property
    def signing_timestamp(self) -> int:
        return self.mav.signing.timestamp

    def advance_signing_timestamp(self, timestamp: int) -> None:
        """Raise the signing timestamp (never lowers it: MAVLink requires it monotonic)."""
        self.mav.signing.timestamp = max(self.mav.signing.timestamp, int(timestamp))

    def build(self, name: str, **fields: Any) -> MAVLink_message:
        """Message ``name`` from keyword fields; extension fields may be omitted (default 0).

        Strings are accepted for ``char[]`` fields (UTF-8).  Unknown or missing fields,
        wrong array lengths and over-long strings raise ValueError.
        """
        cls = message_class(name)
        names, required, arrays = _field_info(cls)
        if not names.issuperset(fields):
            unknown = set(fields) - names
            raise ValueError(f"{cls.msgname} has no field(s) {', '.join(sorted(unknown))}; fields: {', '.join(cls.fieldnames)}")
        if len(fields) < len(required) or not required.issubset(fields):
            missing = required - set(fields)
            raise ValueError(f"{cls.msgname} is missing field(s) {', '.join(sorted(missing))}")
        for fname, (ftype, length) in arrays.items():
            if fname not in fields:
                continue
            value = fields[fname]
            if ftype == "char":
                if isinstance(value, str):
                    value = value.encode("utf-8")
                if not isinstance(value, (bytes, bytearray)) or len(value) > length:
                    raise ValueError(f"{cls.msgname}.{fname} must be text of at most {length} bytes, got {value!r}")
                fields[fname] = bytes(value)
            else:
                value = list(value)
                if len(value) != length:
                    raise ValueError(f"{cls.msgname}.{fname} needs {length} values, got {len(value)}")
                fields[fname] = value
        return cls(**fields)

    def encode(self, msg: MAVLink_message) -> bytes:
        """MAVLink 2 frame of ``msg`` with this codec's sysid/compid and next sequence number."""
        mav = self.mav
        try:
            buf = msg.pack(mav)
        except struct.error as exc:
            raise ValueError(f"cannot encode {msg.get_type()}: a field is out of its type's range ({exc})") from None
        mav.seq = (mav.seq + 1) & 0xFF
        c = self.counters
        c.frames_sent += 1
        c.bytes_sent += len(buf)
        return buf

    def pack(self, name: str, **fields: Any) -> bytes:
        """``encode(build(name, **fields))``."""
        return self.encode(self.build(name, **fields))

    # ------------------------------------------------------------------ parsing
    @property
    def pending_bytes(self) -> int:
        """Bytes buffered while waiting for the rest of a frame."""
        return self.mav.buf_len()

    def feed(self, data: bytes, *, datagram: bool = False) -> list[MAVLink_message]:
        """Parse a chunk of the byte stream (any split, garbage allowed); decoded messages in order.

        ``datagram=True`` declares that no frame continues after ``data`` (UDP: MAVLink
        frames never span datagrams), so an incomplete candidate left at the end is
        garbage: it is rescanned at once instead of waiting for more bytes.
        """
        if not self._signing:  # whole frames parse alike as a datagram or as a piece of a stream
            fast = self._whole_frames(data)
            if fast is not None:
                return fast
        out = self._feed(data, datagram)
        while datagram and self.mav.buf_len() > 0:
            mav = self.mav
            self.counters.garbage_bytes += 1  # the start marker of a frame that cannot complete
            del mav.buf[: mav.buf_index + 1]
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            out += self._feed(b"", True)
        return out

    def _whole_frames(self, data: bytes) -> Optional[list[MAVLink_message]]:
        """A chunk of back-to-back unsigned MAVLink 2 frames of known ids with good CRCs (nothing buffered
        before it), decoded without the byte-wise parser; None (nothing changed) for anything else, which
        :meth:`_feed` then takes.

        Each frame is cut at its length byte (header 10 + payload ``len`` + CRC 2; incompat_flags 0: no
        signature) and decoded by pymavlink's ``MAVLink.decode`` (CRC with CRC_EXTRA, payload, fields): the
        same messages the parser gives, without its per-call buffer bookkeeping."""
        mav = self.mav
        if mav.buf_len() > 0:
            return None
        n = len(data)
        i = 0
        out = []
        decode = mav.decode
        try:
            while i < n:
                if data[i] != _STX_V2 or n - i < 12 or data[i + 2] != 0:
                    return None
                end = i + 12 + data[i + 1]
                if end > n:
                    return None
                m = decode(bytearray(data[i:end]))
                if type(m) is mavlink.MAVLink_unknown:
                    return None
                out.append(m)
                i = end
        except mavlink.MAVError:
            return None
        c = self.counters
        c.bytes_received += n
        c.frames_received += len(out)
        for m in out:
            h = m._header
            self._track(h.srcSystem, h.srcComponent, h.seq)
        return out

    def _feed(self, data: bytes, final: bool) -> list[MAVLink_message]:
        mav = self.mav
        c = self.counters
        c.bytes_received += len(data)
        out: list[MAVLink_message] = []
        signing = self._signing
        sig = mav.signing
        saved = dict(sig.stream_timestamps) if signing else None
        badsig0, reject0 = sig.badsig_count, sig.reject_count
        m = mav.parse_char(data)
        while m is not None:
            if isinstance(m, mavlink.MAVLink_bad_data):
                raw = m.data
                if raw[0] != _STX_V2 and raw[0] != _STX_V1:
                    c.garbage_bytes += len(raw)
                elif signing and sig.badsig_count != badsig0:
                    c.bad_signature += 1
                    _count_sysid(self.bad_signature_by_system, raw)
                    sig.stream_timestamps = saved  # undo pymavlink's pre-verification update
                elif signing and sig.reject_count != reject0:
                    c.unsigned_rejected += 1
                    _count_sysid(self.unsigned_by_system, raw)
                else:
                    if raw[0] == _STX_V2 and (raw[2] & ~mavlink.MAVLINK_IFLAG_SIGNED):
                        c.parse_errors += 1
                    elif "CRC" in m.reason:
                        c.bad_crc += 1
                    else:
                        c.parse_errors += 1
                    self._rewind(raw)
                badsig0, reject0 = sig.badsig_count, sig.reject_count
            elif isinstance(m, mavlink.MAVLink_unknown):
                raw = m.data
                if mav.buf_len() == 0 and not final:
                    # accept only when the next byte is known: put it back and wait for more data
                    mav.buf = bytearray(raw)
                    mav.buf_index = 0
                    break
                if mav.buf_len() > 0 and mav.buf[mav.buf_index] not in _STX:
                    # no CRC to check: a real frame is followed by a start marker (or the end)
                    c.parse_errors += 1
                    self._rewind(raw)
                elif signing and not (raw[0] == _STX_V2 and raw[2] & mavlink.MAVLINK_IFLAG_SIGNED):
                    c.unsigned_rejected += 1  # cannot verify it: at least refuse it if unsigned
                    _count_sysid(self.unsigned_by_system, raw)
                else:
                    c.unknown_msgid += 1
                    if raw[0] == _STX_V2:
                        h = mav.mav20_unpacker.unpack_from(raw)
                        self._track(h[5], h[6], h[4], verified=False)
                    else:
                        h = mav.mav10_unpacker.unpack_from(raw)
                        self._track(h[3], h[4], h[2], verified=False)
                    if self.deliver_unknown and not signing:  # unverifiable: never delivered when signing
                        out.append(m)
            else:
                c.frames_received += 1
                self._track(m.get_srcSystem(), m.get_srcComponent(), m.get_seq())
                out.append(m)
            if signing:
                saved = dict(sig.stream_timestamps)
            m = mav.parse_char(b"")
        if mav.buf_index > _COMPACT_AT:
            del mav.buf[: mav.buf_index]
            mav.buf_index = 0
        return out

    def _rewind(self, raw: bytearray) -> None:
        """Rescan a rejected candidate from the byte after its start marker, before the rest."""
        mav = self.mav
        c = self.counters
        c.garbage_bytes += 1  # the false start marker itself
        mav.buf = bytearray(raw[1:]) + mav.buf[mav.buf_index :]
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2

    def _track(self, sysid: int, compid: int, seq: int, verified: bool = True) -> None:
        """Sequence accounting per sender.  An unverified frame (unknown id: no CRC to check, so its sender and
        sequence bytes may be damaged) only moves a known sender's sequence on when it is exactly the next one;
        it never counts a loss or a reordering (one corrupt copy would otherwise report up to 255 lost frames)."""
        key = (sysid, compid)
        s = self.senders.get(key)
        if s is None:
            if verified:
                self.senders[key] = _Sender(seq)
            return
        d = (seq - s.last_seq) & 0xFF
        if not verified:
            if d == 1:
                s.frames += 1
                s.last_seq = seq
            return
        s.frames += 1
        if d == 1:
            s.last_seq = seq
        elif d == 0 or d > 256 - REORDER_WINDOW:
            s.out_of_order += 1
            self.counters.out_of_order += 1
        else:
            s.dropped += d - 1
            self.counters.dropped += d - 1
            s.last_seq = seq

    def dropped_by_sender(self) -> dict[tuple[int, int], int]:
        """Frames lost per sender ``(sysid, compid)`` according to its sequence numbers."""
        return {k: s.dropped for k, s in self.senders.items()}
