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
from typing import Optional

import numpy as np

__all__ = ["EXACT_CAP", "REL_BIN", "LO", "HI", "BoundedQuantiles"]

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
        if self.count == 0:
            return None
        if self._exact is not None:
            return float(np.percentile(np.frombuffer(self._exact, dtype=float), 100.0 * q))
        rank = q * (self.count - 1)  # 0-based, as numpy's linear interpolation
        cum = np.cumsum(self._bins)
        i = int(np.searchsorted(cum, math.floor(rank) + 1))
        return self._value(i)

    def summary(self) -> dict[str, Optional[float]]:
        return {"median": self.quantile(0.5), "p99": self.quantile(0.99)}
