"""nrd.doctor.seqcount against an independent count: frames built here (pymavlink's encoder for the ids its dialect
knows, hand-written MAVLink 2 frames for ids it lacks, as PX4 streams them), a known set of them dropped, the rest
fed as UDP datagrams or as a serial byte stream cut anywhere; the truth is the number dropped (MAVLink: the
sender's sequence number goes up by one per frame, mod 256)."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from nrd.doctor import checks as C
from nrd.doctor.seqcount import FrameScanner, count_frames

#: ids PX4 main SITL streams that pymavlink's common.xml lacks (a raw capture of its offboard link)
UNKNOWN_IDS = (8, 290, 291, 380, 410, 411, 436, 441, 514)


def _known(seq: int, sysid: int = 1, compid: int = 1) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav)


def _unknown(seq: int, msgid: int, sysid: int = 1, compid: int = 1, payload: bytes = b"\x01\x02\x03\x04") -> bytes:
    """A MAVLink 2 frame by the serialization spec: 0xFD len incompat compat seq sysid compid msgid[3] payload crc."""
    assert msgid not in mavlink.mavlink_map
    head = struct.pack("<BBBBBBB", 0xFD, len(payload), 0, 0, seq, sysid, compid) + struct.pack("<I", msgid)[:3]
    return head + payload + b"\xaa\x55"  # its CRC_EXTRA is unknown: nothing can check the CRC


def _stream(n: int, rng, unknown_share: float = 0.1, start: int = 0, sysid: int = 1):
    """n frames of one sender, seq start, start + 1, ... mod 256: (seq, bytes, verified).  The first is of a known
    id: the count starts at the first frame whose sequence number can be trusted (a CRC checked)."""
    out = []
    for k in range(n):
        seq = (start + k) & 0xFF
        if k and rng.random() < unknown_share:
            out.append((seq, _unknown(seq, int(rng.choice(UNKNOWN_IDS)), sysid), False))
        else:
            out.append((seq, _known(seq, sysid), True))
    return out


def _count(datagrams, chunked_rng=None) -> tuple:
    sc = FrameScanner()
    if chunked_rng is None:
        heads = [h for d in datagrams for h in sc.feed(d, datagram=True)]
    else:  # one serial byte stream, cut at random places
        data = b"".join(datagrams)
        cuts = np.sort(chunked_rng.choice(np.arange(1, len(data)), size=min(200, len(data) - 1), replace=False))
        heads = []
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(data)]):
            heads += sc.feed(data[a:b])
        heads += sc.feed(b"\xfd")  # the byte after the last frame (an unknown id waits for it)
    return count_frames(((h.sysid, h.compid), h.seq, h.verified) for h in heads), heads


@pytest.mark.parametrize("chunked", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_losses_among_undecoded_ids_and_wrap_around_match_the_frames_dropped(seed, chunked):
    rng = np.random.default_rng(seed)
    frames = _stream(700, rng, start=int(rng.integers(256)))  # wraps past 255 -> 0 twice or three times
    drop = rng.random(len(frames)) < 0.05
    drop[0] = False
    kept = [f for f, d in zip(frames, drop) if not d]
    (received, lost), heads = _count([b for _, b, _ in kept], rng if chunked else None)
    last = max(i for i, (f, d) in enumerate(zip(frames, drop)) if not d and f[2])  # a loss shows at a verified frame
    assert received == len(kept) and lost == int(drop[:last].sum())
    assert sum(1 for h in heads if not h.verified) == sum(1 for f in kept if not f[2])


def test_nothing_lost_is_nothing_lost_though_one_frame_in_ten_is_not_decoded():
    """PX4 SITL on 127.0.0.1: counted over the decoded frames alone every undecoded one is a gap (the old count)."""
    frames = _stream(962, np.random.default_rng(1), unknown_share=84 / 962)
    (received, lost), _ = _count([b for _, b, _ in frames])
    assert (received, lost) == (962, 0)
    decoded_only = [s for s, _, v in frames if v]
    assert C.count_seq_gaps(decoded_only)[1] == sum(1 for *_, v in frames[:-1] if not v) > 50


def test_a_damaged_undecoded_frame_adds_no_loss_and_late_frames_give_theirs_back():
    seqs = list(range(250, 256)) + list(range(0, 10))
    base = [(s, _known(s), True) for s in seqs]
    bogus = _unknown(137, 290)  # its sequence byte damaged: far ahead
    (received, lost), _ = _count([b for _, b, _ in base[:5]] + [bogus] + [b for _, b, _ in base[5:]])
    assert (received, lost) == (len(seqs) + 1, 0)
    # a reordered pair: one counted lost, then given back when it arrives
    order = [b for _, b, _ in base[:3]] + [base[4][1], base[3][1]] + [b for _, b, _ in base[5:]]
    assert _count(order)[0] == (len(seqs), 0)
    # an undecoded frame that arrives late fills its slot
    order = [b for _, b, _ in base[:3]] + [base[4][1], _unknown(base[3][0], 291)] + [b for _, b, _ in base[5:]]
    assert _count(order)[0] == (len(seqs), 1)  # unverified: it may not take back a counted loss


def test_each_sender_by_its_own_sequence_numbers():
    rng = np.random.default_rng(3)
    a, b = _stream(300, rng, sysid=1), _stream(300, rng, sysid=2, start=77)
    mixed = [x for pair in zip(a, b) for x in pair]
    del mixed[10]  # one of system 1's
    (received, lost), _ = _count([f for _, f, _ in mixed])
    assert (received, lost) == (599, 1)


def test_garbage_bad_crcs_and_undefined_flags_are_not_frames():
    good = [_known(s) for s in range(5)]
    broken = bytearray(_known(5))
    broken[-1] ^= 0xFF  # a CRC that fails: not received
    junk = b"\x00\xfd\x07\x02" + b"\xfe\x01"  # a start marker with an undefined incompat flag, a truncated v1 frame
    (received, lost), _ = _count(good[:3] + [junk] + good[3:] + [bytes(broken), _known(6)])
    assert (received, lost) == (6, 1)


@settings(max_examples=60, deadline=None)
@given(drops=st.lists(st.booleans(), min_size=40, max_size=400), share=st.floats(0.0, 0.5), start=st.integers(0, 255))
def test_property_the_count_is_the_frames_dropped(drops, share, start):
    rng = np.random.default_rng(len(drops))
    frames = _stream(len(drops) + 1, rng, unknown_share=share, start=start)
    keep = [True] + [not d for d in drops]
    while not (keep[-1] and frames[len(keep) - 1][2]):  # a loss shows at the next verified frame received
        keep.pop()
    kept = [f for f, k in zip(frames, keep) if k]
    # no run of more than 128 frames lost (beyond that MAVLink's uint8 cannot tell)
    runs, r = [], 0
    for k in keep:
        r = 0 if k else r + 1
        runs.append(r)
    if max(runs) > 127:
        return
    (received, lost), _ = _count([b for _, b, _ in kept])
    assert received == len(kept) and lost == len(keep) - sum(keep)
