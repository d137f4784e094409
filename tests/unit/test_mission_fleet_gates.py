"""A fleet's hooks in the mission (nrd.flight.mission): the deferred start of tracking, the brake to rest
(brake_land, against its closed form and dense sampling), the two gates ``hold_arm`` / ``hold_track`` driven
through ``Mission.step`` with a scripted vehicle, and the guard's separation / fleet_abort events.

brake_from (its docstring): slow to rest along the segment flown at t over T = max(0.5 s, 2.1875 |v0| / decel).
Derived here: the segment's own time runs u(s) = u0 + T (Q(1) - Q(1 - s / T)) with speed factor
u'(s) = P(1 - s / T), P(x) = 35 x^4 - 84 x^5 + 70 x^6 - 20 x^7 (the C^4 smoothstep: P(0) = 0, P(1) = 1,
P'(x) = 140 x^3 (1 - x)^3, peak 140 / 64 at x = 1/2), Q = the integral of P = 7 x^5 - 14 x^6 + 10 x^7 - 5/2 x^8,
Q(1) = 1/2: the brake ends at the segment's point u0 + T / 2 (|v0| T / 2 along a path flown at constant speed),
its deceleration along the path peaks at 140/64 |v0| / T (= decel when not clamped)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.flight.guard import ACTIONS, SEVERITY, Guard, GuardConfig
from nrd.flight.mission import BRAKE_MIN_S, Mission, MissionReference, MissionTimes, Phase
from nrd.trajectories import make_trajectory
from tests.unit.test_mission import FakeVehicle, Handle, _run

TIMES = MissionTimes(takeoff_duration_s=4.0, settle_s=2.0, duration_s=5.0, return_duration_s=3.0)


def _ref(traj="circle_horizontal", start=(0.0, 0.0, 0.0), times=TIMES, t0=10.0):
    return MissionReference(make_trajectory(traj), t0, start, 0.0, times)


# --- defer_tracking / start_tracking_at ---------------------------------------------------------------------------


def test_defer_tracking_settles_forever_and_bumps_the_version():
    ref = _ref()
    v0, t_settle = ref.version, ref.t_settle
    ref.defer_tracking()
    assert ref.version == v0 + 1
    assert ref.t_settle == t_settle and ref.t_track == ref.t_return == ref.t_end == math.inf
    for t in (t_settle, t_settle + 2.0, t_settle + 1e4):
        assert ref.phase_at(t) == Phase.SETTLE
        s = ref.sample(t)
        assert np.array_equal(s.pos_ned_m, ref.start_ned_m) and not np.any(s.vel_ned_mps)
    assert ref.phase_at(t_settle - 1e-9) == Phase.TAKEOFF


@settings(max_examples=50, deadline=None)
@given(st.floats(-50.0, 200.0, allow_nan=False))
def test_property_start_tracking_at_lays_the_phases_out_from_the_start(t):
    ref = _ref()
    ref.defer_tracking()
    v0 = ref.version
    ref.start_tracking_at(t)
    assert ref.version == v0 + 1
    t_track = max(t, ref.t_settle)  # never before the take-off ends
    assert ref.t_track == t_track
    assert ref.t_return == t_track + TIMES.duration_s
    assert ref.t_end == t_track + TIMES.duration_s + TIMES.return_duration_s
    assert ref.phase_at(t_track - 1e-6) == (Phase.SETTLE if t_track > ref.t_settle else Phase.TAKEOFF)
    assert ref.phase_at(t_track) == Phase.TRACK
    assert ref.phase_at(ref.t_return) == Phase.RETURN and ref.phase_at(ref.t_end) == Phase.LAND
    # the trajectory runs from the new start; the return still ends at rest on the start point
    traj = make_trajectory("circle_horizontal")
    for x in (0.0, 1.3, TIMES.duration_s - 1e-3):
        assert np.allclose(ref.sample(t_track + x).pos_ned_m, traj.sample(x).pos_ned_m, atol=1e-12)
    a, b = ref.sample(ref.t_return - 1e-7), ref.sample(ref.t_return + 1e-7)
    assert np.allclose(a.pos_ned_m, b.pos_ned_m, atol=1e-5) and np.allclose(a.vel_ned_mps, b.vel_ned_mps, atol=1e-4)
    end = ref.sample(ref.t_end)
    assert np.allclose(end.pos_ned_m, ref.start_ned_m, atol=1e-9) and np.allclose(end.vel_ned_mps, 0.0, atol=1e-9)


def test_start_tracking_at_before_the_take_off_ends_starts_when_it_ends():
    ref = _ref()
    ref.defer_tracking()
    ref.start_tracking_at(ref.t_takeoff + 1.0)
    assert ref.t_track == ref.t_settle and ref.phase_at(ref.t_settle) == Phase.TRACK


# --- brake_from -------------------------------------------------------------------------------------------------


def _P(x):
    return 35 * x**4 - 84 * x**5 + 70 * x**6 - 20 * x**7


def _Q(x):
    return 7 * x**5 - 14 * x**6 + 10 * x**7 - 2.5 * x**8


def _warp(s, T):
    """(u(s) - u0, u'(s)) of the brake (module docstring)."""
    x = 1.0 - min(max(s, 0.0), T) / T
    return T * (_Q(1.0) - _Q(x)), _P(x)


CIRCLE = make_trajectory("circle_horizontal")  # radius 0.8 m about (0, 0, -1.25); constant speed after its 3.14 s ramp
LOCAL_STEADY = 4.0  # the circle's own time of a brake in tracking: past the ramp-in


def _speed(traj, u):
    return float(np.linalg.norm(traj.sample(u).vel_ned_mps))


@settings(max_examples=25, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.3, 8.0))
def test_property_brake_in_tracking_follows_the_path_on_the_derived_warp(frac, decel):
    ref = _ref(traj="circle_horizontal")
    local = LOCAL_STEADY + frac * 0.5
    t = ref.t_track + local
    v0 = _speed(CIRCLE, local)
    assert v0 == pytest.approx(1.6008, abs=1e-3)  # the steady circle: 2 pi 0.8 / 3.14
    before = ref.sample(t)
    version = ref.version
    T = ref.brake_from(t, decel)
    assert ref.version == version + 1
    assert T == pytest.approx(max(BRAKE_MIN_S, 140.0 / 64.0 * v0 / decel), rel=1e-12)
    after = ref.sample(t)
    for a, b in ((before.pos_ned_m, after.pos_ned_m), (before.vel_ned_mps, after.vel_ned_mps),
                 (before.acc_ned_mps2, after.acc_ned_mps2)):
        assert np.allclose(a, b, atol=1e-9)  # the join is smooth
    for s in np.linspace(0.0, T, 13):
        du, k = _warp(s, T)
        r, on_path = ref.sample(t + s), CIRCLE.sample(local + du)
        assert np.allclose(r.pos_ned_m, on_path.pos_ned_m, atol=1e-9)
        assert np.allclose(r.vel_ned_mps, np.asarray(on_path.vel_ned_mps) * k, atol=1e-9)
        assert math.hypot(r.pos_ned_m[0], r.pos_ned_m[1]) == pytest.approx(0.8, abs=1e-9)  # on its own lane
        assert r.pos_ned_m[2] == pytest.approx(-1.25, abs=1e-9)
    end = ref.sample(t + T)
    assert np.allclose(end.pos_ned_m, CIRCLE.sample(local + T / 2).pos_ned_m, atol=1e-9)
    assert np.allclose(end.vel_ned_mps, 0.0, atol=1e-9) and np.allclose(end.acc_ned_mps2, 0.0, atol=1e-9)
    # |v0| T / 2 along the circle: the angle swept in the direction of flight is that arc over the radius
    (x, y, _), (vx, vy, _) = before.pos_ned_m, before.vel_ned_mps
    sense = math.copysign(1.0, x * vy - y * vx)
    a0 = math.atan2(before.pos_ned_m[1], before.pos_ned_m[0])
    a1 = math.atan2(end.pos_ned_m[1], end.pos_ned_m[0])
    miss = (sense * (a1 - a0) - v0 * T / 2 / 0.8 + math.pi) % (2 * math.pi) - math.pi
    assert abs(miss) < 1e-6
    held = ref.sample(t + T + 0.4)  # at rest there until the landing
    assert np.allclose(held.pos_ned_m, end.pos_ned_m, atol=1e-12) and np.allclose(held.vel_ned_mps, 0.0)


