"""sitl_mock.estimator: grids, delay, bias and noise statistics.

Expectations come from the recording (README sections 1-2: ODOMETRY stamps on an 8 ms
estimator grid, 100 Hz requested arrives 8 or 16 ms apart; ATTITUDE on SIH's 4 ms grid)
and from the configured statistics (sample mean and standard deviation with
binomial/chi-square-sized tolerances).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nrd.core.config import ConfigError, from_mapping
from nrd.core.frames import euler_from_quat, quat_conjugate, quat_from_euler, quat_multiply
from sitl_mock.estimator import Estimate, Estimator, EstimatorConfig
from sitl_mock.physics import PhysicsState

DT = 0.002


def truth(t: float) -> PhysicsState:
    """A made-up smooth trajectory: every field a distinct function of t."""
    q = tuple(float(v) for v in quat_from_euler(0.1 * math.sin(t), 0.05 * t, 0.3 * t))
    return PhysicsState((t, 2 * t, -3 * t), (1.0 + t, -t, 0.5), q, (0.2 * t, -0.1, 0.3), (0.5,) * 4, False)


def run(est: Estimator, seconds: float, dt: float = DT, t0: float = 0.0, gyro=None, every=None):
    """Update at dt; ``every(t)`` is called after each update (to sample as time advances)."""
    for k in range(round(seconds / dt) + 1):
        t = t0 + k * dt
        est.update(t, truth(t), None if gyro is None else gyro(t))
        if every is not None:
            every(t)


def test_no_noise_is_truth_on_the_grid():
    est = Estimator()
    run(est, 0.1)
    for stream, period in (("odometry", 0.008), ("attitude", 0.004)):
        for t in (0.0, 0.013, 0.05, 0.0999) if stream == "odometry" else (0.013, 0.05, 0.0999):
            e = est.sample(t, stream)
            stamp = math.floor(t / period + 1e-9) * period
            assert e.timestamp_s == pytest.approx(stamp, abs=1e-9) and e.valid_at_s == e.timestamp_s
            tr = truth(stamp)
            assert e.pos_ned_m == pytest.approx(tr.pos_ned_m, abs=1e-12)
            assert e.vel_ned_mps == pytest.approx(tr.vel_ned_mps, abs=1e-12)
            assert e.quat_wxyz == pytest.approx(tr.quat_wxyz, abs=1e-12)
            assert e.omega_frd_radps == pytest.approx(tr.omega_frd_radps, abs=1e-12)


def test_grid_stamps_and_100hz_requests():
    est = Estimator()
    assert est.sample(0.0) is None
    odo, att = [], []

    def stream_at_100hz(t):
        # PX4 streaming at 100 Hz sends the newest sample every 10 ms (send phases 0.5 ms and 1.3 ms here)
        k = round(t / DT)
        if k % 5 == 0:
            odo.append(est.sample(t + 0.0005).timestamp_s)
            att.append(est.sample(t + 0.0013, "attitude").timestamp_s)

    run(est, 1.0, every=stream_at_100hz)
    gaps = np.round(np.diff(odo) * 1e3, 6)
    assert set(gaps) == {8.0, 16.0}  # ODOMETRY requested at 100 Hz: 8 or 16 ms apart (README section 2)
    assert np.mean(gaps) == pytest.approx(10.0, abs=0.1)
    assert set(np.round(np.diff(att) * 1e3, 6)) == {8.0, 12.0}  # ATTITUDE: 8 or 12 ms (README section 1)
    with pytest.raises(ValueError, match="older than the kept history"):
        est.sample(0.1)


def test_sampling_grid_is_independent_of_the_update_rate():
    a, b = Estimator(), Estimator()
    got_a, got_b = [], []
    run(a, 0.2, dt=0.002, every=lambda t: got_a.append(a.sample(t)) if round(t * 1e3) % 6 == 0 else None)
    run(b, 0.2, dt=0.001, every=lambda t: got_b.append(b.sample(t)) if round(t * 1e3) % 6 == 0 else None)
    assert len(got_a) == 34 and got_a == got_b


def test_delay():
    est = Estimator(EstimatorConfig(delay_s=0.03))
    run(est, 0.2)
    e = est.sample(0.2)
    assert e.timestamp_s == pytest.approx(0.2) and e.valid_at_s == pytest.approx(0.17)
    assert e.pos_ned_m == pytest.approx(truth(0.17).pos_ned_m, abs=1e-12)
    assert e.quat_wxyz == pytest.approx(truth(0.17).quat_wxyz, abs=1e-12)
    # before enough history exists, the oldest state is reported
    assert Estimator(EstimatorConfig(delay_s=0.03)).sample(0.0) is None
    early = Estimator(EstimatorConfig(delay_s=0.03))
    run(early, 0.01)
    assert early.sample(0.008).pos_ned_m == pytest.approx(truth(0.0).pos_ned_m)


def test_bias():
    cfg = EstimatorConfig(pos_bias_m=(0.1, -0.2, 0.3), vel_bias_mps=(0.01, 0.0, -0.02),
                          att_bias_rad=(0.02, -0.01, 0.05), rate_bias_radps=(0.001, 0.002, -0.003))  # fmt: skip
    est = Estimator(cfg)
    run(est, 0.1)
    e, tr = est.sample(0.08), truth(0.08)
    assert np.subtract(e.pos_ned_m, tr.pos_ned_m) == pytest.approx((0.1, -0.2, 0.3))
    assert np.subtract(e.vel_ned_mps, tr.vel_ned_mps) == pytest.approx((0.01, 0.0, -0.02))
    assert np.subtract(e.omega_frd_radps, tr.omega_frd_radps) == pytest.approx((0.001, 0.002, -0.003))
    assert np.subtract(euler_from_quat(e.quat_wxyz), euler_from_quat(tr.quat_wxyz)) == pytest.approx((0.02, -0.01, 0.05))


def test_noise_statistics_and_reproducibility():
    std = (0.01, 0.02, 0.03)
    cfg = EstimatorConfig(pos_noise_std_m=std, vel_noise_std_mps=(0.1, 0.1, 0.1), att_noise_std_rad=(0.005, 0.01, 0.02),
                          rate_noise_std_radps=(0.05, 0.05, 0.05), pos_bias_m=(0.5, 0.0, 0.0))  # fmt: skip
    est = Estimator(cfg, np.random.default_rng(42))
    samples = []
    run(est, 16.0, every=lambda t: samples.append(est.sample(t)) if round(t / DT) % 4 == 0 else None)
    samples = samples[1:]
    err = np.array([np.subtract(s.pos_ned_m, truth(s.timestamp_s).pos_ned_m) for s in samples])
    n = len(err)
    assert err.mean(axis=0) == pytest.approx((0.5, 0.0, 0.0), abs=4 * max(std) / math.sqrt(n))
    assert err.std(axis=0) == pytest.approx(std, rel=4 / math.sqrt(2 * n))  # chi-square: sd of s/sigma ~ 1/sqrt(2n)
    # attitude noise: body-frame rotation vector with the configured spread
    rot = []
    for s in samples:
        dq = quat_multiply(quat_conjugate(truth(s.timestamp_s).quat_wxyz), s.quat_wxyz)
        dq = dq if dq[0] >= 0 else -dq
        rot.append(2 * np.asarray(dq[1:]))
    assert np.std(rot, axis=0) == pytest.approx((0.005, 0.01, 0.02), rel=4 / math.sqrt(2 * n))
    # same seed, same samples, however often sample() is called; another seed, other samples
    again = Estimator(cfg, np.random.default_rng(42))
    other = Estimator(cfg, np.random.default_rng(43))
    again_s, other_s = [], []

    def often(t):
        again.sample(t, "attitude")
        again.sample(t - 0.003)
        if round(t / DT) % 4 == 0:
            again_s.append(again.sample(t))
            other_s.append(other.sample(t))

    for k in range(round(16.0 / DT) + 1):
        t = k * DT
        again.update(t, truth(t))
        other.update(t, truth(t))
        often(t)
    assert again_s[1:] == samples
    assert all(a.pos_ned_m != b.pos_ned_m for a, b in zip(other_s[1:50], samples[:49]))


def test_filtered_gyro_as_reported_rates():
    # PX4 reports vehicle_angular_velocity (the filtered gyro), not delayed with the estimator state
    est = Estimator(EstimatorConfig(delay_s=0.02, rate_bias_radps=(0.01, 0.0, 0.0)))
    run(est, 0.2, gyro=lambda t: (10 * t, 0.0, -t))
    e = est.sample(0.1, "attitude")
    assert e.omega_frd_radps == pytest.approx((1.0 + 0.01, 0.0, -0.1))
    assert e.pos_ned_m == pytest.approx(truth(0.08).pos_ned_m)


def test_errors():
    with pytest.raises(ValueError, match="seeded numpy Generator"):
        Estimator(EstimatorConfig(pos_noise_std_m=(0.1, 0.1, 0.1)))
    est = Estimator()
    est.update(0.1, truth(0.1))
    with pytest.raises(ValueError, match="must not decrease"):
        est.update(0.05, truth(0.05))
    with pytest.raises(ValueError, match="unknown estimator stream 'imu'; streams: odometry, attitude"):
        est.sample(0.1, "imu")
    with pytest.raises(ConfigError, match=r"estimator\.delay_s: 0.9 s is out of range"):
        from_mapping(EstimatorConfig, {"delay_s": 0.9}, prefix="estimator")
    with pytest.raises(ConfigError, match="unknown key"):
        from_mapping(EstimatorConfig, {"delay": 0.1}, prefix="estimator")
    with pytest.raises(ConfigError, match="pos_noise_std_m"):
        EstimatorConfig(pos_noise_std_m=(-0.1, 0.0, 0.0))
    assert isinstance(Estimator().sample(0.0), (Estimate, type(None)))
