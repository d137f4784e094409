"""``nrd bench robustness`` (issue #11): its scenario features against independent derivations, its bad inputs,
and the --quick plan's machinery on two cells (fast); the whole --quick matrix is the slow test."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from nrd.core.config import ConfigError, from_mapping
from sitl_mock.scenarios import Scenario, load_scenarios
from sitl_mock.sim import SitlMock

VEHICLE = "x500v2_paper"


def _mock(sections: dict, **kw) -> SitlMock:
    return SitlMock(VEHICLE, from_mapping(Scenario, sections, source="test"), seed=3, **kw)


def _in_air(sections: dict) -> SitlMock:
    """Disarmed in the air at 20 m: motors off, the body falls freely (with its drag)."""
    return _mock(sections, start_pos_ned_m=(0.0, 0.0, -20.0))


# --- push: a force impulse on the true body --------------------------------------------------------------------


@pytest.mark.parametrize("duration_s", [0.0, 0.1])
@pytest.mark.parametrize("mass_scale", [1.0, 1.2])
def test_push_changes_the_true_velocity_by_impulse_over_true_mass(duration_s, mass_scale):
    j = (1.5, -0.8, 0.0)  # N s
    ev = {"t_s": 0.5, "kind": "push", "impulse_ns": list(j), "duration_s": duration_s}
    base = {"vehicle": {"mass_scale": mass_scale}}
    pushed, ref = _in_air({**base, "events": [ev]}), _in_air(base)
    t_after = 0.5 + duration_s + 0.002
    pushed.advance(t_after)
    ref.advance(t_after)
    m_true = 1.69 * mass_scale  # configs/vehicles/x500v2_paper.yaml mass_kg, times the scenario's mismatch
    dv = np.subtract(pushed.state.vel_ned_mps, ref.state.vel_ned_mps)
    want = np.array(j) / m_true
    # the linear drag (0.248 N/(m/s)) bleeds off at most c/m * duration of the difference while the push acts
    tol = 1e-9 + 0.248 / m_true * (duration_s + 0.004) * np.abs(want)
    assert np.all(np.abs(dv - want) <= tol + 1e-12), (dv, want)
    assert np.linalg.norm(want) > 0.5


def test_push_given_as_dv_is_the_same_impulse():
    ev = {"t_s": 0.3, "kind": "push", "dv_mps": [0.0, 1.0, 0.0], "duration_s": 0.0}
    pushed, ref = _in_air({"events": [ev]}), _in_air({})
    pushed.advance(0.31)
    ref.advance(0.31)
    dv = np.subtract(pushed.state.vel_ned_mps, ref.state.vel_ned_mps)
    assert dv[1] == pytest.approx(1.0, rel=0.01) and abs(dv[0]) < 1e-9 and abs(dv[2]) < 1e-9


def test_physics_external_force_is_momentum():
    from sitl_mock.physics import initial_state, step
    from sitl_mock.vehicle import load_vehicle
    import dataclasses

    model = dataclasses.replace(load_vehicle(VEHICLE), drag_linear_n_per_mps=(0.0, 0.0, 0.0))
    s0 = initial_state(model, (0.0, 0.0, -5.0))
    f = (2.0, 0.0, -1.0)
    a = step(s0, (0.0,) * 4, (0.0,) * 3, 0.05, model, ext_force_ned_n=f)
    b = step(s0, (0.0,) * 4, (0.0,) * 3, 0.05, model)
    np.testing.assert_allclose(np.subtract(a.vel_ned_mps, b.vel_ned_mps), np.array(f) * 0.05 / model.mass_kg,
                               atol=1e-12)


# --- pose jump: the reported position steps by exactly the offset ------------------------------------------------


def test_pose_jump_shifts_the_reported_pose_by_exactly_the_offset():
    offset = (0.1, -0.03, 0.02)
    noisy = {"estimator": {"pos_noise_std_m": [0.002] * 3, "delay_s": 0.005}}
    jumped = _mock({**noisy, "events": [{"t_s": 0.5, "kind": "pose_jump", "offset_ned_m": list(offset)}]})
    ref = _mock(noisy)
    for t in (0.4, 0.7, 1.2):
        jumped.advance(t)
        ref.advance(t)
        d = np.subtract(jumped.estimate.pos_ned_m, ref.estimate.pos_ned_m)
        np.testing.assert_allclose(d, offset if t > 0.5 else (0.0, 0.0, 0.0), atol=1e-12)
        assert jumped.state.pos_ned_m == ref.state.pos_ned_m  # the truth does not move


# --- plant knobs ---------------------------------------------------------------------------------------------------


def test_motor_tau_and_drag_scale_change_the_true_vehicle_only():
    m = _mock({"vehicle": {"motor_tau_scale": 2.0, "drag_scale": 3.0}})
    n = m.nominal_model
    assert m.model.motor_tau_up_s == pytest.approx(2 * n.motor_tau_up_s)
    assert m.model.motor_tau_down_s == pytest.approx(2 * n.motor_tau_down_s)
    np.testing.assert_allclose(m.model.drag_linear_n_per_mps, 3 * np.array(n.drag_linear_n_per_mps))


def test_actuator_dead_time_and_lag_are_exact_per_channel():
    from sitl_mock.px4.control_chain import ControlChain
    from sitl_mock.px4.params import Px4Params
    from sitl_mock.vehicle import load_vehicle

    dt = 0.002
    dead, lag = (0.0, 0.01, 0.0, 0.1), (0.02, 0.0, 0.0, 0.0)
    chain = ControlChain(load_vehicle(VEHICLE), Px4Params(), dt, dead_s=dead, lag_s=lag)
    out = []
    for k in range(200):
        x = 1.0 if k >= 10 else 0.0  # a unit step on every channel at tick 10
        rates, thrust = chain._actuator_mismatch((x, x, x), x)
        out.append((thrust, *rates))
    out = np.array(out)
    k = np.arange(200)
    np.testing.assert_array_equal(out[:, 1], (k >= 15).astype(float))   # roll: 10 ms = 5 ticks later
    np.testing.assert_array_equal(out[:, 2], (k >= 10).astype(float))   # pitch: untouched
    np.testing.assert_array_equal(out[:, 3], (k >= 60).astype(float))   # yaw: 100 ms = 50 ticks
    want = np.where(k >= 10, 1.0 - np.exp(-(k - 9) * dt / 0.02), 0.0)   # thrust: exact first-order lag
    np.testing.assert_allclose(out[:, 0], want, atol=1e-12)


# --- un-ramped trajectory and the reference step ----------------------------------------------------------------------


def test_unramped_reference_velocity_at_t_track_is_the_analytic_one():
    from nrd.flight.mission import MissionReference, MissionTimes
    from nrd.trajectories import make_trajectory

    times = MissionTimes()
    ramped = MissionReference(make_trajectory("circle_horizontal"), 1.0, (0.0, 0.0, 0.0), 0.0, times)
    un = MissionReference(make_trajectory("circle_horizontal", ramp_s=0.0), 1.0, (0.0, 0.0, 0.0), 0.0, times)
    w = 2 * math.pi / 3.14
    # (0.8 cos wt, 0.8 sin wt, -1.25): v(0) = (0, 0.8 w, 0), a(0) = (-0.8 w^2, 0, 0)
    s = un.sample(un.t_track)
    np.testing.assert_allclose(s.vel_ned_mps, (0.0, 0.8 * w, 0.0), atol=1e-12)
    np.testing.assert_allclose(s.acc_ned_mps2, (-0.8 * w * w, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(un.sample(un.t_track - 1e-3).vel_ned_mps, 0.0, atol=1e-12)  # settle: at rest
    np.testing.assert_allclose(ramped.sample(ramped.t_track).vel_ned_mps, 0.0, atol=1e-12)


def test_step_trajectory_and_cell_inputs():
    from nrd.bench.robustness import CELLS, StepTrajectory, cell_scenario, cell_trajectory
    from nrd.trajectories import make_trajectory

    inner = make_trajectory("hover")
    st = StepTrajectory(inner, 4.0, after_ned_m=(0.5, 0.0, 0.0))
    np.testing.assert_allclose(st.sample(3.99).pos_ned_m, (0.0, 0.0, -1.25))
    np.testing.assert_allclose(st.sample(4.0).pos_ned_m, (0.5, 0.0, -1.25))
    np.testing.assert_allclose(st.derivative_stack(4.0)[0, :3], (0.5, 0.0, -1.25))
    # the daemon's tracking error reads output_at (trajectories.base): the stepped reference, not the inner's
    from nrd.trajectories.base import output_at

    np.testing.assert_allclose(output_at(st, 3.99), (0.0, 0.0, -1.25, 0.0))
    np.testing.assert_allclose(output_at(st, 4.0), (0.5, 0.0, -1.25, 0.0))
    np.testing.assert_allclose(output_at(cell_trajectory(CELLS["offset_start"]), 0.0)[:3],
                               np.asarray(output_at(make_trajectory("circle_horizontal"), 0.0)[:3]) + (0.5, 0.0, 0.0))
    off = cell_trajectory(CELLS["offset_start"])
    base = make_trajectory("circle_horizontal")
    np.testing.assert_allclose(off.sample(0.0).pos_ned_m - base.sample(0.0).pos_ned_m, (0.5, 0.0, 0.0))
    np.testing.assert_allclose(off.sample(0.01).pos_ned_m, base.sample(0.01).pos_ned_m)
    assert cell_trajectory(CELLS["unramped"]).ramp_s == 0.0
    sc = cell_scenario(CELLS["kick2_circle"], 4.0)
    assert sc["events"] == [{"t_s": 18.0, "kind": "push", "dv_mps": [2.0, 0.0, 0.0], "duration_s": 0.1}]
    for key in CELLS:  # every cell's scenario is a valid one
        from_mapping(Scenario, cell_scenario(CELLS[key]), source=key)


# --- bad inputs: ConfigError with file, key and allowed range ---------------------------------------------------------


@pytest.mark.parametrize("yaml_text, key, allowed", [
    ("events: [{t_s: 1, kind: push, impulse_ns: [25, 0, 0]}]", "events[0].impulse_ns[0]", "-20 and <= 20 N s"),
    ("events: [{t_s: 1, kind: push, dv_mps: [0, 6, 0]}]", "events[0].dv_mps[1]", "-5 and <= 5 m/s"),
    ("events: [{t_s: 1, kind: push}]", "events[0].impulse_ns", "-20..20 N s"),
    ("events: [{t_s: 1, kind: push, dv_mps: [1, 0, 0], impulse_ns: [1, 0, 0]}]", "events[0].impulse_ns", "exactly one"),
    ("events: [{t_s: 1, kind: push, dv_mps: [1, 0, 0], duration_s: 3}]", "events[0].duration_s", "0..2 s"),
    ("events: [{t_s: 1, kind: pose_jump}]", "events[0].offset_ned_m", "-5..5 m"),
    ("events: [{t_s: 1, kind: pose_jump, offset_ned_m: [0, 0, 9]}]", "events[0].offset_ned_m[2]", "<= 5 m"),
    ("vehicle: {motor_tau_scale: 20}", "vehicle.motor_tau_scale", ">= 0.1 and <= 10"),
    ("vehicle: {drag_scale: -1}", "vehicle.drag_scale", ">= 0 and <= 10"),
    ("vehicle: {actuator_dead_s: [0, 0.6, 0, 0]}", "vehicle.actuator_dead_s[1]", "<= 0.5 s"),
    ("vehicle: {actuator_lag_s: [0, 0, 0]}", "vehicle.actuator_lag_s", "4"),
])
def test_bad_robustness_keys_name_file_key_and_range(tmp_path, yaml_text, key, allowed):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml_text + "\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        load_scenarios(str(p))
    msg = str(exc.value)
    assert str(p) in msg and key in msg and allowed in msg, msg


# --- the --quick plan's machinery on two cells ---------------------------------------------------------------------------


def test_quick_machinery_two_cells(tmp_path):
    from nrd.bench.robustness import EXPECTED, QUICK_CELLS, render_markdown, run_robustness

    assert {"kick1_hover", "unramped"} <= set(QUICK_CELLS)
    res = run_robustness(quick=True, cells=["kick1_hover", "unramped"], controllers=("nr",), out_dir=tmp_path / "o")
    assert set(res["runs"]) == {"kick1_hover|nr", "unramped|nr"}
    for r in res["runs"].values():
        assert r["outcome"] in ("completed", "aborted", "error")
        assert r["passed"] == (r["outcome"] == "completed" and r["landed"] and r["disarmed"])
    kick = res["runs"]["kick1_hover|nr"]
    assert kick["passed"], kick
    assert kick["disturbance_after_track_s"] == pytest.approx(2.0, abs=0.05)
    assert kick["max_err_m"] > 0.1  # the push shows
    on_disk = json.loads((tmp_path / "o" / "results.json").read_text())
    assert on_disk["runs"].keys() == res["runs"].keys()
    md = (tmp_path / "o" / "robustness.md").read_text()
    assert EXPECTED in md and "push 1 m/s N (hover)" in md and "un-ramped" in md
    assert render_markdown(res) + "\n" == md


@pytest.mark.slow
def test_quick_matrix_reports_every_flight(tmp_path):
    from nrd.bench.robustness import CONTROLLERS, QUICK_CELLS, run_robustness

    res = run_robustness(quick=True, out_dir=tmp_path / "o", workers=2)
    assert list(res["runs"]) == [f"{k}|{c}" for k in QUICK_CELLS for c in CONTROLLERS]  # table order, any worker
    for r in res["runs"].values():
        assert r["outcome"] != "error", r
        assert r["outcome"] == "completed" or r["abort_reason"], r  # an abort says why
    for c in CONTROLLERS:
        assert all(res["runs"][f"{k}|{c}"]["passed"] for k in QUICK_CELLS), c


def test_push_physics_room_and_stop():
    from nrd.app.config import load_app_config
    from nrd.bench.robustness import CELLS, push_physics
    from nrd.control.stopping import min_stop_distance_m

    cfg = load_app_config(None)
    assert push_physics(CELLS["nominal_hover"], cfg) is None
    hover = push_physics(CELLS["kick2_hover"], cfg)
    # at rest at (0, 0, -1.25) pushed North at 2 m/s: 3 m to the fence's North wall (configs/sim.yaml)
    assert hover["speed_after_mps"] == pytest.approx(2.0) and hover["room_to_fence_m"] == pytest.approx(3.0)
    assert hover["min_stop_nr_box_m"] == pytest.approx(min_stop_distance_m(2.0, 0.8, 1.69, 27.0), abs=1e-3)
    assert hover["min_stop_px4_rates_m"] < hover["min_stop_nr_box_m"]
    circle, room = push_physics(CELLS["kick2_circle"], cfg), push_physics(CELLS["kick2_circle_room"], cfg)
    assert circle["speed_after_mps"] > 3.0  # the push lands on the vehicle already moving North
    # the ray leaves through the North wall: room = (x_fence - x) |v| / v_N, with the reference's state at the push
    from nrd.trajectories import make_trajectory

    ref = make_trajectory("circle_horizontal", period_s=3.14).sample(4.0)
    v = np.asarray(ref.vel_ned_mps) + (2.0, 0.0, 0.0)
    for pp, wall in ((circle, 3.0), (room, 6.0)):
        assert pp["room_to_fence_m"] == pytest.approx((wall - ref.pos_ned_m[0]) * np.linalg.norm(v) / v[0], abs=2e-3)
