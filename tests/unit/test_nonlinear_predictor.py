"""Nonlinear predictor: RK4 vs an independent quaternion integration, convergence order,
the exact Jacobian vs central finite differences, and the model's own Jacobians."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from nrd.control.model import point_mass_dynamics, point_mass_jacobians
from nrd.control.nonlinear_predictor import NonlinearPredictor
from nrd.core.frames import GRAVITY_MPS2 as G
from nrd.core.frames import euler_from_quat, quat_from_euler, rotmat_from_quat

MASS = 1.69
T = 0.8


def _quaternion_truth(x, u, horizon):
    """Same physics integrated in (p, v, q) with q' = q (x) (0, w)/2: no Euler angles involved."""
    F, p, q, r = u
    q0 = quat_from_euler(x[6], x[7], x[8])

    def f(t, s):
        qw, qx, qy, qz = s[6:10]
        qn = s[6:10] / np.linalg.norm(s[6:10])
        acc = np.array([0, 0, G]) - (F / MASS) * rotmat_from_quat(qn)[:, 2]
        dq = 0.5 * np.array([-qx * p - qy * q - qz * r, qw * p + qy * r - qz * q,
                             qw * q - qx * r + qz * p, qw * r + qx * q - qy * p])
        return np.concatenate([s[3:6], acc, dq])

    s0 = np.concatenate([x[:6], q0])
    sol = solve_ivp(f, (0, horizon), s0, method="DOP853", rtol=1e-12, atol=1e-12)
    s = sol.y[:, -1]
    psi_turn = x[8] + (euler_from_quat(s[6:10])[2] - x[8] + math.pi) % (2 * math.pi) - math.pi
    return np.array([s[0], s[1], s[2], psi_turn])


CASES = [
    ([0.1, 0.2, -1.0, 0.4, -0.3, 0.2, 0.1, -0.15, 0.3], [MASS * G * 1.1, 0.5, -0.4, 0.3]),
    ([0.0, 0.0, -1.25, 1.5, 0.0, 0.0, -0.4, 0.3, -2.0], [MASS * G * 0.8, -0.8, 0.8, -0.8]),
    ([0.0] * 9, [MASS * G, 0.0, 0.0, 0.0]),
]


@pytest.mark.parametrize("x,u", CASES)
def test_rk4_matches_independent_quaternion_integration(x, u):
    truth = _quaternion_truth(np.array(x), u, T)
    fine = NonlinearPredictor(MASS, T, step_s=0.005).predict(x, u)
    coarse = NonlinearPredictor(MASS, T, step_s=0.05).predict(x, u)
    np.testing.assert_allclose(fine, truth, atol=1e-9)
    np.testing.assert_allclose(coarse, truth, atol=2e-5)  # default step: RK4 error well below a millimetre


def test_rk4_is_fourth_order():
    x, u = CASES[1]
    truth = _quaternion_truth(np.array(x), u, T)
    errs = [np.max(np.abs(np.array(NonlinearPredictor(MASS, T, step_s=h).predict(x, u)) - truth))
            for h in (0.2, 0.1, 0.05)]
    for a, b in zip(errs, errs[1:]):
        assert 12.0 < a / b < 20.0, errs


def test_step_divides_horizon():
    p = NonlinearPredictor(MASS, 0.8, step_s=0.03)
    assert p.n_steps == 27 and p.step_s * p.n_steps == pytest.approx(0.8)


finite = st.floats(-1.0, 1.0)


@settings(max_examples=40, deadline=None)
@given(
    pos=st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    vel=st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    att=st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-3.1, 3.1)),
    thrust_scale=st.floats(0.5, 1.6),
    rates=st.lists(finite, min_size=3, max_size=3),
)
def test_jacobian_matches_central_differences(pos, vel, att, thrust_scale, rates):
    pred = NonlinearPredictor(MASS, T)
    x = [*pos, *vel, *att]
    u = [MASS * G * thrust_scale, *rates]
    J = np.array(pred.jacobian(x, u))
    Jfd = np.zeros((4, 4))
    for j in range(4):
        h = 1e-5 * (MASS * G if j == 0 else 1.0)
        up, um = list(u), list(u)
        up[j] += h
        um[j] -= h
        Jfd[:, j] = (np.array(pred.predict(x, up)) - np.array(pred.predict(x, um))) / (2 * h)
    scale = np.max(np.abs(Jfd))
    np.testing.assert_allclose(J, Jfd, rtol=1e-6, atol=1e-6 * scale)


def test_model_jacobians_match_finite_differences():
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = rng.uniform(-0.7, 0.7, 9)
        u = np.array([MASS * G, *rng.uniform(-1, 1, 3)])
        fx, fu = point_mass_jacobians(x, u, MASS)
        for j in range(9):
            d = np.eye(9)[j] * 1e-6
            col = (point_mass_dynamics(x + d, u, MASS) - point_mass_dynamics(x - d, u, MASS)) / 2e-6
            np.testing.assert_allclose(fx[:, j], col, atol=1e-7)
        for j in range(4):
            d = np.eye(4)[j] * 1e-6
            col = (point_mass_dynamics(x, u + d, MASS) - point_mass_dynamics(x, u - d, MASS)) / 2e-6
            np.testing.assert_allclose(fu[:, j], col, atol=1e-7)


def test_zero_thrust_has_no_horizontal_authority():
    pred = NonlinearPredictor(MASS, T)
    with pytest.raises(np.linalg.LinAlgError, match="singular"):
        pred.predict_and_solve([0] * 9, [0.0, 0.0, 0.0, 0.0], [0, 0, 0, 0], lambda a: a)


def test_rejects_bad_parameters():
    with pytest.raises(ValueError, match="step_s"):
        NonlinearPredictor(MASS, 0.8, step_s=1.0)
    with pytest.raises(ValueError, match="mass_kg"):
        NonlinearPredictor(-1.0, 0.8)
