"""nrd.telemetry.boot: an autopilot reboot from its time-since-boot stamps (issue #14: a PX4 restart mid-air went
unnoticed and the summary said landed and disarmed)."""

from __future__ import annotations

from types import SimpleNamespace

from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.telemetry.boot import CONFIRM_SAMPLES, REBOOT_STEP_S, BootClock, boot_stamp_s


def _feed(clock, samples):
    return [r for t, b in samples if (r := clock.observe(t, b)) is not None]


def test_a_restart_is_found_after_its_confirming_stamps_with_the_uptime_it_lost():
    c = BootClock()
    lat = 0.004
    before = [(100.0 + 0.02 * k, 60.0 + 0.02 * k - lat) for k in range(50)]  # booted 40 s before t = 0
    assert _feed(c, before) == []
    # restart at t = 101.5: the stamps begin again at 0.8 s (its boot took that long), at the autopilot's rate;
    # held over 1 s and a disarmed HEARTBEAT (PX4 boots disarmed) confirm it (#25 row 6: not 3 stamps at once)
    after = [(101.5 + 0.02 * k, 0.8 + 0.02 * k) for k in range(51)]
    assert _feed(c, after[:CONFIRM_SAMPLES]) == [] and c.observe_heartbeat(101.55, False) is None
    found = _feed(c, after[CONFIRM_SAMPLES:])
    assert len(found) == 1 and c.reboots == found
    r = found[0]
    assert r.t_recv == 101.5 and abs(r.uptime_before_s - (61.5 - lat)) < 1e-9 and r.uptime_after_s == 0.8
    assert "went back from 61.5 s to 0.8 s" in r.detail
    assert _feed(c, [(101.5 + 0.02 * k, 0.8 + 0.02 * k) for k in range(51, 150)]) == []  # and only once
    assert c.observe_heartbeat(103.0, False) is None and len(c.reboots) == 1


def test_one_stray_stamp_or_a_zero_stamp_is_no_reboot():
    c = BootClock()
    _feed(c, [(10.0 + 0.01 * k, 5.0 + 0.01 * k) for k in range(20)])
    assert _feed(c, [(10.3, 0.2)]) == []  # one corrupt / spoofed stamp
    assert _feed(c, [(10.31 + 0.01 * k, 5.31 + 0.01 * k) for k in range(10)]) == []  # the real ones resume
    assert _feed(c, [(10.5, 0.0)] * 10) == []  # a field left at 0
    assert c.reboots == []


def test_stamps_that_jump_forward_never_count():
    c = BootClock()
    _feed(c, [(10.0 + 0.01 * k, 5.0 + 0.01 * k) for k in range(20)])
    assert _feed(c, [(20.0 + 0.01 * k, 300.0 + 0.01 * k) for k in range(20)]) == []  # a link catching up


@settings(max_examples=50, deadline=None)
@given(drift_ppm=st.floats(-200.0, 200.0), jitter_ms=st.floats(0.0, 300.0), seed=st.integers(0, 2**16))
def test_drift_and_jitter_over_an_hour_raise_nothing(drift_ppm, jitter_ms, seed):
    import random

    rnd = random.Random(seed)
    c = BootClock()
    found = []
    for k in range(0, 3600 * 10, 7):  # an hour at ~1.4 Hz of samples
        t_boot = k * 0.1
        t_recv = 1000.0 + t_boot * (1.0 + drift_ppm * 1e-6) + rnd.uniform(0.0, jitter_ms * 1e-3)
        if (r := c.observe(t_recv, t_boot)) is not None:
            found.append(r)
    assert found == [] and REBOOT_STEP_S > 3 * 0.3


def test_the_stamp_of_each_message_kind():
    assert boot_stamp_s(SimpleNamespace(time_boot_ms=1500), "ATTITUDE_QUATERNION") == 1.5
    assert boot_stamp_s(SimpleNamespace(time_usec=2_500_000), "ODOMETRY") == 2.5
    assert boot_stamp_s(SimpleNamespace(time_usec=2_500_000), "SYS_STATUS") is None  # not a boot stamp there
    assert boot_stamp_s(SimpleNamespace(), "EXTENDED_SYS_STATE") is None


def test_a_stamp_far_in_the_future_moves_nothing():
    """Found by nrd bench faults: one ODOMETRY with time_usec 2**62 made the next real stamps look like a restart."""
    c = BootClock()
    _feed(c, [(10.0 + 0.01 * k, 5.0 + 0.01 * k) for k in range(20)])
    assert _feed(c, [(10.2, 2.0**62 * 1e-6)]) == []
    assert _feed(c, [(10.21 + 0.01 * k, 5.21 + 0.01 * k) for k in range(50)]) == [] and c.reboots == []
    assert abs(c.offset_s - 5.0) < 1e-6
