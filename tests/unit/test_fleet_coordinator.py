"""FleetCoordinator (nrd.fleet.coordinator) over fake daemons: the arm gate, the live plan's refusal, the shared
start of tracking, the gates' timeout, one abort for all, the separation guard and the closest pair, each against
numbers worked out by hand here (room position = local pose + origin + velocity x pose age, age capped at 1 s)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from nrd.fleet.coordinator import FleetCoordinator, FleetMember, GateSettings
from nrd.flight.mission import Mission, MissionTimes, Phase
from nrd.trajectories import make_trajectory
from tests.unit.test_mission import FakeVehicle, Handle

START = np.array([0.0, 0.0, -1.25])
TIMES = MissionTimes()  # stream_before_offboard_s 1.0, settle_s 2.0


class FakeMission:
    def __init__(self, phase=Phase.WAIT_POSE, t_phase=0.0):
        self.phase, self.t_phase, self.times = phase, t_phase, TIMES
        self.outcome = self.abort_reason = None
        self.reference = SimpleNamespace(start_ned_m=START.copy())
        self.hold_arm = self.hold_track = False
        self.started_at = []

    @property
    def finished(self):
        return self.phase == Phase.DONE

    def start_tracking_at(self, t):
        self.hold_track = False
        self.started_at.append(t)


class FakeDaemon:
    def __init__(self, mission=None, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), t_recv=0.0):
        self.mission = mission or FakeMission()
        self.vehicle = SimpleNamespace(pose=SimpleNamespace(pos_ned_m=pos, vel_ned_mps=vel, t_recv=t_recv))
        self.requests = []

    def request_guard(self, kind, reason):
        self.requests.append((kind, reason))

    def set_pose(self, pos, vel=(0.0, 0.0, 0.0), t_recv=0.0):
        self.vehicle.pose = SimpleNamespace(pos_ned_m=tuple(pos), vel_ned_mps=tuple(vel), t_recv=t_recv)


NAMES = ("alpha", "bravo", "charlie")


def _fleet(n=3, origins=None, plan_check=None, **settings):
    daemons = [FakeDaemon() for _ in range(n)]
    origins = origins or [(2.0 * i, 0.0, 0.0) for i in range(n)]
    members = [FleetMember(NAMES[i], d, tuple(origins[i])) for i, d in enumerate(daemons)]
    return FleetCoordinator(members, GateSettings(**settings), plan_check=plan_check), daemons


def _phase(daemons, phase, t_phase=0.0):
    for d in daemons:
        d.mission.phase, d.mission.t_phase = phase, t_phase


def _kinds(d):
    return [k for k, _ in d.requests]


# --- construction and the arm gate ------------------------------------------------------------------------------


def test_every_mission_is_held_at_both_gates_from_the_start():
    _, daemons = _fleet()
    assert all(d.mission.hold_arm and d.mission.hold_track for d in daemons)


def test_arm_gate_opens_only_once_every_vehicle_streamed_long_enough():
    c, ds = _fleet()
    for d, t0 in zip(ds, (0.0, 0.25, 0.5)):
        d.mission.phase, d.mission.t_phase = Phase.STREAM, t0
    c.step(1.0)  # alpha 1.0 s, bravo 0.75 s, charlie 0.5 s
    c.step(1.25)  # charlie 0.75 s
    assert c.state == "arm_gate" and all(d.mission.hold_arm for d in ds)
    c.step(1.5)  # charlie 1.0 s = stream_before_offboard_s
    assert c.state == "track_gate" and not any(d.mission.hold_arm for d in ds)
    assert all(d.mission.hold_track for d in ds)  # the track gate still holds
    assert [e for e in c.events if e[1] == "fleet_gate"][0][0] == 1.5
    assert all(d.requests == [] for d in ds)


def test_one_vehicle_not_streaming_keeps_the_arm_gate_shut():
    c, ds = _fleet()
    _phase(ds, Phase.STREAM)
    ds[2].mission.phase = Phase.WAIT_POSE
    for t in np.arange(1.0, 10.0, 0.5):
        c.step(float(t))
    assert c.state == "arm_gate" and all(d.mission.hold_arm for d in ds)


def test_a_second_call_at_the_same_time_does_nothing():
    c, ds = _fleet()
    _phase(ds, Phase.STREAM)
    c.step(0.5)
    for d in ds:
        d.mission.t_phase = -1.0  # would open the gate if this tick were evaluated again
    c.step(0.5)
    c.step(0.4)
    assert c.state == "arm_gate"
    c.step(0.51)
    assert c.state == "track_gate"


def test_live_plan_sees_the_measured_ground_positions_and_an_ok_plan_arms():
    seen = []

    def plan(grounds):
        seen.append(grounds)
        return SimpleNamespace(ok=True, describe=lambda: "fine")

    c, ds = _fleet(plan_check=plan)
    for i, d in enumerate(ds):
        d.set_pose((0.1 * i, -0.2, 0.0))
    _phase(ds, Phase.STREAM)
    c.step(1.0)
    assert seen == [{"alpha": (0.0, -0.2, 0.0), "bravo": (0.1, -0.2, 0.0), "charlie": (0.2, -0.2, 0.0)}]
    assert c.state == "track_gate" and c.refused is None and c.live_plan.ok


def test_a_live_plan_that_is_not_ok_refuses_every_vehicle_and_arms_none():
    bad = SimpleNamespace(ok=False, describe=lambda: "alpha and bravo 0.21 m apart at t = 3.00 s")
    c, ds = _fleet(plan_check=lambda grounds: bad)
    _phase(ds, Phase.STREAM)
    c.step(1.0)
    assert c.state == "aborted" and "0.21 m apart" in c.refused
    assert all(d.mission.hold_arm for d in ds)  # no gate released
    for d in ds:
        assert _kinds(d) == ["fleet_abort"] and "refused before arming" in d.requests[0][1]
    for t in (1.1, 1.2, 5.0):  # nothing more, and the gates stay shut
        c.step(t)
    assert all(len(d.requests) == 1 and d.mission.hold_arm for d in ds)


# --- the track gate ------------------------------------------------------------------------------------------------


def _to_track_gate(**settings):
    c, ds = _fleet(**settings)
    _phase(ds, Phase.STREAM)
    c.step(1.0)
    assert c.state == "track_gate"
    return c, ds


def _settle(ds, t_phase, off=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0)):
    for d in ds:
        d.mission.phase, d.mission.t_phase = Phase.SETTLE, t_phase
        d.set_pose(START + np.array(off), vel)


def test_track_gate_starts_every_vehicle_at_one_shared_time_two_periods_on():
    c, ds = _to_track_gate(period_s=0.02)
    _settle(ds, 5.0, off=(0.1, 0.0, 0.0), vel=(0.0, 0.15, 0.0))
    ds[2].mission.t_phase = 6.0  # the last one reached its start later
    c.step(7.0)
    c.step(7.99)
    assert c.state == "track_gate" and all(d.mission.started_at == [] for d in ds)
    c.step(8.0)  # charlie's settle_s (2.0 s) is up
    assert c.state == "tracking" and c.t_start_tracking == pytest.approx(8.04)
    assert [d.mission.started_at for d in ds] == [[c.t_start_tracking]] * 3
    c.step(8.01)
    assert all(len(d.mission.started_at) == 1 for d in ds)  # released once


@pytest.mark.parametrize("what, value, settled", [
    ("offset", 0.14, True), ("offset", 0.16, False),
    ("speed", 0.19, True), ("speed", 0.21, False),
])
def test_track_gate_tolerance_and_speed(what, value, settled):
    c, ds = _to_track_gate()  # settle_tolerance_m 0.15, settle_speed_mps 0.2
    _settle(ds, 2.0)
    if what == "offset":  # 3-4-5: the error is the norm, not one axis
        ds[1].set_pose(START + np.array([0.6, 0.0, 0.8]) * value)
    else:
        ds[1].set_pose(START, vel=np.array([0.0, 0.8, -0.6]) * value)
    c.step(5.0)
    assert (c.state == "tracking") == settled


def test_a_vehicle_not_in_settle_keeps_the_track_gate_shut():
    c, ds = _to_track_gate()
    _settle(ds, 2.0)
    ds[0].mission.phase = Phase.TAKEOFF
    c.step(10.0)
    assert c.state == "track_gate" and all(d.mission.started_at == [] for d in ds)


# --- the gates' timeout -----------------------------------------------------------------------------------------


def test_arm_gate_timeout_aborts_all_naming_who_was_waited_for():
    c, ds = _fleet(sync_timeout_s=5.0)
    _phase(ds, Phase.STREAM)
    ds[1].mission.phase = Phase.WAIT_POSE
    c.step(0.5)  # the gate's clock starts here
    c.step(5.5)  # exactly sync_timeout_s: still waiting
    assert c.state == "arm_gate" and all(d.requests == [] for d in ds)
    c.step(5.51)
    assert c.state == "aborted"
    for d in ds:
        assert _kinds(d) == ["fleet_abort"]
        reason = d.requests[0][1]
        assert "bravo" in reason and "alpha" not in reason and "charlie" not in reason and "sync_timeout_s" in reason
    assert all(d.mission.hold_arm for d in ds)


def test_track_gate_timeout_counts_from_the_arm_release():
    c, ds = _to_track_gate(sync_timeout_s=10.0)  # released at t = 1.0
    _settle(ds, 5.0)
    ds[2].set_pose(START + np.array([1.0, 0.0, 0.0]))  # never settles
    ds[0].set_pose(START + np.array([0.5, 0.0, 0.0]))
    c.step(2.0)  # the track gate's clock starts at its first tick
    c.step(12.0)
    assert c.state == "track_gate"
    c.step(12.01)
    assert c.state == "aborted"
    reason = ds[1].requests[0][1]
    assert "alpha, charlie not settled" in reason and "bravo" not in reason
    assert all(d.mission.started_at == [] for d in ds)


# --- one abort for all -------------------------------------------------------------------------------------------


def test_one_aborted_mission_lands_every_other_unfinished_vehicle_exactly_once():
    c, ds = _fleet(n=3)
    _phase(ds, Phase.TRACK)
    c.state = "tracking"
    ds[2].mission.phase = Phase.DONE  # already down: not asked
    ds[0].mission.outcome, ds[0].mission.abort_reason = "aborted", "geofence: outside the box"
    for t in (10.0, 10.01, 10.02, 11.0):
        c.step(t)
    assert ds[0].requests == []  # its own guard lands it
    assert ds[1].requests == [("fleet_abort", "alpha: geofence: outside the box")]
    assert ds[2].requests == []
    assert c.state == "aborted" and c.aborted_by == "alpha"


def test_a_mission_that_ends_before_tracking_aborts_the_fleet():
    c, ds = _fleet()
    _phase(ds, Phase.STREAM)
    ds[1].mission.phase = Phase.DONE  # ended (e.g. refused at preflight) with no abort reason recorded
    c.step(0.3)
    assert c.state == "aborted" and c.aborted_by == "bravo"
    assert _kinds(ds[0]) == ["fleet_abort"] and _kinds(ds[2]) == ["fleet_abort"] and ds[1].requests == []


def test_a_completed_mission_while_tracking_is_not_an_abort():
    c, ds = _fleet()
    _phase(ds, Phase.LAND)
    c.state = "tracking"
    ds[0].mission.phase, ds[0].mission.outcome = Phase.DONE, "completed"
    c.step(30.0)
    assert c.state == "tracking" and all(d.requests == [] for d in ds)


# --- the separation guard ------------------------------------------------------------------------------------------


def _head_on(horizon_s, guard_m=0.3):
    """alpha (local (1, 0, -1), origin (-1, 0, 0): room (0, 0, -1)) at +1 m/s North, bravo at room (1, 0, -1) at
    -1 m/s, charlie far away: d = 1 m, w = -2 m/s, t* = 0.5 s, predicted |1 - 2 min(H, 0.5)|."""
    c, ds = _fleet(origins=[(-1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 10.0, 0.0)], horizon_s=horizon_s,
                   guard_m=guard_m)
    _phase(ds, Phase.TRACK)
    c.state = "tracking"
    ds[0].set_pose((1.0, 0.0, -1.0), (1.0, 0.0, 0.0), t_recv=20.0)
    ds[1].set_pose((1.0, 0.0, -1.0), (-1.0, 0.0, 0.0), t_recv=20.0)
    ds[2].set_pose((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), t_recv=20.0)
    return c, ds


@pytest.mark.parametrize("horizon_s, predicted, breach", [(0.3, 0.4, False), (0.4, 0.2, True), (0.5, 0.0, True)])
def test_predicted_breach_lands_the_pair_by_separation_and_the_others_by_fleet_abort(horizon_s, predicted, breach):
    c, ds = _head_on(horizon_s)
    for t in (20.0, 20.01, 20.02):
        c.step(t)
    if not breach:
        assert c.breach is None and all(d.requests == [] for d in ds)
        return
    assert c.breach["pair"] == ["alpha", "bravo"]
    assert c.breach["t_s"] == 20.0 and c.breach["distance_m"] == pytest.approx(1.0)
    assert c.breach["predicted_m"] == pytest.approx(predicted, abs=1e-12)
    assert c.breach["t_ahead_s"] == pytest.approx(min(horizon_s, 0.5))
    assert _kinds(ds[0]) == ["separation"] and _kinds(ds[1]) == ["separation"]
    assert _kinds(ds[2]) == ["fleet_abort"] and "alpha and bravo" in ds[2].requests[0][1]
    assert c.state == "aborted"


def test_a_breach_on_the_ground_is_not_one():
    c, ds = _head_on(0.5)
    _phase(ds, Phase.STREAM)
    c.state = "arm_gate"
    c.step(20.0)
    assert c.breach is None and all("separation" not in _kinds(d) for d in ds)


def test_the_separation_guard_still_watches_after_a_fleet_abort():
    c, ds = _head_on(0.5)
    ds[1].set_pose((50.0, 0.0, -1.0), t_recv=20.0)  # bravo far away at first
    ds[2].mission.outcome, ds[2].mission.abort_reason = "aborted", "geofence"
    ds[2].mission.phase = Phase.LAND
    c.step(20.0)
    assert _kinds(ds[0]) == ["fleet_abort"] and _kinds(ds[1]) == ["fleet_abort"] and ds[2].requests == []
    assert c.breach is None
    ds[1].set_pose((1.0, 0.0, -1.0), (-1.0, 0.0, 0.0), t_recv=20.01)  # now head-on with alpha while landing
    c.step(20.01)
    assert c.breach is not None and c.breach["pair"] == ["alpha", "bravo"]
    assert _kinds(ds[0]) == ["fleet_abort", "separation"] and _kinds(ds[1]) == ["fleet_abort", "separation"]
    c.step(20.02)
    assert len(ds[0].requests) == len(ds[1].requests) == 2  # once


# --- the closest pair ---------------------------------------------------------------------------------------------


def _three_apart(phases):
    """At t = 10 (by hand: room = pos + origin + vel * min(max(10 - t_recv, 0), 1)):
    alpha (0, 0, -1) + (2, 0, 0) + (0.5, 0, 0) 0.2 = (2.1, 0, -1)
    bravo (0, 0, -1) + (0, 1, 0) (fresh) = (0, 1, -1)
    charlie (1, 1, -1) + (0, -1, 0) 0.5 = (1, 0.5, -1)
    a-b sqrt(5.41), a-c sqrt(1.46), b-c sqrt(1.25); no pair closes over the horizon (t* clamps to 0)."""
    c, ds = _fleet(origins=[(2.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 0.0)])
    for d, ph in zip(ds, phases):
        d.mission.phase = ph
    c.state = "tracking"
    ds[0].set_pose((0.0, 0.0, -1.0), (0.5, 0.0, 0.0), t_recv=9.8)
    ds[1].set_pose((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), t_recv=10.0)
    ds[2].set_pose((1.0, 1.0, -1.0), (0.0, -1.0, 0.0), t_recv=9.5)
    return c, ds


def test_room_state_is_the_pose_plus_origin_extrapolated_by_its_age():
    c, ds = _three_apart([Phase.TRACK] * 3)
    p, v = c.room_state(c.members[0], 10.0)
    assert np.allclose(p, (2.1, 0.0, -1.0), atol=1e-12) and np.allclose(v, (0.5, 0.0, 0.0))
    p, _ = c.room_state(c.members[2], 10.0)
    assert np.allclose(p, (1.0, 0.5, -1.0), atol=1e-12)
    p, _ = c.room_state(c.members[2], 13.0)  # 3.5 s old: extrapolated 1 s at most
    assert np.allclose(p, (1.0, 0.0, -1.0), atol=1e-12)
    p, _ = c.room_state(c.members[0], 9.0)  # a pose from the future: age 0
    assert np.allclose(p, (2.0, 0.0, -1.0), atol=1e-12)
    ds[1].vehicle.pose = None
    assert c.room_state(c.members[1], 10.0) is None


def test_min_separation_tracks_the_closest_pair_with_any_of_it_airborne():
    c, ds = _three_apart([Phase.TRACK] * 3)
    c.step(10.0)
    assert c.min_separation_m == pytest.approx(math.sqrt(1.25), abs=1e-12)
    assert c.min_separation_pair == ("bravo", "charlie") and c.min_separation_t == 10.0
    assert c.breach is None and all(d.requests == [] for d in ds)
    ds[2].set_pose((5.0, 5.0, -1.0), t_recv=10.5)  # farther later: the minimum stays
    c.step(10.5)
    assert c.min_separation_m == pytest.approx(math.sqrt(1.25)) and c.min_separation_t == 10.0


def test_pairs_with_neither_airborne_do_not_count():
    c, _ = _three_apart([Phase.TRACK, Phase.STREAM, Phase.WAIT_POSE])  # bravo, charlie on the ground
    c.step(10.0)
    assert c.min_separation_m == pytest.approx(math.sqrt(1.46), abs=1e-12)
    assert c.min_separation_pair == ("alpha", "charlie")


def test_landing_counts_as_airborne_and_nothing_airborne_records_nothing():
    c, _ = _three_apart([Phase.STREAM, Phase.WAIT_LANDED, Phase.STREAM])
    c.step(10.0)
    assert c.min_separation_m == pytest.approx(math.sqrt(1.25)) and c.min_separation_pair == ("bravo", "charlie")
    c2, _ = _three_apart([Phase.STREAM] * 3)
    c2.step(10.0)
    assert c2.min_separation_m == math.inf and c2.min_separation_t is None


# --- with real missions ---------------------------------------------------------------------------------------


class RealDaemon:
    """A daemon's surface for the coordinator around a real Mission; its vehicle flies the reference exactly."""

    def __init__(self, pos, pose_delay_s):
        self.sent = []
        self.mission = Mission(make_trajectory("hover"), MissionTimes(duration_s=3.0, command_timeout_s=1.0),
                               self._send)
        self.vehicle = FakeVehicle()  # tests/unit/test_mission.py's scripted vehicle, with a velocity
        self.vehicle.pose = SimpleNamespace(pos_ned_m=tuple(pos), vel_ned_mps=(0.0, 0.0, 0.0),
                                            quat_wxyz=(1.0, 0.0, 0.0, 0.0), t_recv=0.0)
        self.delay = pose_delay_s  # the vehicle starts answering (streaming) this late
        self.requests = []

    def _send(self, cmd, *params):
        self.sent.append((cmd, t_now[0]))
        return Handle({176: 0, 400: 0, 21: 0}.get(cmd))

    def request_guard(self, kind, reason):
        self.requests.append((kind, reason))

    def tick(self, t):
        m, v = self.mission, self.vehicle
        if t < self.delay:
            return
        if m.phase == Phase.OFFBOARD:
            v.heartbeat.mode_name = "OFFBOARD"
        if m.phase == Phase.ARM:
            v.heartbeat.armed = True
        if m.reference is not None and m.phase in Phase.AIRBORNE:
            v.landed_state.on_ground = False
            s = m.reference.sample(t)
            v.pose = SimpleNamespace(pos_ned_m=tuple(s.pos_ned_m), vel_ned_mps=tuple(s.vel_ned_mps),
                                     quat_wxyz=(1.0, 0.0, 0.0, 0.0), t_recv=t)
        m.step(t, v)


