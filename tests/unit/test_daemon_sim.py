"""The daemon's whole mission in lockstep with sitl_mock (nrd sim): outcomes, guard paths, every trajectory.

Each scenario file says what a correct companion does (``outcome``); these tests hold
the daemon to it.
"""

from __future__ import annotations

import math

import pytest

from nrd.app.config import load_app_config
from nrd.flight.preflight import PreflightError
from nrd.app.runner import run_sim
from nrd.trajectories import list_trajectories, make_trajectory
from sitl_mock.scenarios import load_scenarios

CFG = load_app_config(None)


def _sim(traj="hover", duration=10.0, **kw):
    return run_sim(CFG, make_trajectory(traj), duration_s=duration, **kw)


def test_hover_mission_completes_lands_disarms(tmp_path):
    s = _sim("hover", 8.0, run_root=tmp_path)
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"]
    assert s["rmse_m"] < 0.01 and s["guard_events"] == []
    assert s["foreign_messages"] == {} and s["vehicle_state"]["autopilot_reboots"] == 0
    for name in ("ticks.csv", "events.jsonl", "summary.json"):
        assert (tmp_path / s["log_dir"].split("/")[-1] / name).is_file()
    assert s["link"]["bad_crc"] == 0
    assert s["rate_limit_radps"] == [0.8, 0.8, 0.8] and s["thrust_limits_n"] == [0.5, 27.0]  # read by nrd report


def test_lemniscate_nr_tracks_within_paper_bound(tmp_path):
    s = _sim("lemniscate", 15.0, run_root=tmp_path)
    assert s["outcome"] == "completed"
    assert s["rmse_m"] < 0.155  # the paper's hardware figure for this row
    assert s["max_abs_rate_rad_s"] <= 0.8 + 1e-9


@pytest.mark.parametrize("scenario,guard_kind,landed", [
    ("pose_dropout", "pose_stale", True),       # hand over to PX4: hold, then land
    ("battery_low", "battery_low", True),       # return to the start and land
    ("rc_offboard_off", "rc_override", None),   # stop commanding at once; PX4 (the pilot) in control
    ("heartbeat_loss", "heartbeat_lost", None), # exit safely
    ("link_outage_long", "mode_lost", None),    # PX4 failsafe took over (confirmed): do not fight it
])
def test_guard_paths_end_in_their_documented_outcome(tmp_path, scenario, guard_kind, landed):
    s = _sim("hover", 12.0, scenario=scenario, run_root=tmp_path)
    assert s["outcome"] == "aborted"
    assert [e["kind"] for e in s["guard_events"]][:1] == [guard_kind]
    assert load_scenarios(scenario).outcome.startswith("guard_")
    if landed is not None:
        assert s["landed"] is landed and s["disarmed"] is landed


def test_a_short_outage_that_px4_recovers_from_by_itself_is_flown_through(tmp_path):
    """2.5 s uplink cut: one AUTO.RTL HEARTBEAT, then PX4 back in OFFBOARD: not a confirmed takeover."""
    s = _sim("hover", 12.0, scenario="link_outage", run_root=tmp_path)
    assert load_scenarios("link_outage").outcome == "mission_complete"
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"] and s["guard_events"] == []


@pytest.mark.parametrize("scenario,needle", [("arm_rejected", "refused arming"),
                                             ("mode_rejected", "refused the switch to OFFBOARD")])
def test_refusals_are_reported_and_nothing_flies(tmp_path, scenario, needle):
    s = _sim("hover", 5.0, scenario=scenario, run_root=tmp_path)
    assert s["outcome"] == "aborted" and needle in s["abort_reason"] and "TEMPORARILY_REJECTED" in s["abort_reason"]
    assert s["disarmed"] and s["rmse_m"] is None


@pytest.mark.parametrize("controller", ["px4", "px4-ff"])
def test_px4_baselines_fly_the_same_mission(tmp_path, controller):
    s = run_sim(CFG, make_trajectory("circle_horizontal", period_s=6.28), controller, duration_s=10.0,
                run_root=tmp_path)
    assert s["outcome"] == "completed" and s["controller"] == controller
    assert s["max_abs_rate_rad_s"] is None and s["rmse_m"] is not None


def test_geofence_preflight_refuses_a_mission_outside_the_box():
    big = make_trajectory("circle_horizontal", scale=5.0)
    with pytest.raises(PreflightError, match="geofence"):
        run_sim(CFG, big, duration_s=5.0)


@pytest.mark.slow
@pytest.mark.parametrize("name", list_trajectories())
def test_every_registry_trajectory_flies(tmp_path, name):
    s = _sim(name, 10.0, run_root=tmp_path)
    assert s["outcome"] == "completed", s["abort_reason"]
    assert s["landed"] and s["disarmed"] and math.isfinite(s["rmse_m"])


def test_pose_scheduled_loop_ticks_on_each_pose(tmp_path):
    """loop.schedule = pose: one tick per new pose; the command leaves within the tick that got the pose."""
    import dataclasses

    cfg = dataclasses.replace(CFG, loop=dataclasses.replace(CFG.loop, schedule="pose"))
    s = run_sim(cfg, make_trajectory("lemniscate"), duration_s=12.0, run_root=tmp_path)
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"]
    assert s["latency_ms"]["p99"] <= 1.0 + 1e-6  # SimClock resolution 1 ms; fixed deadlines give ~16 ms
    assert s["rmse_m"] < 0.155


# --- a vehicle found already armed / in the air (issue #14: preflight never refused one) -------------------------


