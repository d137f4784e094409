"""nr-plus through the daemon (lockstep against sitl_mock), its feasibility handling, timing and bench helpers."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from nrd.app.config import NR_PLUS_DEFAULTS, load_app_config
from nrd.bench.variants import BEGIN, END, VARIANTS, _jobs, evaluate_targets, existing_block, splice_block
from nrd.control.disturbance import DisturbanceObserver
from nrd.core.frames import GRAVITY_MPS2
from nrd.flight.preflight import preflight
from nrd.app.runner import run_sim
from nrd.controllers.nr_plus import NRPlusController
from nrd.core.thrust_models import make_thrust_model
from nrd.link.timesync import TimeSync, one_way_latency_s, pose_time_s
from nrd.trajectories import make_trajectory

CFG = load_app_config(None)


def test_nr_plus_flies_a_mission_well_inside_the_paper_controller(tmp_path):
    traj = make_trajectory("circle_horizontal", period_s=3.14)
    cfg = dataclasses.replace(CFG, mission=dataclasses.replace(CFG.mission, transient_s=3.0))
    nr = run_sim(cfg, traj, "nr", duration_s=8.0, scenario="realistic", seed=1, run_root=tmp_path)
    plus = run_sim(cfg, traj, "nr-plus", duration_s=8.0, scenario="realistic", seed=1, run_root=tmp_path)
    assert plus["outcome"] == "completed" and plus["landed"] and plus["disarmed"]
    assert plus["controller"] == "nr-plus" and "input_profile" in plus["controller_variants"]
    assert plus["rmse_m"] < 0.3 * nr["rmse_m"]  # measured 0.01 vs 0.2 m
    assert plus["max_abs_rate_rad_s"] <= 0.8 + 1e-9  # the barrier box holds
    assert plus["controller_horizon_s"] == pytest.approx(NR_PLUS_DEFAULTS["horizon_s"])


def test_a_rate_infeasible_reference_is_flown_with_the_fallback_horizon_and_said_before_take_off():
    traj = make_trajectory("lemniscate_vertical_tall", period_s=3.14)  # needs 3.1 rad/s against 0.8
    cfg = dataclasses.replace(CFG, vehicle=dataclasses.replace(CFG.vehicle, max_acc_mps2=9.81, max_rate_radps=3.84))
    warnings = preflight(cfg, traj, 20.0)
    assert any("fallback horizon 0.8 s" in w and "scales its reference input profile" in w for w in warnings)
    sp = NRPlusController(cfg.nr_plus.apply(cfg.controller), make_thrust_model("x500v2_paper"))
    sp.prepare(SimpleNamespace(traj=traj))
    assert sp.horizon_s == 0.8 and sp.controller.horizons_s == pytest.approx((0.8,) * 4)
    notes = sp.drain_notes()
    assert len(notes) == 1 and "3.12 rad/s" in notes[0] and "\n" not in notes[0]
    assert sp.drain_notes() == [] and sp.describe()["controller_notes"] == notes  # said once, kept for the summary
    ok = NRPlusController(cfg.nr_plus.apply(cfg.controller), make_thrust_model("x500v2_paper"))
    ok.prepare(SimpleNamespace(traj=make_trajectory("lemniscate")))
    assert ok.horizon_s == pytest.approx(NR_PLUS_DEFAULTS["horizon_s"]) and ok.drain_notes() == []


def test_the_feasibility_check_runs_once_before_the_first_tick_never_inside_one(tmp_path, monkeypatch):
    """``prepare(traj)`` (nrd.controllers.base): the daemon has nr-plus check the whole trajectory against its
    barrier box when it is built, outside the loop (in the first take-off tick it held the loop 30-40 ms)."""
    import inspect

    import nrd.control.nr_plus as library

    calls = []
    real = library.barrier_box_report

    def spy(config, traj):
        calls.append([f.function for f in inspect.stack()[1:12]])
        return real(config, traj)

    monkeypatch.setattr(library, "barrier_box_report", spy)
    plus = run_sim(CFG, make_trajectory("circle_horizontal", period_s=3.14), "nr-plus", duration_s=1.0,
                   scenario=None, seed=1, run_root=tmp_path)
    assert plus["outcome"] == "completed"
    assert len(calls) == 1, calls
    assert "prepare" in calls[0] and "__init__" in calls[0] and "_tick" not in calls[0], calls[0]


def test_disturbance_observer_converges_to_a_constant_disturbance():
    """Plant v' = a_m + d with d constant: the estimate error decays as (1 + w t) e^{-w t} (double pole)."""
    m, w, dt = 1.5, 3.0, 0.01
    obs = DisturbanceObserver(w, m, drag_n_per_mps=(0.3, 0.3, 0.0))
    d = np.array([0.4, -0.2, 0.9])
    v = np.zeros(3)
    thrust = m * GRAVITY_MPS2 * 0.95
    for _ in range(int(4.0 / dt)):
        a = np.array(obs.model_acceleration(v, 0.02, -0.03, 0.1, thrust)) + d
        obs.update(v, 0.02, -0.03, 0.1, thrust, dt)
        v = v + dt * a
    t = 4.0
    assert np.allclose(obs.d_hat, d, atol=np.abs(d).max() * 2 * (1 + w * t) * math.exp(-w * t))
    from nrd.control.model import point_mass_dynamics

    x = [0.0, 0.0, -1.0, 0.3, -0.2, 0.1, 0.2, -0.3, 1.1]
    drag = np.array([0.3, 0.3, 0.0]) / m * np.array(x[3:6])
    assert np.allclose(obs.model_acceleration(x[3:6], x[6], x[7], x[8], thrust),
                       point_mass_dynamics(x, (thrust, 0, 0, 0), m)[3:6] - drag, atol=1e-12)
    zero = DisturbanceObserver(w, m)
    for _ in range(100):
        zero.update((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, m * GRAVITY_MPS2, dt)
    assert max(abs(x) for x in zero.d_hat) < 1e-12  # an exact model: nothing to estimate


def test_pose_time_uses_timesync_when_converged_else_half_the_round_trip():
    ts = TimeSync()
    pose = SimpleNamespace(t_recv=10.0, t_sample_s=1000.0)
    assert pose_time_s(pose, None, 0.004) == pytest.approx(9.996)
    assert one_way_latency_s(ts, 0.002) == 0.002  # no reply yet
    # replies with a 15 ms round trip: too slow for the offset (PX4's 10 ms rule), still a latency estimate
    for k in range(5):
        ts.add_sample(tc1_ns=int((1000.0 + k) * 1e9), ts1_ns=int((5.0 + k) * 1e9), now_ns=int((5.015 + k) * 1e9))
    assert not ts.converged and ts.link_rtt_s == pytest.approx(0.015)
    assert pose_time_s(pose, ts) == pytest.approx(10.0 - 0.0075)
    fast = TimeSync()
    for k in range(10):  # remote = local + 995 s, 4 ms round trips
        ts1 = 5.0 + k
        fast.add_sample(tc1_ns=int((ts1 + 0.002 + 995.0) * 1e9), ts1_ns=int(ts1 * 1e9), now_ns=int((ts1 + 0.004) * 1e9))
    assert fast.converged
    assert pose_time_s(SimpleNamespace(t_recv=6.0, t_sample_s=1000.99), fast) == pytest.approx(5.99, abs=1e-6)


def test_bench_variants_plan_and_targets():
    jobs = _jobs(True, None, 1, "/tmp/x")
    keys = {j["key"] for j in jobs}
    assert len(keys) == len(jobs)
    assert {f"side|circle_horizontal_3.14|{v}" for v in VARIANTS} <= keys
    assert "robust|mass+10|hover|nr-plus" in keys and "robust|realistic|lemniscate_vertical_tall|nr" not in keys
    runs = {f"side|circle_horizontal_3.14|{c}": {"rmse_m": v, "outcome": "completed"}
            for c, v in (("nr-plus", 0.04), ("nr", 0.2), ("px4-ff", 0.45))}
    runs["robust|mass+10|hover|nr-plus"] = {"rmse_m": 0.01, "outcome": "completed", "offset_m": 0.003}
    res = {"rows": [{"key": "circle_horizontal_3.14", "paper_nr_m": 0.168}], "runs": runs}
    t = evaluate_targets(res)
    assert t["five_rows"][0]["holds"] == {"le_0.3_nr": True, "le_0.5_paper_nr": True, "below_px4_ff": True}
    assert t["hover_offset"] == [{"condition": "mass+10", "offset_m": 0.003, "below_2cm": True}]


def test_the_variants_block_survives_a_regenerated_document():
    doc = "# Benchmarks\n\ntable\n"
    once = splice_block(doc, "## Variants\nA")
    assert once.count(BEGIN) == 1 and existing_block(once) == "## Variants\nA"
    twice = splice_block(once, "## Variants\nB")
    assert twice.count(BEGIN) == 1 and twice.count(END) == 1 and existing_block(twice) == "## Variants\nB"
    assert twice.startswith("# Benchmarks\n\ntable")


def test_fopdt_fit_recovers_a_known_response_and_the_sih_rate_loop_matches_the_recording():
    from nrd.bench.identify import fit_fopdt, identify_vehicle

    t = np.arange(0.0, 1.5, 0.002)
    edges = [(0.2, 0.5), (0.7, 0.0)]
    y = np.zeros_like(t)
    for te, dv in ((0.2, 0.5), (0.7, -0.5)):
        y += 1.05 * dv * (1 - np.exp(-np.clip(t - te - 0.031, 0, None) / 0.047))
    f = fit_fopdt(t, y, edges)
    assert (f["dead_s"], f["tau_s"]) == pytest.approx((0.031, 0.047), abs=1e-9) and f["gain"] == pytest.approx(1.05)
    sih = identify_vehicle("sih_quadx")
    p = sih["channels"]["p"]
    # the recording (gyro-filtered ATTITUDE rate): 38-39 ms + 51 ms; the true rate leads the filtered one
    assert 0.028 <= p["dead_s"] <= 0.040 and 0.042 <= p["tau_s"] <= 0.060
    assert sih["channels"]["thrust"]["tau_s"] == pytest.approx(0.05, abs=0.003)  # SIH motor time constant 50 ms


def test_the_horizon_sweep_flies_both_controllers_and_tables_every_horizon():
    from nrd.app.config import load_app_config
    from nrd.bench.variants import HORIZONS, render_markdown, variant_config

    cfg = load_app_config(None)
    name, c = variant_config(cfg, "nr T 0.5 s")
    assert name == "nr" and c.controller.horizon_s == 0.5 and c.nr_plus == cfg.nr_plus
    name, c = variant_config(cfg, "nr-plus T 0.4 s")
    assert name == "nr-plus" and c.nr_plus.horizon_s == 0.4 and c.controller == cfg.controller
    keys = {j["key"] for j in _jobs(True, None, 1, "/tmp/x")}
    assert {f"side|lemniscate_vertical_tall_6.28|{h}" for h in HORIZONS} <= keys
    runs = {f"side|circle_horizontal_3.14|{k}": {"rmse_m": 0.1, "outcome": "completed"}
            for k in list(HORIZONS) + ["nr", "+horizon", "nr-plus", "T 0.8 s"]}
    res = {"command": "x", "vehicle": "v", "seed": 1, "duration_s": 20, "transient_s": 5, "workers": 1, "wall_s": 1,
           "nr_plus": {"horizon_s": 0.3}, "paper_horizon_s": 0.8, "runs": runs,
           "rows": [{"key": "circle_horizontal_3.14", "label": "horizontal circle", "period_s": 3.14,
                     "paper_nr_m": 0.168}],
           "targets": {"five_rows": [], "fast_rows": [], "hover_offset": [], "inside_limits": None}}
    md = render_markdown(res)
    header = next(line for line in md.splitlines() if line.startswith("| trajectory") and "T 0.4 s" in line)
    assert header.count("`nr` T") == 5 and header.count("`nr-plus` T") == 5
    assert header.index("`nr` T 0.3 s") < header.index("`nr` T 0.8 s") < header.index("`nr-plus` T 0.3 s")
