"""Yaw: shortest-angle errors and unwrapping (property tests)."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from nrd.control.yaw import YawUnwrapper, yaw_error
from nrd.core.frames import wrap_pi

angles = st.floats(-1e3, 1e3)


@given(r=angles, y=angles)
def test_error_is_shortest_and_equivalent(r, y):
    e = yaw_error(r, y)
    assert -math.pi <= e < math.pi
    k = (r - y - e) / (2 * math.pi)  # differs from r - y by whole turns
    assert abs(k - round(k)) < 1e-9


@given(y=angles, turns=st.integers(-20, 20), small=st.floats(-3.0, 3.0))
def test_multi_turn_reference(y, turns, small):
    assert yaw_error(y + small + 2 * math.pi * turns, y) == pytest.approx(small, abs=1e-9)


@given(start=st.floats(-10, 10), rate=st.floats(-30, 30))
def test_unwrapper_recovers_continuous_yaw(start, rate):
    dt = 0.02  # 50 Hz: |rate dt| < pi
    u = YawUnwrapper()
    for k in range(200):
        truth = start + rate * k * dt
        out = u.update(wrap_pi(truth))
    assert out - (start + rate * 199 * dt) == pytest.approx(round((out - truth) / (2 * math.pi)) * 2 * math.pi, abs=1e-6)
    # offset is a whole number of turns fixed by the first sample, and zero when starting in range
    if -math.pi <= start < math.pi:
        assert out == pytest.approx(truth, abs=1e-6)


def test_unwrapper_rejects_nan():
    with pytest.raises(ValueError, match="not finite"):
        YawUnwrapper().update(float("nan"))
