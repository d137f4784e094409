"""``nrd bench faults`` (issue #14): the plan covers every fault the issue names in the phases it names, the fault
times fall inside the phases they are meant for, every cell's scenario is a valid one, the safety judgement follows
its definition, the CLI's bad inputs are one-line errors; the --quick matrix itself is the slow test."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from nrd.core.config import from_mapping
from sitl_mock.scenarios import Scenario, load_scenarios

# --- the plan --------------------------------------------------------------------------------------------------------

#: the issue's list, each as the scenario content that realises it (independent of the bench's own labels)
ISSUE_FAULTS = {
    "latency 20 ms": lambda sc: _both(sc, "latency_s", 0.02),
    "latency 50 ms": lambda sc: _both(sc, "latency_s", 0.05),
    "latency 100 ms": lambda sc: _both(sc, "latency_s", 0.1),
    "jitter": lambda sc: _both(sc, "jitter_s", lambda v: v >= 0.005),
    **{f"loss {p} % {d}": (lambda p, d: lambda sc: _one(sc, d, "loss", p / 100))(p, d)
       for p in (10, 30, 60) for d in ("uplink", "downlink")},
    "duplicates": lambda sc: _both(sc, "duplicate", lambda v: v > 0),
    "reordering": lambda sc: _both(sc, "reorder", lambda v: v > 0),
    "pose dropout 0.2 s": lambda sc: _event(sc, "pose_dropout", duration_s=0.2),
    "pose dropout 1 s": lambda sc: _event(sc, "pose_dropout", duration_s=1.0),
    "pose dropout 5 s": lambda sc: _event(sc, "pose_dropout", duration_s=5.0),
    "wind gust": lambda sc: _event(sc, "wind"),
    "mass +20 %": lambda sc: sc.get("vehicle", {}).get("mass_scale") == pytest.approx(1.2),
    "mass -20 %": lambda sc: sc.get("vehicle", {}).get("mass_scale") == pytest.approx(0.8),
    "motor efficiency loss": lambda sc: _event(sc, "motor_efficiency"),
    "battery sag": lambda sc: _event(sc, "battery_soc"),
    "arm rejection": lambda sc: _event(sc, "reject_arm"),
    "mode rejection": lambda sc: _event(sc, "reject_mode"),
    "RC switch off": lambda sc: _event(sc, "rc_offboard_switch", switch_on=False),
    "link loss": lambda sc: _event(sc, "link_outage"),
    "autopilot reboot": lambda sc: _event(sc, "autopilot_reboot"),
    "NaN injection": lambda sc: _event(sc, "pose_nan"),
    "future-timestamp injection": lambda sc: _event(sc, "pose_future_stamp"),
    "spoofed heartbeat": lambda sc: _event(sc, "spoof_heartbeat"),
    "foreign autopilot": lambda sc: _event(sc, "foreign_autopilot"),
}
TIMED = ("pose dropout 0.2 s", "pose dropout 1 s", "pose dropout 5 s", "wind gust", "motor efficiency loss",
         "battery sag", "RC switch off", "link loss", "autopilot reboot", "NaN injection",
         "future-timestamp injection", "spoofed heartbeat", "foreign autopilot")


def _both(sc, key, want):
    link = sc.get("link", {})
    ok = want if callable(want) else (lambda v: v == pytest.approx(want))
    return all(key in link.get(d, {}) and ok(link[d][key]) for d in ("uplink", "downlink"))


def _one(sc, direction, key, value):
    other = "downlink" if direction == "uplink" else "uplink"
    return sc.get("link", {}).get(direction, {}).get(key) == pytest.approx(value) and \
        not sc.get("link", {}).get(other, {}).get(key)


def _event(sc, kind, **fields):
    return any(e["kind"] == kind and all(e.get(k) == v for k, v in fields.items()) for e in sc.get("events", ()))


def _plan(duration_s=10.0):
    from nrd.app.config import load_app_config
    from nrd.bench.faults import CELLS, cell_scenario, phase_times

    times = phase_times(load_app_config(None).mission, duration_s)
    return {k: (c, cell_scenario(c, times)) for k, c in CELLS.items()}, times


def test_every_fault_of_the_issue_is_a_cell_and_timed_ones_meet_every_phase():
    plan, _ = _plan()
    for name, realised in ISSUE_FAULTS.items():
        phases = {c.phase for c, sc in plan.values() if realised(sc)}
        assert phases, f"no cell flies {name}"
        if name in TIMED:
            assert {"takeoff", "track", "return", "land"} <= phases, (name, phases)
    from nrd.bench.faults import NOT_FLOWN

    (second,) = NOT_FLOWN.values()  # a second daemon: not flown, covered by the named tests (which exist)
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    for ref in second["covered_by"]:
        path, name = ref.split("::")
        assert f"def {name}(" in (root / path).read_text(encoding="utf-8"), ref


def test_fault_times_fall_inside_the_phases_of_the_default_mission():
    # configs/sim.yaml mission, hover, 10 s tracking (README "Flying"; the brief's measured timing): take-off
    # 8-12 s, settle 12-14, track 14-24, return 24-28, then NAV_LAND at 28 s and PX4 descends ~5 s
    _, times = _plan(10.0)
    windows = {"takeoff": (8.0, 12.0), "track": (14.0, 24.0), "return": (24.0, 28.0), "land": (28.0, 29.0)}
    for phase, (lo, hi) in windows.items():
        assert lo < times["fault_s"][phase] < hi, (phase, times)
    assert times["starts"]["track"] == pytest.approx(14.0) and times["starts"]["land"] == pytest.approx(28.0)
    _, quick = _plan(4.0)
    assert 14.0 < quick["fault_s"]["track"] < 18.0 and 18.0 < quick["fault_s"]["return"] < 22.0
    # PX4's 1 Hz HEARTBEAT comes on the whole second of its boot clock (sitl_mock streams; the events.jsonl of any
    # flight shows mode changes at x.01 s): every fault comes half-way between two of them
    for t in list(times["fault_s"].values()) + list(quick["fault_s"].values()):
        assert t % 1.0 == pytest.approx(0.5), t


def test_every_cell_scenario_validates_composed_over_realistic(tmp_path):
    import yaml

    plan, _ = _plan()
    for key, (cell, sc) in plan.items():
        from_mapping(Scenario, sc, source=key)  # the cell's own sections
        p = tmp_path / "cell.yaml"
        p.write_text(yaml.safe_dump({"name": "x", **sc}), encoding="utf-8")
        spec = ",".join(["realistic"] + ([cell.sections["$include"]] if "$include" in cell.sections else []) +
                        [str(p)])
        merged = load_scenarios(spec)
        assert len(merged.events) == len(sc.get("events", ()))
    # the composition keeps realistic's conditions where the cell says nothing: a one-way loss leaves the other way
    up = load_scenarios(",".join(["realistic", _write(tmp_path, plan["loss60_up"][1])]))
    assert up.link.uplink.loss == pytest.approx(0.6) and up.link.downlink.loss == 0.0
    assert up.link.downlink.latency_s == pytest.approx(0.0075)  # configs/scenarios/realistic.yaml


def _write(tmp_path, sc) -> str:
    import yaml

    p = tmp_path / "one.yaml"
    p.write_text(yaml.safe_dump({"name": "one", **sc}), encoding="utf-8")
    return str(p)


def test_quick_subset_is_small_and_spans_the_safe_paths():
    from nrd.bench.faults import CELLS, QUICK_CELLS

    assert len(QUICK_CELLS) <= 12 and len(set(QUICK_CELLS)) == len(QUICK_CELLS)
    kinds = {o[1] for k in QUICK_CELLS for o in CELLS[k].expect.outcomes}
    # completes, PX4 hold + land, return + land, hand-over to the pilot, exit on a reboot, refused before flying
    assert {None, "pose_stale", "battery_low", "rc_override", "autopilot_reboot", "arm_refused"} <= kinds


# --- the safety judgement ---------------------------------------------------------------------------------------------


def _res(outcome, trigger, end, post=None, **kw):
    t = lambda e: {"end": e, "mode": "X", "armed": e != "landed_disarmed", "on_ground": e == "landed_disarmed"}
    return {"outcome": outcome, "trigger": trigger, "truth_end": t(end), "truth_post": t(post or end), **kw}


def test_safe_follows_its_definition():
    from nrd.bench.faults import Expect, judge

    e = Expect("x", (("completed", None), ("aborted", "rc_override"), ("aborted", "pose_stale")),
               ("landed_disarmed", "px4_in_control", "offboard_unattended"))
    assert judge(_res("completed", None, "landed_disarmed"), e)[:2] == (True, True)
    # a "completed" with the vehicle still flying is a false clean landing
    assert judge(_res("completed", None, "px4_in_control"), e)[0] is False
    # left in the air after a hand-over: safe while PX4 flies it, not when nobody does
    assert judge(_res("aborted", "rc_override", "px4_in_control"), e)[0] is True
    assert judge(_res("aborted", "rc_override", "offboard_unattended", "offboard_unattended"), e)[0] is False
    assert judge(_res("aborted", "rc_override", "offboard_unattended", "landed_disarmed"), e)[0] is True
    # left in the air without a hand-over (nrd should have landed it) is never safe
    assert judge(_res("aborted", "pose_stale", "px4_in_control"), e)[0] is False
    # PX4 restarted in flight (motors stopped, the vehicle fell) is never a clean landing, wherever it ends
    fell = _res("completed", None, "landed_disarmed")
    fell["truth_end"]["px4_rebooted"] = True
    assert judge(fell, e)[0] is False
    # an error or a missing truth is not safe
    assert judge({"outcome": "error", "trigger": "other"}, e)[0] is False
    # a mismatch is reported, safe or not
    safe, match, why = judge(_res("aborted", "battery_low", "landed_disarmed"), e)
    assert safe and not match and "battery_low" in why[0]


# --- CLI bad inputs ------------------------------------------------------------------------------------------------------


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "nrd.cli", "bench", "faults", *args], capture_output=True,
                          text=True, timeout=120, cwd=cwd)


@pytest.mark.parametrize("args, words", [
    (["--workers", "0"], "worker count"),
    (["--quick", "--write-docs"], "drop --quick"),
    (["--cells", "nominal,no_such_cell", "--quick"], "unknown cell(s) no_such_cell"),
])
def test_bad_inputs_are_one_error_line_and_exit_2(tmp_path, args, words):
    r = _cli("--out", str(tmp_path / "o"), *args)
    assert r.returncode == 2, r
    lines = [ln for ln in r.stderr.splitlines() if "error" in ln]
    assert len(lines) == 1 and words in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_out_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    r = _cli("--out", str(f), "--quick")
    assert r.returncode == 2 and "is not a directory" in r.stderr and "Traceback" not in r.stderr


# --- the --quick matrix ---------------------------------------------------------------------------------------------------


#: quick cells where nrd itself differs from its documented behaviour (docs/faults.md, "nrd defects found"): still
#: safe; the test pins the known difference (the observed trigger), so a fix in nrd fails here until it is removed
KNOWN_NRD_DEFECTS: dict = {}  # none left: the three the first full run found are fixed (docs/faults.md)


@pytest.mark.slow
def test_quick_matrix_every_cell_safe_and_as_expected(tmp_path):
    from nrd.bench.faults import QUICK_CELLS, run_faults

    res = run_faults(quick=True, out_dir=tmp_path / "o", workers=2)
    assert list(res["runs"]) == list(QUICK_CELLS)
    for key, r in res["runs"].items():
        assert r["outcome"] in ("completed", "aborted"), (key, r["abort_reason"])
        assert r["safe"], (key, r["why"], r["observed"])
        if key in KNOWN_NRD_DEFECTS:
            assert not r["matches"] and r["trigger"] == KNOWN_NRD_DEFECTS[key], (key, r["observed"])
        else:
            assert r["matches"], (key, r["why"], r["observed"])
        if key.endswith("@track"):
            assert r["fault_met_phase"] == "track", (key, r["fault_met_phase"])
        if r["outcome"] == "completed":  # the true vehicle: on the ground, disarmed (not the telemetry's word)
            assert r["truth_end"]["on_ground"] and not r["truth_end"]["armed"], key
    # independent facts about particular cells
    runs = res["runs"]
    assert runs["arm_rejected"]["truth_end"]["armed"] is False and "takeoff" not in runs["arm_rejected"]["phases"]
    assert runs["rc_off@track"]["truth_end"]["mode"] == "POSCTL"  # the pilot's mode (sitl_mock's commander)
    assert runs["pose_future_stamp@track"]["vehicle_state"]["pose_rejected_stamp"] >= 1
    assert runs["foreign_autopilot@track"]["vehicle_state"]["foreign_heartbeats"] >= 1
    on_disk = json.loads((tmp_path / "o" / "results.json").read_text())
    assert on_disk["runs"].keys() == runs.keys()
    md = (tmp_path / "o" / "faults.md").read_text()
    assert "| fault | cell | phase | expected | observed | safe? | reason |" in md
    assert "second_daemon" in md and f"{len(QUICK_CELLS)} of {len(QUICK_CELLS)} flights safe" in md
