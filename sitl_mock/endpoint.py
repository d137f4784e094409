"""Real-time sitl_mock: a SitlMock served over UDP or a serial pseudo-terminal.

The imperative shell around :class:`sitl_mock.sim.SitlMock`: it reads the clock
(injected, default ``time.monotonic``), advances the mock to "now" on
absolute 2 ms deadlines, sends what it produced and feeds it what arrives,
both through the scenario's link impairments (``link.uplink`` delays what the
companion sends, ``link.downlink`` what PX4 sends).

UDP follows PX4 SITL's offboard link: PX4 sends from local port 14580 to
127.0.0.1:14540, where the companion listens (``udpin:0.0.0.0:14540``), and
replies to whoever sends to 14580.

Motion capture (``mocap``: 'natnet' | 'qtm'): a :class:`sitl_mock.mocap.model.MocapModel` (the scenario's ``mocap``
section and events) watches the true body after every advance, and each frame is sent by the protocol's server
(127.0.0.1, ``mocap_port``, 0 = ephemeral) at its send time.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np

from nrd.link.impairment import Impairment
from nrd.link.transport import PtyTransport, UdpTransport
from sitl_mock.mocap import MocapConfig, MocapModel, make_server, server_address, stream_frame
from sitl_mock.sim import SitlMock

__all__ = ["EndpointConfig", "MockEndpoint", "run_on_deadlines"]

PX4_SITL_LOCAL_PORT = 14580
PX4_SITL_REMOTE = ("127.0.0.1", 14540)


@dataclass(frozen=True)
class EndpointConfig:
    """``transport``: 'udp' (send to remote_host:remote_port from local_port) or 'pty'.  ``mocap``: None, 'natnet' or
    'qtm' (a motion-capture server on 127.0.0.1:``mocap_port``, 0 = ephemeral)."""

    transport: str = "udp"
    local_port: int = PX4_SITL_LOCAL_PORT
    remote_host: str = PX4_SITL_REMOTE[0]
    remote_port: int = PX4_SITL_REMOTE[1]
    tick_s: float = 0.002
    mocap: Optional[str] = None
    mocap_port: int = 0


async def run_on_deadlines(runner, now: Callable[[], float], step: Callable[[float], None],
                           duration_s: Optional[float]) -> None:
    """Call ``step(now())`` on absolute deadlines ``runner.config.tick_s`` apart (or ``runner.tick_s``) on
    ``runner.clock`` until ``now() >= duration_s`` (None: until ``runner._stop`` is set); far behind (> 50 ms: the
    machine was busy) it resynchronises instead of bursting, counted in ``runner.late_ticks``."""
    tick = runner.tick_s
    clock = runner.clock
    next_deadline = clock()
    while not runner._stop.is_set():
        t = now()
        if duration_s is not None and t >= duration_s:
            break
        step(t)
        next_deadline += tick
        wait = next_deadline - clock()
        if wait < -0.05:
            runner.late_ticks += 1
            next_deadline = clock()
            wait = 0.0
        await asyncio.sleep(max(wait, 0.0))


class MockEndpoint:
    """Serve one SitlMock in real time.  ``await start()``, then ``await run(duration_s)``, ``close()``."""

    def __init__(self, mock: SitlMock, config: EndpointConfig = EndpointConfig(), *,
                 clock: Callable[[], float] = time.monotonic, seed: Optional[int] = None,
                 mocap_config: Optional[MocapConfig] = None, serve_mocap: bool = True,
                 room_offset_ned_m: Sequence[float] = (0.0, 0.0, 0.0)):
        """``mocap_config``: the mocap system instead of the scenario's (e.g. another body name / id);
        ``serve_mocap`` False: the model only (a :class:`sitl_mock.fleet.FleetEndpoint` steps it and serves every
        vehicle's body from one server); ``room_offset_ned_m``: the mock's frame origin in the room (mocap) frame,
        added to the truth the mocap model sees and the truth log writes (the mock flies in its local frame)."""
        self.mock = mock
        self._rate = float(mock.scenario.clock_rate)  # autopilot seconds per wall second (Scenario.clock_rate)
        self.config = config
        self.clock = clock
        rng = np.random.default_rng(mock.scenario.seed + 104729 if seed is None else seed)
        up_rng, down_rng = rng.spawn(2)
        self.uplink = Impairment(mock.scenario.link.uplink, up_rng)
        self.downlink = Impairment(mock.scenario.link.downlink, down_rng)
        (mocap_rng,) = rng.spawn(1)  # after the link's: their streams stay as they were
        self.mocap_model: Optional[MocapModel] = None
        self.mocap_server = None
        offset = tuple(float(v) for v in room_offset_ned_m)
        self.room_offset_ned_m: Optional[tuple] = offset if any(offset) else None
        if config.mocap is not None:
            sc = mock.scenario
            mc = sc.mocap if mocap_config is None else mocap_config
            self.mocap_model = MocapModel(mc, mocap_rng, stream_frame(mc, config.mocap), sc.events)
            if serve_mocap:
                self.mocap_server = make_server(config.mocap, mc, config.mocap_port)
        self.transport = None
        self.t0: Optional[float] = None
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._stop = asyncio.Event()
        self.late_ticks = 0
        self.truth_log = None
        self._truth: list = []
        self._truth_t = -1.0

    @property
    def tick_s(self) -> float:
        return self.config.tick_s

    @property
    def address(self) -> str:
        """Where the companion should connect (a PTY path, or the UDP port PX4 sends from)."""
        t = self.transport
        if isinstance(t, PtyTransport):
            return t.slave_path or ""
        if t is not None and t.local_address:
            return f"{t.local_address[0]}:{t.local_address[1]}"
        return ""

    @property
    def mocap_address(self) -> str:
        """"127.0.0.1:PORT" of the mocap server ('' when none is up)."""
        return server_address(self.mocap_server)

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        cfg = self.config
        if cfg.transport == "udp":
            self.transport = UdpTransport("udpout", cfg.remote_host, cfg.remote_port, self._on_bytes,
                                          local_port=cfg.local_port, clock=self.clock)
        elif cfg.transport == "pty":
            self.transport = PtyTransport(self._on_bytes, clock=self.clock)
        else:
            raise ValueError(f"transport {cfg.transport!r}: choose 'udp' or 'pty'")
        await self.transport.open()
        if self.mocap_server is not None:
            await self.mocap_server.start()
        self.t0 = self.clock()

    def _now(self) -> float:
        """Mock time: wall time since start x the scenario's ``clock_rate`` (PX4 SITL's lockstep SIH: 0.99)."""
        return (self.clock() - self.t0) * self._rate

    def _on_bytes(self, data: bytes, t_recv: float) -> None:
        t = (t_recv - self.t0) * self._rate
        for t_arrive, chunk in self.uplink.schedule(data, t):
            delay = (t_arrive - t) / self._rate
            if delay <= 0.0:
                self._deliver_late(chunk, t)
            else:
                self._loop.call_later(delay, self._deliver_late, chunk, t_arrive)

    def _deliver_late(self, chunk: bytes, t_arrive: float) -> None:
        self.mock.receive(chunk, t_arrive, datagram=self.transport.datagram)

    def _send(self, data: bytes) -> None:
        if self.transport is not None:
            self.transport.send(data)

    def stop(self) -> None:
        self._stop.set()

    async def run(self, duration_s: Optional[float] = None) -> None:
        """Tick until ``duration_s`` of mock time (None: until :meth:`stop`)."""
        await run_on_deadlines(self, self._now, self.step, duration_s)

    def step(self, now: float) -> None:
        """One tick at mock time ``now``: advance the mock, send its frames through the downlink, the mocap frames
        (when this endpoint serves them), the truth log."""
        for t_send, frame in self.mock.advance(now):
            for t_arrive, chunk in self.downlink.schedule(frame, t_send):
                delay = (t_arrive - now) / self._rate
                if delay <= 0.0:
                    self._send(chunk)
                else:
                    self._loop.call_later(delay, self._send, chunk)
        if self.mocap_server is not None:
            self._mocap_step(now)
        if self.truth_log is not None and self.mock.t_s - self._truth_t >= 0.01:
            self._truth_t = self.mock.t_s
            p = self.room_pos_ned_m()  # on the clock nrd reads too (monotonic): t0 + mock time
            self._truth.append((self.t0 + self.mock.t_s / self._rate, p[0], p[1], p[2]))

    def room_pos_ned_m(self) -> tuple:
        """The true position in the room (mocap) frame: the mock's plus ``room_offset_ned_m``."""
        p, off = self.mock.state.pos_ned_m, self.room_offset_ned_m
        return p if off is None else (p[0] + off[0], p[1] + off[1], p[2] + off[2])

    def mocap_frames(self) -> list:
        """The mocap model's frames captured up to the mock's time, of the true body in the room frame."""
        return self.mocap_model.step(self.mock.t_s, self.room_pos_ned_m(), self.mock.state.quat_wxyz)

    def _mocap_step(self, now: float) -> None:
        """Frames captured up to the mock's time, each sent at its send time (at once if due)."""
        send = self.mocap_server.send
        for frame in self.mocap_frames():
            delay = (frame.t_send_s - now) / self._rate
            if delay <= 0.0:
                send(frame)
            else:
                self._loop.call_later(delay, send, frame)

    def open_truth_log(self, path) -> None:
        """Keep the true position (``t,x,y,z`` at 100 Hz, t on the endpoint's clock) and write it to ``path`` on
        :meth:`close`: in memory while it flies, since a write on the real-time loop can stall behind a neighbour's
        fsync (measured: > 100 ms, a stale pose for the companion)."""
        self.truth_log = str(path)
        self._truth = []

    def close(self) -> None:
        if self.truth_log is not None:
            with open(self.truth_log, "w", encoding="utf-8") as f:
                f.writelines(f"{t:.6f},{x:.5f},{y:.5f},{z:.5f}\n" for t, x, y, z in self._truth)
            self.truth_log = None
        if self.mocap_server is not None:
            self.mocap_server.close()
        if self.transport is not None:
            self.transport.close()
