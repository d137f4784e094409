"""MavCodec: wire format against an independent MAVLink 2 framing, round trips, chunking,
garbage, corruption, sequence gaps, signing, and the PX4 SITL recordings."""

from __future__ import annotations

import hashlib
import math
import statistics
import struct
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.link import codec as codec_mod
from nrd.link.codec import MavCodec, mavlink, message_class, signing_timestamp_from_unix

NAN = float("nan")

# ---------------------------------------------------------------- independent MAVLink 2 framing
# From the MAVLink 2 serialization spec: CRC-16/MCRF4XX (reflected 0x1021, init 0xFFFF),
# fields sorted by type size (stable), extensions appended, trailing zero bytes of the
# payload truncated, CRC_EXTRA from the message's name and base fields.

_SIZE = {"char": 1, "uint8_t": 1, "int8_t": 1, "uint16_t": 2, "int16_t": 2, "uint32_t": 4, "int32_t": 4,
         "float": 4, "uint64_t": 8, "int64_t": 8, "double": 8}
_FMT = {"char": "s", "uint8_t": "B", "int8_t": "b", "uint16_t": "H", "int16_t": "h", "uint32_t": "I",
        "int32_t": "i", "float": "f", "uint64_t": "Q", "int64_t": "q", "double": "d"}


def x25(data: bytes, crc: int = 0xFFFF) -> int:
    for b in data:
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def _fields(cls):
    """[(name, type, array_len, is_extension)] in declaration order (extensions have defaults)."""
    import inspect

    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    ext = {p.name for p in params if p.default is not inspect.Parameter.empty}
    arr = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    return [(n, t, arr[n], n in ext) for n, t in zip(cls.fieldnames, cls.fieldtypes)]


def _wire_order(cls):
    f = _fields(cls)
    base = [x for x in f if not x[3]]
    base.sort(key=lambda x: -_SIZE[x[1]])  # Python's sort is stable, as the spec requires
    return base + [x for x in f if x[3]]


def crc_extra_of(cls) -> int:
    crc = x25((cls.msgname + " ").encode())
    for name, typ, alen, ext in _wire_order(cls):
        if ext:
            continue
        crc = x25((typ + " ").encode(), crc)
        crc = x25((name + " ").encode(), crc)
        if alen:
            crc = x25(bytes([alen]), crc)
    return (crc & 0xFF) ^ (crc >> 8)


def independent_frame(cls, values: dict, seq: int, sysid: int, compid: int) -> bytes:
    payload = b""
    for name, typ, alen, _ in _wire_order(cls):
        v = values[name]
        if typ == "char":
            payload += struct.pack(f"<{alen or 1}s", v if isinstance(v, bytes) else v.encode())
        elif alen:
            payload += struct.pack(f"<{alen}{_FMT[typ]}", *v)
        else:
            payload += struct.pack("<" + _FMT[typ], v)
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:
        n -= 1
    payload = payload[:n]
    msgid = cls.id
    header = bytes([0xFD, n, 0, 0, seq, sysid, compid, msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16])
    crc = x25(header[1:] + payload + bytes([crc_extra_of(cls)]))
    return header + payload + struct.pack("<H", crc)


