"""``nrd bench px4`` without PX4: the cells, the PX4 parameters and their sitl_mock counterparts (checked against
SIH's and PX4's own equations, written out here), PX4's console read-back, the verdicts, the JSON and Markdown from
fake results, and the CLI's refusals (bad flags, no NRD_PX4_SITL) as one error line each."""

from __future__ import annotations

import json

import pytest
import yaml

from nrd.bench import px4 as bench
from nrd.cli import main

# the paper bench's rows: the five paper trajectories at their periods and the two fast vertical lemniscates
PAPER_ROWS = {("circle_vertical", 3.14), ("circle_horizontal", 3.14), ("lemniscate_horizontal", 6.28),
              ("lemniscate_vertical_short", 6.28), ("lemniscate_vertical_tall", 6.28),
              ("lemniscate_vertical_tall", 3.14), ("lemniscate_vertical_short", 3.14)}
SIH_QUADX = yaml.safe_load((bench.SIH_CONFIG.parents[0] / "vehicles" / "sih_quadx.yaml").read_text())


# ----------------------------------------------------------------------------------------------- cells and plants


def test_cells_are_seven_rows_by_three_controllers_by_four_vehicles():
    assert len(bench.CELLS) == 7 * 3 * 4
    assert len({c.key for c in bench.CELLS}) == len(bench.CELLS)
    assert {(c.row.traj, c.row.period_s) for c in bench.CELLS} == PAPER_ROWS
    assert {c.controller for c in bench.CELLS} == {"nr", "nr-plus", "px4-ff"}
    assert [p.key for p in bench.PLANTS] == ["nominal", "mass_rate", "drag_x3", "wind_n3"]
    quick = bench.select_cells(quick=True)
    assert len(quick) == 4 and {c.plant.key for c in quick} == {"nominal"}
    assert {c.controller for c in quick} == {"nr", "nr-plus"}
    assert len({c.row.key for c in quick}) == 2


def test_select_cells_keeps_table_order_and_names_an_unknown_key():
    a, b = bench.CELLS[5].key, bench.CELLS[1].key
    assert [c.key for c in bench.select_cells([a, b])] == [b, a]
    with pytest.raises(ValueError, match="unknown cell 'nope'.*ROW\\|CONTROLLER\\|VEHICLE"):
        bench.select_cells(["nope"])
    with pytest.raises(ValueError, match="no cell named"):
        bench.select_cells([])


def test_px4_parameters_are_factors_of_px4s_defaults():
    p = {x.key: x for x in bench.PLANTS}
    # PX4 main: SIH_MASS 1.0 kg, SIH_KDV 1.0 N/(m/s), MC_ROLLRATE_K = MC_PITCHRATE_K = 1.0
    assert p["nominal"].px4_params() == {}
    assert p["mass_rate"].px4_params() == pytest.approx({"SIH_MASS": 1.15, "MC_ROLLRATE_K": 0.6,
                                                         "MC_PITCHRATE_K": 0.6})
    assert p["drag_x3"].px4_params() == pytest.approx({"SIH_KDV": 3.0})
    assert p["wind_n3"].px4_params() == pytest.approx({"SIH_WIND_N": 3.0})
    # x0.6 is of the default, whatever it is; a wind is a value, not a factor
    other = dict(bench.PX4_DEFAULTS, MC_ROLLRATE_K=0.5, SIH_WIND_N=1.0)
    assert p["mass_rate"].px4_params(other)["MC_ROLLRATE_K"] == pytest.approx(0.3)
    assert p["wind_n3"].px4_params(other) == pytest.approx({"SIH_WIND_N": 3.0})


def test_the_mock_vehicle_is_sih_at_px4s_defaults():
    """mock_plant edits sih_quadx field by field: its nominal values must be PX4's SIH defaults."""
    assert SIH_QUADX["mass_kg"] == bench.PX4_DEFAULTS["SIH_MASS"]
    assert SIH_QUADX["drag_linear_n_per_mps"] == [bench.PX4_DEFAULTS["SIH_KDV"]] * 3


