"""nrd.control.stability (issue #11): the linearised spectrum against independent derivations and against
time-domain simulation of nrd's own controller on nrd's own point-mass model (nrd.bench.stability_sim).

Tolerances: predicted vs simulated envelope growth within 0.15 /s near the boundary (measured 0.02-0.07 /s);
predicted stability boundary (unmodelled delay, horizon) confirmed by a simulation either side at +-15 %.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import quad

from nrd.bench.stability_sim import growth_rate_per_s, simulate
from nrd.bench.stability_sim import issue11_config as nr_plus_config  # sections 2-7: the T 0.6 s analysis
from nrd.control.actuator_lag import ActuatorModel, LagParams, step_response
from nrd.control.nr_flow import NRConfig
from nrd.control.stability import (closed_loop_matrix, growth_per_s, hist_weights, max_extra_delay,
                                   predictor_linearisation, robustness_plants, spectral_radius,
                                   stability_margin, stable_horizon_range)
from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories import make_trajectory

G = GRAVITY_MPS2
SIH_LAG = dict(actuator_dead_s=(0.0, 0.033, 0.033, 0.141), actuator_tau_s=(0.05, 0.05, 0.05, 0.25),
               drag_n_per_mps=(1.0, 1.0, 1.0))


# ------------------------------------------------------------------ the linearisation


@pytest.mark.parametrize("T", [0.3, 0.8])
def test_zero_lag_linear_jacobian_is_the_papers(T):
    """J = [[0,0,-gT^3/6,0],[0,gT^3/6,0,0],[-T^2/(2m),0,0,0],[0,0,0,T]] (NED, thrust up), per channel."""
    m = 1.69
    want = {"x": -G * T ** 3 / 6, "y": G * T ** 3 / 6, "z": -T * T / (2 * m), "yaw": T}
    paper = NRConfig(horizon_s=T)
    plain = dataclasses.replace(paper, predictor="linear", input_profile=True)  # nr-plus machinery, no lag
    for ch, j in want.items():
        assert predictor_linearisation(paper, ch, paper=True).J == pytest.approx(j, rel=1e-9)
        assert predictor_linearisation(plain, ch).J == pytest.approx(j, rel=1e-9)
    lx = predictor_linearisation(paper, "x", paper=True)
    assert np.allclose(lx.a, [1.0, T, -G * T * T / 2])  # x + T v - g T^2/2 theta


def test_lagged_jacobian_matches_the_convolution_integral():
    """With dead time d and lag tau: d x(T)/dq = -g int_0^T (T - s)^2 / 2 G(s) ds, G the step response
    (quadrature, independent of the RK4 grid); the implementation's RK4 at 0.05 s agrees to 2 %."""
    cfg = nr_plus_config(horizon_s=0.6, rk4_step_s=0.05)
    for ch, ui, k in (("x", 2, lambda s, T: -G * (T - s) ** 2 / 2), ("z", 0, lambda s, T: -(T - s) / cfg.mass_kg),
                      ("yaw", 3, lambda s, T: 1.0)):
        d, tau = cfg.actuator_dead_s[ui], cfg.actuator_tau_s[ui]
        lin = predictor_linearisation(cfg, ch)
        exact = quad(lambda s: k(s, 0.6) * step_response(s, d, tau), 0.0, 0.6, points=[d])[0]
        assert lin.J == pytest.approx(exact, rel=0.02)
        assert float(lin.W @ lin.gain) == pytest.approx(lin.J, rel=1e-6)  # J = sum_j W_j G_j
    lx = predictor_linearisation(cfg, "x")
    assert lx.a[1] == pytest.approx(0.6 - cfg.drag_n_per_mps[0] / cfg.mass_kg * 0.18, rel=1e-6)  # drag in rho