# ---------------------------------------------------------------- the messages nrd uses
F32 = 0.1234567  # not exactly representable: float32 rounding is part of the round trip
MESSAGES = {
    "HEARTBEAT": dict(type=18, autopilot=8, base_mode=129, custom_mode=0x06040000, system_status=4, mavlink_version=3),
    "SET_ATTITUDE_TARGET": dict(time_boot_ms=4294967295, target_system=1, target_component=1, type_mask=128,
                                q=[0.5, -0.5, 0.5, -0.5], body_roll_rate=-1.25, body_pitch_rate=F32,
                                body_yaw_rate=3.5e-3, thrust=0.4901),
    "SET_POSITION_TARGET_LOCAL_NED": dict(time_boot_ms=123456, target_system=1, target_component=1, coordinate_frame=1,
                                          type_mask=0x0DF8, x=1.5, y=-2.25, z=-2.0, vx=NAN, vy=NAN, vz=NAN,
                                          afx=NAN, afy=NAN, afz=NAN, yaw=math.pi, yaw_rate=0.0),
    "COMMAND_LONG": dict(target_system=1, target_component=1, command=400, confirmation=0, param1=1.0, param2=21196.0,
                         param3=0.0, param4=NAN, param5=-1e30, param6=1e-30, param7=7.0),
    "COMMAND_ACK": dict(command=176, result=4, progress=255, result_param2=-2147483648, target_system=255, target_component=190),
    "TIMESYNC": dict(tc1=-(2**63), ts1=2**63 - 1),
    "ODOMETRY": dict(time_usec=2**64 - 1, frame_id=1, child_frame_id=12, x=1.0, y=2.0, z=-3.0, q=[1.0, 0.0, 0.0, 0.0],
                     vx=0.5, vy=-0.5, vz=F32, rollspeed=0.01, pitchspeed=-0.02, yawspeed=0.03,
                     pose_covariance=[NAN] + [float(i) for i in range(1, 21)],
                     velocity_covariance=[float(-i) for i in range(21)], reset_counter=7, estimator_type=6, quality=-1),
    "LOCAL_POSITION_NED": dict(time_boot_ms=42, x=0.25, y=-0.75, z=-2.0, vx=F32, vy=0.0, vz=-0.01),
    "ATTITUDE_QUATERNION": dict(time_boot_ms=8, q1=0.9238795, q2=0.0, q3=0.3826834, q4=0.0, rollspeed=0.5,
                                pitchspeed=-0.5, yawspeed=1e-6, repr_offset_q=[1.0, 0.0, 0.0, 0.5]),
    "EXTENDED_SYS_STATE": dict(vtol_state=0, landed_state=2),
    "SYS_STATUS": dict(onboard_control_sensors_present=0xFFFFFFFF, onboard_control_sensors_enabled=0x1234,
                       onboard_control_sensors_health=0, load=1000, voltage_battery=16800, current_battery=-1,
                       battery_remaining=-1, drop_rate_comm=10000, errors_comm=65535, errors_count1=1, errors_count2=2,
                       errors_count3=3, errors_count4=4, onboard_control_sensors_present_extended=1,
                       onboard_control_sensors_enabled_extended=1, onboard_control_sensors_health_extended=1),
    "BATTERY_STATUS": dict(id=0, battery_function=1, type=1, temperature=32767, voltages=[4200, 4190, 4180, 4170] + [65535] * 6,
                           current_battery=-32768, current_consumed=-1, energy_consumed=123456, battery_remaining=-1,
                           time_remaining=3600, charge_state=1, voltages_ext=[0, 0, 0, 1], mode=0, fault_bitmask=0x80000000),
    "RC_CHANNELS": dict(time_boot_ms=1000, chancount=18, **{f"chan{i}_raw": 1000 + i for i in range(1, 19)}, rssi=255),
    "STATUSTEXT": dict(severity=2, text=b"Arming denied: Resolve system health failures firs", id=65535, chunk_seq=0),
}


def _f32(v):
    return float(np.float32(v))


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return a == b


def _text(raw: bytes) -> str:
    """pymavlink 2.4.50 decodes char[] fields: up to the first NUL, ASCII with replacement."""
    return raw.split(b"\0", 1)[0].decode("ascii", errors="replace")


def _expected(values: dict) -> dict:
    out = {}
    for k, v in values.items():
        if isinstance(v, bytes):
            out[k] = _text(v)
        elif isinstance(v, float):
            out[k] = _f32(v)
        elif isinstance(v, list):
            out[k] = [(_f32(x) if isinstance(x, float) else x) for x in v]
        else:
            out[k] = v
    return out


def _check_fields(msg, expected: dict):
    for k, v in expected.items():
        got = getattr(msg, k)
        if isinstance(v, list):
            assert len(got) == len(v), k
            assert all(_same(x, y) for x, y in zip(got, v)), (k, got, v)
        else:
            assert _same(got, v), (k, got, v)


def test_crc_extra_matches_independent_derivation():
    for name in MESSAGES:
        cls = message_class(name)
        assert cls.crc_extra == crc_extra_of(cls), name


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_encode_matches_independent_framing(name):
    tx = MavCodec(255, 190)
    tx.mav.seq = 250  # the frames below cross the 255 -> 0 wrap
    cls = message_class(name)
    for k in range(10):
        frame = tx.pack(name, **MESSAGES[name])
        assert frame == independent_frame(cls, MESSAGES[name], (250 + k) % 256, 255, 190)
    assert tx.seq == 4 and tx.counters.frames_sent == 10


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_round_trip_every_field(name):
    tx, rx = MavCodec(1, 1), MavCodec(255, 190)
    frames = [tx.pack(name, **MESSAGES[name]) for _ in range(3)]
    msgs = rx.feed(b"".join(frames))
    assert len(msgs) == 3
    for i, m in enumerate(msgs):
        assert m.get_type() == name
        assert (m.get_srcSystem(), m.get_srcComponent(), m.get_seq()) == (1, 1, i)
        _check_fields(m, _expected(MESSAGES[name]))
    assert rx.counters.frames_received == 3 and rx.counters.bytes_received == sum(map(len, frames))
    assert rx.counters.dropped == rx.counters.bad_crc == rx.counters.garbage_bytes == 0


