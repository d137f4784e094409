"""Integral control barrier functions: invariance of the box, exact zero when inactive,
both signs and both bounds, equivalence of the box and general forms, tilt barrier."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from nrd.control.barriers import TiltBarrier, box_barrier, box_limited_rate, icbf_correction
from nrd.control.nr_flow import NRConfig, NRController

LO = [0.5, -0.8, -0.8, -0.8]
HI = [27.0, 0.8, 0.8, 0.8]


def _advance(u, d, eta, alpha, dt):
    return [ui + a * dt * (di + ei) for ui, di, ei, a in zip(u, d, eta, alpha)]


box_start = st.tuples(st.floats(0.5, 27.0), st.floats(-0.8, 0.8), st.floats(-0.8, 0.8), st.floats(-0.8, 0.8))
nr_rates = st.lists(st.lists(st.floats(-1e4, 1e4), min_size=4, max_size=4), min_size=1, max_size=60)


@settings(max_examples=300, deadline=None)
@given(u0=box_start, seq=nr_rates, alpha=st.floats(1.0, 200.0), gamma=st.floats(0.05, 20.0),
       dt=st.floats(1e-4, 0.1))
def test_box_never_left_for_any_nr_sequence(u0, seq, alpha, gamma, dt):
    """Invariance of [lo, hi] in exact arithmetic; here to rounding (no clip applied)."""
    u = list(u0)
    a = [alpha] * 4
    for d in seq:
        limited = box_limited_rate(u, d, LO, HI, gamma, a, dt)
        u = [ui + ai * dt * v for ui, ai, v in zip(u, a, limited)]
        for ui, lo, hi in zip(u, LO, HI):
            tol = 1e-12 * max(1.0, abs(hi), abs(lo))
            assert lo - tol <= ui <= hi + tol


@settings(max_examples=300, deadline=None)
@given(u=box_start, d=st.lists(st.floats(-1e3, 1e3), min_size=4, max_size=4), gamma=st.floats(0.05, 20.0))
def test_eta_exactly_zero_when_no_bound_active(u, d, gamma):
    alpha, dt = [30.0] * 4, 0.01
    ge = min(gamma, 1.0 / (30.0 * dt))
    inside = all(ge * (lo - ui) <= di <= ge * (hi - ui) for ui, di, lo, hi in zip(u, d, LO, HI))
    eta = box_barrier(list(u), d, LO, HI, gamma, alpha, dt)
    if inside:
        assert eta == [0.0, 0.0, 0.0, 0.0]
    else:
        assert any(e != 0.0 for e in eta)


def test_paper_values_when_alpha_gamma_dt_below_one():
    """alpha 30, gamma 1, dt 0.01: eta = min(gamma (hi - u) - d, 0) on the upper side (Algorithm 1)."""
    u, d = [16.0, 0.7, -0.7, 0.0], [0.0, 5.0, -5.0, 0.0]
    eta = box_barrier(u, d, LO, HI, 1.0, [30.0] * 4, 0.01)
    assert eta[1] == pytest.approx(1.0 * (0.8 - 0.7) - 5.0)
    assert eta[2] == pytest.approx(1.0 * (-0.8 + 0.7) + 5.0)
    assert eta[0] == 0.0 and eta[3] == 0.0


def test_lower_thrust_bound_enforced_with_positive_thrust():
    """The printed Algorithm 1 only checks the bound on u's side of zero: thrust > 0 never sees lo."""
    u = [0.6, 0.0, 0.0, 0.0]
    for _ in range(200):
        d = [-1e5, 0.0, 0.0, 0.0]
        u = _advance(u, d, box_barrier(u, d, LO, HI, 1.0, [30.0] * 4, 0.01), [30.0] * 4, 0.01)
        assert u[0] >= 0.5 - 1e-12


def test_positive_rate_can_reach_lower_bound_and_negative_upper():
    """Crossing zero in one step cannot overshoot the opposite bound (both bounds checked always)."""
    u = [10.0, 0.05, -0.05, 0.0]
    d = [0.0, -1e6, 1e6, 0.0]
    u2 = _advance(u, d, box_barrier(u, d, LO, HI, 1.0, [30.0] * 4, 0.02), [30.0] * 4, 0.02)
    assert -0.8 <= u2[1] <= 0.8 and -0.8 <= u2[2] <= 0.8