def test_mass_maps_to_mass_alone_and_drag_to_every_axis():
    v, sc = bench.mock_plant({"SIH_MASS": 1.15}, SIH_QUADX)
    assert v["mass_kg"] == 1.15 and sc == {}
    assert v["inertia_kgm2"] == SIH_QUADX["inertia_kgm2"]  # SIH_IXX/IYY/IZZ do not follow SIH_MASS
    v, sc = bench.mock_plant({"SIH_KDV": 3.0}, SIH_QUADX)
    assert v["drag_linear_n_per_mps"] == [3.0, 3.0, 3.0] and v["mass_kg"] == SIH_QUADX["mass_kg"] and sc == {}
    assert bench.mock_plant({}, SIH_QUADX) == (None, {})
    with pytest.raises(ValueError, match="SIH_FOO has no sitl_mock counterpart"):
        bench.mock_plant({"SIH_FOO": 1.0}, SIH_QUADX)


@pytest.mark.parametrize("vel", [(0.0, 0.0, 0.0), (1.0, 0.5, -0.2)])
@pytest.mark.parametrize("params", [{"SIH_WIND_N": 3.0, "SIH_KDV": 3.0}, {"SIH_WIND_N": -2.0, "SIH_WIND_E": 1.5}])
def test_wind_and_drag_on_the_mock_give_sihs_drag_force(tmp_path, vel, params):
    """SIH (sih.cpp): Fa = -KDV v_apparent, v_apparent = v + (SIH_WIND_N, SIH_WIND_E, 0).  Level, yaw 0, rotors
    idle and in the air, an accelerometer reads Fa / m: the mock's physics must give exactly that."""
    from sitl_mock.physics import PhysicsState, specific_force_frd
    from sitl_mock.scenarios import load_scenarios
    from sitl_mock.vehicle import load_vehicle

    v, sc = bench.mock_plant(params, SIH_QUADX)
    path = tmp_path / "v.yaml"
    path.write_text(yaml.safe_dump(v or SIH_QUADX))  # None: the vehicle as shipped
    model = load_vehicle(path)
    spath = tmp_path / "s.yaml"
    spath.write_text(yaml.safe_dump(sc))
    wind = load_scenarios(str(spath)).wind.mean_ned_mps
    state = PhysicsState((0.0, 0.0, -2.0), vel, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), False)
    kdv = params.get("SIH_KDV", 1.0)
    app = (vel[0] + params.get("SIH_WIND_N", 0.0), vel[1] + params.get("SIH_WIND_E", 0.0), vel[2])
    expected = tuple(-kdv * a / 1.0 for a in app)
    assert specific_force_frd(state, (0, 0, 0, 0), wind, model) == pytest.approx(expected, abs=1e-12)


def test_rate_gain_maps_onto_the_mocks_k_form_pid(tmp_path):
    """PX4 mc_rate_control_params.yaml: out = K (P e + I int e + D de/dt), so Kp = K P, Ki = K I, Kd = K D."""
    from sitl_mock.px4.rate_control import RateController
    from sitl_mock.scenarios import load_scenarios

    _, sc = bench.mock_plant({"MC_ROLLRATE_K": 0.6, "MC_PITCHRATE_K": 0.6}, SIH_QUADX)
    assert sc == {"px4": {"mc_rollrate_k": 0.6, "mc_pitchrate_k": 0.6}}
    spath = tmp_path / "s.yaml"
    spath.write_text(yaml.safe_dump(sc))
    rc = RateController(load_scenarios(str(spath)).px4, 0.002)
    # PX4 defaults: MC_ROLLRATE_P/I/D 0.15 / 0.2 / 0.003, the same for pitch; yaw untouched (K 1, P 0.2)
    assert rc.kp == pytest.approx((0.09, 0.09, 0.2))
    assert rc.ki == pytest.approx((0.12, 0.12, 0.1))
    assert rc.kd == pytest.approx((0.0018, 0.0018, 0.0))


CONSOLE = """INFO  [param] selected parameter default file parameters.bson
ERROR [param] Parameter UXRCE_DDS_KEY not found.
  MC_ROLLRATE_K: curr: 1.0000 -> new: 0.6000
  SIH_WIND_N: curr: 0.0000 -> new: 3.0000
  SIH_MASS: curr: 1.0000 -> new: 1.1500
INFO  [init] SIH simulator
"""


