"""The safety guard: every trigger at its closed-form boundary (the bound itself passes, the
next float beyond it fires), latching by severity, command validation (a hypothesis
property against an independent oracle).  A small fake vehicle stands in for
nrd.telemetry.state.VehicleState: ``age(name, t) = t - last receive time``."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Optional

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.core.config import ConfigError
from nrd.flight.guard import ACTIONS, INACTIVE_PHASES, SEVERITY, Guard, GuardConfig, GuardEvent

T = 0.1  # check time: with receive times of 0.0 the ages are exactly 0.1 s (binary 0.1 - 0.0)
UP = math.inf
DOWN = -math.inf


@dataclass
class FakeVehicle:
    """The attributes Guard reads, with receive times instead of real messages."""

    pos: tuple = (0.0, 0.0, -1.0)
    last: dict = field(default_factory=lambda: {"pose": 0.0, "heartbeat": 0.0, "battery": 0.0})
    pose_rate_hz: float = 100.0
    mode: str = "OFFBOARD"
    armed: bool = True
    remaining_pct: Optional[float] = 80.0
    rc: Optional[tuple] = None  # channel values in us
    has_pose: bool = True
    landed_state: int = 2

    @property
    def pose(self):
        if not self.has_pose:
            return None
        return SimpleNamespace(t_recv=self.last.get("pose", -UP), pos_ned_m=self.pos, vel_ned_mps=(0.0, 0.0, 0.0),
                               quat_wxyz=(1.0, 0.0, 0.0, 0.0))

    @property
    def heartbeat(self):
        if "heartbeat" not in self.last:
            return None
        return SimpleNamespace(mode_name=self.mode, armed=self.armed, t_recv=self.last["heartbeat"])

    @property
    def battery(self):
        return SimpleNamespace(remaining_pct=self.remaining_pct, voltage_v=15.2, current_a=10.0)

    @property
    def rc_channels(self):
        if self.rc is None:
            return None
        return SimpleNamespace(channels_us=tuple(self.rc), t_recv=self.last.get("rc", -UP))

    def age(self, name, t=None):
        assert t is not None, "the guard must evaluate ages at the check time"
        return t - self.last[name] if name in self.last else math.inf

    def rate_hz(self, name="pose", t=None):
        assert name == "pose" and t is not None
        return self.pose_rate_hz


def kinds(guard: Guard, vehicle, **kw):
    return [k for k, _ in guard.findings(kw.pop("t", T), vehicle, **kw)]


def fresh_guard(**cfg) -> Guard:
    return Guard(GuardConfig(**cfg), thrust_range_n=(0.5, 27.0), rate_limits_radps=(0.8, 0.8, 0.8))


def test_nominal_vehicle_raises_nothing():
    g = fresh_guard()
    assert g.check(T, FakeVehicle(), phase="track", tracking_error_m=0.05) is None
    assert g.latched is None and g.history == []


# --- pose ---------------------------------------------------------------------------------------


def test_pose_age_exactly_at_the_bound_passes_just_over_fires():
    g = fresh_guard(pose_timeout_s=0.1)
    v = FakeVehicle()
    assert v.age("pose", T) == 0.1
    assert kinds(g, v) == []
    v.last["pose"] = math.nextafter(0.0, DOWN) - 1e-12  # age 0.1 + 1e-12
    assert v.age("pose", T) > 0.1
    ev = g.check(T, v, phase="track")
    assert (ev.kind, ev.action) == ("pose_stale", "px4_hold_land")
    assert "ms old" in ev.reason and "100" in ev.reason


def test_no_pose_and_nonfinite_pose_are_stale():
    g = fresh_guard()
    assert kinds(g, FakeVehicle(has_pose=False)) == ["pose_stale"]
    assert kinds(g, FakeVehicle(pos=(0.0, math.nan, -1.0))) == ["pose_stale"]  # not a geofence verdict


def test_pose_rate_at_the_minimum_passes_below_fires():
    g = fresh_guard(min_pose_rate_hz=20.0)
    assert kinds(g, FakeVehicle(pose_rate_hz=20.0)) == []
    assert kinds(g, FakeVehicle(pose_rate_hz=math.nextafter(20.0, DOWN))) == ["pose_stale"]


# --- geofence -----------------------------------------------------------------------------------

LO, HI = (-3.0, -2.0, -2.5), (3.0, 2.0, 0.3)
FACES = [(axis, side) for axis in range(3) for side in ("min", "max")]


@pytest.mark.parametrize("axis,side", FACES)
def test_geofence_face_is_inside_next_float_outside(axis, side):
    g = fresh_guard(geofence_min_ned_m=LO, geofence_max_ned_m=HI)
    face = LO[axis] if side == "min" else HI[axis]
    on = [0.0, 0.0, -1.0]
    on[axis] = face
    assert kinds(g, FakeVehicle(pos=tuple(on))) == []
    out = list(on)
    out[axis] = math.nextafter(face, DOWN if side == "min" else UP)
    ev = g.check(T, FakeVehicle(pos=tuple(out)), phase="track")
    assert (ev.kind, ev.action) == ("geofence", "abort_land")
    assert ev.reason.startswith("xyz"[axis]) and ("below" if side == "min" else "above") in ev.reason


def test_geofence_config_must_be_a_box():
    with pytest.raises(ConfigError) as err:
        GuardConfig(geofence_min_ned_m=(-1.0, -1.0, -1.0), geofence_max_ned_m=(1.0, -1.0, 1.0))
    assert err.value.key == "geofence_max_ned_m[1]"


# --- tracking error -----------------------------------------------------------------------------


def test_tracking_error_bound_passes_above_fires_nan_is_not_applicable():
    g = fresh_guard(max_tracking_error_m=1.0)
    v = FakeVehicle()
    assert kinds(g, v, tracking_error_m=1.0) == []
    assert kinds(g, v, tracking_error_m=None) == []
    assert kinds(g, v, tracking_error_m=math.nan) == []  # the daemon passes NaN when nothing is tracked
    assert kinds(g, v, tracking_error_m=math.inf) == ["tracking_error"]
    ev = g.check(T, v, phase="track", tracking_error_m=math.nextafter(1.0, UP))
    assert (ev.kind, ev.action) == ("tracking_error", "abort_land")


# --- loop health: the setpoint stream, not late ticks ------------------------------------------


def _fresh(v, t):
    """Telemetry just received at ``t``: only the loop-health rules can fire."""
    for name in v.last:
        v.last[name] = t
    return v


def _stream(g, v, times, *, overrun=False):
    """Tick at each time: check, then send a setpoint (what the daemon does); the events raised."""
    out = []
    for t in times:
        _fresh(v, t)
        ev = g.check(t, v, phase="track", overrun=overrun)
        if ev is not None:
            out.append(ev)
        g.note_setpoint(t)
    return out


def test_late_ticks_alone_never_abort():
    """Scheduler noise: 100 overrunning ticks in a row at a 95 Hz effective rate (the old rule aborted at 6)."""
    g = fresh_guard()
    v = FakeVehicle()
    assert _stream(g, v, [k / 95.0 for k in range(300)], overrun=True) == []
    assert g.overruns == 300 and g.consecutive_overruns == 300 and g.latched is None


def test_command_gap_at_the_bound_passes_just_over_fires():
    g = fresh_guard(max_command_gap_s=0.25)
    v = FakeVehicle()
    _stream(g, v, [0.0])
    assert g.check(0.25, _fresh(v, 0.25), phase="track") is None  # exactly the bound: passes
    t = math.nextafter(0.25, UP)
    ev = g.check(t, _fresh(v, t), phase="track")
    assert (ev.kind, ev.action) == ("command_gap", "abort_land") and "250 ms" in ev.reason


def test_no_gap_rule_before_the_first_setpoint():
    g = fresh_guard()
    assert g.check(5.0, _fresh(FakeVehicle(), 5.0), phase="stream") is None


def test_achieved_rate_below_the_fraction_fires_only_with_a_full_window():
    g = fresh_guard(min_rate_fraction=0.5, rate_window_s=1.0)  # loop 100 Hz: at least 50 setpoints in 1 s
    v = FakeVehicle()
    # 40 Hz from the start: no verdict until a full window has passed since the first setpoint
    times = [k / 40.0 for k in range(39)]  # up to 0.95 s
    assert _stream(g, v, times) == []
    ev = _stream(g, v, [1.0, 1.025])[0]
    assert ev.kind == "low_rate" and "39 setpoints/s" in ev.reason  # 0.025 .. 0.95 s and the one due at 1.0


def test_achieved_rate_at_the_fraction_passes_one_less_fires():
    """Binary-exact times: 64 setpoints/s against a 0.64 x 100 Hz bound passes; a missing one fires."""
    g = fresh_guard(min_rate_fraction=0.64, rate_window_s=1.0)
    v = FakeVehicle()
    assert _stream(g, v, [k / 64.0 for k in range(256)]) == []
    times = [k / 64.0 for k in range(256, 320) if k != 300]  # one setpoint lost
    ev = _stream(g, v, times)
    assert [e.kind for e in ev] == ["low_rate"] and "63 setpoints/s" in ev[0].reason


def test_a_stalled_loop_is_caught_within_the_gap_bound():
    """100 Hz, then a 300 ms stall (a blocked event loop): command_gap at the first tick after it."""
    g = fresh_guard()
    v = FakeVehicle()
    assert _stream(g, v, [k * 0.01 for k in range(200)]) == []
    ev = g.check(1.99 + 0.3, _fresh(v, 2.29), phase="track", overrun=True)
    assert ev.kind == "command_gap"


# --- RC -----------------------------------------------------------------------------------------


def rc(ch5_us, n=8):
    values = [1500] * n
    if n >= 5:
        values[4] = ch5_us
    return tuple(values)


def _rc_stream(g, v, us_at, t0, t1, hz=20.0, phase="track"):
    """RC_CHANNELS at ``hz`` from t0 to t1 (switch value ``us_at(t)``), a guard check after each; the events."""
    out = []
    for k in range(int(round((t1 - t0) * hz)) + 1):
        t = t0 + k / hz
        v.rc, v.last["rc"] = rc(us_at(t)), t
        for name in ("pose", "heartbeat", "battery"):
            v.last[name] = t
        ev = g.check(t, v, phase=phase)
        if ev is not None:
            out.append((t, ev))
    return out


def test_rc_switch_below_threshold_held_stops_commanding():
    """The pilot's switch off: rc_override once >= 3 readings span rc_override_hold_s (0.3 s), not before."""
    g = fresh_guard(rc_switch_threshold_us=1500.0)
    v = FakeVehicle()
    assert _rc_stream(g, v, lambda t: 1500, 0.0, 1.0) == []
    evs = _rc_stream(g, v, lambda t: 1499, 1.05, 2.0)
    t, ev = evs[0]
    assert (ev.kind, ev.action) == ("rc_override", "stop_commanding") and "channel 5" in ev.reason
    assert abs(t - 1.35) < 1e-9 and "7 RC_CHANNELS over 0.30 s" in ev.reason  # first low 1.05, held at 1.35


