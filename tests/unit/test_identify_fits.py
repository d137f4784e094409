"""nrd.identify.fits against independent derivations: closed-form responses, synthetic data with known
truth and known noise (95 % intervals must cover the truth in about 95 % of seeded repetitions), and
the PX4 SIH recording's roll-rate pulses (tests/data/px4_reference)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from nrd.core.thrust_models import make_thrust_model
from nrd.identify.fits import (
    Estimate,
    Fit,
    check_quality,
    effective_mass,
    fit_drag,
    fit_gain_through_origin,
    fit_lag,
    fit_linear,
    fit_mean,
    hover_thrust_scale,
)

SEEDS = range(100)
G = 9.80665


# --- independent responses: textbook step responses summed over the command's edges -----------------


def pulse_command(t_end, pulses, amp=0.5, dt=0.01, width=0.5):
    """(t_cmd, u_cmd) sent every dt (what a companion streams), and the edges [(t, value)]."""
    t = np.arange(0.0, t_end, dt)
    u = np.zeros_like(t)
    edges = []
    for t_on in pulses:
        u[(t >= t_on - 1e-9) & (t < t_on + width - 1e-9)] = amp
        edges += [(t_on, amp), (t_on + width, 0.0)]
    return t, u, edges


def fopdt_response(t, edges, dead, tau, gain, offset):
    """offset + gain * sum of du (1 - exp(-(t - t_e - dead) / tau)) over the edges."""
    y, prev = np.full_like(t, offset), 0.0
    for te, v in edges:
        d = np.clip(t - te - dead, 0.0, None)
        y += gain * (v - prev) * (1.0 - np.exp(-d / tau))
        prev = v
    return y


def sopdt_response(t, edges, dead, wn, zeta, gain, offset):
    """Underdamped second-order step response (Ogata, Modern Control Engineering, sec. 5-3), summed."""
    y, prev, bt = np.full_like(t, offset), 0.0, math.sqrt(1.0 - zeta * zeta)
    for te, v in edges:
        d = np.clip(t - te - dead, 0.0, None)
        s = 1.0 - np.exp(-zeta * wn * d) * (np.cos(bt * wn * d) + zeta / bt * np.sin(bt * wn * d))
        y += gain * (v - prev) * s
        prev = v
    return y


def covers(e: Estimate, truth: float) -> bool:
    return e.lo <= truth <= e.hi


# --- fit_lag ---------------------------------------------------------------------------------------------


def test_fopdt_on_the_grid_noise_free_is_recovered_exactly():
    tc, uc, edges = pulse_command(4.0, (0.5, 2.0))
    t = np.arange(0.0, 4.0, 0.01) + 0.0037  # samples off the command's clock ticks
    y = fopdt_response(t, edges, 0.04, 0.05, 1.05, 0.2)
    f = fit_lag(tc, uc, t, y, second_order=False)
    p = f.params
    assert f.model == "fopdt" and f.problem is None and f.r2 == pytest.approx(1.0, abs=1e-12)
    assert p["dead_s"].value == pytest.approx(0.04, abs=1e-12) and p["tau_s"].value == pytest.approx(0.05, abs=1e-12)
    assert p["gain"].value == pytest.approx(1.05, rel=1e-9) and p["offset"].value == pytest.approx(0.2, abs=1e-9)
    assert p["gain"].hi - p["gain"].lo < 1e-6  # SSE_min ~ 0: the region shrinks to the grid point
    # a long dead time on a grid that does not start at 0 (exponents are taken relative to its start)
    y = fopdt_response(t, edges, 0.6, 0.01, 1.0, 0.0)
    f = fit_lag(tc, uc, t, y, dead_grid_s=np.arange(0.5, 0.7001, 0.0025), second_order=False)
    assert f.params["dead_s"].value == pytest.approx(0.6, abs=1e-12) and f.params["tau_s"].value == pytest.approx(0.01)


def test_sopdt_on_the_grid_noise_free_is_recovered_exactly():
    wn_grid = np.geomspace(4.0, 250.0, 56)
    wn = float(wn_grid[30])
    tc, uc, edges = pulse_command(4.0, (0.5, 2.0))
    t = np.sort(np.random.default_rng(3).uniform(0.0, 4.0, 500))  # irregular sample times
    y = sopdt_response(t, edges, 0.03, wn, 0.6, 1.05, -0.1)
    f = fit_lag(tc, uc, t, y)
    p = f.params
    assert f.model == "sopdt" and f.r2 == pytest.approx(1.0, abs=1e-10)
    assert p["dead_s"].value == pytest.approx(0.03, abs=1e-12) and p["wn_radps"].value == pytest.approx(wn, rel=1e-12)
    assert p["zeta"].value == pytest.approx(0.6, abs=1e-9) and p["gain"].value == pytest.approx(1.05, rel=1e-8)


def test_fopdt_with_noise_recovers_the_truth_within_the_ci():
    truth = {"dead_s": 0.0413, "tau_s": 0.0523, "gain": 1.05, "offset": 0.1}
    tc, uc, edges = pulse_command(10.0, (1.0, 4.0, 7.0))
    t = np.arange(0.0, 10.0, 0.01)
    y = fopdt_response(t, edges, *truth.values()) + np.random.default_rng(7).normal(0.0, 0.01, t.size)
    f = fit_lag(tc, uc, t, y)
    assert f.model == "fopdt" and f.problem is None and f.r2 > 0.99 and f.n == t.size
    for k, v in truth.items():
        assert covers(f.params[k], v), (k, f.params[k])
    assert set(f.params) == {"dead_s", "tau_s", "gain", "offset"}
    assert f.params["dead_s"].unit == "s" and f.params["tau_s"].unit == "s"


def test_fopdt_ci_coverage_over_seeds():
    """The projected joint F region is simultaneous: each interval covers in >= 95 % of repetitions (~99 %
    expected); the profile region (joint_ci=False) is narrower and covers ~95 % (the time constants' a
    little more: their intervals are widened to the next grid values)."""
    truth = {"dead_s": 0.0337, "tau_s": 0.0611, "gain": 0.9, "offset": -0.05}
    tc, uc, edges = pulse_command(4.0, (0.5, 2.2), width=0.7)
    hits = {j: dict.fromkeys(truth, 0) for j in (True, False)}
    width = {j: dict.fromkeys(truth, 0.0) for j in (True, False)}
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        t = np.sort(rng.uniform(0.0, 4.0, 300))  # irregular times
        y = fopdt_response(t, edges, *truth.values()) + rng.normal(0.0, 0.03, t.size)
        for joint in (True, False):
            p = fit_lag(tc, uc, t, y, second_order=False, joint_ci=joint).params
            for k, v in truth.items():
                hits[joint][k] += covers(p[k], v)
                width[joint][k] += p[k].hi - p[k].lo
    assert all(h >= 95 for h in hits[True].values()), hits
    assert all(85 <= h for h in hits[False].values()) and hits[False]["gain"] <= 99, hits
    assert all(width[False][k] < width[True][k] for k in truth), width


def test_ci_width_shrinks_with_more_data():
    truth = (0.0413, 0.0523, 1.0, 0.0)
    widths = []
    for n_pulses in (2, 8):
        pulses = tuple(0.5 + 1.5 * i for i in range(n_pulses))
        tc, uc, edges = pulse_command(pulses[-1] + 1.5, pulses)
        t = np.arange(0.0, pulses[-1] + 1.5, 0.01)
        y = fopdt_response(t, edges, *truth) + np.random.default_rng(11).normal(0.0, 0.05, t.size)
        p = fit_lag(tc, uc, t, y, second_order=False).params
        widths.append({k: p[k].hi - p[k].lo for k in ("dead_s", "tau_s", "gain")})
    # 4x the data: about half the width (1 / sqrt(4)); grid rounding allowed for
    for k in widths[0]:
        assert widths[1][k] < 0.8 * widths[0][k], (k, widths)


def test_bic_picks_sopdt_for_an_underdamped_response():
    dead, wn, zeta = 0.0287, 26.0, 0.62
    tc, uc, edges = pulse_command(10.0, (1.0, 4.0, 7.0))
    t = np.arange(0.0, 10.0, 0.01)
    y = sopdt_response(t, edges, dead, wn, zeta, 1.0, 0.0) + np.random.default_rng(5).normal(0.0, 0.01, t.size)
    f = fit_lag(tc, uc, t, y)
    f1 = fit_lag(tc, uc, t, y, second_order=False)
    assert f.model == "sopdt" and f.bic < f1.bic and f.problem is None
    p = f.params
    assert covers(p["wn_radps"], wn) and covers(p["zeta"], zeta) and covers(p["dead_s"], dead)
    assert p["wn_radps"].value == pytest.approx(wn, rel=0.1) and p["zeta"].value == pytest.approx(zeta, abs=0.05)
    # tau_eq: 63 % rise time of wn^2 / (s^2 + 2 zeta wn s + wn^2) by scipy's simulation (independent of fits.py)
    tt = np.arange(0.0, 0.5, 1e-5)
    _, ys = signal.step(([wn * wn], [1.0, 2 * zeta * wn, wn * wn]), T=tt)
    tau_eq = tt[np.argmax(ys >= 1.0 - math.exp(-1.0))]
    assert covers(p["tau_eq_s"], tau_eq) and p["tau_eq_s"].value == pytest.approx(tau_eq, rel=0.1)


def test_bic_picks_fopdt_for_a_first_order_response():
    tc, uc, edges = pulse_command(10.0, (1.0, 4.0, 7.0))
    t = np.arange(0.0, 10.0, 0.01)
    for seed in range(3):
        y = fopdt_response(t, edges, 0.02, 0.08, 2.0, 1.0) + np.random.default_rng(seed).normal(0.0, 0.02, t.size)
        assert fit_lag(tc, uc, t, y).model == "fopdt"


def test_no_excitation_and_too_few_samples_are_problems():
    t = np.arange(0.0, 3.0, 0.01)
    y = np.random.default_rng(0).normal(0.0, 0.01, t.size)
    f = fit_lag(t, np.full(t.size, 0.3), t, y)
    assert f.problem and "not excited" in f.problem and math.isnan(f.params["dead_s"].value)
    tc, uc, edges = pulse_command(3.0, (1.0,))
    f = fit_lag(tc, uc, t[:8], y[:8])
    assert f.problem and "too few samples" in f.problem


def test_truth_outside_the_grid_and_poor_fits_are_flagged():
    tc, uc, edges = pulse_command(10.0, (1.0, 4.0, 7.0), width=2.0)
    t = np.arange(0.0, 10.0, 0.01)
    rng = np.random.default_rng(2)
    y = fopdt_response(t, edges, 0.02, 0.6, 1.0, 0.0) + rng.normal(0.0, 0.01, t.size)  # tau beyond a 0.3 s grid
    f = fit_lag(tc, uc, t, y, second_order=False, tau_grid_s=np.arange(0.004, 0.3005, 0.002))
    assert f.problem and "tau_s" in f.problem and "edge" in f.problem
    y = fopdt_response(t, edges, 0.02, 3.0, 1.0, 0.0) + rng.normal(0.0, 0.01, t.size)  # beyond the default 1.5 s
    f = fit_lag(tc, uc, t, y, second_order=False)
    assert f.problem and "tau_s" in f.problem and "edge" in f.problem
    y = fopdt_response(t, edges, 0.02, 0.05, 1.0, 0.0) + rng.normal(0.0, 0.5, t.size)  # drowned in noise
    f = fit_lag(tc, uc, t, y, second_order=False)
    assert f.problem and "r2" in f.problem and f.r2 < 0.8
    assert check_quality(f, min_r2=0.8, max_rel_ci=0.2) == f.problem


@pytest.mark.parametrize("dead,tau", [(0.1175, 0.3045), (0.14, 0.6), (0.25, 1.2)])
def test_the_default_grids_hold_px4s_yaw_loop_and_slower_ones(dead, tau):
    """PX4 SITL's yaw loop (SIH quadx, MC_YAWRATE_K 1) fits 117.5 ms + 304.5 ms first order (nrd identify on it):
    beyond the old 0.3 s lag grid.  It and loops 2x and 4x slower fit inside the default grids, the truth covered,
    no edge reported; yaw's pulses as nrd identify flies them (0.25 s at +-0.8 rad/s, 1.5 s apart)."""
    tc, uc, edges = pulse_command(6.0, (1.0, 3.5), amp=0.8, width=0.25)
    uc = np.where((tc >= 3.5 - 1e-9) & (tc < 3.75 - 1e-9), -0.8, uc)
    edges = [(1.0, 0.8), (1.25, 0.0), (3.5, -0.8), (3.75, 0.0)]
    t = np.arange(0.0, 6.0, 0.01) + 0.003
    y = fopdt_response(t, edges, dead, tau, 0.95, 0.0) + np.random.default_rng(4).normal(0.0, 0.005, t.size)
    f = fit_lag(tc, uc, t, y, second_order=False)
    assert f.problem is None and f.r2 > 0.99, f.problem
    assert covers(f.params["dead_s"], dead) and covers(f.params["tau_s"], tau), f.params
    assert f.params["tau_s"].value == pytest.approx(tau, rel=0.1)


