"""Lockstep: sitl_mock and a companion on one simulated clock, joined by an in-memory byte link.

The link carries the exact MAVLink bytes both sides' codecs produce, through the
scenario's impairments (``link.uplink`` companion -> autopilot, ``link.downlink``
autopilot -> companion; :class:`nrd.link.memory.MemoryLink`).  Nothing reads
wall time: a 30 s mission takes as long as its computation.

The autopilot's clock may run at another rate than the companion's (the scenario's ``clock_rate``,
PX4 SITL's lockstep SIH: 0.99): the mock then lives at ``clock_rate * t`` when the companion is at
``t``; its frames leave at the companion time of their mock send time.

Use: ``bench = Lockstep(SitlMock(...))``; each companion step calls
``bench.run_until(t)`` (the autopilot simulates up to t and its frames travel
the link), then ``bench.companion_receive(t)`` for what reached the companion,
and ``bench.companion_send(data, t)`` for what it sends.
"""

from __future__ import annotations

import numpy as np

from nrd.link.memory import MemoryLink
from sitl_mock.sim import SitlMock

__all__ = ["Lockstep"]


class Lockstep:
    """A SitlMock plus the simulated link to one companion."""

    def __init__(self, mock: SitlMock, *, seed: int | None = None):
        self.mock = mock
        link_cfg = mock.scenario.link
        rng = np.random.default_rng(mock.scenario.seed + 7919 if seed is None else seed)
        self.link = MemoryLink(link_cfg.uplink, link_cfg.downlink, rng=rng)
        self.companion_end = self.link.a  # a -> b is the uplink
        self.autopilot_end = self.link.b
        self.t_s = 0.0
        self.rate = float(mock.scenario.clock_rate)

    def run_until(self, t_s: float) -> None:
        """Deliver companion bytes that arrive by ``t_s`` (each at its arrival time) and simulate to ``t_s``."""
        mock = self.mock
        k = self.rate  # x 1.0 and / 1.0 are exact: at the default rate every time is as before, bit for bit
        for t_arrive, data in self.autopilot_end.deliver(t_s):
            if k * t_arrive > mock.t_s:
                self._forward(mock.advance(k * t_arrive))
            mock.receive(data, max(k * t_arrive, mock.t_s))
        self._forward(mock.advance(k * t_s))
        self.t_s = t_s

    def _forward(self, frames) -> None:
        send = self.autopilot_end.send
        k = self.rate
        for t, data in frames:
            send(data, t / k)

    def companion_send(self, data: bytes, t_s: float) -> None:
        self.companion_end.send(data, t_s)

    def companion_receive(self, t_s: float) -> list[tuple[float, bytes]]:
        """Frames that reached the companion by ``t_s``, as (arrival time, bytes)."""
        return self.companion_end.deliver(t_s)
