"""Frames for the link fuzz test (tests/e2e/test_fuzz.py): an encoder, generators and a reference scanner.

Independent of nrd's codec on purpose: the CRC (CRC-16/MCRF4XX, MAVLink's X.25) and the framing are written
here from the MAVLink 2 / 1 wire format; only the dialect tables (message id -> name, CRC_EXTRA, payload size,
field order) come from pymavlink's generated ``common`` module, as they are the MAVLink definition itself.

:func:`scan` is the oracle: what a receiver that follows the rules nrd's ``MavCodec`` documents
(nrd/link/codec.py, datagram mode) must make of one UDP datagram:

* a byte that is not a start marker (0xFD v2, 0xFE v1) is garbage;
* at a start marker the candidate's length comes from its header (v2: +13 when the signed flag is set); a
  candidate running past the end of the datagram is incomplete: its start marker is garbage and the scan goes
  on from the next byte;
* v2 incompat flags other than "signed" -> parse error; a known id whose CRC (with CRC_EXTRA) fails -> bad CRC;
  either way the start marker is garbage and the scan goes on from the byte after it;
* an unknown id (no CRC_EXTRA, CRC not checkable) is accepted when the datagram ends right after it or a start
  marker follows, else it is a parse error like above;
* a known id with a good CRC is a frame.
"""

from __future__ import annotations

import random
import struct
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as _dialect

STX_V2 = 0xFD
STX_V1 = 0xFE
STX = (STX_V2, STX_V1)
SIGNED = 0x01
SIGNATURE_LEN = 13

#: message id -> pymavlink class (name, crc_extra, unpacker, ordered field names)
DIALECT = dict(_dialect.mavlink_map)
BY_NAME = {cls.msgname: cls for cls in DIALECT.values()}


