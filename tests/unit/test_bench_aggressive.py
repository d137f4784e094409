"""``nrd bench aggressive``: the period schedule, the feasibility stop rule against the closed form, the
vehicle-limit config, one tiny flown cell and the CLI's errors."""

import dataclasses
import json
import math

import pytest

from nrd.app.config import load_app_config
from nrd.bench import aggressive as agg
from nrd.cli import main
from nrd.core.config import ConfigError
from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories import VehicleLimits

R_M, MASS_KG = 0.8, 1.69  # circle_horizontal's radius; the x500v2_paper mass


def _limits(**kw):
    base = dict(mass_kg=MASS_KG, max_speed_mps=100.0, max_acc_mps2=1000.0, max_tilt_deg=89.0, thrust_min_n=0.0,
                thrust_max_n=1000.0, max_rate_radps=100.0)
    base.update(kw)
    return VehicleLimits(**base)


def _circle_acc(period_s):
    return R_M * (2.0 * math.pi / period_s) ** 2


# ----------------------------------------------------------------------------------------- schedule


def test_period_schedule_is_geometric_rounded_and_decreasing():
    s = agg.period_schedule(3.14, 0.8, 6)
    assert s == [round(3.14 * 0.8 ** k, 2) for k in range(6)] == [3.14, 2.51, 2.01, 1.61, 1.29, 1.03]
    assert all(a > b for a, b in zip(s, s[1:]))
    assert agg.period_schedule(6.28)[:5] == [6.28, 5.02, 4.02, 3.22, 2.57]
    assert len(agg.period_schedule(6.28)) == agg.MAX_STEPS


@pytest.mark.parametrize("args", [(-1.0,), (0.0,), (float("nan"),), (3.14, 1.0), (3.14, 0.0), (3.14, 0.8, 0)])
def test_period_schedule_rejects_bad_input(args):
    with pytest.raises(ValueError):
        agg.period_schedule(*args)


# ------------------------------------------------------------------------------ feasibility vs closed form


@pytest.mark.parametrize("period_s", [3.14, 2.51, 2.01, 1.61])
def test_horizontal_circle_peaks_match_the_closed_form(period_s):
    c = agg.feasibility_cell("circle_horizontal", period_s, _limits())
    w = 2.0 * math.pi / period_s
    a = _circle_acc(period_s)
    tilt = math.atan(a / GRAVITY_MPS2)
    assert c["peak_speed_mps"] == pytest.approx(2.0 * math.pi * R_M / period_s, rel=1e-3)
    assert c["peak_acc_mps2"] == pytest.approx(a, rel=1e-3)
    assert c["peak_tilt_deg"] == pytest.approx(math.degrees(tilt), abs=0.01)
    assert c["peak_thrust_n"] == pytest.approx(MASS_KG * math.hypot(a, GRAVITY_MPS2), rel=1e-3)
    # the thrust vector turns about the vertical at w: |w_body| >= w sin(tilt) (more while ramping in)
    assert c["peak_rate_radps"] >= w * math.sin(tilt) * (1 - 1e-3)
    assert c["feasible"] and c["violations"] == []


@pytest.mark.parametrize("tilt_deg", [45.0, 30.0])
def test_stop_rule_tilt_matches_the_closed_form(tilt_deg):
    # tilt atan(a / g) > limit  <=>  R (2 pi / P)^2 > g tan(limit)
    plan = agg.plan_trajectory("circle_horizontal", 3.14, _limits(max_tilt_deg=tilt_deg))
    sched = agg.period_schedule(3.14)
    a_max = GRAVITY_MPS2 * math.tan(math.radians(tilt_deg))
    first_bad = next(p for p in sched if _circle_acc(p) > a_max)
    assert plan["infeasible"]["period_s"] == first_bad
    assert [c["period_s"] for c in plan["feasible"]] == [p for p in sched if p > first_bad]
    assert [v["limit"] for v in plan["infeasible"]["violations"]] == ["tilt"]
    if tilt_deg == 45.0:  # P_crit = 2 pi sqrt(R / g) = 1.79 s
        assert plan["infeasible"]["period_s"] == 1.61


