"""Registry: the paper's shapes (closed forms written out here), closed-form peaks, names and errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories import (
    SineTerm,
    SinusoidTrajectory,
    describe,
    list_trajectories,
    make_trajectory,
    trajectory_aliases,
    trajectory_table,
)


def _closed_form(name, t, P):
    """Positions from the brief/paper formulas, NED, w = 2 pi / P."""
    w = 2 * math.pi / P
    c, s = math.cos, math.sin
    return {
        "hover": (0.0, 0.0, -1.25),
        "circle_vertical": (0.0, 0.4 * c(w * t), -(1.5 + 0.4 * s(w * t))),
        "circle_horizontal": (0.8 * c(w * t), 0.8 * s(w * t), -1.25),
        "lemniscate_horizontal": (0.35 * s(2 * w * t), 0.35 * s(w * t), -1.25),
        "lemniscate_vertical_short": (0.0, 0.4 * s(w * t), -(1.25 + 0.4 * s(2 * w * t))),
        "lemniscate_vertical_tall": (0.0, 0.4 * s(2 * w * t), -(1.25 + 0.4 * s(w * t))),
        "helix": (0.6 * c(w * t), 0.6 * s(w * t), -(1.25 + 0.3 * s(w * t / 3))),
    }[name]


DEFAULT_P = {
    "hover": 1.0,
    "circle_vertical": 3.14,
    "circle_horizontal": 3.14,
    "lemniscate_horizontal": 6.28,
    "lemniscate_vertical_short": 6.28,
    "lemniscate_vertical_tall": 6.28,
    "helix": 6.28,
}


def test_names_and_aliases():
    assert list_trajectories() == list(DEFAULT_P)
    assert trajectory_aliases() == {"lemniscate": "lemniscate_horizontal"}
    assert "lemniscate (alias of lemniscate_horizontal)" in list_trajectories(with_aliases=True)
    a, b = make_trajectory("lemniscate"), make_trajectory("Lemniscate-Horizontal")
    assert a.name == b.name == "lemniscate_horizontal"
    np.testing.assert_array_equal(a.sample(7.3).stack(), b.sample(7.3).stack())


@pytest.mark.parametrize("name", list(DEFAULT_P))
@settings(max_examples=20, deadline=None)
@given(t=st.floats(0.0, 40.0), period=st.sampled_from([None, 2.5, 9.0]))
def test_shapes_match_the_paper_formulas(name, t, period):
    traj = make_trajectory(name, period_s=period, ramp_s=0.0)
    P = DEFAULT_P[name] if period is None else period
    np.testing.assert_allclose(traj.sample(t).pos_ned_m, _closed_form(name, t, P), atol=1e-12)


def test_default_periods_ramps_and_repeat_period():
    for name, P in DEFAULT_P.items():
        traj = make_trajectory(name)
        if name == "hover":
            assert traj.period_s is None and traj.ramp_s == 0.0
            continue
        assert traj.base_period_s == P and traj.ramp_s == P
        assert traj.period_s == pytest.approx(3 * P if name == "helix" else P)
    assert make_trajectory("hover", yaw_period_s=-4.0).ramp_s == 4.0  # a spinning hover ramps its yaw rate in


@settings(max_examples=20, deadline=None)
@given(
    scale=st.floats(0.1, 3.0),
    off=st.tuples(*[st.floats(-5, 5)] * 3),
    t=st.floats(0, 20),
)
def test_scale_multiplies_amplitudes_and_center_offsets(scale, off, t):
    traj = make_trajectory("circle_vertical", scale=scale, center_ned_m=off, ramp_s=0.0)
    w = 2 * math.pi / 3.14
    expect = np.array([0.0, 0.4 * scale * math.cos(w * t), -(1.5 + 0.4 * scale * math.sin(w * t))]) + off
    np.testing.assert_allclose(traj.sample(t).pos_ned_m, expect, atol=1e-12)


def test_yaw_spin_is_constant_rate_and_unwrapped():
    traj = make_trajectory("circle_horizontal", yaw_period_s=2.0, ramp_s=0.0, yaw0_rad=0.3)
    s = traj.sample(5.5)
    assert s.yaw_rad == pytest.approx(0.3 + 2 * math.pi * 5.5 / 2.0)  # 2.75 turns, not wrapped
    assert s.yaw_rate_radps == pytest.approx(math.pi) and s.yaw_acc_radps2 == 0.0


# --- closed-form peaks (dense sampling over one period after the ramp) -----------------


def test_circle_horizontal_peak_speed_and_acc_closed_form():
    w = 2 * math.pi / 3.14
    row = describe(make_trajectory("circle_horizontal"))
    assert row["peak_speed_mps"] == pytest.approx(0.8 * w, rel=1e-12)  # ~ 0.8 * 2 = 1.6 m/s
    assert row["peak_acc_mps2"] == pytest.approx(0.8 * w * w, rel=1e-12)
    assert row["peak_tilt_deg"] == pytest.approx(math.degrees(math.atan(0.8 * w * w / GRAVITY_MPS2)), rel=1e-9)
    assert row["peak_thrust_to_weight"] == pytest.approx(math.hypot(1.0, 0.8 * w * w / GRAVITY_MPS2), rel=1e-9)


@pytest.mark.parametrize(
    "name,amp,peak_factor",
    [
        # |v|^2 = (0.35 w)^2 (4 cos^2 2wt + cos^2 wt): max 5 (0.35 w)^2 at wt = k pi
        ("lemniscate_horizontal", 0.35, math.sqrt(5.0)),
        # |v|^2 = (0.4 w)^2 (cos^2 wt + 4 cos^2 2wt) (short) or swapped (tall): same maximum
        ("lemniscate_vertical_short", 0.4, math.sqrt(5.0)),
        ("lemniscate_vertical_tall", 0.4, math.sqrt(5.0)),
        # |v|^2 = (0.6 w)^2 + (0.1 w)^2 cos^2(wt/3)
        ("helix", 1.0, math.sqrt(0.36 + 0.01)),
        ("circle_vertical", 0.4, 1.0),
    ],
)
def test_peak_speed_closed_forms(name, amp, peak_factor):
    for period in (None, 3.14):
        traj = make_trajectory(name, period_s=period)
        w = 2 * math.pi / traj.base_period_s
        # the sampled maximum of a smooth peak is low by at most ~ (w dt)^2 / 2 relative
        assert describe(traj)["peak_speed_mps"] == pytest.approx(amp * w * peak_factor, rel=2e-4)


def test_describe_mass_and_table():
    row = describe(make_trajectory("hover"), mass_kg=2.0)
    assert row["peak_thrust_n"] == pytest.approx(2.0 * GRAVITY_MPS2) and row["peak_rate_radps"] == 0.0
    rows = trajectory_table()
    assert [r["name"] for r in rows] == list_trajectories()
    keys = {"name", "aliases", "period_s", "peak_speed_mps", "peak_acc_mps2", "peak_tilt_deg", "peak_rate_radps"}
    assert all(keys <= set(r) for r in rows)
    assert rows[3]["aliases"] == ("lemniscate",)
    fast = trajectory_table(["lemniscate"], period_s=3.14)[0]
    assert fast["period_s"] == 3.14 and fast["peak_rate_radps"] > rows[3]["peak_rate_radps"]


# --- errors -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"period_s": 0.0}, r"period_s must be > 0 s"),
        ({"period_s": -3.0}, r"period_s must be > 0 s"),
        ({"period_s": float("nan")}, r"period_s must be a finite number"),
        ({"scale": 0.0}, r"scale must be > 0"),
        ({"ramp_s": -1.0}, r"ramp_s must be >= 0 s"),
        ({"yaw_period_s": 0.0}, r"yaw_period_s must be non-zero"),
        ({"center_ned_m": (1.0, 2.0)}, r"center_ned_m must be 3 numbers"),
        ({"center_ned_m": (1.0, 2.0, float("inf"))}, r"center_ned_m must be finite"),
    ],
)
def test_bad_arguments_name_the_problem(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_trajectory("circle_horizontal", **kwargs)


def test_unknown_name_lists_known_names():
    with pytest.raises(ValueError) as exc:
        make_trajectory("figure8")
    msg = str(exc.value)
    assert "'figure8'" in msg and all(n in msg for n in list_trajectories()) and "lemniscate (=" in msg


def test_sinusoid_period_must_fit_every_term():
    with pytest.raises(ValueError, match=r"terms\[0\] .* does not repeat with period_s=2"):
        SinusoidTrajectory("x", (0, 0, 0), [SineTerm(0, 1.0, 1.0)], period_s=2.0)
    with pytest.raises(ValueError, match="SineTerm.axis must be 0"):
        SineTerm(3, 1.0, 1.0)
    with pytest.raises(ValueError, match=r"terms\[0\] must be a SineTerm"):
        SinusoidTrajectory("x", (0, 0, 0), [(0, 1.0, 1.0)])
