"""sitl_mock replayed through the recorded PX4 command sequences, compared with what real PX4 did.

Every test drives a fresh ``SitlMock("sih_quadx")`` (the recorded airframe) with
the scripted companion (the recorder's own behaviour: 1 Hz GCS HEARTBEAT, 100 Hz
SET_ATTITUDE_TARGET with type_mask 128 and the recorder's altitude loop) and
compares the answers, modes and timings with the facts in ``reference.py``,
using its tolerance policy (``reference.TOLERANCES``).
"""

from __future__ import annotations

import math

import pytest

from sitl_mock.sim import SitlMock
from sitl_mock.streams import DEFAULT_RATES_HZ

from . import reference as ref
from .companion import ScriptedCompanion

BOOT_READY_S = 5.5  # after STANDBY (rec. §1: 4.3-5.3 s)


def _companion(scenario=None, **kw) -> ScriptedCompanion:
    return ScriptedCompanion(SitlMock("sih_quadx", scenario, seed=0), **kw)


def _altitude_loop(z_sp_of_t, hover=0.4901):
    """The recorder's setpoint: thrust = hover + 0.2 (z - z_sp) + 0.16 vz over the tilt; p = -2 roll, q = -2 pitch."""

    def fields(t, latest):
        lp, att = latest.get("LOCAL_POSITION_NED"), latest.get("ATTITUDE")
        z, vz = (lp.z, lp.vz) if lp else (0.0, 0.0)
        roll, pitch = (att.roll, att.pitch) if att else (0.0, 0.0)
        thrust = (hover + 0.2 * (z - z_sp_of_t(t)) + 0.16 * vz) / max(math.cos(roll) * math.cos(pitch), 0.5)
        return dict(body_roll_rate=-2.0 * roll, body_pitch_rate=-2.0 * pitch, thrust=min(max(thrust, 0.1), 0.85))

    return fields


def _airborne(c: ScriptedCompanion, height_m: float = 2.0, hold_s: float = 3.0) -> float:
    """Stream 1 s, OFFBOARD, arm, climb at 1 m/s to ``height_m``, hold; returns the arm time."""
    c.run_until(BOOT_READY_S - 1.0)
    t_arm = BOOT_READY_S + 0.5
    c.stream_attitude_target(_altitude_loop(lambda t: -min(height_m, max(0.0, t - t_arm))), start_s=c.t_s)
    c.run_until(BOOT_READY_S)
    assert c.set_mode("OFFBOARD").result == 0
    c.run_until(t_arm)
    assert c.arm().result == 0
    c.run_for(height_m + 2.0 + hold_s)
    return t_arm


def _texts_after(c, t0):
    return [(t - t0, text) for t, _, text in c.statustexts() if t >= t0]


def test_boot_heartbeat_mode_and_standby_time():
    c = _companion()
    c.run_until(6.0)
    hbs = c.messages("HEARTBEAT")
    first = hbs[0].msg
    assert (first.type, first.autopilot, first.mavlink_version) == (2, 12, 3)
    assert [first.base_mode] == ref.heartbeat_fields()["base_mode_by_state"][("AUTO.LOITER", False)]
    assert c.mode == "AUTO.LOITER" and c.armed is False
    standby = next(r.t_s for r in hbs if r.msg.system_status == 3)
    assert 4.3 <= standby <= 5.3 + 1.0  # rec. §1; HEARTBEAT 1 Hz phase
    assert c.latest["EXTENDED_SYS_STATE"].landed_state == 1


