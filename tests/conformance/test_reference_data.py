"""The extraction of ground truth from the PX4 recordings, and the companion harness.

Expected numbers are typed in from tests/data/px4_reference/README.md (the
recorder's write-up) or compared against events.json (the recorder's own
measurements, made independently of this code), never taken from reference.py.
Wall-clock README figures are converted with PX4's 0.991 real-time factor where
reference.py reports PX4 time.  Harness tests run against a small fake autopilot
defined here, and against a replay of the recorded PX4 frames.
"""

from __future__ import annotations

import gzip
import lzma
import math
import statistics
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink_common

from . import reference as ref
from .companion import (
    PX4_AUTO_SUB_MODES,
    PX4_MAIN_MODES,
    ScriptedCompanion,
    do_set_mode_params,
    px4_custom_mode,
    px4_mode_name,
)

RTF = 0.991  # PX4 s per wall s (README: 0.990-0.992)


def _events(kind):
    return [e for e in ref.events() if e["kind"] == kind]


# =========================================================================== extraction


def test_frame_totals_match_readme_and_recorder_summary():
    tot = ref.frame_totals()
    assert (tot["frames"], tot["from_px4"], tot["sent"], tot["bad"]) == (145_289, 130_378, 14_911, 0)
    assert tot["monotonic"]
    # ids missing from pymavlink 2.4.50 that PX4 sends (README "Files")
    assert set(tot["unknown"]) == {8, 290, 291, 380, 410, 411, 514}
    # per run, the recorder's own summary entry
    for e in _events("summary"):
        per = tot["per_file"][e["group"].split("_", 1)[1]]
        assert per["from_px4"] == e["observed"]["frames_received"]
        assert per["sent"] == e["observed"]["frames_sent_logged"]
        assert per["bad"] == e["observed"]["bad_data"] == 0


def test_px4_clock_agrees_with_recorder_and_is_causal():
    # the recorder's px4_boot_s (its own estimate) for discrete events, outside the G3 stall
    diffs = []
    for e in ref.events():
        if e["kind"] in ("statustext", "hb_change", "current_mode_change", "landed_state") and not e["group"].startswith("G3"):
            rec = ref.recording(e["group"].split("_", 1)[1])
            diffs.append(abs(float(rec.clock(e["wall_unix"])) - e["px4_boot_s"]))
    assert len(diffs) > 90
    assert statistics.median(diffs) < 0.005 and max(diffs) < 0.01
    for stem, rec in ref.recordings().items():
        # a sample is received after it was taken: age in [0, 25 ms) up to clock error
        age = np.array([f.t_px4 - f.msg.time_boot_ms * 1e-3 for f in rec.select("ATTITUDE")])
        assert np.percentile(age, 1) > -0.002 and np.percentile(age, 99) < 0.025, stem
        assert 0.989 < rec.clock.rate < 0.993
    # the only lockstep stall is G3's (README s.4: ~60 s of wall time)
    stalls = {s: p["stalls_wall"] for s, p in ref.frame_totals()["per_file"].items() if p["stalls_wall"]}
    assert list(stalls) == ["s04_offboard_without_setpoints"]
    (w0, w1), = stalls["s04_offboard_without_setpoints"]
    assert 55 < w1 - w0 < 65


def test_timesync_replies_are_an_independent_clock_check():
    ts = ref.timesync_replies()
    rep = [r for r in ts["replies"] if r["stem"].startswith("s01")]
    assert len(rep) == 5 and all(r["replied"] for r in rep)  # README s.10: 5 requests
    ok = [r for r in ts["replies"] if r["replied"]]
    assert all(r["tc1_on_4ms_grid"] for r in ok)
    assert max(r["rtt_wall_s"] for r in ok) < 0.001  # 0.08-0.15 ms
    # PX4 replies with its boot time; our clock (built from PX4's requests) agrees to one 4 ms step
    assert max(abs(r["tc1_minus_clock_s"]) for r in ok) < 0.0045
    assert ts["px4_requests"]["all_tc1_zero"] and ts["px4_requests"]["ts1_on_4ms_grid"]
    assert ts["px4_requests"]["hz"] == pytest.approx(10.0, abs=0.05)
    assert ts["companion_answers"] == 49 and ts["texts_during_answers"] == 0


def test_idle_stream_rates():
    hz = ref.stream_rates_idle()
    readme = {"ATTITUDE": 100, "ATTITUDE_QUATERNION": 50, "GLOBAL_POSITION_INT": 50, "HIGHRES_IMU": 50,
              "LOCAL_POSITION_NED": 30, "ODOMETRY": 30, "ALTITUDE": 10, "ATTITUDE_TARGET": 10,
              "TIMESYNC": 10, "VFR_HUD": 10, "POSITION_TARGET_LOCAL_NED": 10, "GPS_RAW_INT": 8,
              "EXTENDED_SYS_STATE": 5, "SYS_STATUS": 5, "HEARTBEAT": 1, "SYSTEM_TIME": 1, "PING": 1,
              "BATTERY_STATUS": 0.5}
    for name, want in readme.items():
        assert hz[name] == pytest.approx(want, rel=0.03, abs=0.02), name
    # the recorder's own measurement of the same 10 s (hz_px4, rounded to 0.01)
    measured = next(e for e in _events("measure") if "default_stream_rates_last_10s_of_idle" in e["observed"])
    for name, s in measured["observed"]["default_stream_rates_last_10s_of_idle"]["streams"].items():
        if name in hz:
            assert hz[name] == pytest.approx(s["hz_px4"], rel=0.015, abs=0.02), name