def test_px4s_console_read_back():
    rep = bench.reported_params(CONSOLE)
    assert rep == {"MC_ROLLRATE_K": {"default": 1.0, "value": 0.6}, "SIH_WIND_N": {"default": 0.0, "value": 3.0},
                   "SIH_MASS": {"default": 1.0, "value": 1.15}}
    assert bench._check_reported({"SIH_MASS": 1.15, "MC_ROLLRATE_K": 0.6}, rep) is None
    assert "not report MC_PITCHRATE_K" in bench._check_reported({"MC_PITCHRATE_K": 0.6}, rep)
    assert "set SIH_MASS to 1.15, not 1.2" in bench._check_reported({"SIH_MASS": 1.2}, rep)
    other = bench.reported_params("  MC_ROLLRATE_K: curr: 0.8000 -> new: 0.6000\n")
    assert "default MC_ROLLRATE_K is 0.8" in bench._check_reported({"MC_ROLLRATE_K": 0.6}, other)


# ----------------------------------------------------------------------------------------------- verdicts, JSON, text


def _run(rmse, outcome="completed", **kw):
    return {"rmse_m": rmse, "outcome": outcome, "max_err_m": None if rmse is None else 1.5 * rmse, "wall_s": 1.0, **kw}


@pytest.mark.parametrize("controller,px4,mock,ratio,held", [
    ("nr", _run(0.200), _run(0.218), 1.09, True),
    ("nr", _run(0.200), _run(0.182), 0.91, True),
    ("nr", _run(0.200), _run(0.222), 1.11, False),
    ("px4-ff", _run(0.400), _run(0.350), 0.875, False),
    ("nr-plus", _run(0.020), _run(0.0145), 0.725, True),
    ("nr-plus", _run(0.031), _run(0.011), 0.011 / 0.031, False),  # issue #23's vertical circle
    ("nr-plus", _run(0.020), _run(0.0265), 1.325, False),
    ("nr", _run(0.3), _run(None, "aborted"), None, False),  # one plant completes, the other aborts: a miss
    ("nr", _run(None, "aborted"), _run(None, "aborted"), None, None),
    ("nr", _run(None, "error"), _run(0.2), None, None),  # a bench error decides nothing
    ("nr", _run(0.2), _run(0.2, "error"), 1.0, None),
    ("nr", _run(0.2), _run(None, "not flown"), None, None),
])
def test_verdict(controller, px4, mock, ratio, held):
    r, h = bench.cell_verdict(controller, px4, mock)
    assert h is held
    assert (r is None) if ratio is None else r == pytest.approx(ratio)


def _fake_results():
    cells = bench.select_cells(["circle_horizontal_3.14|nr|nominal", "circle_horizontal_3.14|nr-plus|nominal",
                                "circle_horizontal_3.14|px4-ff|wind_n3"])
    px4 = {cells[0].key: _run(0.345), cells[1].key: _run(0.054), cells[2].key: _run(0.5)}
    mock = {cells[0].key: _run(0.348), cells[1].key: _run(0.028)}  # the third not flown yet
    meta = {"command": "nrd bench px4", "date": "2026-12-24", "config": "configs/sih.yaml", "duration_s": 20.0,
            "transient_s": 5.0, "tolerance": dict(bench.TOLERANCE), "workers": 2, "wall_s": 10.0,
            "plants": [{"key": p.key, "label": p.label, "px4_params": p.px4_params(),
                        "sitl_mock": {"vehicle": None, "scenario": bench.mock_plant(p.px4_params(), SIH_QUADX)[1]}}
                       for p in bench.PLANTS if p.key in ("nominal", "wind_n3")]}
    return bench.assemble(cells, px4, mock, meta)


def test_results_json_shape_and_counts():
    res = json.loads(json.dumps(_fake_results()))
    assert [c["controller"] for c in res["cells"]] == ["nr", "nr-plus", "px4-ff"]
    c0 = res["cells"][0]
    assert {"row", "period_s", "controller", "vehicle", "px4", "sitl_mock", "ratio", "held"} <= set(c0)
    assert (c0["row"], c0["period_s"], c0["vehicle"]) == ("circle_horizontal", 3.14, "nominal")
    assert c0["ratio"] == pytest.approx(0.348 / 0.345, abs=1e-4) and c0["held"] is True
    assert res["cells"][1]["held"] is False  # 0.028 / 0.054 = 0.52: beyond 30 %
    assert res["cells"][2]["sitl_mock"]["outcome"] == "not flown" and res["cells"][2]["held"] is None
    assert res["complete"] is False
    assert (res["counts"]["held"], res["counts"]["missed"], res["counts"]["undecided"]) == (1, 1, 1)
    assert res["counts"]["per_controller"]["nr"] == {"held": 1, "missed": 0, "undecided": 0, "cells": 1}


