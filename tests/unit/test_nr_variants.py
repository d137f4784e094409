"""NR variants beyond the paper (nrd.control.nr_plus and its parts), against independent derivations."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from nrd.control.actuator_lag import ActuatorModel, LagParams, foh_lag_step, step_response
from nrd.control.linear_predictor import LinearPredictor, linear_model
from nrd.control.model import point_mass_dynamics
from nrd.control.nonlinear_predictor import NonlinearPredictor
from nrd.control.nr_flow import NRConfig, NRController
from nrd.control.nr_plus import Measurement, NRPlusController, limit_profile, propagate_state
from nrd.control.profile_predictor import ProfileLinearPredictor, ProfileNonlinearPredictor, horizon_steps
from nrd.control.reference_inputs import ReferenceInputs, linear_flat_inputs
from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories import make_trajectory
from nrd.trajectories.flatness import flat_inputs

M = 1.69
X0 = [0.1, -0.2, -1.3, 0.3, 0.2, -0.1, 0.05, -0.08, 0.3]
U0 = [17.0, 0.2, -0.3, 0.1]
BASE = NRConfig(mass_kg=M, thrust_max_n=27.0)


def _profile(n, seed=3):
    rng = np.random.default_rng(seed)
    base = rng.normal(0.0, [0.5, 0.1, 0.1, 0.1], size=(n, 4)).tolist()
    gain = rng.uniform(0.2, 1.0, size=(n, 4)).tolist()
    return base, gain


# ------------------------------------------------------------------ predictors


@pytest.mark.parametrize("kind", ["linear", "nonlinear"])
def test_held_input_profile_reduces_to_the_paper_predictor(kind):
    paper = LinearPredictor(M, 0.8) if kind == "linear" else NonlinearPredictor(M, 0.8, 0.05)
    cls = ProfileLinearPredictor if kind == "linear" else ProfileNonlinearPredictor
    q = cls(M, [0.8] * 4, 0.05)
    n = len(q.grid_s)
    rho, J = q.predict_with_jacobian(X0, U0, [(0.0,) * 4] * n, [(1.0,) * 4] * n)
    assert np.allclose(rho, paper.predict(X0, U0), atol=1e-12)
    assert np.allclose(J, paper.jacobian(X0, U0), atol=1e-12)


def test_nonlinear_profile_jacobian_is_exact_against_central_differences():
    q = ProfileNonlinearPredictor(M, [0.8] * 4, 0.1)
    base, gain = _profile(len(q.grid_s))
    _, J = q.predict_with_jacobian(X0, U0, base, gain)
    for c in range(4):
        h = 1e-5 * max(1.0, abs(U0[c]))
        up, dn = list(U0), list(U0)
        up[c] += h
        dn[c] -= h
        fd = (np.array(q.predict_with_jacobian(X0, up, base, gain)[0]) -
              np.array(q.predict_with_jacobian(X0, dn, base, gain)[0])) / (2 * h)
        assert np.allclose(np.array(J)[:, c], fd, rtol=1e-6, atol=1e-9)


def test_nonlinear_profile_prediction_matches_an_independent_integration():
    """RK4 on the grid vs solve_ivp (DOP853) of the model under the same (piecewise-quadratic) input."""
    q = ProfileNonlinearPredictor(M, [0.8] * 4, 0.05)
    grid = np.array(q.grid_s)
    w = 2.0
    uprof = np.column_stack([U0[0] + 0.8 * np.sin(w * grid), U0[1] + 0.2 * np.sin(w * grid),
                             U0[2] + 0.2 * np.cos(w * grid), U0[3] + 0.1 * grid])
    base = (uprof - np.array(U0)).tolist()
    rho, _ = q.predict_with_jacobian(X0, U0, base, [(1.0,) * 4] * len(grid))

    def u_of(s):
        return [U0[0] + 0.8 * math.sin(w * s), U0[1] + 0.2 * math.sin(w * s), U0[2] + 0.2 * math.cos(w * s),
                U0[3] + 0.1 * s]

    sol = solve_ivp(lambda s, x: point_mass_dynamics(x, u_of(s), M), (0.0, 0.8), X0, method="DOP853",
                    rtol=1e-12, atol=1e-12)
    xf = sol.y[:, -1]
    # RK4 sees the input at its stage times: the global error is O(h^4)
    assert np.allclose(rho, [xf[0], xf[1], xf[2], xf[8]], atol=2e-6)


def test_linear_profile_prediction_matches_the_convolution_integral():
    q = ProfileLinearPredictor(M, [0.8] * 4, 0.05)
    grid = np.array(q.grid_s)
    A, B, c = linear_model(M)
    w = 3.0
    prof = lambda s: np.array([0.5 * math.sin(w * s), 0.1 * math.cos(w * s), -0.1 * math.sin(w * s), 0.05 * s])
    base = np.array([prof(s) for s in grid]).tolist()
    rho, J = q.predict_with_jacobian(X0, U0, base, [(1.0,) * 4] * len(grid))
    sol = solve_ivp(lambda s, x: A @ x + B @ (np.array(U0) + prof(s)) + c, (0.0, 0.8), X0, method="DOP853",
                    rtol=1e-12, atol=1e-12)
    xf = sol.y[:, -1]
    assert np.allclose(rho, [xf[0], xf[1], xf[2], xf[8]], atol=5e-6)  # Simpson, O(h^4)


def test_channel_horizons_give_each_output_at_its_own_horizon():
    q = ProfileNonlinearPredictor(M, [0.8, 0.8, 0.4, 0.6], 0.05)
    n = len(q.grid_s)
    rho, J = q.predict_with_jacobian(X0, U0, [(0.0,) * 4] * n, [(1.0,) * 4] * n)
    for i, T in enumerate((0.8, 0.8, 0.4, 0.6)):
        ref = NonlinearPredictor(M, T, 0.05)
        assert rho[i] == pytest.approx(ref.predict(X0, U0)[i], abs=1e-12)
        assert np.allclose(J[i], ref.jacobian(X0, U0)[i], atol=1e-12)
    with pytest.raises(ValueError, match="channel z .* whole number of rk4_step_s"):
        horizon_steps([0.8, 0.8, 0.43, 0.8], 0.05)


# ------------------------------------------------------------------ actuator model


def test_foh_lag_step_is_the_exact_solution_for_a_linear_input():
    sol = solve_ivp(lambda s, w: (0.2 + (1.1 - 0.2) * s / 0.05 - w) / 0.03, (0.0, 0.05), [0.7], rtol=1e-12,
                    atol=1e-12)
    assert foh_lag_step(0.7, 0.2, 1.1, 0.05, 0.03) == pytest.approx(sol.y[0, -1], abs=1e-10)


def test_actuator_model_matches_a_fine_simulation_of_delayed_commands():
    lag = LagParams((0.004, 0.038, 0.038, 0.1), (0.0125, 0.051, 0.051, 0.1))
    act = ActuatorModel(lag, (16.0, 0.0, 0.0, 0.0))
    act.reset((16.0, 0.0, 0.0, 0.0), 0.0)
    cmds = [(0.01 * k, (16.0 + math.sin(k), 0.3 * math.cos(k), -0.2, 0.1 * k)) for k in range(1, 30)]
    for t, c in cmds:
        act.command(t, c)
    # independent: 10 us Euler of w' = (c(t - d) - w)/tau
    h = 1e-5
    w = np.array([16.0, 0.0, 0.0, 0.0])
    d, tau = np.array(lag.dead_s), np.array(lag.tau_s)
    out = {}
    for k in range(int(0.35 / h)):
        t = k * h
        c = np.array([16.0, 0.0, 0.0, 0.0])
        for tc, cv in cmds:
            c = np.where(tc + d <= t, np.array(cv), c)
        w = w + h * (c - w) / tau
        for tq in (0.1, 0.2, 0.3):
            if abs(t + h - tq) < h / 2:
                out[tq] = w.copy()
    for tq in (0.1, 0.2, 0.3):
        assert np.allclose(act.applied(tq), out[tq], atol=3e-3)  # Euler's own error


def test_history_response_is_the_free_response_after_the_dead_time():
    lag = LagParams((0.0, 0.04, 0.04, 0.04), (0.02, 0.05, 0.05, 0.05))
    act = ActuatorModel(lag, (10.0, 0.0, 0.0, 0.0))
    act.reset((10.0, 0.5, 0.0, 0.0), 0.0)
    act.command(0.0, (10.0, 0.5, 0.0, 0.0))
    hist = act.history_response(0.0, [0.0, 0.02, 0.04, 0.1])
    # roll: a held 0.5 until d = 0.04, then (no new command) the free decay 0.5 exp(-(s - d)/tau)
    assert [h[1] for h in hist] == pytest.approx([0.5, 0.5, 0.5, 0.5 * math.exp(-0.06 / 0.05)])
    assert step_response(0.1, 0.04, 0.05) == pytest.approx(1 - math.exp(-0.06 / 0.05))
    assert step_response(0.0, 0.0, 0.0) == 1.0 and step_response(0.01, 0.02, 0.0) == 0.0


# ------------------------------------------------------------------ closed loops on the model itself


def _linear_plant_loop(cfg, traj, dt, dur=8.0, paper=False):
    """The linear model as the plant, commands held for dt (exact ZOH by expm); max error after 2 s."""
    A, B, c = linear_model(M)
    Mv = np.zeros((14, 14))
    Mv[:9, :9], Mv[:9, 9:13], Mv[:9, 13] = A, B, c
    E = expm(Mv * dt)
    Phi, Gam, gam = E[:9, :9], E[:9, 9:13], E[:9, 13]
    s0 = traj.sample(0.0)
    u0 = linear_flat_inputs(s0.acc_ned_mps2[None], s0.jerk_ned_mps3[None], [s0.yaw_rate_radps], M)[0]
    x = np.array([*s0.pos_ned_m, *s0.vel_ned_mps, s0.acc_ned_mps2[1] / GRAVITY_MPS2,
                  -s0.acc_ned_mps2[0] / GRAVITY_MPS2, s0.yaw_rad])
    ri = ReferenceInputs(traj, M, "linear", grid_s=dt / 4)
    ctl = NRController(cfg) if paper else NRPlusController(cfg)
    ctl.reset(u0) if paper else ctl.reset(u0, 0.0)
    worst = 0.0
    for k in range(int(dur / dt)):
        t = k * dt
        if paper:
            step = ctl.step(x.tolist(), traj.sample(t + cfg.horizon_s).output, dt)
        else:
            step = ctl.step(Measurement(x.tolist(), t, t), ri, dt)
        x = Phi @ x + Gam @ np.array(step.u) + gam
        if t > 2.0:
            worst = max(worst, float(np.linalg.norm(x[:3] - traj.sample(t + dt).pos_ned_m)))
    return worst


def test_feed_forward_tracks_any_smooth_reference_on_the_linear_model():
    """Input profile on the linear model: the error is only the commands' zero-order hold (first order in dt)."""
    cfg = dataclasses.replace(BASE, input_profile=True, rate_limit_radps=(5.0, 5.0, 5.0))
    traj = make_trajectory("lemniscate_vertical_tall", period_s=3.14, ramp_s=0.0)
    e10 = _linear_plant_loop(cfg, traj, 0.01)
    e05 = _linear_plant_loop(cfg, traj, 0.005)
    paper = _linear_plant_loop(dataclasses.replace(BASE, rate_limit_radps=(5.0, 5.0, 5.0)), traj, 0.01, paper=True)
    # measured: 14.6 mm at 10 ms, 7.4 mm at 5 ms (first order in dt: Euler's one-tick lead of the command)
    assert e10 < 0.02 and e05 < 0.55 * e10  # -> 0 with dt
    assert paper > 20 * e10  # the paper's zero-order-hold prediction floor: 0.43 m on this reference