def test_shortest_feasible_period_matches_the_closed_form():
    # tilt-only limit 45 deg: a = g  <=>  P = 2 pi sqrt(R / g) = 1.794 s
    plan = agg.plan_trajectory("circle_horizontal", 3.14, _limits(max_tilt_deg=45.0))
    assert plan["boundary_period_s"] == pytest.approx(2.0 * math.pi * math.sqrt(R_M / GRAVITY_MPS2), abs=0.011)
    assert plan["binding_limits"] == ["tilt"]


def test_stop_rule_thrust_matches_the_closed_form():
    f_max = 20.0  # m sqrt(g^2 + a^2) > F_max
    plan = agg.plan_trajectory("circle_horizontal", 3.14, _limits(thrust_max_n=f_max))
    first_bad = next(p for p in agg.period_schedule(3.14)
                     if MASS_KG * math.hypot(_circle_acc(p), GRAVITY_MPS2) > f_max)
    assert plan["infeasible"]["period_s"] == first_bad == 2.01
    assert [v["limit"] for v in plan["infeasible"]["violations"]] == ["thrust_max"]


def test_stop_rule_ignores_speed_and_acceleration_and_names_the_rate():
    # speed / acceleration are not stop limits (a rate-mode vehicle has none of its own); the body rate is
    plan = agg.plan_trajectory("circle_horizontal", 3.14, _limits(max_speed_mps=0.1, max_acc_mps2=0.1,
                                                                 max_rate_radps=1.0))
    assert plan["infeasible"]["period_s"] == 2.51  # |w| 1.40 rad/s > 1.0 (3.14 s: 0.72)
    assert [v["limit"] for v in plan["infeasible"]["violations"]] == ["rate"]
    assert "body rate" in plan["infeasible"]["violations"][0]["text"]


def test_schedule_exhausted_means_no_infeasible_period():
    plan = agg.plan_trajectory("circle_horizontal", 3.14, _limits(max_rate_radps=20.0), steps=2)
    assert plan["infeasible"] is None and len(plan["feasible"]) == 2


# --------------------------------------------------------------------------------------------- config


def test_vehicle_limit_config_is_valid_and_has_the_vehicle_limits():
    base = load_app_config(None)
    px4 = agg.px4_limits(None)  # PX4 defaults: 220 / 220 / 200 deg/s, 45 deg
    cfg = agg.vehicle_limit_config(base, px4, transient_s=1.0)
    assert cfg.controller.rate_limit_radps == pytest.approx((3.84, 3.84, 3.49), abs=5e-3)
    assert cfg.controller.rate_limit_radps[0] == pytest.approx(math.radians(220.0))
    assert cfg.controller.tilt_limit_deg == 45.0
    model = cfg.thrust_model()
    assert (cfg.controller.thrust_min_n, cfg.controller.thrust_max_n) == (model.min_force_n, model.max_force_n)
    assert cfg.controller.thrust_max_n == pytest.approx(54.04, abs=0.01)
    assert cfg.guard.max_command_rate_radps >= max(cfg.controller.rate_limit_radps)
    assert cfg.vehicle.max_rate_radps == pytest.approx(3.84, abs=5e-3) and cfg.vehicle.max_tilt_deg == 45.0
    assert cfg.mission.transient_s == 1.0
    guard = cfg.make_guard()  # the guard bounds commands by the new limits
    assert guard.rate_limits_radps == cfg.controller.rate_limit_radps
    assert guard.thrust_range_n == (model.min_force_n, model.max_force_n)
    # the limits' feasibility check is the stop rule's
    lim = cfg.vehicle_limits()
    assert lim.max_rate_radps == cfg.vehicle.max_rate_radps and lim.thrust_max_n == model.max_force_n
    assert base.controller.rate_limit_radps == (0.8, 0.8, 0.8)  # a copy: the loaded config is untouched


def test_vehicle_limit_config_is_revalidated():
    # rates beyond what the guard config allows (<= 20 rad/s) are refused by the config, not silently applied
    px4 = dataclasses.replace(agg.px4_limits(None), rollrate_max_degps=1000.0)
    with pytest.raises((ConfigError, ValueError)):
        agg.vehicle_limit_config(load_app_config(None), px4)