def test_one_forged_rc_reading_or_a_burst_never_stops_commanding():
    """Issue #25: forged "off" readings between the autopilot's real "on" ones (20 Hz) are never held."""
    g = fresh_guard()
    v = FakeVehicle()
    for k in range(40):  # 2 s of real readings, each followed 5 ms later by 5 forged "off" ones
        t = k / 20.0
        v.rc, v.last["rc"] = rc(1900), t
        for name in ("pose", "heartbeat", "battery"):
            v.last[name] = t
        assert g.check(t, v, phase="track") is None
        v.rc, v.last["rc"] = rc(1000), t + 0.005
        for _ in range(5):
            assert g.check(t + 0.005, v, phase="track") is None
    assert g.rc_low_evidence.runs_broken >= 39


def test_forged_readings_between_two_ticks_are_each_seen():
    """A vehicle with rc_recent: a real "on" and a forged "off" within one tick both count (the off does not win)."""
    from nrd.telemetry.state import RcChannels

    g = fresh_guard()
    v = FakeVehicle()
    v.rc_recent, v.rc_received = deque(maxlen=64), 0
    for k in range(40):
        t = k / 20.0
        for dt, us in ((0.0, 1900), (0.004, 1000)):
            v.rc_recent.append((int(1000 * (t + dt)), RcChannels(rc(us), t + dt)))
            v.rc_received += 1
        v.rc, v.last["rc"] = rc(1000), t + 0.004  # the latest reading is the forged one
        for name in ("pose", "heartbeat", "battery"):
            v.last[name] = t + 0.004
        assert g.check(t + 0.009, v, phase="track") is None


