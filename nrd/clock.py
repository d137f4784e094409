"""Injected clocks: the only way nrd's daemon learns the time.

* :class:`WallClock` -- ``time.monotonic`` and ``asyncio.sleep``: flying for real.
* :class:`SimClock` -- simulated time for lockstep: ``sleep_until(t)`` first lets the
  simulated world (sitl_mock and the link) run up to ``t`` through the ``world``
  callback, then sets the time to ``t`` and returns at once.  A 30 s mission takes
  as long as its computation.
"""

from __future__ import annotations

import asyncio
import time
from typing import Callable, Optional, Protocol

__all__ = ["Clock", "WallClock", "SimClock"]


class Clock(Protocol):
    def now(self) -> float: ...

    async def sleep_until(self, t: float) -> None: ...


class WallClock:
    """Monotonic wall time, seconds."""

    def __init__(self, source: Callable[[], float] = time.monotonic):
        self._source = source

    def now(self) -> float:
        return self._source()

    async def sleep_until(self, t: float) -> None:
        delay = t - self._source()
        await asyncio.sleep(delay if delay > 0.0 else 0.0)


class SimClock:
    """Simulated seconds; ``world(t)`` advances everything outside the daemon to ``t``."""

    def __init__(self, t0: float = 0.0, world: Optional[Callable[[float], None]] = None):
        self._t = float(t0)
        self.world = world

    def now(self) -> float:
        return self._t

    async def sleep_until(self, t: float) -> None:
        if t > self._t:
            if self.world is not None:
                self.world(t)
            self._t = t
        await asyncio.sleep(0)