def test_history_weights_match_the_actuator_model():
    """hist_weights against ActuatorModel.history_response for a random command history (10 ms ticks)."""
    rng = np.random.default_rng(1)
    dt = 0.01
    grid = [0.0, 0.02, 0.037, 0.075, 0.15, 0.3]
    for d, tau in ((0.007, 0.019), (0.033, 0.05), (0.103, 0.107), (0.0, 0.013), (0.045, 0.0)):
        cmds = rng.normal(size=40)
        m = ActuatorModel(LagParams((d,) * 4, (tau,) * 4), [0.0] * 4)
        m.reset([0.0] * 4, 0.0)
        for k, c in enumerate(cmds):
            m.applied(k * dt)
            m.command(k * dt, [c] * 4)
        t0 = len(cmds) * dt
        w0 = m.applied(t0)[0]
        want = [row[0] for row in m.history_response(t0, grid)]
        n_reg = 15
        H = hist_weights(grid, d, tau, dt, n_reg)
        vec = np.array([w0, *cmds[::-1][:n_reg]])
        assert np.allclose(H @ vec, want, atol=1e-12)


# ------------------------------------------------------------------ spectrum vs time-domain simulation


@pytest.mark.parametrize("cfg_over, delays", [({}, (0.045, 0.052)), (SIH_LAG, (0.024, 0.029))])
def test_predicted_growth_matches_the_simulated_growth(cfg_over, delays):
    """x channel, T = 0.3 s, unmodelled command delay either side of the predicted boundary: the envelope's
    growth rate of a 2 mm hover offset (barrier never reached) equals ln rho(F) / dt to 0.15 /s, with its sign."""
    cfg = nr_plus_config(horizon_s=0.3, large_error_horizon_s=0.0, **cfg_over)
    for L in delays:
        pred = growth_per_s(cfg, "x", extra_delay_s=L)
        res = simulate(cfg, cmd_delay_s=L, offset_m=(0.002, 0.0, 0.0), duration_s=6.0, diverge_m=0.05)
        sim = growth_rate_per_s(res)
        assert abs(pred - sim) < 0.15, (L, pred, sim)
        assert (pred > 0) == (sim > 0)


def test_predicted_delay_boundary_is_where_the_simulation_starts_to_diverge():
    cfg = nr_plus_config(horizon_s=0.3, large_error_horizon_s=0.0)
    L_star = max_extra_delay(cfg, "x")
    assert 0.04 < L_star < 0.06  # 48.5 ms (the issue: 20 ms already diverges with SIH's slower rate loop)
    below = simulate(cfg, cmd_delay_s=0.85 * L_star, offset_m=(0.002, 0, 0), duration_s=6.0, diverge_m=0.05)
    above = simulate(cfg, cmd_delay_s=1.15 * L_star, offset_m=(0.002, 0, 0), duration_s=6.0, diverge_m=0.05)
    assert growth_rate_per_s(below) < 0.0 < growth_rate_per_s(above)


def test_predicted_horizon_boundary_at_80_ms_is_where_the_simulation_starts_to_diverge():
    """80 ms unmodelled delay: predicted stable horizons start between 0.4 and 0.5 s; simulated at 0.35 / 0.5 s."""
    cfg = nr_plus_config(large_error_horizon_s=0.0)
    rows, stable = stable_horizon_range(cfg, "x", [0.3, 0.35, 0.4, 0.5, 0.6, 0.8], extra_delay_s=0.08)
    assert stable == [0.5, 0.6, 0.8]
    for T, grows in ((0.35, True), (0.5, False)):
        c = dataclasses.replace(cfg, horizon_s=T)
        res = simulate(c, cmd_delay_s=0.08, offset_m=(0.002, 0, 0), duration_s=6.0, diverge_m=0.05)
        assert (growth_rate_per_s(res) > 0.0) == grows, (T, growth_rate_per_s(res))


# ------------------------------------------------------------------ the chosen defaults


def test_the_default_horizon_has_the_stated_margin_over_the_robustness_matrix():
    """Every one-at-a-time case of the matrix (lag and dead time x0.5 / x2, drag x0 / x3, mass +-20 %, thrust
    +-15 %) and 0 / 20 / 40 / 80 ms unmodelled delay decays at >= 0.5 /s; x/y tolerate >= 120 ms (1.5 x 80 ms)."""
    cfg = nr_plus_config()
    plants = robustness_plants(cfg)
    margin, worst = stability_margin(cfg, ("x", "z", "yaw"), plants, extra_delays_s=(0.0, 0.02, 0.04, 0.08))  # y = x
    assert -math.log(1.0 - margin) / 0.01 >= 0.5, worst
    assert max_extra_delay(cfg, "x") >= 0.12 and max_extra_delay(cfg, "z") >= 0.12
    short = nr_plus_config(horizon_s=0.3)
    assert spectral_radius(short, "x", extra_delay_s=0.08) > 1.0  # what the old default did


