"""PX4's ODOMETRY cross-check (nrd.pose.crosscheck; issue #25 rows 5 and 10).

Expected values are derived here, not from the code: trajectories in closed form (piecewise-constant
acceleration, exact positions and velocities at every stamp), forged frames built as the attack in the issue
(the autopilot's ids, stamped 0.3 s ahead, drifting 0.5 m/s), and the bounds of the module docstring
(A dt^2 / 4 + 0.03 m per axis; 0.1 s ahead of PX4's clock; 10 rejections within 1 s are a conflict).
Through the state cache (VehicleState.update with real pymavlink frames) where the issue's behaviour is
at stake, on the pure class where its rules are.
"""

from __future__ import annotations

import math
import random
from types import SimpleNamespace

from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.flight.guard import ACTIONS, Guard
from nrd.pose.crosscheck import CONFLICT_COUNT, OdometryCrossCheck
from nrd.telemetry.state import VehicleState
from tests.unit.test_vehicle_state import FakeClock, attitude_quaternion, heartbeat, local_position, odometry

T0 = 100.0  # the daemon's clock at PX4's boot (PX4 stamps from 0)
LATENCY = 0.006  # PX4 SITL's median sample age on arrival (PX4_MAVLINK.md "Timing")


def trajectory(segments, t):
    """Exact position and velocity at ``t`` of a point starting at rest at (0, 0, -1) under piecewise-constant
    acceleration ``segments`` = [(duration, (ax, ay, az)), ...] (the last one held)."""
    p, v, t_left = [0.0, 0.0, -1.0], [0.0, 0.0, 0.0], t
    for i, (dur, a) in enumerate(segments):
        h = t_left if i == len(segments) - 1 else min(dur, t_left)
        p = [p[k] + v[k] * h + 0.5 * a[k] * h * h for k in range(3)]
        v = [v[k] + a[k] * h for k in range(3)]
        t_left -= h
        if t_left <= 0.0:
            break
    return tuple(p), tuple(v)


def px4_link(lpn=True, att=True, hz=100.0, lpn_every=3, seconds=2.0, segments=((10.0, (0.0, 0.0, 0.0)),)):
    """PX4's stream as (t_recv, message, truth position) in arrival order: ODOMETRY at ``hz`` (stamps on PX4's
    clock), LOCAL_POSITION_NED every ``lpn_every``-th sample and ATTITUDE_QUATERNION with each (same stamp)."""
    out = []
    n = int(seconds * hz)
    for i in range(n):
        s = 0.5 + i / hz
        p, v = trajectory(segments, s)
        t = T0 + s + LATENCY
        out.append((t, odometry(int(round(s * 1e6)), p, v), p))
        if i % lpn_every == 0:
            if lpn:
                out.append((t + 0.0002, local_position(int(round(s * 1000)), p, v), p))
            if att:
                out.append((t + 0.0003, attitude_quaternion(int(round(s * 1000))), p))
    return out


def forged(real, start_s, lead_s=0.3, drift=(0.5, 0.0, 0.0), every=1, offset=(0.0, 0.0, 0.0)):
    """The issue's row-5 attack: for each real ODOMETRY from ``start_s`` on (PX4 time), a copy with the
    autopilot's ids stamped ``lead_s`` ahead and its position drifting ``drift`` m/s from the attack's start
    (velocity the real one + the drift, so the forged stream is consistent with itself), ``offset`` m off from the
    start, every ``every``-th real frame, sent just after it."""
    out = []
    k = 0
    for t, msg, p in real:
        if msg.get_type() != "ODOMETRY" or msg.time_usec * 1e-6 < start_s:
            continue
        k += 1
        if k % every:
            continue
        s = msg.time_usec * 1e-6
        e = s - start_s
        fp = tuple(p[i] + offset[i] + drift[i] * e for i in range(3))
        fv = (msg.vx + drift[0], msg.vy + drift[1], msg.vz + drift[2])
        out.append((t + 0.0001, odometry(int(round((s + lead_s) * 1e6)), fp, fv), None))
    return out


def fly(messages):
    """Feed ``messages`` (t_recv, msg, truth) in time order to a VehicleState; the poses it took, with the truth
    of the real frame each one came from (None: a forged one)."""
    clock = FakeClock(T0)
    v = VehicleState(clock)
    assert v.update(heartbeat(), T0)
    taken = []
    for t, msg, truth in sorted(messages, key=lambda m: m[0]):
        clock.t = t
        before = v.pose
        v.update(msg, t)
        if v.pose is not before:
            taken.append((t, v.pose, truth))
    return v, taken


