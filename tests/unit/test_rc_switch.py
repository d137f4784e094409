"""The RC switch held over time (nrd.flight.rc_switch, issue #25): properties against an independent timeline."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.flight.rc_switch import MIN_READINGS, SwitchLowEvidence

HOLD_S = 0.3


@settings(max_examples=300, deadline=None)
@given(hz=st.floats(4.0, 50.0), jitter=st.floats(0.0, 0.2),
       forged=st.lists(st.tuples(st.floats(0.0, 5.0), st.integers(1, 20)), max_size=30))
def test_forged_lows_between_real_ons_are_never_held(hz, jitter, forged):
    """Real "on" readings every 1/hz (+- jitter of a period, so gaps < 0.3 s while hz >= 4) and any forged bursts."""
    period = 1.0 / hz
    events = [(k * period + jitter * period * ((k * 7919) % 13 - 6) / 13.0, False) for k in range(int(5.0 * hz) + 1)]
    for t0, n in forged:
        events += [(t0 + 1e-4 * i, True) for i in range(n)]
    ev = SwitchLowEvidence()
    for t, low in sorted(events):
        ev.observe(t, low)
        assert not ev.held(HOLD_S)


@settings(max_examples=200, deadline=None)
@given(hz=st.floats(3.5, 100.0), t_flip=st.floats(0.0, 2.0))
def test_a_real_flip_is_held_within_hold_plus_one_period(hz, t_flip):
    period = 1.0 / hz
    ev = SwitchLowEvidence()
    held_at = None
    for k in range(int(4.0 * hz) + 1):
        t = k * period
        ev.observe(t, t >= t_flip)
        if held_at is None and ev.held(HOLD_S):
            held_at = t
    assert held_at is not None
    first_low = next(k * period for k in range(int(4.0 * hz) + 1) if k * period >= t_flip)
    assert held_at - first_low >= HOLD_S - 1e-9  # never sooner than the hold
    assert held_at - t_flip <= HOLD_S + 2 * period + 1e-9  # the first low comes within a period, then the hold
    assert ev.lows >= MIN_READINGS


def test_two_readings_are_never_enough_however_far_apart():
    ev = SwitchLowEvidence()
    ev.observe(0.0, True)
    ev.observe(5.0, True)
    assert not ev.held(HOLD_S)
    ev.observe(5.1, True)
    assert ev.held(HOLD_S)
    ev.observe(5.2, False)  # on again: the run ends
    assert not ev.held(HOLD_S) and ev.lows == 0