def test_set_message_interval_is_command_long_511():
    tx, rx = MavCodec(255, 190), MavCodec(1, 1)
    frame = tx.pack("COMMAND_LONG", target_system=1, target_component=1, command=mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    confirmation=0, param1=331, param2=10000, param3=0, param4=0, param5=0, param6=0, param7=0)
    (m,) = rx.feed(frame)
    assert mavlink.MAV_CMD_SET_MESSAGE_INTERVAL == 511
    assert (m.command, m.param1, m.param2) == (511, 331.0, 10000.0)


def test_current_mode_if_the_dialect_has_it():
    if "MAVLink_current_mode_message" not in dir(mavlink):
        pytest.skip("pymavlink's common dialect has no CURRENT_MODE (436); it is decoded as an unknown id")
    tx, rx = MavCodec(1, 1), MavCodec(255, 190)
    (m,) = rx.feed(tx.pack("CURRENT_MODE", standard_mode=5, custom_mode=0x05040000, intended_custom_mode=0x00060000))
    assert (m.standard_mode, m.custom_mode, m.intended_custom_mode) == (5, 0x05040000, 0x00060000)


def test_set_attitude_target_thrust_body_extension():
    """thrust_body is a MAVLink 2 extension; frames carrying it (newer senders) must decode.

    If the dialect lacks the field, the extension bytes are ignored (the CRC_EXTRA
    covers only base fields), which is what PX4 does with it in the rate branch anyway.
    """
    cls = message_class("SET_ATTITUDE_TARGET")
    rx = MavCodec(1, 1)
    base = MESSAGES["SET_ATTITUDE_TARGET"]
    if "thrust_body" in cls.fieldnames:  # pragma: no cover - depends on the pymavlink version
        tx = MavCodec(255, 190)
        (m,) = rx.feed(tx.pack("SET_ATTITUDE_TARGET", **base, thrust_body=[0.0, 0.0, -0.4901]))
        assert list(m.thrust_body) == [0.0, 0.0, _f32(-0.4901)]
        return
    frame = independent_frame(cls, base, 7, 255, 190)
    payload = frame[10:-2] + struct.pack("<3f", 0.0, 0.0, -0.4901)
    header = bytes([0xFD, len(payload)]) + frame[2:10]
    ext_frame = header + payload + struct.pack("<H", x25(header[1:] + payload + bytes([cls.crc_extra])))
    assert len(ext_frame) == 63  # PX4_MAVLINK.md: <= 63 bytes a frame
    (m,) = rx.feed(ext_frame)
    _check_fields(m, _expected(base))
    assert rx.counters.bad_crc == 0


# ---------------------------------------------------------------- random field values
def _value_strategy(typ: str, alen: int):
    ints = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
            "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint64_t": (0, 2**64 - 1),
            "int64_t": (-(2**63), 2**63 - 1)}
    if typ == "char":
        return st.binary(max_size=alen).map(lambda b: b.rstrip(b"\0"))
    if typ in ints:
        one = st.integers(*ints[typ])
    else:
        one = st.floats(width=32, allow_nan=True, allow_infinity=True)
    return st.lists(one, min_size=alen, max_size=alen) if alen else one


def _message_values(name):
    cls = message_class(name)
    return st.fixed_dictionaries({n: _value_strategy(t, a) for n, t, a, _ in _fields(cls)})


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(sorted(MESSAGES)).flatmap(lambda n: st.tuples(st.just(n), _message_values(n))))
def test_round_trip_random_values(case):
    name, values = case
    tx, rx = MavCodec(42, 191), MavCodec(1, 1)
    frame = tx.pack(name, **values)
    assert frame == independent_frame(message_class(name), values, 0, 42, 191)
    (m,) = rx.feed(frame)
    _check_fields(m, _expected(values))  # hypothesis floats(width=32) are exact float32 values


