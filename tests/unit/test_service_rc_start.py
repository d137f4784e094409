"""The RC offboard switch as a mission trigger (nrd.service.rc_start): an edge, never a level."""

from hypothesis import given, settings, strategies as st

from nrd.service.rc_start import RcSwitchEdge

ON, OFF, MID = 2000.0, 1000.0, 1500.0


def _feed(edge, readings, dt=0.05):
    """(t, value) pairs every dt; the edges returned, with their times."""
    out = []
    for i, v in enumerate(readings):
        r = edge.update(i * dt, v)
        if r is not None:
            out.append((round(i * dt, 3), r))
    return out


def test_on_at_boot_is_not_an_edge():
    assert _feed(RcSwitchEdge(debounce_s=0.2), [ON] * 100) == []


def test_off_then_on_starts_once_after_the_debounce():
    got = _feed(RcSwitchEdge(debounce_s=0.2), [OFF] * 10 + [ON] * 20)
    # on from t=0.5 s; debounced 0.2 s later at 0.7 s (the 0.05 s grid)
    assert got == [(0.7, "start")]


def test_a_glitch_shorter_than_the_debounce_is_no_flip():
    assert _feed(RcSwitchEdge(debounce_s=0.2), [OFF] * 10 + [ON] * 2 + [OFF] * 10) == []


def test_hand_back_reports_off_then_a_second_flip_starts_again():
    got = _feed(RcSwitchEdge(debounce_s=0.1), [OFF] * 5 + [ON] * 10 + [OFF] * 10 + [ON] * 10)
    assert [k for _, k in got] == ["start", "off", "start"]


def test_rc_lost_forgets_the_off_so_regaining_it_switched_on_is_no_edge():
    got = _feed(RcSwitchEdge(debounce_s=0.1), [OFF] * 10 + [None] * 5 + [ON] * 20)
    assert got == []


def test_the_dead_band_keeps_the_state():
    e = RcSwitchEdge(threshold_us=1500.0, hysteresis_us=50.0, debounce_s=0.0)
    assert _feed(e, [OFF, MID, 1540.0, 1460.0]) == [] and e.state == "off"
    assert e.update(10.0, 1550.0) == "start"
    assert e.update(10.1, 1460.0) is None and e.state == "on"  # inside the band: still on


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.none(), st.floats(800.0, 2200.0)), max_size=200))
def test_every_start_follows_a_debounced_off_without_a_loss_between(readings):
    """Invariant: a start is preceded, since the last None, by a run of off readings lasting the debounce."""
    e = RcSwitchEdge(debounce_s=0.1, hysteresis_us=50.0)
    dt = 0.05
    off_run = 0.0
    seen_off_since_loss = False
    for i, v in enumerate(readings):
        r = e.update(i * dt, v)
        if v is None:
            seen_off_since_loss = False
            off_run = 0.0
        elif v < 1450.0:
            off_run += dt
            if off_run > 0.1 + 1e-9:
                seen_off_since_loss = True
        else:
            off_run = 0.0
        if r == "start":
            assert seen_off_since_loss
            assert v is not None and v >= 1450.0