def test_on_the_reference_the_prediction_error_is_zero_and_u_follows_u_ref():
    traj = make_trajectory("circle_horizontal", period_s=3.14)
    cfg = dataclasses.replace(BASE, predictor="nonlinear", input_profile=True)
    ctl = NRPlusController(cfg)
    ri = ReferenceInputs(traj, M, "nonlinear", grid_s=0.001)
    t = 6.0
    s = traj.sample(t)
    fi = flat_inputs(s, M)
    x = [*s.pos_ned_m, *s.vel_ned_mps, fi.roll_rad, fi.pitch_rad, fi.yaw_rad]
    ctl.reset(ri.at1(t), t)
    step = ctl.step(Measurement(x, t, t), ri, 0.01)
    assert max(abs(e) for e in step.error) < 5e-5
    assert np.allclose(step.u, ri.at1(t + 0.01), atol=1e-3)


def _hover_loop(cfg, mass_true, dur=30.0, dt=0.01):
    """Nonlinear point-mass plant with the wrong mass, hover reference: final |p - r|."""
    traj = make_trajectory("hover")
    ri = ReferenceInputs(traj, cfg.mass_kg, cfg.predictor)
    s0 = traj.sample(0.0)
    x = [*s0.pos_ned_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    ctl = NRPlusController(cfg)
    ctl.reset(None, 0.0)
    for k in range(int(dur / dt)):
        step = ctl.step(Measurement(x, k * dt, k * dt), ri, dt)
        x = propagate_state(x, step.u, dt, mass_true, max_step_s=dt)
    return float(np.linalg.norm(np.array(x[:3]) - s0.pos_ned_m)), ctl


def test_offset_rejection_removes_the_steady_offset_of_a_mass_error():
    T = 0.8
    plain = dataclasses.replace(BASE, predictor="nonlinear", latency_compensation=True)  # a variant, no integral
    off_plain, _ = _hover_loop(plain, 1.1 * M)
    # closed form (controller-core test): NR zeroes the predicted error, offset = (T^2/2) g (m_true/m - 1)
    assert off_plain == pytest.approx(0.5 * T * T * GRAVITY_MPS2 * 0.1, rel=0.05)
    with_i = dataclasses.replace(plain, offset_ki_per_s=(0.5, 0.5, 0.5, 0.0))
    off_i, ctl = _hover_loop(with_i, 1.1 * M)
    assert off_i < 1e-3
    assert abs(ctl.z[2]) == pytest.approx(off_plain, rel=0.1)  # the integral holds the shift the model lacks


def test_offset_rejection_costs_nothing_on_an_exact_model():
    cfg = dataclasses.replace(BASE, predictor="nonlinear", offset_ki_per_s=(0.5, 0.5, 0.5, 0.5))
    off, ctl = _hover_loop(cfg, M, dur=5.0)
    assert off < 1e-9 and max(abs(z) for z in ctl.z) < 1e-9


def test_integral_is_frozen_while_the_barrier_acts_and_stays_bounded():
    cfg = dataclasses.replace(BASE, predictor="nonlinear", offset_ki_per_s=(5.0, 5.0, 5.0, 0.0), offset_limit_m=0.2,
                              thrust_max_n=17.0)  # just above m g: a 10 % heavier vehicle cannot hold height
    _, ctl = _hover_loop(cfg, 1.1 * M, dur=10.0)
    assert all(abs(z) <= 0.2 + 1e-12 for z in ctl.z)
    assert ctl.u[0] <= 17.0 + 1e-12


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4),
       st.lists(st.lists(st.floats(-20.0, 20.0), min_size=4, max_size=4), min_size=1, max_size=12),
       st.sampled_from(["clip", "scale"]))
