"""sitl_mock.px4.attitude_control against small-angle closed forms and PX4's stated rules.

Small error e (rad, body axes): q_sp = q * exp(e/2) gives rate = (MC_ROLL_P, MC_PITCH_P,
MC_YAW_P) e to first order (PX4 docs: "desired angular speed in rad/s for error 1 rad";
MC_YAW_WEIGHT "has no impact on the yaw gain").  Yaw feed-forward is about world z.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.core.frames import quat_from_euler, quat_multiply, quat_normalize, rotmat_from_quat
from sitl_mock.px4.attitude_control import AttitudeController, shortest_rotation_quat
from sitl_mock.px4.params import Px4Params

GAINS = (4.0, 4.0, 2.8)  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P defaults


def body_rotation(q, e):
    """q * exp(e / 2): q rotated by the small body-frame rotation vector e."""
    ang = float(np.linalg.norm(e))
    if ang == 0.0:
        return np.asarray(q, float)
    axis = np.asarray(e, float) / ang
    return quat_multiply(q, [math.cos(ang / 2), *(math.sin(ang / 2) * axis)])


angles = st.floats(-math.pi, math.pi)
tilts = st.floats(-1.2, 1.2)
small = st.floats(-0.02, 0.02)


@given(tilts, tilts, angles, small, small, small)
@settings(max_examples=100, deadline=None)
def test_small_error_gives_p_times_error(roll, pitch, yaw, ex, ey, ez):
    c = AttitudeController(Px4Params())
    q = quat_from_euler(roll, pitch, yaw)
    q_sp = body_rotation(q, (ex, ey, ez))
    rate = c.rate_setpoint(q, q_sp, 0.0)
    e_max = max(abs(ex), abs(ey), abs(ez))
    for got, k, e in zip(rate, GAINS, (ex, ey, ez)):
        assert got == pytest.approx(k * e, abs=2 * 7.0 * e_max * e_max + 1e-12)  # second-order remainder


def test_single_axis_errors():
    c = AttitudeController(Px4Params())
    q = quat_from_euler(0.1, -0.2, 0.7)
    for axis, k in enumerate(GAINS):
        e = [0.0, 0.0, 0.0]
        e[axis] = 0.01
        rate = c.rate_setpoint(q, body_rotation(q, e), 0.0)
        assert rate[axis] == pytest.approx(k * 0.01, rel=2e-3)
        assert all(abs(rate[j]) < 1e-3 * abs(rate[axis]) for j in range(3) if j != axis)


def test_rate_limits():
    c = AttitudeController(Px4Params())
    rate = c.rate_setpoint((1, 0, 0, 0), quat_from_euler(1.2, 0.0, 0.0), 0.0)  # 4 * 2 sin(0.6) = 4.5 rad/s
    assert rate[0] == pytest.approx(math.radians(220.0))
    rate = c.rate_setpoint((1, 0, 0, 0), quat_from_euler(0.0, 0.0, -2.5), 0.0)
    assert rate[2] == pytest.approx(-math.radians(200.0))
    c = AttitudeController(Px4Params(mc_rollrate_max=30.0))
    assert c.rate_setpoint((1, 0, 0, 0), quat_from_euler(-0.5, 0.0, 0.0))[0] == pytest.approx(-math.radians(30.0))


def test_large_tilt_error_uses_the_tilt_only():
    # 0.4 rad roll error: reduced attitude = pure tilt, error 2 sin(0.2) about body x, no cross terms
    c = AttitudeController(Px4Params())
    rate = c.rate_setpoint((1, 0, 0, 0), quat_from_euler(0.4, 0.0, 0.0))
    assert rate == pytest.approx((4.0 * 2 * math.sin(0.2), 0.0, 0.0), abs=1e-12)


@given(tilts, tilts, angles, angles)
@settings(max_examples=60, deadline=None)
def test_zero_yaw_weight_ignores_the_heading_setpoint(roll, pitch, yaw_sp, yaw):
    # MC_YAW_WEIGHT = 0: qd' = qd_red, so the rates depend only on the desired thrust direction
    c = AttitudeController(Px4Params(mc_yaw_weight=0.0))
    q = quat_from_euler(0.2, -0.1, yaw)
    a = c.rate_setpoint(q, quat_from_euler(roll, pitch, yaw_sp))
    # the same thrust direction reached with any other heading gives the same rates
    R = rotmat_from_quat(quat_from_euler(roll, pitch, yaw_sp))
    z_d = R[:, 2]
    q_tilt = shortest_rotation_quat(rotmat_from_quat(q)[:, 2], z_d)
    b = c.rate_setpoint(q, quat_multiply(q_tilt, q))
    assert a == pytest.approx(b, abs=1e-9)


def test_yaw_weight_prioritizes_tilt():
    # large yaw and tilt errors together: the yaw part is scaled by MC_YAW_WEIGHT before the error
    c = AttitudeController(Px4Params())
    rate = c.rate_setpoint((1, 0, 0, 0), quat_from_euler(0.0, 0.0, 1.0))
    assert rate[2] == pytest.approx((2.8 / 0.4) * 2 * math.sin(0.4 * 1.0 / 2), rel=1e-12)


@pytest.mark.parametrize("roll", [0.0, 0.3, -0.6])
def test_yaw_rate_feed_forward_is_about_world_z(roll):
    c = AttitudeController(Px4Params())
    q = quat_from_euler(roll, 0.0, 0.4)
    rate = c.rate_setpoint(q, q, 0.5)
    # world z in body axes for a roll phi: (0, sin phi, cos phi)
    assert rate == pytest.approx((0.0, 0.5 * math.sin(roll), 0.5 * math.cos(roll)), abs=1e-12)
    assert c.rate_setpoint(q, q, math.nan) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


@given(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)), st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)))
@settings(max_examples=80, deadline=None)
def test_shortest_rotation_maps_a_onto_b(a, b):
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-3 or nb < 1e-3:
        return
    q = shortest_rotation_quat(a, b)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    got = rotmat_from_quat(quat_normalize(q)) @ (np.asarray(a) / na)
    # conditioning: near-opposite directions determine the axis only to ~eps / |a x b|
    cross = np.linalg.norm(np.cross(np.asarray(a) / na, np.asarray(b) / nb))
    tol = 1e-9 if cross > 1e-6 else 1e-6
    assert got == pytest.approx(np.asarray(b) / nb, abs=tol)
    # smallest: the rotation angle equals the angle between a and b
    angle = 2 * math.acos(min(1.0, abs(q[0])))
    assert angle == pytest.approx(math.acos(np.clip(np.dot(a, b) / (na * nb), -1, 1)), abs=1e-6)


def test_shortest_rotation_of_opposite_vectors():
    q = shortest_rotation_quat((0, 0, 1), (0, 0, -1))
    assert rotmat_from_quat(q) @ np.array([0, 0, 1.0]) == pytest.approx([0, 0, -1.0], abs=1e-12)
