"""Flatness map checked independently: hover, the horizontal circle's closed form, the model
equation itself, body rates from numerical differentiation of the attitude, thrust rate from
finite differences, and integration of the model driven by the flat inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from nrd.core.frames import GRAVITY_MPS2, body_z_ned_from_euler, euler_from_rotmat, rotmat_from_euler, wrap_pi
from nrd.trajectories import RefSample, flat_inputs, flat_inputs_batch, flat_thrust_rate, make_trajectory

E3 = np.array([0.0, 0.0, 1.0])
MASS = 1.7

# trajectories that tilt about both axes, with yaw spin and a fixed non-zero yaw
CASES = [
    ("lemniscate_horizontal", dict(period_s=3.14, yaw_period_s=4.0)),
    ("helix", dict(period_s=3.14, yaw_period_s=-3.0)),
    ("circle_vertical", dict(yaw0_rad=0.7)),
    ("lemniscate_vertical_tall", dict(period_s=3.14, yaw0_rad=-2.0)),
    ("circle_horizontal", dict(yaw_period_s=2.5)),
]


def _traj(i):
    name, kw = CASES[i]
    return make_trajectory(name, **kw)


def _R(traj, t):
    f = flat_inputs(traj.sample(t), MASS)
    return rotmat_from_euler(f.roll_rad, f.pitch_rad, f.yaw_rad)


def test_hover_is_weight_and_no_rates():
    s = make_trajectory("hover", yaw0_rad=0.4).sample(3.0)
    thrust, rates, roll, pitch, yaw = flat_inputs(s, MASS)
    assert thrust == pytest.approx(MASS * GRAVITY_MPS2, rel=1e-15)
    assert np.all(rates == 0.0) and roll == 0.0 and pitch == 0.0 and yaw == pytest.approx(0.4)
    assert flat_thrust_rate(s, MASS) == 0.0


@settings(max_examples=25, deadline=None)
@given(t=st.floats(0.0, 20.0), period=st.floats(2.0, 10.0), radius=st.floats(0.2, 2.0))
def test_horizontal_circle_closed_form(t, period, radius):
    traj = make_trajectory("circle_horizontal", period_s=period, ramp_s=0.0, scale=radius / 0.8)
    w = 2 * math.pi / period
    f = flat_inputs(traj.sample(t), MASS)
    assert f.thrust_n == pytest.approx(MASS * math.hypot(GRAVITY_MPS2, radius * w * w), rel=1e-12)
    tilt = math.acos(math.cos(f.roll_rad) * math.cos(f.pitch_rad))  # angle between body z and world z
    assert tilt == pytest.approx(math.atan(radius * w * w / GRAVITY_MPS2), abs=1e-12)
    # z_b sweeps a cone of half-angle tilt at rate w, so |dz_b/dt| = |(q, -p)| = w sin(tilt)
    assert np.hypot(*f.rates_frd_radps[:2]) == pytest.approx(w * math.sin(tilt), rel=1e-9)


@pytest.mark.parametrize("i", range(len(CASES)))
@settings(max_examples=20, deadline=None)
@given(t=st.floats(0.0, 15.0))
def test_model_equation_and_euler_yaw(i, t):
    """m a = m g e3 - F R e3 holds, and the Z-Y-X yaw of R is the reference yaw."""
    s = _traj(i).sample(t)
    f = flat_inputs(s, MASS)
    zb = body_z_ned_from_euler(f.roll_rad, f.pitch_rad, f.yaw_rad)
    np.testing.assert_allclose(MASS * np.asarray(s.acc_ned_mps2), MASS * GRAVITY_MPS2 * E3 - f.thrust_n * zb, atol=1e-12)
    _, _, yaw = euler_from_rotmat(rotmat_from_euler(f.roll_rad, f.pitch_rad, f.yaw_rad))
    assert wrap_pi(yaw - s.yaw_rad) == pytest.approx(0.0, abs=1e-12)
    assert f.thrust_n > 0


@pytest.mark.parametrize("i", range(len(CASES)))
@settings(max_examples=20, deadline=None)
@given(t=st.floats(0.01, 15.0))
def test_body_rates_match_numerical_attitude_derivative(i, t):
    """w_body ~ Log(R(t-h)^T R(t+h)) / (2h), error O(h^2 |w''|) ~ 1e-8 * 1e2 for h = 1e-4."""
    traj = _traj(i)
    h = 1e-4
    w_num = Rotation.from_matrix(_R(traj, t - h).T @ _R(traj, t + h)).as_rotvec() / (2 * h)
    w = flat_inputs(traj.sample(t), MASS).rates_frd_radps
    np.testing.assert_allclose(w, w_num, atol=1e-5 * (1 + np.abs(w).max()))


@pytest.mark.parametrize("i", range(len(CASES)))
@settings(max_examples=15, deadline=None)
@given(t=st.floats(0.01, 15.0))
def test_thrust_rate_matches_finite_difference(i, t):
    traj = _traj(i)
    h = 1e-4
    fd = (flat_inputs(traj.sample(t + h), MASS).thrust_n - flat_inputs(traj.sample(t - h), MASS).thrust_n) / (2 * h)
    assert flat_thrust_rate(traj.sample(t), MASS) == pytest.approx(fd, abs=1e-5 * (1 + abs(fd)))


@pytest.mark.parametrize("i", [0, 1])
def test_integrating_the_model_with_flat_inputs_follows_the_trajectory(i):
    """p' = v, v' = g e3 - (F/m) R e3, R' = R [w]x with F, w from flat_inputs: p(t) tracks the reference."""
    traj = _traj(i)
    t0, t1 = 0.5, 4.5  # through the end of the ramp (3.14 s) into steady motion

    def hat(w):
        return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])

    def rhs(t, x):
        v, R = x[3:6], x[6:].reshape(3, 3)
        f = flat_inputs(traj.sample(t), MASS)
        dv = GRAVITY_MPS2 * E3 - f.thrust_n / MASS * (R @ E3)
        return np.concatenate([v, dv, (R @ hat(f.rates_frd_radps)).ravel()])

    s0 = traj.sample(t0)
    x0 = np.concatenate([s0.pos_ned_m, s0.vel_ned_mps, _R(traj, t0).ravel()])
    sol = solve_ivp(rhs, (t0, t1), x0, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True)
    assert sol.success
    for t in np.linspace(t0, t1, 9):
        x = sol.sol(t)
        np.testing.assert_allclose(x[:3], traj.sample(t).pos_ned_m, atol=1e-6)
        np.testing.assert_allclose(x[6:].reshape(3, 3), _R(traj, t), atol=1e-6)