@pytest.mark.parametrize("decel", [0.5, 1.0, 3.0])
def test_brake_peak_deceleration_along_the_path_by_dense_sampling(decel):
    ref = _ref(traj="circle_horizontal")
    t = ref.t_track + LOCAL_STEADY
    v0 = _speed(CIRCLE, LOCAL_STEADY)
    T = ref.brake_from(t, decel)
    assert T > BRAKE_MIN_S  # not clamped: the peak is the requested deceleration
    n = 4000
    speed = np.array([np.linalg.norm(ref.sample(x).vel_ned_mps) for x in t + np.linspace(0.0, T, n + 1)])
    decel_along = -np.diff(speed) / (T / n)
    assert np.all(decel_along >= -1e-9)  # the speed only falls
    assert float(decel_along.max()) == pytest.approx(140.0 / 64.0 * v0 / T, abs=1e-3)
    assert float(decel_along.max()) == pytest.approx(decel, abs=1e-3)
    assert speed[0] == pytest.approx(v0, abs=1e-12) and speed[-1] == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.tuples(st.floats(-6.0, 6.0), st.floats(-6.0, 6.0), st.floats(-1.0, 0.0)), st.floats(0.05, 1.0),
       st.floats(0.2, 6.0))
def test_property_brake_in_the_take_off_stops_on_its_line(start, frac, decel):
    ref = _ref(traj="hover", start=start)
    local = frac * TIMES.takeoff_duration_s * 0.999
    t = ref.t_takeoff + local
    v0 = float(np.linalg.norm(ref.takeoff.sample(local).vel_ned_mps))
    T = ref.brake_from(t, decel)
    assert T == pytest.approx(max(BRAKE_MIN_S, 2.1875 * v0 / decel), rel=1e-12)
    end = ref.sample(t + T)
    assert np.allclose(end.pos_ned_m, ref.takeoff.sample(local + T / 2).pos_ned_m, atol=1e-9)
    assert np.allclose(end.vel_ned_mps, 0.0, atol=1e-9)
    p0, p1 = np.array(start, dtype=float), ref.start_ned_m
    line = (p1 - p0) / max(np.linalg.norm(p1 - p0), 1e-12)
    for s in np.linspace(0.0, T, 7):
        d = np.asarray(ref.sample(t + s).pos_ned_m) - p0
        assert np.allclose(d - (d @ line) * line, 0.0, atol=1e-9)  # never off the take-off's line