def test_idle_stamps_sit_on_the_4ms_grid():
    iv = ref.stream_stamp_intervals_idle()
    for name, hist in iv.items():
        assert all(ms % 4 == 0 for ms in hist), name
    assert {8, 12} <= set(iv["ATTITUDE"]) and {24, 32, 40} <= set(iv["LOCAL_POSITION_NED"])


# (scenario, command, param1, param2, target) -> COMMAND_ACK result, from README tables; None = no ACK
EXPECTED_ACKS = [
    ("2", 511, 331, 10000, (1, 1), 0), ("2", 511, 31, 10000, (1, 1), 0), ("2", 511, 32, 20000, (1, 1), 0),
    ("2", 510, 331, 0, (1, 1), 0), ("2", 511, 0, 500000, (1, 1), 4), ("2", 511, 9999, 100000, (1, 1), 4),
    ("2", 511, 105, -1, (1, 1), 0), ("2", 511, 105, 0, (1, 1), 0), ("2", 512, 148, 0, (1, 1), 0),
    ("3", 400, 1, 0, (1, 1), 1), ("3", 400, 1, 0, (1, 1), 0),
    ("4", 511, 436, 100000, (1, 1), 0), ("4", 176, 1, 6, (1, 1), 0), ("4", 400, 1, 0, (1, 1), 1),
    ("5", 176, 1, 6, (1, 1), 0), ("5", 400, 1, 0, (1, 1), 0),
    ("7a", 176, 1, 6, (1, 1), 0), ("7a", 400, 1, 0, (1, 1), 0), ("7b", 176, 1, 6, (1, 1), 0),
    ("7c", 21, 0, 0, (1, 1), 0),
    ("8", 176, 1, 6, (1, 1), 0), ("8", 400, 1, 0, (1, 1), 0), ("8", 400, 0, 0, (1, 1), 1),
    ("8", 400, 0, 21196, (1, 1), 0),
    ("11", 176, 1, 6, (1, 1), 0), ("11", 400, 1, 0, (1, 1), 0),
    ("9", 512, 148, 0, (42, 1), None), ("9", 176, 1, 4, (42, 1), None), ("9", 512, 148, 0, (1, 99), None),
    ("9", 512, 148, 0, (0, 0), 0), ("9", 31999, 0, 0, (1, 1), 3), ("9", 21, 0, 0, (1, 1), 0),
]


def test_ack_codes_per_scenario_match_readme():
    got = [(a["scenario"], a["command"], a["params"][0], a["params"][1], a["target"], a["result"])
           for a in ref.ack_results() if a["label"] != "flight stream config"]
    assert got == [(s, c, float(p1), float(p2), t, r) for s, c, p1, p2, t, r in EXPECTED_ACKS]
    config = [a for a in ref.ack_results() if a["label"] == "flight stream config"]
    assert len(config) == 12 and all(a["result"] == 0 for a in config)  # 4 x 511 in each of G4, G5, G6


def test_ack_results_agree_with_recorder_and_are_prompt():
    cmds = _events("command")
    acks = ref.ack_results()
    assert len(acks) == len(cmds) == 44
    for a, e in zip(acks, cmds):
        o = e["observed"]
        assert (a["command"], a["result"]) == (e["sent"]["command"], o.get("ack_result")), e["sent"]["label"]
        if a["result"] is not None:
            assert a["n_acks"] == o["n_acks"] == 1
            assert a["latency_wall_s"] * 1e3 == pytest.approx(o["ack_latency_ms"], abs=0.5)
            assert a["ack_target"] == (255, 190)
            # PX4 time: 1.4-15.2 ms, including 4b across the stall (README: "about 12 ms of PX4 time")
            assert 0.001 < a["latency_s"] < 0.016, e["sent"]["label"]


def test_message_interval_effects():
    eff = {(e["msg_id"], e["interval_us"]): e for e in ref.message_interval_effects()}
    assert eff[(331, 10000)]["hz_after"] == pytest.approx(100.2, abs=0.5)
    assert eff[(31, 10000)]["hz_after"] == pytest.approx(100.2, abs=0.5)
    assert eff[(32, 20000)]["hz_after"] == pytest.approx(50.1, abs=0.3)
    assert eff[(0, 500000)]["result"] == 4 and eff[(0, 500000)]["hz_after"] == pytest.approx(1.0, abs=0.02)
    assert eff[(9999, 100000)]["result"] == 4
    assert eff[(105, -1)]["hz_after"] == 0.0
    assert eff[(105, 0)]["hz_after"] == pytest.approx(50.0, abs=0.3)


def test_request_replies():
    rr = ref.request_replies()
    by_target = [(r["command"], r["target"], r["reply"]) for r in rr]
    assert by_target == [(510, (1, 1), "MESSAGE_INTERVAL"), (512, (1, 1), "AUTOPILOT_VERSION"),
                         (512, (42, 1), None), (512, (1, 99), None), (512, (0, 0), "AUTOPILOT_VERSION")]
    assert rr[0]["fields"] == {"message_id": 331, "interval_us": 10000}
    assert rr[1]["fields"]["capabilities"] == 59647


def test_parameters_read_back():
    p = ref.parameters()
    readme = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "COM_FAIL_ACT_T": 5.0, "COM_DISARM_LAND": 2.0,
              "COM_DISARM_PRFLT": 10.0, "COM_RC_IN_MODE": 1, "NAV_RCL_ACT": 2, "NAV_DLL_ACT": 0,
              "COM_ARM_WO_GPS": 1, "MPC_LAND_SPEED": 0.7, "MPC_THR_HOVER": 0.5,
              "SIH_MASS": 1.0, "SIH_T_MAX": 5.0, "SIH_T_TAU": 0.05, "SYS_AUTOSTART": 10040}
    for k, v in readme.items():
        assert p[k] == pytest.approx(v, abs=1e-6), k
    assert isinstance(p["SYS_AUTOSTART"], int) and isinstance(p["COM_OF_LOSS_T"], float)