def conflict_of(v):
    return Guard.pose_conflict(v)


# --------------------------------------------------------------------------- nominal


def test_a_clean_stream_is_used_whole_and_never_conflicts():
    real = px4_link(segments=((0.8, (2.0, -1.0, -3.0)), (0.7, (-4.0, 3.0, 2.0)), (1.0, (0.0, 0.0, 0.0))))
    v, taken = fly(real)
    n_odo = sum(1 for _, m, _ in real if m.get_type() == "ODOMETRY")
    assert len(taken) == n_odo
    assert conflict_of(v) is None and v.counters["pose_conflicts"] == 0
    assert all(v.counters[k] == 0 for k in ("pose_rejected_stamp", "pose_rejected_motion", "pose_rejected_lpn",
                                            "pose_out_of_order", "lpn_contradicts", "pose_rejected_attitude"))


@settings(max_examples=60, deadline=None)
@given(segments=st.lists(st.tuples(st.floats(0.02, 0.6),
                                   st.tuples(*[st.floats(-30.0, 30.0)] * 3)), min_size=1, max_size=6),
       gaps=st.lists(st.sampled_from((0.008, 0.016, 0.024, 0.032, 0.040)), min_size=20, max_size=80),
       seed=st.integers(0, 2 ** 32 - 1), lpn_every=st.integers(2, 5))
def test_constant_acceleration_pieces_with_noise_never_flag(segments, gaps, seed, lpn_every):
    """Any vehicle within |a| <= 30 m/s^2 per axis (the bound's A is 40), stamps 8-40 ms apart on PX4's 8 ms grid,
    position noise up to 2 mm and velocity noise up to 1 cm/s per sample (sitl_mock's realistic estimator), with
    LOCAL_POSITION_NED from the same samples: no frame rejected, no conflict."""
    c = OdometryCrossCheck()
    rng = random.Random(seed)
    s, t = 0.5, T0
    for i, gap in enumerate(gaps):
        s += gap
        p, vel = trajectory(segments, s)
        n = [rng.uniform(-0.002, 0.002) for _ in range(3)] + [rng.uniform(-0.01, 0.01) for _ in range(3)]
        pn = tuple(p[k] + n[k] for k in range(3))
        vn = tuple(vel[k] + n[3 + k] for k in range(3))
        t = T0 + s + LATENCY
        if i % lpn_every == 0:
            c.on_local_position(t - 0.0001, s, pn, vn)
            c.on_attitude(t - 0.0001, s, (1.0, 0.0, 0.0, 0.0))
        verdict = c.check(t, s, pn, vn, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0)
        assert verdict.use, (i, verdict)
        c.accepted(t, s, pn, vn, 0)
    assert c.conflict is None and sum(c.counters.values()) == 0


def test_px4s_own_boot_time_resets_pass():
    """Real PX4 SITL's recording: reset_counter 4 -> 6 -> 8 -> 10 -> 11 in the first 3.2 s after boot, the pose
    moving <= 3.6 mm: a reset that does not jump is PX4's, believed without LOCAL_POSITION_NED."""
    c = OdometryCrossCheck()
    for i, reset in enumerate((4, 4, 6, 6, 8, 10, 10, 11, 11)):
        s = 0.75 + 0.032 * i
        p = (0.001 * (i % 3), 0.0, -0.002 * (i % 2))
        assert c.check(T0 + s, s, p, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), reset).use
        c.accepted(T0 + s, s, p, (0.0, 0.0, 0.0), reset)
    assert c.conflict is None and c.counters["pose_rejected_reset"] == 0


# --------------------------------------------------------------------------- row 5: a stream taken over by stamps


def test_row5_frames_stamped_ahead_never_become_the_pose_and_the_real_ones_are_kept():
    """The issue's attack with PX4's other streams on (sim.yaml: ATTITUDE_QUATERNION 50 Hz, LOCAL_POSITION_NED
    30 Hz): before, the forged frames became the pose and the real ones were dropped as out of order."""
    real = px4_link(seconds=2.0)
    v, taken = fly(real + forged(real, start_s=1.0))
    assert all(truth is not None for _, _, truth in taken), "a forged frame became the pose"
    n_real = sum(1 for _, m, _ in real if m.get_type() == "ODOMETRY")
    assert len(taken) == n_real  # every real frame used: none "out of order"
    assert v.counters["pose_out_of_order"] == 0
    assert v.counters["pose_rejected_stamp"] == n_real - 50  # every forged frame (from 1.0 s: 100 of 200 real)
    # someone else is sending with the autopilot's ids: a conflict, found within CONFLICT_COUNT forged frames
    reason = conflict_of(v)
    assert reason is not None and "rejected" in reason
    finding = [k for k, _ in Guard().findings(v.pose.t_recv, v) if k == "pose_conflict"]
    assert finding == ["pose_conflict"] and ACTIONS["pose_conflict"] == "px4_hold_land"
    src = v.sources["px4"].crosscheck
    assert src.conflict_t <= T0 + 1.0 + LATENCY + (CONFLICT_COUNT - 1) / 100.0 + 0.001