@pytest.mark.parametrize("how", ["settle", "deferred"])
def test_a_brake_at_rest_is_the_shortest_stop_where_it_is(how):
    ref = _ref()
    if how == "deferred":
        ref.defer_tracking()
    t = ref.t_settle + (0.5 if how == "settle" else 500.0)
    assert ref.brake_from(t, 4.0) == BRAKE_MIN_S
    for s in np.linspace(0.0, 2 * BRAKE_MIN_S, 9):
        r = ref.sample(t + s)
        assert np.allclose(r.pos_ned_m, ref.start_ned_m, atol=1e-12) and np.allclose(r.vel_ned_mps, 0.0, atol=1e-12)


def test_a_slow_brake_is_clamped_to_the_minimum_time():
    ref = _ref(traj="hover", start=(0.0, 0.0, -1.0))  # 0.25 m climb: 0.117 m/s at the midpoint
    t = ref.t_takeoff + 0.5 * TIMES.takeoff_duration_s
    assert 2.1875 * float(np.linalg.norm(ref.sample(t).vel_ned_mps)) / 4.0 < BRAKE_MIN_S
    assert ref.brake_from(t, 4.0) == BRAKE_MIN_S


@pytest.mark.parametrize("where", ["takeoff", "settle", "track", "deferred"])
def test_phases_after_a_brake_return_then_land_at_t_plus_T_plus_half_a_second(where):
    ref = _ref()
    if where == "deferred":
        ref.defer_tracking()
    t = {"takeoff": ref.t_takeoff + 1.0, "settle": ref.t_settle + 0.5, "track": ref.t_track + 1.0,
         "deferred": ref.t_settle + 100.0}[where]
    T = ref.brake_from(t, TIMES.brake_decel_mps2)
    assert ref.t_end == t + T + BRAKE_MIN_S
    assert ref.phase_at(t) == Phase.RETURN
    assert ref.phase_at(t + T) == Phase.RETURN
    assert ref.phase_at(t + T + BRAKE_MIN_S - 1e-6) == Phase.RETURN
    assert ref.phase_at(t + T + BRAKE_MIN_S) == Phase.LAND