# ---------------------------------------------------------------- chunking and garbage
def _stream(n=40, sysid=1, compid=1, seq0=0):
    tx = MavCodec(sysid, compid)
    tx.mav.seq = seq0
    names = sorted(MESSAGES)
    frames = [tx.pack(names[i % len(names)], **MESSAGES[names[i % len(names)]]) for i in range(n)]
    return frames


FRAMES = _stream()
STREAM = b"".join(FRAMES)
NO_STX = st.binary(max_size=40).map(lambda b: bytes(x for x in b if x not in (0xFD, 0xFE)))


def _ids(msgs):
    return [(m.get_type(), m.get_seq(), bytes(m.get_msgbuf())) for m in msgs]


REFERENCE_IDS = _ids(MavCodec(9, 9).feed(STREAM))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, len(STREAM)), max_size=30))
def test_arbitrary_chunking(cuts):
    rx = MavCodec(255, 190)
    cuts = sorted(set(cuts))
    out = []
    prev = 0
    for c in cuts + [len(STREAM)]:
        out += rx.feed(STREAM[prev:c])
        prev = c
    assert _ids(out) == REFERENCE_IDS
    assert len(REFERENCE_IDS) == len(FRAMES)
    assert rx.pending_bytes == 0 and rx.counters.garbage_bytes == 0


@settings(max_examples=150, deadline=None)
@given(st.lists(NO_STX, min_size=len(FRAMES) + 1, max_size=len(FRAMES) + 1), st.integers(1, 64))
def test_garbage_between_frames_is_skipped_and_counted(garbage, chunk):
    data = b"".join(g + f for g, f in zip(garbage, FRAMES + [b""]))
    rx = MavCodec(255, 190)
    out = []
    for i in range(0, len(data), chunk):
        out += rx.feed(data[i : i + chunk])
    assert _ids(out) == REFERENCE_IDS
    assert rx.counters.garbage_bytes == sum(map(len, garbage))
    assert rx.counters.bytes_received == len(data)
    assert rx.counters.bad_crc == rx.counters.dropped == 0


FALSE_STARTS = [
    bytes([0xFD]),  # a lone start marker
    bytes([0xFD, 0x09, 0x00, 0x00, 0x00, 0x01, 0x01, 0x00, 0x00, 0x00]),  # looks like a HEARTBEAT header
    bytes([0xFD, 0xFF, 0x01, 0x00, 0x07, 0x01, 0x01, 0x52, 0x00, 0x00]),  # 255 bytes + signature announced
    bytes([0xFE, 0x1C, 0x00, 0x01, 0x01, 0x1E]),  # MAVLink 1 ATTITUDE header
    bytes([0xFD, 0x02, 0x80, 0x00]),  # invalid incompat flags
]


@pytest.mark.parametrize("false_start", FALSE_STARTS)
def test_false_start_markers_do_not_swallow_frames(false_start):
    """pymavlink alone would consume the announced length; the codec rescans it."""
    for pos in (0, 5, 20):
        data = b"".join(FRAMES[:pos]) + false_start + b"".join(FRAMES[pos:])
        rx = MavCodec(255, 190)
        out = []
        for i in range(0, len(data), 13):
            out += rx.feed(data[i : i + 13])
        assert _ids(out) == REFERENCE_IDS, (false_start.hex(), pos)
        assert rx.counters.garbage_bytes == len(false_start)
        assert rx.pending_bytes == 0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(max_size=30), min_size=len(FRAMES) + 1, max_size=len(FRAMES) + 1))
def test_byte_accounting_with_arbitrary_garbage(garbage):
    """bytes in = accepted frames + garbage + pending, whatever the garbage contains."""
    data = b"".join(g + f for g, f in zip(garbage, FRAMES + [b""]))
    rx = MavCodec(255, 190, deliver_unknown=True)
    out = []
    for i in range(0, len(data), 17):
        out += rx.feed(data[i : i + 17])
    c = rx.counters
    accepted = sum(len(m.get_msgbuf()) for m in out)
    assert c.bytes_received == len(data) == accepted + c.garbage_bytes + rx.pending_bytes
    # every real frame comes out unless garbage announced an unknown-id frame over it
    real = [x for x in _ids(out) if not x[0].startswith("UNKNOWN")]
    if c.unknown_msgid == 0 and rx.pending_bytes == 0:
        assert real == REFERENCE_IDS


