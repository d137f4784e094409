"""nr-plus as a library object (issue #11 item 4): NRPlus from a config and a plain trajectory, the feasibility
fallback on a plain trajectory, gravity as a config value, pose age and command delay taken separately."""

import dataclasses
import math

import numpy as np
import pytest

from nrd.control import (NR_PLUS_DEFAULTS, Measurement, NRConfig, NRController, NRPlus, NRPlusController,
                         ReferenceInputs, barrier_box_report, nr_plus_config)
from nrd.control.nonlinear_predictor import NonlinearPredictor
from nrd.core.config import ConfigError, from_mapping
from nrd.core.frames import GRAVITY_MPS2
from nrd.core.thrust_models import make_thrust_model
from nrd.controllers.nr_plus import NRPlusController as Adapter
from nrd.trajectories import make_trajectory

FAST = dict(name="lemniscate_vertical_tall", period_s=3.14)  # needs 3.1 rad/s against the 0.8 rad/s box


def test_nr_plus_config_is_the_recommended_set_on_a_base():
    c = nr_plus_config()
    assert all(getattr(c, k) == v for k, v in NR_PLUS_DEFAULTS.items())
    heavy = nr_plus_config(NRConfig(mass_kg=2.0, thrust_max_n=40.0), horizon_s=0.4)
    assert heavy.mass_kg == 2.0 and heavy.horizon_s == 0.4 and heavy.input_profile


def test_the_library_object_is_the_flow_and_its_table():
    """NRPlus.step = NRPlusController.step on a Measurement with the reference's ReferenceInputs, bit for bit."""
    c = nr_plus_config()
    traj = make_trajectory("circle_horizontal", period_s=6.28)
    plus = NRPlus(c, traj)
    flow = NRPlusController(c)
    table = ReferenceInputs(traj, c.mass_kg, c.predictor, drag_n_per_mps=c.drag_n_per_mps)
    x = [0.8, 0.01, -1.24, 0.0, 0.02, 0.0, 0.01, -0.02, 0.05]
    for k in range(30):
        t = 2.0 + 0.01 * k
        if k == 0:
            flow.reset(t_s=t + 0.004)
        a = plus.step(x, t, 0.01, pose_age_s=0.012, command_delay_s=0.004)
        b = flow.step(Measurement(x, t - 0.012, t + 0.004), table, 0.01)
        assert a == b
        x = [v + 1e-3 * math.sin(k + i) for i, v in enumerate(x)]


def test_pose_age_and_command_delay_are_separate():
    """From hover moving at v: the pose is predicted over age + delay (x + v (a + d), exact for a hover input), the
    reference is read at the command's arrival t + d: so (t, a, d) equals (t + d, 0, 0) from the moved pose."""
    m = Measurement.from_ages([0.0] * 9, 10.0, 0.02, 0.005)
    assert (m.t_pose_s, m.t_arrive_s) == (10.0 - 0.02, 10.0 + 0.005)
    for bad in (dict(pose_age_s=-0.01), dict(command_delay_s=float("nan"))):
        with pytest.raises(ValueError, match=next(iter(bad))):
            Measurement.from_ages([0.0] * 9, 1.0, **bad)
    c = nr_plus_config(offset_ki_per_s=(0.0, 0.0, 0.0, 0.0), drag_n_per_mps=(0.0, 0.0, 0.0))
    traj = make_trajectory("hover")
    v = (0.3, -0.2, 0.1)
    x = [0.0, 0.0, -1.25, *v, 0.0, 0.0, 0.0]
    age, delay = 0.03, 0.01
    moved = [x[0] + v[0] * (age + delay), x[1] + v[1] * (age + delay), x[2] + v[2] * (age + delay), *x[3:]]
    a = NRPlus(c, traj).step(x, 5.0, 0.01, pose_age_s=age, command_delay_s=delay)
    b = NRPlus(c, traj).step(moved, 5.0 + delay, 0.01)
    np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a.rho, b.rho, atol=1e-9)
    # without latency compensation both ages are the paper's 0
    off = dataclasses.replace(c, latency_compensation=False)
    assert NRPlus(off, traj).step(x, 5.0, 0.01, pose_age_s=age, command_delay_s=delay) == NRPlus(off, traj).step(x, 5.0, 0.01)