def test_markdown_table_and_docs_keep_text_outside_the_block():
    res = _fake_results()
    md = bench.render_markdown(res)
    assert "| horizontal circle | 3.14 | nominal | `nr` | 0.345 | 0.348 | 1.01 |" in md
    assert "**no** (±30 %)" in md and "yes (±10 %)" in md
    assert "Within the target: 1 of 3 cells; missed 1; undecided 1" in md
    assert "Incomplete" in md
    assert "SIH_WIND_N 0 -> 3" in md and "`wind.mean_ned_mps: [-3.0, 0.0, 0.0]`" in md
    first = bench.render_docs(res)
    assert first.startswith("# Real PX4 against sitl_mock") and bench.BEGIN in first and bench.END in first
    edited = first.replace(bench.END, bench.END + "\n\n## Analysis\n\nhand-written notes\n")
    again = bench.render_docs(res, edited.replace("0.348", "9.999"))
    assert "hand-written notes" in again and "9.999" not in again and again.count(bench.BEGIN) == 1


def test_run_with_fake_flights_writes_results_after_every_cell(tmp_path):
    seen = []

    def fly_mock(job):
        seen.append(json.loads((tmp_path / "o" / "results.json").read_text())["complete"]
                    if (tmp_path / "o" / "results.json").exists() else None)
        return _run(0.2, log_dir=job["log_dir"])

    cells = bench.select_cells(["lemniscate_horizontal_6.28|nr|mass_rate", "lemniscate_horizontal_6.28|nr|wind_n3"])
    jobs = []
    res = bench.run_px4_bench(cells, duration_s=12.0, workers=2, out_dir=tmp_path / "o", log_root=tmp_path / "logs",
                              fly_px4=lambda j: jobs.append(j) or _run(0.19), fly_mock=fly_mock)
    assert res["complete"] and [c["held"] for c in res["cells"]] == [True, True]
    assert seen == [None, False]  # the file exists, incomplete, once the first cell is in
    assert json.loads((tmp_path / "o" / "results.json").read_text())["complete"] is True
    assert "| horizontal lemniscate | 6.28 |" in (tmp_path / "o" / "px4.md").read_text()
    by = {j["key"]: j for j in jobs}
    j = by["lemniscate_horizontal_6.28|nr|mass_rate"]
    assert j["px4_params"] == pytest.approx({"SIH_MASS": 1.15, "MC_ROLLRATE_K": 0.6, "MC_PITCHRATE_K": 0.6})
    assert yaml.safe_load(open(j["vehicle_path"]))["mass_kg"] == 1.15
    assert yaml.safe_load(open(j["scenario_path"]))["px4"] == {"mc_rollrate_k": 0.6, "mc_pitchrate_k": 0.6}
    w = by["lemniscate_horizontal_6.28|nr|wind_n3"]
    assert w["vehicle_path"] is None and yaml.safe_load(open(w["scenario_path"]))["wind"]["mean_ned_mps"] == [-3, 0, 0]
    assert (j["traj"], j["period_s"], j["duration_s"], j["config"]) == ("lemniscate_horizontal", 6.28, 12.0,
                                                                      str(bench.SIH_CONFIG))


def test_fly_command_is_the_real_daemon_on_sih_yaml():
    job = {"config": str(bench.SIH_CONFIG), "traj": "circle_vertical", "period_s": 3.14, "controller": "nr-plus",
           "duration_s": 20.0, "log_dir": "/tmp/x"}
    cmd = bench._fly_cmd(job, "udpin:127.0.0.1:14541")
    assert cmd[1:4] == ["-m", "nrd.cli", "fly"]
    flags = dict(zip(cmd[4::2], cmd[5::2]))
    assert "--json" in cmd
    assert flags["--config"].endswith("configs/sih.yaml") and flags["--connect"] == "udpin:127.0.0.1:14541"
    assert (flags["--traj"], flags["--period"], flags["--controller"], flags["--duration"]) == (
        "circle_vertical", "3.14", "nr-plus", "20")


# ----------------------------------------------------------------------------------------------- CLI refusals


