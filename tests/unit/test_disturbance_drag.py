"""nrd.control.disturbance with the drag error estimated on the same innovation (docs/stability.md section 9).

A level point mass on a horizontal circle, its velocity v(t) given (v = V (-sin wt, cos wt)), plant acceleration
a = a_m(model drag) - (dD_true / m) v + d: the measured velocity integrated by RK4 at 1 ms from the plant's own
equation, independent of the observer's Euler step.  Checks: the joint estimate converges to both (d, dD_true);
the Lyapunov function V = e^2/2 + d~^2/(2 l2) + dD~^2/(2 gamma_D) of the continuous error system never grows
(within the Euler step's O(dt) slack); at hover (v = 0) dD does not move; a hold (adapt_drag=False) holds it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nrd.control.disturbance import DisturbanceObserver

M, W, WD = 1.0, 2.0, 2.0
D_MODEL = (1.0, 1.0, 1.0)


def _circle(t, speed=1.6, omega=2.0):
    return np.array([-speed * math.sin(omega * t), speed * math.cos(omega * t), 0.0])


def _command(t):
    """The horizontal acceleration the controller commands on the circle (the model's: its drag supplied)."""
    a_ref = -2.0 * np.array([1.6 * math.cos(2.0 * t), 1.6 * math.sin(2.0 * t)])  # d/dt of _circle
    return a_ref + np.asarray(D_MODEL[:2]) / M * _circle(t)[:2]


def _attitude(a_xy):
    """(roll, pitch, thrust N) at yaw 0 whose specific force gives horizontal a_xy and no vertical acceleration:
    F/m R e3 = (-a_x, -a_y, g) with R e3 = (sin th cos ph, -sin ph, cos th cos ph)."""
    g = 9.80665
    f = math.sqrt(a_xy[0] ** 2 + a_xy[1] ** 2 + g * g)
    return math.asin(a_xy[1] / f), math.atan2(-a_xy[0], g), M * f


def _fly(d_true, dD_true, velocity, t_end=20.0, dt=0.01, adapt=True, command=_command):
    """The observer fed the plant's measured velocity and the commanded attitude and thrust; returns the
    observer and the Lyapunov history."""
    obs = DisturbanceObserver(W, M, D_MODEL, limit_mps2=3.0, axes=(True, True, False), drag_adapt_radps=WD)
    d_true, dD_true = np.asarray(d_true), np.asarray(dD_true)
    lyap = []
    for k in range(int(round(t_end / dt))):
        t = k * dt
        v = velocity(t)
        roll, pitch, thrust = _attitude(command(t))
        obs.update(v, roll, pitch, 0.0, thrust, dt, adapt_drag=adapt)
        e = v[:2] - np.asarray(obs.v_hat[:2])
        dt_err = d_true[:2] - np.asarray(obs.d_hat[:2])
        dD_err = dD_true[:2] - np.asarray(obs.delta[:2])
        lyap.append(float(0.5 * (e @ e) + 0.5 * (dt_err @ dt_err) / obs.l2 + 0.5 * (dD_err @ dD_err) / obs.gamma_d))
    return obs, np.asarray(lyap)


def _plant_velocity(d_true, dD_true, t_end=20.0):
    """v(t) of a vehicle flown around the circle by a controller whose commanded force is the model's (so the
    plant's extra terms show): v' = a_ref - (dD_true/m) v + d, integrated by RK4 (1 ms), a_ref the circle's."""
    h = 1e-3
    n = int(round(t_end / h)) + 1
    v = _circle(0.0)
    out = [v.copy()]
    d_true, dD_true = np.asarray(d_true, float), np.asarray(dD_true, float)

    def f(t, v):  # the commanded acceleration, the model's drag, and what the model lacks
        a = np.zeros(3)
        a[:2] = _command(t)
        return a - np.asarray(D_MODEL) / M * v - dD_true / M * v + d_true
    for k in range(n - 1):
        t = k * h
        k1 = f(t, v)
        k2 = f(t + h / 2, v + h / 2 * k1)
        k3 = f(t + h / 2, v + h / 2 * k2)
        k4 = f(t + h, v + h * k3)
        v = v + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(v.copy())
    arr = np.asarray(out)
    return lambda t: arr[min(int(round(t / h)), n - 1)]


def test_a_constant_force_and_a_drag_error_are_told_apart_on_a_circle():
    d_true, dD_true = (0.6, -0.3, 0.0), (2.0, 2.0, 0.0)  # SIH_KDV 3 against a model of 1, and a steady force
    obs, lyap = _fly(d_true, dD_true, _plant_velocity(d_true, dD_true))
    assert obs.d_hat[0] == pytest.approx(0.6, abs=0.05) and obs.d_hat[1] == pytest.approx(-0.3, abs=0.05)
    assert obs.delta[0] == pytest.approx(2.0, abs=0.05) and obs.delta[1] == pytest.approx(2.0, abs=0.05)
    assert obs.drag_n_per_mps[:2] == pytest.approx((3.0, 3.0), abs=0.05) and obs.d_hat[2] == 0.0
    assert lyap[-1] < 1e-3 * lyap[0]
    growth = np.diff(lyap)
    assert growth.max() <= 0.02 * lyap[0] * 0.01  # V' = -l1 e^2 <= 0, up to the Euler step's slack


def test_at_hover_the_drag_error_does_not_move_and_a_hold_holds_it():
    # held still (v = 0) against a model that says the commanded tilt accelerates it at 0.5 m/s^2 north: the
    # innovation is not 0, but with no regressor the whole of it goes to d_hat (-> -0.5), none to dD
    obs, _ = _fly((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), lambda t: np.zeros(3), t_end=8.0,
                  command=lambda t: np.array([0.5, 0.0]))
    assert obs.delta == [0.0, 0.0, 0.0] and obs.d_hat[0] == pytest.approx(-0.5, rel=0.01)
    held, _ = _fly((0.0, 0.0, 0.0), (2.0, 2.0, 0.0), _plant_velocity((0.0, 0.0, 0.0), (2.0, 2.0, 0.0)), adapt=False)
    assert held.delta == [0.0, 0.0, 0.0]


def test_the_drag_estimate_stays_in_its_box():
    obs, _ = _fly((0.0, 0.0, 0.0), (50.0, -5.0, 0.0), _plant_velocity((0.0, 0.0, 0.0), (50.0, -5.0, 0.0), 10.0),
                  t_end=10.0)
    assert -1.0 <= obs.delta[1] and obs.delta[0] <= 5.0  # total drag never negative, at most 5 N/(m/s) more


# ------------------------------------------------------------------ the compiled path (issue #27)

def _kernels():
    from nrd.control import compiled

    k = compiled.kernels()
    if k is None:
        pytest.skip(f"the compiled path does not run here: {compiled.backend().reason}")
    return k


@pytest.mark.parametrize("axes, drag_adapt, hold_from", [((True, True, False), WD, 12.0), ((True, True, True), 0.0, 99.0)])
def test_the_compiled_step_is_the_reference_path(axes, drag_adapt, hold_from):
    """The observer on the circle with a force and a drag error, its drag estimate held for the last 8 s: the compiled
    step's v_hat, d_hat, dD and D/m equal the plain-Python method's (the same expressions in the same order)."""
    vel = _plant_velocity((0.3, -0.2, 0.0), (0.4, 0.4, 0.0))
    ref = DisturbanceObserver(W, M, D_MODEL, limit_mps2=3.0, axes=axes, drag_adapt_radps=drag_adapt)
    fast = DisturbanceObserver(W, M, D_MODEL, limit_mps2=3.0, axes=axes, drag_adapt_radps=drag_adapt,
                               kernels=_kernels())
    assert fast._step is not None and ref._step is None
    for k in range(2000):
        t = 0.01 * k
        roll, pitch, thrust = _attitude(_command(t))
        args = (vel(t), roll, pitch, 0.1 * t, thrust, 0.01 if k % 7 else 0.013)
        a, b = ref.update(*args, adapt_drag=t < hold_from), fast.update(*args, adapt_drag=t < hold_from)
        np.testing.assert_allclose(b, a, rtol=1e-14, atol=1e-15)
    for x, y in ((ref.v_hat, fast.v_hat), (ref.d_hat, fast.d_hat), (ref.delta, fast.delta), (ref.drag, fast.drag)):
        np.testing.assert_allclose(y, x, rtol=1e-14, atol=1e-15)
    assert max(abs(d) for d in ref.delta) > 0.1 or drag_adapt == 0.0  # the adapting path was exercised


def test_the_compiled_step_keeps_its_boxes():
    """Huge innovations: d_hat at its limit and dD at its bounds on both paths, to rounding."""
    ref = DisturbanceObserver(W, M, D_MODEL, limit_mps2=3.0, drag_adapt_radps=WD)
    fast = DisturbanceObserver(W, M, D_MODEL, limit_mps2=3.0, drag_adapt_radps=WD, kernels=_kernels())
    for k in range(300):
        v = [50.0 * (-1) ** (k // 50), -40.0, 30.0]
        a, b = ref.update(v, 0.2, -0.1, 0.0, 5.0, 0.01), fast.update(v, 0.2, -0.1, 0.0, 5.0, 0.01)
        np.testing.assert_allclose(b, a, rtol=1e-14, atol=1e-15)
        assert all(abs(d) <= 3.0 + 1e-12 for d in b)
        assert all(lo - 1e-12 <= d <= hi + 1e-12 for d, lo, hi in zip(fast.delta, fast.drag_lo, fast.drag_hi))
