"""nrd.control.rate_lag: the rate loop's time constant estimated from commands and measured rates.

The plant here is integrated independently of the estimator's exact stretch formula: w' = (c(t - d) - w) / tau by
RK4 at 1 ms (the delayed command looked up at each stage), sampled every 10 ms with gyro noise, as PX4's filtered
gyro on ODOMETRY.  Then the controller's side: a prediction rebuilt in flight equals one built with that tau.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from nrd.control.actuator_lag import ActuatorModel, LagParams
from nrd.control.nr_plus import Measurement, NRPlusController, nr_plus_config
from nrd.control.rate_lag import RateLagEstimator, candidate_factors

DEAD, TAU0 = 0.0425, 0.038  # configs/sih.yaml's p, q


def _command(t):
    """A rich rate command (rad/s): the kind of excitation a tracked trajectory gives."""
    return (0.3 * math.sin(2 * math.pi * 1.3 * t) + 0.15 * math.sin(2 * math.pi * 0.4 * t + 1.0),
            0.3 * math.cos(2 * math.pi * 0.9 * t))


def _fly(tau_true, t_end=20.0, dead_true=DEAD, noise=0.005, seed=1, command=_command, est=None, adapt=True):
    """(estimator, plant rates) after ``t_end`` s of 100 Hz commands on an RK4-integrated FOPDT loop."""
    est = est or RateLagEstimator((DEAD, DEAD), (TAU0, TAU0))
    rng = np.random.default_rng(seed)
    dt, h = 0.01, 0.001
    sent: list = []  # (t, command)
    w = np.zeros(2)

    def delayed(t):
        c = np.zeros(2)
        for ts, cs in sent:
            if ts + dead_true <= t + 1e-12:
                c = cs
        return c

    for k in range(int(round(t_end / dt))):
        t = k * dt
        c = np.asarray(command(t), dtype=float)
        sent.append((t, c))
        est.command(t, c[0], c[1])
        for j in range(10):  # RK4 at 1 ms through the delayed command
            s = t + j * h
            f = lambda tt, ww: (delayed(tt) - ww) / tau_true
            k1 = f(s, w)
            k2 = f(s + h / 2, w + h / 2 * k1)
            k3 = f(s + h / 2, w + h / 2 * k2)
            k4 = f(s + h, w + h * k3)
            w = w + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if len(sent) > 20:
            sent = sent[-20:]
        est.update(t + dt, [*(w + noise * rng.standard_normal(2)), 0.0], adapt=adapt)
    return est


def test_candidates_are_geometric_around_one():
    s = candidate_factors(2.0, 4.0, 2.0 ** 0.25)
    assert s[0] == pytest.approx(0.5) and s[-1] == pytest.approx(4.0) and 1.0 in s.tolist()
    assert np.allclose(s[1:] / s[:-1], 2.0 ** 0.25)
    with pytest.raises(ValueError, match="ratio"):
        candidate_factors(2.0, 4.0, 1.0)


@pytest.mark.parametrize("tau_true", [0.025, 0.038, 0.060, 0.090, 0.120])
def test_the_estimate_finds_the_plants_time_constant(tau_true):
    """Between the candidates (ratio 1.19) the parabola's vertex lands within 5 % of the true tau (measured
    0.2-1 %); the applied factor, moving with adapt_s = 3 s, is within 10 % after 20 s."""
    est = _fly(tau_true)
    assert est.estimate * TAU0 == pytest.approx(tau_true, rel=0.05)
    assert est.tau_s[0] == pytest.approx(tau_true, rel=0.10) and est.tau_s[1] == est.tau_s[0]


def test_a_longer_dead_time_than_the_models_is_taken_up_by_tau():
    """The plant's lag is d + tau; with 10 ms more dead time than the model's, tau grows by about that much
    (the sum the loop's margin depends on, docs/stability.md section 7)."""
    est = _fly(0.038, dead_true=DEAD + 0.010)
    assert 0.038 + 0.005 < est.estimate * TAU0 < 0.038 + 0.015


def test_hover_teaches_nothing_and_the_factor_holds():
    est = _fly(0.090, command=lambda t: (0.01, -0.02))  # constant: no excitation after the high-pass
    assert est.factor == 1.0 and est.excitation < est.excitation2


def test_no_adaptation_on_the_ground_and_none_without_rates():
    held = _fly(0.090, adapt=False)
    assert held.factor == 1.0 and held.estimate * TAU0 == pytest.approx(0.090, rel=0.05)  # learns, holds
    est = RateLagEstimator((DEAD, DEAD), (TAU0, TAU0))
    for k in range(100):
        est.command(0.01 * k, *_command(0.01 * k))
        assert est.update(0.01 * k + 0.01, None) == 1.0
        assert est.update(0.01 * k + 0.01, (math.nan, 0.0, 0.0)) == 1.0  # a mocap pose has no rates
    assert est.estimate == 1.0


def test_reset_keeps_the_factor_it_learnt():
    est = _fly(0.090)
    f = est.factor
    est.reset()
    assert est.factor == f and est.estimate == 1.0


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="tau_s"):
        RateLagEstimator((DEAD, DEAD), (0.0, TAU0))
    with pytest.raises(ValueError, match="adapt_s"):
        RateLagEstimator((DEAD, DEAD), (TAU0, TAU0), adapt_s=0.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-50, 50), st.floats(-50, 50),
                          st.floats(1e-4, 0.1)), min_size=1, max_size=80))