def test_the_second_orders_dead_time_search_stops_past_the_first_orders_bound():
    """The SOPDT's dead time is searched up to the FOPDT's upper bound + SOPDT_DEAD_MARGIN_S: on a second-order
    response the result equals the search over the whole dead-time grid and recovers the truth, the FOPDT's dead
    time being the larger."""
    from nrd.identify.fits import SOPDT_DEAD_MARGIN_S, WN_GRID_RADPS, fit_lag_pair

    tc, uc, edges = pulse_command(10.0, (1.0, 4.0, 7.0), width=1.0)
    t = np.arange(0.0, 10.0, 0.01)
    on_grid = lambda w: float(WN_GRID_RADPS[np.argmin(abs(WN_GRID_RADPS - w))])  # noqa: E731  (no grid bias)
    for dead, wn, zeta in ((0.03, on_grid(20.9), 0.75), (0.03, on_grid(5.4), 0.875), (0.12, on_grid(2.0), 0.7)):
        y = sopdt_response(t, edges, dead, wn, zeta, 1.0, 0.0) + np.random.default_rng(6).normal(0.0, 0.005, t.size)
        f1, best = fit_lag_pair(tc, uc, t, y)
        assert best.model == "sopdt" and best.problem is None, best.problem
        assert f1.params["dead_s"].value >= best.params["dead_s"].value
        assert best.params["dead_s"].hi < f1.params["dead_s"].hi + SOPDT_DEAD_MARGIN_S
        assert covers(best.params["dead_s"], dead) and covers(best.params["zeta"], zeta), best.params
        assert best.params["wn_radps"].value == pytest.approx(wn, rel=0.1)
        whole = fit_lag(tc, uc, t, y, sopdt_dead_margin_s=None)  # the second order over the whole grid
        assert whole.model == "sopdt"
        for k in ("dead_s", "wn_radps", "zeta", "tau_eq_s"):  # grid values: equal; gain, offset: to rounding
            assert whole.params[k] == best.params[k]
        for k in ("gain", "offset"):
            assert whole.params[k].value == pytest.approx(best.params[k].value, rel=1e-9, abs=1e-12)