def test_mode_names_match_recorder():
    for e in _events("hb_change"):
        hb = e["observed"]["after"]
        assert px4_mode_name(hb["custom_mode"]) == hb["mode"]
        assert px4_custom_mode(hb["mode"]) == hb["custom_mode"]
    for e in _events("current_mode_change"):
        o = e["observed"]
        assert px4_mode_name(int(o["custom_mode_hex"], 16)) == o["mode"]
        assert px4_mode_name(int(o["intended_custom_mode_hex"], 16)) == o["intended_mode"]


def test_mode_timeline_matches_recorder_changes():
    changes = [c for stem in ref.recordings() for c in ref._mode_changes(stem)]
    hb_ev, cm_ev = _events("hb_change"), _events("current_mode_change")
    hb = [c for c in changes if c["source"] == "HEARTBEAT"]
    cm = [c for c in changes if c["source"] == "CURRENT_MODE"]
    assert len(hb) == len(hb_ev) == 35 and len(cm) == len(cm_ev) == 20
    hb.sort(key=lambda c: c["t_wall"])
    cm.sort(key=lambda c: c["t_wall"])
    for c, e in zip(hb, sorted(hb_ev, key=lambda e: e["wall_unix"])):
        after = e["observed"]["after"]
        assert (c["custom_mode"], c["base_mode"], c["system_status"]) == (
            after["custom_mode"], after["base_mode"], after["system_status"])
    for c, e in zip(cm, sorted(cm_ev, key=lambda e: e["wall_unix"])):
        assert (c["mode"], c["intended_mode"], c["standard_mode"]) == (
            e["observed"]["mode"], e["observed"]["intended_mode"], e["observed"]["standard_mode"])
    # scenario 6 (README s.6): OFFBOARD -> AUTO.RTL (intended OFFBOARD, standard 5, CRITICAL) -> OFFBOARD
    six = ref.mode_timeline("6")
    assert [(c["source"], c["mode"]) for c in six] == [
        ("CURRENT_MODE", "AUTO.RTL"), ("HEARTBEAT", "AUTO.RTL"), ("CURRENT_MODE", "OFFBOARD"), ("HEARTBEAT", "OFFBOARD")]
    assert (six[0]["intended_mode"], six[0]["standard_mode"]) == ("OFFBOARD", 5)
    assert (six[1]["base_mode"], six[1]["system_status"]) == (157, 5)
    assert (six[3]["base_mode"], six[3]["system_status"]) == (1, 0)
    # 9a: DO_SET_MODE to target 42 changed nothing
    assert all(c["mode"] in ("OFFBOARD", "AUTO.RTL", "AUTO.LAND") for c in ref.mode_timeline("9"))


def test_heartbeat_fields_per_state():
    hb = ref.heartbeat_fields()
    assert hb["constant"] == {"type": [2], "autopilot": [12], "mavlink_version": [3]}
    assert hb["base_mode_by_state"] == {  # README s.1
        ("AUTO.LOITER", False): [29], ("AUTO.LOITER", True): [157], ("AUTO.RTL", True): [157],
        ("AUTO.LAND", True): [157], ("OFFBOARD", False): [1], ("OFFBOARD", True): [129]}
    assert hb["system_status_by_state"][("AUTO.RTL", True)] == [5]  # CRITICAL in failsafe
    assert hb["system_status_by_state"][("OFFBOARD", True)] == [4]
    assert hb["system_status_by_state"][("OFFBOARD", False)] == [0, 3]
    assert hb["system_status_by_state"][("AUTO.LOITER", False)] == [0, 3]
    assert px4_mode_name(50593792) == "AUTO.LOITER"  # 0x03040000


def test_statustexts_chunking_and_tabs():
    texts = ref.statustexts()
    ev = _events("statustext")
    assert sum(len(t["chunks"]) for t in texts) == len(ev) == 41
    # the recorder's chunks, joined per (run, id), give the same texts
    joined = {}
    for e in ev:
        joined.setdefault((e["group"], e["observed"]["id"]), []).append(e["observed"]["text"])
    assert sorted("".join(v) for v in joined.values()) == sorted(t["text"] for t in texts)
    denied = [t for t in texts if t["text"].startswith("Arming denied")]
    assert len(denied) == 2
    for t in denied:
        assert t["text"] == "Arming denied: Resolve system health failures first\t" and t["severity"] == 2
        assert [seq for seq, _ in t["chunks"]] == [0, 1] and len(t["chunks"][0][1]) == 50
    assert all(t["ends_with_tab"] for t in texts if not t["text"].startswith("Preflight Fail"))
    assert not any(t["ends_with_tab"] for t in texts if t["text"].startswith("Preflight Fail"))
    for stem in ref.recordings():  # ids count texts from 0 after boot
        ids = [t["id"] for t in texts if t["stem"] == stem]
        assert ids == list(range(len(ids))), stem


