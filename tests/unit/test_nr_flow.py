"""The NR flow update: one-step closed forms, equilibria, the measured-dt cap, yaw wrap,
closed-loop behaviour against closed-form predictions, and config validation."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nrd.core.config import ConfigError, from_mapping
from nrd.control.model import point_mass_dynamics
from nrd.control.nr_flow import NRConfig, NRController
from nrd.core.frames import GRAVITY_MPS2 as G

MASS = 1.69


def test_hover_is_an_equilibrium():
    c = NRController(NRConfig())
    x = [0.2, -0.1, -1.25, 0, 0, 0, 0, 0, 0.3]
    step = c.step(x, [0.2, -0.1, -1.25, 0.3], 0.01)
    assert step.u == pytest.approx((MASS * G, 0.0, 0.0, 0.0), abs=1e-12)
    assert step.eta == (0.0, 0.0, 0.0, 0.0)


def test_first_step_closed_form_climb():
    """From hover, r(t+T) = 0.1 m higher: du_thrust = alpha dt (2 m / T^2) 0.1 (J_zF = -T^2/2m)."""
    cfg = NRConfig(alpha=(20.0, 30.0, 30.0, 30.0), thrust_max_n=40.0)
    c = NRController(cfg)
    step = c.step([0, 0, -1.0, 0, 0, 0, 0, 0, 0], [0, 0, -1.1, 0], 0.01)
    expected = MASS * G + 20.0 * 0.01 * (2 * MASS / 0.8**2) * 0.1
    assert step.u[0] == pytest.approx(expected, rel=1e-12)
    assert step.u[1:] == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)


def test_first_step_closed_form_north():
    """r(t+T) 0.05 m north: pitch rate q = -alpha dt 0.05 / (g T^3 / 6) (nose down goes north)."""
    c = NRController(NRConfig(rate_limit_radps=(5.0, 5.0, 5.0)))
    step = c.step([0] * 9, [0.05, 0, 0, 0], 0.01)
    assert step.u[2] == pytest.approx(-30.0 * 0.01 * 0.05 / (G * 0.8**3 / 6), rel=1e-12)
    assert step.u[1] == pytest.approx(0.0, abs=1e-15)


def test_dt_is_capped_and_nonpositive_dt_does_nothing():
    c = NRController(NRConfig(dt_max_s=0.02))
    x, r = [0] * 9, [0, 0, -0.2, 0]
    late = c.update(c.u, x, r, 1.0)
    capped = c.update(c.u, x, r, 0.02)
    assert late.u == capped.u and late.dt_s == 0.02
    assert c.update(c.u, x, r, 0.0).u == c.u
    assert c.update(c.u, x, r, -0.01).u == c.u


def test_multi_turn_yaw_reference_uses_shortest_angle():
    c = NRController(NRConfig())
    x = [0, 0, 0, 0, 0, 0, 0, 0, 0.1 - math.pi]  # PX4 reports yaw wrapped
    step = c.step(x, [0, 0, 0, 3 * math.pi + 0.1 - 1e-9], 0.01)  # the same heading, three half-turns on
    assert abs(step.error[3]) < 1e-8
    assert abs(step.u[3]) < 1e-8


def test_rejects_non_finite_input_and_keeps_state():
    c = NRController(NRConfig())
    before = c.u
    with pytest.raises(ValueError, match="non-finite"):
        c.step([float("nan")] + [0] * 8, [0, 0, 0, 0], 0.01)
    assert c.u == before


def _fly(controller, plant_mass, ref, duration, dt=0.01):
    """Ideal plant: the point-mass model with the commanded rates applied exactly, integrated by DOP853."""
    r0 = ref(0.0)
    x = np.array([r0[0], r0[1], r0[2], 0, 0, 0, 0, 0, r0[3]], dtype=float)
    log = []
    T = controller.config.horizon_s
    for k in range(int(round(duration / dt))):
        t = k * dt
        u = np.array(controller.step(x.tolist(), ref(t + T), dt).u)
        sol = solve_ivp(lambda _t, s: point_mass_dynamics(s, u, plant_mass), (0, dt), x, method="DOP853",
                        rtol=1e-10, atol=1e-12)
        x = sol.y[:, -1]
        log.append((t + dt, x.copy(), u))
    return log


@pytest.mark.parametrize("mass_ratio", [0.9, 1.1])
def test_mass_error_gives_the_predicted_hover_offset(mass_ratio):
    """NR zeroes the PREDICTED error: at rest with F = m_true g the linear predictor sees
    z + (T^2/2)(g - m_true g / m_model), so the offset is (T^2/2) g (m_true/m_model - 1) (down positive)."""
    T = 0.8
    c = NRController(NRConfig(mass_kg=MASS))
    log = _fly(c, MASS * mass_ratio, lambda t: [0.0, 0.0, -1.25, 0.0], 12.0)
    z_final = log[-1][1][2]
    expected = -1.25 + 0.5 * T**2 * G * (mass_ratio - 1.0)
    assert z_final == pytest.approx(expected, abs=2e-3)


def test_tracks_slow_circle_with_rates_in_limits():
    """Slow horizontal circle (period 12 s): small error after the transient, rates within 0.8 rad/s."""
    w, R = 2 * math.pi / 12.0, 0.8
    ref = lambda t: [R * math.cos(w * t), R * math.sin(w * t), -1.25, 0.0]  # noqa: E731
    for predictor in ("linear", "nonlinear"):
        c = NRController(NRConfig(predictor=predictor))
        log = _fly(c, MASS, ref, 14.0)
        errs = [np.linalg.norm(x[:3] - np.array(ref(t)[:3])) for t, x, _ in log if t > 8.0]
        assert max(np.max(np.abs(u[1:])) for _, _, u in log) <= 0.8
        assert max(errs) < 0.08, predictor


def test_config_validation_names_key_and_range():
    with pytest.raises(ConfigError, match=r"controller\.alpha\[1\].*allowed: > 0"):
        from_mapping(NRConfig, {"alpha": [30, -1, 30, 30]}, source="nrd.yaml", prefix="controller")
    with pytest.raises(ConfigError, match="unknown key"):
        from_mapping(NRConfig, {"alpah": 3}, source="nrd.yaml")
    with pytest.raises(ConfigError, match="thrust_min_n"):
        from_mapping(NRConfig, {"thrust_min_n": 30.0, "thrust_max_n": 27.0}, source="nrd.yaml")
    with pytest.raises(ConfigError, match="hover thrust"):
        from_mapping(NRConfig, {"mass_kg": 5.0}, source="nrd.yaml")
    with pytest.raises(ConfigError, match="linear, nonlinear"):
        from_mapping(NRConfig, {"predictor": "neural"}, source="nrd.yaml")


def test_reset_validates():
    c = NRController()
    with pytest.raises(ValueError, match="4 finite numbers"):
        c.reset([1.0, 2.0])
    c.reset([10.0, 0.1, 0.0, 0.0])
    assert c.u == (10.0, 0.1, 0.0, 0.0)


def test_paper_config_file_is_the_default():
    from pathlib import Path

    from nrd.core.config import load_yaml

    path = Path(__file__).resolve().parents[2] / "configs" / "controller_paper.yaml"
    assert load_yaml(path, NRConfig, section="controller") == NRConfig()


def test_tilt_limit_option_adds_the_barrier_and_keeps_box():
    c = NRController(NRConfig(tilt_limit_deg=15.0))
    assert len(c.barriers) == 1
    x = [0, 0, 0, 0, 0, 0, math.radians(14.0), 0.0, 0.0]
    step = c.step(x, [0.0, 5.0, 0.0, 0.0], 0.01)  # far east: wants more right roll
    assert step.u[1] <= 0.8
    assert step.eta[1] < 0.0  # the tilt barrier held the roll rate back
