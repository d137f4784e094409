"""sitl_mock's commander against PX4's rules and the recorded timings (rec. = px4_reference README)."""

import pytest

from nrd.link.mavlink_ids import FORCE_DISARM_MAGIC, MavResult
from nrd.link.px4_modes import custom_mode
from sitl_mock.commander import LANDED, LOITER, MAV_STATE, OFFBOARD, RTL, Ack, Commander, CommanderParams, Text

SRC = (255, 190)


def texts(c):
    return [e.text for e in c.drain() if isinstance(e, Text)]


def acks(events):
    return [e.result for e in events if isinstance(e, Ack)]


def run(c, t0, t1, on_ground, signal=False, dt=0.002):
    t = t0
    while t < t1 - 1e-12:
        t += dt
        if signal:
            c.on_offboard_signal(t)
        c.update(t, on_ground(t) if callable(on_ground) else on_ground)
    return t


def test_boot_state_matches_recording():
    c = Commander()
    assert c.nav_state == LOITER and c.custom_mode == 0x03040000 and c.base_mode == 29
    assert c.system_status(1.0) == MAV_STATE["UNINIT"] and c.system_status(5.0) == MAV_STATE["STANDBY"]
    assert c.landed_state == LANDED["ON_GROUND"]


def test_arm_before_standby_is_temporarily_rejected():
    c = Commander()
    assert c.on_command(400, (1,), SRC, 1.3) == MavResult.TEMPORARILY_REJECTED
    assert "Arming denied: Resolve system health failures first\t" in texts(c)
    assert not c.armed


def test_arm_in_loiter_then_preflight_disarm_after_11_s():
    c = Commander()
    assert c.on_command(400, (1,), SRC, 10.0) == 0
    assert c.base_mode == 157 and c.system_status(10.0) == MAV_STATE["ACTIVE"]
    assert texts(c) == ["Armed by external command\t"]
    run(c, 10.0, 20.98, on_ground=True)
    assert c.armed
    run(c, 20.98, 21.1, on_ground=True)
    assert not c.armed and "Disarmed by auto preflight disarming\t" in texts(c)


def test_offboard_without_signal_accepted_disarmed_but_arming_refused():
    c = Commander()
    assert c.on_command(176, (1, 6, 0), SRC, 6.0) == 0
    assert c.nav_state == OFFBOARD and c.base_mode == 1
    assert c.system_status(6.0) == MAV_STATE["UNINIT"]  # rec. §4b
    assert c.on_command(400, (1,), SRC, 6.1) == MavResult.TEMPORARILY_REJECTED
    c.on_offboard_signal(6.2)
    assert c.system_status(6.2) == MAV_STATE["STANDBY"]
    assert c.on_command(400, (1,), SRC, 6.3) == 0 and c.base_mode == 129


def _flying_offboard():
    c = Commander()
    run(c, 5.0, 6.0, on_ground=True, signal=True)
    assert c.on_command(176, (1, 6, 0), SRC, 6.0) == 0
    assert c.on_command(400, (1,), SRC, 6.0) == 0
    run(c, 6.0, 8.0, on_ground=lambda t: t < 6.2, signal=True)
    assert c.landed_state == LANDED["IN_AIR"]
    assert "Takeoff detected\t" in texts(c)
    return c


def test_offboard_loss_failsafe_timing_and_resume():
    c = _flying_offboard()
    last = 8.0
    run(c, last, last + 1.09, on_ground=False)
    assert c.nav_state == OFFBOARD
    run(c, last + 1.09, last + 1.12, on_ground=False)
    assert "Failsafe activated\t" in texts(c)  # rec. §6: 1.10 s
    run(c, last + 1.12, last + 1.20, on_ground=False)
    assert c.nav_state == RTL and c.system_status(last + 1.2) == MAV_STATE["CRITICAL"]  # rec. §6: 1.19 s
    assert c.base_mode == 157 and c.landed_state == LANDED["LANDING"]
    resume = last + 2.7
    c.on_offboard_signal(resume)
    run(c, resume, resume + 0.09, on_ground=False, signal=True)
    assert c.nav_state == RTL
    run(c, resume + 0.09, resume + 0.12, on_ground=False, signal=True)
    assert c.nav_state == OFFBOARD and c.landed_state == LANDED["IN_AIR"]  # rec. §7b: 0.11 s
    assert c.system_status(resume + 0.12) == MAV_STATE["ACTIVE"]