def test_failsafe_timing():
    fs = {f["scenario"]: f for f in ref.failsafe_timing()}
    assert set(fs) == {"6", "7b", "9c", "9d"}
    loss_t = ref.parameters()["COM_OF_LOSS_T"]
    for s in ("6", "7b", "9d"):
        f = fs[s]
        # README: 'Failsafe activated' 1.10 s (wall) after the last setpoint; 1.03 s in 9d
        assert loss_t < f["failsafe_text_s"] < 1.12, s
        assert f["rtl_mode"] == "AUTO.RTL" and f["intended_mode"] == "OFFBOARD" and f["standard_mode"] == 5
        assert 0.0 < f["rtl_current_mode_s"] - f["failsafe_text_s"] < 0.12  # AUTO.RTL 1.19 s / 1.09 s
        assert f["rtl_heartbeat"] == (157, 5)
        assert f["texts"][0][1:] == (2, "Failsafe activated\t")
        assert f["max_abs_rollspeed_1s"] < 0.02
    assert fs["6"]["rtl_current_mode_s"] == pytest.approx(1.189 * RTF, abs=0.01)  # events.json measure
    assert [t for _, _, t in fs["6"]["texts"]][-2:] == ["Landing detected\t", "Disarmed by landing\t"]
    # 7b / 9d: back to OFFBOARD by itself ~0.1 s after valid setpoints resumed (README s.7, s.9)
    for s in ("7b", "9d"):
        assert fs[s]["mode_at_resume"] == "AUTO.RTL" and fs[s]["armed_at_resume"]
        assert 0.05 < fs[s]["back_to_offboard_s"] < 0.15
        assert fs[s]["heartbeat_after_return"] == (129, 4)
    assert fs["7b"]["in_air_after_resume_s"] < 0.2  # LANDING -> IN_AIR
    # 9c: 1.0 s of dropped type_mask 130: no failsafe, no mode change, last setpoint held
    c = fs["9c"]
    assert c["gap_s"] == pytest.approx(1.0, abs=0.02) and c["invalid_setpoints"] == 100
    assert c["failsafe_text_s"] is None and c["rtl_current_mode_s"] is None and c["texts"] == []
    assert c["max_abs_rollspeed_1s"] < 0.02  # p = 0.3 was commanded and ignored
    assert fs["9d"]["invalid_setpoints"] == 250


def test_land_timing():
    lands = ref.land_timing()
    assert [l["scenario"] for l in lands] == ["7c", "9"]
    disarm_land = ref.parameters()["COM_DISARM_LAND"]
    meas = [e["observed"]["landing"] for e in _events("measure") if "landing" in e["observed"]]
    for l, m in zip(lands, meas):
        assert l["result"] == 0 and l["ack_s"] < 0.016 and l["text_s"] < 0.016
        assert 0.09 < l["auto_land_s"] < 0.13
        assert [s for _, s in l["landed_states"]] == [4, 1]  # LANDING, ON_GROUND
        assert 0.1 < l["landed_states"][0][0] < 0.2
        assert l["touchdown_s"] == pytest.approx(m["touchdown_s_after_land_cmd"] * RTF, abs=0.05)
        assert l["on_ground_s"] == pytest.approx(m["on_ground_s_after_land_cmd"] * RTF, abs=0.03)
        assert l["disarm_after_landing_detected_s"] == pytest.approx(disarm_land, abs=0.01)
        assert l["disarm_after_on_ground_s"] == pytest.approx(disarm_land, abs=0.15)
        assert l["mode_after_disarm"] == "OFFBOARD" and l["heartbeat_after_disarm"] == (1, 0)
        assert l["height_m"] == pytest.approx(2.0, abs=0.05)
        assert l["vz_fast_median"] == pytest.approx(0.65, abs=0.03)  # "about 0.65 m/s"
        assert l["vz_final_median"] == pytest.approx(0.31, abs=0.02)  # "0.31 m/s for the last 0.7 m"
        assert l["vz_peak"] == pytest.approx(m["max_descent_speed_mps"], abs=0.01)


def test_disarm_in_air():
    d = ref.disarm_in_air()
    n, f = d["normal"], d["forced"]
    assert n["result"] == 1 and n["texts"][0][1:] == (2, "Disarming denied: not landed\t")
    assert n["armed_after"] and n["heartbeat_after"] == (129, 4)
    assert f["result"] == 0 and f["texts"][0][1:] == (6, "Disarmed by external command\t")
    assert not f["armed_after"] and f["mode_after"] == "OFFBOARD" and f["heartbeat_after"] == (1, 3)
    assert f["setpoints_after"] > 250  # the stream kept going; the motors stopped anyway
    meas = next(e["observed"]["free_fall"] for e in _events("measure") if "free_fall" in e["observed"])
    assert f["height_m"] == pytest.approx(meas["alt_at_force_disarm_m"], abs=0.02)
    assert f["free_fall_s"] == pytest.approx(meas["theoretical_fall_time_s"], abs=0.005)
    assert f["on_ground_s"] == pytest.approx(0.42, abs=0.02)  # before impact
    assert f["impact_s"] == pytest.approx(0.55, abs=0.03) and f["impact_s"] > f["on_ground_s"]
    assert f["peak_descent_mps"] == pytest.approx(3.8, abs=0.1)


def test_auto_disarm_preflight_and_offboard_entry():
    a = ref.auto_disarm_preflight()
    prflt = ref.parameters()["COM_DISARM_PRFLT"]
    assert a["result"] == 0 and a["armed_heartbeat"] == (157, 4)
    assert a["mode_armed"] == "AUTO.LOITER" and a["landed_state_armed"] == 1
    assert prflt < a["text_s"] < prflt + 1.2  # README: 11.1 s (wall) after arming
    entries = {e["scenario"]: e for e in ref.offboard_entry()}
    for s in ("5", "8", "11"):
        e = entries[s]
        assert e["mode_before"] == "AUTO.LOITER" and e["set_mode_result"] == 0
        assert 0.09 < e["to_current_mode_offboard_s"] < 0.12  # README: 0.11 s
        assert e["arm_result"] == 0 and e["heartbeat_armed"] == (129, 4)
        assert 0.045 < e["takeoff_text_s"] - e["armed_text_s"] < 0.07  # 50-65 ms
        assert e["in_air_s"] == pytest.approx(0.2, abs=0.01)
    assert entries["4"]["arm_result"] == 1  # no offboard signal


