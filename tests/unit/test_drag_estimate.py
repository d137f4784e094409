"""nrd.control.drag_estimate against closed forms: a vehicle in steady level flight whose thrust balances a drag
larger than the model's (its pitch and thrust from the force balance, not from the code), hover (nothing to learn),
the bounds, and a hypothesis property of the bounds."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.control.drag_estimate import DragEstimator
from nrd.core.frames import GRAVITY_MPS2

G = GRAVITY_MPS2


def _steady(m, d_true, vx):
    """Pitch and thrust of level flight at vx (NED) against linear drag d_true: F sin(th) = -d vx, F cos(th) = m g."""
    th = math.atan2(-d_true * vx, m * G)
    return th, math.hypot(d_true * vx, m * G)


@pytest.mark.parametrize("d_model, d_true, vx", [(1.0, 3.0, 1.6), (1.0, 0.5, -1.2), (0.0, 0.25, 2.0)])
def test_the_missing_drag_is_learned_in_steady_flight(d_model, d_true, vx):
    m, w, dt = 1.0, 1.0, 0.01
    est = DragEstimator(w, m, (d_model, d_model, d_model))
    th, F = _steady(m, d_true, vx)
    for _ in range(int(20.0 / dt)):
        est.update((vx, 0.0, 0.0), 0.0, th, 0.0, F, dt)
    assert est.drag_n_per_mps[0] == pytest.approx(d_true, abs=2e-3)
    assert est.drag_n_per_mps[1] == pytest.approx(d_model, abs=1e-9)  # v_y = 0: nothing to learn there
    assert est.drag_n_per_mps[2] == pytest.approx(d_model, abs=1e-9)


def test_at_hover_nothing_is_learned_and_adapt_false_holds_the_estimate():
    est = DragEstimator(1.0, 1.2, (1.0, 1.0, 1.0))
    for _ in range(500):
        est.update((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 1.2 * G * 1.1, 0.01)  # 10 % more thrust: climbing, v still 0
    assert est.drag_n_per_mps == (1.0, 1.0, 1.0)
    th, F = _steady(1.0, 3.0, 1.6)
    for _ in range(100):
        est.update((1.6, 0.0, 0.0), 0.0, th, 0.0, F, 0.01, adapt=False)
    assert est.drag_n_per_mps == (1.0, 1.0, 1.0)


def test_the_total_drag_never_goes_negative_nor_past_the_limit():
    est = DragEstimator(2.0, 1.0, (0.5, 0.5, 0.5), limit_n_per_mps=1.0)
    th, F = _steady(1.0, 0.0, 1.5)  # no drag at all: the estimate wants -0.5
    for _ in range(3000):
        est.update((1.5, 0.0, 0.0), 0.0, th, 0.0, F, 0.01)
    assert est.drag_n_per_mps[0] == pytest.approx(0.0, abs=1e-6)
    th, F = _steady(1.0, 5.0, 1.5)  # 4.5 more than the model: held at the limit, 1.0 more
    for _ in range(3000):
        est.update((1.5, 0.0, 0.0), 0.0, th, 0.0, F, 0.01)
    assert est.drag_n_per_mps[0] == pytest.approx(1.5, abs=1e-6)


@settings(max_examples=100, deadline=None)
@given(steps=st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5), st.floats(-0.6, 0.6),
                                st.floats(-0.6, 0.6), st.floats(0.0, 30.0), st.floats(0.001, 0.05)),
                      min_size=1, max_size=60))
def test_the_estimate_stays_in_its_box(steps):
    est = DragEstimator(3.0, 1.0, (1.0, 1.0, 1.0), limit_n_per_mps=2.0)
    for vx, vy, vz, ph, th, F, dt in steps:
        d = est.update((vx, vy, vz), ph, th, 0.3, F, dt)
        assert all(0.0 - 1e-9 <= x <= 3.0 + 1e-9 for x in d)
