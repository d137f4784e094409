"""nrd bench loop / sim / sweep: pure helpers on synthetic numbers, quick CLI paths, clear errors.

Timing numbers are never asserted (they depend on the machine); the tests check
the statistics, the held/missed rules, the scenario files the sweep writes and
the documented JSON keys.
"""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from nrd.bench.loop import LOOP_TARGETS, check_targets, tick_stats
from nrd.bench.sim import OTHER, categorize, profile_breakdown, rtf_target
from nrd.bench.sweep import FACTORS, factor_defaults, plan_settings, render_table, scenario_overrides, write_scenario
from nrd.cli import main
from nrd.records.ticks_schema import LOG_COLUMNS

REPO = Path(__file__).resolve().parents[2]


# --- held / missed on synthetic numbers -------------------------------------------------------


def _row(rate, jitter_p99, latency_p99):
    return {"rate_hz": rate, "jitter_ms": {"median": 0.1, "p99": jitter_p99, "max": 9.0},
            "latency_ms": None if latency_p99 is None else {"median": 0.5, "p99": latency_p99, "max": 9.0}}


def test_loop_targets_are_the_issues():
    assert set(LOOP_TARGETS) == {(100.0, "jitter_ms", "p99", 1.0), (100.0, "latency_ms", "p99", 2.0)}


@pytest.mark.parametrize("jitter,latency,expect", [
    (0.9, 1.9, (True, True)),
    (1.0, 2.0, (True, True)),         # at the limit holds (<=)
    (1.1, 8.4, (False, False)),       # today's numbers: both missed
    (0.5, 8.4, (True, False)),
    (0.5, None, (True, None)),        # no latency sample: not measured
])
def test_loop_held_missed(jitter, latency, expect):
    res = check_targets([_row(250.0, 0.01, 0.01), _row(100.0, jitter, latency)])
    got = {t["metric"]: t["held"] for t in res}
    assert (got["jitter_ms"], got["latency_ms"]) == expect
    jt = next(t for t in res if t["metric"] == "jitter_ms")
    assert jt["measured"] == jitter and jt["limit"] == 1.0 and jt["rate_hz"] == 100.0


def test_issue_17_targets_follow_the_controller_the_schedule_and_the_load():
    from nrd.bench.loop import targets_for

    base = set(targets_for("nr"))
    assert (100.0, "ratios", "overhead_ratio", 10.0) in base and (100.0, "latency_ms", "p99", 2.0) in base
    assert (100.0, "ratios", "tick_p99_us", 1000.0) in set(targets_for("nr-plus"))
    assert (100.0, "ratios", "tick_p99_us", 1000.0) not in base
    pose = set(targets_for("nr", schedule="pose"))
    assert (100.0, "latency_ms", "p99", 1.0) in pose and (100.0, "latency_ms", "p99", 2.0) not in pose
    assert (100.0, "latency_ms", "p99", 2.0) in set(targets_for("nr", schedule="pose", stressed=True))


def test_tick_ratios_subtract_the_controller_and_divide_by_the_linear_step():
    from nrd.bench.loop import tick_ratios

    row = {"compute_us": {"median": 300.0}, "stages_us": {"controller": {"median": 100.0},
                                                          "tick": {"p99": 900.0}}}
    q = tick_ratios(row, 8.0)
    assert q["overhead_us"] == 200.0 and q["overhead_ratio"] == 25.0 and q["tick_p99_us"] == 900.0
    assert tick_ratios(row, None)["overhead_ratio"] is None
    assert tick_ratios({"compute_us": None, "stages_us": None}, 8.0)["overhead_us"] is None


def test_loop_targets_not_measured_without_100_hz():
    res = check_targets([_row(250.0, 0.1, 0.1), _row(500.0, 0.1, 0.1)])
    assert all(t["held"] is None and t["measured"] is None for t in res)


@pytest.mark.parametrize("rtf,held", [(30.0, True), (25.0, True), (24.99, False), (12.8, False), (None, None)])
def test_rtf_held_missed(rtf, held):
    t = rtf_target(rtf)
    assert t["held"] is held and t["limit"] == 25.0 and t["measured"] == rtf