def test_rate_step_response():
    r = ref.rate_step_response()
    pulses = r["pulses"]
    assert len(pulses) == 3
    meas = next(e["observed"]["rate_loop_lag"] for e in _events("measure") if "rate_loop_lag" in e["observed"])
    for p, m in zip(pulses, meas):
        assert p["amplitude"] == 0.5
        assert p["t_off"] - p["t_on"] == pytest.approx(0.5 * RTF, abs=0.02)
        assert p["t_zero_end"] - p["t_off"] == pytest.approx(1.0 * RTF, abs=0.03)
        # the recorder's own analysis (its clock mapping differs by a few ms)
        assert p["xcorr_lag_s"] * 1e3 == pytest.approx(m["xcorr_px4_clock_ATTITUDE"]["lag_ms"], abs=5)
        assert abs(p["xcorr_lag_s"] - p["xcorr_lag_odometry_s"]) <= 0.003
        assert p["rise_t50_s"] * 1e3 == pytest.approx(m["rising_edge_ATTITUDE"]["t50_ms"], abs=8)
        assert p["rise_t90_s"] * 1e3 == pytest.approx(m["rising_edge_ATTITUDE"]["t90_ms"], abs=10)
        assert p["peak"] == pytest.approx(m["rising_edge_ATTITUDE"]["peak_rad_s"], abs=0.01)
        assert 0.05 < p["overshoot"] < 0.10  # +8 %
        fit = p["fopdt"]
        assert fit["dead_time_s"] == pytest.approx(m["fopdt_px4_clock_ATTITUDE"]["dead_time_ms"] * 1e-3, abs=0.008)
        assert fit["tau_s"] == pytest.approx(m["fopdt_px4_clock_ATTITUDE"]["tau_ms"] * 1e-3, rel=0.2)
        assert fit["gain"] == pytest.approx(m["fopdt_px4_clock_ATTITUDE"]["gain"], abs=0.03)


def test_hover_thrust():
    h = ref.hover_thrust()
    assert h["hover_thrust"] == pytest.approx(0.4901, abs=0.0005)  # README s.11
    assert h["hover_thrust"] == pytest.approx(1.0 * 9.80665 / 20.0, abs=0.001)  # m g / (4 x 5 N)
    assert h["sih_hover"] == pytest.approx(1.0 * 9.80665 / 20.0, abs=1e-6)
    assert h["window_s"] == pytest.approx(5.0, abs=0.05) and h["vz_mean"] == pytest.approx(0.01, abs=0.01)
    ol = h["open_loop"]
    assert ol["thrust"] == pytest.approx(0.4901, abs=1e-6) and ol["duration_s"] == pytest.approx(3.0 * RTF, abs=0.03)
    assert ol["dz_m"] == pytest.approx(0.026, abs=0.005) and ol["vz_end"] == pytest.approx(0.015, abs=0.01)
    s5 = h["hold_s5"]
    assert s5["thrust_mean"] == pytest.approx(0.4902, abs=0.0005) and s5["body_rates_max"] == 0.0
    assert s5["z_std"] == pytest.approx(0.017, abs=0.003)
    assert s5["horizontal_drift_m"] == pytest.approx(0.37, abs=0.03)


def test_scenario_labels_and_lookup():
    assert ref.scenario_matches("7b", "7") and ref.scenario_matches("4-recover", "4")
    assert not ref.scenario_matches("10", "1") and not ref.scenario_matches("11", "1")
    assert ref.recording_for("7c").stem == "s05_s06_s07_offboard_hover_loss_reenter_land"
    assert ref.recording_for("10").stem == ref.recording_for("1").stem
    with pytest.raises(KeyError):
        ref.recording_for("99")


def test_reference_data_is_in_the_repository(monkeypatch):
    monkeypatch.delenv(ref.ENV_DATA, raising=False)
    assert ref.data_dir() == ref.DEFAULT_DATA_DIR
    assert ref.DEFAULT_DATA_DIR.relative_to(Path(__file__).resolve().parents[2]).as_posix() == "tests/data/px4_reference"
    assert ref.missing_reason() is None
    assert set(ref.tlog_paths()) == {_stem_of(e["group"]) for e in ref.events()}


def _stem_of(group):
    return group.split("_", 1)[1]


def test_missing_data_is_an_error_naming_the_file(monkeypatch, tmp_path):
    monkeypatch.setenv(ref.ENV_DATA, str(tmp_path / "nowhere"))
    reason = ref.missing_reason()
    assert reason and str(tmp_path / "nowhere" / "events.json") in reason and ref.ENV_DATA in reason
    ref.events.cache_clear()
    try:
        with pytest.raises(ref.ReferenceDataMissing, match="events.json"):
            ref.events()
        with pytest.raises(FileNotFoundError, match="nowhere"):
            ref.recordings()
    finally:
        ref.events.cache_clear()
    monkeypatch.delenv(ref.ENV_DATA)
    with pytest.raises(ref.ReferenceDataMissing, match=r"s99_none\.tlog.*git restore"):
        ref.tlog_bytes("s99_none")


