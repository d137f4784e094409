"""The planned separation: closed-form fleets (hovers 1 m apart, three phases of a circle, crossing take-offs,
a lemniscate crossed at one time, a landing under another's path) and the segment distance against sampling."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.fleet.plan import (
    PlannedVehicle,
    SeparationPlanError,
    check_separation_plan,
    require_separation,
    segment_distance,
)
from nrd.flight.mission import MissionReference, MissionTimes
from nrd.trajectories import make_trajectory
from nrd.trajectories.placed import place

TIMES = MissionTimes(duration_s=20.0)


def _vehicle(name, traj, ground=(0.0, 0.0, 0.0), origin=(0.0, 0.0, 0.0), times=TIMES):
    return PlannedVehicle(name, MissionReference(traj, 0.0, ground, 0.0, times), origin)


def test_two_hovers_one_metre_apart():
    hover = make_trajectory("hover")
    fleet = [_vehicle("b", hover, origin=(0.0, 1.0, 0.0)), _vehicle("a", hover)]
    plan = require_separation(fleet, 0.5)
    assert plan.ok and plan.min_separation_m == pytest.approx(1.0, abs=1e-12) and plan.pair == ("a", "b")
    with pytest.raises(SeparationPlanError, match=r"a and b are planned 1\.000 m apart .*below min_separation_m "
                                                  r"1\.5 m: move their origins / offsets apart"):
        require_separation(fleet, 1.5)
    d = check_separation_plan(fleet, 1.5).to_dict()
    assert json.loads(json.dumps(d)) == d and d["violations"][0]["pair"] == ["a", "b"]


def _circle_fleet(duration_s):
    base = make_trajectory("circle_horizontal")
    fleet = []
    for k in range(3):
        traj = place(base, phase=k / 3)
        start = np.array(traj.sample(0.0).pos_ned_m)
        ground = (start[0] * 1.5 / 0.8, start[1] * 1.5 / 0.8, 0.0)  # radially outside the circle
        fleet.append(_vehicle(f"v{k}", traj, ground, times=MissionTimes(duration_s=duration_s)))
    return fleet


def test_three_phases_of_a_circle_keep_the_chord():
    # take-off radially inwards, settle and track 120 degrees apart: sqrt(3) r everywhere at radius r >= 0.8.
    # 22 s of tracking ends where the return stays outside the circle (other durations swing it inwards)
    plan = check_separation_plan(_circle_fleet(22.0), 0.5)
    assert plan.ok and plan.min_separation_m == pytest.approx(0.8 * math.sqrt(3.0), abs=1e-3)
    assert plan.phase == "track"
    assert "at least min_separation_m 0.5 m" in plan.describe()


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.floats(-0.3, 0.0)), min_size=3,
                max_size=3))
def test_a_memo_gives_the_plan_bit_for_bit_and_resamples_only_the_take_offs(grounds):
    """check_separation_plan(memo=...) (the fleet's arm gate): the paths after take-off are ground-independent
    (MissionReference: settle at the start, track, return there), so the memo'd plan from any other ground
    points equals the plain one exactly, and the second check samples nothing after the take-off."""
    base = make_trajectory("circle_horizontal")
    trajs = [place(base, phase=k / 3) for k in range(3)]
    times = MissionTimes(duration_s=6.0)

    def fleet(gs):
        return [_vehicle(f"v{k}", trajs[k], gs[k], times=times) for k in range(3)]

    memo: dict = {}
    check_separation_plan(fleet([(0.0, 0.0, 0.0)] * 3), 0.5, memo=memo)  # as before the flight (the file's grounds)
    assert len(memo) == 3
    live = fleet(grounds)
    calls = []
    for v in live:
        real = v.reference.output_at

        def counted(t, real=real):
            calls.append(t)
            return real(t)
        object.__setattr__(v.reference, "output_at", counted)
    with_memo = check_separation_plan(live, 0.5, memo=memo).to_dict()
    t_end = live[0].reference.t_end  # each vehicle's landing point (one sample) and its take-off: nothing else
    assert calls and [t for t in calls if t >= times.takeoff_duration_s] == [t_end] * 3
    assert len(memo) == 3
    assert with_memo == check_separation_plan(fleet(grounds), 0.5).to_dict()


def test_the_return_is_checked_too():
    plan = check_separation_plan(_circle_fleet(21.0), 0.5)  # the quintic returns converge: < 0.1 m
    assert not plan.ok and plan.phase == "return" and len(plan.violations) == 3


def test_crossing_take_offs_are_refused_whatever_the_timing():
    # a climbs (-1, 0, 0) -> (1, 0, -1.25) and b (-0.5, -1/7, 0) -> (-0.5, 1, -2.5): both through (-0.5, 0, -0.3125),
    # a at a quarter of its climb, b at an eighth; on the shared clock they are >= 0.27 m apart
    a = _vehicle("a", make_trajectory("hover", center_ned_m=(1.0, 0.0, 0.0)), ground=(-1.0, 0.0, 0.0))
    b = _vehicle("b", make_trajectory("hover", center_ned_m=(-0.5, 1.0, -1.25)), ground=(-0.5, -1.0 / 7.0, 0.0))
    plan = check_separation_plan([a, b], 0.5)
    assert not plan.ok and plan.phase == "takeoff (any timing)" and math.isnan(plan.t_s)
    assert plan.min_separation_m == pytest.approx(0.0, abs=1e-12) and plan.pair == ("a", "b")
    assert plan.to_dict()["t_s"] is None
    with pytest.raises(SeparationPlanError, match=r"a and b are planned 0\.000 m apart \(takeoff \(any timing\)\)"):
        require_separation([a, b], 0.5)


def test_a_lemniscate_crossed_at_the_same_time():
    # b = a turned by pi about the centre: |p_b - p_a| = 2 |p_a - centre| horizontally, 0 at the crossing.
    # Phase 1/4: starts (0, +-0.35); the centre at inner time P/2, i.e. tau = P/4, after the 1 s ramp at
    # t = takeoff 4 + settle 2 + P/4 + ramp/2
    lem = make_trajectory("lemniscate", ramp_s=1.0)
    times = MissionTimes(duration_s=3.0)
    a = _vehicle("a", place(lem, phase=0.25), ground=(0.0, 1.0, 0.0), times=times)
    b = _vehicle("b", place(lem, phase=0.25, rotation_rad=math.pi), ground=(0.0, -1.0, 0.0), times=times)
    dt = 0.02
    plan = check_separation_plan([a, b], 0.3, dt_s=dt)
    t_cross = 4.0 + 2.0 + 6.28 / 4 + 0.5
    assert not plan.ok and plan.phase == "track" and abs(plan.t_s - t_cross) <= dt
    assert plan.min_separation_m < 0.8 * dt * 2  # speed at the centre < 0.8 m/s, two of them
    assert "t = 8.0" in plan.describe() and "change the phases" in plan.describe()


def test_a_landing_under_a_path_still_flown():
    # a hovers at (0, 0, -1.25) for 0.5 s and lands; b circles (centre (0.8, 0, -0.6)) through (0, 0, -0.6),
    # 0.65 m under a while a hovers, and again after a's t_end (6 + P (1 + k)): through a's landing column
    a = _vehicle("a", make_trajectory("hover"), times=MissionTimes(duration_s=0.5))
    traj_b = make_trajectory("circle_horizontal", center_ned_m=(0.8, 0.0, 0.65))
    b = _vehicle("b", traj_b, ground=(1.6, 0.0, 0.0), times=MissionTimes(duration_s=10.0))
    plan = check_separation_plan([a, b], 0.5)
    assert not plan.ok and plan.phase == "landing (any timing)"
    assert plan.min_separation_m == pytest.approx(0.0, abs=0.03)


def test_one_vehicle_and_no_vehicle():
    plan = check_separation_plan([_vehicle("solo", make_trajectory("hover"))], 1.0)
    assert plan.ok and plan.min_separation_m == math.inf and plan.to_dict()["planned_separation_m"] is None
    assert "fewer than 2 vehicles" in plan.describe()
    assert check_separation_plan([], 1.0).ok


vec = st.tuples(*[st.floats(-3.0, 3.0)] * 3)


@settings(max_examples=120, deadline=None)
@given(p0=vec, p1=vec, q0=vec, q1=vec)
def test_segment_distance_against_dense_sampling(p0, p1, q0, q1):
    d = segment_distance(p0, p1, q0, q1)
    n = 301
    s = np.linspace(0.0, 1.0, n)[:, None]
    P = np.array(p0) + s * (np.array(p1) - np.array(p0))
    Q = np.array(q0) + s * (np.array(q1) - np.array(q0))
    sampled = np.linalg.norm(P[:, None, :] - Q[None, :, :], axis=2).min()
    lip = (math.dist(p0, p1) + math.dist(q0, q1)) / (2 * (n - 1))  # half a step on each
    assert d <= sampled + 1e-9
    assert sampled <= d + lip + 1e-9
    assert segment_distance(q1, q0, p1, p0) == pytest.approx(d, abs=1e-9)  # symmetric, direction-free


def test_segment_distance_parallel_and_degenerate():
    x = (1.0, 0.0, 0.0)
    assert segment_distance((0, 0, 0), x, (0, 1, 0), (1, 1, 0)) == pytest.approx(1.0)  # parallel, overlapping
    assert segment_distance((0, 0, 0), x, (3, 1, 0), (2, 1, 0)) == pytest.approx(math.sqrt(2.0))  # parallel, apart
    assert segment_distance((0, 0, 0), x, (0.5, 0, 0), (4, 0, 0)) == pytest.approx(0.0)  # collinear overlap
    assert segment_distance((0, 0, 0), x, (3, 0, 0), (4, 0, 0)) == pytest.approx(2.0)  # collinear gap
    assert segment_distance((0, 0, 0), (0, 0, 0), (3, 4, 0), (3, 4, 0)) == pytest.approx(5.0)  # two points
    assert segment_distance((0.5, 2, 0), (0.5, 2, 0), (0, 0, 0), x) == pytest.approx(2.0)  # point, segment
    assert segment_distance((0, 0, 0), x, (2, 1, 0), (2, 1, 0)) == pytest.approx(math.sqrt(2.0))  # beyond its end
    assert segment_distance((-1, 0, 0), x, (0, -1, 1), (0, 1, 1)) == pytest.approx(1.0)  # skew, crossing above


@pytest.mark.parametrize("make, match", [
    (lambda v: check_separation_plan([v, v], 0.5), "vehicle names must be unique, repeated: a"),
    (lambda v: check_separation_plan([v], -1.0), "min_separation_m must be a finite number >= 0 m"),
    (lambda v: check_separation_plan([v], 0.5, dt_s=0.0), "dt_s must be > 0 s"),
    (lambda v: check_separation_plan([v, "b"], 0.5), "vehicles must be PlannedVehicle"),
    (lambda v: PlannedVehicle("b", v.reference, (0.0, 0.0)), "vehicle 'b': origin_room_ned_m must be 3 numbers"),
    (lambda v: PlannedVehicle("b", make_trajectory("hover"), (0, 0, 0)), "must be a nrd.flight.mission.Mission"),
    (lambda v: PlannedVehicle("", v.reference, (0, 0, 0)), "name must be a non-empty string"),
])
def test_bad_inputs_are_clear_errors(make, match):
    with pytest.raises(ValueError, match=match):
        make(_vehicle("a", make_trajectory("hover")))
