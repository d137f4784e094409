"""QuinticTransition: boundary states hold exactly, derivatives are the true derivatives, then a hold."""

import numpy as np
import pytest

from nrd.trajectories import make_trajectory
from nrd.trajectories.transition import QuinticTransition


def test_boundary_states_and_hold():
    start = make_trajectory("circle_horizontal").sample(7.3)  # moving, accelerating
    tr = QuinticTransition(start, (0.5, -0.2, -1.0), 0.4, 4.0)
    s0 = tr.sample(0.0)
    np.testing.assert_allclose(s0.pos_ned_m, start.pos_ned_m, atol=1e-12)
    np.testing.assert_allclose(s0.vel_ned_mps, start.vel_ned_mps, atol=1e-12)
    np.testing.assert_allclose(s0.acc_ned_mps2, start.acc_ned_mps2, atol=1e-12)
    s1 = tr.sample(4.0 - 1e-12)
    np.testing.assert_allclose(s1.pos_ned_m, (0.5, -0.2, -1.0), atol=1e-9)
    np.testing.assert_allclose(s1.vel_ned_mps, 0.0, atol=1e-9)
    np.testing.assert_allclose(s1.acc_ned_mps2, 0.0, atol=1e-8)
    assert tr.sample(9.0).yaw_rad == pytest.approx(0.4) and np.all(tr.sample(9.0).vel_ned_mps == 0.0)


def test_derivatives_match_central_differences():
    start = make_trajectory("lemniscate_vertical_tall").sample(8.0)
    tr = QuinticTransition(start, (0.0, 0.0, -1.25), 0.0, 3.0)
    h = 1e-5
    for t in (0.3, 1.1, 2.7):
        a, b = tr.sample(t - h), tr.sample(t + h)
        m = tr.sample(t)
        np.testing.assert_allclose((b.pos_ned_m - a.pos_ned_m) / (2 * h), m.vel_ned_mps, atol=1e-7)
        np.testing.assert_allclose((b.vel_ned_mps - a.vel_ned_mps) / (2 * h), m.acc_ned_mps2, atol=1e-6)
        np.testing.assert_allclose((b.acc_ned_mps2 - a.acc_ned_mps2) / (2 * h), m.jerk_ned_mps3, atol=1e-5)
        np.testing.assert_allclose((b.jerk_ned_mps3 - a.jerk_ned_mps3) / (2 * h), m.snap_ned_mps4, atol=1e-4)
        assert (b.yaw_rad - a.yaw_rad) / (2 * h) == pytest.approx(m.yaw_rate_radps, abs=1e-7)


def test_rejects_nonpositive_duration():
    with pytest.raises(ValueError, match="duration_s"):
        QuinticTransition(make_trajectory("hover").sample(0.0), (0, 0, -1), 0.0, 0.0)
