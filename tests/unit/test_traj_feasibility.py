"""Feasibility report: hover passes, the fast tall vertical lemniscate breaks a 0.8 rad/s body-rate
limit at the peak rate of an independent closed form, messages name limit, time and trajectory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nrd.core.config import ConfigError
from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories import VehicleLimits, WaypointTrajectory, check_feasibility, make_trajectory

LIMITS = dict(
    mass_kg=1.5,
    max_speed_mps=3.0,
    max_acc_mps2=10.0,
    max_tilt_deg=45.0,
    thrust_min_n=2.0,
    thrust_max_n=30.0,
    max_rate_radps=0.8,
)


def test_hover_passes():
    rep = check_feasibility(make_trajectory("hover"), VehicleLimits(**LIMITS))
    assert rep.ok and rep.failures == ()
    assert rep.check("thrust_max").peak == pytest.approx(1.5 * GRAVITY_MPS2)
    assert rep.check("rate").peak == 0.0
    assert rep.describe().startswith("hover, static: feasible")


def _roll_rate_closed_form(P, tau):
    """y = 0.4 sin 2w tau, z = -(1.25 + 0.4 sin w tau), yaw 0: the body z axis stays in the y-z plane,
    roll phi = atan2(a_y, g - a_z) (from z_b ~ g e3 - a = (0, -a_y, g - a_z)), pitch 0, so p = phi'
    = ((g - a_z) j_y + a_y j_z) / (a_y^2 + (g - a_z)^2)."""
    w = 2 * math.pi / P
    a_y = -0.4 * (2 * w) ** 2 * np.sin(2 * w * tau)
    j_y = -0.4 * (2 * w) ** 3 * np.cos(2 * w * tau)
    a_z = 0.4 * w**2 * np.sin(w * tau)
    j_z = 0.4 * w**3 * np.cos(w * tau)
    return ((GRAVITY_MPS2 - a_z) * j_y + a_y * j_z) / (a_y**2 + (GRAVITY_MPS2 - a_z) ** 2)


def test_fast_tall_vertical_lemniscate_fails_the_body_rate_limit():
    P = 3.14
    traj = make_trajectory("lemniscate_vertical_tall", period_s=P)
    rep = check_feasibility(traj, VehicleLimits(**LIMITS))
    rate = rep.check("rate")
    tau = np.linspace(0.0, P, 200_001)
    expect = np.max(np.abs(_roll_rate_closed_form(P, tau)))
    # measured 3.12 rad/s, at the top of the figure (sin w tau = 1: the thrust is lowest there, 1 - 0.4 w^2 / g);
    # the small-angle estimate max|j_y| / g = 2.61 rad/s and the bottom's 2.25 rad/s are lower
    assert 3.0 < expect < 3.2
    assert rate.peak == pytest.approx(expect, rel=2e-4)  # dt = 5 ms sampling of a smooth peak
    assert not rate.ok and not rep.ok and [c.key for c in rep.failures] == ["rate"]
    w = 2 * math.pi / P
    assert math.sin(w * (rate.t_s - P / 2)) == pytest.approx(1.0, abs=1e-3)  # after the ramp tau = t - P/2
    msg = rep.describe()
    assert msg == f"body rate {rate.peak:.2f} rad/s at t={rate.t_s:.2f} s exceeds the 0.80 rad/s limit (lemniscate_vertical_tall, period 3.14 s)"
    assert msg.startswith("body rate 3.12 rad/s at t=5.50 s exceeds")


def test_default_period_tall_lemniscate_is_feasible_and_window_is_ramp_plus_period():
    rep = check_feasibility(make_trajectory("lemniscate_vertical_tall"), VehicleLimits(**LIMITS))
    assert rep.ok, rep.describe()
    assert (rep.t0_s, rep.t1_s) == (0.0, pytest.approx(2 * 6.28))
    assert rep.check("rate").peak == pytest.approx(np.max(np.abs(_roll_rate_closed_form(6.28, np.linspace(0, 6.28, 100_001)))), rel=1e-4)


def test_several_failures_and_lower_bound_message():
    lim = VehicleLimits(**{**LIMITS, "max_speed_mps": 0.5, "thrust_min_n": 14.0})
    rep = check_feasibility(make_trajectory("circle_vertical"), lim)
    keys = [c.key for c in rep.failures]
    assert keys == ["speed", "thrust_min"]
    lines = rep.describe().splitlines()
    assert lines[0].startswith("speed 0.80 m/s at t=") and "exceeds the 0.50 m/s limit (circle_vertical, period 3.14 s)" in lines[0]
    assert "is below the 14.00 N minimum" in lines[1]
    w = 2 * math.pi / 3.14  # lowest thrust at the top, where a_z = +0.4 w^2 (down)
    assert rep.check("thrust_min").peak == pytest.approx(1.5 * (GRAVITY_MPS2 - 0.4 * w * w), rel=1e-6)


def test_waypoints_use_their_duration_and_t_end_overrides():
    wp = WaypointTrajectory([0.0, 4.0], [[0, 0, 0], [2, 0, 0]])
    rep = check_feasibility(wp, VehicleLimits(**LIMITS))
    assert rep.t1_s == 4.0 and rep.ok
    assert rep.check("speed").peak == pytest.approx(15 / 8 * 2 / 4, rel=1e-6)  # min-jerk peak 1.875 x mean
    assert "duration 4.00 s" in rep.context
    assert check_feasibility(wp, VehicleLimits(**LIMITS), t_end_s=1.0).t1_s == 1.0


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("mass_kg", 0.0, r"VehicleLimits.mass_kg: 0.0 kg is out of range; allowed: > 0 kg"),
        ("max_tilt_deg", 90.0, r"VehicleLimits.max_tilt_deg: 90.0 deg is out of range; allowed: > 0 and < 90 deg"),
        ("max_rate_radps", float("nan"), r"VehicleLimits.max_rate_radps: nan rad/s is out of range"),
        ("thrust_min_n", -1.0, r"VehicleLimits.thrust_min_n: -1.0 N is out of range; allowed: >= 0 N"),
        ("thrust_min_n", 40.0, r"thrust_min_n \(40 N\) must be below thrust_max_n \(30 N\)"),
        ("max_speed_mps", "fast", r"VehicleLimits.max_speed_mps: expected a number"),
    ],
)
def test_limits_validation(field, value, match):
    with pytest.raises(ValueError, match=match):
        VehicleLimits(**{**LIMITS, field: value})


def test_limits_from_mapping():
    assert VehicleLimits.from_mapping(LIMITS, source="vehicle.yaml") == VehicleLimits(**LIMITS)
    with pytest.raises(ConfigError, match=r"vehicle.yaml: max_rate: unknown key; allowed keys here: .*max_rate_radps"):
        VehicleLimits.from_mapping({**LIMITS, "max_rate": 1.0}, source="vehicle.yaml")
    with pytest.raises(ConfigError, match=r"max_acc_mps2: -1.0 m/s\^2 is out of range; allowed: > 0 m/s\^2"):
        VehicleLimits.from_mapping({**LIMITS, "max_acc_mps2": -1}, source="vehicle.yaml")
    missing = dict(LIMITS)
    del missing["mass_kg"]
    with pytest.raises(ConfigError, match="mass_kg: required key is missing"):
        VehicleLimits.from_mapping(missing)
    with pytest.raises(ValueError, match="limits must be a VehicleLimits"):
        check_feasibility(make_trajectory("hover"), LIMITS)
