"""nrd.telemetry.evidence: a value reported by a periodic message is believed only when held over time (#25 rows
2-4).  Properties against the rule's own statement, derived here from PX4's 1 Hz HEARTBEAT: a burst never holds,
a real 1 Hz sequence holds within the stated time, a contradiction resets, reports squeezed between the
autopilot's own contradicting HEARTBEATs never hold."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.telemetry.evidence import (RUN_PER_PIECE_S, SPACING_S, SPAN_PER_PIECE_S, HeldValue,
                                    reaction_bounds_s)


def _feed(ev, reports):
    for t, v in reports:
        ev.observe(t, v)
    return ev


def test_the_numbers_come_from_px4s_one_hertz_heartbeat():
    # half a period merges a burst, 0.9 of a period is a second piece, a period and its jitter must pass uncontradicted
    assert (SPACING_S, SPAN_PER_PIECE_S, RUN_PER_PIECE_S) == (0.5, 0.9, 1.1)
    assert reaction_bounds_s(2, 1.0) == (1.1, 2.1)  # change -> first HEARTBEAT 0..1 s, held 1.1 s after it


@settings(max_examples=200, deadline=None)
@given(t0=st.floats(0.0, 1e4), offsets=st.lists(st.floats(0.0, SPAN_PER_PIECE_S - 1e-6), min_size=1, max_size=300),
       later=st.floats(0.0, 100.0))
def test_a_burst_never_holds_however_many_and_however_long_after(t0, offsets, later):
    """Any number of reports inside less than 0.9 s (one datagram, 50 Hz, ...) are never held, at any later time."""
    ev = _feed(HeldValue(), [(t0 + o, False) for o in sorted(offsets)])
    assert not ev.held(False, 2, t0 + SPAN_PER_PIECE_S + later)
    assert ev.suspected(False, 2, t0 + later) and ev.believed(t0 + later) is None
    times = [t0 + o for o in sorted(offsets)]
    assert ev.bursts == sum(1 for a, b in zip(times, times[1:]) if b - a < 0.5)  # faster than half a 1 s period


def test_a_stream_at_its_own_rate_is_no_burst_and_faster_is():
    ess = _feed(HeldValue(period_s=0.2), [(0.2 * k, True) for k in range(30)])  # EXTENDED_SYS_STATE, 5 Hz
    assert ess.bursts == 0 and ess.held(True, 2, 1.2) and not ess.held(True, 2, 1.0)
    ess.observe(5.81, True)  # 10 ms after the last
    assert ess.bursts == 1


@settings(max_examples=200, deadline=None)
@given(change=st.floats(0.0, 1e3), phase=st.floats(0.0, 0.999), jitter=st.lists(st.floats(-0.05, 0.05), min_size=8,
                                                                                  max_size=8))
def test_a_real_one_hertz_change_holds_within_the_stated_time(change, phase, jitter):
    """PX4 armed, then disarmed at ``change``: HEARTBEATs at 1 Hz (+-50 ms) report it from the next one on."""
    ev = HeldValue()
    hb = [change - 3.0 + phase + k for k in range(3)]  # before: armed, held
    _feed(ev, [(t, True) for t in hb])
    assert ev.held(True, 2, hb[-1] + 0.01)
    after = [change + phase + k + j for k, j in enumerate(jitter)]
    lo, hi = reaction_bounds_s(2, 1.0)
    held_at = None
    t = change
    i = 0
    while t < change + 10.0:
        while i < len(after) and after[i] <= t:
            ev.observe(after[i], False)
            i += 1
        if held_at is None and ev.held(False, 2, t):
            held_at = t
        t = round(t + 0.01, 6)
    assert held_at is not None
    assert lo - 0.05 - 0.01 <= held_at - change <= hi + 0.1 + 0.02  # the stated bounds, with the jitter and a tick
    assert ev.believed(held_at) is False and ev.contradictions == 0


@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 20), k=st.integers(0, 19))
def test_a_contradiction_resets_the_evidence(n, k):
    ev = _feed(HeldValue(), [(float(i), False) for i in range(n)])
    k = min(k, n - 1)
    ev.observe(n - 1 + 0.3, True)  # the autopilot says armed
    assert not ev.held(False, 1, 1e9) and not ev.held(False, 2, 1e9)
    ev.observe(n - 1 + 0.6 + k, False)  # evidence starts again from one piece
    assert len(ev.pieces) == 1 and not ev.held(False, 2, 1e9)
    assert ev.believed(1e9) is (False if n >= 2 else None)  # what was held before stays the belief


@settings(max_examples=300, deadline=None)
@given(phase=st.floats(0.0, 1.0), forged=st.lists(st.floats(0.0, 30.0), min_size=1, max_size=120),
       jitter=st.floats(0.0, 0.09))
def test_reports_between_the_autopilots_own_heartbeats_never_hold(phase, forged, jitter):
    """A sustained injection at any times while the autopilot keeps saying 'armed' once a second (up to 90 ms
    late): the forged 'disarmed' never holds, checked at every report and 10 ms tick."""
    real = [(phase + k + (jitter if k % 2 else 0.0), True) for k in range(32)]
    reports = sorted(real + [(t, False) for t in forged], key=lambda r: r[0])
    ev = HeldValue()
    t = 0.0
    i = 0
    while t < 31.0:
        while i < len(reports) and reports[i][0] <= t:
            ev.observe(*reports[i])
            i += 1
        assert not ev.held(False, 2, t), (t, ev.describe())
        t = round(t + 0.01, 6)