def test_limited_profiles_stay_in_the_box(u_off, delta, mode):
    lo, hi = (0.5, -0.8, -0.8, -0.8), (27.0, 0.8, 0.8, 0.8)
    u = [min(max(10.0 + 5 * u_off[0], lo[0]), hi[0])] + [min(max(0.25 * v, -0.8), 0.8) for v in u_off[1:]]
    out = limit_profile(u, delta, lo, hi, mode)
    for row in out:
        for ui, d, l, h in zip(u, row, lo, hi):
            assert l - 1e-9 <= ui + d <= h + 1e-9
    if mode == "scale":  # one factor per channel: the shape is kept
        for i in range(4):
            ks = {round(o[i] / d[i], 9) for o, d in zip(out, delta) if abs(d[i]) > 1e-6}
            assert len(ks) <= 1


def test_propagate_state_matches_an_independent_integration():
    sol = solve_ivp(lambda s, x: point_mass_dynamics(x, U0, M), (0.0, 0.03), X0, rtol=1e-12, atol=1e-12)
    assert np.allclose(propagate_state(X0, U0, 0.03, M), sol.y[:, -1], atol=1e-9)


def test_propagate_state_with_a_varying_input_matches_an_independent_integration():
    """u(s) as a function of the elapsed time: RK4 at 25 ms steps against solve_ivp at 1e-12."""
    def u_of(s):
        return (U0[0] + 3.0 * s, U0[1] + 2.0 * math.sin(20.0 * s), U0[2] - 4.0 * s, U0[3] + 0.5 * s * s)

    sol = solve_ivp(lambda s, x: point_mass_dynamics(x, u_of(s), M), (0.0, 0.1), X0, rtol=1e-12, atol=1e-12)
    got = propagate_state(X0, u_of, 0.1, M, max_step_s=0.025)
    assert np.allclose(got, sol.y[:, -1], atol=2e-6)
    held = propagate_state(X0, u_of(0.05), 0.1, M)  # the midpoint input held: visibly worse
    assert np.max(np.abs(np.asarray(held) - sol.y[:, -1])) > 20 * np.max(np.abs(np.asarray(got) - sol.y[:, -1]))