def test_row5_with_only_odometry_streaming_the_run_of_out_of_order_frames_is_a_conflict():
    """ATTITUDE_QUATERNION and LOCAL_POSITION_NED off, no TIMESYNC: no clock to hold the stamps against; the forged
    frames then win the order rule, and the run of real frames dropped as out of order is the conflict."""
    real = px4_link(lpn=False, att=False, seconds=2.0)
    v, taken = fly(real + forged(real, start_s=1.0))
    c = v.sources["px4"].crosscheck
    assert c.conflict is not None and "pose_out_of_order" in c.conflict
    # found within CONFLICT_COUNT real frames after the first forged one
    assert c.conflict_t <= T0 + 1.0 + LATENCY + CONFLICT_COUNT / 100.0 + 0.001
    assert [k for k, _ in Guard().findings(v.pose.t_recv, v) if k == "pose_conflict"] == ["pose_conflict"]


@settings(max_examples=60, deadline=None)
@given(lead=st.floats(-0.5, 0.8), offset=st.tuples(*[st.floats(-2.0, 2.0)] * 3).filter(
    lambda o: max(map(abs, o)) >= 0.2), drift=st.floats(-1.0, 1.0), lpn=st.booleans(), every=st.integers(1, 3))
def test_a_spliced_stream_always_flags_within_k_frames(lead, offset, drift, lpn, every):
    """A second sender interleaving frames with the autopilot's ids, any stamp lead in -0.5..0.8 s, a position
    at least 0.2 m off the real one on some axis (drifting at up to 1 m/s), every 1-3 real frames, PX4's other
    streams on or off: a conflict within K = CONFLICT_COUNT + 1 forged frames of the splice."""
    start = 1.0
    real = px4_link(lpn=lpn, att=lpn, seconds=1.5)
    fakes = forged(real, start, lead_s=lead, drift=(drift, 0.0, 0.0), every=every, offset=offset)
    v, taken = fly(real + fakes)
    c = v.sources["px4"].crosscheck
    assert c.conflict is not None
    # each forged frame is rejected itself or makes the next real one fail the order or the motion rule
    forged_before = sum(1 for t, _, _ in fakes if t <= c.conflict_t)
    assert forged_before <= CONFLICT_COUNT + 1, forged_before


# --------------------------------------------------------------------------- row 10: a reset without its signs


def _reset_attack(lpn_jumps: bool, lpn_on: bool = True, old_counter_goes_on: bool = False):
    real = px4_link(lpn=lpn_on, att=lpn_on, seconds=1.6)
    out = list(real)
    if not old_counter_goes_on:  # from 1.0 s the frames carry reset_counter 1 and are 2 m North
        out = [m for m in out if not (m[1].get_type() == "ODOMETRY" and m[1].time_usec >= 1_000_000)]
    for t, msg, p in real:
        if msg.get_type() == "ODOMETRY" and msg.time_usec >= 1_000_000:
            jp = (p[0] + 2.0, p[1], p[2])
            out.append((t + 0.0001, odometry(msg.time_usec + (50 if old_counter_goes_on else 0), jp,
                                             (msg.vx, msg.vy, msg.vz), reset=1), None))
        if lpn_jumps and msg.get_type() == "LOCAL_POSITION_NED" and msg.time_boot_ms >= 1000:
            out.remove((t, msg, p))
            out.append((t, local_position(msg.time_boot_ms, (p[0] + 2.0, p[1], p[2]), (msg.vx, msg.vy, msg.vz)),
                        "jumped"))
    return fly(out)


def test_row10_a_reset_with_a_jump_that_local_position_does_not_show_is_a_conflict_and_not_used():
    v, taken = _reset_attack(lpn_jumps=False)
    assert all(p.reset_counter == 0 for _, p, _ in taken), "the unconfirmed reset's frame became the pose"
    assert all(abs(p.pos_ned_m[0]) < 1.0 for _, p, _ in taken)
    reason = conflict_of(v)
    assert reason is not None and "reset_counter" in reason
    assert v.counters["pose_rejected_reset"] >= 1


