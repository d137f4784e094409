"""In-memory lockstep link: two endpoints on a simulated clock, one Impairment per direction.

Carries the exact bytes handed to :meth:`MemoryEndpoint.send` (MAVLink frames from
the real codec on both sides).  Time is whatever the caller passes: ``send(data,
t)`` schedules the bytes through that direction's :class:`Impairment`;
``deliver(until_t)`` returns everything that has arrived at the endpoint by
``until_t`` (inclusive), ordered by delivery time and, for equal times, by the
order it was scheduled (stable).  A frame scheduled at a time the receiver has
already passed is returned by its next ``deliver`` call with its own timestamp.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .impairment import Impairment, ImpairmentConfig

__all__ = ["MemoryLink", "MemoryEndpoint", "MemoryCounters"]


@dataclass
class MemoryCounters:
    frames_sent: int = 0
    bytes_sent: int = 0
    chunks_delivered: int = 0
    bytes_delivered: int = 0


class _Direction:
    """A priority queue of (t_deliver, insertion order, bytes) fed through an Impairment."""

    def __init__(self, impairment: Impairment) -> None:
        self.impairment = impairment
        self.heap: list[tuple[float, int, bytes]] = []
        self.order = 0

    def push(self, data: bytes, t: float) -> None:
        for t_del, chunk in self.impairment.schedule(data, t):
            heapq.heappush(self.heap, (t_del, self.order, chunk))
            self.order += 1


class MemoryEndpoint:
    """One side of a :class:`MemoryLink`: ``send`` towards the peer, ``deliver`` what arrived."""

    def __init__(self, name: str, tx: _Direction, rx: _Direction) -> None:
        self.name = name
        self._tx = tx
        self._rx = rx
        self.counters = MemoryCounters()

    def send(self, data: bytes, t: float) -> None:
        """Send ``data`` (bytes-like, copied) at simulated time ``t``."""
        data = bytes(data)
        self.counters.frames_sent += 1
        self.counters.bytes_sent += len(data)
        self._tx.push(data, float(t))

    def deliver(self, until_t: float) -> list[tuple[float, bytes]]:
        """Chunks arrived by ``until_t`` (inclusive), in delivery order, stable for equal times."""
        heap = self._rx.heap
        out: list[tuple[float, bytes]] = []
        while heap and heap[0][0] <= until_t:
            t, _, data = heapq.heappop(heap)
            out.append((t, data))
        self.counters.chunks_delivered += len(out)
        self.counters.bytes_delivered += sum(len(d) for _, d in out)
        return out

    def next_delivery_time(self) -> Optional[float]:
        """Earliest pending arrival at this endpoint (None when nothing is in flight)."""
        return self._rx.heap[0][0] if self._rx.heap else None

    @property
    def in_flight(self) -> int:
        """Chunks scheduled towards this endpoint and not yet delivered."""
        return len(self._rx.heap)

    @property
    def impairment_out(self) -> Impairment:
        """The impairment applied to what this endpoint sends (its counters are the link's)."""
        return self._tx.impairment


class MemoryLink:
    """Endpoints ``a`` and ``b``; ``a_to_b`` / ``b_to_a`` impair each direction independently.

    ``rng`` seeds both directions through two independent child generators
    (``rng.spawn(2)``); it may be omitted only when both directions are the identity.
    """

    def __init__(
        self,
        a_to_b: Optional[ImpairmentConfig] = None,
        b_to_a: Optional[ImpairmentConfig] = None,
        *,
        rng: Optional[np.random.Generator] = None,
    ) -> None:
        a_to_b = a_to_b or ImpairmentConfig()
        b_to_a = b_to_a or ImpairmentConfig()
        if rng is None:
            if not (a_to_b.is_identity and b_to_a.is_identity):
                raise ValueError("an impaired MemoryLink needs a seeded numpy Generator: rng=np.random.default_rng(seed)")
            rng_ab = rng_ba = None
        else:
            rng_ab, rng_ba = rng.spawn(2)
        ab = _Direction(Impairment(a_to_b, rng_ab))
        ba = _Direction(Impairment(b_to_a, rng_ba))
        self.a = MemoryEndpoint("a", ab, ba)
        self.b = MemoryEndpoint("b", ba, ab)