def test_override_directory_may_hold_plain_or_compressed_files(monkeypatch, tmp_path):
    stem = "s04_offboard_without_setpoints"
    raw = ref.tlog_bytes(stem)
    events = (ref.DEFAULT_DATA_DIR / "events.json").read_bytes()
    (tmp_path / "tlogs").mkdir()
    (tmp_path / "tlogs" / f"{stem}.tlog").write_bytes(raw)
    (tmp_path / "tlogs" / "s03_arm_default_mode.tlog.gz").write_bytes(gzip.compress(ref.tlog_bytes("s03_arm_default_mode")))
    (tmp_path / "events.json.xz").write_bytes(lzma.compress(events))
    monkeypatch.setenv(ref.ENV_DATA, str(tmp_path))
    assert ref.missing_reason() is None
    assert set(ref.tlog_paths()) == {stem, "s03_arm_default_mode"}
    assert ref.tlog_bytes(stem) == raw
    assert ref.tlog_bytes("s03_arm_default_mode") == ref._read(str(ref.DEFAULT_DATA_DIR / "tlogs" / "s03_arm_default_mode.tlog.xz"))
    plain = ref.Recording(tmp_path / "tlogs" / f"{stem}.tlog")
    packed = ref.Recording(ref.DEFAULT_DATA_DIR / "tlogs" / f"{stem}.tlog.xz")
    assert plain.stem == packed.stem == stem
    assert (plain.n_frames, plain.n_sent, plain.n_bad) == (packed.n_frames, packed.n_sent, packed.n_bad)


# =========================================================================== metric helpers


def test_step_metrics_on_a_first_order_step():
    theta, tau, amp = 0.04, 0.05, 0.5
    t = np.arange(-0.2, 1.5, 0.001)
    y = np.where(t > theta, amp * (1 - np.exp(-np.clip(t - theta, 0, None) / tau)), 0.0)
    t_off = 0.5  # and the fall: y(t_off) ~ amp, decaying after t_off + theta
    y_fall = np.where(t > t_off + theta, y[np.searchsorted(t, t_off + theta)] * np.exp(-np.clip(t - t_off - theta, 0, None) / tau), y)
    m = ref.step_metrics(0.0, t_off, amp, t, y_fall)
    for f, name in ((0.1, "t10"), (0.5, "t50"), (0.63, "t63"), (0.9, "t90")):
        assert m[f"rise_{name}_s"] == pytest.approx(theta - tau * math.log(1 - f), abs=2e-4)
    for f, name in ((0.1, "t10"), (0.5, "t50"), (0.9, "t90")):
        assert m[f"fall_{name}_s"] == pytest.approx(theta - tau * math.log(1 - f), abs=2e-3)
    assert m["overshoot"] == pytest.approx(0.0, abs=1e-3) and m["baseline"] == 0.0


def test_fopdt_fit_recovers_parameters():
    theta, tau, k, amp = 0.038, 0.051, 1.05, 0.5
    t = np.arange(-0.1, 0.5, 0.004)
    y = 0.01 + np.where(t > theta, k * amp * (1 - np.exp(-np.clip(t - theta, 0, None) / tau)), 0.0)
    fit = ref.fopdt_fit(0.0, 0.5, amp, t, y)
    assert fit["dead_time_s"] == pytest.approx(theta, abs=5e-4)
    assert fit["tau_s"] == pytest.approx(tau, rel=0.01) and fit["gain"] == pytest.approx(k, rel=0.005)


def test_xcorr_lag_of_a_delayed_copy():
    t_cmd = np.arange(0, 2, 0.01)
    u = np.where((t_cmd >= 0.5) & (t_cmd < 1.0), 0.5, 0.0)
    t = np.arange(0, 2, 0.008)
    y = np.where((t >= 0.5 + 0.081) & (t < 1.0 + 0.081), 0.5, 0.0)
    assert ref.xcorr_lag(t_cmd, u, t, y, 0.3, 1.8) == pytest.approx(0.081, abs=0.0045)


def test_px4_clock_interpolates_and_handles_a_stall():
    wall = [100.0, 100.1, 100.2, 160.2, 160.3]
    px4 = [1.0, 1.1, 1.2, 1.3, 1.4]
    clock = ref.PX4Clock(wall, px4, stamp_wall=[100.25, 130.0, 130.5], stamp_px4=[1.2, 1.212, 1.208])
    assert clock(100.05) == pytest.approx(1.05)
    assert clock(99.9) == pytest.approx(0.9)  # extrapolated at the median rate (1.0 here)
    assert clock.stalls == [(100.2, 160.2)]
    assert clock(120.0) == pytest.approx(1.2)  # newest stamp so far
    assert clock(131.0) == pytest.approx(1.212)  # running max of stamps
    assert clock(160.25) == pytest.approx(1.35)
    assert ref.valid_rate_setpoint(mavlink_common.MAVLink_set_attitude_target_message(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.5))
    assert not ref.valid_rate_setpoint(mavlink_common.MAVLink_set_attitude_target_message(0, 1, 1, 130, [1, 0, 0, 0], 0.3, 0, 0, 0.5))


# =========================================================================== harness


class _Sink:
    def __init__(self):
        self.last = b""

    def write(self, b):
        self.last = bytes(b)


