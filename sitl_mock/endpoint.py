"""Real-time sitl_mock: a SitlMock served over UDP or a serial pseudo-terminal.

The imperative shell around :class:`sitl_mock.sim.SitlMock`: it reads the clock
(injected, default ``time.monotonic``), advances the mock to "now" on
absolute 2 ms deadlines, sends what it produced and feeds it what arrives,
both through the scenario's link impairments (``link.uplink`` delays what the
companion sends, ``link.downlink`` what PX4 sends).

UDP follows PX4 SITL's offboard link: PX4 sends from local port 14580 to
127.0.0.1:14540, where the companion listens (``udpin:0.0.0.0:14540``), and
replies to whoever sends to 14580.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from nrd.link.impairment import Impairment
from nrd.link.transport import PtyTransport, UdpTransport
from sitl_mock.sim import SitlMock

__all__ = ["EndpointConfig", "MockEndpoint"]

PX4_SITL_LOCAL_PORT = 14580
PX4_SITL_REMOTE = ("127.0.0.1", 14540)


@dataclass(frozen=True)
class EndpointConfig:
    """``transport``: 'udp' (send to remote_host:remote_port from local_port) or 'pty'."""

    transport: str = "udp"
    local_port: int = PX4_SITL_LOCAL_PORT
    remote_host: str = PX4_SITL_REMOTE[0]
    remote_port: int = PX4_SITL_REMOTE[1]
    tick_s: float = 0.002


class MockEndpoint:
    """Serve one SitlMock in real time.  ``await start()``, then ``await run(duration_s)``, ``close()``."""

    def __init__(self, mock: SitlMock, config: EndpointConfig = EndpointConfig(), *,
                 clock: Callable[[], float] = time.monotonic, seed: Optional[int] = None):
        self.mock = mock
        self.config = config
        self.clock = clock
        rng = np.random.default_rng(mock.scenario.seed + 104729 if seed is None else seed)
        up_rng, down_rng = rng.spawn(2)
        self.uplink = Impairment(mock.scenario.link.uplink, up_rng)
        self.downlink = Impairment(mock.scenario.link.downlink, down_rng)
        self.transport = None
        self.t0: Optional[float] = None
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._stop = asyncio.Event()
        self.late_ticks = 0

    @property
    def address(self) -> str:
        """Where the companion should connect (a PTY path, or the UDP port PX4 sends from)."""
        t = self.transport
        if isinstance(t, PtyTransport):
            return t.slave_path or ""
        if t is not None and t.local_address:
            return f"{t.local_address[0]}:{t.local_address[1]}"
        return ""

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
        self.t0 = self.clock()

    def _now(self) -> float:
        return self.clock() - self.t0

    def _on_bytes(self, data: bytes, t_recv: float) -> None:
        t = t_recv - self.t0
        for t_arrive, chunk in self.uplink.schedule(data, t):
            delay = t_arrive - t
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
        tick = self.config.tick_s
        next_deadline = self.clock()
        while not self._stop.is_set():
            now = self._now()
            if duration_s is not None and now >= duration_s:
                break
            for t_send, frame in self.mock.advance(now):
                for t_arrive, chunk in self.downlink.schedule(frame, t_send):
                    delay = t_arrive - now
                    if delay <= 0.0:
                        self._send(chunk)
                    else:
                        self._loop.call_later(delay, self._send, chunk)
            next_deadline += tick
            wait = next_deadline - self.clock()
            if wait < -0.05:  # far behind (machine busy): resynchronise instead of bursting
                self.late_ticks += 1
                next_deadline = self.clock()
                wait = 0.0
            await asyncio.sleep(max(wait, 0.0))

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