def test_applied_at_recalls_the_input_the_model_passed_through():
    """Before the model's time, w(t) from the states it passed through (exact at them, linear between)."""
    lag = LagParams((0.004, 0.038, 0.038, 0.1), (0.0125, 0.051, 0.051, 0.1))
    act = ActuatorModel(lag, (16.0, 0.0, 0.0, 0.0))
    act.reset((16.0, 0.0, 0.0, 0.0), 0.0)
    ref = ActuatorModel(lag, (16.0, 0.0, 0.0, 0.0))  # an independent copy that is only ever asked forward
    ref.reset((16.0, 0.0, 0.0, 0.0), 0.0)
    exact = {}
    for k in range(1, 40):
        t = 0.01 * k
        c = (16.0 + math.sin(k), 0.3 * math.cos(k), -0.2, 0.1 * k)
        for a in (act, ref):
            a.applied(t)
            a.command(t, c)
        exact[t] = ref.applied(t)
    for t, w in exact.items():  # every tick is within the 64 states kept
        assert np.allclose(act.applied_at(t), w, atol=1e-12)
    # between two ticks: interpolated between the states at them, not extrapolated
    w_mid = np.array(act.applied_at(0.255))
    lo, hi = np.array(exact[0.25]), np.array(exact[0.26])
    assert np.all(w_mid >= np.minimum(lo, hi) - 1e-9) and np.all(w_mid <= np.maximum(lo, hi) + 1e-9)
    assert act.applied_at(0.39 + 0.02) == act.peek(0.39 + 0.02)  # ahead of the model: the recorded commands
    assert act.applied_at(-1.0) == (16.0, 0.0, 0.0, 0.0)  # before every state: the oldest


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["tick", "ask", "ask_again", "ask_next", "tau"]), st.floats(-0.05, 0.05)),
                min_size=1, max_size=60))
