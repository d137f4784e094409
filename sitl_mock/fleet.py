"""Several mock vehicles in one process: K :class:`sitl_mock.endpoint.MockEndpoint` on one real-time loop, and one
motion-capture server streaming every vehicle's rigid body.

* Ticking: one loop advances every mock to the same mock time on the same absolute 2 ms deadlines (one sleep per
  tick for the fleet, not per vehicle), so their clocks, capture grids and truth logs share one time base; each
  vehicle keeps its own UDP socket, link impairments and scenario events (:meth:`MockEndpoint.step`).
* Motion capture: each vehicle's :class:`sitl_mock.mocap.model.MocapModel` (its scenario's noise, latency and
  events, its own random stream) watches its own true body; the frames of one capture instant (the same frame
  number on the shared grid) go out together as one multi-body frame (:func:`sitl_mock.mocap.model.group_captures`:
  sent when its last body is due, in capture order), as Motive and QTM send every rigid body in one frame.  A body
  its model dropped is absent from that NatNet frame (the client sees no frame of it) and all NaN in that QTM frame
  (QTM's fixed body list: the client sees it untracked).
* The vehicles must share the scenario's ``clock_rate``, and with mocap its ``rate_hz`` and stream frame (one
  capture grid, one world frame): a mismatch is a ValueError naming it.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from typing import Callable, Optional, Sequence

from sitl_mock.endpoint import MockEndpoint, run_on_deadlines
from sitl_mock.mocap import group_captures, make_server, server_address

__all__ = ["FleetEndpoint", "check_fleet"]


def check_fleet(endpoints: Sequence[MockEndpoint]) -> None:
    """ValueError naming the first thing the vehicles of one fleet must share and do not (module docstring)."""
    if not endpoints:
        raise ValueError("a fleet needs at least one vehicle")
    first = endpoints[0]
    for i, ep in enumerate(endpoints[1:], 1):
        if ep.mock.scenario.clock_rate != first.mock.scenario.clock_rate:
            raise ValueError(f"vehicle {i}'s scenario has clock_rate {ep.mock.scenario.clock_rate:g}, vehicle 0's "
                             f"{first.mock.scenario.clock_rate:g}: one process runs one clock; give every vehicle "
                             "the same clock_rate")
    models = [ep.mocap_model for ep in endpoints]
    if all(m is None for m in models):
        return
    if any(m is None for m in models):
        raise ValueError("either every vehicle of a fleet streams mocap or none does")
    m0 = models[0]
    names, ids = set(), set()
    for i, m in enumerate(models):
        if m.config.rate_hz != m0.config.rate_hz:
            raise ValueError(f"vehicle {i}'s mocap rate_hz is {m.config.rate_hz:g}, vehicle 0's "
                             f"{m0.config.rate_hz:g}: one mocap system captures every body on one grid")
        if m.frame != m0.frame:
            raise ValueError(f"vehicle {i}'s mocap frame is {m.frame}, vehicle 0's {m0.frame}: one mocap system "
                             "streams one world frame")
        if m.config.body_name in names or m.config.body_id in ids:
            raise ValueError(f"vehicle {i}'s rigid body {m.config.body_name!r} (id {m.config.body_id}) repeats a "
                             "name or id: give every vehicle its own (--mocap-bodies)")
        names.add(m.config.body_name)
        ids.add(m.config.body_id)


class FleetEndpoint:
    """Serve ``endpoints`` (built with ``serve_mocap=False``) in real time.  ``await start()``, then
    ``await run(duration_s)``, ``close()``; ``mocap``: None, 'natnet' or 'qtm' (one server on 127.0.0.1:
    ``mocap_port``, 0 = ephemeral, with every vehicle's body in vehicle order)."""

    def __init__(self, endpoints: Sequence[MockEndpoint], *, mocap: Optional[str] = None, mocap_port: int = 0,
                 clock: Callable[[], float] = time.monotonic, tick_s: float = 0.002):
        self.endpoints = list(endpoints)
        check_fleet(self.endpoints)
        if any(ep.mocap_server is not None for ep in self.endpoints):
            raise ValueError("a fleet's vehicles share one mocap server: build their endpoints with serve_mocap=False")
        self.clock = clock
        self.tick_s = float(tick_s)
        self._rate = float(self.endpoints[0].mock.scenario.clock_rate)
        self.mocap_server = None
        if mocap is not None:
            if any(ep.mocap_model is None for ep in self.endpoints):
                raise ValueError("mocap needs every vehicle's endpoint built with its mocap protocol")
            self.mocap_server = make_server(mocap, [ep.mocap_model.config for ep in self.endpoints], mocap_port)
        self.t0: Optional[float] = None
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._stop = asyncio.Event()
        self.late_ticks = 0
        self._mocap_queue: deque = deque()  # (send time, frames of one capture), in capture order
        self._mocap_timer: Optional[asyncio.TimerHandle] = None

    @property
    def mocap_address(self) -> str:
        """"127.0.0.1:PORT" of the mocap server ('' when none is up)."""
        return server_address(self.mocap_server)

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        for ep in self.endpoints:
            await ep.start()
        if self.mocap_server is not None:
            await self.mocap_server.start()
        self.t0 = self.clock()
        for ep in self.endpoints:  # one time base: mock time 0 is the same instant for every vehicle
            ep.t0 = self.t0

    def stop(self) -> None:
        self._stop.set()

    async def run(self, duration_s: Optional[float] = None) -> None:
        """Tick every vehicle until ``duration_s`` of mock time (None: until :meth:`stop`)."""
        await run_on_deadlines(self, self._now, self.step, duration_s)

    def _now(self) -> float:
        return (self.clock() - self.t0) * self._rate

    def step(self, now: float) -> None:
        """One tick of every vehicle at mock time ``now``, then the mocap frames captured."""
        for ep in self.endpoints:
            ep.step(now)
        if self.mocap_server is not None:
            self._mocap_step(now)

    def _mocap_step(self, now: float) -> None:
        """Every body's frames captured up to now, one multi-body frame per capture, queued and sent in capture order
        when its last body is due (a frame never overtakes an earlier one still waiting for its timer)."""
        queue = self._mocap_queue
        for group in group_captures([ep.mocap_frames() for ep in self.endpoints]):
            queue.append((max(f.t_send_s for f in group), group))
        send = self.mocap_server.send_group
        while queue and queue[0][0] <= now:
            send(queue.popleft()[1])
        self._arm_mocap_timer(now)

    def _arm_mocap_timer(self, now: float) -> None:
        queue = self._mocap_queue
        if queue and self._mocap_timer is None:
            self._mocap_timer = self._loop.call_later((queue[0][0] - now) / self._rate, self._mocap_due)

    def _mocap_due(self) -> None:
        """The head frame's send time: it goes (the loop may wake a little early), then every other one due."""
        self._mocap_timer = None
        queue = self._mocap_queue
        if not queue or self.mocap_server is None:
            return
        now = self._now()
        send = self.mocap_server.send_group
        send(queue.popleft()[1])
        while queue and queue[0][0] <= now:
            send(queue.popleft()[1])
        self._arm_mocap_timer(now)

    def close(self) -> None:
        if self._mocap_timer is not None:
            self._mocap_timer.cancel()
            self._mocap_timer = None
        if self.mocap_server is not None:
            self.mocap_server.close()
        for ep in self.endpoints:
            ep.close()