def test_rc_switch_is_read_only_when_rc_is_present():
    g = fresh_guard(rc_timeout_s=0.5)
    v = FakeVehicle(rc=rc(1000))
    assert kinds(g, v) == []  # never received: no RC, not required
    assert _rc_stream(g, v, lambda t: 1000, 0.0, 0.35)[0][1].kind == "rc_override"
    v.last["rc"] = T - 1.1  # 1.1 s old: absent
    assert kinds(g, v, t=T) == []
    v.last["rc"] = T
    v.rc = rc(65535)  # UINT16_MAX: channel unused
    assert kinds(g, v) == []
    v.rc = rc(1000, n=4)  # chancount 4: no channel 5
    assert kinds(g, v) == []


def test_rc_required_and_absent_is_rc_lost():
    g = fresh_guard(rc_required=True)
    v = FakeVehicle()
    ev = g.check(T, v, phase="track")
    assert (ev.kind, ev.action) == ("rc_lost", "abort_land")
    v2 = FakeVehicle(rc=rc(1900))
    v2.last["rc"] = 0.0
    assert kinds(fresh_guard(rc_required=True), v2) == []


def test_rc_channel_setting_is_one_based():
    g = fresh_guard(rc_offboard_channel=7)
    v = FakeVehicle()
    for k in range(8):  # 0.35 s of readings with channel 7 off
        v.rc = (1900,) * 6 + (1100,) + (1900,)
        for name in ("rc", "pose", "heartbeat", "battery"):
            v.last[name] = k / 20.0
        g.check(k / 20.0, v, phase="track")
    assert kinds(g, v, t=0.35) == ["rc_override"]


