"""``nrd bench paper``: the quick bench writes valid files; table/target logic on synthetic numbers."""

import contextlib
import csv
import io
import json
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from nrd.bench import paper
from nrd.bench.paper import (
    PAPER_ROWS,
    BenchSettings,
    bench_config,
    ratio_and_target,
    render_docs,
    render_table,
    run_paper_bench,
)
from nrd.bench.plots import trajectory_plane
from nrd.cli import main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One quick bench through the CLI (2 rows x 3 controllers, 2 workers), logs kept for cross-checks."""
    out = tmp_path_factory.mktemp("paper")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["bench", "paper", "--quick", "--json", "--workers", "2", "--out", str(out / "o"),
                   "--log-root", str(out / "runs")])
    return rc, json.loads(buf.getvalue()), out / "o"


def test_quick_bench_writes_every_file(quick):
    rc, res, out = quick
    assert rc == 0 and res["all_completed"]
    assert (out / "results.json").is_file() and (out / "table.md").is_file()
    assert json.loads((out / "results.json").read_text())["rows"] == res["rows"]
    assert [r["key"] for r in res["rows"]] == list(paper.QUICK_ROW_KEYS)
    for r in res["rows"]:
        png = (out / r["plot"]).read_bytes()
        assert r["plot"] == f"{r['traj']}_{r['period_s']:.2f}.png"
        assert png[:8] == PNG_MAGIC
        assert 10_000 < len(png) < 150_000  # a drawn figure, small enough for the docs
        width, height = int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")  # IHDR
        assert width >= 600 and height >= 250


def test_quick_results_hold_every_number(quick):
    _, res, _ = quick
    s = res["settings"]
    assert s["vehicle"] == "x500v2_paper" and s["scenario"] == "realistic" and s["seed"] == 1
    assert (s["duration_s"], s["transient_s"]) == (8.0, 3.0)
    assert s["guard_max_tracking_error_m"] == 3.0 == res["config"]["guard"]["max_tracking_error_m"]
    assert res["config"]["mission"]["transient_s"] == 3.0
    assert len(res["paper_hardware"]) == 7
    for r in res["rows"]:
        assert set(r["runs"]) == {"nr", "nr-plus", "px4", "px4-ff"}
        for run in r["runs"].values():
            assert run["outcome"] == "completed" and run["transient_s"] == 3.0 and run["duration_s"] == 8.0
            # the per-axis RMSEs are over the same samples: their squares sum to the 3D RMSE's square
            ax = run["rmse_axes_m"]
            assert math.sqrt(ax["x"] ** 2 + ax["y"] ** 2 + ax["z"] ** 2) == pytest.approx(run["rmse_m"], abs=2e-4)
        nr = r["runs"]["nr"]
        assert 0.0 < nr["max_abs_rate_rad_s"] <= 0.8 + 1e-9  # NR's rate barrier (configs/sim.yaml)
        assert 0.0 <= nr["cbf_active_fraction"] <= 1.0
        assert r["nr_px4_ratio"] == pytest.approx(nr["rmse_m"] / r["runs"]["px4"]["rmse_m"], abs=1e-4)
        assert r["target_holds"] == (nr["rmse_m"] <= 0.5 * r["runs"]["px4"]["rmse_m"])


def test_quick_rmse_matches_the_flight_logs(quick):
    """The summary's RMSE, recomputed independently from each run's ticks.csv (phase 'track' rows)."""
    _, res, _ = quick
    for r in res["rows"]:
        for run in r["runs"].values():
            with open(Path(run["log_dir"]) / "ticks.csv", newline="") as fh:
                rows = [x for x in csv.DictReader(fh) if x["phase"] == "track" and x["px"] != "nan"]
            t0 = float(rows[0]["t_s"])
            sq = [sum((float(x["p" + a]) - float(x["r" + a])) ** 2 for a in "xyz") for x in rows
                  if float(x["t_s"]) - t0 >= 3.0 - 1e-9]
            assert len(sq) == pytest.approx(500, abs=3)  # 5 s at 100 Hz
            assert math.sqrt(sum(sq) / len(sq)) == pytest.approx(run["rmse_m"], rel=0.02)


def test_quick_table_has_one_line_per_row(quick):
    _, res, out = quick
    text = (out / "table.md").read_text()
    lines = [ln for ln in text.splitlines() if ln.startswith("|")]
    assert len(lines) == 2 + len(res["rows"])  # header, separator, rows
    assert lines[0].count("|") == lines[2].count("|") == 11
    for r, ln in zip(res["rows"], lines[2:]):
        assert ln.startswith(f"| {r['label']} | {r['period_s']:.2f} | ")
        assert f"{r['runs']['nr']['rmse_m']:.3f}" in ln and f"{r['paper']['px4_m']:.3f}" in ln
        assert ln.endswith("| yes |" if r["target_holds"] else "| no |")


def test_runs_are_deterministic_given_the_seed(quick, tmp_path):
    """The same flight in this process (no pool) reproduces the pool's numbers exactly."""
    _, res, _ = quick
    row = next(r for r in PAPER_ROWS if r.key == paper.QUICK_ROW_KEYS[0])
    settings = BenchSettings((row,), ("nr",), 8.0, 3.0, 1, "realistic", "x500v2_paper", None, True)
    again = run_paper_bench(settings, tmp_path, workers=1)
    a, b = again["rows"][0]["runs"]["nr"], res["rows"][0]["runs"]["nr"]
    assert (a["rmse_m"], a["rmse_axes_m"], a["max_abs_rate_rad_s"]) == (b["rmse_m"], b["rmse_axes_m"],
                                                                         b["max_abs_rate_rad_s"])


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--workers", "0"], "positive whole number"),
        (["--workers", "two"], "is not a whole number"),
        (["--seed", "x"], "'x' is not a whole number"),
        (["--nosuch"], "unrecognized arguments"),
    ],
)
def test_bad_flags_are_one_clear_error(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "paper", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--quick", "--write-docs"], "--write-docs needs the full run"),
        (["--quick", "--scenario", "no_such"], "scenario not found"),
        (["--quick", "--config", "/nonexistent.yaml"], "file not found"),
    ],
)
def test_bad_values_fail_before_any_flight(argv, needle, capsys, tmp_path):
    assert main(["bench", "paper", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("nrd: error: ") and needle in err and err.count("\n") == 1
    assert not (tmp_path / "o" / "results.json").exists()


def test_out_must_be_a_directory(capsys, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["bench", "paper", "--quick", "--out", str(f)]) == 2
    assert "is not a directory" in capsys.readouterr().err


@pytest.mark.parametrize(
    "nr,px4,kw,expected",
    [
        (0.1, 0.2, {}, (0.5, True)),  # the bound is inclusive
        (0.1001, 0.2, {}, (0.5005, False)),
        (0.05, 0.3, {}, (1 / 6, True)),
        (0.3, 0.1, {}, (3.0, False)),
        (None, 0.3, {}, (None, None)),
        (0.1, None, {}, (None, None)),
        (0.1, 0.0, {}, (None, None)),
        (None, 0.3, {"nr_ok": False}, (None, False)),  # an aborted nr run never meets the target
        (0.01, 0.3, {"nr_ok": False}, (1 / 30, False)),
        (0.01, 0.3, {"px4_ok": False}, (1 / 30, None)),  # no baseline: undecided
    ],
)
def test_ratio_and_target(nr, px4, kw, expected):
    ratio, holds = ratio_and_target(nr, px4, **kw)
    assert holds is expected[1]
    assert (ratio is None) == (expected[0] is None)
    if ratio is not None:
        assert ratio == pytest.approx(expected[0])


@given(st.floats(1e-4, 10.0), st.floats(1e-4, 10.0))
def test_target_is_nr_at_most_half_px4(nr, px4):
    ratio, holds = ratio_and_target(nr, px4)
    assert ratio * px4 == pytest.approx(nr)
    assert holds == (2.0 * nr <= px4)


def _synthetic():
    def run(rmse, outcome="completed", reason=None):
        return {"rmse_m": rmse, "rmse_axes_m": {}, "outcome": outcome, "abort_reason": reason,
                "max_abs_rate_rad_s": None, "cbf_active_fraction": None}

    rows = [
        {"key": "a_3.14", "traj": "a", "period_s": 3.14, "label": "row a", "paper": {"nr_m": 0.1, "px4_m": 0.3,
                                                                                      "ratio": 1 / 3},
         "runs": {"nr": run(0.1), "px4": run(0.4), "px4-ff": run(0.2)}, "refused": None, "plot": "a_3.14.png"},
        {"key": "b_6.28", "traj": "b", "period_s": 6.28, "label": "row b", "paper": {"nr_m": 0.1, "px4_m": 0.3,
                                                                                      "ratio": 1 / 3},
         "runs": {"nr": run(0.5, "aborted", "tracking error"), "px4": run(2.0), "px4-ff": run(0.3)},
         "refused": None, "plot": "b_6.28.png"},
        {"key": "c_3.14", "traj": "c", "period_s": 3.14, "label": "row c", "paper": {"nr_m": 0.1, "px4_m": 0.3,
                                                                                      "ratio": 1 / 3},
         "runs": {}, "refused": "preflight failed: thrust", "plot": None},
    ]
    for r in rows:
        nr, px4 = r["runs"].get("nr", {}), r["runs"].get("px4", {})
        ratio, holds = ratio_and_target(nr.get("rmse_m"), px4.get("rmse_m"), nr_ok=nr.get("outcome") == "completed",
                                        px4_ok=px4.get("outcome") == "completed")
        r["nr_px4_ratio"], r["target_holds"] = ratio, holds
    settings = {"controllers": ["nr", "px4", "px4-ff"], "duration_s": 20.0, "transient_s": 5.0, "vehicle": "v",
                "scenario": "realistic", "seed": 1, "config_path": "configs/sim.yaml", "workers": 2,
                "guard_max_tracking_error_m": 3.0,
                "accept_limits": {"max_tilt_deg": 45.0, "max_acc_mps2": 9.81, "max_rate_radps": 3.84}}
    return {"rows": rows, "settings": settings, "quick": False, "wall_time_s": 12.0, "nrd_version": "0",
            "targets": {"nr_le_half_px4": {"holds": 1, "rows": 3, "all_hold": False, "missed": ["b_6.28", "c_3.14"]}}}


def test_table_verdicts_on_synthetic_numbers():
    lines = render_table(_synthetic()).splitlines()
    assert len(lines) == 5
    assert lines[2] == "| row a | 3.14 | 0.100 | 0.400 | 0.200 | 0.25 | 0.100 | 0.300 | yes |"
    assert "0.500 (aborted: tracking error)" in lines[3] and lines[3].endswith("| 0.25 | 0.100 | 0.300 | no |")
    assert lines[4] == "| row c | 3.14 | refused | refused | refused | - | 0.100 | 0.300 | n/a (refused) |"


def test_docs_link_plots_relative_to_the_docs_file(tmp_path):
    text = render_docs(_synthetic(), tmp_path / "docs" / "benchmarks.md", tmp_path / "docs" / "benchmarks",
                       command="nrd bench paper --out docs/benchmarks --write-docs")
    assert "nrd bench paper --out docs/benchmarks --write-docs" in text
    assert "(benchmarks/a_3.14.png)" in text and "(benchmarks/b_6.28.png)" in text and "c_3.14.png" not in text
    assert "holds on 1 of 3 rows" in text and "refused by the preflight" in text


def test_bench_config_overrides_only_guard_acceptance_and_window():
    from nrd.app.config import load_app_config

    cfg = load_app_config(None)
    b = bench_config(cfg, 3.0)
    assert b.guard.max_tracking_error_m == 3.0 and b.mission.transient_s == 3.0
    assert b.vehicle.max_tilt_deg == 45.0
    assert b.vehicle.max_acc_mps2 == pytest.approx(9.80665, abs=1e-3)  # g tan 45 deg
    assert b.vehicle.max_rate_radps == pytest.approx(220.0 * math.pi / 180.0, abs=1e-3)
    assert b.controller == cfg.controller and b.loop == cfg.loop and b.link == cfg.link


@pytest.mark.parametrize("name,plane", [("circle_horizontal", "xy"), ("lemniscate_horizontal", "xy"),
                                        ("circle_vertical", "yz"), ("lemniscate_vertical_tall", "yz")])
def test_trajectory_plane(name, plane):
    # the registry's definitions: horizontal ones keep z fixed, vertical ones keep x = 0
    from nrd.trajectories import make_trajectory

    traj = make_trajectory(name)
    pts = [traj.sample(0.05 * k).pos_ned_m for k in range(300)]
    assert trajectory_plane(*zip(*pts)) == plane