def test_the_factor_stays_within_the_candidates_for_any_data(samples):
    est = RateLagEstimator((DEAD, DEAD), (TAU0, TAU0), window_s=0.05, adapt_s=0.01, excitation_radps=1e-6)
    t = 0.0
    for p, q, mp, mq, dt in samples:
        est.command(t, p, q)
        t += dt
        f = est.update(t, (mp, mq, 0.0))
        assert est.s[0] - 1e-12 <= f <= est.s[-1] + 1e-12 and math.isfinite(est.estimate)


# ------------------------------------------------------------------ the controller's side


def test_a_prediction_rebuilt_in_flight_equals_one_built_with_that_tau():
    """set_rate_tau on the base flow re-derives every lag-dependent array on every rung of the ladder, the same as
    a controller constructed with those time constants (the plain-Python and, where numba runs, compiled paths)."""
    base = nr_plus_config(horizon_s=0.3, mid_error_horizon_s=0.6, large_error_horizon_s=1.15,
                          actuator_dead_s=(0.0075, DEAD, DEAD, 0.115), actuator_tau_s=(0.044, TAU0, TAU0, 0.328),
                          rate_lag_adapt_s=3.0)
    flown = NRPlusController(base)
    for tau_p, tau_q in ((0.070, 0.070), (TAU0, 0.1), (0.070, 0.070)):  # the kept columns: p = q, back to one seen
        flown.set_rate_tau(tau_p, tau_q)
        _same_lag_arrays(flown, NRPlusController(dataclasses.replace(base, actuator_tau_s=(0.044, tau_p, tau_q, 0.328))))
    flown.set_rate_tau(0.090, 0.085)
    built = NRPlusController(dataclasses.replace(base, actuator_tau_s=(0.044, 0.090, 0.085, 0.328)))
    _same_lag_arrays(flown, built)
    a, b = flown, built
    while a is not None:
        assert a.lag == b.lag and a.lead_s == pytest.approx(b.lead_s)
        assert np.allclose(a.gain, b.gain) and np.allclose(a._lag_maps, b._lag_maps)
        assert np.allclose(a._delayed_offsets, b._delayed_offsets) and (a._before_dead == b._before_dead).all()
        if a._fused is not None:
            assert np.allclose(a._k_tau, b._k_tau) and np.allclose(a._k_gain, b._k_gain)
            assert a._k_off_hi == pytest.approx(b._k_off_hi) and a._k_lead_hi == pytest.approx(b._k_lead_hi)
        assert a.actuator is flown.actuator  # one actuator model, shared by the rungs
        a, b = a._long, b._long
    assert flown.actuator.params == built.actuator.params


def _same_lag_arrays(a, b) -> None:
    """Every rung's step response and lag maps bit for bit (the columns kept across set_rate_tau calls are the ones
    a fresh controller computes)."""
    while a is not None:
        assert a.gain == b.gain and np.array_equal(a._lag_maps, b._lag_maps)
        assert a._k_span == b._k_span
        a, b = a._long, b._long