def test_flipped_byte_is_bad_crc_and_not_delivered():
    tx = MavCodec(1, 1)
    a = tx.pack("HEARTBEAT", **MESSAGES["HEARTBEAT"])
    b = tx.pack("LOCAL_POSITION_NED", **MESSAGES["LOCAL_POSITION_NED"])
    c = tx.pack("HEARTBEAT", **MESSAGES["HEARTBEAT"])
    bad = bytearray(b)
    bad[14] ^= 0x10  # a payload byte (x); no start marker is created
    rx = MavCodec(255, 190)
    out = rx.feed(a + bytes(bad) + c)
    assert [m.get_type() for m in out] == ["HEARTBEAT", "HEARTBEAT"]
    assert rx.counters.bad_crc == 1
    assert rx.counters.garbage_bytes == len(b)
    assert rx.counters.dropped == 1  # seq 1 never arrived


def test_every_single_byte_corruption():
    """One corrupted byte: the frame is never delivered altered, its neighbours always are
    (also when the corruption plants a start marker that announces an unknown message id)."""
    tx = MavCodec(1, 1)
    a = tx.pack("HEARTBEAT", **MESSAGES["HEARTBEAT"])
    b = tx.pack("SET_ATTITUDE_TARGET", **MESSAGES["SET_ATTITUDE_TARGET"])
    c = tx.pack("EXTENDED_SYS_STATE", **MESSAGES["EXTENDED_SYS_STATE"])
    for pos in range(len(b)):
        # single-bit flips, all bits, and the masks that plant a start marker (0xFD / 0xFE) there
        masks = {1 << k for k in range(8)} | {0xFF, b[pos] ^ 0xFD, b[pos] ^ 0xFE}
        for mask in sorted(masks - {0}):
            bad = bytearray(b)
            bad[pos] ^= mask
            # as a datagram: a corrupted length cannot stall the frames behind it
            rx = MavCodec(255, 190)
            out = rx.feed(a + bytes(bad) + c, datagram=True)
            assert [m.get_type() for m in out] == ["HEARTBEAT", "EXTENDED_SYS_STATE"], (pos, mask)
            assert rx.pending_bytes == 0
            if 10 <= pos < len(b) - 2:  # payload: always a CRC failure
                assert rx.counters.bad_crc >= 1
            # as a stream: the frames behind it come out once the announced length has arrived
            rx = MavCodec(255, 190)
            out = rx.feed(a + bytes(bad) + c + a * 15)
            assert [m.get_type() for m in out][:2] == ["HEARTBEAT", "EXTENDED_SYS_STATE"], (pos, mask)
            assert len(out) == 17, (pos, mask)


def test_sequence_gaps_are_drops_with_wraparound():
    frames = _stream(n=700, seq0=200)  # seq 200..255, 0..255, 0..131
    removed = {3, 4, 5, 55, 56, 57, 300, 311, 699 - 1}
    rx = MavCodec(255, 190)
    out = rx.feed(b"".join(f for i, f in enumerate(frames) if i not in removed))
    assert len(out) == 700 - len(removed)
    assert rx.counters.dropped == len(removed)
    assert rx.dropped_by_sender() == {(1, 1): len(removed)}


FRAMES600 = _stream(n=600)


@settings(max_examples=100, deadline=None)
@given(st.sets(st.integers(1, 598), max_size=200))
def test_drops_equal_removed_frames(removed):
    frames = FRAMES600
    rx = MavCodec(255, 190)
    rx.feed(b"".join(f for i, f in enumerate(frames) if i not in removed))
    assert rx.counters.dropped == len(removed)  # runs are < 224 frames, so no ambiguity
    assert rx.counters.out_of_order == 0


def test_duplicates_and_late_frames_are_not_drops():
    frames = _stream(n=10)
    order = [0, 1, 2, 2, 3, 5, 4, 6, 7, 8, 9]
    rx = MavCodec(255, 190)
    rx.feed(b"".join(frames[i] for i in order))
    assert rx.counters.out_of_order == 2  # the duplicate 2 and the late 4
    assert rx.counters.dropped == 1  # 4 was missing when 5 arrived (not corrected afterwards)


def test_senders_are_tracked_separately():
    f1 = _stream(n=50, sysid=1, compid=1)
    f2 = _stream(n=50, sysid=1, compid=191, seq0=100)
    mixed = [f for pair in zip(f1, f2) for f in pair]
    del mixed[20]  # f1[10]
    rx = MavCodec(255, 190)
    rx.feed(b"".join(mixed))
    assert rx.dropped_by_sender() == {(1, 1): 1, (1, 191): 0}


