"""nrd.flight.clock_hold: the mission clock holds the reference while the autopilot's clock stands still (issue #23:
a stall of PX4 SITL put its clock 0.58 s behind and the reference, on wall time, ran 0.95 m away from the vehicle).
Expected holds are derived from the rule (H grows by what the lag gains beyond JITTER_S, and a stall beyond
JITTER_S holds that too: a stall of lag D holds D), not read back from the code; the guard's bound and the
whole chain (stamps -> AutopilotClock -> ClockHold) on PX4 SITL's 0.99x lockstep drift are tested too."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.core.config import ConfigError
from nrd.flight.clock_hold import END_S, JITTER_S, ClockHold
from nrd.flight.guard import ACTIONS, Guard, GuardConfig
from nrd.telemetry.autopilot_clock import AutopilotClock

DT = 0.01


def _run(hold, lags, t0=10.0):
    """Step ``hold`` at 100 Hz through ``lags``; the (t, tau) of each step."""
    hold.start(t0)
    out = []
    for k, lag in enumerate(lags, start=1):
        t = t0 + k * DT
        out.append((t, hold.step(t, lag)))
    return out


def _freeze_lags(before=200, stall=0.5, after=300, grace=0.05):
    """The lag a 0.5 s freeze shows (AutopilotClock's rule): 0, then growing with our clock after the grace, then
    the stall's length once the stamps resume."""
    lags = [0.0] * before
    n = round(stall / DT)
    lags += [max(0.0, k * DT - grace) for k in range(1, n + 1)]
    return lags + [stall] * after


@settings(max_examples=100, deadline=None)
@given(n=st.integers(1, 400), t0=st.floats(0.0, 1e5), dts=st.lists(st.floats(1e-4, 0.1), min_size=1, max_size=50))
def test_with_no_lag_the_mission_clock_is_the_local_clock_bit_for_bit(n, t0, dts):
    h = ClockHold()
    h.start(t0)
    t = t0
    for k in range(n):
        t = t + dts[k % len(dts)]
        assert h.step(t, 0.0) == t and h.held_last_s == 0.0 and h.reference_time(t - 0.003) == t - 0.003
    assert h.summary()["count"] == 0 and h.hold_s == 0.0


@settings(max_examples=100, deadline=None)
@given(lags=st.lists(st.floats(0.0, 3.0), min_size=1, max_size=300), jitter=st.sampled_from([0.0, JITTER_S, 0.05]))
def test_the_mission_clock_never_runs_backwards_nor_ahead_of_the_local_clock(lags, jitter):
    h = ClockHold(jitter)
    h.start(10.0)
    prev = 10.0
    for k, lag in enumerate(lags, start=1):
        t = 10.0 + k * DT
        tau = h.step(t, lag)
        assert prev <= tau <= t and h.hold_s >= 0.0
        assert tau >= t - h.hold_s - 1e-12  # the hold in force, or catching up with a larger one
        prev = tau
    s = h.summary()
    assert s["held_s"] == pytest.approx(h.t - h.tau, abs=1e-4)
    # the mapping of local times onto it is monotone too
    ts = [10.0 + 0.0037 * k for k in range(int(len(lags) * DT / 0.0037))]
    taus = [h.reference_time(x) for x in ts]
    assert all(a <= b + 1e-12 for a, b in zip(taus, taus[1:]))


@settings(max_examples=100, deadline=None)
@given(lags=st.lists(st.floats(0.0, JITTER_S - 1e-6), min_size=1, max_size=300), base=st.floats(0.0, 2.0))
def test_a_lag_that_wanders_within_the_jitter_is_never_held(lags, base):
    """Within JITTER_S of its lowest (PX4 SITL's stamps: 9.6 ms at most): nothing held, nothing counted; a lag the
    autopilot already had at the start (``base``) is not this flight's."""
    h = ClockHold()
    for t, tau in _run(h, [base + x for x in lags]):
        assert tau == t
    assert h.summary()["count"] == 0


def test_a_freeze_is_held_for_its_whole_length_then_the_clock_runs_on():
    h = ClockHold()
    steps = _run(h, _freeze_lags(after=100))
    # derived: the lag passes JITTER_S 70 ms into the freeze (50 ms grace + 20 ms); the hold then grows with the
    # clock, and takes the first JITTER_S too once beyond it: the whole 0.5 s lag
    assert h.hold_s == pytest.approx(0.5, abs=1e-9)
    t_end, tau_end = steps[-1]
    assert t_end - tau_end == pytest.approx(0.5, abs=1e-9)
    (t_a, tau_a), (t_b, tau_b) = steps[-2], steps[-1]
    assert tau_b - tau_a == pytest.approx(t_b - t_a, abs=1e-12)  # after the stall it runs with the local clock
    s = h.summary()
    assert s["count"] == 1 and s["longest_s"] == pytest.approx(0.5, abs=1e-4) and s["max_lag_s"] == 0.5
    kinds = [(what, f) for _, what, f in h.events]
    assert [k for k, _ in kinds] == ["start", "end"] and kinds[1][1]["held_s"] == pytest.approx(0.5, abs=1e-4)
    # the mission time of a local time before the stall is that time; one after it is 0.5 s earlier
    assert h.reference_time(11.0) == 11.0
    assert h.reference_time(t_end - 0.015) == pytest.approx(t_end - 0.015 - 0.5, abs=1e-9)


def test_bursts_close_together_are_one_stall_and_far_apart_two():
    burst = [0.0] * 100 + [0.06] * 40  # 60 ms gained: held (60 ms, beyond 20 ms) within 60 ms, then nothing changes
    h = ClockHold()
    _run(h, burst + [0.12] * 200)  # 60 ms more 0.4 s later, 0.34 s after the hold last changed: another stall
    assert 0.34 > END_S and h.summary()["count"] == 2 and h.hold_s == pytest.approx(0.12, abs=1e-9)
    h = ClockHold()
    _run(h, [0.0] * 100 + [0.06] * 10 + [0.12] * 200)  # 0.1 s later: the same stall
    assert h.summary()["count"] == 1 and h.summary()["longest_s"] == pytest.approx(0.12, abs=1e-4)


def test_a_hold_of_no_more_than_the_jitter_stays_but_is_no_stall():
    """Measured on PX4 SITL on a busy host: its stamps 21 ms late, 1 ms held; that is no stall to report."""
    h = ClockHold()
    _run(h, [0.0] * 50 + [JITTER_S + 0.001] * 100)
    assert h.hold_s == pytest.approx(0.001, abs=1e-9) and h.summary()["count"] == 0 and h.events == []
    assert h.summary()["held_s"] == pytest.approx(0.001, abs=1e-4)


@pytest.mark.parametrize("late,ticks,after,kept", [(0.116, 1, 0.0, 0.0), (0.3, 50, 0.0, 0.0), (0.021, 5, 0.0, 0.0),
                                                   (0.021, 5, 0.005, 0.001)])
def test_a_lag_that_comes_back_is_given_back_and_is_no_stall(late, ticks, after, kept):
    """Stamps late, not stopped (a link delay, the real-time sitl_mock catching up after it starved, a tick between
    the datagrams of one burst): the lag falls back faster than the baseline absorbs (2 %/s) and the hold with it,
    all of it once the fall passes the jitter (21 ms to 0); a fall within the jitter (21 to 5 ms) keeps it (1 ms)."""
    h = ClockHold()
    steps = _run(h, [0.0] * 50 + [late] * ticks + [after] * 100)
    assert h.hold_s == pytest.approx(kept, abs=1e-12)
    assert steps[-1][0] - steps[-1][1] == pytest.approx(kept, abs=1e-12)
    if ticks * DT < 0.02:  # held one tick (10 ms: not beyond JITTER_S) and given back: no stall reported
        assert h.summary()["count"] == 0


def test_the_hold_is_never_paid_back_and_a_lag_from_before_take_off_is_not_held():
    """After a stall the lag estimate's baseline absorbs it at 2 %/s (drift); the hold stays (PX4 never catches
    up). A lag present when the mission clock starts (PX4 stalled before take-off) is no stall of this flight."""
    h = ClockHold()
    lags = _freeze_lags(after=0) + [0.5 - 0.02 * k * DT for k in range(2000)]  # absorbed over 25 s
    steps = _run(h, lags)
    assert h.hold_s == pytest.approx(0.5, abs=1e-9) and steps[-1][0] - steps[-1][1] == pytest.approx(0.5, abs=1e-9)
    h = ClockHold()
    steps = _run(h, [0.7 - 0.02 * k * DT for k in range(500)])
    assert all(tau == t for t, tau in steps) and h.summary()["count"] == 0


def test_the_guard_bounds_the_stall_in_progress():
    h = ClockHold()
    stall = []
    h.start(0.0)
    for k in range(1, 200):  # PX4 silent: the lag grows with our clock from 0.1 s on
        h.step(k * DT, max(0.0, k * DT - 0.1))
        stall.append(h.stall_s)
    # derived: the reference runs on for the 20 ms dead zone (the lag passes it at t = 0.12 s), then stands still;
    # the 20 ms it ran on is held back once PX4 runs again (tau cannot go back meanwhile)
    assert stall[0] == 0.0 and stall[-1] == pytest.approx(1.99 - 0.12, abs=1e-9)
    g = Guard(GuardConfig(max_clock_stall_s=1.0))
    vehicle = SimpleNamespace(age=lambda name, t=None: 0.0, rate_hz=lambda name="pose", t=None: 100.0,
                              pose=SimpleNamespace(pos_ned_m=(0.0, 0.0, -1.0), vel_ned_mps=(0.0, 0.0, 0.0),
                                                   quat_wxyz=(1.0, 0.0, 0.0, 0.0)),
                              heartbeat=None, rc_channels=None, battery=None, boot=None)
    assert g.findings(0.0, vehicle, clock_stall_s=1.0) == []  # the bound itself passes
    found = g.findings(0.0, vehicle, clock_stall_s=1.2)
    assert [k for k, _ in found] == ["clock_stall"] and ACTIONS["clock_stall"] == "px4_hold_land"
    assert "1.20 s behind" in found[0][1] and "bound 1 s" in found[0][1]
    assert g.findings(0.0, vehicle, clock_stall_s=None) == []
    with pytest.raises(ConfigError, match="max_clock_stall_s"):
        GuardConfig(max_clock_stall_s=0.01)


def _px4_stamps(rate, seconds, freeze=None, jitter=0.008, seed=1):
    """(t_recv, stamp) of PX4 SITL's ODOMETRY (100 Hz of its time) at ``rate`` x our clock, its latency jitter
    uniform in [0, ``jitter``]; ``freeze`` = (at, length) in its time: it stands still that long."""
    import random

    rnd = random.Random(seed)
    out = []
    for k in range(1, int(seconds * 100)):
        stamp = 3.0 + k * 0.01
        t = 50.0 + (k * 0.01) / rate + (freeze[1] if freeze is not None and stamp > freeze[0] else 0.0)
        out.append((t + 0.002 + rnd.uniform(0.0, jitter), stamp))
    return out


def _fly(stamps):
    """The whole chain as the daemon runs it: stamps into the state cache's AutopilotClock, a 100 Hz tick reading
    its lag into the mission's ClockHold; (ticks, hold)."""
    ac, h = AutopilotClock(), ClockHold()
    i = 0
    t = stamps[0][0]
    h.start(t)
    ticks = []
    while i < len(stamps):
        t += DT
        while i < len(stamps) and stamps[i][0] <= t:
            ac.observe(*stamps[i])
            i += 1
        ticks.append((t, h.step(t, ac.lag_s(t))))
    return ticks, h


@pytest.mark.parametrize("rate", [0.990, 0.992])
def test_px4_sitl_s_steady_drift_never_triggers_it(rate):
    """PX4 SITL's SIH runs at 0.990-0.992x wall time (../shared/px4_reference/README.md): 0.5 s behind after 60 s,
    a slow steady drift, not a stall; nothing is held and the guard's bound is never approached."""
    ticks, h = _fly(_px4_stamps(rate, 60.0))
    assert h.summary()["count"] == 0 and h.hold_s == 0.0 and all(tau == t for t, tau in ticks)


def test_a_half_second_freeze_on_a_drifting_px4_is_held_for_its_length():
    ticks, h = _fly(_px4_stamps(0.991, 20.0, freeze=(10.0, 0.5)))
    s = h.summary()
    assert s["count"] == 1 and abs(s["held_s"] - 0.5) < 0.008 + 0.001 and h.stall_s == 0.0


# --- the autopilot clock's rate (TIMESYNC skew): the reference runs on the vehicle's time ---------------------------


@pytest.mark.parametrize("rate", [0.991, 0.987, 1.005])
def test_at_the_autopilot_s_rate_the_mission_clock_advances_rate_x_local_time(rate):
    """tau = t0 + rate (t - t0) with nothing held (the closed form of t_r += rate dt); the controller's dt is the
    autopilot's (held_last_s 0: the rate is no hold) and no stall is ever reported."""
    h = ClockHold()
    t0 = 100.0
    h.start(t0)
    for k in range(1, 2001):
        t = t0 + k * DT
        tau = h.step(t, 0.0, rate)
        assert tau == pytest.approx(t0 + rate * (t - t0), abs=1e-9) and h.held_last_s == 0.0
    assert h.rate == rate and h.summary()["count"] == 0 and h.held_s == pytest.approx(0.0, abs=1e-9)
    # a pose 30 ms old maps onto the mission clock at the same rate (interpolated between steps)
    assert h.reference_time(t - 0.03) == pytest.approx(t0 + rate * (t - 0.03 - t0), abs=1e-9)


def test_the_rate_is_kept_within_the_drift_bound_and_a_bad_one_is_ignored():
    from nrd.telemetry.autopilot_clock import DRIFT_MAX

    h = ClockHold()
    h.start(0.0)
    h.step(1.0, 0.0, 0.5)
    assert h.rate == 1.0 - DRIFT_MAX and h.tau == pytest.approx(1.0 - DRIFT_MAX)
    h.step(2.0, 0.0, math.nan)
    assert h.rate == 1.0 and h.tau == pytest.approx(2.0 - DRIFT_MAX)


def test_a_freeze_on_a_drifting_px4_is_held_with_the_rate_followed():
    """0.991x with a 0.5 s freeze: the rate and the hold add up, tau = t0 + 0.991 (t - t0) - 0.5 after it."""
    stamps = _px4_stamps(0.991, 20.0, freeze=(10.0, 0.5))
    ac, h = AutopilotClock(), ClockHold()
    i, t = 0, stamps[0][0]
    t0 = t
    h.start(t)
    while i < len(stamps):
        t += DT
        while i < len(stamps) and stamps[i][0] <= t:
            ac.observe(*stamps[i])
            i += 1
        tau = h.step(t, ac.lag_s(t), 0.991)
    assert h.summary()["count"] == 1
    assert tau == pytest.approx(t0 + 0.991 * (t - t0) - 0.5, abs=0.01)