def test_a_vehicle_found_armed_in_the_air_is_refused_and_nothing_is_sent(tmp_path):
    s = _sim("hover", 5.0, scenario="airborne_at_start", run_root=tmp_path)
    assert load_scenarios("airborne_at_start").outcome == "preflight_refused"
    assert s["outcome"] == "aborted" and "already armed" in s["abort_reason"] and "--takeover" in s["abort_reason"]
    log = tmp_path / s["log_dir"].split("/")[-1]
    import json

    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    assert not [e for e in events if e.get("kind") == "command"]  # no OFFBOARD, no arm, no land, no disarm
    phases = [e["phase"] for e in events if e.get("kind") == "phase"]
    assert phases == ["wait_pose", "done"], phases
    assert [e["action"] for e in events if e.get("kind") == "abort"] == ["exit"]


def test_takeover_flies_a_vehicle_found_in_the_air_from_a_hold_and_lands_it(tmp_path):
    import dataclasses

    cfg = dataclasses.replace(CFG, mission=dataclasses.replace(CFG.mission, takeover=True))
    s = run_sim(cfg, make_trajectory("hover"), duration_s=5.0, scenario="airborne_at_start", run_root=tmp_path)
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"], s["abort_reason"]
    import json

    log = tmp_path / s["log_dir"].split("/")[-1]
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    phases = [e.get("phase") for e in events if e.get("kind") == "phase"]
    assert "arm" not in phases and phases.index("stream") < phases.index("offboard") < phases.index("takeoff")
    assert any(e.get("kind") == "takeover" for e in events)
    arms = [e for e in events if e.get("kind") == "command" and e["command"] == 400 and e["params"][0] == 1.0]
    assert arms == []  # it was armed by someone else; nrd never sends an arm
    takeover = next(e for e in events if e.get("kind") == "takeover")
    assert takeover["found"].startswith("armed") and "AUTO" in takeover["note"]


def test_a_restart_in_the_air_is_detected_and_never_a_clean_landing(tmp_path):
    s = _sim("hover", 12.0, scenario="autopilot_reboot", run_root=tmp_path)  # tracking from 14 s; reboot at 20 s
    assert load_scenarios("autopilot_reboot").outcome == "guard_autopilot_reboot"
    # confirmed by its boot sequence held over time (#25 row 6): its stamps over 1 s and a disarmed HEARTBEAT;
    # the restarted (older) stamps make the pose stale first (100 ms), then the restart is recorded
    assert s["outcome"] == "aborted" and s["vehicle_state"]["autopilot_reboots"] == 1, s["guard_events"]
    assert s["guard_events"][0]["kind"] in ("pose_stale", "autopilot_reboot") and 20.0 <= s["guard_events"][0]["t_s"]
    assert "autopilot_reboot: the autopilot's time since boot went back from 20" in s["abort_reason"], s["abort_reason"]
    assert not (s["landed"] and s["disarmed"] and s["outcome"] == "completed")


def test_a_disarm_in_the_air_is_recorded_and_never_a_clean_landing(tmp_path):
    import json

    s = _sim("hover", 12.0, scenario="disarm_in_air", run_root=tmp_path)
    assert load_scenarios("disarm_in_air").outcome == "disarmed_in_air"
    assert s["outcome"] == "aborted" and "PX4 disarmed in the air" in s["abort_reason"], s["abort_reason"]
    log = tmp_path / s["log_dir"].split("/")[-1]
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    (ev,) = [e for e in events if e.get("kind") == "disarmed_in_air"]
    assert 21.1 <= ev["t"] <= 22.2  # held over time (#25 row 2): 1.1 s after the first disarmed HEARTBEAT (1 Hz)
    assert [e["phase"] for e in events if e.get("kind") == "phase"][-2:] == ["px4_control", "done"]


def test_after_a_blackout_nrd_lands_the_vehicle_itself(tmp_path):
    """Issue #14: the link silent 3 s: LOITER and NAV_LAND were lost and never re-sent; only PX4's RTL landed it."""
    import json

    s = _sim("hover", 12.0, scenario="link_blackout", run_root=tmp_path)
    assert s["outcome"] == "aborted" and s["guard_events"][0]["kind"] == "pose_stale"
    assert s["landed"] and s["disarmed"]
    log = tmp_path / s["log_dir"].split("/")[-1]
    events = [json.loads(line) for line in (log / "events.jsonl").read_text().splitlines()]
    modes = [e["mode"] for e in events if e.get("kind") == "mode" and e.get("armed")]
    assert "AUTO.RTL" in modes and modes[-1] == "AUTO.LAND"  # PX4's failsafe first, then nrd's own land
    resent = [e for e in events if e.get("kind") == "resend" and e.get("what") == "NAV_LAND"]
    assert resent and all(e["t"] >= 22.9 for e in resent[-1:])  # re-sent once the link was back (23 s)
    land_phase = next(e for e in events if e.get("kind") == "phase" and e.get("phase") == "wait_landed")
    assert land_phase["note"] == "PX4 in AUTO.LAND"


def test_a_restart_while_px4_lands_is_never_a_clean_landing(tmp_path):
    """Found by nrd bench faults: PX4 restarted 1 m up during LAND; the summary said completed, landed, disarmed."""
    sc = tmp_path / "reboot_landing.yaml"
    sc.write_text("name: reboot_landing\nevents:\n  - {t_s: 28.5, kind: autopilot_reboot}\n")  # LAND: 10 s track
    s = _sim("hover", 10.0, scenario=f"realistic,{sc}", run_root=tmp_path)
    assert s["outcome"] == "aborted" and "autopilot_reboot" in s["abort_reason"], (s["outcome"], s["abort_reason"])