def test_the_fallback_is_not_skipped_for_a_plain_trajectory():
    c = nr_plus_config()
    fast = NRPlus(c, make_trajectory(**FAST))
    assert fast.horizon_s == c.infeasible_horizon_s == 0.8 and fast.flow.horizons_s == pytest.approx((0.8,) * 4)
    assert len(fast.notes) == 1 and "3.12 rad/s" in fast.notes[0] and "instead of" in fast.notes[0]
    assert not barrier_box_report(c, make_trajectory(**FAST)).ok
    ok = NRPlus(c, make_trajectory("lemniscate"))
    assert ok.horizon_s == c.horizon_s and ok.notes == []
    # the daemon's adapter: a plain trajectory as the reference is checked too (before: getattr(ref, "traj") None)
    sp = Adapter(c, make_thrust_model("x500v2_paper"))
    sp.prepare(make_trajectory(**FAST))
    assert sp.horizon_s == 0.8 and sp.feasibility_checked and len(sp.drain_notes()) == 1
    # a reference that is not tracking yet (traj None) is not checked
    class NotYet:
        traj = None
    sp2 = Adapter(c, make_thrust_model("x500v2_paper"))
    sp2.prepare(NotYet())
    assert not sp2.feasibility_checked and sp2.horizon_s == c.horizon_s
    with pytest.raises(ValueError, match="no reference"):
        NRPlus(c).step([0.0] * 9, 0.0, 0.01)


@pytest.mark.parametrize("g", [3.72076, 9.80665, 24.79])
def test_gravity_is_a_config_value_of_every_model(g):
    """Hover at F = m g is an equilibrium of every predictor; the pitch channel's J = g T^3 / 6 (closed form)."""
    m = 1.69
    for predictor in ("linear", "nonlinear"):
        cfg = NRConfig(predictor=predictor, gravity_mps2=g, thrust_max_n=60.0, rate_limit_radps=(5.0, 5.0, 5.0))
        ctl = NRController(cfg)
        assert ctl.u == (m * g, 0.0, 0.0, 0.0)
        step = ctl.step([0.1, -0.2, -1.0, 0, 0, 0, 0, 0, 0.0], [0.1, -0.2, -1.0, 0.0], 0.01)
        assert step.u == pytest.approx((m * g, 0.0, 0.0, 0.0), abs=1e-9)
        q = NRController(cfg).step([0] * 9, [0.05, 0, 0, 0], 0.01).u[2]
        assert q == pytest.approx(-30.0 * 0.01 * 0.05 / (g * 0.8**3 / 6), rel=1e-3 if predictor == "nonlinear" else 1e-12)
    plus = NRPlus(nr_plus_config(NRConfig(gravity_mps2=g, thrust_max_n=60.0), offset_ki_per_s=(0.0,) * 4,
                                 drag_n_per_mps=(0.0,) * 3), make_trajectory("hover"))
    hover = [0.0, 0.0, -1.25, 0, 0, 0, 0, 0, 0.0]
    step = plus.step(hover, 3.0, 0.01, pose_age_s=0.02, command_delay_s=0.01)
    assert step.u == pytest.approx((m * g, 0.0, 0.0, 0.0), abs=1e-9)
    assert NonlinearPredictor(m, 0.8, 0.05, g).predict(hover, [m * g, 0, 0, 0]) == pytest.approx([0, 0, -1.25, 0], abs=1e-12)


def test_gravity_is_validated():
    for bad in (0.0, -9.8, float("nan"), 100.0, True):
        with pytest.raises(ConfigError, match="gravity_mps2"):
            NRConfig(gravity_mps2=bad)
    with pytest.raises(ConfigError, match="gravity_mps2"):
        from_mapping(NRConfig, {"gravity_mps2": 0.5}, source="x.yaml")
    assert NRConfig().gravity_mps2 == GRAVITY_MPS2


@pytest.mark.parametrize("predictor", ["linear", "nonlinear"])
def test_nr_plus_at_a_heading_tracks_as_at_heading_zero(predictor):
    """The input profile (flatness, heading-aligned for the linear model) and the prediction, rotated: a circle
    flown facing east tracks as the same circle facing north (point-mass plant, Euler substeps)."""
    from tests.unit.test_heading_prediction import _Rotated
    from nrd.control import point_mass_dynamics

    c = nr_plus_config(predictor=predictor, lag_compensation=False, latency_compensation=False,
                       drag_n_per_mps=(0.0,) * 3, rk4_step_s=0.05 if predictor == "linear" else 0.2)
    circle = make_trajectory("circle_horizontal", period_s=6.28)
    errs = []
    for ref in (circle, _Rotated(circle, math.pi / 2)):
        plus = NRPlus(c, ref)
        s0 = ref.sample(0.0)
        x = np.array([*s0.pos_ned_m, 0, 0, 0, 0, 0, s0.yaw_rad])
        e = []
        for k in range(500):
            t = k * 0.01
            u = plus.step(x, t, 0.01).u
            for _ in range(5):
                x = x + 0.002 * point_mass_dynamics(x, u, c.mass_kg)
            e.append(np.linalg.norm(x[:3] - ref.sample(t + 0.01).pos_ned_m))
        errs.append(np.array(e))
    np.testing.assert_allclose(errs[1], errs[0], atol=1e-6)
    assert np.max(errs[0][300:]) < 0.1