# --- heartbeat, battery, mode -------------------------------------------------------------------


def test_heartbeat_timeout():
    g = fresh_guard(heartbeat_timeout_s=3.0)
    v = FakeVehicle()
    v.last["heartbeat"] = T - 3.0
    assert v.age("heartbeat", T) <= 3.0 and kinds(g, v) == []
    v.last["heartbeat"] = math.nextafter(T - 3.0, DOWN)
    ev = g.check(T, v, phase="track")
    assert (ev.kind, ev.action) == ("heartbeat_lost", "exit_safely")
    del v.last["heartbeat"]
    assert "never received" in fresh_guard().check(T, v, phase="track").reason


def test_battery_low_below_bound_only_and_unknown_ignored():
    g = fresh_guard(battery_low_pct=20.0)
    assert kinds(g, FakeVehicle(remaining_pct=20)) == []
    assert kinds(g, FakeVehicle(remaining_pct=None)) == []
    assert kinds(g, FakeVehicle(remaining_pct=-1)) == []  # MAVLink's "unknown"
    assert kinds(g, FakeVehicle(remaining_pct=math.nan)) == []
    ev = g.check(T, FakeVehicle(remaining_pct=19), phase="track")
    assert (ev.kind, ev.action) == ("battery_low", "return_land")


def _heartbeats(g, v, modes, t0=T):
    """A HEARTBEAT a second (all other telemetry fresh), checked at 10 Hz up to the next one; the events raised."""
    out = []
    for k, mode in enumerate(modes):
        v.mode = mode
        v.last["heartbeat"] = t0 + k
        for i in range(10):
            t = t0 + k + 0.1 * i
            for name in v.last:
                if name != "heartbeat":
                    v.last[name] = t
            ev = g.check(t, v, phase="track", expect_offboard=True)
            if ev is not None:
                out.append(ev)
    return out


