"""Injected clocks: the only way nrd's daemon learns the time.

* :class:`WallClock` -- ``time.monotonic`` and ``asyncio.sleep``: flying for real.
* :class:`SimClock` -- simulated time for lockstep: ``sleep_until(t)`` first lets the
  simulated world (sitl_mock and the link) run up to ``t`` through the ``world``
  callback, then sets the time to ``t`` and returns at once.  A 30 s mission takes
  as long as its computation.
* :class:`SharedSimClock` -- simulated time for several tasks at once (a fleet in lockstep):
  time moves to the earliest deadline only once every participant sleeps.
"""

from __future__ import annotations

import asyncio
import heapq
import time
from typing import Callable, Optional, Protocol

__all__ = ["SupportsNow", "Clock", "Wake", "WallClock", "SimClock", "SharedSimClock"]


class SupportsNow(Protocol):
    """Anything with ``now()`` in seconds: what pure modules that only read the time accept."""

    def now(self) -> float: ...


class Clock(SupportsNow, Protocol):
    """A clock the daemon can sleep on: wall time or simulated time."""

    async def sleep_until(self, t: float, wake: Optional[asyncio.Event] = None) -> None:
        """Return at ``t``, or earlier as soon as ``wake`` is set (it is then cleared)."""


class Wake:
    """A flag one waiter sleeps on: :meth:`set` (an I/O callback: a pose arrived) ends a pending
    :meth:`WallClock.sleep_until` in one event-loop hop.

    An ``asyncio.Event`` waited with a timeout (``asyncio.wait_for``) takes three hops -- the inner
    task, wait_for's release callback, the waiting task -- each a pass of the selector: latency on the
    pose-to-command path.  Here ``set`` resolves the sleeper's own future, whose deadline is a plain
    ``call_later`` timer.  ``SimClock`` reads it like an Event (``is_set`` / ``clear``)."""

    __slots__ = ("_flag", "_future")

    def __init__(self) -> None:
        self._flag = False
        self._future: Optional[asyncio.Future] = None

    def set(self) -> None:
        self._flag = True
        fut = self._future
        if fut is not None and not fut.done():
            fut.set_result(None)

    def is_set(self) -> bool:
        return self._flag

    def clear(self) -> None:
        self._flag = False


def _resolve(fut: asyncio.Future) -> None:
    if not fut.done():
        fut.set_result(None)


class WallClock:
    """Monotonic wall time, seconds.

    ``sleep_until`` sleeps in the event loop until ``spin_s`` before the deadline
    (asyncio's timer wakes up to ~1 ms late: its timeouts are rounded to the
    selector's millisecond resolution), then yields and re-checks until the deadline.
    Measured at 100 Hz on this machine: deadline jitter p99 2.2 ms with a bare
    ``asyncio.sleep``, 0.7 ms with a 1.5 ms spin (nrd bench loop).
    """

    def __init__(self, source: Callable[[], float] = time.monotonic, spin_s: float = 0.0015):
        self._source = source
        self.spin_s = float(spin_s)

    def now(self) -> float:
        return self._source()

    async def sleep_until(self, t: float, wake: Optional[asyncio.Event] = None) -> None:
        src = self._source
        if isinstance(wake, Wake):  # one event-loop hop from set() to the return
            if not wake.is_set():
                loop = asyncio.get_running_loop()
                fut = loop.create_future()
                wake._future = fut
                timer = loop.call_later(max(t - src(), 0.0), _resolve, fut)
                try:
                    await fut
                finally:
                    timer.cancel()
                    wake._future = None
            wake.clear()
            return
        if wake is not None:  # event-driven: the I/O callback that sets ``wake`` ends the wait at once
            if not wake.is_set():
                try:
                    await asyncio.wait_for(wake.wait(), timeout=max(t - src(), 0.0))
                except asyncio.TimeoutError:
                    pass
            wake.clear()
            return
        delay = t - src() - self.spin_s
        if delay > 0.0:
            await asyncio.sleep(delay)
        while src() < t:  # the last stretch: yield to the loop (I/O callbacks still run) and re-check
            await asyncio.sleep(0)


