"""A stall of PX4's clock mid-track, in lockstep with sitl_mock (configs/sih.yaml, nr-plus, horizontal circle, 14 s
of tracking; the scenarios configs/scenarios/clock_stall.yaml and clock_stutter.yaml): the mission clock holds the
reference while PX4 stands still (nrd.flight.clock_hold), against the same flights without the hold (the mission
clock never held, TIMESYNC never restarted: what nrd did before).

Measured (sitl_mock, this machine; the real PX4 figures are in tests/px4/test_px4_clock_stall.py):

============================================  =====================================  ==========================
flight                                         with the hold                          without it
============================================  =====================================  ==========================
no stall                                       RMSE 0.0277 m, max 0.028 m             the same, bit for bit
PX4 still 0.5 s (guard.pose_timeout_s 1 s)     completed, RMSE 0.0274 m, max 0.085 m  aborted: tracking error
                                               (0.4998 s held, one stall)             1.003 m (RMSE 0.351 m)
PX4 in bursts, 0.6 s behind in 1.2 s           completed, RMSE 0.0400 m, max 0.103 m  aborted: tracking error
                                               (0.5927 s held, one stall)             1.073 m
============================================  =====================================  ==========================

(The real PX4 SITL flight with a 0.5 s SIGSTOP aborted on the same 1.003 m tracking error before the hold.)
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest

from nrd.app.config import load_app_config
from nrd.app.runner import run_sim
from nrd.flight.clock_hold import ClockHold
from nrd.trajectories import make_trajectory

REPO = Path(__file__).resolve().parents[2]
SIH = load_app_config(REPO / "configs" / "sih.yaml")


def _fly(tmp_path, scenario, *, pose_timeout_s=None):
    cfg = SIH
    if pose_timeout_s is not None:
        cfg = dataclasses.replace(cfg, guard=dataclasses.replace(cfg.guard, pose_timeout_s=pose_timeout_s))
    s = run_sim(cfg, make_trajectory("circle_horizontal"), "nr-plus", scenario=scenario, duration_s=14.0,
                run_root=tmp_path)
    run = Path(s["log_dir"])
    import csv

    errs = [float(r["err_m"]) for r in csv.DictReader(open(run / "ticks.csv")) if r["phase"] == "track"]
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    return s, max(e for e in errs if math.isfinite(e)), events


@pytest.fixture
def without_the_hold(monkeypatch):
    """nrd before the mission clock: nothing held (JITTER_S infinite), TIMESYNC never restarted on a step."""
    monkeypatch.setattr(ClockHold.__init__, "__defaults__", (math.inf,))
    monkeypatch.setattr("nrd.telemetry.autopilot_clock.STEP_S", math.inf)


def test_a_half_second_freeze_of_px4_is_waited_out_without_an_error_spike(tmp_path):
    s, max_err, events = _fly(tmp_path, "clock_stall", pose_timeout_s=1.0)
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"], s["abort_reason"]
    c = s["clock_stalls"]
    assert c["count"] == 1 and abs(c["held_s"] - 0.5) < 0.01 and abs(c["max_lag_s"] - 0.5) < 0.01
    assert c["longest_s"] == c["held_s"]
    assert max_err < 0.15 and s["rmse_m"] < 0.04  # measured 0.085 m and 0.0274 m (no stall: 0.028, 0.0277)
    stalls = [e for e in events if e["kind"] == "clock_stall"]
    assert [e["what"] for e in stalls] == ["start", "end"] and abs(stalls[1]["held_s"] - 0.5) < 0.01
    assert 19.9 < stalls[0]["t"] < 20.2  # the scenario's t = 20 s, once the stamps are 70 ms late
    assert s["link"]["timesync_restarts"] == 1 and s["vehicle_state"]["autopilot_clock_steps"] == 1


def test_the_same_freeze_without_the_hold_runs_the_reference_away(tmp_path, without_the_hold):
    s, max_err, _ = _fly(tmp_path, "clock_stall", pose_timeout_s=1.0)
    assert s["outcome"] == "aborted" and s["abort_reason"].startswith("tracking_error"), s["abort_reason"]
    assert max_err > 0.9 and s["clock_stalls"]["count"] == 0  # measured 0.997 m: the reference 0.5 s ahead


def test_px4_in_bursts_falling_behind_is_one_stall_held_and_the_mission_completes(tmp_path):
    """The incident's pattern (PX4 SITL 0.58 s behind, its pose never stale): the default guard, nothing raised."""
    s, max_err, _ = _fly(tmp_path, "clock_stutter")
    assert s["outcome"] == "completed" and s["guard_events"] == [], s["abort_reason"]
    c = s["clock_stalls"]
    assert c["count"] == 1 and abs(c["held_s"] - 0.6) < 0.02 and max_err < 0.2  # measured 0.5927 s, 0.103 m


def test_px4_in_bursts_without_the_hold_aborts(tmp_path, without_the_hold):
    s, _, _ = _fly(tmp_path, "clock_stutter")
    assert s["outcome"] == "aborted" and s["abort_reason"].startswith("tracking_error"), s["abort_reason"]


def test_with_the_default_guard_a_silent_half_second_is_a_stale_pose(tmp_path):
    """The scenario's documented outcome: while PX4 is silent nrd cannot tell a stall from a lost link, so a pose
    older than guard.pose_timeout_s (100 ms) hands the vehicle to PX4 (hold, then land)."""
    s, _, _ = _fly(tmp_path, "clock_stall")
    assert s["outcome"] == "aborted" and [e["kind"] for e in s["guard_events"]][:1] == ["pose_stale"]
    assert s["landed"] and s["disarmed"]


def test_a_stall_beyond_the_guard_s_bound_hands_the_vehicle_to_px4(tmp_path):
    cfg = dataclasses.replace(SIH, guard=dataclasses.replace(SIH.guard, pose_timeout_s=1.0, max_clock_stall_s=0.3))
    s = run_sim(cfg, make_trajectory("circle_horizontal"), "nr-plus", scenario="clock_stall", duration_s=14.0,
                run_root=tmp_path)
    assert s["outcome"] == "aborted" and [e["kind"] for e in s["guard_events"]][:1] == ["clock_stall"]
    assert s["guard_events"][0]["action"] == "px4_hold_land" and s["landed"] and s["disarmed"]