def test_parser_buffer_stays_bounded():
    rx = MavCodec(255, 190)
    data = STREAM * 50
    peak = 0
    for i in range(0, len(data), 7):
        rx.feed(data[i : i + 7])
        peak = max(peak, len(rx.mav.buf))
    assert rx.counters.frames_received == 50 * len(FRAMES)
    assert peak < 4096 + 7 + 300


# ---------------------------------------------------------------- signing
KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def _signed_pair(**kw):
    tx = MavCodec(255, 190, signing_key=KEY, link_id=3, signing_timestamp=1000, **kw)
    rx = MavCodec(1, 1, signing_key=KEY, signing_timestamp=0)
    return tx, rx


def test_signed_frames_accepted_and_signature_is_spec_conform():
    tx, rx = _signed_pair()
    frame = tx.pack("HEARTBEAT", **MESSAGES["HEARTBEAT"])
    assert frame[2] & 0x01  # MAVLINK_IFLAG_SIGNED
    assert frame[-13] == 3  # link id
    assert int.from_bytes(frame[-12:-6], "little") == 1000  # 48-bit timestamp
    assert frame[-6:] == hashlib.sha256(KEY + frame[:-6]).digest()[:6]
    (m,) = rx.feed(frame)
    assert m.get_signed() and m.get_link_id() == 3
    assert tx.signing_timestamp == 1001


def test_unsigned_rejected_when_key_set():
    _, rx = _signed_pair()
    plain = MavCodec(255, 190).pack("HEARTBEAT", **MESSAGES["HEARTBEAT"])
    assert rx.feed(plain) == []
    assert rx.counters.unsigned_rejected == 1 and rx.counters.frames_received == 0


def test_wrong_key_and_replay_rejected():
    _, rx = _signed_pair()
    wrong = MavCodec(255, 190, signing_key=OTHER, signing_timestamp=5000).pack("HEARTBEAT", **MESSAGES["HEARTBEAT"])
    assert rx.feed(wrong) == []
    assert rx.counters.bad_signature == 1
    tx, _ = _signed_pair()
    good = tx.pack("HEARTBEAT", **MESSAGES["HEARTBEAT"])
    assert len(rx.feed(good)) == 1
    assert rx.feed(good) == []  # replay: timestamp not newer
    assert rx.counters.bad_signature == 2


def test_damaged_signature_does_not_lock_the_stream_out():
    tx, rx = _signed_pair()
    f1 = tx.pack("HEARTBEAT", **MESSAGES["HEARTBEAT"])
    f2 = tx.pack("HEARTBEAT", **MESSAGES["HEARTBEAT"])
    bad = bytearray(f1)
    bad[-7] = 0xFF  # top byte of the timestamp: CRC still valid, signature wrong
    assert rx.feed(bytes(bad)) == []
    assert rx.counters.bad_signature == 1 and rx.counters.bad_crc == 0
    assert len(rx.feed(f2)) == 1


def test_signed_frames_accepted_without_key():
    tx, _ = _signed_pair()
    rx = MavCodec(1, 1)
    (m,) = rx.feed(tx.pack("HEARTBEAT", **MESSAGES["HEARTBEAT"]))
    assert m.get_type() == "HEARTBEAT"


def test_signing_parameters_validated():
    with pytest.raises(ValueError, match="32 bytes"):
        MavCodec(1, 1, signing_key=b"short")
    with pytest.raises(ValueError, match="link_id"):
        MavCodec(1, 1, signing_key=KEY, link_id=256)
    with pytest.raises(ValueError, match="source_system"):
        MavCodec(256, 1)


def test_signing_timestamp_from_unix():
    assert signing_timestamp_from_unix(1420070400.0) == 0  # 2015-01-01T00:00:00Z
    assert signing_timestamp_from_unix(1420070401.5) == 150_000  # 10 us units
    assert signing_timestamp_from_unix(0.0) == 0


# ---------------------------------------------------------------- build errors and guards
def test_build_errors():
    c = MavCodec(1, 1)
    with pytest.raises(ValueError, match="not in pymavlink"):
        c.build("NO_SUCH_MESSAGE")
    with pytest.raises(ValueError, match="no field"):
        c.build("EXTENDED_SYS_STATE", vtol_state=0, landed_state=1, bogus=3)
    with pytest.raises(ValueError, match="missing"):
        c.build("EXTENDED_SYS_STATE", vtol_state=0)
    with pytest.raises(ValueError, match="needs 4 values"):
        c.build("SET_ATTITUDE_TARGET", **{**MESSAGES["SET_ATTITUDE_TARGET"], "q": [1, 0, 0]})
    with pytest.raises(ValueError, match="at most 50"):
        c.build("STATUSTEXT", severity=6, text="x" * 51)
    with pytest.raises(ValueError, match="out of its type's range"):
        c.pack("EXTENDED_SYS_STATE", vtol_state=0, landed_state=256)
    assert c.counters.frames_sent == 0 and c.seq == 0