def test_applied_at_kept_answer_is_always_the_fresh_one(ops):
    """applied_at's kept answer (asked again at the same time) equals what a model that keeps nothing answers, after
    any sequence of ticks (applied + command), questions about the past and ahead (the next tick's time among them:
    applied() then takes the kept answer), and time-constant changes; every tick's state bit for bit a model's that
    is never asked."""
    lag = LagParams((0.004, 0.038, 0.038, 0.1), (0.0125, 0.051, 0.051, 0.1))
    act = ActuatorModel(lag, (16.0, 0.0, 0.0, 0.0))
    act.reset((16.0, 0.0, 0.0, 0.0), 0.0)
    never_asked = ActuatorModel(lag, (16.0, 0.0, 0.0, 0.0))
    never_asked.reset((16.0, 0.0, 0.0, 0.0), 0.0)
    t, t_ask = 0.0, 0.0
    for k, (op, v) in enumerate(ops):
        if op == "tick":
            t = round(t + 0.01, 10)
            for a in (act, never_asked):
                a.applied(t)
                a.command(t, (16.0 + 10.0 * v, v, -v, 0.1 * k))
            assert act.applied(t) == never_asked.applied(t)
        elif op == "tau":
            tau = (0.0125, 0.051 * (1.0 + 10.0 * abs(v)), 0.051, 0.1)
            act.set_params(LagParams(lag.dead_s, tau))
            never_asked.set_params(LagParams(lag.dead_s, tau))
        else:
            if op == "ask":
                t_ask = t + v
            elif op == "ask_next":
                t_ask = round(t + 0.01, 10)
            kept = act.applied_at(t_ask)
            act._at = None
            assert kept == act.applied_at(t_ask)


