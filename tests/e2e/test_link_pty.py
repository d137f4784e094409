"""Serial transport over pseudo-terminals: frames both ways, device removal and reopen with backoff."""

from __future__ import annotations

import asyncio
import errno
import os

import pytest

from nrd.link import MavCodec, make_transport
from nrd.link.transport import PtyTransport, ReopenPolicy, SerialTransport, configure_raw

HB = dict(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)


def run(coro, timeout=10.0):
    return asyncio.run(asyncio.wait_for(coro, timeout))


async def wait_for(cond, timeout=3.0):
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while not cond():
        if loop.time() > end:
            raise AssertionError("timed out waiting for the condition")
        await asyncio.sleep(0.002)


class Side:
    def __init__(self, sysid, compid):
        self.codec = MavCodec(sysid, compid)
        self.msgs = []

    def on_bytes(self, data, t):
        self.msgs += self.codec.feed(data)  # a byte stream: no datagram boundaries


def _frame(codec, i):
    return codec.pack("ODOMETRY", time_usec=i, frame_id=1, child_frame_id=12, x=i, y=0, z=-1, q=[1, 0, 0, 0],
                           vx=0, vy=0, vz=0, rollspeed=0, pitchspeed=0, yawspeed=0,
                           pose_covariance=[float("nan")] + [0] * 20, velocity_covariance=[float("nan")] + [0] * 20)


def _no_loop_errors(loop, errors):
    loop.set_exception_handler(lambda _loop, ctx: errors.append(ctx))


def test_pty_pair_frames_both_ways():
    async def main():
        errors = []
        _no_loop_errors(asyncio.get_running_loop(), errors)
        px4, comp = Side(1, 1), Side(255, 190)
        master = make_transport("pty", px4.on_bytes)
        assert isinstance(master, PtyTransport)
        await master.open()
        serial = make_transport(f"{master.slave_path}:921600", comp.on_bytes)
        assert isinstance(serial, SerialTransport)
        await serial.open()
        n = 300  # 300 x 244-byte ODOMETRY = 73 kB each way, more than a PTY buffers: exercises add_writer
        for i in range(n):
            assert master.send(_frame(px4.codec, i))
            assert serial.send(_frame(comp.codec, i))
        await wait_for(lambda: len(px4.msgs) == n and len(comp.msgs) == n)
        for side in (px4, comp):
            c = side.codec.counters
            assert [m.time_usec for m in side.msgs] == list(range(n))
            assert c.dropped == c.bad_crc == c.garbage_bytes == 0
        assert master.counters.tx_bytes == serial.counters.rx_bytes == px4.codec.counters.bytes_sent
        assert serial.counters.tx_bytes == master.counters.rx_bytes == comp.codec.counters.bytes_sent
        # the peer closes and reopens the slave: the master end survives (it holds a slave fd)
        serial.close()
        serial2 = make_transport(f"{master.slave_path}:921600", comp.on_bytes)
        await serial2.open()
        serial2.send(comp.codec.pack("HEARTBEAT", **HB))
        await wait_for(lambda: len(px4.msgs) == n + 1)
        assert master.counters.lost == 0
        serial2.close()
        master.close()
        assert errors == []

    run(main())


def test_full_queue_drops_whole_sends_never_torn_frames():
    async def main():
        master = PtyTransport(lambda d, t: None, tx_buffer_limit=4096)
        await master.open()
        tx = MavCodec(1, 1)
        accepted = 0
        sent_frames = []
        for i in range(2000):  # nobody reads the slave: the PTY fills, then the queue, then sends are refused
            if master.send(_frame(tx, i)):
                accepted += 1
                sent_frames.append(i)
        assert master.counters.tx_dropped_chunks == 2000 - accepted > 0
        # now read the slave: exactly the accepted frames arrive, whole
        reader = Side(255, 190)
        serial = SerialTransport(master.slave_path, 921600, reader.on_bytes)
        await serial.open()
        await wait_for(lambda: len(reader.msgs) == accepted)
        assert [m.time_usec for m in reader.msgs] == sent_frames
        assert reader.codec.counters.bad_crc == reader.codec.counters.garbage_bytes == 0
        serial.close()
        master.close()

    run(main())


class FakeDevice:
    """A serial device that can be unplugged and plugged back: a PTY behind a stable symlink
    (as a udev /dev/serial/by-id link).  The test talks through the PTY master."""

    def __init__(self, path):
        self.path = path
        self.master = None

    def plug(self):
        master, slave = os.openpty()
        configure_raw(slave, None)
        os.set_blocking(master, False)
        os.symlink(os.ttyname(slave), self.path)
        os.close(slave)
        self.master = master

    def unplug(self):
        os.unlink(self.path)
        os.close(self.master)
        self.master = None

    def read(self):
        try:
            return os.read(self.master, 65536)
        except BlockingIOError:
            return b""


