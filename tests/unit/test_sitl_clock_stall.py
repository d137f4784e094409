"""sitl_mock's ``clock_stall`` event: PX4 and its simulator stand still, as a SIGSTOP of PX4 SITL does to lockstep
SIH (measured on PX4 SITL, 0.5 s: nothing sent meanwhile, ODOMETRY's stamps resume at the next 8 ms step after the
last, 0.5 s behind the wall clock from then on; the TIMESYNC requests sent meanwhile answered at once on resume).
Decoded with pymavlink's own parser; the stamps are compared with the caller's clock."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from nrd.core.config import ConfigError, from_mapping
from nrd.link.codec import MavCodec
from sitl_mock.scenarios import Scenario, load_scenarios
from sitl_mock.sim import SitlMock


def _mock(events: list) -> SitlMock:
    return SitlMock("sih_quadx", from_mapping(Scenario, {"events": events}, source="test"), seed=2)


def _decode(frames):
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    return [(t, m) for t, data in frames for m in parser.parse_buffer(data) or []]


def test_nothing_is_sent_while_px4_stands_still_and_its_stamps_resume_where_they_stopped():
    mock = _mock([{"t_s": 2.0, "kind": "clock_stall", "duration_s": 0.5}])
    frames = _decode(mock.advance(4.0))
    assert not [t for t, _ in frames if 2.0 + 1e-9 < t < 2.5]
    odo = [(t, m.time_usec * 1e-6) for t, m in frames if m.get_type() == "ODOMETRY"]
    assert all(abs(t - s) < 1e-6 for t, s in odo if t <= 2.0)  # time since boot = the caller's clock before it
    assert all(abs((t - s) - 0.5) < 1e-6 for t, s in odo if t >= 2.5)  # and 0.5 s behind it after
    # ATTITUDE (100 Hz on the 4 ms grid, 8/12 ms apart): the first stamp after is PX4's next one
    att = [(t, m.time_boot_ms) for t, m in frames if m.get_type() == "ATTITUDE"]
    last = max(ms for t, ms in att if t <= 2.0)
    first = min(ms for t, ms in att if t >= 2.5)
    assert 0 < first - last <= 12


def test_what_arrives_meanwhile_waits_and_is_answered_when_px4_runs_again():
    mock = _mock([{"t_s": 2.0, "kind": "clock_stall", "duration_s": 0.5}])
    mock.advance(2.1)
    companion = MavCodec(255, 190)
    mock.receive(companion.pack("TIMESYNC", tc1=0, ts1=2_100_000_000), 2.1)
    assert _decode(mock.advance(2.49)) == []
    replies = [(t, m) for t, m in _decode(mock.advance(2.6)) if m.get_type() == "TIMESYNC" and m.tc1 != 0]
    assert len(replies) == 1
    t, m = replies[0]
    # answered on the first tick after it (2 ms grid at 500 Hz) with PX4's boot time then: 2.0 s (4 ms grid)
    assert 2.5 <= t <= 2.51 and m.ts1 == 2_100_000_000 and m.tc1 == 2_000_000_000


def test_the_vehicle_stands_still_too():
    mock = _mock([{"t_s": 2.0, "kind": "clock_stall", "duration_s": 0.5}])
    mock.advance(2.0)
    state = mock.state
    mock.advance(2.49)
    assert mock.state is state  # no physics step at all


def test_a_clock_stall_needs_a_duration_and_the_shipped_scenarios_load():
    with pytest.raises(ConfigError, match="duration_s"):
        from_mapping(Scenario, {"events": [{"t_s": 1.0, "kind": "clock_stall"}]}, source="test")
    stall = load_scenarios("clock_stall")
    assert [(e.t_s, e.duration_s) for e in stall.events] == [(20.0, 0.5)] and stall.outcome == "guard_pose_stale"
    stutter = load_scenarios("clock_stutter")
    assert sum(e.duration_s for e in stutter.events) == pytest.approx(0.6) and stutter.outcome == "mission_complete"
    gaps = [b.t_s - (a.t_s + a.duration_s) for a, b in zip(stutter.events, stutter.events[1:])]
    assert min(gaps) == pytest.approx(0.05)  # PX4 runs 50 ms between its stalls: its pose is never 100 ms old
