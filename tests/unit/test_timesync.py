"""TIMESYNC estimator against closed-form simulated exchanges.

Two clocks: remote = local + D.  A request leaves at local t0 (ts1 = t0), reaches
the responder after the uplink delay a, is answered p later with tc1 = remote
time (t0 + a + p + D) and arrives back after the downlink delay b, at local
now = t0 + a + p + b.  Then rtt = a + p + b and the estimate of remote - local is
tc1 - (ts1 + now) / 2 = D + (a + p - b) / 2: exact for symmetric delays.
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.link.timesync import MAX_RTT_S, TimeSync, ns_from_s


def exchange(ts: TimeSync, t0: float, D: float, a: float, b: float, p: float = 0.0):
    """One simulated round trip; returns (expected offset, expected rtt)."""
    req = ts.request(t0)
    assert req["tc1"] == 0
    tc1 = ns_from_s(t0 + a + p + D)
    assert ts.on_timesync(tc1, req["ts1"], t0 + a + p + b) is None
    return D + (a + p - b) / 2.0, a + p + b


@pytest.mark.parametrize("D", [0.0, 1234.5678, -1000.0, 86_400.0 * 3])
@pytest.mark.parametrize("a, b, p", [(0.001, 0.001, 0.0), (0.001, 0.003, 0.0), (0.004, 0.0005, 0.0001),
                                     (0.0, 0.0, 0.0), (0.0042, 0.0042, 0.0009)])
def test_single_exchange_matches_the_closed_form(D, a, b, p):
    ts = TimeSync(min_samples=1)
    expected, rtt = exchange(ts, 500.0, D, a, b, p)
    assert ts.n_samples == 1 and ts.converged
    assert ts.offset_s == pytest.approx(expected, abs=2e-9)  # ns rounding of three stamps
    assert ts.rtt_s == pytest.approx(rtt, abs=2e-9) and ts.last_rtt_s == pytest.approx(rtt, abs=2e-9)
    assert ts.offset_s - D == pytest.approx((a + p - b) / 2.0, abs=2e-9)  # the asymmetry error
    assert ts.remote_from_local(10.0) == pytest.approx(10.0 + expected, abs=2e-9)
    assert ts.local_from_remote(10.0 + expected) == pytest.approx(10.0, abs=2e-9)


def test_symmetric_delays_give_the_exact_offset():
    ts = TimeSync()
    for k in range(30):
        exchange(ts, 10.0 + 0.1 * k, D=-42.0, a=0.002, b=0.002)
    assert ts.offset_s == pytest.approx(-42.0, abs=1e-9) and ts.converged


@pytest.mark.parametrize("a, b, good", [(0.005, 0.005, False), (0.00499, 0.005, True), (0.0, 0.0101, False),
                                        (0.02, 0.03, False), (0.0099, 0.0, True)])
def test_round_trips_of_10_ms_or_more_are_rejected(a, b, good):
    ts = TimeSync(min_samples=1)
    exchange(ts, 1.0, D=5.0, a=a, b=b)
    assert (ts.n_samples == 1) is good and ts.converged is good
    assert ts.counters["rejected_rtt"] == (0 if good else 1)
    assert ts.last.good is good and ts.last_rtt_s == pytest.approx(a + b, abs=2e-9)
    if not good:
        assert ts.offset_s is None and ts.rtt_s is None
        with pytest.raises(RuntimeError):
            ts.remote_from_local(0.0)


def test_long_round_trips_do_not_bias_the_estimate():
    """Slow, very asymmetric round trips (a 40 ms uplink queue) would bias the offset by 20 ms: excluded."""
    ts = TimeSync()
    t = 0.0
    for k in range(50):
        if k % 3 == 0:
            exchange(ts, t, D=7.0, a=0.040, b=0.001)
        else:
            exchange(ts, t, D=7.0, a=0.001, b=0.001)
        t += 0.1
    assert ts.offset_s == pytest.approx(7.0, abs=1e-9)
    assert ts.counters["rejected_rtt"] == 17 and ts.counters["good"] == 33


def test_median_of_recent_samples_is_robust_to_asymmetric_ones():
    ts = TimeSync(window=21)
    t = 0.0
    for k in range(21):  # 6 of 21 samples with an 8 ms one-way asymmetry (4 ms error each): the median ignores them
        if k % 4 == 1:
            exchange(ts, t, D=3.0, a=0.0085, b=0.0005)
        else:
            exchange(ts, t, D=3.0, a=0.0005, b=0.0005)
        t += 0.1
    assert ts.offset_s == pytest.approx(3.0, abs=1e-9)


def test_converged_after_min_samples():
    ts = TimeSync(min_samples=5)
    for k in range(4):
        exchange(ts, 0.1 * k, D=1.0, a=0.001, b=0.001)
        assert not ts.converged
    exchange(ts, 0.5, D=1.0, a=0.001, b=0.001)
    assert ts.converged


def test_replies_are_matched_to_our_requests():
    ts = TimeSync(min_samples=1)
    req = ts.request(1.0)
    # a reply to somebody else's request (a GCS on the same link), plausible RTT: ignored
    assert ts.on_timesync(ns_from_s(2.0), ns_from_s(0.999), 1.0005) is None
    assert ts.counters["unmatched"] == 1 and ts.n_samples == 0
    ts.on_timesync(ns_from_s(2.0), req["ts1"], 1.001)
    assert ts.n_samples == 1
    ts.on_timesync(ns_from_s(2.0), req["ts1"], 1.002)  # the same reply again (duplicated datagram)
    assert ts.n_samples == 1 and ts.counters["unmatched"] == 2 and ts.counters["replies"] == 3


def test_requests_have_strictly_increasing_ts1_and_forget_old_ones():
    ts = TimeSync(request_timeout_s=1.0)
    r1, r2 = ts.request(5.0), ts.request(5.0)
    assert r1 == {"tc1": 0, "ts1": 5_000_000_000} and r2["ts1"] == r1["ts1"] + 1
    ts.request(7.0)  # r1 and r2 are older than 1 s now
    ts.on_timesync(ns_from_s(8.0), r1["ts1"], 7.001)
    assert ts.counters["unmatched"] == 1 and ts.counters["requests_sent"] == 3


def test_answering_requests_from_the_autopilot():
    quiet = TimeSync()
    assert quiet.on_timesync(0, 123_456, 2.0) is None
    assert quiet.counters["requests_received"] == 1 and quiet.counters["requests_answered"] == 0
    ts = TimeSync(answer_requests=True)
    assert ts.on_timesync(0, 123_456, 2.5) == {"tc1": 2_500_000_000, "ts1": 123_456}
    assert ts.counters["requests_answered"] == 1 and ts.n_samples == 0


def test_remote_clock_jump_resets_after_consecutive_outliers():
    """An autopilot reboot restarts its clock: a few outliers are ignored, a persistent jump is adopted."""
    ts = TimeSync(min_samples=5, max_consecutive_outliers=5)
    t = 0.0
    for _ in range(10):
        exchange(ts, t, D=100.0, a=0.001, b=0.001)
        t += 0.1
    exchange(ts, t, D=50.0, a=0.001, b=0.001)  # a single wild reply
    t += 0.1
    exchange(ts, t, D=100.0, a=0.001, b=0.001)
    t += 0.1
    assert ts.offset_s == pytest.approx(100.0) and ts.counters["outliers"] == 1 and ts.counters["resets"] == 0
    for k in range(5):
        exchange(ts, t, D=-20.0, a=0.001, b=0.001)
        t += 0.1
    assert ts.counters["resets"] == 1 and ts.offset_s == pytest.approx(-20.0, abs=1e-9)
    assert not ts.converged  # one sample in the new window
    for k in range(4):
        exchange(ts, t, D=-20.0, a=0.001, b=0.001)
        t += 0.1
    assert ts.converged and ts.offset_s == pytest.approx(-20.0, abs=1e-9)


def test_bad_parameters():
    with pytest.raises(ValueError):
        TimeSync(max_rtt_s=0.0)
    with pytest.raises(ValueError):
        TimeSync(window=3, min_samples=5)
    assert MAX_RTT_S == 0.010


@settings(max_examples=200, deadline=None)
@given(D=st.floats(-1e6, 1e6), delays=st.lists(st.tuples(st.floats(0.0, 0.006), st.floats(0.0, 0.006)), min_size=1,
                                                max_size=30))
def test_estimate_error_is_bounded_by_half_the_round_trip(D, delays):
    """Each sample errs by (a - b)/2 with |(a - b)/2| <= rtt/2 =: w at most; the median of such samples is within
    w too, and with a skew fitted (two half-window medians, each within w: the skew within 2 w / (t_new - t_old))
    the offset at the newest sample within w (1 + 2 (t_last - t_new) / (t_new - t_old))."""
    import statistics

    from nrd.link.timesync import SKEW_MIN_SAMPLES, SKEW_MIN_SPAN_S

    ts = TimeSync(min_samples=1, window=30)
    t = 1000.0
    worst = 0.0
    times = []
    for a, b in delays:
        exchange(ts, t, D, a, b)
        if a + b < MAX_RTT_S:
            worst = max(worst, abs(a - b) / 2.0)
            times.append(t + (a + b) / 2.0)
        t += 0.1
    if ts.offset_s is None:
        assert all(a + b >= MAX_RTT_S - 2e-9 for a, b in delays)
    else:
        bound, half = worst, len(times) // 2
        if ts.skew != 0.0 and half >= SKEW_MIN_SAMPLES:
            t_new, t_old = statistics.median(times[half:]), statistics.median(times[:half])
            assert t_new - t_old >= SKEW_MIN_SPAN_S
            bound = worst * (1.0 + 2.0 * (times[-1] - t_new) / (t_new - t_old))
        assert abs(ts.offset_s - D) <= bound + 1e-6  # + float rounding of |D| up to 1e6 s in ns
        assert 0.0 <= ts.rtt_s < MAX_RTT_S


def skewed_exchange(ts: TimeSync, t0: float, rate: float, D: float, a: float, b: float):
    """A round trip with a remote clock remote(t) = D + rate t (local t): it reads tc1 at local t0 + a."""
    req = ts.request(t0)
    ts.on_timesync(ns_from_s(D + rate * (t0 + a)), req["ts1"], t0 + a + b)


@pytest.mark.parametrize("rate", [0.991, 0.987, 1.0, 1.004])
def test_a_clock_at_another_rate_is_followed_without_lag(rate):
    """PX4 SITL's clock runs at 0.987-0.992x: the true offset remote - local at t is D + (rate - 1) t.  A constant
    (the median of a 2 s window) lags it by (1 - rate) x 1 s = 9 ms at 0.991x; the fitted line is exact (symmetric
    delays, ns rounding only)."""
    ts = TimeSync()
    D = 1234.0
    for k in range(40):
        skewed_exchange(ts, 100.0 + 0.1 * k, rate, D, 0.0015, 0.0015)
    t = 100.0 + 0.1 * 39 + 0.05
    assert ts.skew == pytest.approx(rate - 1.0, abs=1e-7)
    assert ts.offset_at(t) == pytest.approx(D + (rate - 1.0) * t, abs=1e-7)
    assert ts.remote_from_local(t) == pytest.approx(D + rate * t, abs=1e-7)
    assert ts.local_from_remote(D + rate * t) == pytest.approx(t, abs=1e-7)
    import statistics
    lagging = statistics.median(D + (rate - 1.0) * (100.0 + 0.1 * k + 0.0015) for k in range(20, 40))
    assert abs(lagging - (D + (rate - 1.0) * t)) == pytest.approx(abs(rate - 1.0) * 1.05, rel=0.05)


def test_skew_is_kept_within_the_drift_bound_and_needs_a_span():
    """A 5 % rate difference is no drift (MAX_SKEW 2 %); a window of 0.1 s spacing needs 8 samples before a skew."""
    from nrd.link.timesync import MAX_SKEW, SKEW_MIN_SAMPLES

    ts = TimeSync(reset_threshold_s=10.0)
    for k in range(2 * SKEW_MIN_SAMPLES - 1):
        skewed_exchange(ts, 10.0 + 0.1 * k, 0.95, 0.0, 0.001, 0.001)
        assert ts.skew == 0.0
    for k in range(2 * SKEW_MIN_SAMPLES - 1, 30):
        skewed_exchange(ts, 10.0 + 0.1 * k, 0.95, 0.0, 0.001, 0.001)
    assert ts.skew == -MAX_SKEW


@settings(max_examples=200, deadline=None)
@given(rate=st.floats(0.985, 1.015), delays=st.lists(st.tuples(st.floats(0.0, 0.004), st.floats(0.0, 0.004)),
                                                      min_size=1, max_size=30))
def test_skewed_estimate_error_is_bounded(rate, delays):
    """Every sample's offset errs by w_i = (a_i - b_i)/2 (rate x a_i - a_i ~ 0 more); each half's median within
    w = max |w_i| of the line, so the fitted skew within 2 w / (t_new - t_old) and the offset at the newest sample
    within w (1 + 2 (t_last - t_new) / (t_new - t_old)) -- or within w of the median with no skew fitted."""
    import statistics

    from nrd.link.timesync import SKEW_MIN_SAMPLES, SKEW_MIN_SPAN_S

    ts = TimeSync(min_samples=1, window=30)
    D, t0 = 50.0, 1000.0
    times, w = [], 0.0
    for k, (a, b) in enumerate(delays):
        t = t0 + 0.1 * k
        skewed_exchange(ts, t, rate, D, a, b)
        times.append(t + (a + b) / 2.0)  # the mid-round-trip time the estimator assigns
        w = max(w, abs(a - b) / 2.0 + abs(rate - 1.0) * (a + b))
    t_last = times[-1]
    truth = D + (rate - 1.0) * t_last
    half = len(times) // 2
    bound = w
    if half >= SKEW_MIN_SAMPLES:
        t_new, t_old = statistics.median(times[half:]), statistics.median(times[:half])
        if t_new - t_old >= SKEW_MIN_SPAN_S:
            bound = w * (1.0 + 2.0 * (t_last - t_new) / (t_new - t_old)) + abs(rate - 1.0) * (t_last - t_new)
    if ts.skew == 0.0:  # a constant: off by the skew over the window too
        bound = w + abs(rate - 1.0) * (t_last - t0)
    assert abs(ts.offset_s - truth) <= bound + 1e-6
