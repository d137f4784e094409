"""Property and known-value tests of nrd.core.frames.

Expected values come from independent constructions written here: elementary
rotation matrices, Rodrigues' formula, axis-angle quaternions, physical axes of
the vehicle (forward / right / down) and numerical differentiation of R(t).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from nrd.core import frames as fr

TOL = 1e-9

angle = st.floats(-math.pi, math.pi, allow_nan=False)
# |pitch| <= 1.5 rad keeps away from the Z-Y-X gimbal lock at +-pi/2
pitch = st.floats(-1.5, 1.5, allow_nan=False)
coord = st.floats(-1e3, 1e3, allow_nan=False)
vec3 = st.tuples(coord, coord, coord).map(np.array)
rate = st.floats(-5.0, 5.0, allow_nan=False)


@st.composite
def unit_quat(draw):
    q = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(4)])
    n = float(np.linalg.norm(q))
    if n < 0.1:
        q = np.array([1.0, 0.0, 0.0, 0.0])
        n = 1.0
    return q / n


# --- independent constructions ---------------------------------------------------------


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def axis_angle_quat(axis, a):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(a / 2)], math.sin(a / 2) * axis])


def rodrigues(q):
    """R of unit quaternion (cos(t/2), sin(t/2) n) by R = I + sin t K + (1 - cos t) K^2."""
    w = float(q[0])
    s = float(np.linalg.norm(q[1:]))
    t = 2.0 * math.atan2(s, w)  # well conditioned for tiny rotations, unlike acos(w)
    if s == 0.0:
        return np.eye(3)
    n = np.asarray(q[1:]) / s
    K = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K


def skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def same_rotation(q1, q2, tol=TOL):
    """q and -q are the same rotation."""
    q1, q2 = np.asarray(q1), np.asarray(q2)
    return min(np.max(np.abs(q1 - q2)), np.max(np.abs(q1 + q2))) < tol


def assert_proper_rotation(R, tol=1e-12):
    assert np.allclose(R.T @ R, np.eye(3), atol=tol)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=tol)


def angle_diff(a, b):
    """a - b modulo 2 pi, in (-pi, pi]."""
    return math.atan2(math.sin(a - b), math.cos(a - b))


# --- rotation representations ----------------------------------------------------------


@given(angle, pitch, angle)
def test_rotmat_from_euler_is_rz_ry_rx(r, p, y):
    assert np.allclose(fr.rotmat_from_euler(r, p, y), rz(y) @ ry(p) @ rx(r), atol=1e-14)


@given(angle, pitch, angle)
def test_euler_rotmat_euler_round_trip(r, p, y):
    r2, p2, y2 = fr.euler_from_rotmat(fr.rotmat_from_euler(r, p, y))
    assert abs(angle_diff(r2, r)) < TOL
    assert abs(p2 - p) < TOL
    assert abs(angle_diff(y2, y)) < TOL
    for a in (r2, p2, y2):
        assert -math.pi <= a <= math.pi


@given(angle, pitch, angle)
def test_euler_quat_euler_round_trip(r, p, y):
    q = fr.quat_from_euler(r, p, y)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
    assert q[0] >= 0.0
    r2, p2, y2 = fr.euler_from_quat(q)
    assert abs(angle_diff(r2, r)) < TOL
    assert abs(p2 - p) < TOL
    assert abs(angle_diff(y2, y)) < TOL


@given(angle, pitch, angle)
def test_quat_from_euler_is_product_of_axis_quats(r, p, y):
    expected = fr.quat_multiply(
        fr.quat_multiply(axis_angle_quat([0, 0, 1], y), axis_angle_quat([0, 1, 0], p)), axis_angle_quat([1, 0, 0], r)
    )
    assert same_rotation(fr.quat_from_euler(r, p, y), expected, 1e-14)


@given(unit_quat())
def test_rotmat_from_quat_matches_rodrigues_and_is_proper(q):
    R = fr.rotmat_from_quat(q)
    assert np.allclose(R, rodrigues(q), atol=1e-9)
    assert_proper_rotation(R, 1e-12)


@given(unit_quat())
def test_quat_rotmat_quat_round_trip(q):
    q2 = fr.quat_from_rotmat(fr.rotmat_from_quat(q))
    assert np.linalg.norm(q2) == pytest.approx(1.0, abs=1e-14)
    assert q2[0] >= 0.0
    assert same_rotation(q2, q, 1e-12)


@given(angle, angle, angle)
def test_rotmat_euler_rotmat_round_trip_any_angles(r, p, y):
    # pitch beyond +-pi/2 is re-expressed by other angles; the rotation must survive
    R = fr.rotmat_from_euler(r, p, y)
    assert np.allclose(fr.rotmat_from_euler(*fr.euler_from_rotmat(R)), R, atol=1e-6)


@pytest.mark.parametrize("p", [math.pi / 2, -math.pi / 2])
@pytest.mark.parametrize("r, y", [(0.3, 1.0), (-2.0, 0.5), (0.0, -3.0)])
def test_euler_from_rotmat_at_gimbal_lock_keeps_rotation(p, r, y):
    R = fr.rotmat_from_euler(r, p, y)
    r2, p2, y2 = fr.euler_from_rotmat(R)
    assert r2 == 0.0
    assert p2 == pytest.approx(p, abs=1e-7)
    assert np.allclose(fr.rotmat_from_euler(r2, p2, y2), R, atol=1e-12)


@given(unit_quat(), unit_quat(), vec3)
def test_quat_multiply_matches_matrix_product(a, b, v):
    ab = fr.quat_multiply(a, b)
    assert np.allclose(fr.rotmat_from_quat(ab), fr.rotmat_from_quat(a) @ fr.rotmat_from_quat(b), atol=1e-12)
    assert np.allclose(fr.quat_rotate(ab, v), fr.quat_rotate(a, fr.quat_rotate(b, v)), atol=1e-9)


def test_quat_multiply_basis_units():
    # Hamilton: i j = k, j k = i, k i = j, i^2 = -1
    i, j, k = np.eye(4)[1], np.eye(4)[2], np.eye(4)[3]
    assert np.array_equal(fr.quat_multiply(i, j), k)
    assert np.array_equal(fr.quat_multiply(j, k), i)
    assert np.array_equal(fr.quat_multiply(k, i), j)
    assert np.array_equal(fr.quat_multiply(i, i), [-1.0, 0, 0, 0])


@given(unit_quat())
def test_quat_conjugate_is_inverse(q):
    assert np.allclose(fr.quat_multiply(q, fr.quat_conjugate(q)), [1, 0, 0, 0], atol=1e-14)


def test_quat_rotate_known():
    # +90 deg about z (down, NED): North -> East
    q = axis_angle_quat([0, 0, 1], math.pi / 2)
    assert np.allclose(fr.quat_rotate(q, [1, 0, 0]), [0, 1, 0], atol=1e-15)


@given(unit_quat(), st.floats(1e-3, 1e3))
def test_quat_normalize_scales_to_unit_with_nonnegative_w(q, scale):
    qn = fr.quat_normalize(scale * q)
    assert np.linalg.norm(qn) == pytest.approx(1.0, abs=1e-14)
    assert qn[0] >= 0.0
    assert same_rotation(qn, q, 1e-12)


@pytest.mark.parametrize(
    "bad",
    [[0, 0, 0, 0], [math.nan, 0, 0, 1], [1, math.inf, 0, 0], [1e-20, 0, 0, 0]],
)
def test_quat_normalize_rejects_directionless(bad):
    with pytest.raises(ValueError, match=r"quaternion.*norm"):
        fr.quat_normalize(bad)


@pytest.mark.parametrize("bad", [[1, 0, 0], [1, 0, 0, 0, 0], [[1, 0], [0, 0]]])
def test_quat_normalize_rejects_wrong_length(bad):
    with pytest.raises(ValueError, match=r"4 components \(w, x, y, z\)"):
        fr.quat_normalize(bad)


# --- vector frame conversions -------------------------------------------------------------


@pytest.mark.parametrize(
    "name", ["R_NED_ENU", "R_FRD_FLU", "R_NED_OPTI_YUP", "R_NED_OPTI_ZUP"]
)
def test_converter_matrices_are_proper_rotations(name):
    R = getattr(fr, name)
    assert_proper_rotation(R, 0.0)


@given(vec3)
def test_vector_converters_match_their_matrices(v):
    assert np.array_equal(fr.ned_from_enu(v), fr.R_NED_ENU @ v)
    assert np.array_equal(fr.frd_from_flu(v), fr.R_FRD_FLU @ v)
    assert np.array_equal(fr.ned_from_optitrack_yup(v), fr.R_NED_OPTI_YUP @ v)
    assert np.array_equal(fr.ned_from_optitrack_zup(v), fr.R_NED_OPTI_ZUP @ v)


@given(vec3)
def test_ned_enu_and_frd_flu_round_trip(v):
    assert np.array_equal(fr.enu_from_ned(fr.ned_from_enu(v)), v)
    assert np.array_equal(fr.ned_from_enu(fr.enu_from_ned(v)), v)
    assert np.array_equal(fr.flu_from_frd(fr.frd_from_flu(v)), v)
    assert np.array_equal(fr.frd_from_flu(fr.flu_from_frd(v)), v)


def test_vector_converters_accept_arrays_of_vectors():
    vs = np.arange(12.0).reshape(4, 3)
    assert np.array_equal(fr.ned_from_enu(vs), vs @ fr.R_NED_ENU.T)
    assert np.array_equal(fr.frd_from_flu(vs), vs @ fr.R_FRD_FLU.T)


@pytest.mark.parametrize(
    "f", [fr.ned_from_enu, fr.enu_from_ned, fr.frd_from_flu, fr.flu_from_frd, fr.ned_from_optitrack_yup, fr.ned_from_optitrack_zup]
)
def test_vector_converters_reject_non_3_vectors(f):
    with pytest.raises(ValueError, match=r"3"):
        f([1.0, 2.0])


@pytest.mark.parametrize(
    "f, v, expected",
    [
        (fr.ned_from_enu, [1, 0, 0], [0, 1, 0]),  # East
        (fr.ned_from_enu, [0, 1, 0], [1, 0, 0]),  # North
        (fr.ned_from_enu, [0, 0, 1], [0, 0, -1]),  # Up
        (fr.frd_from_flu, [0, 1, 0], [0, -1, 0]),  # Left is -Right
        (fr.frd_from_flu, [0, 0, 1], [0, 0, -1]),  # Up is -Down
        (fr.ned_from_optitrack_yup, [1, 0, 0], [1, 0, 0]),  # forward
        (fr.ned_from_optitrack_yup, [0, 1, 0], [0, 0, -1]),  # Y-up: up
        (fr.ned_from_optitrack_yup, [0, 0, 1], [0, 1, 0]),  # Y-up: z is right -> East
        (fr.ned_from_optitrack_zup, [0, 1, 0], [0, -1, 0]),  # Z-up: y is left -> West
        (fr.ned_from_optitrack_zup, [0, 0, 1], [0, 0, -1]),  # Z-up: up
    ],
)
def test_known_vectors(f, v, expected):
    assert np.array_equal(f(v), np.array(expected, dtype=float))


# --- attitudes across frames ------------------------------------------------------------------


def test_ros_vehicle_facing_east_faces_east_in_ned():
    # identity in ENU/FLU: body forward = ENU x = East
    r, p, y = fr.euler_from_quat(fr.quat_ned_frd_from_enu_flu([1.0, 0.0, 0.0, 0.0]))
    assert r == pytest.approx(0.0, abs=1e-15)
    assert p == pytest.approx(0.0, abs=1e-15)
    assert y == pytest.approx(math.pi / 2, abs=1e-15)


def test_ros_vehicle_yawed_90_faces_north_in_ned():
    # +90 deg about ENU z (up): East -> North
    q_enu = axis_angle_quat([0, 0, 1], math.pi / 2)
    r, p, y = fr.euler_from_quat(fr.quat_ned_frd_from_enu_flu(q_enu))
    assert (r, p, y) == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)


@given(angle)
def test_ros_yaw_maps_to_ned_yaw_pi_over_2_minus_yaw(yaw_enu):
    # ENU yaw is counter-clockwise from East, NED yaw clockwise from North
    q = fr.quat_ned_frd_from_enu_flu(axis_angle_quat([0, 0, 1], yaw_enu))
    r, p, y = fr.euler_from_quat(q)
    assert abs(r) < 1e-12 and abs(p) < 1e-12
    assert abs(angle_diff(y, math.pi / 2 - yaw_enu)) < 1e-12


@given(st.floats(-1.5, 1.5), st.floats(-1.4, 1.4))
def test_ros_roll_keeps_sign_and_pitch_flips(roll_flu, pitch_flu):
    # FLU roll about +x (forward) lifts the left side = drops the right: same sign as FRD roll.
    # FLU pitch about +y (left) drops the nose; FRD pitch about +y (right) raises it: sign flips.
    q_enu = fr.quat_multiply(axis_angle_quat([0, 1, 0], pitch_flu), axis_angle_quat([1, 0, 0], roll_flu))
    r, p, y = fr.euler_from_quat(fr.quat_ned_frd_from_enu_flu(q_enu))
    assert abs(angle_diff(r, roll_flu)) < 1e-9
    assert abs(p + pitch_flu) < 1e-9
    assert abs(angle_diff(y, math.pi / 2)) < 1e-9


@given(unit_quat())
def test_enu_flu_to_ned_frd_maps_physical_axes(q_enu):
    R_enu = fr.rotmat_from_quat(q_enu)
    R_ned = fr.rotmat_from_quat(fr.quat_ned_frd_from_enu_flu(q_enu))
    forward, left, up = (fr.ned_from_enu(R_enu[:, i]) for i in range(3))
    assert np.allclose(R_ned[:, 0], forward, atol=1e-12)
    assert np.allclose(R_ned[:, 1], -left, atol=1e-12)  # FRD y is right
    assert np.allclose(R_ned[:, 2], -up, atol=1e-12)  # FRD z is down


@given(unit_quat())
def test_enu_flu_ned_frd_round_trip(q):
    assert same_rotation(fr.quat_enu_flu_from_ned_frd(fr.quat_ned_frd_from_enu_flu(q)), q, 1e-12)
    assert same_rotation(fr.quat_ned_frd_from_enu_flu(fr.quat_enu_flu_from_ned_frd(q)), q, 1e-12)


@given(angle)
def test_optitrack_yup_yaw_about_up_is_minus_ned_yaw(theta):
    # Right-handed +theta about Motive's +y (up) turns forward x toward -z (Motive z is right):
    # Ry(theta) (1,0,0) = (cos, 0, -sin), in NED (cos, -sin, 0): heading atan2(-sin, cos) = -theta.
    q_opti = axis_angle_quat([0, 1, 0], theta)
    r, p, y = fr.euler_from_quat(fr.quat_ned_frd_from_optitrack_yup(q_opti))
    assert abs(r) < 1e-12 and abs(p) < 1e-12
    assert abs(angle_diff(y, -theta)) < 1e-12


@given(angle)
def test_optitrack_zup_yaw_about_up_is_minus_ned_yaw(theta):
    q_opti = axis_angle_quat([0, 0, 1], theta)
    r, p, y = fr.euler_from_quat(fr.quat_ned_frd_from_optitrack_zup(q_opti))
    assert abs(r) < 1e-12 and abs(p) < 1e-12
    assert abs(angle_diff(y, -theta)) < 1e-12


@given(unit_quat())
def test_optitrack_yup_maps_physical_axes(q_opti):
    # rigid-body axes at creation = Motive axes: x forward, y up, z right
    R_o = fr.rotmat_from_quat(q_opti)
    R_ned = fr.rotmat_from_quat(fr.quat_ned_frd_from_optitrack_yup(q_opti))
    forward, up, right = (fr.ned_from_optitrack_yup(R_o[:, i]) for i in range(3))
    assert np.allclose(R_ned[:, 0], forward, atol=1e-12)
    assert np.allclose(R_ned[:, 1], right, atol=1e-12)
    assert np.allclose(R_ned[:, 2], -up, atol=1e-12)


@given(unit_quat())
def test_optitrack_zup_maps_physical_axes(q_opti):
    # x forward, y left, z up
    R_o = fr.rotmat_from_quat(q_opti)
    R_ned = fr.rotmat_from_quat(fr.quat_ned_frd_from_optitrack_zup(q_opti))
    forward, left, up = (fr.ned_from_optitrack_zup(R_o[:, i]) for i in range(3))
    assert np.allclose(R_ned[:, 0], forward, atol=1e-12)
    assert np.allclose(R_ned[:, 1], -left, atol=1e-12)
    assert np.allclose(R_ned[:, 2], -up, atol=1e-12)


def test_optitrack_identity_is_north_level():
    for f in (fr.quat_ned_frd_from_optitrack_yup, fr.quat_ned_frd_from_optitrack_zup):
        assert np.allclose(f([1.0, 0.0, 0.0, 0.0]), [1.0, 0.0, 0.0, 0.0])


# --- Euler kinematics -------------------------------------------------------------------------


@given(angle, pitch, angle)
def test_body_z_ned_is_third_column(r, p, y):
    assert np.allclose(fr.body_z_ned_from_euler(r, p, y), fr.rotmat_from_euler(r, p, y)[:, 2], atol=1e-15)


def test_body_z_level_points_down():
    assert np.allclose(fr.body_z_ned_from_euler(0.0, 0.0, 1.234), [0, 0, 1])


@settings(max_examples=60)
@given(angle, st.floats(-1.3, 1.3), angle, rate, rate, rate)
def test_euler_rates_match_numerical_derivative(r, p, y, wx, wy, wz):
    # R' = R [w]x (w in body axes): R(t +- h) = R expm(+-h [w]x); central difference of the angles
    w = np.array([wx, wy, wz])
    R0 = fr.rotmat_from_euler(r, p, y)
    h = 1e-6
    e_plus = fr.euler_from_rotmat(R0 @ expm(h * skew(w)))
    e_minus = fr.euler_from_rotmat(R0 @ expm(-h * skew(w)))
    numeric = np.array([angle_diff(a, b) for a, b in zip(e_plus, e_minus)]) / (2 * h)
    analytic = fr.euler_rates_from_body_rates_matrix(r, p) @ w
    assert np.allclose(analytic, numeric, atol=1e-6 * (1 + np.max(np.abs(analytic))))


def test_euler_rates_level_is_identity():
    assert np.allclose(fr.euler_rates_from_body_rates_matrix(0.0, 0.0), np.eye(3))


# --- angle wrapping ---------------------------------------------------------------------------


@given(st.floats(-1e6, 1e6, allow_nan=False))
def test_wrap_pi_range_idempotence_and_congruence(a):
    w = fr.wrap_pi(a)
    assert -math.pi <= w < math.pi
    assert fr.wrap_pi(w) == w
    k = (a - w) / (2 * math.pi)
    assert abs(k - round(k)) < 1e-9 * max(1.0, abs(a))


@pytest.mark.parametrize(
    "a, expected",
    [(0.0, 0.0), (math.pi, -math.pi), (-math.pi, -math.pi), (3 * math.pi / 2, -math.pi / 2), (-3 * math.pi / 2, math.pi / 2), (7.0, 7.0 - 2 * math.pi)],
)
def test_wrap_pi_known(a, expected):
    assert fr.wrap_pi(a) == pytest.approx(expected, abs=1e-15)


@pytest.mark.parametrize("a", [-math.pi - 1e-16, -math.pi - 4e-16, math.nextafter(-math.pi, -4.0), math.nextafter(math.pi, 0.0)])
def test_wrap_pi_edges_stay_in_range(a):
    w = fr.wrap_pi(a)
    assert -math.pi <= w < math.pi


def test_wrap_pi_rejects_non_finite():
    with pytest.raises(ValueError, match="finite"):
        fr.wrap_pi(math.nan)


def test_wrap_pi_arrays_elementwise():
    a = np.array([0.0, math.pi, -math.pi, 7.0, math.nextafter(-math.pi, -4.0)])
    w = fr.wrap_pi(a)
    assert np.all((w >= -math.pi) & (w < math.pi))
    assert np.allclose(w[:4], [0.0, -math.pi, -math.pi, 7.0 - 2 * math.pi], atol=1e-15)
    with pytest.raises(ValueError, match="finite"):
        fr.wrap_pi(np.array([0.0, math.inf]))


def test_yaw_ned_from_enu_matches_heading_vectors():
    """Derived independently: the ENU heading (cos y, sin y, 0) converted to NED has atan2 = NED yaw."""
    for yaw_enu in np.linspace(-7.0, 7.0, 29):
        h = fr.ned_from_enu([np.cos(yaw_enu), np.sin(yaw_enu), 0.0])
        assert fr.wrap_pi(fr.yaw_ned_from_enu(yaw_enu) - np.arctan2(h[1], h[0])) == pytest.approx(0.0, abs=1e-12)
    assert fr.yaw_ned_from_enu(0.0) == pytest.approx(np.pi / 2)  # facing East
    np.testing.assert_allclose(fr.yaw_ned_from_enu(np.array([0.0, 1.0, 10.0])), np.pi / 2 - np.array([0.0, 1.0, 10.0]))
