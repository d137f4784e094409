"""sitl_mock.wind: Gauss-Markov gust statistics against their closed forms.

For g' = -g/tau + noise with stationary std sigma: E[g] = 0, Var[g] = sigma^2,
corr(t) = exp(-t/tau), and over a record of length T >> tau the sample mean has std
sigma sqrt(2 tau / T).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nrd.core.config import ConfigError, from_mapping
from sitl_mock.wind import WindModel, WindState, initial_wind_state, wind_step

MEAN = (3.0, -2.0, 0.2)
SIGMA = (1.2, 0.8, 0.4)
TAU = (2.0, 1.0, 0.5)


def record(model, seconds, dt, seed):
    rng = np.random.default_rng(seed)
    s = initial_wind_state(model, rng)
    out = np.empty((round(seconds / dt), 3))
    for k in range(out.shape[0]):
        s = wind_step(s, dt, rng)
        out[k] = s.velocity_ned_mps
    return out


@pytest.fixture(scope="module")
def long_run():
    model = WindModel(MEAN, SIGMA, TAU)
    return record(model, 4000.0, 0.1, seed=7)


def test_mean_converges(long_run):
    se = np.array(SIGMA) * np.sqrt(2 * np.array(TAU) / 4000.0)
    np.testing.assert_array_less(np.abs(long_run.mean(axis=0) - MEAN), 4 * se)


def test_gust_std_matches_sigma(long_run):
    np.testing.assert_allclose(long_run.std(axis=0), SIGMA, rtol=0.05)


def test_autocorrelation_at_one_time_constant_is_one_over_e(long_run):
    g = long_run - long_run.mean(axis=0)
    for k, tau in enumerate(TAU):
        lag = round(tau / 0.1)
        rho = np.mean(g[:-lag, k] * g[lag:, k]) / np.var(g[:, k])
        assert rho == pytest.approx(math.exp(-1.0), abs=0.05)


def test_update_is_exact_for_any_dt():
    """From g0, one step of dt: mean exp(-dt/tau) g0, variance sigma^2 (1 - exp(-2 dt/tau))."""
    model = WindModel((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.5, 1.0, 4.0))
    rng = np.random.default_rng(3)
    start = WindState(model, (2.0, 2.0, 2.0))
    samples = np.array([wind_step(start, 0.7, rng).gust_ned_mps for _ in range(20000)])
    a = np.exp(-0.7 / np.array(model.gust_tau_s))
    np.testing.assert_array_less(np.abs(samples.mean(axis=0) - 2.0 * a), 4 * np.sqrt((1 - a * a) / 20000))
    np.testing.assert_allclose(samples.var(axis=0), 1 - a * a, rtol=0.05)


def test_same_seed_same_wind_other_seed_other_wind():
    model = WindModel(MEAN, SIGMA, TAU)
    a, b, c = record(model, 5.0, 0.01, 11), record(model, 5.0, 0.01, 11), record(model, 5.0, 0.01, 12)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_calm_and_constant_wind_need_no_random_generator():
    s = initial_wind_state(WindModel(MEAN))
    for _ in range(10):
        s = wind_step(s, 0.01, None)
    assert s.velocity_ned_mps == MEAN
    assert initial_wind_state(WindModel()).velocity_ned_mps == (0.0, 0.0, 0.0)


def test_gusts_without_a_generator_or_bad_dt_are_errors():
    s = initial_wind_state(WindModel(MEAN, SIGMA, TAU))
    assert s.gust_ned_mps == (0.0, 0.0, 0.0)  # no rng: starts at the mean
    with pytest.raises(ValueError, match="Generator"):
        wind_step(s, 0.01, None)
    for dt in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="dt"):
            wind_step(s, dt, np.random.default_rng(0))
    assert wind_step(s, 0.0, np.random.default_rng(0)) == s


@pytest.mark.parametrize(
    "data, key",
    [
        ({"gust_sigma_mps": [1.0, -1.0, 1.0]}, "wind.gust_sigma_mps[1]"),
        ({"gust_tau_s": [1.0, 0.0, 1.0]}, "wind.gust_tau_s[1]"),
        ({"mean_ned_mps": [1.0, 2.0]}, "wind.mean_ned_mps"),
        ({"gusts": 1}, "wind.gusts"),
    ],
)
def test_bad_config_names_the_key(data, key):
    with pytest.raises(ConfigError) as exc:
        from_mapping(WindModel, data, source="scenario.yaml", prefix="wind")
    assert exc.value.key == key and exc.value.source == "scenario.yaml"


def test_direct_construction_is_validated():
    with pytest.raises(ConfigError, match="gust_sigma_mps"):
        WindModel(gust_sigma_mps=(1.0, 1.0))
    with pytest.raises(ConfigError, match="gust_tau_s"):
        WindModel(gust_tau_s=(1.0, -1.0, 1.0))


def test_mil_f_8785c_low_altitude_numbers():
    """At 1000 ft the low-altitude model is isotropic: sigma_u = sigma_w = 0.1 W20 and
    L_u = L_w = 1000 ft; at 50 ft (15.24 m): L_w = 50 ft, L_u = 50 / (0.177 + 0.04115)^1.2 ft."""
    w20 = 15.4  # moderate: 30 kt at 20 ft
    top = WindModel.mil_f_8785c(304.8, w20, airspeed_mps=10.0)
    assert top.gust_sigma_mps == pytest.approx((1.54, 1.54, 1.54), rel=1e-3)
    assert top.gust_tau_s == pytest.approx((30.48, 30.48, 30.48), rel=1e-3)
    low = WindModel.mil_f_8785c(15.24, w20, mean_ned_mps=(0.0, 5.0, 0.0))  # V = |mean wind| = 5 m/s
    d = 0.177 + 0.000823 * 50.0
    assert low.gust_tau_s[2] == pytest.approx(15.24 / 5.0, rel=1e-9)
    assert low.gust_tau_s[0] == pytest.approx(50.0 / d**1.2 * 0.3048 / 5.0, rel=1e-9)
    assert low.gust_sigma_mps[0] == pytest.approx(1.54 / d**0.4, rel=1e-9)
    assert low.gust_sigma_mps[0] > low.gust_sigma_mps[2]  # near the ground horizontal gusts dominate
    assert low.mean_ned_mps == (0.0, 5.0, 0.0)
    with pytest.raises(ValueError, match="V > 0"):
        WindModel.mil_f_8785c(10.0, w20)  # no mean wind, no airspeed: tau undefined