def test_quick_settings_are_two_by_two_by_three():
    s = agg.make_settings(quick=True)
    assert [t.traj for t in s.trajectories] == list(agg.QUICK_TRAJECTORIES)
    assert s.max_periods == 2 and s.controllers == ("nr", "nr-plus", "px4-ff")
    full = agg.make_settings()
    assert [t.traj for t in full.trajectories] == ["circle_vertical", "circle_horizontal", "lemniscate_horizontal",
                                                   "lemniscate_vertical_short", "lemniscate_vertical_tall"]
    assert full.max_periods is None and full.duration_s == 20.0


# ------------------------------------------------------------------------------------- one tiny cell


def test_return_phase_check_flags_a_return_into_the_ground(tmp_path):
    p = tmp_path / "ticks.csv"
    rows = ["t_s,phase,pz,vz,rz", "1.0,track,-1.2,0.5,-1.2", "2.0,return,-0.5,1.5,0.2", "2.1,return,-0.01,1.8,0.47",
            "2.2,return,0.004,0.0,0.3", "3.0,land,0.0,0.0,nan"]
    p.write_text("\n".join(rows) + "\n")
    r = agg.return_phase_check(p)
    assert r == {"ref_below_ground_m": 0.47, "min_height_m": -0.004, "max_descent_mps": 1.8, "hit_ground": True}
    row = agg._outcome({"outcome": "completed", "return_phase": r})
    assert row.startswith("completed (after tracking") and "0.47 m below the ground" in row
    p.write_text("t_s,phase,pz,vz,rz\n2.0,return,-1.0,0.2,-1.0\n")
    assert agg.return_phase_check(p)["hit_ground"] is False


def test_one_tiny_cell_produces_the_table_row(tmp_path):
    settings = agg.make_settings(trajectories=["circle_horizontal"], controllers=["nr"], duration_s=3.0,
                                 transient_s=1.0, max_periods=1)
    res = agg.run_aggressive_bench(settings, tmp_path / "out", workers=1)
    plan = res["trajectories"][0]
    assert [c["period_s"] for c in plan["cells"]] == [3.14]
    assert plan["infeasible"]["period_s"] == 1.61  # at the vehicle's 3.84 rad/s and 45 deg
    run = plan["cells"][0]["runs"]["nr"]
    assert run["outcome"] == "completed", run
    assert 0.0 < run["rmse_m"] <= run["max_error_m"] < 1.0
    assert run["return_phase"]["hit_ground"] is False and run["return_phase"]["min_height_m"] > 0.5
    table = agg.render_table(res)
    row = next(line for line in table.splitlines() if line.startswith("| horizontal circle | 3.14 |"))
    assert "| nr |" in row and f"{run['rmse_m']:.3f}" in row and row.endswith("| completed |")
    assert "1.61" in agg.render_notes(res)
    out = tmp_path / "out"
    assert json.loads((out / "results.json").read_text())["flights"] == 1
    for name in agg.PLOTS:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = agg.render_docs(res, tmp_path / "docs" / "aggressive.md", out)
    assert "rmse_vs_speed.png" in doc and "| horizontal circle | 3.14 |" in doc


# ------------------------------------------------------------------------------------------------ CLI


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--ratio", "-0.5"], "strictly between 0 and 1"),
        (["--ratio", "abc"], "is not a number"),
        (["--duration", "-1"], "must be a positive finite number"),
        (["--duration", "fast"], "is not a number"),
        (["--transient", "-2"], "non-negative"),
        (["--workers", "0"], "positive whole number"),
        (["--max-periods", "x"], "is not a whole number"),
    ],
)
def test_bad_option_is_one_clear_error(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "aggressive", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--traj", "no_such"], "unknown aggressive-bench trajectory"),
        (["--controllers", "nope"], "unknown controller"),
        (["--quick", "--write-docs"], "--write-docs needs the full run"),
        (["--duration", "2", "--transient", "3"], "must be shorter than the tracking duration"),
    ],
)
def test_bad_value_is_one_clear_error(argv, needle, capsys, tmp_path):
    assert main(["bench", "aggressive", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err and err.startswith("nrd: error:")