def test_fit_lag_on_a_30_s_record_finds_the_second_order_it_was_made_with():
    """A 30 s record (the size `nrd identify` fits) of a known second-order response with noise: the fit finds
    it.  (How long the fit takes is measured by `nrd bench identify`, never asserted as wall time here.)"""
    pulses = (2.0, 8.0, 14.0, 20.0, 26.0)
    tc, uc, edges = pulse_command(30.0, pulses)
    t = np.arange(0.0, 30.0, 0.01) + 0.004
    y = sopdt_response(t, edges, 0.03, 25.0, 0.6, 1.0, 0.0) + np.random.default_rng(1).normal(0.0, 0.01, t.size)
    f = fit_lag(tc, uc, t, y)
    assert f.model == "sopdt"
    value = {k: getattr(f.params[k], "value", f.params[k]) for k in ("dead_s", "wn_radps", "zeta")}
    assert value["dead_s"] == pytest.approx(0.03, abs=0.006)
    assert value["wn_radps"] == pytest.approx(25.0, rel=0.1)
    assert value["zeta"] == pytest.approx(0.6, abs=0.08)


def test_px4_sih_roll_rate_pulses():
    """The recorded pulses (0.5 rad/s, 0.4957 s) on the window of the existing FOPDT fit, 1 ms grid there:
    FOPDT dead time within one 2.5 ms grid step of it (33-42 ms on this time mapping, README 38-39 ms);
    BIC prefers the underdamped second order (the recording overshoots ~8 %), whose 63 % point
    (dead + tau_eq) is the recording's t63 (93-102 ms, README section 11)."""
    from tests.unit.test_px4_rate_step_conformance import REC_RISE_MS, _recorded_pulses, fopdt_fit

    pulses = _recorded_pulses()
    assert len(pulses) == 3
    for t, y, t_on, t_off, edges in pulses:
        sel = (t >= t_on - 0.3) & (t <= t_on + 1.2)
        tc, uc = [e[0] for e in edges], [e[1] for e in edges]
        ref = fopdt_fit(t, y, edges, t_on)
        f1 = fit_lag(tc, uc, t[sel], y[sel], second_order=False)
        p1 = f1.params
        assert f1.problem is None and f1.r2 > 0.99
        assert abs(p1["dead_s"].value * 1e3 - ref["theta_ms"]) <= 2.5 + 1e-9 and 0.030 <= p1["dead_s"].value <= 0.042
        assert covers(p1["dead_s"], ref["theta_ms"] / 1e3) and covers(p1["tau_s"], ref["tau_ms"] / 1e3)
        assert 0.045 <= p1["tau_s"].value <= 0.060 and p1["gain"].value == pytest.approx(1.05, abs=0.03)
        f = fit_lag(tc, uc, t[sel], y[sel])
        p = f.params
        assert f.model == "sopdt" and f.bic < f1.bic - 50 and f.problem is None and f.r2 > 0.998
        assert 0.6 <= p["zeta"].value <= 0.8 and 15.0 <= p["wn_radps"].value <= 25.0
        t63_lo, t63_hi = REC_RISE_MS[63]
        assert t63_lo - 5 <= (p["dead_s"].value + p["tau_eq_s"].value) * 1e3 <= t63_hi + 5


