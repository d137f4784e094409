"""Waypoint minimum-jerk spline: interpolation, rest ends, C^4 knots, closed-form 2-point case,
minimality of integral jerk^2 against independently built quintic-Hermite competitors, and file errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.core.config import ConfigError
from nrd.trajectories import Trajectory, WaypointTrajectory, load_waypoints, waypoint_times_from_speed

TIMES = [0.0, 1.5, 2.5, 4.0, 6.0]
POS = [[0.0, 0.0, -1.0], [1.0, 0.5, -1.2], [1.5, -0.5, -1.5], [0.0, -1.0, -1.0], [0.5, 0.0, -1.25]]
YAW = [0.0, 0.5, 3.5, 7.0, 6.0]  # unwrapped: more than a turn


@pytest.fixture(scope="module")
def wp():
    return WaypointTrajectory(TIMES, POS, YAW)


def test_passes_through_the_waypoints_and_holds(wp):
    assert isinstance(wp, Trajectory) and wp.duration_s == 6.0 and wp.period_s is None
    for t, p, y in zip(TIMES, POS, YAW):
        for tt in (t, t - 1e-12 if t > 0 else t, t + 1e-12):
            s = wp.sample(tt)
            np.testing.assert_allclose(s.pos_ned_m, p, atol=1e-9)
            assert s.yaw_rad == pytest.approx(y, abs=1e-9)
    after = wp.sample(100.0)
    np.testing.assert_array_equal(after.pos_ned_m, POS[-1])
    assert np.all(after.stack()[1:] == 0.0) and after.yaw_rad == YAW[-1]


def test_rest_at_both_ends(wp):
    # inside the first/last segment at distance e from the end: v = O(e^2 jerk), a = O(e jerk)
    e = 1e-7
    for t in (e, 6.0 - e):
        s = wp.sample(t).stack()
        assert np.all(np.abs(s[1]) < 1e-10) and np.all(np.abs(s[2]) < 1e-5)


def test_c4_at_interior_knots(wp):
    # left/right limits at e = 1e-9: the jump allowed is the crackle (5th derivative) * 2e, < 1e-6 here
    e = 1e-9
    for t in TIMES[1:-1]:
        left, right = wp.sample(t - e).stack(), wp.sample(t + e).stack()
        scale = 1.0 + np.abs(left).max(axis=1, keepdims=True)
        assert np.all(np.abs(left - right) <= 1e-6 * scale), (t, left - right)
    # the 5th derivative does jump (else the spline would be one global quintic)
    h = 1e-5
    t = TIMES[2]
    d5_left = (wp.sample(t - h).snap_ned_mps4 - wp.sample(t - 2 * h).snap_ned_mps4) / h
    d5_right = (wp.sample(t + 2 * h).snap_ned_mps4 - wp.sample(t + h).snap_ned_mps4) / h
    assert np.max(np.abs(d5_left - d5_right)) > 1.0


@settings(max_examples=40, deadline=None)
@given(t=st.floats(0.01, 5.99))
def test_derivatives_are_exact_inside_segments(wp, t):
    h = 1e-4  # 4th-order stencil: truncation h^4 |f^(5)| / 30, f^(5) <= ~1e3 -> 3e-15; round-off ~ 1e-12 |f| / h
    if min(abs(t - k) for k in TIMES) < 3 * h:
        t += 4 * h
    w = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0
    stacks = np.array([wp.sample(t + k * h).stack() for k in (-2, -1, 0, 1, 2)])
    exact = stacks[2]
    for row in range(1, 5):
        fd = np.tensordot(w, stacks[:, row - 1], axes=1) / h
        cols = 4 if row <= 2 else 3
        assert np.all(np.abs(fd[:cols] - exact[row, :cols]) <= 1e-6 * (1 + np.abs(exact[row, :cols])))


@settings(max_examples=30, deadline=None)
@given(
    T=st.floats(0.2, 30.0),
    t0=st.floats(0.0, 5.0),
    a=st.tuples(*[st.floats(-10, 10)] * 3),
    b=st.tuples(*[st.floats(-10, 10)] * 3),
    u=st.floats(0.0, 1.0),
)
def test_two_points_give_the_minimum_jerk_quintic(T, t0, a, b, u):
    traj = WaypointTrajectory([t0, t0 + T], [a, b], [0.0, 1.0])
    s = u
    shape = 10 * s**3 - 15 * s**4 + 6 * s**5
    dshape = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
    d = np.subtract(b, a)
    smp = traj.sample(t0 + u * T)
    np.testing.assert_allclose(smp.pos_ned_m, np.add(a, d * shape), atol=1e-9 * (1 + np.abs(d).max()))
    np.testing.assert_allclose(smp.vel_ned_mps, d * dshape, atol=1e-9 * (1 + np.abs(d).max() / T))
    assert smp.yaw_rad == pytest.approx(shape, abs=1e-9)
    np.testing.assert_array_equal(traj.sample(t0 * u).pos_ned_m, a)  # before the first time: held


# --- minimality of integral jerk^2 -------------------------------------------------------

GL_X, GL_W = np.polynomial.legendre.leggauss(3)  # exact for polynomials of degree <= 5 (jerk^2 is quartic)


def _jerk_sq_integral_of(traj) -> float:
    total = 0.0
    for t0, t1 in zip(TIMES[:-1], TIMES[1:]):
        ts = 0.5 * (t1 - t0) * GL_X + 0.5 * (t0 + t1)
        j2 = [float(np.sum(traj.sample(t).jerk_ned_mps3 ** 2)) for t in ts]
        total += 0.5 * (t1 - t0) * float(np.dot(GL_W, j2))
    return total


def _hermite_jerk_sq(knot_v: np.ndarray, knot_a: np.ndarray) -> float:
    """Integral jerk^2 of piecewise quintics with given position/velocity/acceleration at every knot."""
    total = 0.0
    for i, (t0, t1) in enumerate(zip(TIMES[:-1], TIMES[1:])):
        h = t1 - t0
        M = np.array(
            [
                [1, 0, 0, 0, 0, 0],
                [0, 1, 0, 0, 0, 0],
                [0, 0, 2, 0, 0, 0],
                [1, h, h**2, h**3, h**4, h**5],
                [0, 1, 2 * h, 3 * h**2, 4 * h**3, 5 * h**4],
                [0, 0, 2, 6 * h, 12 * h**2, 20 * h**3],
            ]
        )
        for ax in range(3):
            rhs = [POS[i][ax], knot_v[i, ax], knot_a[i, ax], POS[i + 1][ax], knot_v[i + 1, ax], knot_a[i + 1, ax]]
            c = np.polynomial.Polynomial(np.linalg.solve(M, rhs))
            jerk_sq = c.deriv(3) ** 2
            total += float(jerk_sq.integ()(h) - jerk_sq.integ()(0.0))
    return total


@pytest.fixture(scope="module")
def knots(wp):
    v = np.array([wp.sample(t).vel_ned_mps if 0 < t < 6 else np.zeros(3) for t in TIMES])
    a = np.array([wp.sample(t).acc_ned_mps2 if 0 < t < 6 else np.zeros(3) for t in TIMES])
    return v, a


def test_hermite_rebuild_matches_and_rest_at_each_waypoint_is_worse(wp, knots):
    v, a = knots
    j_spline = _jerk_sq_integral_of(wp)
    assert _hermite_jerk_sq(v, a) == pytest.approx(j_spline, rel=1e-9)  # same curve: quintic per segment
    j_stop = _hermite_jerk_sq(np.zeros_like(v), np.zeros_like(a))  # stop at every waypoint
    assert j_stop > 1.5 * j_spline


@settings(max_examples=40, deadline=None)
@given(
    dv=st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9),
    da=st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9),
    size=st.floats(1e-3, 2.0),
)
def test_perturbing_interior_knot_derivatives_increases_jerk(wp, knots, dv, da, size):
    v, a = (k.copy() for k in knots)
    v[1:-1] += size * np.reshape(dv, (3, 3))
    a[1:-1] += size * np.reshape(da, (3, 3))
    j0 = _jerk_sq_integral_of(wp)
    assert _hermite_jerk_sq(v, a) >= j0 * (1 - 1e-9)


def test_times_from_speed_with_floor():
    t = waypoint_times_from_speed([[0, 0, 0], [3, 4, 0], [3, 4, 0.1], [3, 4, 0.1]], 0.5, 1.0)
    np.testing.assert_allclose(t, [0.0, 10.0, 11.0, 12.0])


@pytest.mark.parametrize(
    "args,match",
    [
        (([0.0], [[0, 0, 0]]), "at least 2 waypoints"),
        (([0.0, 1.0], [[0, 0, 0]]), r"shape \(2, 3\)"),
        (([0.0, 1.0, 1.0], [[0, 0, 0]] * 3), "waypoint 2 has t=1 s <= waypoint 1's 1 s"),
        (([-1.0, 1.0], [[0, 0, 0]] * 2), "waypoint 0 has time -1 s < 0"),
        (([0.0, 1.0], [[0, 0, 0], [0, float("nan"), 0]]), "positions_ned_m of waypoint 1 is not finite"),
    ],
)
def test_constructor_errors(args, match):
    with pytest.raises(ValueError, match=match):
        WaypointTrajectory(*args)


# --- files ---------------------------------------------------------------------------------


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_yaml_ned_with_times(tmp_path):
    p = _write(
        tmp_path,
        "square.yaml",
        """
