"""UDP transports on 127.0.0.1 (ephemeral ports): 1000 frames each way, reply-to-last-sender."""

from __future__ import annotations

import asyncio

from nrd.link import MavCodec, make_transport
from nrd.link.transport import UdpTransport

HB = dict(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)


def run(coro, timeout=10.0):
    return asyncio.run(asyncio.wait_for(coro, timeout))


async def wait_for(cond, timeout=2.0):
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while not cond():
        if loop.time() > end:
            raise AssertionError("timed out waiting for the condition")
        await asyncio.sleep(0.001)


class Side:
    """A codec fed by a transport callback (one datagram = whole frames)."""

    def __init__(self, sysid, compid):
        self.codec = MavCodec(sysid, compid)
        self.msgs = []
        self.stamps = []

    def on_bytes(self, data, t):
        self.stamps.append(t)
        self.msgs += self.codec.feed(data, datagram=True)


async def _exchange(sender, sender_side, receiver_side, n=1000, batch=50):
    """Send n frames in batches, waiting for each batch (the receive socket buffer is finite)."""
    start = len(receiver_side.msgs)
    for k in range(0, n, batch):
        for i in range(k, min(n, k + batch)):
            assert sender.send(sender_side.codec.pack("ATTITUDE_QUATERNION", time_boot_ms=i, q1=1, q2=0, q3=0, q4=0,
                                                      rollspeed=0, pitchspeed=0, yawspeed=i * 1e-3))
        target = min(n, k + batch)
        await wait_for(lambda target=target: len(receiver_side.msgs) - start >= target)


def test_udpin_udpout_1000_frames_each_way_none_lost():
    async def main():
        px4, comp = Side(1, 1), Side(255, 190)
        ticks = iter(range(10**9))
        fake_clock = lambda: float(next(ticks))  # noqa: E731 - receive stamps come from the injected clock
        srv = make_transport("udpin:127.0.0.1:0", comp.on_bytes, clock=fake_clock)
        await srv.open()
        host, port = srv.local_address
        cli = make_transport(f"udpout:127.0.0.1:{port}", px4.on_bytes)
        await cli.open()
        assert isinstance(srv, UdpTransport) and srv.peer is None
        await _exchange(cli, px4, comp)  # "PX4" -> companion
        assert srv.peer == ("127.0.0.1", cli.local_address[1])
        await _exchange(srv, comp, px4)  # companion replies to the last sender
        srv.close()
        cli.close()
        for side in (px4, comp):
            c = side.codec.counters
            assert c.frames_received == 1000 and c.dropped == 0 and c.bad_crc == 0 and c.garbage_bytes == 0
            assert [m.time_boot_ms for m in side.msgs] == list(range(1000))
        assert srv.counters.rx_chunks == cli.counters.tx_chunks == 1000
        assert srv.counters.tx_chunks == cli.counters.rx_chunks == 1000
        assert comp.stamps == sorted(comp.stamps) and all(float(t).is_integer() for t in comp.stamps)
        assert srv.counters.tx_dropped_chunks == cli.counters.tx_dropped_chunks == 0

    run(main())


def test_udpin_replies_to_the_last_sender():
    async def main():
        comp = Side(255, 190)
        events = []
        srv = make_transport("udpin:127.0.0.1:0", comp.on_bytes, on_event=events.append)
        await srv.open()
        port = srv.local_address[1]
        # before anyone spoke there is no one to reply to
        assert srv.send(comp.codec.pack("HEARTBEAT", **HB)) is False
        assert srv.counters.tx_dropped_chunks == 1
        a, b = Side(1, 1), Side(2, 1)
        ta = make_transport(f"udpout:127.0.0.1:{port}", a.on_bytes)
        tb = make_transport(f"udpout:127.0.0.1:{port}", b.on_bytes)
        await ta.open()
        await tb.open()
        ta.send(a.codec.pack("HEARTBEAT", **HB))
        await wait_for(lambda: len(comp.msgs) == 1)
        tb.send(b.codec.pack("HEARTBEAT", **HB))
        await wait_for(lambda: len(comp.msgs) == 2)
        assert srv.peer[1] == tb.local_address[1]
        srv.send(comp.codec.pack("HEARTBEAT", **HB))
        await wait_for(lambda: len(b.msgs) == 1)
        ta.send(a.codec.pack("HEARTBEAT", **HB))
        await wait_for(lambda: len(comp.msgs) == 3)
        srv.send(comp.codec.pack("HEARTBEAT", **HB))
        await wait_for(lambda: len(a.msgs) == 1)
        await asyncio.sleep(0.02)
        assert len(b.msgs) == 1  # the second reply went to A only
        assert srv.counters.peer_changes == 2
        assert [e.kind for e in events] == ["opened", "peer", "peer", "peer"]
        for t in (srv, ta, tb):
            t.close()

    run(main())


def test_iterator_mode_and_close():
    async def main():
        srv = make_transport("udpin:127.0.0.1:0")  # no callback: async iterator
        await srv.open()
        cli = make_transport(f"udpout:127.0.0.1:{srv.local_address[1]}", lambda d, t: None)
        await cli.open()
        codec = MavCodec(1, 1)
        frames = [codec.pack("HEARTBEAT", **HB) for _ in range(5)]
        for f in frames:
            cli.send(f)
        got = []
        async for data, _t in srv:
            got.append(data)
            if len(got) == 5:
                srv.close()
        assert got == frames
        assert srv.closed and srv.send(frames[0]) is False
        cli.close()

    run(main())


def test_a_pinned_udpin_peer_ignores_other_senders():
    """After pin_peer(autopilot's address) a fuzzer's datagrams are dropped unread and counted (issue #25 row 1:
    they used to be delivered) and never take the replies."""
    async def main():
        comp = Side(255, 190)
        events = []
        srv = make_transport("udpin:127.0.0.1:0", comp.on_bytes, on_event=events.append)
        await srv.open()
        port = srv.local_address[1]
        px4, fuzz = Side(1, 1), Side(42, 1)
        tp = make_transport(f"udpout:127.0.0.1:{port}", px4.on_bytes)
        tf = make_transport(f"udpout:127.0.0.1:{port}", fuzz.on_bytes)
        await tp.open()
        await tf.open()
        tp.send(px4.codec.pack("HEARTBEAT", **HB))
        await wait_for(lambda: len(comp.msgs) == 1)
        srv.pin_peer(srv.last_addr)  # what the runner does once a frame of the target came from it
        for _ in range(20):
            tf.send(b"\xfd\x09garbage" + bytes(range(40)))
            tf.send(fuzz.codec.pack("HEARTBEAT", **HB))
        await wait_for(lambda: srv.counters.rx_foreign_dropped >= 40)
        assert srv.counters.rx_chunks == 1 and len(comp.msgs) == 1  # none of them reached the callback
        for i in range(10):
            srv.send(comp.codec.pack("HEARTBEAT", **HB))
        await wait_for(lambda: len(px4.msgs) == 10)
        await asyncio.sleep(0.02)
        assert fuzz.msgs == [] and srv.peer[1] == tp.local_address[1]
        assert srv.counters.peer_changes == 0
        assert [e.kind for e in events] == ["opened", "peer", "pinned", "foreign_dropped"]
        for t in (srv, tp, tf):
            t.close()

    run(main())
