"""nrd.control.thrust_gain against closed forms (docs/stability.md section 8).

Level attitude (b = e3), measured velocity exact, the thrust sent F held: with k_tilde = k_hat - k and e = v - v_hat,
e' = (F / m) k_tilde - l1 e, k_tilde' = -gamma (F / m) e, i.e. k_tilde'' + 2 w k_tilde' + w^2 (F / (m g))^2 k_tilde = 0,
k_tilde(0) = 1 - k, k_tilde'(0) = 0 (v_hat starts on the measurement).
"""

from __future__ import annotations

import cmath
import math

import pytest
from hypothesis import given, settings, strategies as st

from nrd.control.thrust_gain import ThrustGainEstimator
from nrd.core.frames import GRAVITY_MPS2

G = GRAVITY_MPS2
M = 1.3


def _fly(k, w, thrust_n, t_end, dt=1e-3, adapt=True, limit=0.3):
    """k_hat(t) on a level point mass v' = g - k F / m (exact velocity), F held."""
    est = ThrustGainEstimator(w, M, limit=limit)
    v, out = 0.0, []
    for i in range(int(round(t_end / dt)) + 1):
        out.append((i * dt, est.update((0.0, 0.0, v), 0.0, 0.0, 0.0, thrust_n, dt, adapt=adapt)))
        v += dt * (G - k * thrust_n / M)
    return est, out


def _closed_form(k0_tilde, w, c, t):
    """k_tilde(t) of k'' + 2 w k' + w^2 c^2 k = 0, k(0) = k0, k'(0) = 0 (c = F / (m g))."""
    disc = cmath.sqrt(w * w - w * w * c * c)
    r1, r2 = -w + disc, -w - disc
    if abs(r1 - r2) < 1e-9:
        return k0_tilde * (1.0 + w * t) * math.exp(-w * t)
    return (k0_tilde * (r1 * cmath.exp(r2 * t) - r2 * cmath.exp(r1 * t)) / (r1 - r2)).real


@pytest.mark.parametrize("k", [0.85, 1.2])
def test_constant_gain_is_estimated_critically_damped_at_w(k):
    """F = m g held (the vehicle accelerates at g (1 - k)): k_hat - k = (1 - k)(1 + w t) e^(-w t) exactly."""
    w = 2.0
    _, out = _fly(k, w, M * G, 5.0)
    for t, kh in out[::250]:
        assert kh - k == pytest.approx((1 - k) * (1 + w * t) * math.exp(-w * t), abs=0.004 * abs(1 - k))
    assert out[-1][1] == pytest.approx(k, abs=1e-3 * abs(1 - k) + 1e-6)


@pytest.mark.parametrize("k", [0.8, 1.25])
def test_hovering_vehicle_converges_with_the_roots_of_s2_2ws_w2_over_k2(k):
    """F = m g / k: the plant hovers (v = 0 throughout) and F / (m g) = 1 / k: roots -w +- w sqrt(1 - 1/k^2)."""
    w = 1.0
    _, out = _fly(k, w, M * G / k, 12.0)
    for t, kh in out[::500]:
        assert kh - k == pytest.approx(_closed_form(1 - k, w, 1 / k, t), abs=0.004 * abs(1 - k))
    assert abs(out[-1][1] - k) < 0.02 * abs(1 - k)


def test_estimate_is_bounded_by_the_limit():
    est, out = _fly(0.5, 2.0, M * G, 10.0, limit=0.3)  # true k below the box
    assert min(kh for _, kh in out) >= 0.7 - 1e-12
    assert est.k_hat == pytest.approx(0.7, abs=1e-3)


def test_adapt_false_holds_the_estimate_and_follows_the_measurement():
    est = ThrustGainEstimator(1.0, M)
    est.reset(0.9)
    for i in range(200):  # on the ground: thrust sent but no acceleration
        est.update((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 3.0, 0.01, adapt=False)
    assert est.k_hat == 0.9
    est.update((0.1, 0.2, 0.3), 0.0, 0.0, 0.0, 3.0, 0.01, adapt=False)
    assert est.v_hat == [0.1, 0.2, 0.3]


def test_bad_parameters_raise():
    for kw in (dict(bandwidth_radps=0.0, mass_kg=1.0), dict(bandwidth_radps=1.0, mass_kg=-1.0),
               dict(bandwidth_radps=1.0, mass_kg=1.0, limit=1.0)):
        with pytest.raises(ValueError):
            ThrustGainEstimator(**kw)


finite = st.floats(-30.0, 30.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(w=st.floats(0.05, 10.0), limit=st.floats(0.01, 0.9),
       steps=st.lists(st.tuples(finite, finite, finite, st.floats(-1.5, 1.5), st.floats(-1.5, 1.5),
                                st.floats(-3.2, 3.2), st.floats(0.0, 100.0), st.floats(1e-4, 0.5)),
                      min_size=1, max_size=40))
def test_estimate_always_within_one_plus_minus_limit(w, limit, steps):
    est = ThrustGainEstimator(w, M, (1.0, 1.0, 1.0), limit=limit)
    for vx, vy, vz, roll, pitch, yaw, f, dt in steps:
        kh = est.update((vx, vy, vz), roll, pitch, yaw, f, dt)
        assert 1.0 - limit - 1e-12 <= kh <= 1.0 + limit + 1e-12


# ------------------------------------------------------------------ the compiled path (issue #27)

def _kernels():
    from nrd.control import compiled

    k = compiled.kernels()
    if k is None:
        pytest.skip(f"the compiled path does not run here: {compiled.backend().reason}")
    return k


@pytest.mark.parametrize("limit", [0.3, 0.05])
def test_the_compiled_step_is_the_reference_path(limit):
    """A tilted, manoeuvring vehicle with a thrust gain of 1.2 (beyond the 0.05 limit: the box acts), held for a
    stretch: the compiled step's v_hat and k_hat equal the plain-Python method's (the same expressions in the same
    order) at every measurement."""
    ref = ThrustGainEstimator(1.0, M, (0.2, 0.2, 0.1), limit=limit)
    fast = ThrustGainEstimator(1.0, M, (0.2, 0.2, 0.1), limit=limit, kernels=_kernels())
    assert fast._step is not None and ref._step is None
    v = 0.0
    for i in range(3000):
        t = 0.01 * i
        roll, pitch, thrust = 0.2 * math.sin(1.3 * t), -0.15 * math.cos(0.7 * t), 13.0 + 2.0 * math.sin(0.5 * t)
        args = ((0.3, -0.2, v), roll, pitch, 0.4 * t, thrust, 0.01 if i % 5 else 0.012)
        adapt = not 1000 <= i < 1500
        a, b = ref.update(*args, adapt=adapt), fast.update(*args, adapt=adapt)
        assert b == pytest.approx(a, rel=1e-15, abs=0.0) and fast.v_hat == pytest.approx(ref.v_hat, rel=1e-15)
        v += 0.01 * (G - 1.2 * thrust / M * math.cos(roll) * math.cos(pitch) - 0.1 / M * v)
    assert abs(ref.k_hat - 1.0) > min(0.04, limit - 0.005)  # it adapted