# --- the gates through Mission.step (tests/unit/test_mission.py's scripted vehicle and handles) ------------------


def _mission(times=MissionTimes(duration_s=2.0, command_timeout_s=1.0)):
    sent = []

    def send(cmd, *params):
        sent.append((cmd, params))
        return Handle({176: 0, 400: 0, 21: 0}.get(cmd))

    return Mission(make_trajectory("hover"), times, send), sent


_IN_AIR = Phase.AIRBORNE | {Phase.LAND}


def _cooperate(m, sent):
    """PX4 as the mission expects it: OFFBOARD when asked, armed when asked, AUTO.LAND once NAV_LAND went out,
    in the air from the take-off to the landing, disarmed on the ground once the disarm went out."""
    def hook(t, v):
        ph, hb = m.phase, v.heartbeat
        v.landed_state.on_ground = ph not in _IN_AIR
        hb.mode_name = ("OFFBOARD" if ph == Phase.OFFBOARD else
                        "AUTO.LAND" if ph == Phase.LAND and any(c == 21 for c, _ in sent) else hb.mode_name)
        hb.armed = (hb.armed or ph == Phase.ARM) and not (ph == Phase.WAIT_LANDED and (400, (0.0, 0.0)) in sent)
    return hook


def _phase_times(m, phase):
    return [e[0] for e in m.events if e[1] == "phase" and e[2] == phase]


def test_hold_arm_keeps_streaming_and_sends_nothing_until_released():
    m, sent = _mission()
    m.hold_arm = True
    v = FakeVehicle()
    hook = _cooperate(m, sent)
    t = _run(m, v, 0.0, 20.0, hook=hook)  # far beyond stream_before_offboard_s
    assert m.phase == Phase.STREAM and m.streaming and not m.finished
    assert sent == []  # never DO_SET_MODE (176) nor an arm while held
    m.hold_arm = False
    m.step(t, v)  # the first tick after the release
    assert m.phase == Phase.OFFBOARD and [c for c, _ in sent] == [176]
    _run(m, v, t + 0.011, 60.0, hook=hook)
    assert m.outcome == "completed" and [c for c, _ in sent] == [176, 400, 21, 400]


def test_hold_track_settles_until_start_tracking_at_then_tracks_from_it():
    m, sent = _mission()
    m.hold_track = True
    v = FakeVehicle()
    hook = _cooperate(m, sent)
    t = _run(m, v, 0.0, 40.0, hook=hook)  # the take-off (4 s) + settle (2 s) long past
    assert m.phase == Phase.SETTLE and m.reference.t_track == math.inf and _phase_times(m, Phase.TRACK) == []
    t_start = 45.0
    m.start_tracking_at(t_start)
    assert not m.hold_track and m.reference.t_track == t_start  # no clock stall: tau is t
    assert any(e[1] == "fleet" and e[2] == "start_tracking" for e in m.events)
    _run(m, v, t, 60.0, hook=hook)
    assert _phase_times(m, Phase.TRACK) == [t_start]  # the first tick at the shared start
    assert _phase_times(m, Phase.RETURN) == [t_start + m.times.duration_s]


