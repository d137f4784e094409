"""PlacedTrajectory / place: exact derivatives (finite differences), the fast paths equal sample, rotation
keeps distances to the pivot, 2 pi and one period are identities, phases of a circle are 120 degrees apart."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.trajectories import RampedTrajectory, WaypointTrajectory, make_trajectory
from nrd.trajectories.placed import PlacedTrajectory, mean_position_ned_m, place

NAMES = ["circle_horizontal", "lemniscate_horizontal", "helix", "circle_vertical", "hover"]
vec = st.tuples(*[st.floats(-3.0, 3.0)] * 3)
placement = dict(
    shift=st.floats(0.0, 10.0), rot=st.floats(-7.0, 7.0), about=vec, offset=vec, t=st.floats(0.0, 15.0),
    name=st.sampled_from(NAMES),
)


def _placed(name, shift, rot, about, offset, yaw_period_s=None):
    traj = make_trajectory(name, yaw_period_s=yaw_period_s)
    return PlacedTrajectory(traj, time_shift_s=shift, rotation_rad=rot, about_ned_m=about, offset_ned_m=offset)


@settings(max_examples=60, deadline=None)
@given(**placement)
def test_derivatives_are_those_of_the_position(shift, rot, about, offset, t, name):
    # 4th-order central differences of row n give row n + 1; h = 1e-3: truncation h^4 |x^(n+5)| / 30 with
    # |x^(n+5)| <= 0.8 (2 w)^9 (w = 2, lemniscate: 2w) ~ 2e5 -> 7e-9; round-off eps |x^(n)| / h ~ 1e-9 * 4^n
    traj = _placed(name, shift, rot, about, offset, yaw_period_s=5.0)
    h = 1e-3
    t = max(t, 2 * h)
    w = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0
    stacks = np.array([traj.derivative_stack(t + k * h) for k in (-2, -1, 0, 1, 2)])
    exact = traj.derivative_stack(t)
    for n in range(4):
        cols = slice(0, 4) if n < 2 else slice(0, 3)  # yaw is given to 2nd order
        fd = np.tensordot(w, stacks[:, n, cols], axes=1) / h
        np.testing.assert_allclose(fd, exact[n + 1, cols], atol=1e-6 * 4.0**n)


@settings(max_examples=40, deadline=None)
@given(**placement)
def test_fast_paths_equal_sample(shift, rot, about, offset, t, name):
    for traj in (_placed(name, shift, rot, about, offset, 4.0),
                 place(make_trajectory(name), time_shift_s=shift, rotation_rad=rot, offset_ned_m=offset)):
        s = traj.sample(t)
        np.testing.assert_allclose(traj.derivative_stack(t), s.stack(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(traj.output_at(t), s.output, rtol=0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(**placement)
def test_rotation_keeps_distances_to_the_pivot_and_yaw(shift, rot, about, offset, t, name):
    inner = make_trajectory(name, yaw_period_s=3.0)
    q = inner.sample(t + shift)
    p = _placed(name, shift, rot, about, (0.0, 0.0, 0.0), 3.0).sample(t)
    a = np.array(about)
    assert np.linalg.norm(p.pos_ned_m - a) == pytest.approx(np.linalg.norm(q.pos_ned_m - a), abs=1e-12)
    assert p.pos_ned_m[2] == pytest.approx(q.pos_ned_m[2], abs=1e-12)  # about the down axis: height kept
    for n in range(1, 5):  # every derivative row keeps its norm
        assert np.linalg.norm(p.stack()[n, :3]) == pytest.approx(np.linalg.norm(q.stack()[n, :3]), rel=1e-12,
                                                                 abs=1e-12)
    assert (p.yaw_rad, p.yaw_rate_radps, p.yaw_acc_radps2) == (q.yaw_rad, q.yaw_rate_radps, q.yaw_acc_radps2)
    moved = _placed(name, shift, rot, about, offset, 3.0).sample(t)
    np.testing.assert_allclose(moved.pos_ned_m - p.pos_ned_m, offset, atol=1e-12)


def test_a_quarter_turn_takes_north_to_east():
    traj = PlacedTrajectory(make_trajectory("hover", center_ned_m=(1.0, 0.0, 0.0)), rotation_rad=math.pi / 2)
    np.testing.assert_allclose(traj.sample(0.0).pos_ned_m, [0.0, 1.0, -1.25], atol=1e-15)


@settings(max_examples=30, deadline=None)
@given(**placement)
def test_full_turn_and_one_period_are_identities(shift, rot, about, offset, t, name):
    base = _placed(name, shift, 0.0, about, offset)
    turned = _placed(name, shift, 2.0 * math.pi, about, offset)
    np.testing.assert_allclose(turned.derivative_stack(t), base.derivative_stack(t), atol=1e-12)
    inner = make_trajectory(name).inner  # periodic (the ramp-in is not)
    if inner.period_s is not None:
        now = PlacedTrajectory(inner, time_shift_s=shift, about_ned_m=about, offset_ned_m=offset)
        later = PlacedTrajectory(inner, time_shift_s=shift + inner.period_s, about_ned_m=about, offset_ned_m=offset)
        np.testing.assert_allclose(later.derivative_stack(t), now.derivative_stack(t), atol=1e-9)


@pytest.mark.parametrize("ramp", [None, 0.0])
def test_three_phases_of_the_circle_are_120_degrees_apart(ramp):
    traj = make_trajectory("circle_horizontal", ramp_s=ramp)
    trajs = [place(traj, phase=k / 3) for k in range(3)]
    assert all(isinstance(p, RampedTrajectory) and p.ramp_s == traj.ramp_s for p in trajs)
    assert all(np.all(p.sample(0.0).stack()[1:] == 0.0) for p in trajs) or ramp == 0.0  # at rest at t = 0
    chord = 0.8 * math.sqrt(3.0)
    for t in np.linspace(0.0, 12.0, 97):  # through the ramp (every vehicle shares the warp) and after it
        pts = [np.array(p.output_at(float(t))[:3]) for p in trajs]
        for i in range(3):
            assert np.linalg.norm(pts[i] - pts[(i + 1) % 3]) == pytest.approx(chord, abs=1e-12)
            assert np.linalg.norm(pts[i][:2]) == pytest.approx(0.8, abs=1e-12)
    a0 = math.atan2(*np.array(trajs[0].output_at(5.0)[1::-1]))
    a1 = math.atan2(*np.array(trajs[1].output_at(5.0)[1::-1]))
    assert (a1 - a0) % (2 * math.pi) == pytest.approx(2 * math.pi / 3, abs=1e-12)  # phase 1/3 runs ahead


def test_place_defaults_and_durations():
    traj = make_trajectory("lemniscate", center_ned_m=(1.0, 2.0, 0.0))
    np.testing.assert_allclose(mean_position_ned_m(traj), [1.0, 2.0, -1.25], atol=1e-15)
    turned = place(traj, rotation_rad=1.0)  # about its centre: the centre stays
    np.testing.assert_allclose(mean_position_ned_m(turned), [1.0, 2.0, -1.25], atol=1e-12)
    assert turned.inner.time_shift_s == 0.0 and turned.base_period_s == traj.base_period_s
    helix = place(make_trajectory("helix"), phase=0.5)
    assert helix.inner.time_shift_s == pytest.approx(3.14) and helix.period_s == pytest.approx(3 * 6.28)
    wp = WaypointTrajectory([0.0, 2.0, 5.0], [[0, 0, -1], [1, 0, -1], [1, 1, -1]], name="wp")
    assert PlacedTrajectory(wp, time_shift_s=1.5).duration_s == 3.5
    assert PlacedTrajectory(wp, time_shift_s=9.0).duration_s == 0.0
    assert PlacedTrajectory(make_trajectory("circle_horizontal"), time_shift_s=1.0).duration_s is None
    np.testing.assert_allclose(mean_position_ned_m(wp), np.mean(
        [wp.sample(t).pos_ned_m for t in (np.arange(20000) + 0.5) * 5.0 / 20000], axis=0), atol=1e-6)
    neg = PlacedTrajectory(make_trajectory("circle_horizontal").inner, time_shift_s=-1.0)
    np.testing.assert_allclose(neg.output_at(2.0), make_trajectory("circle_horizontal").inner.output_at(1.0),
                               atol=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    (dict(phase=0.5), "needs a periodic trajectory.*time_shift_s"),
    (dict(time_shift_s=-1.0), "time_shift_s must be >= 0 s for an aperiodic"),
    (dict(offset_ned_m=(1.0, 2.0)), "offset_ned_m must be 3 numbers"),
    (dict(about_ned_m=(0.0, math.nan, 0.0)), "about_ned_m must be finite"),
    (dict(rotation_rad="left"), "rotation_rad must be a number"),
    (dict(time_shift_s=math.inf), "time_shift_s must be a finite number"),
])
def test_bad_inputs_are_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        place(make_trajectory("hover"), **kwargs)


def test_bad_inner_and_time():
    with pytest.raises(ValueError, match="inner must be a Trajectory"):
        PlacedTrajectory(object())
    with pytest.raises(ValueError, match="sample time t_s"):
        PlacedTrajectory(make_trajectory("hover")).output_at(-1.0)
