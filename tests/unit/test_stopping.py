"""nrd.control.stopping: the shortest level stop inside a rate and thrust box, against independent derivations."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from nrd.control.stopping import max_tilt_rad, min_stop_distance_m, stop_distance_for_peak_m

G = 9.80665
M, TMAX = 1.69, 27.0  # x500v2_paper mass, the paper's thrust limit


def _simulate(v0: float, theta_1: float, w: float) -> float:
    """A second method: integrate x'' = -g tan(theta(t)) with the bang-hold-bang tilt (RK45, tight tolerances)."""
    tau = theta_1 / w
    # the hold length from the same speed budget, by quadrature of g tan(w t) (numpy trapezoid, fine grid)
    t = np.linspace(0.0, tau, 20001)
    dv_ramp = float(np.trapezoid(G * np.tan(w * t), t))
    hold = (v0 - 2.0 * dv_ramp) / (G * math.tan(theta_1))
    total = 2.0 * tau + hold

    def theta(tt):
        return min(w * tt, theta_1, w * (total - tt))

    sol = solve_ivp(lambda tt, y: [y[1], -G * math.tan(max(0.0, theta(tt)))], (0.0, total), [0.0, v0],
                    rtol=1e-10, atol=1e-12, max_step=total / 400)
    assert abs(sol.y[1, -1]) < 1e-4 * max(1.0, v0)  # the profile does end at rest
    return float(sol.y[0, -1])


def test_small_speeds_follow_the_jerk_limited_closed_form():
    for v in (0.005, 0.02):
        want = v ** 1.5 / math.sqrt(G * 0.8)
        assert min_stop_distance_m(v, 0.8, M, TMAX) == pytest.approx(want, rel=2e-3)


@pytest.mark.parametrize("v0,theta_deg", [(2.0, 20.0), (3.6, 25.0), (1.0, 10.0)])
def test_one_profile_matches_a_second_integration(v0, theta_deg):
    th = math.radians(theta_deg)
    got = stop_distance_for_peak_m(v0, th, 0.8)
    assert got is not None
    assert got == pytest.approx(_simulate(v0, th, 0.8), rel=1e-4)


def test_no_peak_on_a_fine_grid_stops_shorter():
    v0, w = 3.59, 0.8
    best = min_stop_distance_m(v0, w, M, TMAX)
    th_max = max_tilt_rad(M, TMAX)
    grid = [d for th in np.linspace(0.01, th_max, 400) if (d := stop_distance_for_peak_m(v0, th, w)) is not None]
    assert best <= min(grid) * (1 + 1e-3)


def test_large_speeds_are_above_the_constant_deceleration_bound():
    th_max = max_tilt_rad(M, TMAX)
    assert math.degrees(th_max) == pytest.approx(math.degrees(math.acos(M * G / TMAX)))
    for v in (2.0, 4.0, 8.0):
        assert min_stop_distance_m(v, 0.8, M, TMAX) > v * v / (2 * G * math.tan(th_max))


@settings(max_examples=60, deadline=None)
@given(v=st.floats(0.05, 6.0), dv=st.floats(0.01, 2.0), w=st.floats(0.3, 5.0))
def test_monotone_in_speed_and_in_rate_limit(v, dv, w):
    d = min_stop_distance_m(v, w, M, TMAX)
    assert min_stop_distance_m(v + dv, w, M, TMAX) >= d * (1 - 1e-6)
    assert min_stop_distance_m(v, w * 1.5, M, TMAX) <= d * (1 + 1e-6)


def test_bad_inputs_are_errors():
    assert min_stop_distance_m(0.0, 0.8, M, TMAX) == 0.0
    with pytest.raises(ValueError, match="rate limit"):
        min_stop_distance_m(1.0, 0.0, M, TMAX)
    with pytest.raises(ValueError, match="cannot hold"):
        min_stop_distance_m(1.0, 0.8, M, 10.0)


def test_a_peak_whose_ramps_alone_overshoot_is_refused():
    # (g / w) ln(1 / cos 40 deg) = 3.27 m/s lost per ramp: two ramps lose more than 3.6 m/s
    assert stop_distance_for_peak_m(3.6, math.radians(40.0), 0.8) is None


def test_every_config_looks_ahead_as_long_as_the_untilt_takes():
    """nr-plus's long flow must see the whole un-tilt of a stop at the box's edge (docs/stability.md section 4)."""
    from pathlib import Path

    from nrd.app.config import load_app_config
    from nrd.control.stopping import untilt_time_s

    root = Path(__file__).resolve().parents[2] / "configs"
    for name in ("sim.yaml", "x500v2.yaml", "sih.yaml"):
        cfg = load_app_config(str(root / name))
        c = dataclasses.replace(cfg.controller, **{k: getattr(cfg.nr_plus, k) for k in ("large_error_horizon_s",)})
        need = untilt_time_s(c.mass_kg, c.thrust_max_n, min(c.rate_limit_radps), c.gravity_mps2)
        assert need <= c.large_error_horizon_s < need + 0.1, (name, need, c.large_error_horizon_s)