class SimClock:
    """Simulated seconds; ``world(t)`` advances everything outside the daemon to ``t``.

    With a ``wake`` event the world advances in ``step_s`` increments and the
    sleep ends at the first increment after which the event is set (what the
    I/O callbacks do in real time).
    """

    def __init__(self, t0: float = 0.0, world: Optional[Callable[[float], None]] = None, step_s: float = 0.001):
        self._t = float(t0)
        self.world = world
        self.step_s = float(step_s)

    def now(self) -> float:
        return self._t

    async def sleep_until(self, t: float, wake: Optional[asyncio.Event] = None) -> None:
        if wake is not None:
            while self._t < t and not wake.is_set():
                nxt = min(t, self._t + self.step_s)
                if self.world is not None:
                    self.world(nxt)
                self._t = nxt
            wake.clear()
        elif t > self._t:
            if self.world is not None:
                self.world(t)
            self._t = t
        await asyncio.sleep(0)


class SharedSimClock:
    """Simulated seconds shared by ``participants`` tasks (a fleet's daemons in lockstep, one event loop).

    The rule: time stands still while any participant runs; once every participant sleeps, ``world(t)``
    advances everything outside the daemons to the earliest deadline t, the time becomes t, and every
    sleeper due at t wakes (in the order it went to sleep).  A sleep until now or earlier returns at once
    (after a yield).  A participant must :meth:`join` before the first one sleeps and :meth:`leave` when it
    ends (else the others wait for it forever).  ``wake``: the sleep also ends at the first ``step_s``
    increment after which the flag is set, as :class:`SimClock`.
    """

    def __init__(self, t0: float = 0.0, world: Optional[Callable[[float], None]] = None, step_s: float = 0.001):
        self._t = float(t0)
        self.world = world
        self.step_s = float(step_s)
        self.participants = 0
        self._sleepers: list = []  # heap of (deadline, sequence, future)
        self._seq = 0
        self._advance_pending = False

    def now(self) -> float:
        return self._t

    def join(self) -> None:
        self.participants += 1

    def leave(self) -> None:
        self.participants -= 1
        self._schedule_advance()

    def _schedule_advance(self) -> None:
        """:meth:`_advance` once the running task has yielded: the sleepers it wakes then run in the order they went
        to sleep (the last one to sleep does not run first)."""
        if not self._advance_pending:
            self._advance_pending = True
            asyncio.get_running_loop().call_soon(self._advance)

    async def sleep_until(self, t: float, wake: Optional[asyncio.Event] = None) -> None:
        while True:
            if wake is not None and wake.is_set():
                wake.clear()
                return
            target = float(t) if wake is None else min(float(t), self._t + self.step_s)
            if target <= self._t:
                await asyncio.sleep(0)
                if wake is not None:
                    wake.clear()
                return
            fut = asyncio.get_running_loop().create_future()
            self._seq += 1
            heapq.heappush(self._sleepers, (target, self._seq, fut))
            self._schedule_advance()
            await fut
            if wake is None or self._t >= t:
                if wake is not None:
                    wake.clear()
                return

    def _advance(self) -> None:
        """Every participant asleep: move to the earliest deadline and wake whoever is due then."""
        self._advance_pending = False
        heap = self._sleepers
        if any(f.done() for _, _, f in heap):  # a cancelled sleeper is not asleep: forget it
            heap[:] = [e for e in heap if not e[2].done()]
            heapq.heapify(heap)
        if not heap or len(heap) < self.participants:
            return
        t_next = heap[0][0]
        if t_next > self._t:
            if self.world is not None:
                self.world(t_next)
            self._t = t_next
        while heap and heap[0][0] <= self._t:
            _, _, fut = heapq.heappop(heap)
            if not fut.done():
                fut.set_result(None)