# --- linear fits -------------------------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(k=st.floats(-1e3, 1e3, allow_nan=False).filter(lambda v: abs(v) > 1e-6),
       x=st.lists(st.floats(-100.0, 100.0).filter(lambda v: abs(v) > 1e-3), min_size=2, max_size=40))
def test_gain_through_origin_on_exact_data_has_a_zero_width_ci(k, x):
    x = np.asarray(x)
    f = fit_gain_through_origin(x, k * x, unit="N")
    e = f.params["gain"]
    assert e.value == pytest.approx(k, rel=1e-12) and e.unit == "N"
    assert e.hi - e.lo <= 1e-9 * abs(k) and e.lo <= e.value <= e.hi


def test_gain_through_origin_ci_coverage():
    x = np.linspace(0.1, 2.0, 30)
    hits = 0
    for seed in SEEDS:
        y = 3.0 * x + np.random.default_rng(seed).normal(0.0, 0.2, x.size)
        hits += covers(fit_gain_through_origin(x, y).params["gain"], 3.0)
    assert 85 <= hits <= 100
    assert fit_gain_through_origin(np.zeros(5), np.ones(5)).problem.startswith("not excited")


def test_linear_matches_polyfit_and_covers():
    x = np.linspace(-1.0, 3.0, 40)
    y = 0.5 - 2.0 * x + np.random.default_rng(0).normal(0.0, 0.1, x.size)
    f = fit_linear(x, y)
    b, a = np.polyfit(x, y, 1)
    assert f.params["slope"].value == pytest.approx(b, rel=1e-10) and f.params["intercept"].value == pytest.approx(a)
    r = y - a - b * x
    assert f.r2 == pytest.approx(1 - r @ r / np.sum((y - y.mean()) ** 2))
    hits = {"intercept": 0, "slope": 0}
    for seed in SEEDS:
        y = 0.5 - 2.0 * x + np.random.default_rng(seed).normal(0.0, 0.1, x.size)
        f = fit_linear(x, y)
        hits["intercept"] += covers(f.params["intercept"], 0.5)
        hits["slope"] += covers(f.params["slope"], -2.0)
    assert all(h >= 85 for h in hits.values()), hits