class FakeAutopilot:
    """A tiny PX4-like autopilot: HEARTBEAT 1 Hz, ATTITUDE 50 Hz (rollspeed = last
    accepted body_roll_rate), COMMAND_ACK after ``ack_delay_s`` (results from a
    table; commands not in it are ignored), DO_SET_MODE / ARM_DISARM change state,
    a chunked STATUSTEXT on arming.  Pure: time only from the calls."""

    def __init__(self, ack_delay_s=0.005, results=None):
        self.ack_delay_s = ack_delay_s
        self.results = {176: 0, 400: 0, 511: 0} if results is None else results
        self._sink = _Sink()
        self.mav = mavlink_common.MAVLink(self._sink, srcSystem=1, srcComponent=1)
        self.parser = mavlink_common.MAVLink(None)
        self.inbox = []  # (t, msg)
        self.custom_mode = px4_custom_mode("AUTO.LOITER")
        self.armed = False
        self.rollspeed = 0.0
        self.t = 0.0
        self.queue = []  # (t, msg)
        self.next_hb, self.next_att = 0.0, 0.0
        self.advance_calls = []

    def _frame(self, msg):
        self.mav.send(msg)
        return self._sink.last

    def receive(self, data, t_s):
        assert t_s >= self.t - 1e-12, "receive() must not go back in time"
        for msg in self.parser.parse_buffer(data) or ():
            self.inbox.append((t_s, msg))
            name = msg.get_type()
            if name == "SET_ATTITUDE_TARGET" and ref.valid_rate_setpoint(msg):
                self.rollspeed = msg.body_roll_rate
            elif name == "COMMAND_LONG" and msg.command in self.results:
                res = self.results[msg.command]
                if res == 0 and msg.command == 176:
                    self.custom_mode = (int(msg.param2) << 16) | (int(msg.param3) << 24)
                if res == 0 and msg.command == 400:
                    self.armed = msg.param1 == 1
                    if self.armed:
                        for seq, text in enumerate(("Armed by external command, a long text that spl", "its\t")):
                            self.queue.append((t_s + self.ack_delay_s, self.mav.statustext_encode(6, text.encode(), 7, seq)))
                self.queue.append((t_s + self.ack_delay_s,
                                   self.mav.command_ack_encode(msg.command, res, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())))

    def advance(self, t_s):
        assert t_s > self.t
        self.advance_calls.append(t_s)
        out = []
        while self.next_hb <= t_s + 1e-12:
            base = 1 | (128 if self.armed else 0)
            out.append((self.next_hb, self._frame(self.mav.heartbeat_encode(2, 12, base, self.custom_mode, 4 if self.armed else 3))))
            self.next_hb += 1.0
        while self.next_att <= t_s + 1e-12:
            out.append((self.next_att, self._frame(self.mav.attitude_encode(int(round(self.next_att * 1000)), 0, 0, 0, self.rollspeed, 0, 0))))
            self.next_att = round(self.next_att + 0.02, 9)
        due = [q for q in self.queue if q[0] <= t_s + 1e-12]
        self.queue = [q for q in self.queue if q[0] > t_s + 1e-12]
        out += [(t, self._frame(m)) for t, m in due]
        out.sort(key=lambda x: x[0])
        self.t = t_s
        return out


def _inbox(ap, name):
    return [(t, m) for t, m in ap.inbox if m.get_type() == name]


def test_harness_heartbeat_and_time_loop():
    ap = FakeAutopilot()
    c = ScriptedCompanion(ap, step_s=0.002)
    c.run_until(10.0)
    assert c.t_s == pytest.approx(10.0)
    hbs = _inbox(ap, "HEARTBEAT")
    assert [round(t, 9) for t, _ in hbs] == [float(k) for k in range(10)]
    m = hbs[0][1]
    assert (m.type, m.autopilot, m.base_mode, m.custom_mode, m.system_status) == (6, 8, 0, 0, 4)
    assert (m.get_srcSystem(), m.get_srcComponent()) == (255, 190)
    assert np.allclose(np.diff(ap.advance_calls), 0.002)
    # advance(10.0) simulated (9.998, 10.0]: the fake's frames at 10.0 are in
    assert len(c.messages("HEARTBEAT")) == 11 and len(c.messages("ATTITUDE")) == 501
    assert c.rates(2.0, 8.0)["ATTITUDE"] == pytest.approx(50.0)
    assert c.mode == "AUTO.LOITER" and c.armed is False
    assert c.n_bad == 0 and c.unknown == {}


def test_harness_attitude_target_stream_from_callback():
    ap = FakeAutopilot()
    c = ScriptedCompanion(ap)
    seen = []

    def fields(t, latest):
        att = latest.get("ATTITUDE")
        seen.append((t, None if att is None else att.time_boot_ms))
        return {"body_roll_rate": 0.25, "body_pitch_rate": -0.1, "body_yaw_rate": 0.05, "thrust": 0.49}

    c.stream_attitude_target(fields, rate_hz=100.0, start_s=1.0, stop_s=3.0)
    c.run_until(4.0)
    sp = _inbox(ap, "SET_ATTITUDE_TARGET")
    assert len(sp) == 200
    assert np.allclose(np.diff([t for t, _ in sp]), 0.01) and sp[0][0] == pytest.approx(1.0)
    m = sp[0][1]
    assert (m.type_mask, list(m.q), m.target_system, m.target_component) == (128, [1.0, 0.0, 0.0, 0.0], 1, 1)
    assert (m.body_roll_rate, m.thrust) == (pytest.approx(0.25), pytest.approx(0.49))
    assert m.time_boot_ms == 1000
    # causality: the callback at t saw the newest ATTITUDE sent at or before t, never a later one
    for t, ms in seen:
        assert ms is not None and t - 0.02 - 1e-9 <= ms * 1e-3 <= t + 1e-9
    # the fake echoes the roll rate in ATTITUDE
    assert c.first_after("ATTITUDE", 1.05).msg.rollspeed == pytest.approx(0.25)
    assert c.first_after("ATTITUDE", 3.05).msg.rollspeed == pytest.approx(0.25)  # held after the stream stops


def test_harness_scripted_command_and_ack():
    ap = FakeAutopilot(ack_delay_s=0.005)
    c = ScriptedCompanion(ap)
    cmd = c.command_at(2.0, 176, *do_set_mode_params("OFFBOARD"))
    c.run_until(2.5)
    (t, m), = _inbox(ap, "COMMAND_LONG")
    assert t == pytest.approx(2.0) and (m.command, m.param1, m.param2, m.param3, m.confirmation) == (176, 1.0, 6.0, 0.0, 0)
    assert cmd.t_sent == pytest.approx(2.0) and cmd.result == 0 and cmd.latency_s == pytest.approx(0.005)
    assert c.first_after("HEARTBEAT", 2.001) is None  # the one at 2.0 s preceded the command
    c.run_until(3.01)
    assert c.mode == "OFFBOARD" and c.mode_changes() == [(0.0, "AUTO.LOITER"), (3.0, "OFFBOARD")]