def test_nav_land_detect_and_disarm_then_back_to_offboard():
    c = _flying_offboard()
    assert c.on_command(21, (0, 0, 0, float("nan")), SRC, 8.0) == 0
    assert "Landing at current position\t" in texts(c)
    touchdown = 13.1
    run(c, 8.0, touchdown, on_ground=False, signal=True)
    assert c.landed_state == LANDED["LANDING"]
    run(c, touchdown, touchdown + 1.85, on_ground=True, signal=True)
    assert c.landed_state == LANDED["LANDING"]
    run(c, touchdown + 1.85, touchdown + 1.95, on_ground=True, signal=True)
    assert c.landed_state == LANDED["ON_GROUND"] and "Landing detected\t" in texts(c)
    run(c, touchdown + 1.95, touchdown + 3.95, on_ground=True, signal=True)
    assert not c.armed and "Disarmed by landing\t" in texts(c)
    assert c.nav_state == OFFBOARD and c.base_mode == 1


def test_disarm_in_air_needs_force():
    c = _flying_offboard()
    assert c.on_command(400, (0, 0), SRC, 8.0) == MavResult.TEMPORARILY_REJECTED
    assert "Disarming denied: not landed\t" in texts(c) and c.armed
    assert c.on_command(400, (0, FORCE_DISARM_MAGIC), SRC, 8.01) == 0
    assert not c.armed and "Disarmed by external command\t" in texts(c)
    assert c.nav_state == OFFBOARD
    run(c, 8.01, 8.4, on_ground=False, signal=True)
    assert c.landed_state != LANDED["ON_GROUND"]
    run(c, 8.4, 8.45, on_ground=False, signal=True)
    assert c.landed_state == LANDED["ON_GROUND"]  # rec. §8: 0.42 s, before impact


def test_mode_rules():
    c = Commander()
    assert c.on_command(176, (1, 4, 6), SRC, 6.0) == 0 and c.custom_mode == custom_mode(4, 6)
    assert c.on_command(176, (1, 9, 0), SRC, 6.0) == MavResult.DENIED
    assert c.on_command(176, (0, 6, 0), SRC, 6.0) == MavResult.DENIED
    assert c.on_command(176, (1, 1, 0), SRC, 6.0) == MavResult.TEMPORARILY_REJECTED  # manual needs RC
    assert Commander(CommanderParams(rc_present=True)).on_command(176, (1, 1, 0), SRC, 6.0) == 0
    assert c.on_command(31999, (), SRC, 6.0) is None  # not a commander command: the caller answers UNSUPPORTED
    armed = _flying_offboard()
    run(armed, 8.0, 10.0, on_ground=False)  # stale signal -> failsafe
    assert armed.on_command(176, (1, 6, 0), SRC, 10.0) == MavResult.TEMPORARILY_REJECTED


@pytest.mark.parametrize("action,mode", [("land", (4, 6)), ("hold", (4, 3)), ("position", (3, 0))])
def test_configurable_loss_action(action, mode):
    c = Commander(CommanderParams(offboard_loss_action=action))
    run(c, 5.0, 6.0, on_ground=True, signal=True)
    c.on_command(176, (1, 6, 0), SRC, 6.0)
    c.on_command(400, (1,), SRC, 6.0)
    run(c, 6.0, 7.0, on_ground=lambda t: t < 6.2, signal=True)
    run(c, 7.0, 8.5, on_ground=False)
    assert c.nav_state == mode


def test_forced_rejections_for_scenarios():
    c = Commander()
    c.force_results(arm=MavResult.DENIED, mode=MavResult.TEMPORARILY_REJECTED)
    assert c.on_command(400, (1,), SRC, 10.0) == MavResult.DENIED
    assert c.on_command(176, (1, 6, 0), SRC, 10.0) == MavResult.TEMPORARILY_REJECTED
    events = c.drain()
    assert acks(events) == [2, 1] and all(e.target_system == 255 for e in events if isinstance(e, Ack))