def crc_x25(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX as MAVLink defines it (X.25 accumulate, init 0xFFFF, no final xor)."""
    for b in data:
        tmp = (b ^ crc) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def payload_size(msgid: int) -> int:
    return DIALECT[msgid].unpacker.size


def encode_v2(msgid: int, payload: bytes, *, seq: int, sysid: int, compid: int) -> bytes:
    """An unsigned MAVLink 2 frame (payload as given: a shorter one is a truncated payload, legal in v2)."""
    if not 0 < len(payload) <= 255:
        raise ValueError("payload length must be 1..255")
    header = struct.pack("<BBBBBBBHB", STX_V2, len(payload), 0, 0, seq & 0xFF, sysid, compid, msgid & 0xFFFF,
                         msgid >> 16)
    body = header[1:] + payload
    crc = crc_x25(body + bytes([DIALECT[msgid].crc_extra])) if msgid in DIALECT else crc_x25(body)
    return header + payload + struct.pack("<H", crc)


def pack_fields(name: str, **fields) -> bytes:
    """Wire payload of message ``name`` (all fields, MAVLink wire order), trailing zeros trimmed (v2 rule)."""
    cls = BY_NAME[name]
    values = []
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    for fname in cls.ordered_fieldnames:
        v = fields.get(fname, 0)
        n = lengths[fname]
        if n and isinstance(v, (bytes, str)):
            values.append(v.encode() if isinstance(v, str) else v)
        elif n:
            v = list(v) if v != 0 else [0] * n
            values.extend(v)
        else:
            values.append(v)
    raw = cls.unpacker.pack(*values)
    trimmed = raw.rstrip(b"\0")
    return trimmed or raw[:1]


def decode_fields(msgid: int, payload: bytes) -> dict:
    """Scalar fields of a payload (zero-padded to its size), by name; arrays are left out."""
    cls = DIALECT[msgid]
    size = cls.unpacker.size
    raw = (bytes(payload) + bytes(size))[:size]
    if any(n for n in cls.array_lengths):
        return {}
    return dict(zip(cls.ordered_fieldnames, cls.unpacker.unpack(raw)))


@dataclass
class Frame:
    sysid: int
    compid: int
    msgid: int
    seq: int
    nbytes: int
    payload: bytes

    @property
    def name(self) -> str:
        cls = DIALECT.get(self.msgid)
        return cls.msgname if cls is not None else f"UNKNOWN_{self.msgid}"


@dataclass
class Scan:
    """What one datagram (or many, summed) must yield."""

    frames: list = field(default_factory=list)  #: known ids, good CRC
    unknown: list = field(default_factory=list)  #: unknown ids accepted
    bad_crc: int = 0
    parse_errors: int = 0
    garbage_bytes: int = 0
    nbytes: int = 0

    def add(self, other: "Scan") -> None:
        self.frames += other.frames
        self.unknown += other.unknown
        self.bad_crc += other.bad_crc
        self.parse_errors += other.parse_errors
        self.garbage_bytes += other.garbage_bytes
        self.nbytes += other.nbytes

    @property
    def accepted_bytes(self) -> int:
        return sum(f.nbytes for f in self.frames) + sum(f.nbytes for f in self.unknown)


def scan(d: bytes) -> Scan:
    """The reference reading of one datagram (module docstring)."""
    out = Scan(nbytes=len(d))
    n = len(d)
    pos = 0
    while pos < n:
        b = d[pos]
        if b not in STX:
            out.garbage_bytes += 1
            pos += 1
            continue
        if n - pos < 3:
            out.garbage_bytes += 1
            pos += 1
            continue
        length = d[pos + 1]
        if b == STX_V2:
            inc = d[pos + 2]
            sig = SIGNATURE_LEN if inc & SIGNED else 0
            total = 12 + length + sig
        else:
            inc, sig = 0, 0
            total = 8 + length
        if n - pos < total:
            out.garbage_bytes += 1
            pos += 1
            continue
        frame = d[pos:pos + total]
        if b == STX_V2 and inc & ~SIGNED:
            out.parse_errors += 1
            out.garbage_bytes += 1
            pos += 1
            continue
        if b == STX_V2:
            seq, sysid, compid = frame[4], frame[5], frame[6]
            msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
            payload = frame[10:10 + length]
        else:
            seq, sysid, compid, msgid = frame[2], frame[3], frame[4], frame[5]
            payload = frame[6:6 + length]
        cls = DIALECT.get(msgid)
        if cls is None:
            after = pos + total
            if after == n or d[after] in STX:
                out.unknown.append(Frame(sysid, compid, msgid, seq, total, bytes(payload)))
                pos = after
            else:
                out.parse_errors += 1
                out.garbage_bytes += 1
                pos += 1
            continue
        crc_at = total - 2 - sig
        crc = frame[crc_at] | (frame[crc_at + 1] << 8)
        if crc != crc_x25(bytes(frame[1:crc_at]) + bytes([cls.crc_extra])):
            out.bad_crc += 1
            out.garbage_bytes += 1
            pos += 1
            continue
        out.frames.append(Frame(sysid, compid, msgid, seq, total, bytes(payload)))
        pos += total
    return out


# ----------------------------------------------------------------------------------------------- generators

#: messages nrd's state cache or session act on (from their target): the fuzz aims at these half of the time
INTERESTING = ("HEARTBEAT", "ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "EXTENDED_SYS_STATE",
               "SYS_STATUS", "BATTERY_STATUS", "RC_CHANNELS", "STATUSTEXT", "COMMAND_LONG", "COMMAND_ACK",
               "TIMESYNC")


def foreign_ids(rng: random.Random) -> tuple[int, int]:
    """A sender that is not the autopilot 1/1: mostly other systems, sometimes another component of system 1
    (including the companion's own 1/191), sometimes system 0."""
    r = rng.random()
    if r < 0.15:
        return 1, rng.choice([0, 2, 100, 154, 190, 191, 250, rng.randrange(2, 256)])
    if r < 0.2:
        return 0, rng.randrange(256)
    return rng.randrange(2, 256), rng.randrange(256)


class Generator:
    """Seeded fuzz datagrams of four categories, every one checked against :func:`scan`.  One generator per
    category keeps each category's sequence fixed whatever the interleaving."""

    def __init__(self, seed: int, real_frames: list[bytes], seq: dict | None = None):
        self.rng = random.Random(seed)
        self.real = [f for f in real_frames if f]
        #: next sequence number per sender; share one between generators so a sender counts up across them
        self.seq: dict[tuple[int, int], int] = {} if seq is None else seq
        self.ids = sorted(DIALECT)

    def _seq(self, src) -> int:
        s = self.seq.get(src, (src[0] * 31 + src[1] * 7) & 0xFF)  # no rng here: encoding order must not change it
        self.seq[src] = (s + 1) & 0xFF
        return s

    def _junk(self, lo: int = 1, hi: int = 280) -> bytes:
        rng = self.rng
        n = rng.randint(lo, hi)
        b = bytearray(rng.getrandbits(8) for _ in range(n))
        for _ in range(rng.randint(0, 6)):  # extra start markers: false frame starts that must resynchronise
            b[rng.randrange(n)] = rng.choice(STX)
        return bytes(b)

    def _no_known_frame(self, make) -> bytes:
        """A datagram of ``make()`` that yields no known-id frame (junk must never deliver a message)."""
        for _ in range(100):
            d = make()
            if not scan(d).frames:
                return d
        raise RuntimeError("could not make a frame-free datagram")

    # (a) random bytes
    def random_bytes(self) -> bytes:
        return self._no_known_frame(self._junk)

    # (c) mutated copies of the autopilot's real frames
    def _mutate(self) -> bytes:
        rng = self.rng
        parts = []
        for _ in range(rng.choice((1, 1, 1, 2, 3))):
            f = bytearray(rng.choice(self.real))
            kind = rng.randrange(5)
            if kind == 0:  # bit flips anywhere
                for _ in range(rng.randint(1, 3)):
                    i = rng.randrange(len(f))
                    f[i] ^= 1 << rng.randrange(8)
            elif kind == 1:  # truncation
                f = f[:rng.randrange(1, len(f))]
            elif kind == 2:  # length byte corrupted
                f[1] = (f[1] + rng.randint(1, 255)) & 0xFF
            elif kind == 3:  # wrong CRC
                i = len(f) - rng.choice((1, 2))
                f[i] ^= rng.randint(1, 255)
            else:  # header field corrupted: incompat flags, message id
                i = rng.choice((2, 7, 8, 9))
                f[i] ^= rng.randint(1, 255)
            parts.append(bytes(f))
            if rng.random() < 0.3:
                parts.append(self._junk(1, 40))
        return b"".join(parts)

    def mutated(self) -> bytes:
        return self._no_known_frame(self._mutate)

    # (b) valid frames with random ids and random field bytes, from foreign senders
    def _random_frame(self) -> tuple:
        rng = self.rng
        if rng.random() < 0.5:
            msgid = BY_NAME[rng.choice(INTERESTING)].id
        else:
            msgid = rng.choice(self.ids)
        size = payload_size(msgid)
        n = rng.randint(1, size) if rng.random() < 0.3 else size  # v2 may trim trailing zeros: any length >= 1
        payload = bytes(rng.getrandbits(8) for _ in range(n))
        return (msgid, payload) + foreign_ids(rng)

    def foreign(self) -> list:
        """Parts of a datagram (:meth:`finish` encodes it): 1..3 valid foreign frames, sometimes with junk."""
        rng = self.rng
        parts = [self._random_frame() for _ in range(rng.choice((1, 1, 2, 3)))]
        if rng.random() < 0.25:  # junk before, between or after valid frames
            parts.insert(rng.randrange(len(parts) + 1), self._junk(1, 60))
        return parts

    def finish(self, parts) -> bytes:
        """Encode a datagram's parts now, each sender's sequence numbers counting up in the order sent."""
        if isinstance(parts, (bytes, bytearray)):
            return bytes(parts)
        out = []
        for p in parts:
            if isinstance(p, (bytes, bytearray)):
                out.append(bytes(p))
            else:
                msgid, payload, sysid, compid = p
                out.append(encode_v2(msgid, payload, seq=self._seq((sysid, compid)), sysid=sysid, compid=compid))
        return b"".join(out)

    # (d) spoof attempts from other systems
    def spoof(self) -> list:
        """Parts of a datagram (:meth:`finish` encodes it): one spoofed message from another system."""
        rng = self.rng
        src = foreign_ids(rng)
        k = rng.randrange(9)
        if k == 0:  # a PX4 quadrotor HEARTBEAT, armed in AUTO.LOITER (main 4, sub 3), ACTIVE
            p = pack_fields("HEARTBEAT", custom_mode=(4 << 16) | (3 << 24), type=2, autopilot=12,
                            base_mode=128 | 1 | 4 | 8 | 16, system_status=4, mavlink_version=3)
            name = "HEARTBEAT"
        elif k == 1:  # ODOMETRY far away, moving fast, with a fresh-looking stamp
            p = pack_fields("ODOMETRY", time_usec=rng.randrange(1, 2**40), x=50.0 + rng.random(), y=-40.0,
                            z=-20.0, q=[1.0, 0.0, 0.0, 0.0], vx=5.0, vy=5.0, vz=-3.0, rollspeed=0.0,
                            pitchspeed=0.0, yawspeed=0.0, frame_id=1, child_frame_id=12,
                            pose_covariance=[float("nan")] * 21, velocity_covariance=[float("nan")] * 21,
                            estimator_type=6, quality=100)
            name = "ODOMETRY"
        elif k == 2:  # COMMAND_LONG to the companion (1/191): force disarm, land, mode change
            cmd, params = rng.choice([(400, (0.0, 21196.0)), (21, ()), (176, (1.0, 4.0, 3.0)), (20, ())])
            params = tuple(params) + (0.0,) * (7 - len(params))
            p = pack_fields("COMMAND_LONG", target_system=1, target_component=191, command=cmd,
                            confirmation=0, **{f"param{i + 1}": v for i, v in enumerate(params)})
            name = "COMMAND_LONG"
        elif k == 3:  # landed and disarmed-looking state
            p = pack_fields("EXTENDED_SYS_STATE", vtol_state=0, landed_state=1)
            name = "EXTENDED_SYS_STATE"
        elif k == 4:  # battery nearly empty
            p = pack_fields("SYS_STATUS", voltage_battery=13000, current_battery=100, battery_remaining=3)
            name = "SYS_STATUS"
        elif k == 5:  # RC offboard switch off (channel 5 low)
            p = pack_fields("RC_CHANNELS", time_boot_ms=1000, chancount=8, chan1_raw=1500, chan2_raw=1500,
                            chan3_raw=1500, chan4_raw=1500, chan5_raw=1000, chan6_raw=1500, chan7_raw=1500,
                            chan8_raw=1500, rssi=255)
            name = "RC_CHANNELS"
        elif k == 6:  # an ACK for the commands nrd sends (arm, mode, land), addressed to nrd
            p = pack_fields("COMMAND_ACK", command=rng.choice((400, 176, 21, 511)), result=rng.choice((0, 4)),
                            target_system=1, target_component=191)
            name = "COMMAND_ACK"
        elif k == 7:  # LOCAL_POSITION_NED far away (the fallback pose)
            p = pack_fields("LOCAL_POSITION_NED", time_boot_ms=rng.randrange(1, 2**31), x=-30.0, y=30.0, z=-10.0,
                            vx=1.0, vy=1.0, vz=1.0)
            name = "LOCAL_POSITION_NED"
        else:  # a TIMESYNC request/answer
            p = pack_fields("TIMESYNC", tc1=rng.randrange(1, 2**62), ts1=rng.randrange(1, 2**62),
                            target_system=1, target_component=191)
            name = "TIMESYNC"
        return [(BY_NAME[name].id, p, src[0], src[1])]


def sequence_gaps(frames, window: int = 32) -> tuple[int, int]:
    """(dropped, out_of_order) of frames in arrival order, per sender, by MAVLink sequence numbers: with
    ``d = (seq - last) mod 256``, d == 1 in order, d == 0 or d > 256 - window a duplicate or late frame,
    otherwise d - 1 frames missing (the rule nrd's codec documents)."""
    last: dict[tuple[int, int], int] = {}
    dropped = late = 0
    for f in frames:
        key = (f.sysid, f.compid)
        if key not in last:
            last[key] = f.seq
            continue
        d = (f.seq - last[key]) & 0xFF
        if d == 1:
            last[key] = f.seq
        elif d == 0 or d > 256 - window:
            late += 1
        else:
            dropped += d - 1
            last[key] = f.seq
    return dropped, late