def test_harness_command_timeout_and_arm_text():
    ap = FakeAutopilot(results={400: 0})
    c = ScriptedCompanion(ap)
    c.run_until(1.0)
    cmd = c.command(31999, timeout_s=0.5)  # the fake never answers
    assert cmd.result is None and cmd.ack is None and c.t_s == pytest.approx(1.5)
    arm = c.arm()
    assert arm.result == 0 and arm.latency_s == pytest.approx(0.005)
    assert c.t_s < 1.52  # returned as soon as the ACK arrived
    c.run_for(1.0)
    assert c.armed
    (t, sev, text), = c.statustexts()
    assert 1.5 < t < 1.52
    assert text == "Armed by external command, a long text that splits\t" and sev == 6


def test_harness_wait_for_and_first_after():
    ap = FakeAutopilot()
    c = ScriptedCompanion(ap)
    r = c.wait_for(lambda r: r.msg.time_boot_ms >= 3000, timeout_s=5.0, name="ATTITUDE")
    assert r is not None and r.t_s == pytest.approx(3.0) and c.t_s <= 3.0 + 0.002 + 1e-9
    assert c.wait_for(lambda r: False, timeout_s=0.1) is None and c.t_s == pytest.approx(r.t_s + 0.1, abs=0.003)
    f = c.first_after("ATTITUDE", 1.01, lambda m: m.time_boot_ms % 100 == 0)
    assert f.t_s == pytest.approx(1.1)
    assert c.first_after("ATTITUDE", 100.0) is None
    assert all(a.t_s <= b.t_s for a, b in zip(c.messages(), c.messages()[1:]))


def test_harness_is_deterministic():
    def run():
        ap = FakeAutopilot()
        c = ScriptedCompanion(ap)
        c.stream_attitude_target(lambda t, latest: {"body_roll_rate": math.sin(t), "thrust": 0.5}, start_s=0.5)
        c.command_at(1.0, 400, 1)
        c.run_until(2.0)
        return [(t, m.get_msgbuf()) for t, m in ap.inbox]

    assert run() == run()


def test_harness_counts_undecodable_frames():
    class Junk:
        def receive(self, data, t_s):
            pass

        def advance(self, t_s):
            return [(t_s, b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00" + bytes(11))]  # HEARTBEAT with a bad CRC

    c = ScriptedCompanion(Junk(), heartbeat_hz=None)
    c.run_until(0.01)
    assert c.n_bad == 5 and c.received == []


@settings(max_examples=200, deadline=None)
@given(main=st.sampled_from(sorted(PX4_MAIN_MODES)), sub=st.sampled_from(sorted(PX4_AUTO_SUB_MODES)))
def test_mode_encoding_roundtrip(main, sub):
    sub = sub if main == 4 else 0
    cm = (main << 16) | (sub << 24)  # PX4: custom_mode = main << 16 | sub << 24
    name = px4_mode_name(cm)
    assert px4_custom_mode(name) == cm
    assert do_set_mode_params(name) == (1.0, float(main), float(sub))


def test_mode_names_known_values():
    assert px4_mode_name(393216) == "OFFBOARD"
    assert px4_mode_name(0x05040000) == "AUTO.RTL" and px4_mode_name(0x06040000) == "AUTO.LAND"
    assert px4_mode_name(0) == "MODE(0.0)"
    with pytest.raises(ValueError):
        px4_custom_mode("AUTO.NOPE")


class ReplayAutopilot:
    """Emits the recorded PX4 frames of one run at their PX4 times; ignores input."""

    def __init__(self, frames):
        self.frames, self.i = frames, 0

    def receive(self, data, t_s):
        pass

    def advance(self, t_s):
        out = []
        while self.i < len(self.frames) and self.frames[self.i][0] <= t_s:
            out.append(self.frames[self.i])
            self.i += 1
        return out


def test_harness_decodes_recorded_px4_frames_like_the_reference():
    rec = ref.recording_for("3")
    frames = ref.px4_frames(rec.stem)
    c = ScriptedCompanion(ReplayAutopilot(frames), step_s=0.004, t0_s=0.0, heartbeat_hz=None)
    c.run_until(frames[-1][0] + 0.01)
    assert len(c.received) == rec.n_from_px4 and c.n_bad == 0
    assert c.unknown == dict(rec.unknown)
    texts = [t for _, _, t in c.statustexts()]
    assert texts == [t["text"] for t in ref.statustexts() if t["stem"] == rec.stem]
    assert [m for _, m in c.mode_changes()] == ["AUTO.LOITER"]
    t0, t1 = 8.0, 16.0
    w0 = float(np.interp(t0, rec.clock.p, rec.clock.w))
    w1 = float(np.interp(t1, rec.clock.p, rec.clock.w))
    want = ref.stream_rates(rec, w0, w1)
    got = c.rates(t0, t1)
    for name in ("ATTITUDE", "HEARTBEAT", "LOCAL_POSITION_NED", "ODOMETRY"):
        assert got[name] == pytest.approx(want[name], rel=0.02), name


def test_tolerance_rule():
    assert ref.within("stream_rate_hz", 102.9, 100.0) and not ref.within("stream_rate_hz", 103.1, 100.0)
    assert ref.within("ack_latency_s", 0.015, 0.006) and not ref.within("ack_latency_s", 0.017, 0.006)
    assert all(set(t) == {"abs", "rel"} and t["abs"] >= 0 and t["rel"] >= 0 for t in ref.TOLERANCES.values())
