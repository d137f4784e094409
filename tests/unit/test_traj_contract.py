"""Contract of every registry trajectory: exact derivatives, start at rest, periodicity, finiteness.

Derivatives are checked against the 6th-order central difference of the next
lower derivative,

    f'(t) ~ (-f(t-3h) + 9 f(t-2h) - 45 f(t-h) + 45 f(t+h) - 9 f(t+2h) + f(t+3h)) / (60 h),

whose truncation error is h^6 |f^(7)| / 140.  With h = 1e-3 s and the fastest
default content (amplitude 0.8 m at 2 rad/s; f^(7) of the jerk is x^(10),
<= 0.8 * 2^10 ~ 1e3, also after the warp, whose factors are O(1)) that is
< 1e-14; round-off is ~ eps |f| * (110/60) / h ~ 4e-13 |f|.  The tolerance
1e-8 (1 + |f'|) is therefore > 1000x both.  Stencils never straddle t = ramp_s,
where the 5th derivative of the warp jumps (tau is C^4 only).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.trajectories import Trajectory, list_trajectories, make_trajectory

H = 1e-3
FD_W = np.array([-1.0, 9.0, -45.0, 0.0, 45.0, -9.0, 1.0]) / 60.0

NAMES = list_trajectories()
VARIANTS = [(n, None) for n in NAMES] + [("lemniscate", 4.0), ("helix", -7.0), ("hover", 5.0)]
PERIODIC = [v for v in VARIANTS if v[0] != "hover"]


def _traj(name, yaw_period_s):
    return make_trajectory(name, yaw_period_s=yaw_period_s)


def _fd(traj, t, row):
    """FD derivative of stack row ``row`` (all 4 columns) at t."""
    vals = np.array([traj.sample(t + k * H).stack()[row] for k in range(-3, 4)])
    return FD_W @ vals / H


def _tolerance_ok(fd, exact):
    return np.all(np.abs(fd - exact) <= 1e-8 * (1.0 + np.abs(exact)))


@pytest.mark.parametrize("name,yaw_period_s", VARIANTS)
@settings(max_examples=25, deadline=None)
@given(u=st.floats(0.0, 1.0))
def test_derivatives_are_exact_time_derivatives(name, yaw_period_s, u):
    traj = _traj(name, yaw_period_s)
    ramp = traj.ramp_s
    span = 2.0 * ramp + (traj.period_s or 2.0)
    t = 3 * H + u * span
    if abs(t - ramp) < 4 * H:
        t = ramp + 4 * H
    exact = traj.sample(t).stack()
    for row in range(1, 5):
        fd = _fd(traj, t, row - 1)
        cols = slice(0, 4) if row <= 2 else slice(0, 3)  # yaw is specified to 2nd order
        assert _tolerance_ok(fd[cols], exact[row, cols]), (name, t, row, fd[cols], exact[row, cols])


@pytest.mark.parametrize("name,yaw_period_s", VARIANTS)
def test_starts_exactly_at_rest(name, yaw_period_s):
    s = _traj(name, yaw_period_s).sample(0.0)
    for v in (s.vel_ned_mps, s.acc_ned_mps2, s.jerk_ned_mps3, s.snap_ned_mps4):
        assert np.all(v == 0.0)
    assert s.yaw_rate_radps == 0.0 and s.yaw_acc_radps2 == 0.0


@pytest.mark.parametrize("name,yaw_period_s", PERIODIC)
@settings(max_examples=20, deadline=None)
@given(u=st.floats(0.0, 1.0))
def test_period_is_honoured_after_the_ramp(name, yaw_period_s, u):
    traj = _traj(name, yaw_period_s)
    period = traj.period_s
    t = traj.ramp_s + u * 2.0 * period
    a, b = traj.sample(t).stack(), traj.sample(t + period).stack()
    np.testing.assert_allclose(b[:, :3], a[:, :3], rtol=0, atol=1e-9 * (1 + np.abs(a[:, :3]).max()))
    spin = 0.0 if yaw_period_s is None else 2.0 * math.pi * period / yaw_period_s
    assert b[0, 3] == pytest.approx(a[0, 3] + spin, abs=1e-9)
    assert b[1, 3] == pytest.approx(a[1, 3], abs=1e-12)


@pytest.mark.parametrize("name,yaw_period_s", VARIANTS)
@settings(max_examples=15, deadline=None)
@given(u=st.floats(0.0, 1.0))
def test_after_the_ramp_it_is_the_unramped_trajectory_delayed_by_half_the_ramp(name, yaw_period_s, u):
    ramped = _traj(name, yaw_period_s)
    plain = make_trajectory(name, yaw_period_s=yaw_period_s, ramp_s=0.0)
    t = ramped.ramp_s + u * 10.0
    np.testing.assert_allclose(ramped.sample(t).stack(), plain.sample(t - ramped.ramp_s / 2).stack(), atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_protocol_and_finite_output(name):
    traj = make_trajectory(name)
    assert isinstance(traj, Trajectory)
    assert traj.duration_s is None
    for t in np.linspace(0.0, 60.0, 301):
        assert np.all(np.isfinite(traj.sample(float(t)).stack()))
        assert traj.sample(float(t)).output.shape == (4,)


@pytest.mark.parametrize("t", [-1e-9, -1.0, float("nan"), float("inf")])
def test_bad_sample_time_is_a_clear_error(t):
    with pytest.raises(ValueError, match="t_s must be a finite number >= 0"):
        make_trajectory("circle_horizontal").sample(t)


@pytest.mark.parametrize("name", NAMES)
@given(t=st.floats(0.0, 60.0, allow_nan=False))
@settings(max_examples=60, deadline=None)
def test_output_at_is_the_samples_position_and_yaw(name, t):
    # the position-only path (no derivative stack) the daemon and nr use: r(t) of sample(t), to round-off
    from nrd.trajectories.base import output_at

    traj = make_trajectory(name)
    got = output_at(traj, t)
    want = traj.sample(t).output
    assert len(got) == 4 and all(type(v) is float for v in got)
    assert np.allclose(got, want, rtol=0.0, atol=1e-12 * (1.0 + np.max(np.abs(want))))


def test_mission_reference_output_at_follows_every_phase_and_the_hold():
    from nrd.flight.mission import MissionReference, MissionTimes
    from nrd.trajectories.base import output_at

    times = MissionTimes(stream_before_offboard_s=1.0, command_timeout_s=1.0, takeoff_duration_s=4.0, settle_s=2.0,
                         duration_s=10.0, return_duration_s=4.0, land_timeout_s=5.0)
    ref = MissionReference(make_trajectory("lemniscate"), 3.0, (0.1, 0.2, 0.0), 0.3, times)
    for t in np.linspace(0.0, 30.0, 601):  # before take-off, take-off, settle, track, return, after
        assert np.allclose(output_at(ref, float(t)), ref.sample(float(t)).output, rtol=0.0, atol=1e-12)
    ref.hold_from(20.0, (1.0, 2.0, -3.0), 0.5)
    assert ref.output_at(25.0) == (1.0, 2.0, -3.0, 0.5) and ref.output_at(19.0) == output_at(ref, 19.0)