def test_string_fields_accept_text():
    tx, rx = MavCodec(1, 1), MavCodec(255, 190)
    (m,) = rx.feed(tx.pack("STATUSTEXT", severity=6, text="Takeoff detected\t"))
    assert m.text == "Takeoff detected\t"


def test_refuses_mav_ignore_crc(monkeypatch):
    monkeypatch.setattr(mavlink, "MAVLINK_IGNORE_CRC", "1")
    with pytest.raises(RuntimeError, match="MAV_IGNORE_CRC"):
        MavCodec(1, 1)


# ---------------------------------------------------------------- cost
def test_encode_decode_cost(capsys):
    """Median cost per message (reported); the bound only catches pathologies (file I/O, pure-Python CRC)."""
    tx, rx = MavCodec(255, 190), MavCodec(1, 1)
    msg = tx.build("SET_ATTITUDE_TARGET", **MESSAGES["SET_ATTITUDE_TARGET"])
    odo = tx.build("ODOMETRY", **MESSAGES["ODOMETRY"])
    results = {}
    for label, m in (("SET_ATTITUDE_TARGET", msg), ("ODOMETRY", odo)):
        enc, dec = [], []
        for _ in range(3000):
            t0 = time.perf_counter_ns()
            frame = tx.encode(m)
            t1 = time.perf_counter_ns()
            rx.feed(frame)
            t2 = time.perf_counter_ns()
            enc.append(t1 - t0)
            dec.append(t2 - t1)
        results[label] = (statistics.median(enc) / 1e3, statistics.median(dec) / 1e3)
    with capsys.disabled():
        for label, (e, d) in results.items():
            print(f"\n[link codec] {label}: encode {e:.1f} us, decode {d:.1f} us (median, fastcrc={codec_mod.FAST_CRC})")
    assert rx.counters.frames_received == 6000 and rx.counters.dropped == 0
    for e, d in results.values():
        assert e < 200 and d < 300


# ---------------------------------------------------------------- PX4 SITL recordings
def _tlog_streams(stem):
    """(from PX4, sent by the companion) byte streams of a tlog, framed independently of the codec.

    The recordings are tests/data/px4_reference/tlogs/*.tlog.xz (tests/conformance/README.md);
    reference.tlog_bytes decompresses them (cached) and raises, naming the file, if one is missing.
    """
    from tests.conformance import reference as ref

    data = ref.tlog_bytes(stem)
    streams = {0: [], 1: []}
    i = 0
    while i < len(data):
        link = struct.unpack(">Q", data[i : i + 8])[0] & 3
        i += 8
        if data[i] == 0xFD:
            n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        else:
            n = 8 + data[i + 1]
        streams[link].append(data[i : i + n])
        i += n
    return streams[0], streams[1]


MISSING_FROM_COMMON = {8, 290, 291, 380, 410, 411, 436, 441, 514}


def _check_recording(stem):
    from_px4, sent = _tlog_streams(stem)
    rx = MavCodec(255, 190, deliver_unknown=True)
    blob = b"".join(from_px4)
    out = []
    for i in range(0, len(blob), 1000):
        out += rx.feed(blob[i : i + 1000])
    out += rx.feed(b"", datagram=True)  # end of data: a trailing unknown-id frame is accepted
    assert rx.pending_bytes == 0
    c = rx.counters
    assert c.frames_received + c.unknown_msgid == len(from_px4)
    assert c.bad_crc == c.parse_errors == c.garbage_bytes == c.dropped == c.out_of_order == 0
    unknown = {int.from_bytes(bytes(m.data[7:10]), "little") for m in out if m.get_type().startswith("UNKNOWN")}
    assert unknown <= MISSING_FROM_COMMON
    assert set(rx.senders) == {(1, 1)}
    rx2 = MavCodec(1, 1)
    msgs = rx2.feed(b"".join(sent))
    assert len(msgs) == len(sent) and rx2.counters.dropped == 0
    for m in msgs:
        if m.get_type() == "SET_ATTITUDE_TARGET":  # README: type_mask 128 (130 in scenario 9), q = (1,0,0,0), 1/1
            assert m.type_mask in (128, 130)
            assert (list(m.q), m.target_system, m.target_component) == ([1.0, 0.0, 0.0, 0.0], 1, 1)
    return len(from_px4)


