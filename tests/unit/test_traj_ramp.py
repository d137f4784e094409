"""Ramp warp: tau against numerical integration of the smootherstep, its derivatives against
finite differences, C^4 (and not C^5) at t = ramp_s, and the chain rule on inners of any kind."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from nrd.trajectories import RampedTrajectory, RefSample, WaypointTrajectory, make_trajectory, ramp_warp


def smootherstep(x):
    return 35 * x**4 - 84 * x**5 + 70 * x**6 - 20 * x**7


@settings(max_examples=40, deadline=None)
@given(x=st.floats(0.0, 1.0), T=st.floats(0.2, 20.0))
def test_tau_is_the_integral_of_the_smootherstep(x, T):
    tau, d1, *_ = ramp_warp(x * T, T)
    integral, _ = quad(smootherstep, 0.0, x, epsabs=1e-14, epsrel=1e-14)
    assert tau == pytest.approx(T * integral, rel=1e-12, abs=1e-13 * T)
    assert d1 == pytest.approx(smootherstep(x), abs=1e-13)  # round-off: sum|coef| eps = 209 eps


def test_tau_after_the_ramp_and_half_ramp_offset():
    T = 3.0
    assert quad(smootherstep, 0, 1)[0] == pytest.approx(0.5, abs=1e-15)  # hence tau(T) = T/2
    for t in (3.0, 4.5, 100.0):
        assert ramp_warp(t, T) == (t - 1.5, 1.0, 0.0, 0.0, 0.0)
    assert ramp_warp(2.0, 0.0) == (2.0, 1.0, 0.0, 0.0, 0.0)


@settings(max_examples=40, deadline=None)
@given(x=st.floats(0.01, 0.99), T=st.floats(0.5, 10.0))
def test_warp_derivatives_against_finite_differences(x, T):
    # 4th-order central difference of tau^(n), h = 1e-4 T: truncation h^4 |tau^(n+5)| / 30 with
    # |tau^(n+5)| <= max|s^(n+4)| / T^(n+4) <= 1e5 / T^(n+4) (s^(7) = -20 * 7!), i.e. < 4e-13 / T^n;
    # round-off ~ eps |tau^(n)| / h <= 2e-10 / T^n.  Tolerance 1e-8 / T^n.
    h = 1e-4 * T
    w = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0
    vals = np.array([ramp_warp(x * T + k * h, T) for k in (-2, -1, 0, 1, 2)])
    exact = ramp_warp(x * T, T)
    for n in range(4):
        fd = w @ vals[:, n] / h
        assert fd == pytest.approx(exact[n + 1], abs=1e-8 / T**n)


@pytest.mark.parametrize("T", [0.5, 3.14, 12.0])
def test_warp_is_c4_but_not_c5_at_the_ramp_end(T):
    left = ramp_warp(T * (1 - 1e-13), T)
    right = ramp_warp(T, T)
    for n in range(5):  # tau, tau', ..., tau'''' agree from both sides
        assert left[n] == pytest.approx(right[n], abs=1e-9 * max(1.0, T))
    # the 5th derivative s''''(1)/T^4 = -840/T^4 on the left, 0 on the right
    h = 1e-6 * T
    d5_left = (ramp_warp(T - h, T)[4] - ramp_warp(T - 2 * h, T)[4]) / h
    assert d5_left == pytest.approx(-840.0 / T**4, rel=1e-4)


def test_ramp_zero_is_the_inner_trajectory():
    inner = make_trajectory("helix", ramp_s=0.0).inner
    ramped = RampedTrajectory(inner, 0.0)
    for t in (0.0, 1.0, 17.3):
        np.testing.assert_array_equal(ramped.sample(t).stack(), inner.sample(t).stack())


class _CubicOnlySample:
    """An inner with sample() only: x = t^3 e1 + t e2, yaw = t^2 (exact derivatives written out)."""

    name = "cubic"
    period_s = None
    duration_s = None

    def sample(self, t):
        z3 = np.zeros(3)
        return RefSample(
            np.array([t**3, t, 0.0]),
            np.array([3 * t**2, 1.0, 0.0]),
            np.array([6 * t, 0.0, 0.0]),
            np.array([6.0, 0.0, 0.0]),
            z3,
            t * t,
            2 * t,
            2.0,
        )


@settings(max_examples=30, deadline=None)
@given(t=st.floats(0.0, 6.0))
def test_chain_rule_on_a_polynomial_inner_against_composition(t):
    """x(t) = X(tau(t)) with X = tau^3: x' = 3 tau^2 tau', x'' = 6 tau tau'^2 + 3 tau^2 tau'', ... (by hand)."""
    T = 2.0
    traj = RampedTrajectory(_CubicOnlySample(), T)
    tau, d1, d2, d3, d4 = ramp_warp(t, T)
    expect_x = [
        tau**3,
        3 * tau**2 * d1,
        6 * tau * d1**2 + 3 * tau**2 * d2,
        6 * d1**3 + 18 * tau * d1 * d2 + 3 * tau**2 * d3,
        36 * d1**2 * d2 + 6 * tau * (3 * d2**2 + 4 * d1 * d3) + 3 * tau**2 * d4,
    ]
    st_ = traj.sample(t).stack()
    np.testing.assert_allclose(st_[:, 0], expect_x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(st_[:, 1], [tau, d1, d2, d3, d4], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(st_[:3, 3], [tau**2, 2 * tau * d1, 2 * d1**2 + 2 * tau * d2], rtol=1e-12, atol=1e-12)


def test_ramped_waypoints_duration_and_rest():
    wp = WaypointTrajectory([0.0, 2.0], [[0, 0, 0], [1, 0, 0]])
    assert RampedTrajectory(wp, 1.0).duration_s == pytest.approx(2.5)
    short = RampedTrajectory(wp, 10.0)  # inner ends inside the ramp: tau(t_end) = 2
    assert ramp_warp(short.duration_s, 10.0)[0] == pytest.approx(2.0, abs=1e-9)


@pytest.mark.parametrize("ramp", [-0.1, float("nan"), "x"])
def test_bad_ramp(ramp):
    with pytest.raises(ValueError, match="ramp_s must be"):
        RampedTrajectory(make_trajectory("hover"), ramp)
    with pytest.raises(ValueError, match="inner must be a Trajectory"):
        RampedTrajectory(object(), 1.0)


def test_sample_is_cheap():
    """Control-loop budget: sinusoid + ramp well under 20 us per sample on a normal machine
    (asserted loosely, 200 us, so a loaded CI box does not flake)."""
    import timeit

    traj = make_trajectory("lemniscate_horizontal", yaw_period_s=5.0)
    n = 2000
    during = timeit.timeit(lambda: traj.sample(1.234), number=n) / n
    after = timeit.timeit(lambda: traj.sample(12.34), number=n) / n
    assert during < 200e-6 and after < 200e-6
    assert math.isfinite(during)
