"""Linear predictor: Van Loan discretization vs numerical integration, J vs closed form,
and first-order agreement with the nonlinear predictor near hover."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nrd.control.linear_predictor import LinearPredictor, discretize, linear_model
from nrd.control.nonlinear_predictor import NonlinearPredictor
from nrd.core.frames import GRAVITY_MPS2 as G

MASS = 1.69
T = 0.8


def _integrate_affine(A, B, c, x0, u, horizon):
    sol = solve_ivp(lambda t, x: A @ x + B @ u + c, (0.0, horizon), x0, method="DOP853", rtol=1e-13, atol=1e-13)
    return sol.y[:, -1]


@pytest.mark.parametrize("horizon", [0.3, 0.8, 1.2])
def test_van_loan_matches_numerical_integration(horizon):
    A, B, c = linear_model(MASS)
    At, Bt, dt = discretize(A, B, c, horizon)
    zero4, zero9 = np.zeros(4), np.zeros(9)
    for i in range(9):  # columns of A~: free response from unit states, no input, no gravity
        e = np.eye(9)[i]
        np.testing.assert_allclose(At[:, i], _integrate_affine(A, B, zero9, e, zero4, horizon), atol=1e-9)
    for j in range(4):  # columns of B~: forced response from rest to a unit input
        np.testing.assert_allclose(Bt[:, j], _integrate_affine(A, B, zero9, zero9, np.eye(4)[j], horizon), atol=1e-9)
    np.testing.assert_allclose(dt, _integrate_affine(A, B, c, zero9, zero4, horizon), atol=1e-9)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x0, u = rng.normal(size=9), rng.normal(size=4)
        np.testing.assert_allclose(At @ x0 + Bt @ u + dt, _integrate_affine(A, B, c, x0, u, horizon), atol=1e-9)


def test_jacobian_closed_form():
    p = LinearPredictor(MASS, T)
    expected = np.array(
        [
            [0.0, 0.0, -G * T**3 / 6.0, 0.0],
            [0.0, G * T**3 / 6.0, 0.0, 0.0],
            [-(T**2) / (2.0 * MASS), 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, T],
        ]
    )
    np.testing.assert_allclose(p.jacobian(), expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(p.J_inv @ expected, np.eye(4), atol=1e-12)


def test_hover_prediction_is_current_position():
    p = LinearPredictor(MASS, T)
    x = [0.3, -0.2, -1.25, 0, 0, 0, 0, 0, 0.4]
    rho = p.predict(x, [MASS * G, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(rho, [0.3, -0.2, -1.25, 0.4], atol=1e-12)


def test_signs_follow_physics():
    """Nose down (pitch < 0) moves north, right roll moves east, more thrust climbs (z decreases)."""
    p = LinearPredictor(MASS, T)
    hover = [MASS * G, 0.0, 0.0, 0.0]
    assert p.predict([0, 0, 0, 0, 0, 0, 0.0, -0.1, 0.0], hover)[0] > 0.0
    assert p.predict([0, 0, 0, 0, 0, 0, 0.1, 0.0, 0.0], hover)[1] > 0.0
    assert p.predict([0] * 9, [MASS * G + 1.0, 0, 0, 0])[2] < 0.0
    assert p.predict([0] * 9, [MASS * G, 0, 0, 0.5])[3] == pytest.approx(0.5 * T)


def test_first_order_agreement_with_nonlinear_near_hover():
    """rho_nonlinear - rho_linear = O(eps^2) for perturbations eps * d about hover at yaw 0."""
    lin = LinearPredictor(MASS, T)
    nl = NonlinearPredictor(MASS, T, step_s=0.01)
    x0 = np.array([0.5, -0.3, -1.25, 0, 0, 0, 0, 0, 0.0])
    u0 = np.array([MASS * G, 0, 0, 0])
    rng = np.random.default_rng(3)
    dx, du = rng.normal(size=9), rng.normal(size=4)
    dx[:3] = 0.0  # position enters both exactly
    gaps = []
    for eps in (1e-2, 5e-3, 2.5e-3):
        x, u = x0 + eps * dx, u0 + eps * du * np.array([MASS * G, 1, 1, 1])
        gaps.append(np.max(np.abs(np.array(nl.predict(x, u)) - np.array(lin.predict(x, u)))))
    assert gaps[0] < 1e-2 * 1.0  # small compared with eps * |J| ~ 1e-2
    ratio1, ratio2 = gaps[0] / gaps[1], gaps[1] / gaps[2]
    assert 3.5 < ratio1 < 4.5 and 3.5 < ratio2 < 4.5, (gaps, ratio1, ratio2)
    np.testing.assert_allclose(nl.jacobian(x0, u0), lin.jacobian(), atol=1e-12)


def test_rejects_bad_parameters():
    with pytest.raises(ValueError, match="mass_kg"):
        LinearPredictor(0.0, T)
    with pytest.raises(ValueError, match="horizon_s"):
        LinearPredictor(MASS, -1.0)