def test_the_actuator_model_changes_tau_only():
    m = ActuatorModel(LagParams((0.0, DEAD, DEAD, 0.1), (0.04, TAU0, TAU0, 0.3)), (9.8, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="tau only"):
        m.set_params(LagParams((0.0, 0.05, DEAD, 0.1), (0.04, TAU0, TAU0, 0.3)))
    m.reset((9.8, 0.0, 0.0, 0.0), 0.0)
    m.command(0.0, (9.8, 1.0, 0.0, 0.0))
    m.set_params(LagParams((0.0, DEAD, DEAD, 0.1), (0.04, 0.09, TAU0, 0.3)))
    # from the step at t = d: 1 - exp(-(t - d) / tau) with the new tau
    assert m.applied(DEAD + 0.09)[1] == pytest.approx(1.0 - math.exp(-1.0))


def test_measurement_carries_the_rates_and_the_controller_learns_from_them():
    """The flow's estimator, driven with a 90 ms loop's commands and rates, hands its tau to the prediction at the
    next tick (NRPlusController._adapt_rate_lag, as step() calls it; a tick without rates keeps the factor);
    Measurement carries the rates; only PX4's own (its gyro) reach it, a motion-capture pose's none."""
    c = nr_plus_config(horizon_s=0.3, actuator_dead_s=(0.0, DEAD, DEAD, 0.1), actuator_tau_s=(0.02, TAU0, TAU0, 0.3),
                       rate_lag_adapt_s=3.0)
    flow = NRPlusController(c)
    assert flow.rate_lag is not None
    est = flow.rate_lag
    # drive the estimator as step() does: the command recorded after each tick, the rates with the next pose
    est2 = _fly(0.090, est=est)
    assert est2 is est
    flow._adapt_rate_lag(Measurement([0.0] * 9, 20.0, 20.0, None))  # no rates: the factor kept, applied
    assert flow.lag.tau_s[1] == pytest.approx(est.tau_s[0]) and flow.lag.tau_s[1] == pytest.approx(0.090, rel=0.1)
    assert Measurement.from_ages([0.0] * 9, 1.0, 0.01, 0.002, (0.1, 0.2, 0.3)).rates_frd_radps == (0.1, 0.2, 0.3)
    from types import SimpleNamespace

    from nrd.controllers.nr_plus import gyro_rates

    w = (0.1, -0.2, 0.3)
    assert gyro_rates(SimpleNamespace(provider="px4", omega_frd_radps=w)) == w
    assert gyro_rates(SimpleNamespace(provider="natnet", omega_frd_radps=w)) is None  # finite-differenced: lags
    assert gyro_rates(None) is None
    off = NRPlusController(dataclasses.replace(c, rate_lag_adapt_s=0.0))
    assert off.rate_lag is None and "rate_lag_adapt_s" in c.variants and "rate_lag_adapt_s" not in off.config.variants


# ------------------------------------------------------------------ flown in lockstep (sitl_mock, PX4's loops)


def _mass_rate_files(tmp_path):
    """sitl_mock's sih_quadx with nrd bench px4's mass_rate change (SIH_MASS 1.15, MC_ROLL/PITCHRATE_K 0.6)."""
    import yaml

    from nrd.bench.px4 import PLANTS, _plant_files
    from sitl_mock.vehicle import VEHICLES_DIR

    base = yaml.safe_load((VEHICLES_DIR / "sih_quadx.yaml").read_text(encoding="utf-8"))
    files = _plant_files([p for p in PLANTS if p.key == "mass_rate"], tmp_path, base, "sih_quadx")["mass_rate"]
    return files["vehicle_path"], f"px4_sitl,{files['scenario_path']}"


def test_a_slower_rate_loop_than_the_config_says_is_learnt_in_flight(tmp_path):
    """configs/sih.yaml as shipped on a vehicle 15 % heavier whose rate loop runs at 0.6 of its gain (nrd not told):
    the estimators find the loop's tau (MC_*RATE_K 0.6 on PX4 SITL: 90 ms by nrd identify; sitl_mock's model of
    it about the same) and the thrust gain (1 / 1.15), and the horizontal circle, which rode the rate box in a limit
    cycle without them, tracks.  Measured (20 s): 0.125 m off, 0.011 m on; here 10 s."""
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    cfg = load_app_config("configs/sih.yaml")
    assert cfg.nr_plus.rate_lag_adapt_s > 0.0 and cfg.nr_plus.thrust_gain_radps > 0.0  # shipped on
    vehicle, scenario = _mass_rate_files(tmp_path)
    traj = make_trajectory("circle_horizontal", period_s=3.14)
    on = run_sim(cfg, traj, "nr-plus", vehicle=vehicle, scenario=scenario, duration_s=10.0, seed=1,
                 run_root=tmp_path)
    off_cfg = dataclasses.replace(cfg, nr_plus=dataclasses.replace(cfg.nr_plus, rate_lag_adapt_s=0.0,
                                                                    thrust_gain_radps=0.0))
    off = run_sim(off_cfg, traj, "nr-plus", vehicle=vehicle, scenario=scenario, duration_s=10.0, seed=1,
                  run_root=tmp_path)
    assert on["outcome"] == "completed" and off["outcome"] == "completed"
    assert 2.0 < on["rate_lag_factor"] < 2.8 and on["rate_tau_ms"][0] == pytest.approx(38.0 * on["rate_lag_factor"],
                                                                                      rel=1e-3)
    assert on["thrust_gain"] == pytest.approx(1.0 / 1.15, abs=0.03)
    assert on["rmse_m"] < 0.025 and off["rmse_m"] > 3.0 * on["rmse_m"]
    assert "rate_lag_factor" not in off


# ------------------------------------------------------------------ the compiled path (issue #27)

def _kernels():
    from nrd.control import compiled

    k = compiled.kernels()
    if k is None:
        pytest.skip(f"the compiled path does not run here: {compiled.backend().reason}")
    return k


def _same_state(a: RateLagEstimator, b: RateLagEstimator) -> None:
    assert a._t == b._t and list(a._active) == list(b._active)
    assert [list(h) for h in a._cmd] == [list(h) for h in b._cmd]
    if a._w is None:
        assert b._w is None
        return
    for x, y in ((a._w, b._w), (a._w_lp, b._w_lp), (a.cost, b.cost)):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-15)
    assert a.excitation == pytest.approx(b.excitation, rel=1e-12, abs=1e-18)
    assert a.factor == pytest.approx(b.factor, rel=1e-12)


