"""closest_approach against dense sampling of |d + w t|, its symmetries and invariances, closed-form cases;
breaches and min_pair_distance: pair order, guard, degenerate inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.fleet.separation import Breach, breaches, closest_approach, min_pair_distance

vec = st.tuples(*[st.floats(-5.0, 5.0)] * 3)
horizon = st.floats(0.0, 5.0)


@settings(max_examples=150, deadline=None)
@given(pa=vec, va=vec, pb=vec, vb=vec, h=horizon)
def test_against_dense_sampling(pa, va, pb, vb, h):
    d_min, t_at = closest_approach(pa, va, pb, vb, h)
    n = 20001
    ts = np.linspace(0.0, h, n)
    d = np.array(pb) - np.array(pa)
    w = np.array(vb) - np.array(va)
    dist = np.linalg.norm(d[None, :] + ts[:, None] * w[None, :], axis=1)
    step = h / (n - 1)
    assert 0.0 <= t_at <= h
    assert d_min == pytest.approx(np.linalg.norm(d + w * t_at), rel=1e-12, abs=1e-12)  # it is at t_at
    assert d_min <= dist.min() * (1 + 1e-9) + 1e-12  # no sample beats it
    assert dist.min() <= d_min + np.linalg.norm(w) * step / 2 + 1e-12  # the sampling resolution


@settings(max_examples=80, deadline=None)
@given(pa=vec, va=vec, pb=vec, vb=vec, h=horizon, shift=vec, u=vec)
def test_symmetry_and_invariances(pa, va, pb, vb, h, shift, u):
    ref = closest_approach(pa, va, pb, vb, h)
    assert closest_approach(pb, vb, pa, va, h) == pytest.approx(ref, rel=1e-12, abs=1e-12)
    moved = closest_approach(np.add(pa, shift), va, np.add(pb, shift), vb, h)
    assert moved[0] == pytest.approx(ref[0], rel=1e-9, abs=1e-9)
    # a common velocity: w unchanged, so the relative motion and the answer are too (up to round-off in w)
    both = closest_approach(pa, np.add(va, u), pb, np.add(vb, u), h)
    assert both[0] == pytest.approx(ref[0], rel=1e-9, abs=1e-9)
    # a velocity given to one of them only does matter: with b moving as a does, they never close
    alone = closest_approach(pa, va, pb, va, h)
    assert alone == (pytest.approx(math.dist(pa, pb), rel=1e-12), 0.0)
    if ref[1] > 0.0:  # closing: the relative motion made them nearer
        assert ref[0] < alone[0] + 1e-12


def test_closed_forms():
    # parallel motion (w = 0): the distance never changes, t* = 0
    assert closest_approach((0, 0, 0), (1, 2, 3), (3, 4, 0), (1, 2, 3), 10.0) == (5.0, 0.0)
    # head-on closing at 2 m/s from 10 m: contact at 5 s; a 2 s horizon sees 6 m at its end
    assert closest_approach((0, 0, 0), (1, 0, 0), (10, 0, 0), (-1, 0, 0), 10.0) == (0.0, 5.0)
    assert closest_approach((0, 0, 0), (1, 0, 0), (10, 0, 0), (-1, 0, 0), 2.0) == (6.0, 2.0)
    # opening: the closest is now
    assert closest_approach((0, 0, 0), (-1, 0, 0), (10, 0, 0), (1, 0, 0), 5.0) == (10.0, 0.0)
    # crossing at right angles, offset by 1 m in height: min 1 m at 3 s
    d, t = closest_approach((-3, 0, 0), (1, 0, 0), (0, -3, -1), (0, 1, 0), 10.0)
    assert (d, t) == (pytest.approx(1.0), pytest.approx(3.0))
    assert closest_approach((0, 0, 0), (1, 0, 0), (10, 0, 0), (-1, 0, 0), 0.0) == (10.0, 0.0)


def test_breaches_pairs_sorted_and_guarded():
    states = {
        "c": ((0.0, 0.0, -1.0), (0.0, 0.0, 0.0)),
        "a": ((2.0, 0.0, -1.0), (-1.0, 0.0, 0.0)),  # closes on c: contact in 2 s
        "b": ((10.0, 0.0, -1.0), (0.0, 0.0, 0.0)),
    }
    found = breaches(states, guard_m=0.5, horizon_s=1.0)
    assert found == []  # 1 m at the horizon: not below 0.5
    found = breaches(states, guard_m=0.5, horizon_s=3.0)
    assert found == [Breach("a", "c", 2.0, 0.0, 2.0)]
    found = breaches(states, guard_m=20.0, horizon_s=3.0)
    assert [(br.a, br.b) for br in found] == [("a", "b"), ("a", "c"), ("b", "c")]
    assert breaches({"only": ((0, 0, 0), (0, 0, 0))}, 1.0, 1.0) == []


def test_min_pair_distance():
    assert min_pair_distance({}) == (math.inf, "", "")
    assert min_pair_distance({"x": (0, 0, 0)}) == (math.inf, "", "")
    d, a, b = min_pair_distance({"z": (0, 0, 0), "y": (3, 4, 0), "x": (0, 0, 2)})
    assert (d, a, b) == (2.0, "x", "z")
    assert min_pair_distance({"b": (0, 0, 0), "a": (1, 0, 0), "c": (2, 0, 0)}) == (1.0, "a", "b")  # tie: first


@pytest.mark.parametrize("call, match", [
    (lambda: closest_approach((0, 0), (0, 0, 0), (1, 0, 0), (0, 0, 0), 1.0), "p_a must be 3 numbers"),
    (lambda: closest_approach((0, 0, 0), (0, math.nan, 0), (1, 0, 0), (0, 0, 0), 1.0), "v_a must be finite"),
    (lambda: closest_approach((0, 0, 0), (0, 0, 0), (1, 0, 0), (0, 0, 0), -1.0), "horizon_s must be a finite"),
    (lambda: breaches({"a": (0, 0, 0)}, 1.0, 1.0), r"states\['a'\] must be \(pos_ned_m, vel_ned_mps\)"),
    (lambda: breaches({"a": ((0, 0, 0), "fast")}, 1.0, 1.0), r"states\['a'\] velocity must be 3 numbers"),
    (lambda: breaches({}, math.inf, 1.0), "guard_m must be a finite number >= 0 m"),
    (lambda: min_pair_distance({"a": None}), r"positions\['a'\] must be 3 numbers"),
])
def test_bad_inputs_are_clear_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()
