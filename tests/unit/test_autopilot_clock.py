"""nrd.telemetry.autopilot_clock: how far the autopilot's clock is behind ours, from its stamps (issue #23: a host
stall put PX4's clock 0.58 s behind and nothing but TIMESYNC resets recorded it).  The expected lags are written
out from the rule's definition (baseline b rising at most DRIFT_MAX of the stamps' advance; L = e_S + max(0, t - t_S -
GRACE_S))."""

from __future__ import annotations

import random
from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.link.codec import MavCodec
from nrd.link.timesync import TimeSync
from nrd.telemetry.autopilot_clock import CONFIRM_SAMPLES, DRIFT_MAX, GRACE_S, STEP_S, AutopilotClock
from nrd.telemetry.state import VehicleState


def _px4(rate=1.0, dt=0.01, t0=100.0, n=1000, latency=0.004, jitter=0.0, seed=0, freeze=None):
    """(t_recv, stamp) of an autopilot whose clock runs at ``rate`` x ours, one stamp every ``dt`` of its time;
    ``freeze`` = (at_s, duration_s) of its time: it stands still that long (nothing sent), then goes on."""
    rnd = random.Random(seed)
    out = []
    t_local = t0
    for k in range(1, n + 1):
        stamp = 5.0 + k * dt
        t_local = t0 + (k * dt) / rate
        if freeze is not None and stamp > freeze[0]:
            t_local += freeze[1]
        out.append((t_local + latency + rnd.uniform(0.0, jitter), stamp))
    return out


def _feed(clock, samples):
    return [s for t, stamp in samples if (s := clock.observe(t, stamp)) is not None]


def test_a_steady_clock_has_no_lag_and_silence_counts_after_the_grace():
    c = AutopilotClock()
    assert c.lag_s(0.0) == 0.0  # nothing known: nothing held
    samples = _px4()
    assert _feed(c, samples) == []
    t_last = samples[-1][0]
    assert c.lag_s(t_last) == pytest.approx(0.0, abs=1e-9)
    assert c.lag_s(t_last + GRACE_S) == pytest.approx(0.0, abs=1e-9)  # PX4 presumed running this long
    assert c.lag_s(t_last + GRACE_S + 0.3) == pytest.approx(0.3, abs=1e-9)  # then standing still


@pytest.mark.parametrize("rate", [0.990, 0.992, 1.0, 1.005])
def test_px4_sitl_s_lockstep_drift_is_followed_not_counted(rate):
    """PX4 SITL with SIH runs at 0.990-0.992x wall time (the PX4 recording): over 60 s that is 0.6 s of offset,
    all of it followed by the baseline (it may rise 2 %/s), so the lag stays within the 10 ms jitter."""
    c = AutopilotClock()
    worst = 0.0
    for t, stamp in _px4(rate=rate, n=6000, jitter=0.010, seed=3):
        assert c.observe(t, stamp) is None
        worst = max(worst, c.lag_s(t))  # the lag right after each stamp, as a tick would read it
    assert worst < 0.010 + 1e-9 and c.steps == 0


def test_a_freeze_shows_as_its_length_once_the_stamps_resume_and_confirms_one_step():
    """PX4 stopped for 0.5 s (SIGSTOP): its stamps resume where they stopped, each arriving 0.5 s later than before.
    The baseline may rise DRIFT_MAX of the stamps' advance (10 ms per stamp), never during the silence."""
    c = AutopilotClock()
    samples = _px4(n=1200, freeze=(8.0, 0.5))
    before = [s for s in samples if s[1] <= 8.0]
    after = [s for s in samples if s[1] > 8.0]
    assert _feed(c, before) == []
    t_stop = before[-1][0]
    assert c.lag_s(t_stop + 0.5) == pytest.approx(0.5 - GRACE_S, abs=1e-9)  # silent: growing with our clock
    assert _feed(c, after[:1]) == []
    assert c.lag_s(after[0][0]) == pytest.approx(0.5 - DRIFT_MAX * 0.01, abs=1e-9)
    steps = _feed(c, after[1:CONFIRM_SAMPLES])
    assert len(steps) == 1 and steps[0] == pytest.approx(0.5 - DRIFT_MAX * 0.03, abs=1e-9)
    assert _feed(c, after[CONFIRM_SAMPLES:]) == [] and c.steps == 1  # one step, not one per stamp
    # and the baseline absorbs it at DRIFT_MAX of the autopilot's time: 5 s of it later the lag is 0.1 s less
    t5 = after[0][0] + 5.0
    c2 = AutopilotClock()
    _feed(c2, [s for s in samples if s[0] <= t5])
    assert c2.lag_s(t5) == pytest.approx(0.5 - DRIFT_MAX * 5.0, abs=0.001)