def test_latency_compensation_keeps_nr_plus_stable_on_a_slow_link(tmp_path):
    """95 ms round trip (47.5 ms each way): holding one input over the pose's age diverged (geofence);
    integrating the inputs actually applied keeps the short horizon stable."""
    import yaml

    from nrd.app.config import load_app_config
    from nrd.bench.paper import bench_config
    from nrd.app.runner import run_sim

    slow = tmp_path / "slow_link.yaml"
    slow.write_text(yaml.safe_dump({"name": "slow_link", "link": {"uplink": {"latency_s": 0.0475},
                                                                 "downlink": {"latency_s": 0.0475}}}))
    s = run_sim(bench_config(load_app_config(None), 3.0), make_trajectory("circle_horizontal", period_s=3.14),
                "nr-plus", vehicle="x500v2_paper", scenario=f"realistic,{slow}", duration_s=8.0, seed=1,
                run_root=str(tmp_path))
    assert s["outcome"] == "completed", s.get("abort_reason")
    assert s["rmse_m"] < 0.06  # 0.3 x nr; nr-plus (T 0.6 s) at 47.5 ms: 0.040 m (T 0.3 s: 0.006 m at 7.5 ms); nr at 7.5 ms: 0.197 m


def test_lag_aware_prediction_removes_the_lag_error_on_a_lagged_plant():
    """FOPDT actuator in the plant: the lag-aware variant tracks far better than without the model."""
    traj = make_trajectory("lemniscate_vertical_tall", period_s=6.28)
    lag = dict(actuator_dead_s=(0.004, 0.038, 0.038, 0.038), actuator_tau_s=(0.0125, 0.051, 0.051, 0.051))
    cfg = dataclasses.replace(BASE, predictor="nonlinear", rk4_step_s=0.1, input_profile=True, **lag)
    errs = {}
    for on in (False, True):
        c = dataclasses.replace(cfg, lag_compensation=on)
        ctl = NRPlusController(c)
        ri = ReferenceInputs(traj, M, "nonlinear")
        plant = ActuatorModel(LagParams(lag["actuator_dead_s"], lag["actuator_tau_s"]), ri.at1(0.0))
        s0 = traj.sample(0.0)
        x = [*s0.pos_ned_m, *s0.vel_ned_mps, 0.0, 0.0, 0.0]
        ctl.reset(ri.at1(0.0), 0.0)
        plant.reset(ri.at1(0.0), 0.0)
        sq = []
        dt = 0.01
        for k in range(800):
            t = k * dt
            step = ctl.step(Measurement(x, t, t), ri, dt)
            plant.command(t, step.u)
            for j in range(5):  # 2 ms sub-steps with the plant's applied input
                x = propagate_state(x, plant.applied(t + (j + 0.5) * dt / 5), dt / 5, M)
            if t > 3.0:
                sq.append(float(np.sum((np.array(x[:3]) - traj.sample(t + dt).pos_ned_m) ** 2)))
        errs[on] = math.sqrt(sum(sq) / len(sq))
    assert errs[True] < 0.25 * errs[False]