def test_hold_track_set_before_arming_defers_the_reference_it_builds():
    m, sent = _mission()
    m.hold_track = True
    v = FakeVehicle()
    _run(m, v, 0.0, 5.0, hook=_cooperate(m, sent))
    assert m.phase in (Phase.TAKEOFF, Phase.SETTLE) and m.reference.t_track == math.inf
    assert math.isfinite(m.reference.t_settle)


# --- the guard's fleet events -------------------------------------------------------------------------------------


def _guard():
    return Guard(GuardConfig(), thrust_range_n=(0.5, 27.0), rate_limits_radps=(0.8, 0.8, 0.8))


@pytest.mark.parametrize("kind", ["separation", "fleet_abort"])
def test_fleet_guard_events_brake_and_land(kind):
    assert ACTIONS[kind] == "brake_land"
    ev = _guard().trigger(2.0, kind, "b and c 0.20 m apart", phase="track")
    assert ev.kind == kind and ev.action == "brake_land" and ev.reason == "b and c 0.20 m apart"


def test_brake_land_outranks_return_land_and_yields_to_abort_land():
    assert SEVERITY["return_land"] < SEVERITY["brake_land"] < SEVERITY["abort_land"]
    g = _guard()
    assert g.trigger(1.0, "battery_low", "12 %").action == "return_land"
    assert g.trigger(1.1, "separation", "close").kind == "separation"  # escalates over return_land
    assert g.trigger(1.2, "fleet_abort", "another") is None  # the same severity: the first one stays
    assert g.latched.kind == "separation"
    assert g.trigger(1.3, "geofence", "outside").kind == "geofence"  # abort_land escalates over brake_land
    assert g.trigger(1.4, "separation", "again") is None and g.latched.kind == "geofence"
    g2 = _guard()
    g2.trigger(1.0, "operator_land", "second stop")
    assert g2.trigger(1.1, "fleet_abort", "x") is None and g2.latched.action == "abort_land"


def test_fleet_abort_during_tracking_brakes_then_lands():
    m, sent = _mission(MissionTimes(duration_s=20.0, command_timeout_s=1.0))
    m.traj = make_trajectory("circle_horizontal")
    v = FakeVehicle()
    hook = _cooperate(m, sent)
    t = _run(m, v, 0.0, 9.0, hook=hook)
    assert m.phase == Phase.TRACK
    ev = _guard().trigger(t, "fleet_abort", "alpha: geofence")
    m.guard_event(t, ev, v)
    assert m.phase == Phase.RETURN and m.outcome == "aborted" and "fleet_abort" in m.abort_reason
    T = m.reference.t_end - BRAKE_MIN_S - t
    assert T >= BRAKE_MIN_S
    assert not any(c == 21 for c, _ in sent)  # no NAV_LAND before the stop
    _run(m, v, t + 0.01, t + T + BRAKE_MIN_S + 0.05, hook=hook)
    assert _phase_times(m, Phase.LAND) and _phase_times(m, Phase.LAND)[0] == pytest.approx(t + T + BRAKE_MIN_S,
                                                                                          abs=0.011)


def test_fleet_abort_on_the_ground_ends_without_arming():
    m, sent = _mission()
    m.hold_arm = True
    v = FakeVehicle()
    _run(m, v, 0.0, 3.0, hook=_cooperate(m, sent))
    m.guard_event(3.0, _guard().trigger(3.0, "fleet_abort", "bravo: refused"), v)
    assert m.finished and m.outcome == "aborted" and sent == []

