"""The mission state machine alone, with a scripted vehicle and command answers (pure, no simulator)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from nrd.flight.mission import Mission, MissionTimes, Phase
from nrd.trajectories import make_trajectory


class Handle:
    def __init__(self, result=None):
        self.result, self.done, self.failed_reason = result, result is not None, None


class FakeVehicle:
    def __init__(self):
        self.target_system = 1
        self.heartbeat = SimpleNamespace(system_status=3, mode_name="AUTO.LOITER", armed=False)
        self.pose = SimpleNamespace(pos_ned_m=(0.0, 0.0, 0.0), quat_wxyz=(1.0, 0.0, 0.0, 0.0), t_recv=0.0)
        self.landed_state = SimpleNamespace(on_ground=True)

    def age(self, name, t=None):
        return 0.01

    def rate_hz(self, name="pose", t=None):
        return 100.0


def _mission(answers):
    sent = []

    def send(cmd, *params):
        sent.append((cmd, params))
        return Handle(answers.get(cmd))

    m = Mission(make_trajectory("hover"), MissionTimes(duration_s=2.0, command_timeout_s=1.0), send)
    return m, sent


def _run(m, v, t0, t1, dt=0.01, hook=None):
    t = t0
    while t < t1 and not m.finished:
        if hook:
            hook(t, v)
        m.step(t, v)
        t = round(t + dt, 6)
    return t


def test_refused_offboard_ends_with_px4_answer():
    m, sent = _mission({176: 1})
    v = FakeVehicle()
    _run(m, v, 0.0, 5.0)
    assert m.finished and m.outcome == "aborted" and "TEMPORARILY_REJECTED" in m.abort_reason
    assert [c for c, _ in sent] == [176]


def test_no_ack_times_out_with_a_named_reason():
    m, sent = _mission({})
    v = FakeVehicle()
    _run(m, v, 0.0, 5.0)
    assert m.finished and "no COMMAND_ACK within 1 s" in m.abort_reason


def test_stop_while_armed_on_the_ground_disarms():
    m, sent = _mission({176: 0})
    v = FakeVehicle()

    def hook(t, v):
        if m.phase == Phase.ARM:
            v.heartbeat.mode_name = "OFFBOARD"

    v.heartbeat.mode_name = "OFFBOARD"
    _run(m, v, 0.0, 1.3, hook=hook)
    assert m.phase == Phase.ARM
    m.request_stop(1.3, "SIGTERM received")
    assert m.phase == Phase.DISARM and sent[-1] == (400, (0.0, 0.0))
    v.heartbeat.armed = False  # PX4's next HEARTBEAT
    _run(m, v, 1.31, 2.0)
    assert m.finished and m.events[-1][3] == "disarm on the ground confirmed by a HEARTBEAT"


def test_full_mission_to_disarm_with_a_cooperative_vehicle():
    m, sent = _mission({176: 0, 400: 0, 21: 0})
    v = FakeVehicle()

    def hook(t, v):
        if m.phase == Phase.OFFBOARD:
            v.heartbeat.mode_name = "OFFBOARD"
        if m.phase == Phase.ARM:
            v.heartbeat.armed = True
        if m.phase == Phase.TAKEOFF:
            v.landed_state.on_ground = False
        if m.phase == Phase.LAND and any(c == 21 for c, _ in sent):
            v.heartbeat.mode_name = "AUTO.LAND"  # PX4 confirms NAV_LAND in its next HEARTBEAT
        if m.phase == Phase.WAIT_LANDED:
            v.landed_state.on_ground = True
            if any(c == 400 and p[0] == 0.0 for c, p in sent):
                v.heartbeat.armed = False

    _run(m, v, 0.0, 60.0, hook=hook)
    assert m.outcome == "completed"
    assert [c for c, _ in sent] == [176, 400, 21, 400]
    phases = [e[2] for e in m.events if e[1] == "phase"]
    assert phases[:8] == [Phase.WAIT_POSE, Phase.STREAM, Phase.OFFBOARD, Phase.ARM, Phase.TAKEOFF, Phase.SETTLE,
                          Phase.TRACK, Phase.RETURN]


def test_reference_is_continuous_across_phases():
    m, _ = _mission({})
    from nrd.flight.mission import MissionReference

    ref = MissionReference(make_trajectory("circle_horizontal"), 10.0, (0.0, 0.0, 0.0), 0.0, m.times)
    import numpy as np

    for t_b in (ref.t_settle, ref.t_track, ref.t_return):
        a, b = ref.sample(t_b - 1e-6), ref.sample(t_b + 1e-6)
        assert np.allclose(a.pos_ned_m, b.pos_ned_m, atol=1e-4) and np.allclose(a.vel_ned_mps, b.vel_ned_mps, atol=1e-3)
    assert np.allclose(ref.sample(10.0).pos_ned_m, (0.0, 0.0, 0.0))
    assert np.allclose(ref.sample(ref.t_end).pos_ned_m, ref.start_ned_m, atol=1e-9)


# --- a vehicle found armed / in the air (issue #14) ------------------------------------------------------------------


def _flying(v, mode="POSCTL"):
    v.heartbeat.armed, v.heartbeat.mode_name = True, mode
    v.landed_state = SimpleNamespace(on_ground=False, name="IN_AIR")
    v.pose = SimpleNamespace(pos_ned_m=(0.5, -0.2, -2.0), quat_wxyz=(1.0, 0.0, 0.0, 0.0), t_recv=0.0)


def test_armed_by_someone_else_while_streaming_is_refused_with_nothing_sent():
    m, sent = _mission({176: 0, 400: 0})
    v = FakeVehicle()

    def hook(t, v):
        if m.phase == Phase.STREAM and t > 0.5:
            _flying(v)

    _run(m, v, 0.0, 5.0, hook=hook)
    assert m.finished and m.outcome == "aborted" and sent == []
    assert "already armed and in air (mode POSCTL)" in m.abort_reason and "--takeover" in m.abort_reason


def test_in_the_air_but_disarmed_is_refused_too():
    m, sent = _mission({})
    v = FakeVehicle()
    v.landed_state = SimpleNamespace(on_ground=False, name="IN_AIR")
    _run(m, v, 0.0, 2.0)
    assert m.finished and sent == [] and "already in air (disarmed)" in m.abort_reason


def test_takeover_holds_the_pose_found_and_a_stop_then_lands_instead_of_disarming():
    m, sent = _mission({176: 0, 21: 0})
    m.takeover = True
    v = FakeVehicle()
    _flying(v)
    _run(m, v, 0.0, 0.5)
    assert m.phase == Phase.STREAM and m.flying
    r = m.reference.sample(0.4)
    assert tuple(r.pos_ned_m) == pytest.approx((0.5, -0.2, -2.0)) and tuple(r.vel_ned_mps) == (0.0, 0.0, 0.0)
    m.request_stop(0.5, "SIGINT")
    assert m.phase == Phase.HOLD  # airborne: hold, then land; never the on-ground disarm
    _run(m, v, 0.5, 3.0)
    assert {c for c, _ in sent} == {21}  # NAV_LAND (re-sent while PX4 shows no AUTO.LAND), never a disarm


def test_takeover_skips_arming_and_flies_from_the_hold():
    m, sent = _mission({176: 0, 21: 0})
    m.takeover = True
    v = FakeVehicle()
    _flying(v)

    def hook(t, v):
        if m.phase == Phase.OFFBOARD:
            v.heartbeat.mode_name = "OFFBOARD"

    _run(m, v, 0.0, 1.5, hook=hook)
    assert m.phase == Phase.TAKEOFF and [c for c, _ in sent] == [176]
    assert tuple(m.reference.sample(m.reference.t_takeoff).pos_ned_m) == pytest.approx((0.5, -0.2, -2.0))


def test_nav_land_is_resent_until_a_heartbeat_confirms_auto_land():
    """Issue #14: NAV_LAND sent into a link blackout was lost and never re-sent (PX4's RTL landed the vehicle)."""
    m, sent = _mission({176: 0, 400: 0})  # 21: no answer at all (Handle with result None, not done)
    v = FakeVehicle()
    _flying(v, mode="OFFBOARD")
    m.phase, m.t_phase = Phase.TRACK, 0.0
    m.guard_event(0.0, SimpleNamespace(kind="geofence", reason="x", action="abort_land"), v)
    assert m.phase == Phase.LAND and [c for c, _ in sent] == [21]
    sent.clear()
    m._pending.done = True  # lost in the blackout: the session gave up on it
    _run(m, v, 0.0, 0.95)
    assert sent == []  # not before LAND_RESEND_S
    _run(m, v, 0.95, 1.05)
    assert [c for c, _ in sent] == [21]
    v.heartbeat.mode_name = "AUTO.RTL"  # PX4's failsafe: not a confirmation (it climbs before it lands)
    m._pending.done = True
    _run(m, v, 1.05, 2.1)
    assert [c for c, _ in sent] == [21, 21] and m.phase == Phase.LAND
    v.heartbeat.mode_name = "AUTO.LAND"
    _run(m, v, 2.1, 4.0)
    assert m.phase == Phase.WAIT_LANDED and [c for c, _ in sent] == [21, 21]
    assert [e[1] for e in m.events].count("resend") == 2