def test_mode_lost_only_when_offboard_expected_and_confirmed():
    g = fresh_guard()
    v = FakeVehicle(mode="POSCTL")
    assert kinds(g, v) == []
    assert ACTIONS["mode_lost"] == "stop_commanding"
    assert kinds(g, FakeVehicle(mode="POSCTL", armed=False), expect_offboard=True) == []
    ev = _heartbeats(g, v, ["POSCTL", "POSCTL"])  # two consecutive HEARTBEATs: confirmed
    assert [e.kind for e in ev] == ["mode_lost"] and "2 HEARTBEATs" in ev[0].reason


def test_a_single_spoofed_heartbeat_does_not_end_the_commanding():
    """One 'AUTO.LOITER armed' HEARTBEAT between real OFFBOARD ones (the old rule stopped commanding at once)."""
    g = fresh_guard()
    v = FakeVehicle()
    assert _heartbeats(g, v, ["OFFBOARD", "AUTO.LOITER", "OFFBOARD", "AUTO.LOITER", "OFFBOARD"]) == []
    assert g.latched is None
    # the same HEARTBEAT seen on many ticks counts once
    v.mode = "AUTO.LOITER"
    v.last["heartbeat"] = 10.0
    for k in range(50):
        t = 10.0 + 0.01 * k
        v.last["pose"] = v.last["battery"] = t
        assert g.check(t, v, phase="track", expect_offboard=True) is None
    assert g.mode_lost_streak == 1


# --- latching -----------------------------------------------------------------------------------

ORDER = ["force_disarm", "stop_commanding", "exit_safely", "px4_hold_land", "abort_land", "brake_land", "return_land"]


def test_severity_table_is_the_documented_order():
    assert sorted(SEVERITY, key=SEVERITY.get, reverse=True) == ORDER
    assert set(ACTIONS.values()) <= set(SEVERITY)


def test_first_event_wins_unless_more_severe():
    g = fresh_guard()
    v = FakeVehicle(remaining_pct=10)
    e1 = g.check(T, v, phase="track")
    assert e1.kind == "battery_low" and g.latched is e1
    assert g.check(T, v, phase="track") is None  # still low: nothing new
    v.pos = (0.0, 0.0, -5.0)  # above the fence: abort_land > return_land
    e2 = g.check(T, v, phase="return")
    assert e2.kind == "geofence" and g.latched is e2
    assert g.check(T, v, phase="return", tracking_error_m=5.0) is None  # same severity: first wins
    assert g.latched is e2
    v.has_pose = False
    e3 = g.check(T, v, phase="land")
    assert e3.kind == "pose_stale" and e3.phase == "land"
    e4 = g.kill(T, "nrd kill")
    assert e4.action == "force_disarm" and g.latched is e4
    del v.last["heartbeat"]
    assert g.check(T, v, phase="land") is None  # nothing outranks force_disarm
    assert [e.kind for e in g.history] == ["battery_low", "geofence", "tracking_error", "pose_stale", "kill",
                                           "heartbeat_lost"]
    assert g.summary()["latched"]["kind"] == "kill"


def test_simultaneous_triggers_latch_the_most_severe():
    g = fresh_guard()
    v = FakeVehicle(pos=(9.0, 0.0, -1.0), remaining_pct=5)
    v.last["heartbeat"] = -10.0
    ev = g.check(T, v, phase="track", tracking_error_m=3.0)
    assert ev.kind == "heartbeat_lost"
    assert {e.kind for e in g.history} == {"heartbeat_lost", "geofence", "tracking_error", "battery_low"}


def test_inactive_phases_check_nothing():
    g = fresh_guard()
    v = FakeVehicle(has_pose=False)
    del v.last["heartbeat"]
    for phase in INACTIVE_PHASES:
        assert g.check(T, v, phase=phase, overrun=True) is None
    assert g.latched is None and g.consecutive_overruns == 0


def test_trigger_bad_command_and_event_dict():
    g = fresh_guard()
    ev = g.trigger(1.5, "bad_command", "thrust NaN", phase="track")
    assert ev == GuardEvent(1.5, "bad_command", "thrust NaN", "abort_land", "track")
    assert ev.to_dict() == {"t_s": 1.5, "kind": "bad_command", "reason": "thrust NaN", "action": "abort_land",
                            "phase": "track"}
    with pytest.raises(ValueError):
        g.trigger(1.5, "no_such_kind", "x")