def test_mean_of_autocorrelated_samples_covers():
    """AR(1), phi = 0.9 (correlation time ~10 samples): batch means of 50 cover; the mean is the sample mean."""
    phi, n = 0.9, 2000
    hits = 0
    for seed in SEEDS:
        e = np.random.default_rng(seed).normal(0.0, 0.01, n)
        y = signal.lfilter([1.0], [1.0, -phi], e) + 0.45
        f = fit_mean(y, block=50, unit="throttle")
        hits += covers(f.params["mean"], 0.45)
    assert f.params["mean"].value == pytest.approx(y.mean(), abs=1e-12) and f.params["mean"].unit == "throttle"
    assert hits >= 85, hits
    assert "too few samples" in fit_mean(np.ones(15), block=10).problem


def test_drag_recovers_d_per_axis_and_flags_an_unexcited_axis():
    rng = np.random.default_rng(4)
    n = 3000
    v = np.column_stack([2.0 * np.sin(np.linspace(0, 20, n)), 1.5 * np.cos(np.linspace(0, 13, n)),
                         0.2 * np.sin(np.linspace(0, 7, n))])
    d = np.array([0.35, 0.42, 0.6])
    a = -d * v + np.array([0.02, -0.01, 0.0]) + rng.normal(0.0, 0.05, (n, 3))
    fits = fit_drag(v, a)
    assert set(fits) == {"x", "y", "z"}
    for i, ax in enumerate("xy"):
        e = fits[ax].params["d_per_s"]
        assert fits[ax].problem is None and covers(e, d[i]) and e.unit == "1/s"
        assert e.value == pytest.approx(d[i], abs=0.01)
    assert fits["z"].problem and "not excited" in fits["z"].problem