def test_px4_recording_decodes_cleanly():
    assert _check_recording("s04_offboard_without_setpoints") > 3000


@pytest.mark.slow
def test_all_px4_recordings_decode_cleanly():
    from tests.conformance import reference as ref

    stems = ref.tlog_paths()
    assert len(stems) == 6, f"expected the 6 PX4 recordings in {ref.data_dir() / 'tlogs'}, found {sorted(stems)}"
    total = sum(_check_recording(stem) for stem in stems)
    assert total == 130_378  # README: frames from PX4


def test_a_corrupt_unknown_id_copy_reports_no_phantom_loss():
    """Found by tests/e2e/test_fuzz.py: an unknown-id frame has no CRC to check, so its damaged sequence byte
    made one corrupt copy count up to 255 lost frames from the autopilot."""
    ap, rx = MavCodec(1, 1), MavCodec(1, 191)
    frames = [ap.pack("SYSTEM_TIME", time_unix_usec=i, time_boot_ms=i) for i in range(10)]
    bad = bytearray(frames[2])
    bad[4] = 200  # sequence byte
    bad[9] ^= 0x40  # message id: now unknown
    for d in frames[:5] + [bytes(bad)] + frames[5:]:
        rx.feed(d, datagram=True)
    c = rx.counters
    assert (c.frames_received, c.unknown_msgid, c.dropped, c.out_of_order) == (10, 1, 0, 0)
    rx.feed(frames[0], datagram=True)  # a real (verified) repeat still counts as out of order
    assert rx.counters.out_of_order == 1


# --- whole frames without the byte-wise parser (MavCodec._whole_frames) ---------------------------------------


def _frames(seed_list):
    tx = MavCodec(1, 1)
    out = []
    for k in seed_list:
        if k % 3 == 0:
            out.append(tx.pack("HEARTBEAT", type=2, autopilot=12, base_mode=81, custom_mode=k, system_status=4,
                               mavlink_version=3))
        elif k % 3 == 1:
            out.append(tx.pack("ODOMETRY", time_usec=k, frame_id=1, child_frame_id=12, x=0.1 * k, y=-0.2, z=-1.0,
                               q=[1.0, 0.0, 0.0, 0.0], vx=0.0, vy=0.0, vz=0.0, rollspeed=0.0, pitchspeed=0.0,
                               yawspeed=0.0, pose_covariance=[0.0] * 21, velocity_covariance=[0.0] * 21,
                               reset_counter=0, estimator_type=0, quality=100))
        else:
            out.append(tx.pack("STATUSTEXT", severity=6, text=f"msg {k}"))
    return out


def _seen(msgs):
    return [(m.get_type(), m.get_srcSystem(), m.get_srcComponent(), m.get_seq(), m.to_dict()) for m in msgs]


@given(st.lists(st.integers(0, 1000), min_size=1, max_size=12), st.lists(st.integers(1, 5), max_size=3))
@settings(max_examples=60, deadline=None)
def test_whole_frames_give_what_the_byte_wise_parser_gives(ks, gaps):
    frames = _frames(ks)
    for g in gaps:  # losses: frames left out, as a lossy link would
        if len(frames) > g:
            del frames[g]
    chunk = b"".join(frames)
    fast, slow = MavCodec(255, 190), MavCodec(255, 190)
    fast._feed = lambda *a: pytest.fail("whole frames went to the byte-wise parser")
    got = fast.feed(chunk, datagram=True)  # one datagram of whole frames: the fast path
    want = []
    for i in range(len(chunk)):  # one byte at a time: the parser
        want += slow.feed(chunk[i:i + 1])
    assert _seen(got) == _seen(want)
    assert fast.counters.as_dict() == slow.counters.as_dict()


def test_a_damaged_frame_sends_the_whole_chunk_to_the_parser():
    good = _frames([0, 1, 3])
    bad = bytearray(good[1])
    bad[15] ^= 0xFF  # a payload byte: the CRC fails
    c = MavCodec(255, 190)
    got = c.feed(good[0] + bytes(bad) + good[2], datagram=True)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "HEARTBEAT"]
    assert c.counters.bad_crc == 1 and c.counters.frames_received == 2
