"""Median and p99 of an unbounded stream in bounded memory.  Pure.

The first :data:`EXACT_CAP` finite samples are kept and summarised exactly (numpy's linear-interpolation
percentiles, as :func:`nrd.records.flightlog.summarize_samples`): 30,000 samples are 5 min at 100 Hz, 240 kB.
Past that they are folded into a log-spaced histogram and every further sample only increments a bin: bins of
relative width :data:`REL_BIN` (1 %) from :data:`LO` to :data:`HI`, one bin below (values < LO, zero and
negatives included, reported as 0) and one above (reported as HI).  A percentile is then the geometric centre of
the bin holding that rank: within 0.5 % of the exact value for positive samples in [LO, HI].  Memory: 2,320
counters, whatever the flight's length.
"""

from __future__ import annotations

import math
from array import array
from typing import Optional, Sequence

import numpy as np

__all__ = ["EXACT_CAP", "REL_BIN", "LO", "HI", "BoundedQuantiles", "linear_percentiles"]

EXACT_CAP = 30_000
REL_BIN = 0.01
LO, HI = 1e-3, 1e7
_LOG_STEP = math.log1p(REL_BIN)
_N_BINS = int(math.ceil(math.log(HI / LO) / _LOG_STEP))


class BoundedQuantiles:
    """Accumulate samples with :meth:`add`; :meth:`summary` gives ``{median, p99}`` (module docstring)."""

    def __init__(self, exact_cap: int = EXACT_CAP) -> None:
        self.exact_cap = int(exact_cap)
        self.count = 0
        self.max = -math.inf
        self._exact: Optional[array] = array("d")
        self._bins: Optional[np.ndarray] = None  # [below LO] + _N_BINS + [above HI]

    def add(self, v: float) -> None:
        v = float(v)
        if not math.isfinite(v):
            return
        self.count += 1
        if v > self.max:
            self.max = v
        if self._exact is not None:
            self._exact.append(v)
            if len(self._exact) > self.exact_cap:
                self._fold()
        else:
            self._bins[self._index(v)] += 1

    def _fold(self) -> None:
        self._bins = np.zeros(_N_BINS + 2, dtype=np.int64)
        for v in self._exact:
            self._bins[self._index(v)] += 1
        self._exact = None

    @staticmethod
    def _index(v: float) -> int:
        if v < LO:
            return 0
        if v >= HI:
            return _N_BINS + 1
        return 1 + min(_N_BINS - 1, int(math.log(v / LO) / _LOG_STEP))

    @staticmethod
    def _value(i: int) -> float:
        if i == 0:
            return 0.0
        if i == _N_BINS + 1:
            return HI
        return LO * math.exp((i - 1 + 0.5) * _LOG_STEP)

    @property
    def exact(self) -> bool:
        """Whether the summary is still exact (at most ``exact_cap`` samples so far)."""
        return self._exact is not None

    def quantile(self, q: float) -> Optional[float]:
        """The q-quantile (0..1); None without samples."""
        return self.quantiles((q,))[0]

    def quantiles(self, qs: Sequence[float]) -> list[Optional[float]]:
        """The q-quantiles for each q (0..1) in ``qs``, exact ones from numpy's partitions (:func:`linear_percentiles`);
        None each without samples."""
        if self.count == 0:
            return [None] * len(qs)
        if self._exact is not None:
            # a copy, never a view: while a numpy view of the array lives (held by a traceback, a profiler's frame)
            # the array cannot grow, and every later add() would raise BufferError inside the control loop
            return linear_percentiles(np.frombuffer(self._exact, dtype=float).copy(), qs)
        cum = np.cumsum(self._bins)
        # the rank 0-based, as numpy's linear interpolation
        return [self._value(int(np.searchsorted(cum, math.floor(q * (self.count - 1)) + 1))) for q in qs]

    def summary(self) -> dict[str, Optional[float]]:
        median, p99 = self.quantiles((0.5, 0.99))
        return {"median": median, "p99": p99}


def linear_percentiles(values: np.ndarray, qs: Sequence[float]) -> list[float]:
    """``float(np.percentile(values, 100 q))`` for each q in ``qs`` (fractions), bit for bit, from
    ``np.partition``: numpy's default method (Hyndman & Fan type 7): the virtual index v = (n - 1) q, its order
    statistics a = x(floor v), b = x(floor v + 1), g = v - floor v, and a + (b - a) g, or b - (b - a)(1 - g) for
    g >= 0.5 (numpy's ``_lerp``); v >= n - 1 the largest value.  Without np.percentile's per-call cost (~25 us,
    twice per summary: a checkpoint summarises ~17 streams inside the loop).  ``values`` finite, not empty.
    One ``np.partition`` at every q's points; a q whose order statistics are zero takes its own, at numpy's points
    (0, n - 1, floor v, floor v + 1): they decide which of two equal values (0.0, -0.0) is reported."""
    n = len(values)
    plan = []
    for q in qs:
        v = (n - 1) * ((100.0 * float(q)) / 100.0)
        if v >= n - 1:
            lo = hi = n - 1
            g = v + 1.0  # numpy's index there is -1: the weight is v - (-1) (a == b; it decides a signed zero)
        elif v < 0.0:
            lo = hi = 0
            g = v
        else:
            lo = int(math.floor(v))
            hi = lo + 1
            g = v - lo
        plan.append((g, lo, hi))
    out = []
    shared = np.partition(values, sorted({k for _, lo, hi in plan for k in (lo, hi)}))
    parts = {}
    for g, lo, hi in plan:
        a, b = float(shared[lo]), float(shared[hi])
        if a == 0.0 or b == 0.0:
            # equal values differ in bits only as 0.0 and -0.0: which of them lands at lo and hi depends on the
            # partition points, so here this q takes numpy's own (first and last, the two neighbours)
            kth = tuple(sorted({0, n - 1, lo, hi}))
            part = parts.get(kth)
            if part is None:
                part = parts[kth] = np.partition(values, kth)
            a, b = float(part[lo]), float(part[hi])
        d = b - a
        out.append(b - d * (1.0 - g) if g >= 0.5 else a + d * g)
    return out