frame: ned
waypoints:
  - {pos_m: [0, 0, -1], yaw_deg: 0, t_s: 0}
  - {pos_m: [1, 0, -1], yaw_deg: 90, t_s: 2}
  - {pos_m: [1, 1, -1], t_s: 4}
""",
    )
    traj = load_waypoints(p)
    assert traj.name == "square" and traj.duration_s == 4.0
    np.testing.assert_allclose(traj.sample(2.0).pos_ned_m, [1, 0, -1], atol=1e-12)
    assert traj.sample(4.0).yaw_rad == pytest.approx(math.pi / 2)  # yaw defaults to the previous waypoint's


def test_yaml_enu_is_converted_and_speed_gives_times(tmp_path):
    p = _write(
        tmp_path,
        "enu.yml",
        """
frame: enu
speed_mps: 0.5
min_segment_s: 2.0
name: east_then_up
waypoints:
  - {pos_m: [0, 0, 1], yaw_deg: 0}
  - {pos_m: [2, 0, 1], yaw_deg: 90}
  - {pos_m: [2, 0, 1.5], yaw_deg: 450}
""",
    )
    traj = load_waypoints(p)
    assert traj.name == "east_then_up"
    np.testing.assert_allclose(traj.times_s, [0.0, 4.0, 6.0])  # 2 m at 0.5 m/s; 0.5 m floored to 2 s
    # ENU (x East, y North, z Up) -> NED: East 2 m -> y = 2, Up 1 m -> z = -1
    np.testing.assert_allclose(traj.positions_ned_m, [[0, 0, -1], [0, 2, -1], [0, 2, -1.5]])
    # ENU yaw 0 faces East = NED yaw +90 deg; ENU +90 (North) = NED 0; a further +360 about Up = -360 about Down
    np.testing.assert_allclose(np.degrees(traj.yaws_rad), [90.0, 0.0, -360.0], atol=1e-9)


def test_csv(tmp_path):
    p = _write(tmp_path, "path.csv", "# a comment\nt_s,x_m,y_m,z_m,yaw_deg\n0,0,0,-1,0\n1.5,1,0,-1,45\n\n3,1,1,-1.5,90\n")
    traj = load_waypoints(p)
    np.testing.assert_allclose(traj.times_s, [0, 1.5, 3])
    np.testing.assert_allclose(traj.sample(3.0).pos_ned_m, [1, 1, -1.5])
    assert traj.sample(1.5).yaw_rad == pytest.approx(math.pi / 4)
    no_yaw = load_waypoints(_write(tmp_path, "p2.csv", "t_s, x_m, y_m, z_m\n0,0,0,0\n1,1,0,0\n"))
    assert no_yaw.sample(1.0).yaw_rad == 0.0


@pytest.mark.parametrize(
    "text,match",
    [
        ("waypoints: []\n", r"waypoints: needs at least 2 waypoints, got 0"),
        ("waypoints:\n  - {pos_m: [0, 0, 0], t_s: 0}\n", r"at least 2 waypoints, got 1"),
        ("", r"waypoints: required key is missing"),
        ("speed: 1\nwaypoints: []\n", r"speed: unknown key; allowed keys here: .*speed_mps"),
        ("frame: ecef\nwaypoints: []\n", r"frame: 'ecef' is not allowed; choose one of ned, enu"),
        (
            "speed_mps: 1\nwaypoints:\n  - {pos_m: [0, 0, 0]}\n  - {pos_m: [1, 0], yaw_deg: 3}\n",
            r"waypoints\[1\]\.pos_m: expected a list of 3 values, got 2",
        ),
        (
            "speed_mps: 1\nwaypoints:\n  - {pos_m: [0, 0, 0]}\n  - {pos_m: [1, 0, 0], yaw: 3}\n",
            r"waypoints\[1\]\.yaw: unknown key; allowed keys here: pos_m, t_s, yaw_deg",
        ),
        (
            "waypoints:\n  - {pos_m: [0, 0, 0], t_s: 0}\n  - {pos_m: [1, 0, 0], t_s: 2}\n  - {pos_m: [2, 0, 0], t_s: 2}\n",
            r"waypoints\[2\]\.t_s: 2 s is not after waypoint 1's 2 s; times must increase strictly",
        ),
        (
            "waypoints:\n  - {pos_m: [0, 0, 0], t_s: 0}\n  - {pos_m: [1, 0, 0]}\n",
            r"waypoints\[1\]\.t_s: missing; give t_s on every waypoint or on none",
        ),
        (
            "speed_mps: 1\nwaypoints:\n  - {pos_m: [0, 0, 0], t_s: 0}\n  - {pos_m: [1, 0, 0], t_s: 1}\n",
            r"speed_mps: given together with waypoint t_s",
        ),
        ("waypoints:\n  - {pos_m: [0, 0, 0]}\n  - {pos_m: [1, 0, 0]}\n", r"speed_mps: required when the waypoints have no t_s"),
        ("speed_mps: 0\nwaypoints: []\n", r"speed_mps: 0.0 m/s is out of range; allowed: > 0 m/s"),
        ("waypoints:\n  - {pos_m: [0, 0, 0], t_s: -1}\n  - {pos_m: [1, 0, 0], t_s: 1}\n", r"waypoints\[0\]\.t_s: -1.0 s is out of range"),
        ("waypoints: [\n", r"not valid YAML at line"),
    ],
)
def test_bad_yaml_names_file_key_and_fix(tmp_path, text, match):
    p = _write(tmp_path, "bad.yaml", text)
    with pytest.raises(ConfigError, match=match) as exc:
        load_waypoints(p)
    assert str(p) in str(exc.value)


@pytest.mark.parametrize(
    "text,match",
    [
        ("t_s,x_m,y_m\n0,0,0\n1,1,1\n", r"line 1 \(header\): missing column 'z_m'; expected header t_s,x_m,y_m,z_m"),
        ("t_s,x_m,y_m,z_m,roll\n", r"unknown column 'roll'"),
        ("t_s,x_m,y_m,z_m\n0,0,0,0\n1,1,1\n", r"line 3 \(waypoint 1\): expected 4 values"),
        ("t_s,x_m,y_m,z_m\n0,0,0,0\n1,one,1,1\n", r"line 3 \(waypoint 1\): not all numbers"),
        ("t_s,x_m,y_m,z_m\n0,0,0,0\n0,1,1,1\n", r"line 3 \(waypoint 1\) t_s: 0 s is not after waypoint 0's 0 s"),
        ("t_s,x_m,y_m,z_m\n0,0,0,0\n", r"needs at least 2 waypoint rows, got 1"),
        ("", r"empty file"),
        ("t_s,x_m,y_m,z_m\n0,0,0,0\n1,nan,0,0\n", r"line 3 \(waypoint 1\): non-finite value"),
    ],
)
def test_bad_csv_names_file_line_and_fix(tmp_path, text, match):
    p = _write(tmp_path, "bad.csv", text)
    with pytest.raises(ConfigError, match=match) as exc:
        load_waypoints(p)
    assert str(p) in str(exc.value)


def test_missing_file_and_unknown_type(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_waypoints(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match=r"unknown waypoint file type '.txt'; use .yaml, .yml or .csv"):
        load_waypoints(_write(tmp_path, "w.txt", "x"))


@pytest.mark.parametrize("t", [-0.5, float("nan"), "soon"])
def test_bad_sample_time(wp, t):
    with pytest.raises(ValueError, match="t_s must be a finite number >= 0 s"):
        wp.sample(t)