def test_preflight_names_each_failure():
    g = fresh_guard(rc_required=True)
    v = FakeVehicle(has_pose=False, remaining_pct=10)
    del v.last["heartbeat"]
    problems = g.preflight(T, v)
    assert [p.split(":")[0] for p in problems] == ["link", "pose", "battery", "rc"]
    ok = FakeVehicle(rc=rc(1900))
    ok.last["rc"] = 0.0
    assert g.preflight(T, ok) == []
    ok.rc = rc(1000)
    assert g.preflight(T, ok) == ["rc: offboard switch (channel 5) is off (1000 us)"]


# --- commands -----------------------------------------------------------------------------------

LIMITS = dict(thrust=(0.5, 27.0), rate=0.8)


def oracle_u(u) -> bool:
    """Independent statement of the rule: every value finite, thrust in [0.5, 27], |rate| <= 0.8."""
    if not all(math.isfinite(x) for x in u):
        return False
    return LIMITS["thrust"][0] <= u[0] <= LIMITS["thrust"][1] and all(abs(x) <= LIMITS["rate"] for x in u[1:])


def test_command_boundaries():
    g = fresh_guard()
    assert g.validate_command([0.5, 0.8, -0.8, 0.8]) is None
    assert g.validate_command((27.0, 0.0, 0.0, 0.0)) is None
    assert "thrust" in g.validate_command([math.nextafter(27.0, UP), 0, 0, 0])
    assert "rate q" in g.validate_command([10.0, 0.0, math.nextafter(-0.8, DOWN), 0.0])
    for i in range(4):
        for bad in (math.nan, math.inf, -math.inf):
            u = [10.0, 0.0, 0.0, 0.0]
            u[i] = bad
            assert "non-finite" in g.validate_command(u)
    assert g.validate_command([1.0, 2.0]) is not None
    assert g.validate_command(SimpleNamespace(u=(10.0, 0.0, 0.0, 0.0))) is None


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)
near_limits = st.one_of(finite_or_not, st.floats(-30.0, 30.0), st.sampled_from([0.5, 27.0, 0.8, -0.8, 0.0]))


@settings(max_examples=400, deadline=None)
@given(st.tuples(near_limits, near_limits, near_limits, near_limits))
def test_property_validate_command_matches_the_oracle(u):
    reason = fresh_guard().validate_command(list(u))
    assert (reason is None) == oracle_u(u), (u, reason)


@settings(max_examples=300, deadline=None)
@given(st.tuples(st.floats(0.5, 27.0), st.floats(-0.8, 0.8), st.floats(-0.8, 0.8), st.floats(-0.8, 0.8)))
def test_property_every_in_range_command_passes(u):
    assert fresh_guard().validate_command(list(u)) is None


def attitude(**kw):
    f = dict(time_boot_ms=100, type_mask=128, q=[1.0, 0.0, 0.0, 0.0], body_roll_rate=0.1, body_pitch_rate=-0.2,
             body_yaw_rate=0.0, thrust=0.47)
    f.update(kw)
    return f


def test_attitude_target_fields():
    g = fresh_guard(max_command_rate_radps=1.0)
    assert g.validate_command(attitude()) is None
    assert g.validate_command(attitude(thrust=1.0, body_roll_rate=1.0)) is None
    assert g.validate_command(attitude(thrust=math.nextafter(1.0, UP))) is not None
    assert g.validate_command(attitude(thrust=-0.01)) is not None
    assert g.validate_command(attitude(thrust=math.nan)) is not None
    assert g.validate_command(attitude(body_yaw_rate=math.inf)) is not None
    assert g.validate_command(attitude(body_pitch_rate=math.nextafter(-1.0, DOWN))) is not None
    assert g.validate_command(attitude(q=[math.nan, 0, 0, 0])) is not None
    assert "pitch" in g.validate_command(attitude(type_mask=130))  # PX4 drops the whole rate path
    assert "throttle" in g.validate_command(attitude(type_mask=128 | 64))
    assert g.validate_command(attitude(type_mask=0, q=[0.5, 0.5, 0.5, 0.5])) is None
    assert "unit" in g.validate_command(attitude(type_mask=0, q=[1.0, 1.0, 0.0, 0.0]))


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True), st.lists(near_limits, min_size=3, max_size=3))
def test_property_attitude_target_matches_the_oracle(thrust, rates):
    g = fresh_guard(max_command_rate_radps=0.8)
    f = attitude(thrust=thrust, body_roll_rate=rates[0], body_pitch_rate=rates[1], body_yaw_rate=rates[2])
    ok = math.isfinite(thrust) and 0.0 <= thrust <= 1.0 and all(math.isfinite(r) and abs(r) <= 0.8 for r in rates)
    assert (g.validate_command(f) is None) == ok


