"""nrd.link.peer_pin: the udpin peer-pinning rule (issue #25 row 1), against its statement, with time injected."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.link.peer_pin import CANDIDATE, DELIVER, DROP, PeerPin

AP, OTHER = ("127.0.0.1", 14580), ("127.0.0.1", 40000)
ADDRS = st.sampled_from([AP, OTHER, ("127.0.0.1", 40001), ("10.0.0.2", 14580)])


def test_unpinned_follows_the_last_sender_and_the_first_autopilot_datagram_pins():
    p = PeerPin(3.0)
    assert p.classify(OTHER, 0.0) == DELIVER and p.peer == OTHER
    assert p.classify(AP, 0.1) == DELIVER and p.peer == AP
    assert p.heard(AP, 0.1) == "pinned" and p.pinned
    assert p.classify(OTHER, 0.2) == DROP
    p.refuse(OTHER, 0.2, 40)
    assert (p.dropped, p.dropped_bytes, p.dropped_by_addr) == (1, 40, {OTHER: 1})


def test_a_new_address_is_taken_only_after_silence_and_only_on_a_heartbeat():
    p = PeerPin(3.0)
    p.heard(AP, 0.0)
    assert p.classify(OTHER, 3.0) == DROP  # exactly the bound: not yet silent
    assert p.heard(OTHER, 3.0, heartbeat=True) is None and p.peer == AP
    assert p.classify(OTHER, 3.01) == CANDIDATE
    assert p.heard(OTHER, 3.01, heartbeat=False) is None and p.peer == AP  # frames, but no HEARTBEAT: no
    assert p.heard(OTHER, 3.02, heartbeat=True) == "repinned" and p.peer == OTHER and p.repins == 1
    assert p.classify(AP, 3.5) == DROP  # the old address is now the foreign one
    assert p.classify(AP, 6.6) == CANDIDATE  # ... until the new peer is silent in its turn


def test_silence_is_measured_from_the_last_time_the_autopilot_was_heard():
    p = PeerPin(2.0)
    for t in (0.0, 1.0, 2.0, 3.0):
        p.heard(AP, t)
    assert p.classify(OTHER, 4.9) == DROP and p.classify(OTHER, 5.01) == CANDIDATE
    p.heard(AP, 4.0)  # a late report never moves t_heard back
    assert p.t_heard == 4.0
    p.heard(AP, 3.5)
    assert p.t_heard == 4.0


@pytest.mark.parametrize("bad", [0.0, -1.0, float("inf"), float("nan"), "3"])
def test_silence_must_be_a_positive_finite_time(bad):
    with pytest.raises(ValueError, match="silence_s"):
        PeerPin(bad)


@settings(max_examples=300, deadline=None)
@given(silence=st.floats(0.5, 10.0), period=st.floats(0.01, 1.0),
       others=st.lists(st.tuples(st.floats(0.0, 1.0), ADDRS, st.booleans()), max_size=60))
def test_the_pin_never_moves_while_the_autopilot_is_heard(silence, period, others):
    """The autopilot heard every ``period`` < ``silence``: whatever anyone else sends (HEARTBEATs included), every
    other address is dropped and the peer stays the autopilot's."""
    period = min(period, 0.99 * silence)
    p = PeerPin(silence)
    p.heard(AP, 0.0)
    events = sorted([(k * period, AP, True) for k in range(1, 40)] +
                    [(f * 39 * period, a, hb) for f, a, hb in others])
    for t, addr, hb in events:
        verdict = p.classify(addr, t)
        if addr == AP:
            assert verdict == DELIVER
            p.heard(AP, t, hb)
        else:
            assert verdict == DROP
            assert p.heard(addr, t, hb) is None  # even if a shell reported it by mistake
        assert p.peer == AP
    assert p.repins == 0


@settings(max_examples=300, deadline=None)
@given(silence=st.floats(0.5, 10.0), steps=st.lists(st.tuples(st.floats(0.0, 5.0), ADDRS, st.booleans()),
                                                    min_size=1, max_size=40))
def test_every_move_of_the_pin_follows_a_silence_and_a_heartbeat(silence, steps):
    """Any sequence of datagrams: the peer changes only by a repin, each repin came with a HEARTBEAT from an
    address that was a candidate, i.e. more than ``silence`` after the old peer was last heard."""
    p = PeerPin(silence)
    p.heard(AP, 0.0)
    t = 0.0
    for dt, addr, hb in steps:
        t += dt
        before, t_heard = p.peer, p.t_heard
        verdict = p.classify(addr, t)
        if verdict == DROP:
            assert addr != before and t - t_heard <= silence
            continue
        change = p.heard(addr, t, hb)
        if p.peer != before:
            assert change == "repinned" and hb and verdict == CANDIDATE and t - t_heard > silence
        else:
            assert change is None
