"""sitl_mock.px4.rate_control against closed forms of PX4's K-form rate PID and its filters.

References: the PID law written out by hand (out = K (P e + I int e - D d(rate)/dt),
PX4 mc_rate_control_params.yaml), the I-factor formula of PX4 lib/rate_control, and
scipy.signal.butter (2nd order, digital, fs given: bilinear transform with
pre-warping) for the IMU_GYRO_CUTOFF filter.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from sitl_mock.px4.params import Px4Params
from sitl_mock.px4.rate_control import (
    GyroFilter,
    RateController,
    alpha_lowpass_coefficient,
    butterworth2_coefficients,
)

DT = 0.002
ZERO = (0.0, 0.0, 0.0)


def pid(**kw) -> RateController:
    """A controller with K = 2 on every axis and the other gains given (default 0)."""
    base = dict(mc_rollrate_k=2.0, mc_pitchrate_k=2.0, mc_yawrate_k=2.0, mc_rollrate_p=0.1, mc_pitchrate_p=0.1,
                mc_yawrate_p=0.1, mc_rollrate_i=0.0, mc_pitchrate_i=0.0, mc_yawrate_i=0.0, mc_rollrate_d=0.0,
                mc_pitchrate_d=0.0, mc_yawrate_d=0.0, mc_yaw_tq_cutoff=0.0)  # fmt: skip
    base.update(kw)
    return RateController(Px4Params(**base), DT)


@given(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
@settings(max_examples=60, deadline=None)
def test_p_only_output_is_k_p_e(e0, e1, e2):
    c = pid()
    _, torque = c.update(c.initial_state(), (0.3, -0.2, 0.1), ZERO, (0.3 + e0, -0.2 + e1, 0.1 + e2))
    for got, e in zip(torque, (e0, e1, e2)):
        assert got == pytest.approx(2.0 * 0.1 * e, abs=1e-12)


def test_integrator_rate_is_k_i_e_and_uses_the_old_integral():
    c = pid(mc_rollrate_p=0.01, mc_rollrate_i=0.2, mc_pitchrate_p=0.01, mc_pitchrate_i=0.2)
    e = 0.05  # rad/s: I-factor 1 - (0.05 / 6.98)^2 = 0.99995
    f = 1.0 - (e / math.radians(400.0)) ** 2
    s = c.initial_state()
    for n in range(1, 101):
        s, torque = c.update(s, ZERO, ZERO, (e, -e, 0.0))
        # output of step n holds the integral of the n-1 previous steps
        assert torque[0] == pytest.approx(2 * 0.01 * e + (n - 1) * f * 2 * 0.2 * e * DT, rel=1e-12)
    assert s.integral[0] == pytest.approx(100 * f * 2 * 0.2 * e * DT, rel=1e-12)
    assert s.integral[1] == pytest.approx(-s.integral[0], rel=1e-12)


def test_i_factor_fades_integration_with_large_errors():
    c = pid(mc_rollrate_i=0.2)
    for e_deg, factor in ((200.0, 0.75), (400.0, 0.0), (600.0, 0.0)):
        e = math.radians(e_deg)
        s, _ = c.update(c.initial_state(), ZERO, ZERO, (e, 0.0, 0.0))
        assert s.integral[0] == pytest.approx(factor * 2 * 0.2 * e * DT, abs=1e-15)


def test_integrator_limit():
    c = pid(mc_rollrate_i=50.0, mc_rr_int_lim=0.3, mc_yawrate_i=50.0, mc_yr_int_lim=0.1)
    s = c.initial_state()
    for _ in range(500):
        s, _ = c.update(s, ZERO, ZERO, (1.0, 0.0, -1.0))
    assert s.integral == (0.3, 0.0, -0.1)


def test_derivative_acts_on_the_measurement():
    c = pid(mc_rollrate_d=0.003)
    # zero error; a rising measured rate (positive derivative) pushes the torque negative: -K D accel
    _, torque = c.update(c.initial_state(), (0.5, 0.0, 0.0), (10.0, 0.0, 0.0), (0.5, 0.0, 0.0))
    assert torque[0] == pytest.approx(-2.0 * 0.003 * 10.0)
    # a setpoint step with a constant measured rate: no derivative kick, only K P e
    g = GyroFilter(Px4Params(), DT)
    gs = g.update(g.initial_state((0.2, 0.0, 0.0)), (0.2, 0.0, 0.0))
    assert gs.accel == pytest.approx(ZERO, abs=1e-12)
    _, torque = c.update(c.initial_state(), gs.rate, gs.accel, (1.2, 0.0, 0.0))
    assert torque[0] == pytest.approx(2.0 * 0.1 * 1.0, abs=1e-12)


def test_saturation_freezes_integration_in_the_saturated_direction():
    c = pid(mc_rollrate_i=0.2, mc_pitchrate_i=0.2)
    s0 = c.initial_state()._replace(integral=(0.1, 0.1, 0.0))
    s, _ = c.update(s0, ZERO, ZERO, (0.5, -0.5, 0.0), (True, True, False), (False, False, False))
    assert s.integral[0] == 0.1  # positive error, positive saturation: frozen
    assert s.integral[1] < 0.1  # negative error may integrate (unwinds the positive saturation)
    s, _ = c.update(s0, ZERO, ZERO, (0.5, -0.5, 0.0), (False, False, False), (True, True, False))
    assert s.integral[0] > 0.1 and s.integral[1] == 0.1


def test_landed_freezes_and_disarmed_resets():
    c = pid(mc_rollrate_i=0.2)
    s0 = c.initial_state()._replace(integral=(0.1, -0.05, 0.02))
    s, torque = c.update(s0, ZERO, ZERO, (0.5, 0.0, 0.0), landed=True)
    assert s.integral == s0.integral
    assert torque[0] == pytest.approx(2 * 0.1 * 0.5 + 0.1)
    s, torque = c.update(s0, ZERO, ZERO, (0.5, 0.0, 0.0), armed=False)
    assert torque[0] == pytest.approx(2 * 0.1 * 0.5)  # integral reset before the output
    assert s.integral[1] == 0.0 and s.integral[2] == 0.0


def test_yaw_torque_lowpass():
    c = pid(mc_yaw_tq_cutoff=2.0)
    a = DT / (DT + 1.0 / (2 * math.pi * 2.0))
    s = c.initial_state()
    outs = []
    for _ in range(300):
        s, torque = c.update(s, ZERO, ZERO, (0.0, 0.0, 1.0))
        outs.append(torque[2])
    raw = 2 * 0.1 * 1.0
    for n in (1, 10, 300):  # first-order lag of a step: raw (1 - (1 - a)^n)
        assert outs[n - 1] == pytest.approx(raw * (1 - (1 - a) ** n), rel=1e-12)


@pytest.mark.parametrize("fs, fc", [(500.0, 40.0), (250.0, 40.0), (1000.0, 30.0)])
def test_gyro_lowpass_is_scipy_butterworth(fs, fc):
    b, a = signal.butter(2, fc, btype="low", fs=fs)
    b0, b1, b2, a1, a2 = butterworth2_coefficients(fs, fc)
    assert (b0, b1, b2) == pytest.approx(tuple(b / a[0]), rel=1e-12)
    assert (a1, a2) == pytest.approx(tuple(a[1:] / a[0]), rel=1e-12)
    # and the filter state machine implements that difference equation
    rng = np.random.default_rng(3)
    x = rng.normal(size=400)
    ref = signal.lfilter(b, a, x)
    g = GyroFilter(Px4Params(imu_gyro_cutoff=fc), 1.0 / fs)
    s = g.initial_state()
    got = []
    for v in x:
        s = g.update(s, (v, 0.0, -v))
        got.append(s.rate[0])
        assert s.rate[2] == pytest.approx(-s.rate[0], abs=1e-12)
    assert np.allclose(got, ref, atol=1e-12)


def test_filters_pass_through_outside_their_range():
    assert butterworth2_coefficients(500.0, 0.0) == (1.0, 0.0, 0.0, 0.0, 0.0)
    assert butterworth2_coefficients(500.0, 250.0) == (1.0, 0.0, 0.0, 0.0, 0.0)
    assert alpha_lowpass_coefficient(500.0, 0.0) == 1.0
    assert alpha_lowpass_coefficient(500.0, 20.0) == pytest.approx(0.002 / (0.002 + 1 / (2 * math.pi * 20)))


def test_gyro_derivative_of_a_ramp_settles_on_its_slope():
    g = GyroFilter(Px4Params(), DT)
    s = g.initial_state()
    slope = 3.0  # rad/s^2
    for k in range(1, 1000):
        s = g.update(s, (slope * k * DT, 0.0, 0.0))
    assert s.accel[0] == pytest.approx(slope, rel=1e-6)
    # the filtered ramp lags by the Butterworth's DC group delay sqrt2 / (2 pi fc) (continuous-time value)
    lag = (slope * 999 * DT - s.rate[0]) / slope
    assert lag == pytest.approx(math.sqrt(2) / (2 * math.pi * 40.0), rel=0.03)


def test_initial_state_is_settled():
    g = GyroFilter(Px4Params(), DT)
    s = g.initial_state((0.4, -0.1, 0.2))
    for _ in range(5):
        s = g.update(s, (0.4, -0.1, 0.2))
        assert s.rate == pytest.approx((0.4, -0.1, 0.2), abs=1e-12)
        assert s.accel == pytest.approx(ZERO, abs=1e-9)


def test_bad_sample_time():
    with pytest.raises(ValueError, match="dt_s"):
        RateController(Px4Params(), 0.0)
    with pytest.raises(ValueError, match="dt_s"):
        GyroFilter(Px4Params(), 0.05)


def test_rate_loop_stops_integrating_once_the_allocator_saturates():
    from sitl_mock.px4.allocation import Allocator
    from sitl_mock.px4.rate_control import RateLoop
    from sitl_mock.vehicle import load_vehicle

    loop = RateLoop(Px4Params(), Allocator(load_vehicle("sih_quadx")), DT)
    s = loop.initial_state()
    e = 2.0  # rad/s roll-rate error at collective 0.05: torque 0.15 * 2 = 0.3 > 0.05 sqrt2, saturated
    s, cmd = loop.step(s, ZERO, (e, 0.0, 0.0), 0.05)
    first = (1 - (e / math.radians(400.0)) ** 2) * 0.2 * e * DT  # no saturation reported before the first allocation
    assert s.pid.integral[0] == pytest.approx(first)
    assert s.allocation.saturation_positive[0] and min(cmd) == 0.0
    for _ in range(50):
        s, _ = loop.step(s, ZERO, (e, 0.0, 0.0), 0.05)
    assert s.pid.integral[0] == pytest.approx(first)
    # disarmed: motors off and the integral reset
    s, cmd = loop.step(s, ZERO, (e, 0.0, 0.0), 0.5, armed=False)
    assert cmd == (0.0, 0.0, 0.0, 0.0) and s.pid.integral == ZERO


def test_non_finite_torque_is_zero():
    c = pid()
    _, torque = c.update(c.initial_state(), ZERO, ZERO, (math.nan, 0.1, math.inf))
    assert torque[0] == 0.0 and torque[1] == pytest.approx(0.02) and torque[2] == 0.0
