"""Summary statistics for benchmarks: medians and tail percentiles, never means alone."""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["summarize"]


def summarize(samples: Sequence[float], digits: int = 3) -> dict[str, float]:
    """{median, p99, max, n} of a sample (nearest-rank percentiles, 'linear' interpolation)."""
    a = np.asarray(samples, dtype=float)
    if a.size == 0:
        raise ValueError("no samples to summarize")
    return {
        "median": round(float(np.median(a)), digits),
        "p99": round(float(np.percentile(a, 99)), digits),
        "max": round(float(a.max()), digits),
        "n": int(a.size),
    }