# --- statistics from ticks.csv ---------------------------------------------------------------------


def _write_ticks(path, rows, poses=None):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(LOG_COLUMNS)
        for i, (phase, jitter, compute, latency) in enumerate(rows):
            vals = {c: "nan" for c in LOG_COLUMNS}
            vals.update(phase=phase, mode="OFFBOARD", guard="", jitter_ms=jitter, compute_us=compute,
                        latency_ms=latency)
            vals.update(zip(("px", "py", "pz", "vx", "vy", "vz"), poses[i] if poses else (float(i),) * 6))
            w.writerow([vals[c] for c in LOG_COLUMNS])


def test_tick_stats_streaming_rows_only(tmp_path):
    # 101 streaming rows with jitter 0..100 ms: median 50, max 100, p99 (linear) at rank 99 -> 99.
    # Rows outside the streaming phases carry huge values that must not count; NaN latencies are skipped.
    streaming = ["stream", "offboard", "arm", "takeoff", "settle", "track", "return", "hold"]
    rows = [(streaming[i % len(streaming)], float(i), 10.0 * i, "nan" if i % 2 else float(i)) for i in range(101)]
    rows += [("wait_link", 1e6, 1e6, 1e6), ("land", 1e6, 1e6, 1e6), ("done", 1e6, 1e6, 1e6)]
    p = tmp_path / "ticks.csv"
    _write_ticks(p, rows)
    s = tick_stats(p)
    assert s["ticks"] == 101
    assert s["jitter_ms"] == {"median": 50.0, "p99": 99.0, "max": 100.0, "n": 101}
    assert s["compute_us"]["max"] == 1000.0 and s["compute_us"]["median"] == 500.0
    even = np.arange(0, 101, 2, dtype=float)  # latencies kept: the even ticks
    assert s["latency_ms"]["n"] == even.size == 51
    assert s["latency_ms"]["median"] == 50.0 and s["latency_ms"]["max"] == 100.0
    assert s["latency_ms"]["p99"] == pytest.approx(98.0 + 0.5 * 2.0)  # rank 0.99 * 50 = 49.5 between 98 and 100


