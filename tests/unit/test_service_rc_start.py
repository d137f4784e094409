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


# --- #25 row 8: whose readings (RcStreamCheck) ----------------------------------------------------------------

from nrd.service.rc_start import RcStreamCheck, switch_value  # noqa: E402


def _stream(n, t0=5.0, boot0_ms=60_000, period_s=0.05, lag_jitter=()):
    """PX4's stream: n readings period_s apart on both clocks (receive time = boot time + a fixed offset + jitter)."""
    out = []
    for i in range(n):
        j = lag_jitter[i % len(lag_jitter)] if lag_jitter else 0.0
        out.append((t0 + i * period_s + j, boot0_ms + int(round(i * period_s * 1000))))
    return out


def test_px4s_own_stream_is_consistent_with_jitter_and_a_drifting_clock():
    c = RcStreamCheck(rate_hz=20.0)
    assert [c.check(t, b) for t, b in _stream(200, lag_jitter=(0.0, 0.004, 0.011, 0.002))] == [None] * 200
    c = RcStreamCheck(rate_hz=20.0)  # SIH's clock at 0.99x of the companion's: boot advances 1 % slower
    assert all(c.check(5.0 + i * 0.05, 60_000 + int(i * 0.05 * 990)) is None for i in range(400))


@given(st.lists(st.floats(0.0, 0.03), min_size=1, max_size=50), st.floats(0.98, 1.02))
@settings(max_examples=60, deadline=None)
def test_any_delivery_jitter_under_the_tolerance_and_drift_within_2_percent_is_consistent(jitter, rate):
    c = RcStreamCheck(rate_hz=20.0)
    for i in range(120):
        t = 5.0 + i * 0.05 + jitter[i % len(jitter)]
        assert c.check(t, 60_000 + int(round(i * 50 * rate))) is None


def test_a_burst_a_stamp_going_back_or_jumping_is_not_the_autopilots_stream():
    c = RcStreamCheck(rate_hz=20.0)
    for t, b in _stream(10):
        c.check(t, b)
    assert "burst" in c.check(5.455, 60_455)  # 5 ms after the last stamp (60_450): 10x the stream's rate
    c = RcStreamCheck(rate_hz=20.0)
    for t, b in _stream(10):
        c.check(t, b)
    assert "not increasing" in c.check(5.5, 60_100)
    c = RcStreamCheck(rate_hz=20.0)
    for t, b in _stream(10):
        c.check(t, b)
    assert "ahead" in c.check(5.5, 62_000)  # 50 ms passed, the stamp moved 1.55 s
    c = RcStreamCheck(rate_hz=20.0)
    for t, b in _stream(10):
        c.check(t, b)
    assert "behind" in c.check(6.5, 60_500)  # 1.05 s passed, the stamp moved 50 ms
    assert "no time_boot_ms" in RcStreamCheck().check(1.0, None)


@given(st.integers(1, 40), st.integers(-5000, 5000))
@settings(max_examples=80, deadline=None)
def test_forged_readings_interleaved_with_the_real_stream_are_caught(k, offset_ms):
    """A forger on the same stream (its own stamps) breaks the order, the rate or the clock within a few readings."""
    c = RcStreamCheck(rate_hz=20.0)
    problems = 0
    for i, (t, b) in enumerate(_stream(60)):
        problems += c.check(t, b) is not None
        if i % k == 0:  # a forged reading right after a real one
            problems += c.check(t + 0.001, b + offset_ms) is not None
    assert problems >= 1


def test_switch_value_reads_the_channel_and_refuses_absent_or_unused():
    assert switch_value((1000, 2000), 2) == 2000.0
    assert switch_value((1000, 0), 2) is None and switch_value((1000, 65535), 2) is None
    assert switch_value((1000,), 2) is None and switch_value(None, 1) is None
