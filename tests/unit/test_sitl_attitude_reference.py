"""sitl_mock's model of PX4 main's attitude reference model (sitl_mock/px4/attitude_reference.py), against the
continuous solution of a critically damped second-order system written out here (not the module's discretisation):
a setpoint step of angle A about one axis gives theta(t) = A (1 - (1 + w t) exp(-w t)); a slow sinusoid is delayed by
the model's group delay 2 / w (less half a setpoint period); the first setpoint snaps; the feed-forward is off at PX4's default."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_mock.px4.attitude_reference import AttitudeReference
from sitl_mock.px4.params import Px4Params


def _roll_quat(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0)


def _roll(q) -> float:
    return 2.0 * math.atan2(q[1], q[0])


@given(w=st.floats(5.0, 200.0), dt=st.floats(0.001, 0.02), angle=st.floats(-0.05, 0.05))
@settings(max_examples=60, deadline=None)
def test_a_small_step_follows_the_critically_damped_closed_form(w, dt, angle):
    ref = AttitudeReference(w)
    ref.setpoint(_roll_quat(0.0), 0.0, dt)  # the first setpoint snaps
    for k in range(1, 40):
        got = _roll(ref.setpoint(_roll_quat(angle), 0.0, dt))
        t = k * dt
        want = angle * (1.0 - (1.0 + w * t) * math.exp(-w * t))
        assert got == pytest.approx(want, abs=1e-9 + 2e-3 * abs(angle))


def test_a_slow_sinusoid_is_delayed_by_two_over_w():
    w, dt, f = 50.0, 0.008, 0.3  # 0.3 Hz: well below w
    ref = AttitudeReference(w)
    t = np.arange(0.0, 20.0, dt)
    u = 0.2 * np.sin(2 * math.pi * f * t)
    y = np.array([_roll(ref.setpoint(_roll_quat(a), 0.0, dt)) for a in u])
    lags = np.arange(0.0, 0.08, 0.001)
    err = [np.mean((np.interp(t[500:] - L, t, u) - y[500:]) ** 2) for L in lags]
    # 2 / w (40 ms at PX4's default) less half a setpoint period: as PX4 does, each new setpoint drives the model over
    # the interval that led up to it (the step test's closed form: the step taken at the previous setpoint's time)
    assert lags[int(np.argmin(err))] == pytest.approx(2.0 / w - dt / 2, abs=0.002)


def test_first_setpoint_snaps_and_defaults_are_px4s():
    p = Px4Params()
    assert (p.mc_ref_w_n, p.mc_ref_ff, p.mc_ref_ff_max) == (50.0, 0.0, 100.0)  # mc_att_control_params.yaml
    ref = AttitudeReference(p.mc_ref_w_n, p.mc_ref_ff, math.radians(p.mc_ref_ff_max))
    q = _roll_quat(0.3)
    assert ref.setpoint(q, 0.0, 0.008) == pytest.approx(q)
    assert ref.feed_forward((1.0, 0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)  # MC_REF_FF 0: no feed-forward
    ref.reset()
    assert ref.setpoint(_roll_quat(-0.1), 0.0, 0.008) == pytest.approx(_roll_quat(-0.1))


def test_feed_forward_is_the_model_rate_scaled_and_capped():
    ref = AttitudeReference(50.0, ff_gain=1.0, ff_max_radps=0.5)
    ref.setpoint(_roll_quat(0.0), 0.0, 0.008)
    ref.setpoint(_roll_quat(0.5), 0.0, 0.008)  # a big step: the model's roll rate jumps
    ff = ref.feed_forward((1.0, 0.0, 0.0, 0.0))
    assert ff[0] == pytest.approx(0.5) and abs(ff[1]) < 1e-9 and abs(ff[2]) < 1e-9
