"""nrd bench soak: the sampling and the slope, on a short flight (the 1 h soak is docs/soak.md)."""

from __future__ import annotations

import pytest

from nrd.bench.soak import _slope_kb_per_min, render_markdown, run_soak


def test_the_slope_is_the_least_squares_line():
    t = [0.0, 10.0, 20.0, 30.0]
    assert _slope_kb_per_min(t, [100.0 + 2.0 * x for x in t]) == pytest.approx(120.0)  # 2 kB/s = 120 kB/min
    assert _slope_kb_per_min(t[:2], [1.0, 2.0]) is None


@pytest.mark.slow
def test_a_short_soak_reports_flat_memory_and_fds():
    r = run_soak(20.0, traj="hover", sample_s=0.2)
    assert r["outcome"] == "completed" and r["samples"] >= 3 and r["fds_max"] < 32
    assert r["rss_kb_max"] < 400_000  # a bound far above the ~110 MB measured, far below any leak of note
    assert "RSS after start-up" in render_markdown(r)
