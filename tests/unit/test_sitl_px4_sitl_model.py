"""sitl_mock's model of PX4 SITL as it really runs (configs/scenarios/px4_sitl.yaml): the autopilot clock at
``clock_rate`` of the companion's, and EKF2's wandering position / velocity error ("drift",
sitl_mock/estimator.py). Checked against closed forms (the stationary covariance of the two-state linear SDE from
the continuous Lyapunov equation, solved by scipy, not the module's own formula), against the PX4 recording
(its measured clock rate), and for isolation (the drift leaves every other draw of the mock unchanged)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

from nrd.core.config import ConfigError
from sitl_mock.estimator import Drift, Estimator, EstimatorConfig
from sitl_mock.lockstep import Lockstep
from sitl_mock.physics import PhysicsState
from sitl_mock.scenarios import load_scenarios
from sitl_mock.sim import SitlMock


def _lyapunov_std(std_v: float, tau_v: float, tau_p: float) -> tuple[float, float]:
    """Stationary 1-sigma of (e_p, e_v) for e_v' = -e_v/tau_v + w, e_p' = e_v - e_p/tau_p, var(e_v) = std_v^2."""
    a, b = 1.0 / tau_v, 1.0 / tau_p
    A = np.array([[-b, 1.0], [0.0, -a]])
    Q = np.array([[0.0, 0.0], [0.0, 2.0 * a * std_v ** 2]])  # white-noise intensity that gives var(e_v) = std_v^2
    P = solve_continuous_lyapunov(A, -Q)
    return math.sqrt(P[0, 0]), math.sqrt(P[1, 1])


def test_drift_statistics_match_the_stationary_covariance_and_correlation_time():
    cfg = EstimatorConfig(drift_vel_std_mps=(0.02, 0.02, 0.009), drift_vel_tau_s=1.5, drift_pos_tau_s=1.73,
                          drift_seed=11)
    drift = Drift(cfg)
    dt, n = 0.008, 400_000  # 3200 s: ~2000 correlation times
    ep = np.empty((n, 3))
    ev = np.empty((n, 3))
    for k in range(n):
        p, v = drift.step(dt)
        ep[k], ev[k] = p, v
    for axis, std_v in enumerate(cfg.drift_vel_std_mps):
        sp, sv = _lyapunov_std(std_v, 1.5, 1.73)
        assert ev[:, axis].std() == pytest.approx(sv, rel=0.08)
        assert ep[:, axis].std() == pytest.approx(sp, rel=0.1)
        assert cfg.drift_pos_std_m()[axis] == pytest.approx(sp, rel=1e-9)  # the docstring's closed form
    # a first-order Gauss-Markov process decorrelates to 1/e after its time constant
    x = ev[:, 0] - ev[:, 0].mean()
    lag = int(round(1.5 / dt))
    rho = float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))
    assert rho == pytest.approx(math.exp(-1.0), abs=0.06)


def _truth(t: float) -> PhysicsState:
    return PhysicsState(pos_ned_m=(0.1 * t, 0.0, -1.0), vel_ned_mps=(0.1, 0.0, 0.0), quat_wxyz=(1.0, 0.0, 0.0, 0.0),
                        omega_frd_radps=(0.0, 0.0, 0.0), motor_u=(0.5,) * 4, on_ground=False)


def test_drift_is_off_by_default_and_leaves_every_other_draw_unchanged():
    assert not EstimatorConfig().drifting
    noise = dict(pos_noise_std_m=(0.002,) * 3, vel_noise_std_mps=(0.01,) * 3, att_noise_std_rad=(0.003,) * 3,
                 rate_noise_std_radps=(0.01,) * 3)
    plain = Estimator(EstimatorConfig(**noise), np.random.default_rng(5))
    drifting = Estimator(EstimatorConfig(**noise, drift_vel_std_mps=(0.02, 0.02, 0.01), drift_seed=3),
                         np.random.default_rng(5))
    reference_drift = Drift(drifting.config)
    for k in range(1, 600):
        t = k * 0.002
        plain.update(t, _truth(t))
        drifting.update(t, _truth(t))
    a = list(plain._published["odometry"])
    b = list(drifting._published["odometry"])
    n_published = int(round(b[-1].timestamp_s / 0.008)) + 1  # ODOMETRY stamps 0, 8 ms, ... up to the last
    steps = [tuple(map(tuple, reference_drift.step(0.008))) for _ in range(n_published)]
    assert len(a) == len(b) > 10
    # the attitude stream and the odometry attitude / rates are the same draws with and without the drift
    assert list(plain._published["attitude"]) == list(drifting._published["attitude"])
    assert [e.quat_wxyz for e in a] == [e.quat_wxyz for e in b]
    assert [e.omega_frd_radps for e in a] == [e.omega_frd_radps for e in b]
    # and the position differs by exactly the drift's own sequence (the last kept publications)
    ep_last, _ = steps[-1]
    diff = np.subtract(b[-1].pos_ned_m, a[-1].pos_ned_m)
    assert np.allclose(diff, ep_last, atol=1e-12)


def test_the_autopilot_clock_runs_at_clock_rate_in_lockstep():
    """clock_rate 0.5: at companion time t the mock is at t / 2 and its 1 Hz HEARTBEAT reaches the companion every
    2 s; the rate of PX4 time over companion time, from the stamps of what arrives, is the clock rate."""
    from nrd.link.codec import MavCodec

    scenario = load_scenarios("nominal")
    import dataclasses

    mock = SitlMock("sih_quadx", dataclasses.replace(scenario, clock_rate=0.5))
    bench = Lockstep(mock)
    codec = MavCodec(255, 190)
    beats, attitude = [], []
    t = 0.0
    while t < 12.0 - 1e-9:
        t = round(t + 0.01, 9)
        bench.run_until(t)
        for t_arrive, data in bench.companion_receive(t):
            for msg in codec.feed(data):
                if msg.get_type() == "HEARTBEAT":
                    beats.append(t_arrive)
                elif msg.get_type() == "ATTITUDE":
                    attitude.append((t_arrive, msg.time_boot_ms * 1e-3))
    assert mock.t_s == pytest.approx(6.0, abs=1e-6)
    assert np.median(np.diff(beats)) == pytest.approx(2.0, abs=0.02)
    arr, stamp = np.array(attitude).T
    slope = np.polyfit(arr, stamp, 1)[0]
    assert slope == pytest.approx(0.5, abs=0.005)


def test_px4_sitl_scenario_clock_rate_is_the_recordings():
    conformance = pytest.importorskip("tests.conformance.reference")
    if conformance.missing_reason():
        pytest.skip(conformance.missing_reason())
    rates = [rec.clock.rate for rec in conformance.recordings().values()]
    sc = load_scenarios("px4_sitl")
    assert min(rates) - 0.001 <= sc.clock_rate <= max(rates) + 0.001
    assert sc.estimator.drifting


def test_clock_rate_out_of_range_is_an_error_naming_the_key(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("name: bad\nclock_rate: 3.0\n")
    with pytest.raises(ConfigError) as e:
        load_scenarios(str(p))
    assert "clock_rate" in str(e.value) and "1.5" in str(e.value)


@pytest.mark.parametrize("key,value,bound", [("drift_vel_tau_s", 0.0, "0.05"), ("drift_vel_std_mps", "[2.0, 0, 0]", "1"),
                                             ("drift_pos_tau_s", 500.0, "100")])
def test_bad_drift_values_are_errors_naming_the_key(tmp_path, key, value, bound):
    p = tmp_path / "bad.yaml"
    p.write_text(f"name: bad\nestimator:\n  {key}: {value}\n")
    with pytest.raises(ConfigError) as e:
        load_scenarios(str(p))
    assert key in str(e.value) and bound in str(e.value)