# ------------------------------------------------------------------ configuration


def test_the_paper_controller_has_no_variants_and_uses_the_paper_code():
    from nrd.app.config import load_app_config
    from nrd.control.nr_flow import NRController as PaperFlow
    from nrd.control.nr_plus import NRPlusController as PlusFlow
    from nrd.controllers.registry import make_controller

    cfg = load_app_config(None)
    assert NRConfig().variants == () and cfg.controller.variants == ()
    nr = make_controller("nr", cfg)
    assert type(nr.controller) is PaperFlow and nr.name == "nr"
    assert type(make_controller("nr-variants", cfg).controller) is PaperFlow  # nothing switched on: the paper's code
    on = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, input_profile=True))
    assert type(make_controller("nr-variants", on).controller) is PlusFlow
    assert type(make_controller("nr-plus", cfg).controller) is PlusFlow


def test_nr_plus_config_section_is_validated(tmp_path):
    from nrd.app.config import load_app_config
    from nrd.core.config import ConfigError

    base = (load_app_config("sim").__class__)  # noqa: F841 - the loader is what is tested
    src = open("configs/sim.yaml", encoding="utf-8").read()
    bad = tmp_path / "bad.yaml"
    bad.write_text(src.replace("  input_profile: true", "  input_profil: true"), encoding="utf-8")
    with pytest.raises(ConfigError, match="nr_plus.input_profil"):
        load_app_config(str(bad))
    bad.write_text(src.replace("  offset_ki_per_s: [0.5, 0.5, 0.5, 0.0]", "  offset_ki_per_s: [0.5, 0.5, 50, 0.0]"),
                   encoding="utf-8")
    with pytest.raises(ConfigError, match=r"nr_plus.offset_ki_per_s\[2\]"):
        load_app_config(str(bad))
    bad.write_text(src.replace("  horizons_s: [0.0, 0.0, 0.0, 0.0]  # per-channel horizons [x, y, z, yaw]; 0 = horizon_s", "  horizons_s: [0.0, 0.0, 0.5, 0.0]"),
                   encoding="utf-8")
    with pytest.raises(ConfigError, match="whole number of rk4_step_s"):
        load_app_config(str(bad))


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 30.0), st.sampled_from(["linear", "nonlinear"]),
       st.sampled_from(["circle_horizontal", "lemniscate_vertical_tall", "helix", "hover"]))
def test_reference_input_rows_agree_between_the_scalar_and_the_batch_paths(t, model, name):
    traj = make_trajectory(name)
    ri = ReferenceInputs(traj, M, model, drag_n_per_mps=(0.25, 0.25, 0.1))
    batch = ri._inputs_of(np.array([t, t + 0.01, t + 0.02, t + 0.03, t + 0.04]))
    scalar = np.array([ri._row(t + 0.01 * k) for k in range(5)])
    assert np.allclose(batch, scalar, atol=1e-9)


def test_reference_inputs_match_flatness_at_any_time_after_the_table_crept_ahead():
    traj = make_trajectory("circle_horizontal", period_s=3.14)
    ri = ReferenceInputs(traj, M, "nonlinear")
    for k in range(300):  # one call a tick, as the controller does
        ri.at([0.01 * k + s for s in (0.0, 0.15, 0.3, 0.42)])
    t = 2.9537
    fi = flat_inputs(traj.sample(t), M)
    assert np.allclose(ri.at1(t), [fi.thrust_n, *fi.rates_frd_radps], atol=2e-4)  # linear interpolation on 10 ms