def test_idle_stream_rates_match_recording():
    c = _companion()
    c.run_until(12.0)
    ours = c.rates(2.0, 12.0)
    recorded = ref.stream_rates_idle()
    compared = 0
    for name in DEFAULT_RATES_HZ:
        if name == "RC_CHANNELS":  # no RC in the recording (and none by default in the mock)
            assert name not in ours
            continue
        assert name in recorded, f"{name} is not a PX4 default stream"
        tol = max(0.03 * recorded[name], 1.0 / 10.0)  # +-1 message over the 10 s window
        assert abs(ours[name] - recorded[name]) <= tol, (name, ours[name], recorded[name])
        compared += 1
    assert compared >= 15
    # streams PX4 sends that sitl_mock deliberately does not emulate (no companion of nrd's needs them)
    not_emulated = set(recorded) - set(ours)
    assert not_emulated <= {"CURRENT_MODE", "DISTANCE_SENSOR", "ESTIMATOR_STATUS", "GNSS_INTEGRITY", "GPS_RAW_INT",
                            "MISSION_CURRENT", "OPEN_DRONE_ID_LOCATION", "OPEN_DRONE_ID_SYSTEM", "PING",
                            "SCALED_PRESSURE", "SERVO_OUTPUT_RAW", "VIBRATION"} | {n for n in recorded
                                                                                   if n.startswith("UNKNOWN_")}


def test_set_message_interval_answers_and_effects():
    c = _companion()
    c.run_until(BOOT_READY_S)
    expected = {(e["params"][0], e["params"][1]): e["result"] for e in ref.ack_results()
                if e["command"] == 511 and e["scenario"] == "2"}
    for (msg_id, interval), result in expected.items():
        cmd = c.command(511, msg_id, interval)
        assert cmd.result == result, (msg_id, interval)
        assert cmd.latency_s <= 0.015 + 0.01
    c.command(511, 331, 10000)
    t0 = c.t_s
    c.run_for(3.0)
    assert abs(c.rates(t0 + 0.5, t0 + 3.0)["ODOMETRY"] - 100.0) <= 1.0
    stamps = [r.msg.time_usec for r in c.messages("ODOMETRY") if r.t_s > t0 + 0.5]
    gaps = {round((b - a) / 1000) for a, b in zip(stamps, stamps[1:])}
    assert gaps <= {8, 16}  # rec. §2: 8/16 ms apart
    assert abs(c.rates(t0 + 0.5, t0 + 3.0)["HEARTBEAT"] - 1.0) <= 0.5  # HEARTBEAT refused: stays at 1 Hz
    cmd = c.command(510, 331)
    assert cmd.result == 0 and c.latest["MESSAGE_INTERVAL"].interval_us == 10000


def test_arm_before_standby_and_preflight_auto_disarm():
    c = _companion()
    c.run_until(1.3)
    assert c.arm().result == 1  # rec. §3: TEMPORARILY_REJECTED while UNINIT
    c.run_until(BOOT_READY_S)
    cmd = c.arm()
    assert cmd.result == 0 and c.mode == "AUTO.LOITER"
    c.run_for(1.5)
    assert c.armed is True and c.latest["HEARTBEAT"].base_mode == 157
    c.run_for(11.0)
    texts = _texts_after(c, cmd.t_sent)
    assert any(t == "Arming denied: Resolve system health failures first\t" for _, t in _texts_after(c, 0.0))
    disarm = next(t for t, text in texts if text == "Disarmed by auto preflight disarming\t")
    assert ref.within("parameter_timing_s", disarm, ref.auto_disarm_preflight()["text_s"])


def test_offboard_without_setpoints_then_arm_refused():
    c = _companion()
    c.run_until(BOOT_READY_S)
    assert c.set_mode("OFFBOARD").result == 0  # rec. §4a
    c.run_for(1.2)
    assert c.mode == "OFFBOARD" and c.latest["HEARTBEAT"].system_status == 0  # rec. §4b: UNINIT without signal
    assert c.arm().result == 1


def test_offboard_entry_climb_and_hover_thrust():
    c = _companion()
    t_arm = _airborne(c, 2.0, hold_s=6.0)
    texts = _texts_after(c, t_arm)
    armed_t = next(t for t, s in texts if s == "Armed by external command\t")
    takeoff_t = next(t for t, s in texts if s == "Takeoff detected\t")
    assert 0.0 <= takeoff_t - armed_t <= 0.2  # rec. §5: 50-65 ms later
    assert c.latest["HEARTBEAT"].base_mode == 129 and c.latest["HEARTBEAT"].system_status == 4
    assert c.latest["EXTENDED_SYS_STATE"].landed_state == 2
    sent = [m for t, m in c.sent if m.get_type() == "SET_ATTITUDE_TARGET" and t > c.t_s - 4.0]
    mean_thrust = sum(m.thrust for m in sent) / len(sent)
    assert ref.within("hover_thrust", mean_thrust, ref.hover_thrust()["hover_thrust"])
    zs = [r.msg.z for r in c.messages("LOCAL_POSITION_NED") if r.t_s > c.t_s - 4.0]
    assert abs(sum(zs) / len(zs) + 2.0) < 0.05