def test_fresh_latency_counts_the_first_use_of_each_pose(tmp_path):
    # a 500 Hz loop with a pose every 10 ms: five ticks per pose, ages 0.5, 2.5, 4.5, 6.5, 8.5 ms;
    # only the first tick of each pose is a fresh use (0.5 ms)
    rows, poses = [], []
    for k in range(40):
        pose = (0.01 * (k // 5),) * 6
        rows.append(("track", 0.0, 100.0, 0.5 + 2.0 * (k % 5)))
        poses.append(pose)
    p = tmp_path / "ticks.csv"
    _write_ticks(p, rows, poses)
    s = tick_stats(p)
    assert s["latency_ms"]["n"] == 40 and s["latency_ms"]["median"] == 4.5 and s["latency_ms"]["max"] == 8.5
    assert s["fresh_latency_ms"] == {"median": 0.5, "p99": 0.5, "max": 0.5, "n": 8}


def test_tick_stats_no_samples(tmp_path):
    p = tmp_path / "ticks.csv"
    _write_ticks(p, [("wait_link", 1.0, 1.0, 1.0)])
    s = tick_stats(p)
    assert s["ticks"] == 0 and s["jitter_ms"] is None and s["latency_ms"] is None


# --- profile categories ------------------------------------------------------------------------------


@pytest.mark.parametrize("filename,needle", [
    ("/srv/checkout/sitl_mock/physics.py", "sitl_mock physics"),
    ("/srv/checkout/sitl_mock/px4/allocation.py", "sitl_mock PX4 controllers"),
    ("/srv/checkout/sitl_mock/estimator.py", "sitl_mock other"),
    ("/x/site-packages/pymavlink/dialects/v20/common.py", "MAVLink codec"),
    ("nrd/link/codec.py", "MAVLink codec"),
    ("nrd/link/session.py", "nrd link"),
    ("nrd/daemon.py", "nrd daemon"),
    ("nrd/records/flightlog.py", "nrd daemon"),
    ("nrd/control/nr_flow.py", "controller core"),
    ("nrd/core/frames.py", "shared math"),
    ("/x/site-packages/numpy/core/fromnumeric.py", "numpy"),
    ("/usr/lib/python3.11/asyncio/events.py", OTHER),
    ("~", OTHER),
])
def test_categorize(filename, needle):
    assert needle in categorize(filename)


def test_profile_breakdown_shares_sum_to_one():
    import cProfile
    import pstats

    pr = cProfile.Profile()
    pr.enable()
    sum(math.sqrt(i) for i in range(20000))
    pr.disable()
    b = profile_breakdown(pstats.Stats(pr))
    assert sum(c["share"] for c in b["categories"]) == pytest.approx(1.0, abs=1e-3)
    assert b["total_s"] >= max(c["seconds"] for c in b["categories"])


# --- sweep: scenario files, defaults, plan, table ---------------------------------------------------------


@pytest.mark.parametrize("factor,value,check", [
    ("latency_ms", 20.0, lambda s: (s.link.uplink.latency_s, s.link.downlink.latency_s) == (0.02, 0.02)),
    ("latency_ms", 0.0, lambda s: (s.link.uplink.latency_s, s.link.downlink.latency_s) == (0.0, 0.0)),
    ("pose_noise_mm", 5.0, lambda s: s.estimator.pos_noise_std_m == (0.005, 0.005, 0.005)),
    ("mass_error_pct", -10.0, lambda s: s.vehicle.mass_scale == pytest.approx(0.9, abs=1e-12)),
    ("mass_error_pct", 10.0, lambda s: s.vehicle.mass_scale == pytest.approx(1.1, abs=1e-12)),
    ("thrust_scale", 1.1, lambda s: s.vehicle.thrust_scale == 1.1),
])
def test_scenario_file_loads_with_intended_values(tmp_path, factor, value, check):
    from sitl_mock.scenarios import load_scenarios

    path = write_scenario(tmp_path, "s1", scenario_overrides(factor, value))
    assert yaml.safe_load(path.read_text())["name"] == "s1"
    alone = load_scenarios(str(path))
    assert check(alone)
    composed = load_scenarios(f"realistic,{path}")
    assert check(composed)
    # everything else stays the realistic scenario's (configs/scenarios/realistic.yaml)
    assert composed.link.uplink.jitter_s == 0.0015 and composed.wind.mean_ned_mps == (0.5, 0.0, 0.0)
    if factor != "pose_noise_mm":
        assert composed.estimator.pos_noise_std_m == (0.002, 0.002, 0.002)
    if factor != "latency_ms":
        assert composed.link.downlink.latency_s == 0.0075


def test_controller_factor_is_not_a_scenario():
    with pytest.raises(ValueError, match="not a scenario factor"):
        scenario_overrides("alpha", 30.0)


def test_factor_defaults_match_the_shipped_files():
    from nrd.app.config import load_app_config
    from sitl_mock.scenarios import load_scenarios

    sim = yaml.safe_load((REPO / "configs" / "sim.yaml").read_text())
    real = yaml.safe_load((REPO / "configs" / "scenarios" / "realistic.yaml").read_text())
    d = factor_defaults(load_app_config(None), load_scenarios("realistic"))
    assert d["alpha"] == sim["controller"]["alpha"][0] and d["T_s"] == sim["controller"]["horizon_s"]
    assert d["latency_ms"] == pytest.approx(1000 * real["link"]["uplink"]["latency_s"])
    assert d["pose_noise_mm"] == pytest.approx(1000 * real["estimator"]["pos_noise_std_m"][0])
    assert d["mass_error_pct"] == 0.0 and d["thrust_scale"] == 1.0


def test_plan_runs_each_distinct_setting_once():
    defaults = {"alpha": 30.0, "T_s": 0.8, "latency_ms": 7.5, "pose_noise_mm": 2.0, "mass_error_pct": 0.0,
                "thrust_scale": 1.0}
    runs, rows = plan_settings(FACTORS, defaults)
    # rows: 4 alphas + 3 T + 4 latencies + 4 noises + 3 masses + 3 thrusts
    assert len(rows) == 21
    # runs: the defaults once, plus every value that is not its factor's default (7.5 ms is not swept)
    assert runs[0] == (None, None) and len(runs) == 1 + 3 + 2 + 4 + 3 + 2 + 2
    assert [r for r in rows if r[2]] == [("alpha", 30.0, True), ("T_s", 0.8, True), ("pose_noise_mm", 2.0, True),
                                         ("mass_error_pct", 0.0, True), ("thrust_scale", 1.0, True)]
    assert len(set(runs)) == len(runs)


def test_table_marks_aborts_and_defaults():
    ok = {"rmse_m": 0.2, "max_abs_rate_rad_s": 0.55, "cbf_active_fraction": 0.0, "outcome": "completed",
          "abort_reason": None, "status": "ok"}
    bad = {"rmse_m": None, "max_abs_rate_rad_s": 0.8, "cbf_active_fraction": 0.3, "outcome": "aborted",
           "abort_reason": "tracking error 3.2 m", "status": "aborted: tracking error 3.2 m"}
    result = {"quick": False, "base_scenario": "realistic", "seed": 1, "duration_s": 20.0,
              "guard_max_tracking_error_m": 3.0, "rate_limit_radps": [0.8] * 3, "runs": 3, "workers": 2,
              "wall_s": 1.0, "trajectories": [{"name": "circle_horizontal", "period_s": 3.14}],
              "factors": [{"name": "latency_ms", "label": "link latency, one way", "unit": "ms", "default": 7.5,
                           "values": [0.0, 40.0]}],
              "rows": [{"factor": None, "value": None, "default": True, "results": {"circle_horizontal": ok}},
                       {"factor": "latency_ms", "value": 0.0, "default": False, "results": {"circle_horizontal": ok}},
                       {"factor": "latency_ms", "value": 40.0, "default": False,
                        "results": {"circle_horizontal": bad}}]}
    text = render_table(result)
    table = [ln for ln in text.splitlines() if ln.startswith("| ")]
    assert len(table) == 1 + 3  # header + rows
    assert "| link latency, one way | 40 ms | - | 0.800 | **aborted: tracking error 3.2 m** |" in text
    assert "| defaults | - | 0.200 | 0.550 | ok |" in text


# --- CLI: quick paths and clear errors -----------------------------------------------------------------------


@pytest.mark.parametrize("argv,needle", [
    (["bench", "loop", "--rate", "5"], "outside the loop's allowed range 10..500 Hz"),
    (["bench", "loop", "--rate", "abc"], "is not a number"),
    (["bench", "loop", "--duration", "-2"], "-2 s is out of range; allowed: 0.1..3600 s"),
    (["bench", "sim", "--repeat", "0"], "positive whole number"),
    (["bench", "sim", "--duration", "nan"], "nan s is out of range; allowed: 0.1..3600 s"),
    (["bench", "sweep", "--workers", "0"], "positive whole number"),
    (["bench", "sweep", "--workers", "two"], "is not a whole number"),
    (["bench", "loop", "--stress", "-1"], "must be 0 or more"),
    (["bench", "robustness", "--workers", "0"], "is not a worker count"),
])
def test_bad_flags_are_one_clear_error(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_bad_values_found_before_running(tmp_path, capsys):
    a_file = tmp_path / "f"
    a_file.write_text("x")
    cases = [
        (["bench", "loop", "--quick", "--traj", "hover"], "drop --traj"),
        (["bench", "sweep", "--out", str(a_file)], "is not a directory"),
        (["bench", "sweep", "--quick", "--duration", "3", "--out", str(tmp_path / "o")], "no RMSE window"),
        (["bench", "sim", "--quick", "--scenario", "no_such"], "scenario not found"),
        (["bench", "loop", "--config", "/nonexistent.yaml"], "file not found"),
        (["bench", "loop", "--quick", "--controller", "bogus"], "'bogus' is not allowed"),
        (["bench", "loop", "--quick", "--rerun", "bogus"], "is not one of spawn, connect, save"),
    ]
    for argv, needle in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("nrd: error: ") and needle in err and err.count("\n") == 1, (argv, err)


def test_bench_sim_quick_json(capsys):
    assert main(["bench", "sim", "--quick", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"traj", "duration_s", "scenario", "seed", "repeat", "runs", "rtf_median", "target"} <= set(out)
    assert out["repeat"] == len(out["runs"]) == 1
    run = out["runs"][0]
    assert {"wall_s", "sim_time_s", "rtf", "loop_rtf", "outcome"} <= set(run) and run["outcome"] == "completed"
    assert run["rtf"] == pytest.approx(run["sim_time_s"] / run["wall_s"], rel=0.01)
    # the mission is longer than its tracking phase: take-off, settle, return and landing come with it
    assert run["sim_time_s"] > out["duration_s"]
    assert out["target"]["held"] is (out["rtf_median"] >= 25.0)
    # the yardstick timed in the same run: the normalised figure is the RTF over the machine's speed
    assert out["reference_s"] > 0.0 and out["machine_factor"] > 0.0
    assert out["rtf_normalized"] == pytest.approx(out["rtf_median"] / out["machine_factor"], rel=0.01)


def test_bench_sweep_quick_json(tmp_path, capsys):
    out_dir = tmp_path / "sweep"
    assert main(["bench", "sweep", "--quick", "--duration", "6", "--json", "--out", str(out_dir)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"quick", "base_scenario", "seed", "duration_s", "trajectories", "factors", "rows", "runs", "workers",
            "files"} <= set(out)
    assert out["quick"] is True and out["duration_s"] == 6.0 and out["runs"] == 3
    assert [r["value"] for r in out["rows"]] == [None, 15.0, 45.0]
    for row in out["rows"]:
        r = row["results"]["circle_horizontal"]
        assert {"rmse_m", "max_abs_rate_rad_s", "outcome", "abort_reason", "status"} <= set(r)
        assert r["outcome"] == "completed" and r["rmse_m"] > 0.0
        assert 0.0 < r["max_abs_rate_rad_s"] <= 0.8 + 1e-9  # the controller's rate limit
    saved = json.loads((out_dir / "results.json").read_text())
    assert saved["rows"] == out["rows"]
    table = (out_dir / "table.md").read_text()
    assert table.count("| alpha (all channels) |") == 2 and "| defaults |" in table


@pytest.mark.slow
def test_bench_loop_quick_json(capsys):
    assert main(["bench", "loop", "--quick", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"traj", "duration_s", "quick", "rates", "targets"} <= set(out)
    assert out["traj"] == "hover" and len(out["rates"]) == 1
    row = out["rates"][0]
    assert {"rate_hz", "outcome", "abort_reason", "overruns", "ticks", "jitter_ms", "compute_us", "latency_ms",
            "fresh_latency_ms"} <= set(row)
    assert row["rate_hz"] == 100.0 and row["outcome"] == "completed"
    for key in ("jitter_ms", "compute_us", "latency_ms", "fresh_latency_ms"):
        s = row[key]
        assert s["median"] <= s["p99"] <= s["max"] and s["n"] > 0
    assert {(t["metric"], t["stat"]) for t in out["targets"]} == {("jitter_ms", "p99"), ("latency_ms", "p99"),
                                                                   ("ratios", "overhead_ratio")}
    assert all(t["held"] is (t["measured"] <= t["limit"]) for t in out["targets"])
    # the per-stage breakdown and the ratios, measured in the same run (issue 17)
    from nrd.daemon.stages import STAGES

    assert set(row["stages_us"]) == set(STAGES) | {"tick"}
    q = row["ratios"]
    assert out["linear_step_us"] > 0.0 and q["linear_step_us"] == out["linear_step_us"]
    assert q["overhead_us"] == pytest.approx(row["stages_us"] and (out["rates"][0]["compute_us"]["median"]
                                                                   - row["stages_us"]["controller"]["median"]), abs=0.01)
    assert q["overhead_ratio"] == pytest.approx(q["overhead_us"] / q["linear_step_us"], abs=0.01)