t_now = [0.0]


def test_real_missions_arm_together_and_track_from_one_shared_time():
    ds = [RealDaemon((0.0, 0.0, 0.0), 0.0), RealDaemon((0.0, 0.0, 0.0), 1.7)]
    members = [FleetMember("alpha", ds[0], (0.0, 0.0, 0.0)), FleetMember("bravo", ds[1], (3.0, 0.0, 0.0))]
    c = FleetCoordinator(members, GateSettings(period_s=0.01))
    ds[1].mission.times = MissionTimes(duration_s=3.0, command_timeout_s=1.0, takeoff_duration_s=6.0)
    t = 0.0
    while t < 20.0:
        t_now[0] = t
        for d in ds:
            d.tick(t)
        c.step(t)
        t = round(t + 0.01, 6)
    offboard = [[tt for cmd, tt in d.sent if cmd == 176] for d in ds]
    assert len(offboard[0]) == 1 and offboard[0] == offboard[1]  # the same tick: bravo came 1.7 s late
    tracks = [[e[0] for e in d.mission.events if e[1] == "phase" and e[2] == Phase.TRACK] for d in ds]
    assert len(tracks[0]) == 1 and tracks[0] == tracks[1]
    assert tracks[0][0] == pytest.approx(c.t_start_tracking, abs=0.011)
    # bravo's take-off was 2 s longer: it settled last, and alpha waited for it
    t_settle_b = [e[0] for e in ds[1].mission.events if e[1] == "phase" and e[2] == Phase.SETTLE][0]
    assert c.t_start_tracking == pytest.approx(t_settle_b + TIMES.settle_s + 0.02, abs=0.011)
    assert all(d.requests == [] for d in ds) and c.state == "tracking"