def test_row10_without_local_position_a_reset_with_a_jump_is_a_conflict_at_once():
    v, taken = _reset_attack(lpn_jumps=False, lpn_on=False)
    assert all(p.reset_counter == 0 for _, p, _ in taken)
    c = v.sources["px4"].crosscheck
    assert c.conflict is not None and "no LOCAL_POSITION_NED" in c.conflict
    assert c.conflict_t <= T0 + 1.0 + LATENCY + 0.001


def test_row10_the_old_counter_going_on_is_a_conflict():
    v, taken = _reset_attack(lpn_jumps=False, old_counter_goes_on=True)
    assert all(p.reset_counter == 0 for _, p, _ in taken)
    assert conflict_of(v) is not None


def test_row10_a_reset_that_local_position_shows_is_believed():
    """PX4's own reset: the counter + 1 and LOCAL_POSITION_NED jumping by the same 2 m at the same stamps."""
    v, taken = _reset_attack(lpn_jumps=True)
    assert conflict_of(v) is None, conflict_of(v)
    after = [p for _, p, _ in taken if p.t_sample_s >= 1.0]
    assert after and all(p.reset_counter == 1 for p in after)
    assert v.pose.reset_counter == 1 and abs(v.pose.pos_ned_m[0] - 2.0) < 1e-6
    assert v.counters["pose_resets_confirmed"] == 1
    # the frames waiting for LOCAL_POSITION_NED (sent every 3rd sample) were held back, fewer than a run
    assert v.counters["pose_rejected_reset"] < 3


def test_row10_a_counter_step_no_px4_makes_is_a_conflict():
    c = OdometryCrossCheck()
    for i, reset in enumerate((7, 7, 7 + 9)):
        s = 0.5 + 0.01 * i
        verdict = c.check(T0 + s, s, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), reset)
        if verdict.use:
            c.accepted(T0 + s, s, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), reset)
    assert not verdict.use and c.conflict is not None and "+9" in c.conflict


# --------------------------------------------------------------------------- the guard's side


def test_the_guard_holds_and_lands_on_a_conflict_and_preflight_refuses():
    src = SimpleNamespace(pose_conflict="10 ODOMETRY frames rejected")
    vehicle = SimpleNamespace(sources={"px4": src})
    assert Guard.pose_conflict(vehicle) == "pose source px4: 10 ODOMETRY frames rejected"
    assert Guard.pose_conflict(SimpleNamespace(sources={"px4": SimpleNamespace(pose_conflict=None)})) is None
    assert Guard.pose_conflict(SimpleNamespace()) is None
    assert ACTIONS["pose_conflict"] == "px4_hold_land"


def test_the_conflict_counts_reach_the_summary_counters():
    real = px4_link(seconds=1.5)
    v, _ = fly(real + forged(real, start_s=1.0))
    assert v.counters["pose_conflicts"] >= 1  # summary.json's vehicle_state is these counters
    largest = v.sources["px4"].crosscheck.largest
    assert all(math.isfinite(x) and x < 1.0 for x in largest.values()), largest


def test_a_conflict_ends_after_ten_clean_seconds_and_preflight_then_passes():
    """An idle ``nrd serve`` keeps one state cache: the conflict refuses take-off while the forgery goes on and
    for CONFLICT_CLEAR_S (10 s) after the last rejection, then the clean stream may fly again."""
    real = px4_link(seconds=14.0)
    attack = forged(real, start_s=1.0)
    attack = [m for m in attack if m[1].time_usec * 1e-6 < 2.0 + 0.3]  # the forger stops after 1 s
    clock = FakeClock(T0)
    v = VehicleState(clock)
    assert v.update(heartbeat(), T0)
    seen = []
    for t, msg, _ in sorted(real + attack, key=lambda m: m[0]):
        clock.t = t
        v.update(msg, t)
        if msg.get_type() == "ODOMETRY":
            v.update(heartbeat(), t)
            seen.append((t, Guard().pose_conflict(v)))
    during = [c for t, c in seen if T0 + 1.2 < t < T0 + 2.0 + 10.0 - 0.05]
    after = [c for t, c in seen if t > T0 + 2.0 + 10.0 + 0.05]
    assert during and all(c is not None for c in during)
    assert after and all(c is None for c in after)
    assert not any(p.startswith("pose: pose source") for p in Guard().preflight(clock.t, v))