@pytest.mark.parametrize("argv,needle", [
    (["--workers", "0"], "not a worker count"),
    (["--duration", "-1"], "not a tracking time"),
    (["--duration", "abc"], "not a tracking time"),
])
def test_bad_flag_is_one_argparse_error(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "px4", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


@pytest.mark.parametrize("argv,needle", [
    (["--duration", "5"], "transient"),
    (["--cells", "circle|nr|nominal"], "unknown cell 'circle|nr|nominal'"),
    (["--cells", ","], "no cell named"),
    (["--quick", "--write-docs"], "--write-docs needs the full run"),
])
def test_bad_value_is_one_error_line(argv, needle, capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("NRD_PX4_SITL", str(tmp_path))  # never reached: the flags are refused first
    assert main(["bench", "px4", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("nrd: error:") and needle in err


def test_out_that_is_a_file_is_refused(capsys, tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    assert main(["bench", "px4", "--out", str(f)]) == 2
    assert "is not a directory" in capsys.readouterr().err


def test_without_nrd_px4_sitl_one_error_line_naming_it(capsys, monkeypatch, tmp_path):
    monkeypatch.delenv("NRD_PX4_SITL", raising=False)
    assert main(["bench", "px4", "--quick", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("nrd: error:")
    assert "NRD_PX4_SITL is not set" in err and "export NRD_PX4_SITL=" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()  # nothing flown, nothing written


# ----------------------------------------------------------------------------------------------- host stalls, resume


def test_a_host_timing_abort_decides_nothing_and_is_flown_again(monkeypatch, tmp_path):
    stale = _run(None, "aborted", abort_reason="pose_stale: pose is 101.1 ms old (bound 100 ms)")
    assert bench.host_abort(stale) and not bench.host_abort(_run(None, "aborted", abort_reason="tracking_error: x"))
    assert bench.cell_verdict("nr", stale, _run(0.2)) == (None, None)
    calls = []

    def once(job):
        calls.append(job["log_dir"])
        return dict(stale, log_dir=job["log_dir"]) if len(calls) == 1 else _run(0.21, log_dir=job["log_dir"])

    monkeypatch.setattr(bench, "_fly_px4_once", once)
    res = bench.fly_px4_cell({"log_dir": str(tmp_path / "c" / "px4")})
    assert calls == [str(tmp_path / "c" / "px4"), str(tmp_path / "c" / "px4") + "_attempt2"]
    assert res["rmse_m"] == 0.21 and res["earlier_attempts"][0]["abort_reason"].startswith("pose_stale")
    calls.clear()
    monkeypatch.setattr(bench, "_fly_px4_once", lambda job: calls.append(1) or dict(stale))
    assert bench.host_abort(bench.fly_px4_cell({"log_dir": str(tmp_path / "d")})) and len(calls) == bench.PX4_ATTEMPTS


def test_resume_keeps_final_runs_and_flies_the_rest(tmp_path):
    cells = bench.select_cells(["circle_vertical_3.14|nr|nominal", "circle_vertical_3.14|nr|drag_x3",
                                "circle_vertical_3.14|nr|wind_n3"])
    stale = _run(None, "aborted", abort_reason="pose_stale: pose is 103 ms old")
    first = bench.run_px4_bench(cells, duration_s=20.0, workers=1, out_dir=tmp_path / "a", log_root=tmp_path / "l",
                                fly_px4=lambda j: stale if "drag" in j["key"] else _run(0.3),
                                fly_mock=lambda j: _run(None, "error") if "wind" in j["key"] else _run(0.31))
    assert [c["held"] for c in first["cells"]] == [True, None, None]
    flown = []
    again = bench.run_px4_bench(cells, duration_s=20.0, workers=1, out_dir=tmp_path / "a", log_root=tmp_path / "l",
                                fly_px4=lambda j: flown.append(("px4", j["key"])) or _run(0.3),
                                fly_mock=lambda j: flown.append(("mock", j["key"])) or _run(0.32),
                                previous=first, previous_path="a/results.json")
    assert flown == [("mock", cells[2].key), ("px4", cells[1].key)]  # a bench error and a host stall, no more
    assert [c["held"] for c in again["cells"]] == [True, True, True] and again["complete"]
    assert again["resumed"]["px4_kept"] == 2 and again["resumed"]["mock_kept"] == 2
    assert "Resumed (`--resume`) from a/results.json" in bench.render_markdown(again)
    d = tmp_path / "l" / "cell" / "px4"
    assert bench._fresh(d) == d
    d.mkdir(parents=True)
    assert bench._fresh(d) == d.with_name("px4_2")  # a reflown cell never wipes the earlier flight's logs
    with pytest.raises(ValueError, match="same --duration"):
        bench.kept_runs(first, cells, 10.0)
    with pytest.raises(ValueError, match="not a results.json of nrd bench px4"):
        bench.kept_runs({"cells": []}, cells, 20.0)


def test_resume_of_an_unreadable_file_is_one_error_line(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("NRD_PX4_SITL", str(tmp_path))
    bad = tmp_path / "r.json"
    bad.write_text("{not json")
    assert main(["bench", "px4", "--resume", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--resume" in err and "cannot read it as JSON" in err


def test_mock_scenario_is_the_base_of_every_lockstep_flight_and_a_new_one_reflies_the_mock(tmp_path):
    cells = bench.select_cells(["circle_vertical_3.14|nr|nominal", "circle_vertical_3.14|nr|wind_n3"])
    jobs = []
    first = bench.run_px4_bench(cells, duration_s=20.0, workers=1, out_dir=tmp_path / "a",
                                fly_px4=lambda j: _run(0.3), fly_mock=lambda j: jobs.append(j) or _run(0.3),
                                mock_scenario="config")
    assert first["mock_scenario"] is None and [j["mock_scenario"] for j in jobs] == [None, None]  # sih.yaml: nominal
    assert bench.MOCK_SCENARIO == "px4_sitl"  # what the bench compares PX4 SITL with unless told otherwise
    jobs.clear()
    flown = []
    again = bench.run_px4_bench(cells, duration_s=20.0, workers=1, out_dir=tmp_path / "a",
                                fly_px4=lambda j: flown.append(j["key"]) or _run(0.3),
                                fly_mock=lambda j: jobs.append(j) or _run(0.33), previous=first,
                                mock_scenario="px4_sitl")
    assert flown == [] and [j["mock_scenario"] for j in jobs] == ["px4_sitl", "px4_sitl"]
    assert again["mock_scenario"] == "px4_sitl" and [c["ratio"] for c in again["cells"]] == [1.1, 1.1]
    assert "scenario `px4_sitl`" in bench.render_markdown(again)


def test_real_mock_flight_composes_the_base_scenario_and_the_plant(tmp_path):
    """One short lockstep flight through fly_mock_cell: the summary names the composed scenario and the vehicle."""
    cell = bench.select_cells(["lemniscate_horizontal_6.28|nr|wind_n3"])[0]
    files = bench._plant_files([cell.plant], tmp_path, SIH_QUADX, "sih_quadx")
    res = bench.fly_mock_cell({"traj": cell.row.traj, "period_s": cell.row.period_s, "controller": "nr",
                               "duration_s": 6.0, "config": str(bench.SIH_CONFIG), "mock_scenario": "nominal",
                               "vehicle_path": None, "scenario_path": files["wind_n3"]["scenario_path"],
                               "log_dir": str(tmp_path / "m")})
    assert res["outcome"] in ("completed", "aborted"), res
    assert res["scenario"] == "nominal+scenario_wind_n3" and res["vehicle"] == "sih_quadx"


def test_bad_mock_scenario_is_one_error_line(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("NRD_PX4_SITL", str(tmp_path))
    assert main(["bench", "px4", "--mock-scenario", "no_such", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "scenario not found" in err


def test_undecided_cells_say_why():
    c = bench.select_cells(["circle_vertical_3.14|nr|wind_n3"])[0]
    both = bench._cell_json(c, _run(None, "aborted", abort_reason="tracking_error: 1.0 m", track_s=None),
                            _run(None, "aborted", abort_reason="tracking_error: 1.0 m", track_s=2.7))
    assert bench._held_text(both) == "n/a (both aborted)"
    assert "before tracking" in bench._run_text(both["px4"]) and "after 2.7 s of tracking" in \
        bench._run_text(both["sitl_mock"])
    stall = bench._cell_json(c, _run(None, "aborted", abort_reason="pose_stale: 101 ms"), _run(0.2))
    assert bench._held_text(stall) == "n/a (host stall)"
    assert bench._held_text(bench._cell_json(c, _run(0.2), _run(None, "error"))) == "n/a (error)"
    retried = dict(_run(0.2), earlier_attempts=[{"outcome": "aborted"}])
    assert bench._run_text(retried) == "0.200 (attempt 2)"