def test_every_blend_weight_of_the_schedule_is_stable():
    cfg = nr_plus_config()
    long = dataclasses.replace(cfg, horizon_s=cfg.large_error_horizon_s)
    for ch in ("x", "z", "yaw"):
        lin, ll = predictor_linearisation(cfg, ch), predictor_linearisation(long, ch)
        for lam in (0.25, 0.5, 0.75, 1.0):
            for L in (0.0, 0.08):
                F = closed_loop_matrix(cfg, ch, None, L, lin=lin, blend=(ll, lam))
                assert max(abs(np.linalg.eigvals(F))) < 1.0, (ch, lam, L)


# ------------------------------------------------------------------ large errors (nonlinear, saturating)


@pytest.mark.parametrize("kw", [dict(offset_m=(1.0, 0.0, 0.0)), dict(kick_mps=(2.0, 0.0, 0.0))])
def test_large_errors_are_recovered_with_the_schedule_and_were_not_at_the_old_default(kw):
    new = simulate(nr_plus_config(), duration_s=7.0, **kw)
    assert not new.diverged and new.settle_s < 4.0 and new.rmse_after_m < 0.01  # measured: 2.2 / 2.6 s, < 1 mm
    old = simulate(nr_plus_config(horizon_s=0.3, large_error_horizon_s=0.0), duration_s=3.0, **kw)
    assert old.diverged


def test_unramped_circle_start_and_80_ms_delay_are_recovered():
    traj = make_trajectory("circle_horizontal", period_s=3.14, ramp_s=0.0)
    res = simulate(nr_plus_config(), traj=traj, on_reference=False, duration_s=6.0)
    assert not res.diverged and res.rmse_after_m < 0.02
    res = simulate(nr_plus_config(), offset_m=(0.5, 0.0, 0.0), cmd_delay_s=0.08, duration_s=5.0)
    assert not res.diverged and res.rmse_after_m < 0.01


def test_the_schedule_is_off_on_the_nominal_track_and_nr_has_no_schedule():
    from nrd.control.nr_plus import NRPlusController

    assert NRConfig().large_error_horizon_s == 0.0 and "large_error_horizon_s" not in NRConfig().variants
    traj = make_trajectory("lemniscate_vertical_tall", period_s=6.28)
    cfg = nr_plus_config()
    ctl_blends = []

    class Probe(NRPlusController):
        def step(self, meas, ref, dt_s):
            out = super().step(meas, ref, dt_s)
            ctl_blends.append(self.blend)
            return out

    import nrd.bench.stability_sim as sim

    orig = sim.NRPlusController
    sim.NRPlusController = Probe
    try:
        res = simulate(cfg, traj=traj, duration_s=4.0)
    finally:
        sim.NRPlusController = orig
    assert max(ctl_blends) == 0.0 and res.max_err_m < 0.01


# ------------------------------------------------------------------ PX4's real loops (docs/stability.md section 7)