def test_stamps_that_go_back_are_no_newer_evidence_and_a_forged_one_far_ahead_moves_nothing():
    c = AutopilotClock()
    samples = _px4(n=200)
    _feed(c, samples)
    t, stamp = samples[-1]
    assert c.observe(t + 0.001, stamp - 0.5) is None  # another stream's older stamp
    assert c.newest_stamp_s == stamp
    b = c.baseline_s
    assert c.observe(t + 0.002, 2.0**62 * 1e-6) is None  # pose_future_stamp: time_usec 2^62
    assert c.baseline_s == b and c.newest_stamp_s == stamp
    assert c.observe(t + 0.003, 0.0) is None and c.observe(float("nan"), 1.0) is None  # unset / corrupt
    assert c.lag_s(t + 0.003) == pytest.approx(0.0, abs=1e-6)


def test_a_companion_side_stall_is_not_taken_for_the_autopilot_s():
    """nrd descheduled 80 ms: the stamps it missed arrive at once, the newest of them just sent."""
    c = AutopilotClock()
    samples = _px4(n=300)
    _feed(c, samples[:200])
    t_read = samples[207][0]
    assert _feed(c, [(t_read, stamp) for _, stamp in samples[200:208]]) == []
    assert c.lag_s(t_read) < 0.001


@settings(max_examples=60, deadline=None)
@given(rate=st.floats(1.0 - 0.015, 1.01), jitter=st.floats(0.0, 0.015), dt=st.sampled_from([0.004, 0.01, 0.03]),
       seed=st.integers(0, 2**16))
def test_drift_below_the_bound_and_jitter_never_step_and_stay_within_the_jitter(rate, jitter, dt, seed):
    c = AutopilotClock()
    worst = 0.0
    for t, stamp in _px4(rate=rate, dt=dt, n=int(30.0 / dt), jitter=jitter, seed=seed):
        assert c.observe(t, stamp) is None
        worst = max(worst, c.lag_s(t))
    assert worst <= jitter + 1e-9


@settings(max_examples=40, deadline=None)
@given(freeze=st.floats(STEP_S * 1.2, 3.0), jitter=st.floats(0.0, 0.01), seed=st.integers(0, 2**16))
def test_any_freeze_beyond_the_step_is_one_step_of_about_its_length(freeze, jitter, seed):
    c = AutopilotClock()
    steps = _feed(c, _px4(n=1500, freeze=(8.0, freeze), jitter=jitter, seed=seed))
    assert len(steps) == 1 and abs(steps[0] - freeze) < jitter + DRIFT_MAX * 0.03 + 1e-6


def test_a_step_restarts_the_link_timesync_and_a_reboot_starts_the_estimate_again():
    """The state cache feeds it every stamped message (as it does the boot clock) and restarts TIMESYNC on a step:
    its samples measured the offset before the stall (PX4 SITL kept it 0.97 s)."""
    state = VehicleState(clock=SimpleNamespace(now=lambda: 0.0))
    ts = TimeSync()
    for k in range(10):
        ts.add_sample(int((1.0 + k) * 1e9), int((101.0 + k) * 1e9), int((101.001 + k) * 1e9))
    state.set_link_timesync(ts)
    assert ts.converged
    for t, stamp in _px4(n=400, freeze=(6.0, 0.4)):
        state._observe_stamp(t, stamp)
    assert state.counters["autopilot_clock_steps"] == 1
    assert ts.counters["restarts"] == 1 and not ts.converged and ts.link_rtt_s is None
    # a restart of PX4 (stamps from 0 again, nrd.telemetry.boot): the estimate starts from the new stamps
    # (held over 1 s at the autopilot's rate, and a disarmed HEARTBEAT: #25 row 6)
    t0 = 200.0
    for k in range(111):
        state._observe_stamp(t0 + 0.01 * k, 0.5 + 0.01 * k)
    assert state.counters["autopilot_reboots"] == 0
    enc, dec = MavCodec(1, 1), MavCodec(1, 191)
    (hb,) = dec.feed(enc.pack("HEARTBEAT", type=2, autopilot=12, base_mode=29, custom_mode=0x03040000,
                              system_status=0, mavlink_version=3), datagram=True)
    state.update(hb, t0 + 1.1)
    assert state.counters["autopilot_reboots"] == 1
    assert state.autopilot_clock.lag_s(t0 + 1.1) == pytest.approx(0.0, abs=1e-9)


def test_the_autopilot_rate_is_one_plus_the_link_timesync_skew():
    """The mission clock's rate (nrd.flight.clock_hold): 1 without a converged TIMESYNC, else 1 + its fitted skew
    (a remote clock at 0.991x: remote = 0.991 local + D, symmetric 1 ms delays)."""
    state = VehicleState(clock=SimpleNamespace(now=lambda: 0.0))
    assert state.autopilot_rate() == 1.0
    ts = TimeSync()
    state.set_link_timesync(ts)
    assert state.autopilot_rate() == 1.0
    for k in range(30):
        t0 = 100.0 + 0.1 * k
        ts.add_sample(int(round((7.0 + 0.991 * (t0 + 0.001)) * 1e9)), int(round(t0 * 1e9)), int(round((t0 + 0.002) * 1e9)))
    assert ts.converged and state.autopilot_rate() == pytest.approx(0.991, abs=1e-6)