def test_a_force_disarm_is_resent_until_a_heartbeat_says_disarmed():
    m, sent = _mission({400: 1})  # 400: TEMPORARILY_REJECTED every time
    v = FakeVehicle()
    _flying(v, mode="OFFBOARD")
    v.heartbeat.t_recv = 0.0
    m.phase, m.t_phase = Phase.TRACK, 0.0
    m.guard_event(0.0, SimpleNamespace(kind="kill", reason="nrd kill", action="force_disarm"), v)
    assert m.phase == Phase.FORCE_DISARM and sent[-1] == (400, (0.0, 21196.0))
    _run(m, v, 0.0, 0.45)
    assert [c for c, _ in sent] == [400, 400, 400]  # every 0.2 s while refused
    v.heartbeat.armed, v.heartbeat.t_recv = False, 0.5
    _run(m, v, 0.5, 1.0)
    assert m.finished and m.events[-1][3] == "force disarm confirmed by a HEARTBEAT"


def test_a_ground_disarm_that_px4_never_confirms_is_resent_and_then_a_failure():
    """Found by nrd bench faults: with 60 % downlink loss the disarm on the ground was sent once, never confirmed."""
    m, sent = _mission({176: 0, 400: 1})  # the disarm: TEMPORARILY_REJECTED every time
    v = FakeVehicle()
    v.heartbeat.mode_name, v.heartbeat.armed = "OFFBOARD", True
    m.phase, m.t_phase = Phase.ARM, 0.0
    m.request_stop(0.0, "SIGTERM received")
    _run(m, v, 0.0, 5.0)
    assert m.finished and sum(1 for c, p in sent if c == 400 and p == (0.0, 0.0)) >= 10
    assert "not confirmed" in m.abort_reason or m.outcome == "aborted"
    assert m.events[-1][3].startswith("disarm on the ground not confirmed")