def test_batch_matches_scalar():
    traj = _traj(0)
    ts = np.linspace(0, 10, 37)
    st_ = np.array([traj.sample(t).stack() for t in ts])
    fb = flat_inputs_batch(st_[:, 2, :3], st_[:, 3, :3], st_[:, 0, 3], st_[:, 1, 3], MASS)
    for k, t in enumerate(ts):
        f = flat_inputs(traj.sample(t), MASS)
        assert fb.thrust_n[k] == pytest.approx(f.thrust_n, rel=1e-14)
        np.testing.assert_allclose(fb.rates_frd_radps[k], f.rates_frd_radps, atol=1e-13)


def test_errors():
    z = np.zeros(3)
    falling = RefSample(z, z, np.array([0.0, 0.0, GRAVITY_MPS2]), z, z)
    with pytest.raises(ValueError, match=r"equals gravity \(free fall\)"):
        flat_inputs(falling, MASS)
    hover = RefSample(z, z, z, z, z)
    for m in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="mass_kg must be"):
            flat_inputs(hover, m)
    with pytest.raises(ValueError, match="sample must be a RefSample"):
        flat_inputs((z, z), MASS)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        flat_inputs_batch(np.zeros((4, 2)), np.zeros((4, 2)), np.zeros(4), np.zeros(4), MASS)