def test_start_outside_returns_geometrically():
    """Outside the box the barrier pulls u back at rate alpha*gamma: distance shrinks by (1 - k)."""
    alpha, gamma, dt = 30.0, 1.0, 0.01
    k = alpha * gamma * dt
    u = [10.0, 2.0, 0.0, 0.0]
    for n in range(1, 30):
        d = [0.0, 0.0, 0.0, 0.0]
        u = _advance(u, d, box_barrier(u, d, LO, HI, gamma, [alpha] * 4, dt), [alpha] * 4, dt)
        assert u[1] - 0.8 == pytest.approx(1.2 * (1 - k) ** n, rel=1e-9)


class _UpperBound:
    """b = hi - u_s: the box's upper bound as a general barrier."""

    name = "upper"

    def __init__(self, s, hi):
        self.s, self.hi = s, hi

    def value(self, x, u):
        return self.hi - u[self.s]

    def grad_x(self, x, u):
        return np.zeros(9)

    def grad_u(self, x, u):
        g = np.zeros(4)
        g[self.s] = -1.0
        return g


@settings(max_examples=200, deadline=None)
@given(us=st.floats(-0.8, 0.8), d=st.floats(-100, 100))
def test_general_form_reduces_to_box_form(us, d):
    alpha, gamma, dt = 30.0, 1.0, 0.01
    u = np.array([16.0, us, 0.0, 0.0])
    eta_box = box_barrier(u.tolist(), [0.0, d, 0.0, 0.0], [-1e9, -1e9, -1e9, -1e9], [1e9, 0.8, 1e9, 1e9], gamma,
                          [alpha] * 4, dt)
    udot = np.array([0.0, alpha * d, 0.0, 0.0])
    eta_gen = icbf_correction(_UpperBound(1, 0.8), np.zeros(9), u, np.zeros(9), udot, alpha * gamma)
    assert udot[1] + eta_gen[1] == pytest.approx(alpha * (d + eta_box[1]), abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(att=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
       rates=st.lists(st.floats(-3, 3), min_size=4, max_size=4),
       udot=st.lists(st.floats(-50, 50), min_size=4, max_size=4))
def test_general_form_enforces_condition_minimally(att, rates, udot):
    bar = TiltBarrier(math.radians(20.0), k=2.0)
    x = np.array([0, 0, 0, 0, 0, 0, att[0], att[1], 0.0])
    u = np.array([16.0, *rates[1:]])
    xdot = np.zeros(9)
    xdot[6:8] = u[1:3]
    udot = np.array(udot)
    gamma = 30.0
    eta = icbf_correction(bar, x, u, xdot, udot, gamma)
    bu = bar.grad_u(x, u)
    assume(bu @ bu > 1e-6)
    bdot = bar.grad_x(x, u) @ xdot + bu @ (udot + eta)
    assert bdot + gamma * bar.value(x, u) >= -1e-9
    nominal = bar.grad_x(x, u) @ xdot + bu @ udot + gamma * bar.value(x, u)
    if nominal >= 0:
        assert np.all(eta == 0.0)
    else:  # minimal intervention: along xi, and the condition holds with equality
        assert abs(eta[1] * bu[2] - eta[2] * bu[1]) < 1e-9 * max(1.0, np.linalg.norm(eta))
        assert bdot + gamma * bar.value(x, u) == pytest.approx(0.0, abs=1e-9)


def test_tilt_barrier_keeps_tilt_inside_cone():
    """A rate command pushing roll up forever: the tilt I-CBF stops it near the 20 deg limit."""
    limit = math.radians(20.0)
    bar = TiltBarrier(limit, k=4.0)
    x = np.zeros(9)
    u = np.array([16.0, 0.0, 0.0, 0.0])
    dt = 0.001
    peak = 0.0
    for _ in range(5000):
        udot = np.array([0.0, 20.0 * (3.0 - u[1]), 0.0, 0.0])  # drive p toward 3 rad/s
        xdot = np.zeros(9)
        xdot[6:8] = u[1:3]
        udot = udot + icbf_correction(bar, x, u, xdot, udot, 40.0)
        u = u + dt * udot
        x = x + dt * xdot
        peak = max(peak, math.hypot(x[6], x[7]))
    assert peak <= limit * 1.01
    assert peak > limit * 0.9  # it is allowed to get close


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), dt=st.floats(0.001, 0.2))
def test_controller_output_always_inside_limits(seed, dt):
    """Whole controller, wild states and references, any tick length: u stays in the box exactly."""
    rng = np.random.default_rng(seed)
    c = NRController(NRConfig())
    lo, hi = c.lower, c.upper
    for _ in range(40):
        x = rng.normal(0, [3, 3, 3, 5, 5, 5, 0.5, 0.5, 3]).tolist()
        r = rng.normal(0, [5, 5, 5, 4]).tolist()
        u = c.step(x, r, dt).u
        assert all(l <= v <= h for v, l, h in zip(u, lo, hi))