def position(**kw):
    f = dict(time_boot_ms=100, coordinate_frame=1, type_mask=0b100111111000, x=0.5, y=-0.5, z=-1.25, vx=0.0,
             vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.0)
    f.update(kw)
    return f


def test_position_target_fields():
    g = fresh_guard()
    assert g.validate_command(position()) is None
    assert g.validate_command(position(vx=math.nan)) is None  # ignored by type_mask
    assert g.validate_command(position(type_mask=0b100000000000, vx=math.nan)) is not None  # used: rejected
    assert g.validate_command(position(z=math.nan)) is not None
    assert "geofence" in g.validate_command(position(x=math.nextafter(3.0, UP)))
    assert g.validate_command(position(x=3.0)) is None
    assert g.validate_command({"foo": 1.0}) is not None


def test_real_vehicle_state_has_the_interface_the_guard_reads():
    vehicle = pytest.importorskip("nrd.telemetry.state")
    clock = SimpleNamespace(now=lambda: 5.0)
    state = vehicle.VehicleState(clock)
    for name in ("pose", "heartbeat", "battery", "rc"):
        assert state.age(name, 5.0) == math.inf
    assert state.rate_hz("pose", 5.0) == 0.0
    ev = fresh_guard().check(5.0, state, phase="stream")
    assert ev.kind == "heartbeat_lost"  # never heard from the autopilot
    assert [k for k, _ in fresh_guard().findings(5.0, state)] == ["heartbeat_lost", "pose_stale"]


# --- the guard as the one record of guard events and overruns ----------------------------------


def test_events_keep_every_latched_event_in_order_and_only_those():
    g = fresh_guard()
    v = FakeVehicle(remaining_pct=5.0)  # battery_low: return_land (severity 1)
    first = g.check(T, v, phase="track")
    assert first.kind == "battery_low"
    assert g.check(T, v, phase="track") is None  # the same again: no new event
    assert g.trigger(T, "bad_command", "thrust NaN").kind == "bad_command"  # abort_land (2) escalates
    assert g.trigger(T, "geofence", "outside") is None  # same severity: not latched, not an event
    assert [e.kind for e in g.events] == ["battery_low", "bad_command"]
    assert [e.kind for e in g.history] == ["battery_low", "bad_command", "geofence"]  # first of each kind
    s = g.summary()
    assert [e["kind"] for e in s["events"]] == ["battery_low", "bad_command"]
    assert s["latched"]["kind"] == "bad_command"


def test_every_kill_request_latches_and_is_returned():
    g = fresh_guard()
    a, b = g.kill(T), g.kill(T + 0.01)
    assert a is not None and b is not None and b.t == pytest.approx(T + 0.01)
    assert [e.kind for e in g.events] == ["kill", "kill"] and g.action == "force_disarm"


def test_overruns_total_counts_every_overrun_in_the_active_phases():
    g = fresh_guard()
    v = FakeVehicle()
    pattern = [True, True, False, True, False, False, True]
    for o in pattern:
        g.check(T, v, phase="track", overrun=o)
        g.note_setpoint(T)
    g.check(T, v, phase="done", overrun=True)  # inactive phase: not checked, not counted
    assert g.overruns == sum(pattern) and g.consecutive_overruns == 1
    g.reset()
    assert g.overruns == 0 and g.events == [] and g.latched is None