def test_device_removed_and_reopened_with_backoff(tmp_path):
    async def main():
        loop = asyncio.get_running_loop()
        errors = []
        _no_loop_errors(loop, errors)
        dev = FakeDevice(str(tmp_path / "ttyFAKE0"))
        dev.plug()
        comp = Side(255, 190)
        events = []
        policy = ReopenPolicy(initial_s=0.01, factor=2.0, max_s=0.04)
        serial = make_transport(f"{dev.path}:921600", comp.on_bytes, on_event=events.append, reopen=policy)
        await serial.open()
        px4 = MavCodec(1, 1)
        os.write(dev.master, px4.pack("HEARTBEAT", **HB))
        await wait_for(lambda: len(comp.msgs) == 1)
        serial.send(comp.codec.pack("HEARTBEAT", **HB))
        await asyncio.sleep(0.01)
        assert len(MavCodec(9, 9).feed(dev.read())) == 1

        dev.unplug()
        await wait_for(lambda: serial.counters.lost == 1)
        assert not serial.is_open
        assert serial.send(b"while unplugged") is False
        await wait_for(lambda: serial.counters.reopen_attempts >= 3)  # failing: the path is gone
        assert serial.counters.reopens == 0
        dev.plug()
        await wait_for(lambda: serial.counters.reopens == 1)
        assert serial.is_open

        os.write(dev.master, px4.pack("HEARTBEAT", **HB))
        await wait_for(lambda: len(comp.msgs) == 2)
        serial.send(comp.codec.pack("HEARTBEAT", **HB))
        await asyncio.sleep(0.01)
        assert len(MavCodec(9, 9).feed(dev.read())) == 1

        kinds = [e.kind for e in events]
        assert kinds[0] == "opened" and kinds[1] == "lost" and kinds[-1] == "reopened"
        assert set(kinds[2:-1]) == {"reopen_failed"}
        assert serial.counters.reopen_attempts == len(kinds) - 3 + 1
        # backoff: attempt k waits min(max_s, initial * factor**(k-1)) after the previous one
        times = [e.t for e in events[1:]]
        for k, (t0, t1) in enumerate(zip(times, times[1:]), start=1):
            assert t1 - t0 >= policy.delay(k) - 1e-3, (k, t1 - t0)
        serial.close()
        dev.unplug()
        assert errors == []
        assert px4.seq == 2

    run(main())


def test_gives_up_after_max_attempts(tmp_path):
    async def main():
        dev = FakeDevice(str(tmp_path / "ttyFAKE1"))
        dev.plug()
        events = []
        serial = SerialTransport(dev.path, 57600, lambda d, t: None, on_event=events.append,
                                 reopen=ReopenPolicy(initial_s=0.005, factor=1.0, max_s=0.005, max_attempts=3))
        await serial.open()
        dev.unplug()
        await wait_for(lambda: events[-1].kind == "gave_up")
        assert serial.counters.reopen_attempts == 3 and serial.counters.reopens == 0
        assert [e.kind for e in events] == ["opened", "lost"] + ["reopen_failed"] * 3 + ["gave_up"]
        serial.close()

    run(main())


def test_callback_errors_are_counted_not_raised():
    async def main():
        errors = []
        _no_loop_errors(asyncio.get_running_loop(), errors)

        def bad(data, t):
            raise RuntimeError("consumer bug")

        master = PtyTransport(bad)
        await master.open()
        serial = SerialTransport(master.slave_path, 115200, lambda d, t: None)
        await serial.open()
        serial.send(b"\xfd" * 10)
        await wait_for(lambda: master.counters.callback_errors >= 1)
        serial.send(b"more")
        await wait_for(lambda: master.counters.rx_bytes == 14)
        assert master.is_open
        serial.close()
        master.close()
        assert errors == []

    run(main())


def test_open_errors_raise_oserror(tmp_path):
    async def main():
        with pytest.raises(FileNotFoundError):
            await SerialTransport(str(tmp_path / "nope"), 921600).open()
        not_a_tty = tmp_path / "file"
        not_a_tty.write_bytes(b"")
        with pytest.raises(OSError, match="raw mode"):
            await SerialTransport(str(not_a_tty), 921600).open()

    run(main())


def test_a_serial_port_is_held_exclusively_and_the_holder_is_named():
    """Issue #14: two daemons both opened one serial device and the second re-armed the vehicle."""
    async def main():
        pty = PtyTransport()
        await pty.open()
        first = SerialTransport(pty.slave_path, 921600)
        await first.open()
        try:
            with pytest.raises(OSError, match=f"held by pid .*{os.getpid()}.*one program per serial port") as exc:
                await SerialTransport(pty.slave_path, 921600).open()
            assert exc.value.errno == errno.EBUSY
        finally:
            first.close()
        again = SerialTransport(pty.slave_path, 921600)  # free once the first is closed
        await again.open()
        again.close()
        pty.close()

    run(main())