def test_px4_real_loop_margin_at_the_short_horizon():
    """nr-plus at T 0.3 s on the SIH vehicle with configs/sih.yaml's lag model (SIH_LAG) flying PX4's real rate loop
    as fitted from PX4's .ulg (PX4_SITL_LAG): x delay margin 28 ms, confirmed by simulating nrd's controller on
    nrd's point-mass model either side (+-15 %); 80 ms of unmodelled delay diverges.  With the plant matched to
    PX4's measured frequency response at the critical mode (~1.75 Hz) the margin is 20-21 ms (docs: the stated
    margin), and the matched plant reproduces the measured |H| and phase there (closed form of the lag)."""
    from nrd.bench.stability_sim import (PX4_SITL_LAG, PX4_SITL_RATE_RESPONSE, SIH_LAG, Plant, matched_rate_plant,
                                         px4_config)
    from nrd.control.stability import nominal_plant_lag

    cfg = px4_config(0.3, SIH_LAG)
    dead, tau = PX4_SITL_LAG["actuator_dead_s"], PX4_SITL_LAG["actuator_tau_s"]
    px4 = dataclasses.replace(nominal_plant_lag(cfg), dead_s=dead, tau_s=tau)
    L_star = max_extra_delay(cfg, "x", plant=px4)
    assert 0.025 < L_star < 0.031  # 28 ms
    sim_plant = Plant(dead, tau, cfg.drag_n_per_mps, cfg.mass_kg)
    for f, grows in ((0.85, False), (1.15, True)):
        res = simulate(cfg, sim_plant, cmd_delay_s=f * L_star, offset_m=(0.002, 0, 0), duration_s=6.0, diverge_m=0.05)
        assert (growth_rate_per_s(res) > 0.0) == grows, (f, growth_rate_per_s(res))
    assert spectral_radius(cfg, "x", px4, extra_delay_s=0.08) > 1.0
    matched, w = matched_rate_plant(cfg, px4)
    f_hz, mag, ph = (np.array(c) for c in zip(*PX4_SITL_RATE_RESPONSE))
    d, k, tq = matched.dead_s[2], matched.rate_gain, matched.tau_s[2]
    assert k / math.sqrt(1 + (w * tq) ** 2) == pytest.approx(np.interp(w / (2 * math.pi), f_hz, mag), rel=1e-9)
    assert math.degrees(-w * d - math.atan(w * tq)) == pytest.approx(np.interp(w / (2 * math.pi), f_hz, ph), abs=1e-6)
    assert 1.6 < w / (2 * math.pi) < 1.9
    assert 0.018 < max_extra_delay(cfg, "x", plant=matched) < 0.023  # 21 ms


# ------------------------------------------------------------------ the thrust-gain estimator (section 8)


def _tg_cfg(w, **over):
    from nrd.bench.stability_sim import PX4_SITL_LAG, px4_config

    return dataclasses.replace(px4_config(0.3, PX4_SITL_LAG), thrust_gain_radps=w, **over)


def test_thrust_gain_spectrum_has_the_estimators_closed_form_root_and_leaves_x_decoupled():
    """z: on a plant lighter than modelled (k = 1.25) the estimator's slower root w (1 - sqrt(1 - 1/k^2)) is the
    slowest mode below the integral's ~0.6 /s.  x/y: at hover b_x = b_y = 0 and k_hat = k, so the tilt gain is the
    model's: the thrust-error cases' x spectrum is the nominal one (without the estimator it is not)."""
    from nrd.bench.stability_sim import estimator_slowest_root

    for w in (0.5, 1.0):
        cfg = _tg_cfg(w)
        light = robustness_plants(cfg)[0][1]
        light = dataclasses.replace(light, mass_kg=0.8 * cfg.mass_kg)
        assert -growth_per_s(cfg, "z", light) == pytest.approx(estimator_slowest_root(w, 1.25), abs=0.02)
    on, off = _tg_cfg(1.0), _tg_cfg(0.0)
    for cfg, same in ((on, True), (off, False)):
        nom = robustness_plants(cfg)[0][1]
        ev = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(cfg, "x", nom)))
        ev_k = np.sort_complex(np.linalg.eigvals(closed_loop_matrix(cfg, "x", dataclasses.replace(nom, thrust_gain=0.85))))
        assert np.allclose(ev, ev_k, atol=1e-12) == same


def test_thrust_gain_bandwidth_limit():
    """No bandwidth in 0.5..20 rad/s makes the delay-free z loop unstable on the mass / thrust cases; with 80 ms of
    unmodelled delay rho = 1 at 5.9 rad/s (mass x1.2: 4.0); the default 1 rad/s keeps >= 115 ms of z delay margin."""
    from nrd.bench.stability_sim import thrust_gain_bandwidth_limit

    for w in (0.5, 2.0, 8.0, 20.0):
        cfg = _tg_cfg(w)
        for p in robustness_plants(cfg)[7:]:  # mass, thrust
            assert spectral_radius(cfg, "z", p[1]) < 1.0, (w, p[0])
    assert 5.5 < thrust_gain_bandwidth_limit(0.08) < 6.3
    assert 3.7 < thrust_gain_bandwidth_limit(0.08, plant_mass_factor=1.2) < 4.3
    assert max_extra_delay(_tg_cfg(1.0), "z") > 0.115