# --- thrust scale and mass -------------------------------------------------------------------------------------


def test_hover_thrust_scale_and_effective_mass_closed_form_for_linear():
    model = make_thrust_model("linear", {"max_force_n": 20.0})
    u = Estimate(0.52, 0.51, 0.53)
    s = hover_thrust_scale(model, 1.0, u)
    assert s.value == pytest.approx(G / (20.0 * 0.52), rel=1e-12)
    assert s.lo == pytest.approx(G / (20.0 * 0.53), rel=1e-12) and s.hi == pytest.approx(G / (20.0 * 0.51), rel=1e-12)
    m = effective_mass(model, u)
    assert (m.value, m.lo, m.hi) == pytest.approx((20.0 * 0.52 / G, 20.0 * 0.51 / G, 20.0 * 0.53 / G), rel=1e-12)
    assert m.unit == "kg"
    # the model's own hover throttle: scale exactly 1, mass exactly the vehicle's
    iris = make_thrust_model("gazebo_iris")
    uh = iris.hover_throttle(1.5)
    s = hover_thrust_scale(iris, 1.5, Estimate(uh, uh - 0.01, uh + 0.01))
    assert s.value == pytest.approx(1.0, rel=1e-12) and s.lo < 1.0 < s.hi
    assert effective_mass(iris, Estimate(uh, uh, uh)).value == pytest.approx(1.5, rel=1e-12)


# --- quality and serialisation --------------------------------------------------------------------------------


def test_check_quality_and_to_dict():
    good = Fit("linear", {"intercept": Estimate(0.0, -1.0, 1.0), "slope": Estimate(2.0, 1.9, 2.1)}, 0.95, 0.05, 40, -10.0)
    assert check_quality(good, min_r2=0.9, max_rel_ci=0.1) is None  # intercept: a location, not judged
    msg = check_quality(good, min_r2=0.99, max_rel_ci=0.1)
    assert "r2" in msg and "0.99" in msg
    wide = Fit("fopdt", {"dead_s": Estimate(0.04, 0.03, 0.05), "tau_s": Estimate(0.05, 0.01, 0.09)}, 0.95, 0.05, 40, 0.0)
    msg = check_quality(wide, min_r2=0.9, max_rel_ci=0.3)
    assert "tau_s" in msg and "0.8" in msg
    d = good.to_dict()
    assert d["model"] == "linear" and d["params"]["slope"] == {"value": 2.0, "lo": 1.9, "hi": 2.1, "unit": ""}
    assert set(d) == {"model", "params", "r2", "nrmse", "n", "bic", "problem"}
