"""nr-plus's issue-#24 pieces: the large-error ladder's middle rung, the velocity fusion and the thrust gain sent.

Expected numbers are closed forms (a first-order low-pass of a constant bias; the thrust divided by k_hat) or the
structure the configuration asks for, not the code's own output."""

from __future__ import annotations

import dataclasses
import math

import pytest

from nrd.control import Measurement, NRPlusController, nr_plus_config
from nrd.core.thrust_models import make_thrust_model
from nrd.controllers.nr_plus import NRPlusController as Adapter


def test_the_ladder_has_a_middle_rung_sharing_the_actuator_model():
    c = nr_plus_config(horizon_s=0.3, mid_error_horizon_s=0.6, large_error_horizon_s=1.15)
    flow = NRPlusController(c)
    mid = flow._long
    assert mid.config.horizon_s == 0.6 and mid._long.config.horizon_s == 1.15 and mid._long._long is None
    assert mid.actuator is flow.actuator and mid._long.actuator is flow.actuator
    assert (flow._on, flow._full) == (c.mid_error_on, c.mid_error_full)
    assert (mid._on, mid._full) == (c.large_error_on, c.large_error_full)
    off = NRPlusController(dataclasses.replace(c, mid_error_horizon_s=0.0))
    assert off._long.config.horizon_s == 1.15 and off._long._long is None
    assert (off._on, off._full) == (c.large_error_on, c.large_error_full)


@pytest.mark.parametrize("mid", [1.15, 1.3])
def test_a_middle_rung_beyond_the_long_horizon_is_refused(mid):
    with pytest.raises(ValueError, match="must be below large_error_horizon_s"):
        nr_plus_config(horizon_s=0.3, mid_error_horizon_s=mid, large_error_horizon_s=1.15)


def test_a_middle_rung_at_or_below_the_base_horizon_is_not_used():
    """nrd bench variants and the feasibility fallback lengthen horizon_s over the defaults (0.8 s): the 0.6 s rung
    is then no rung, the base blends straight into the long flow."""
    flow = NRPlusController(nr_plus_config(horizon_s=0.8, mid_error_horizon_s=0.6, large_error_horizon_s=1.15))
    assert flow._long.config.horizon_s == 1.15 and flow._long._long is None
    with pytest.raises(ValueError, match="mid_error_on"):
        nr_plus_config(horizon_s=0.3, mid_error_horizon_s=0.6, mid_error_on=3.0, mid_error_full=2.0)


def _hover_flow(**over):
    c = nr_plus_config(horizon_s=0.3, large_error_horizon_s=0.0, thrust_gain_radps=0.0, **over)
    return NRPlusController(c), c


def test_velocity_fusion_removes_a_constant_velocity_bias_with_its_time_constant():
    """Position p = v t (true v), reported velocity v + beta: b follows -beta as a first-order low-pass of the
    trapezoid difference (p_k - p_{k-1})/dt - (v_k + v_{k-1})/2 = -beta: b_n = -beta (1 - (tau/(tau + dt))^n)."""
    tau, dt, beta, v = 1.0, 0.01, (0.02, -0.01, 0.005), (1.5, 0.3, 0.0)
    flow, _ = _hover_flow(velocity_fusion_s=tau)
    for n in range(301):
        t = n * dt
        x = [v[0] * t, v[1] * t, -1.0 + v[2] * t, v[0] + beta[0], v[1] + beta[1], v[2] + beta[2], 0.0, 0.0, 0.0]
        fused = flow._fuse_velocity(Measurement(x, t, t + 0.005))
    k = (tau / (tau + dt)) ** 300
    for i in range(3):
        assert fused.x[3 + i] == pytest.approx(v[i] + beta[i] * k, abs=1e-9)
    # a consistent estimate (velocity = the position's derivative) is passed through unchanged
    flow, _ = _hover_flow(velocity_fusion_s=tau)
    for n in range(50):
        t = n * dt
        x = [math.sin(t), 0.0, -1.0, math.cos(t), 0.0, 0.0, 0.0, 0.0, 0.0]
        fused = flow._fuse_velocity(Measurement(x, t, t))
    assert fused.x[3] == pytest.approx(math.cos(t), abs=1e-5)  # the trapezoid's O(dt^2) error only


def test_a_repeated_pose_does_not_move_the_fusion():
    flow, _ = _hover_flow(velocity_fusion_s=0.5)
    x = [0.0, 0.0, -1.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
    flow._fuse_velocity(Measurement(x, 1.0, 1.0))
    x2 = [0.0, 0.0, -1.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
    a = flow._fuse_velocity(Measurement(x2, 1.01, 1.01)).x[3]
    b = flow._fuse_velocity(Measurement(x2, 1.01, 1.02)).x[3]
    assert a == b != 0.1


def test_the_adapter_sends_the_thrust_divided_by_the_estimated_gain():
    """u[0] / k_hat through the thrust model: a plant 20 % weaker in thrust (k_hat 0.8) is sent 1.25 x the thrust."""
    from nrd.trajectories import make_trajectory

    c = nr_plus_config(thrust_gain_radps=1.0)
    tm = make_thrust_model("linear", {"max_force_n": 40.0})
    ad = Adapter(c, tm)

    class V:
        pose = object()

        def state_vector(self):
            return [0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

        def pose_time_s(self, pose, default=0.0):
            return 0.0

    traj = make_trajectory("hover")
    sp = ad.track(0.0, 0.01, V(), traj)
    ad.plus.flow.gain_estimator.k_hat = 0.8
    sp2 = ad.track(0.01, 0.01, V(), traj)
    u, k = ad.plus.flow.u[0], ad.plus.flow.thrust_gain  # k: 0.8 after one more (tiny) adaptation step
    assert k == pytest.approx(0.8, abs=1e-3)
    assert sp2.fields["thrust"] == pytest.approx(tm.throttle_from_force(u / k).throttle, abs=1e-9)
    assert sp.fields["thrust"] != sp2.fields["thrust"]


def test_the_drag_estimate_reaches_every_rung_of_the_ladder():
    """The prediction's drag is the model's plus the estimate on the base flow and both rungs (per unit mass)."""
    c = nr_plus_config(horizon_s=0.3, mid_error_horizon_s=0.6, large_error_horizon_s=1.15, drag_adapt_radps=1.0,
                       drag_n_per_mps=(0.0, 0.0, 0.0), disturbance_observer_radps=0.0)
    flow = NRPlusController(c)
    assert flow.drag == (0.0, 0.0, 0.0) and flow.drag_estimator is not None
    joint = NRPlusController(dataclasses.replace(c, disturbance_observer_radps=2.0))
    assert joint.drag_estimator is None and joint.observer.gamma_d > 0.0  # the observer estimates it (one innovation)
    joint.observer.delta = [0.3, 0.0, 0.0]
    joint.reset()
    assert joint.observer.delta == [0.0, 0.0, 0.0] and joint._long._long.drag == (0.0, 0.0, 0.0)
    flow._set_drag((0.5, 0.25, 0.0))
    m = c.mass_kg
    for f in (flow, flow._long, flow._long._long):
        assert f.drag == pytest.approx((0.5 / m, 0.25 / m, 0.0))
    flow.reset()
    assert flow._long._long.drag == (0.0, 0.0, 0.0)