def test_thrust_gain_linear_model_follows_the_simulation():
    """Thrust x0.98, the vehicle at hover with k_hat = 1: nrd's linear z loop (X_{k+1} = F X_k from the deviation of
    the thrust sent and of k_hat) against nrd's NRPlusController on the point-mass model, tick by tick."""
    from nrd.bench.stability_sim import nominal_plant
    from nrd.control.stability import closed_loop_layout

    k = 0.98
    cfg = _tg_cfg(1.0)
    res = simulate(cfg, dataclasses.replace(nominal_plant(cfg), thrust_gain=k), duration_s=8.0)
    plant = dataclasses.replace(robustness_plants(cfg)[0][1], thrust_gain=k)
    F, lay = closed_loop_matrix(cfg, "z", plant), closed_loop_layout(cfg, "z", plant)
    X = np.zeros(lay["size"])
    d_f = cfg.mass_kg * G * (1.0 - 1.0 / k)  # thrust sent and applied: m g, the equilibrium's m g / k
    X[2] = d_f
    X[lay["sent"]: lay["sent"] + lay["n_reg"]] = d_f
    X[lay["k_hat"]] = 1.0 - k
    kh, zz = [], []
    for _ in range(len(res.t)):
        X = F @ X
        kh.append(k + X[lay["k_hat"]])
        zz.append(X[0])
    assert np.max(np.abs(np.array(kh) - res.extra["k_hat"])) < 0.01 * (1.0 - k)  # measured 0.12 %
    z = res.extra["z_err_m"]
    assert np.max(np.abs(np.array(zz) - z)) < 0.02 * np.max(np.abs(z))  # measured 0.6 %


def test_thrust_gain_removes_a_mass_error_in_simulation():
    """Mass +20 % (k = 1/1.2), hover, nrd's point-mass model: k_hat -> 1/1.2 within 5/w and the z error -> 0, the
    integral back to ~0 (without the estimator it holds the offset); with the z integral off the estimator alone
    removes the offset that otherwise stays at (T^2 / 2) g (1/k - 1) = 88 mm."""
    from nrd.bench.stability_sim import nominal_plant

    for ki_z, w in ((0.5, 1.0), (0.0, 1.0), (0.0, 0.0)):
        cfg = _tg_cfg(w, offset_ki_per_s=(0.5, 0.5, ki_z, 0.0))
        res = simulate(cfg, dataclasses.replace(nominal_plant(cfg), mass_kg=1.2 * cfg.mass_kg), duration_s=8.0)
        z, kh = res.extra["z_err_m"], res.extra["k_hat"]
        if w > 0.0:
            assert abs(kh[int(5.0 / w / 0.01)] - 1 / 1.2) < 0.005 and abs(kh[-1] - 1 / 1.2) < 5e-4
            assert abs(z[-1]) < 0.002 and abs(res.extra["integral_m"][2]) < 0.002
        else:
            assert z[-1] == pytest.approx(0.3 ** 2 / 2 * G * 0.2, rel=0.02)


# ------------------------------------------------------------------ the disturbance observer (docs section 9)


def _dob_cfg(w, T=0.3, **over):
    from nrd.bench.stability_sim import PX4_SITL_LAG, px4_config

    return dataclasses.replace(px4_config(T, PX4_SITL_LAG), disturbance_observer_radps=w, **over)