@pytest.mark.parametrize("dead", [(DEAD, DEAD), (0.03, 0.05)])
def test_the_compiled_step_is_the_reference_path_in_flight(dead):
    """20 s of the FOPDT loop with tau 2.4x the config's: the compiled estimator's candidates, costs, excitation and
    factor stay within 1e-12 of the numpy path's (they differ only in exp's last bit), equal and unequal dead times."""
    ref = _fly(0.09, est=RateLagEstimator(dead, (TAU0, TAU0)))
    fast = _fly(0.09, est=RateLagEstimator(dead, (TAU0, TAU0), kernels=_kernels()))
    assert fast._step is not None and ref._step is None
    _same_state(ref, fast)
    assert ref.factor > 1.5  # it learnt: the comparison covers the adapting path


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0),
                          st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.0005, 0.05)),
                min_size=1, max_size=80),
       st.sampled_from([(DEAD, DEAD), (0.0, 0.02)]))
def test_the_compiled_step_is_the_reference_path_for_any_data(samples, dead):
    """Any sequence of 0-3 commands between poses at any spacing (re-sent commands overriding later ones among them):
    both paths hold the same queues and the same numbers to 1e-12."""
    k = _kernels()
    a = RateLagEstimator(dead, (TAU0, TAU0), window_s=0.05, adapt_s=0.01, excitation_radps=1e-6)
    b = RateLagEstimator(dead, (TAU0, TAU0), window_s=0.05, adapt_s=0.01, excitation_radps=1e-6, kernels=k)
    t = 0.0
    for n_cmd, p, q, mp, mq, dt in samples:
        for j in range(n_cmd):
            for est in (a, b):
                est.command(t + j * dt / 4, p + 0.1 * j, q - 0.1 * j)
        t += dt
        fa, fb = a.update(t, (mp, mq, 0.0)), b.update(t, (mp, mq, 0.0))
        assert fa == pytest.approx(fb, rel=1e-12)
        _same_state(a, b)
