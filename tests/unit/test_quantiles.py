"""nrd.core.quantiles and the daemon's bounded metrics (issue #14: per-tick lists grew 27 kB/s)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from nrd.core.quantiles import BoundedQuantiles, linear_percentiles
from nrd.daemon.metrics import FlightMetrics


def test_exact_up_to_the_cap_as_numpy():
    rng = np.random.default_rng(1)
    v = rng.lognormal(0.0, 1.0, 5000)
    q = BoundedQuantiles(exact_cap=10_000)
    for x in v:
        q.add(x)
    q.add(float("nan"))
    q.add(float("inf"))  # skipped
    assert q.exact and q.count == 5000
    assert q.summary() == {"median": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99))}


_FINITE = st.floats(-1e9, 1e9, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(_FINITE | st.sampled_from([0.0, -0.0, 1.0, 1e-300, 5e-324]), min_size=1, max_size=80),
       st.lists(st.floats(0.0, 1.0) | st.sampled_from([0.0, 0.5, 0.99, 1.0]), min_size=1, max_size=4))
@example(values=[0.0] * 8 + [-0.0] + [0.0] * 5 + [-0.0, 0.0], qs=[0.375])  # the ties' order: numpy's partition points
def test_linear_percentiles_are_numpys_bit_for_bit(values, qs):
    """One partition (the checkpoint's) against np.percentile itself, exactly: ties, signed zeros, subnormals,
    one sample, q at 0 and 1 and between."""
    arr = np.array(values, dtype=float)
    got = linear_percentiles(arr, qs)
    want = [float(np.percentile(arr, 100.0 * q)) for q in qs]
    assert [v.hex() for v in got] == [w.hex() for w in want], (got, want)
    assert arr.tolist() == values  # the input is not reordered


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**16), sigma=st.floats(0.1, 3.0), n=st.integers(3000, 20000))
def test_past_the_cap_within_half_a_percent_of_the_exact_percentile(seed, sigma, n):
    v = np.random.default_rng(seed).lognormal(1.0, sigma, n)
    q = BoundedQuantiles(exact_cap=1000)
    for x in v:
        q.add(x)
    assert not q.exact and q.count == n
    for p in (0.5, 0.99):
        exact = np.sort(v)[int(math.floor(p * (n - 1)))]  # the sample at that rank, a second way
        assert q.quantile(p) == pytest.approx(exact, rel=0.0051)


def test_memory_is_fixed_after_the_cap_and_zero_or_negative_values_count():
    q = BoundedQuantiles(exact_cap=100)
    for i in range(1000):
        q.add(-1.0 if i % 2 else 0.0)
    assert q.quantile(0.5) == 0.0 and q._bins.nbytes < 20_000
    assert BoundedQuantiles().summary() == {"median": None, "p99": None}


def test_streamed_rmse_is_the_rmse_of_the_samples_after_the_transient():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 30.0, 0.01)
    p = rng.normal(0.0, 0.1, (t.size, 3))
    r = rng.normal(0.0, 0.1, (t.size, 3))
    m = FlightMetrics(transient_s=5.0)
    for k in range(t.size):
        m.tracking(t[k], p[k], r[k], None)
    keep = t >= 5.0
    e = p[keep] - r[keep]
    rmse, axes = m.rmse()
    assert rmse == pytest.approx(math.sqrt(np.mean(np.sum(e * e, axis=1))), rel=1e-12)
    assert axes["y"] == pytest.approx(math.sqrt(np.mean(e[:, 1] ** 2)), rel=1e-12)
    assert m.summary()["rmse_m"] == round(rmse, 4)
    with pytest.raises(ValueError, match="pass transient_s when they are made"):
        m.summary(3.0)


def test_a_summary_that_fails_leaves_nothing_that_stops_add(monkeypatch):
    """The percentiles read a copy of the samples: a failure while they are computed, its traceback kept (as a
    log record or a profiler keeps frames), must not pin the sample array, whose next add() would otherwise raise
    BufferError inside the control loop."""
    import nrd.core.quantiles as mod

    q = BoundedQuantiles()
    for v in (1.0, 2.0, 3.0):
        q.add(v)

    def boom(values, qs):
        raise MemoryError("no room")

    monkeypatch.setattr(mod, "linear_percentiles", boom)
    try:
        q.summary()
    except MemoryError as exc:
        kept = exc  # its traceback holds the frames, and what they hold
    monkeypatch.undo()
    for v in range(5000):  # the array grows (reallocates) under the kept traceback
        q.add(float(v))
    assert kept.__traceback__ is not None
    assert q.count == 5003
    assert q.summary()["median"] == float(np.median([1.0, 2.0, 3.0, *range(5000)]))