@pytest.mark.parametrize("T", [0.3, 0.6, 1.15])
def test_disturbance_observer_steady_state_is_offset_free_on_every_rung(T):
    """Constant d = 3 m/s^2 (x and z), the linear fixed point (I - F)^-1 G d against the closed form: d_hat' = 0 =>
    v = v_hat, v_hat' = 0 => the prediction's acceleration a_m + d_hat = 0, so rho = position and the flow's fixed point
    rho = z puts the vehicle on z: d_hat = d and zero error with the integral frozen (ki 0, the ladder's latch) as with
    it on (then the integral is 0).  Without the observer the frozen integral leaves the flow's d T^2 / 2."""
    from nrd.control.stability import disturbance_steady_state

    d = 3.0
    for ch in ("x", "z"):
        lin = predictor_linearisation(_dob_cfg(2.0, T), ch)
        assert lin.d_gain == pytest.approx(T * T / 2, rel=1e-6)  # RK4 is exact for a constant acceleration
        for ki in (0.5, 0.0):
            on = disturbance_steady_state(_dob_cfg(2.0, T, offset_ki_per_s=(ki, ki, ki, 0.0)), ch, d)
            off = disturbance_steady_state(_dob_cfg(0.0, T, offset_ki_per_s=(ki, ki, ki, 0.0)), ch, d)
            assert on["rho"] < 1.0 and off["rho"] < 1.0
            assert on["d_hat"] == pytest.approx(d, abs=1e-8) and abs(on["position_m"]) < 1e-8
            if ki > 0.0:
                assert abs(on["integral_m"]) < 1e-8 and abs(off["position_m"]) < 1e-8
                assert off["integral_m"] == pytest.approx(-d * T * T / 2, rel=1e-6)
            else:
                assert off["position_m"] == pytest.approx(d * T * T / 2, rel=1e-6)


def test_disturbance_observer_margin_at_2_radps():
    """docs section 9, nrd's linear model (T 0.3 s, PX4_SITL_LAG plant and model, SIH vehicle, ki 0.5): at w = 2 the x
    delay margin is the observer-free 28 ms, z 115 ms (off: 125), z's worst over the matrix with 0-80 ms 0.56 /s, the
    x cases stable without the observer stay stable (worst tau x2, 0.22 /s); rho = 1 in z with 80 ms at w = 6.35."""
    from nrd.bench.stability_sim import disturbance_bandwidth_limit, disturbance_rows

    r = disturbance_rows(2.0)
    assert 0.027 < max_extra_delay(_dob_cfg(2.0), "x") < 0.030
    assert 0.110 < r["z"]["margin_ms"] / 1000 < 0.120
    assert r["z"]["with_delay"] > 0.5 and r["x"]["worst"] > 0.2 and r["x"]["where"] == "tau x2"
    assert set(r["x_unstable_off"]) == {"dead x2", "lag x2"}
    assert 6.0 < disturbance_bandwidth_limit("z", 0.08) < 6.7
    assert 18.0 < disturbance_bandwidth_limit("x", 0.0) < 21.0


def test_disturbance_observer_removes_a_constant_disturbance_in_simulation():
    """nrd's NRPlusController (the shipped ladder 0.3 / 0.6 / 1.15 s, SIH vehicle, PX4_SITL_LAG) on nrd's point-mass
    model with a constant 3 m/s^2 in x from t = 0: without the observer the ladder's middle rung latches with the
    integral frozen at d 0.6^2 / 2 = 0.54 m (the closed form); with it at 2 rad/s the error -> 0 and d_hat -> d."""
    from nrd.bench.stability_sim import PX4_SITL_LAG, SIH_VEHICLE, nominal_plant, nr_plus_config

    base = nr_plus_config(**SIH_VEHICLE, **PX4_SITL_LAG)
    for w in (0.0, 2.0):
        cfg = dataclasses.replace(base, disturbance_observer_radps=w)
        res = simulate(cfg, nominal_plant(cfg), duration_s=8.0, disturbance_mps2=(3.0, 0.0, 0.0), diverge_m=5.0)
        x = res.extra["x_err_m"]
        assert not res.diverged
        if w > 0.0:
            assert np.max(np.abs(x[res.t > 5.0])) < 0.001 and abs(x[-1]) < 2e-4  # measured 0.5 mm at 5 s, 0.1 at 8
            assert res.extra["d_hat"][-1][0] == pytest.approx(3.0, abs=1e-3)
        else:
            assert x[-1] == pytest.approx(3.0 * 0.6 ** 2 / 2, rel=0.02)  # measured 0.540