def test_offboard_loss_failsafe_and_return_to_offboard():
    c = _companion()
    _airborne(c, 2.0, hold_s=2.0)
    c.stop_stream("SET_ATTITUDE_TARGET")
    t_last = max(t for t, m in c.sent if m.get_type() == "SET_ATTITUDE_TARGET")
    c.run_for(1.5)
    rec = ref.failsafe_timing()[0]
    texts = _texts_after(c, t_last)
    t_fs = next(t for t, s in texts if s == "Failsafe activated\t")
    assert ref.within("parameter_timing_s", t_fs, rec["failsafe_text_s"])
    c.run_for(1.2)
    assert c.mode == "AUTO.RTL"
    hb = c.latest["HEARTBEAT"]
    assert [hb.base_mode, hb.system_status] == list(rec["rtl_heartbeat"])
    assert c.latest["EXTENDED_SYS_STATE"].landed_state == 4
    t_resume = c.t_s
    c.stream_attitude_target(_altitude_loop(lambda t: -2.0), start_s=t_resume)
    c.run_for(1.5)
    assert c.mode == "OFFBOARD" and c.latest["EXTENDED_SYS_STATE"].landed_state == 2  # rec. §7b


def test_nav_land_timings():
    c = _companion()
    _airborne(c, 2.0, hold_s=2.0)
    cmd = c.command(21, 0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan"))
    rec = ref.land_timing()[0]
    assert cmd.result == rec["result"] == 0
    c.run_for(12.0)
    t0 = cmd.t_sent
    texts = _texts_after(c, t0)
    assert texts[0][1] == "Landing at current position\t"
    detected = next(t for t, s in texts if s == "Landing detected\t")
    disarmed = next(t for t, s in texts if s == "Disarmed by landing\t")
    assert ref.within("event_time_s", detected, rec["landing_detected_s"])
    assert ref.within("parameter_timing_s", disarmed - detected, rec["disarm_after_landing_detected_s"])
    z = [(r.t_s - t0, r.msg.z) for r in c.messages("LOCAL_POSITION_NED") if r.t_s > t0]
    touchdown = next(t for t, zz in z if zz > -0.02)
    assert ref.within("event_time_s", touchdown, rec["touchdown_s"])
    assert c.mode == rec["mode_after_disarm"] == "OFFBOARD" and c.armed is False


def test_disarm_in_air_refused_then_forced_free_fall():
    c = _companion()
    _airborne(c, 1.0, hold_s=2.0)
    rec = ref.disarm_in_air()
    assert c.arm(False).result == rec["normal"]["result"] == 1
    assert any(s == "Disarming denied: not landed\t" for _, s in _texts_after(c, c.t_s - 0.5))
    cmd = c.arm(False, force=True)
    assert cmd.result == rec["forced"]["result"] == 0
    t0 = cmd.t_sent
    c.run_for(2.0)
    on_ground = next(r.t_s - t0 for r in c.messages("EXTENDED_SYS_STATE") if r.t_s > t0 and r.msg.landed_state == 1)
    assert ref.within("landed_state_s", on_ground, rec["forced"]["on_ground_s"])
    impact = next(r.t_s - t0 for r in c.messages("LOCAL_POSITION_NED") if r.t_s > t0 and r.msg.z > -0.01)
    assert ref.within("event_time_s", impact, rec["forced"]["impact_s"])
    assert c.mode == "OFFBOARD"


def test_wrong_targets_are_ignored_and_unknown_commands_unsupported():
    c = _companion()
    c.run_until(BOOT_READY_S)
    assert c.command(512, 148, target=(42, 1), timeout_s=0.5).ack is None
    assert c.command(512, 148, target=(1, 99), timeout_s=0.5).ack is None
    assert c.command(176, 1, 4, 3, target=(42, 1), timeout_s=0.5).ack is None
    assert not c.messages("COMMAND_ACK") and "AUTOPILOT_VERSION" not in c.latest
    t0 = c.t_s
    c.command(512, 148, target=(0, 0))  # the harness pairs ACKs by command id: read the ACK itself
    ack = c.first_after("COMMAND_ACK", t0, lambda m: m.command == 512)
    assert ack is not None and ack.msg.result == 0 and "AUTOPILOT_VERSION" in c.latest
    assert c.latest["AUTOPILOT_VERSION"].capabilities == 59647
    assert c.command(31999).result == 3


def test_type_mask_130_is_dropped_entirely():
    c = _companion()
    _airborne(c, 2.0, hold_s=1.0)
    c.stop_stream("SET_ATTITUDE_TARGET")
    t0 = c.t_s
    c.stream("BAD", lambda t, latest: c.attitude_target(t, body_roll_rate=0.3, thrust=0.49, type_mask=130), 100.0,
             start_s=t0, stop_s=t0 + 2.5)
    c.run_for(0.9)
    assert c.mode == "OFFBOARD"
    assert abs(c.latest["ATTITUDE"].rollspeed) < 0.02  # the last valid setpoint (zero rates) is held
    c.run_for(1.6)
    texts = _texts_after(c, t0)
    t_fs = next(t for t, s in texts if s == "Failsafe activated\t")
    assert abs(t_fs - 1.03) <= 0.1  # rec. §9: 1.03 s
    assert c.mode == "AUTO.RTL"


def test_timesync_reply():
    c = _companion()
    c.run_until(2.0)
    ts1 = 123456789
    c.send(c.mav.timesync_encode(0, ts1))
    c.run_for(0.01)
    replies = [r for r in c.messages("TIMESYNC") if r.msg.ts1 == ts1]
    assert len(replies) == 1
    tc1 = replies[0].msg.tc1
    assert tc1 % 4_000_000 == 0 and abs(tc1 * 1e-9 - replies[0].t_s) < 0.01  # PX4 boot ns on the 4 ms grid
    own = [r for r in c.messages("TIMESYNC") if r.msg.tc1 == 0]
    assert len(own) >= 15  # PX4's own 10 Hz requests


def test_parameters_read_back_as_recorded():
    c = _companion()
    c.run_until(BOOT_READY_S)
    recorded = ref.parameters()
    for name in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_FAIL_ACT_T", "COM_DISARM_LAND", "COM_DISARM_PRFLT",
                 "COM_RC_IN_MODE", "NAV_RCL_ACT", "NAV_DLL_ACT", "COM_ARM_WO_GPS", "MPC_LAND_SPEED", "MPC_THR_HOVER"):
        c.send(c.mav.param_request_read_encode(1, 1, name.encode(), -1))
        c.run_for(0.02)
        pv = [r.msg for r in c.messages("PARAM_VALUE") if r.msg.param_id == name]
        assert pv, name
        value = pv[-1].param_value
        if pv[-1].param_type == 6:
            import struct

            value = struct.unpack("<i", struct.pack("<f", value))[0]
        assert value == pytest.approx(recorded[name], rel=1e-6), name
    c.send(c.mav.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1))
    c.run_for(0.02)
    assert c.messages("PARAM_ERROR") and c.messages("PARAM_ERROR")[-1].msg.error == 1


def test_odometry_frames_match_recording():
    """frame_id / child_frame_id / estimator_type of ODOMETRY as real PX4 sends them (velocity in NED)."""
    from pymavlink.dialects.v20 import development

    mav = development.MAVLink(None)
    mav.robust_parsing = True
    recorded = None
    for _, frame in ref.px4_frames("s05_s06_s07_offboard_hover_loss_reenter_land"):
        for m in mav.parse_buffer(frame) or []:
            if m.get_type() == "ODOMETRY":
                recorded = m
                break
        if recorded is not None:
            break
    c = _companion()
    c.run_until(1.0)
    ours = c.latest["ODOMETRY"]
    assert (ours.frame_id, ours.child_frame_id, ours.estimator_type) == \
        (recorded.frame_id, recorded.child_frame_id, recorded.estimator_type)
