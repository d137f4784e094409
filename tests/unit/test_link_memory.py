"""In-memory lockstep link: delivery order, horizons, per-direction impairment, real codec bytes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.link.codec import MavCodec
from nrd.link.impairment import ImpairmentConfig
from nrd.link.memory import MemoryLink


def test_identity_link_delivers_at_send_time_in_order():
    link = MemoryLink()
    link.a.send(b"one", 0.0)
    link.a.send(b"two", 0.0)  # equal times: scheduling order
    link.a.send(b"three", 0.5)
    assert link.b.deliver(0.0) == [(0.0, b"one"), (0.0, b"two")]
    assert link.b.next_delivery_time() == 0.5
    assert link.b.deliver(0.49) == []
    assert link.b.deliver(0.5) == [(0.5, b"three")]  # until_t is inclusive
    assert link.b.deliver(10.0) == [] and link.b.next_delivery_time() is None
    assert link.a.deliver(10.0) == []  # nothing travelled b -> a


def test_directions_have_their_own_latency():
    link = MemoryLink(ImpairmentConfig(latency_s=0.010), ImpairmentConfig(latency_s=0.025), rng=np.random.default_rng(0))
    link.a.send(b"up", 1.0)
    link.b.send(b"down", 1.0)
    assert link.b.deliver(2.0) == [(pytest.approx(1.010), b"up")]
    assert link.a.deliver(2.0) == [(pytest.approx(1.025), b"down")]


def test_impaired_link_needs_rng():
    with pytest.raises(ValueError, match="Generator"):
        MemoryLink(ImpairmentConfig(loss=0.1))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 20), st.binary(min_size=1, max_size=4)), max_size=40),
       st.lists(st.integers(0, 25), max_size=6))
def test_delivery_order_is_time_then_send_order(sends, horizons):
    """Whatever the send times and delivery horizons: sorted by (t, send index), nothing lost or repeated."""
    link = MemoryLink()
    for k, (t, data) in enumerate(sends):
        link.a.send(bytes([k]) + data, t / 10)
    got = []
    for h in sorted(horizons) + [100]:
        batch = link.b.deliver(h / 10)
        assert all(t <= h / 10 for t, _ in batch)
        got += batch
    expected = sorted(((t / 10, k, bytes([k]) + d) for k, (t, d) in enumerate(sends)), key=lambda x: (x[0], x[1]))
    assert got == [(t, d) for t, _, d in expected]


def test_late_scheduled_frame_keeps_its_time():
    link = MemoryLink()
    assert link.b.deliver(1.0) == []
    link.a.send(b"x", 0.5)  # sent "in the past" of b's horizon
    assert link.b.deliver(1.0) == [(0.5, b"x")]


def test_reproducible_and_directions_independent():
    cfg = ImpairmentConfig(latency_s=0.01, jitter_s=0.004, loss=0.1, duplicate=0.05)

    def run(seed):
        link = MemoryLink(cfg, cfg, rng=np.random.default_rng(seed))
        for i in range(300):
            link.a.send(bytes([i % 256]), i * 0.01)
            link.b.send(bytes([i % 256]), i * 0.01)
        return link.b.deliver(10.0), link.a.deliver(10.0)

    ab, ba = run(5)
    assert (ab, ba) == run(5)
    assert ab != ba  # the two directions draw from independent child generators
    assert run(6) != (ab, ba)


def test_lockstep_codecs_over_impaired_link():
    """A 100 Hz setpoint stream and 50 Hz telemetry over 5 ms +- 1 ms, 2 % loss, with the real codec."""
    up = ImpairmentConfig(latency_s=0.005, jitter_s=0.001, loss=0.02)
    down = ImpairmentConfig(latency_s=0.005, jitter_s=0.001)
    link = MemoryLink(up, down, rng=np.random.default_rng(11))
    nrd, px4 = MavCodec(255, 190), MavCodec(1, 1)
    got_px4, got_nrd = [], []
    dt = 0.002
    for k in range(1001):  # 2 s on a 2 ms grid
        t = k * dt
        for t_arr, data in link.b.deliver(t):
            for m in px4.feed(data):
                got_px4.append((t_arr, t, m))
        for _, data in link.a.deliver(t):
            got_nrd += nrd.feed(data)
        if k % 5 == 0:
            link.a.send(nrd.pack("SET_ATTITUDE_TARGET", time_boot_ms=k * 2, target_system=1, target_component=1,
                                 type_mask=128, q=[1, 0, 0, 0], body_roll_rate=0, body_pitch_rate=0,
                                 body_yaw_rate=0, thrust=0.49), t)
        if k % 10 == 0:
            link.b.send(px4.pack("LOCAL_POSITION_NED", time_boot_ms=k * 2, x=0, y=0, z=-1, vx=0, vy=0, vz=0), t)
    sent_up = 201
    lost_up = link.a.impairment_out.counters.lost
    assert len(got_px4) + link.b.in_flight == sent_up - lost_up
    assert px4.counters.bad_crc == 0 and px4.counters.dropped <= lost_up
    for t_arr, t_seen, m in got_px4:
        t_sent = m.time_boot_ms / 1000
        assert 0.0 <= t_arr - t_sent <= 0.005 + 6 * 0.001  # latency within 6 sigma
        assert t_arr <= t_seen < t_arr + dt  # seen at the first grid step at or after arrival
    assert len(got_nrd) + link.a.in_flight == 101
    assert nrd.counters.dropped == 0


def test_corrupted_and_noisy_frames_never_delivered_altered():
    """Garbage and single-byte corruption on the wire: what the codec delivers is exactly what was sent."""
    cfg = ImpairmentConfig(latency_s=0.002, garbage=0.2, garbage_max_bytes=40, corrupt=0.1)
    link = MemoryLink(cfg, rng=np.random.default_rng(2))
    tx, rx = MavCodec(1, 1), MavCodec(255, 190)
    n = 2000
    for i in range(n):
        link.a.send(tx.pack("LOCAL_POSITION_NED", time_boot_ms=i, x=i * 0.5, y=-i * 0.25, z=-1.0, vx=0.125, vy=0, vz=0), i * 0.01)
    got = []
    for _, data in link.b.deliver(100.0):
        got += rx.feed(data, datagram=True)
    imp = link.a.impairment_out.counters
    for m in got:  # every field as sent (values exactly representable in float32)
        i = m.time_boot_ms
        assert (m.x, m.y, m.z, m.vx, m.vy, m.vz) == (i * 0.5, -i * 0.25, -1.0, 0.125, 0.0, 0.0)
    clean = n - imp.corrupted
    # clean frames are lost only if garbage forges an unknown-id frame over them (rare; none for this seed)
    assert clean * 0.995 <= len(got) <= clean
    assert rx.counters.bad_crc > 0 and rx.counters.garbage_bytes >= imp.garbage_bytes
    assert rx.pending_bytes == 0
