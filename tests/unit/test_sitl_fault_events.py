"""sitl_mock's telemetry-fault events (``nrd bench faults``): each sends exactly what it claims on the wire.

The mock's output is decoded with pymavlink's own MAVLink 2 parser (not nrd's codec), and every claim is checked
against the wire: who sent a frame (header system / component id), which fields are NaN, the stamp, the mode.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from nrd.core.config import ConfigError, from_mapping
from sitl_mock.scenarios import Scenario, load_scenarios
from sitl_mock.sim import SitlMock

#: PX4 custom_mode of AUTO.LOITER: main mode 4 (AUTO) in bits 16-23, sub mode 3 (LOITER) in bits 24-31
AUTO_LOITER = (4 << 16) | (3 << 24)
ARMED_FLAG = 128  # MAV_MODE_FLAG_SAFETY_ARMED


def _mock(events: list) -> SitlMock:
    return SitlMock("x500v2_paper", from_mapping(Scenario, {"events": events}, source="test"), seed=2)


def _frames(mock: SitlMock, t0: float, t1: float) -> list[tuple[float, object]]:
    """Every message the mock sends in (t0, t1] (advanced from where it is), decoded by pymavlink."""
    mock.advance(t0)
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    out = []
    for t, data in mock.advance(t1):
        for msg in parser.parse_buffer(data) or []:
            out.append((t, msg))
    return out


def _of(frames, kind: str, sysid: int | None = None):
    return [(t, m) for t, m in frames if m.get_type() == kind and (sysid is None or m.get_srcSystem() == sysid)]


def test_pose_nan_makes_odometry_positions_nan_for_its_duration_only():
    frames = _frames(_mock([{"t_s": 1.0, "kind": "pose_nan", "duration_s": 0.5}]), 0.5, 2.0)
    odo = _of(frames, "ODOMETRY", 1)
    inside = [m for t, m in odo if 1.0 + 0.004 <= t < 1.5 - 0.004]
    outside = [m for t, m in odo if t < 1.0 - 0.004 or t >= 1.5 + 0.004]
    assert len(inside) >= 10 and len(outside) >= 20
    assert all(math.isnan(m.x) and math.isnan(m.y) and math.isnan(m.z) for m in inside)
    assert all(math.isfinite(m.x) and math.isfinite(m.y) and math.isfinite(m.z) for m in outside)
    # the rest of the pose and the fallback stream are untouched (only the ODOMETRY position is corrupt)
    assert all(math.isfinite(m.vx) and all(math.isfinite(q) for q in m.q) for m in inside)
    lp = [m for t, m in _of(frames, "LOCAL_POSITION_NED", 1) if 1.0 <= t < 1.5]
    assert lp and all(math.isfinite(m.x) for m in lp)


def test_pose_future_stamp_once_stamps_exactly_one_odometry_far_ahead():
    frames = _frames(_mock([{"t_s": 1.0, "kind": "pose_future_stamp"}]), 0.5, 2.0)
    stamps = [(t, m.time_usec) for t, m in _of(frames, "ODOMETRY", 1)]
    ahead = [(t, s) for t, s in stamps if s > 1e9]  # 1e9 us = 1000 s: far beyond this 2 s run
    assert len(ahead) == 1 and ahead[0][1] == 2**62 and ahead[0][0] >= 1.0
    assert all(s <= t * 1e6 + 1 for t, s in stamps if s <= 1e9)  # every other stamp is time since boot


def test_pose_future_stamp_with_a_duration_stamps_every_odometry_in_it():
    frames = _frames(_mock([{"t_s": 1.0, "kind": "pose_future_stamp", "duration_s": 0.2}]), 0.5, 2.0)
    stamps = [(t, m.time_usec) for t, m in _of(frames, "ODOMETRY", 1)]
    inside = [s for t, s in stamps if 1.0 + 0.004 <= t < 1.2 - 0.004]
    assert len(inside) >= 4 and set(inside) == {2**62}
    assert all(s < 1e9 for t, s in stamps if t < 1.0 - 0.004 or t >= 1.2 + 0.004)


def test_spoof_heartbeat_is_one_extra_armed_loiter_heartbeat_from_px4s_own_ids():
    quiet = _of(_frames(_mock([]), 0.5, 4.0), "HEARTBEAT")
    frames = _frames(_mock([{"t_s": 2.2, "kind": "spoof_heartbeat"}]), 0.5, 4.0)
    hbs = _of(frames, "HEARTBEAT")
    assert len(hbs) == len(quiet) + 1
    assert {(m.get_srcSystem(), m.get_srcComponent()) for _, m in hbs} == {(1, 1)}
    spoofed = [(t, m) for t, m in hbs if m.base_mode & ARMED_FLAG]
    assert len(spoofed) == 1  # PX4 itself is disarmed on the ground the whole time
    t, m = spoofed[0]
    assert 2.2 <= t < 2.21 and m.custom_mode == AUTO_LOITER and m.autopilot == 12 and m.type == 2


def test_foreign_autopilot_sends_heartbeat_and_odometry_from_its_own_system_id_for_its_duration():
    ev = {"t_s": 1.0, "kind": "foreign_autopilot", "duration_s": 2.0, "offset_ned_m": [1.0, 0.0, 0.0]}
    frames = _frames(_mock([ev]), 0.5, 5.0)
    senders = {m.get_srcSystem() for _, m in frames}
    assert senders == {1, 42}
    foreign = [(t, m) for t, m in frames if m.get_srcSystem() == 42]
    assert {m.get_type() for _, m in foreign} == {"HEARTBEAT", "ODOMETRY"}
    assert all(1.0 <= t < 3.0 for t, _ in foreign)
    hb = [m for _, m in _of(frames, "HEARTBEAT", 42)]
    assert len(hb) in (2, 3) and all(m.custom_mode == AUTO_LOITER and m.base_mode & ARMED_FLAG and m.autopilot == 12
                                     and m.get_srcComponent() == 1 for m in hb)
    # its pose: PX4's reported pose of the same instant, 1 m further North
    own = {m.time_usec: m for _, m in _of(frames, "ODOMETRY", 1)}
    pairs = [(own[m.time_usec], m) for _, m in _of(frames, "ODOMETRY", 42) if m.time_usec in own]
    assert len(pairs) > 20
    for a, b in pairs:
        assert b.x - a.x == pytest.approx(1.0, abs=1e-5) and b.y == pytest.approx(a.y, abs=1e-6)
    # PX4's own streams go on as before
    assert len(_of(frames, "HEARTBEAT", 1)) >= 4


def test_new_event_kinds_load_from_yaml_and_bad_values_name_the_key(tmp_path):
    p = tmp_path / "ok.yaml"
    p.write_text("events:\n  - {t_s: 1, kind: pose_nan, duration_s: 0.5}\n  - {t_s: 2, kind: spoof_heartbeat}\n"
                 "  - {t_s: 3, kind: foreign_autopilot, duration_s: 1, system_id: 7}\n", encoding="utf-8")
    sc = load_scenarios(str(p))
    assert [e.kind for e in sc.events] == ["pose_nan", "spoof_heartbeat", "foreign_autopilot"]
    assert sc.events[2].system_id == 7
    bad = tmp_path / "bad.yaml"
    bad.write_text("events: [{t_s: 1, kind: foreign_autopilot, system_id: 300}]\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        load_scenarios(str(bad))
    assert "events[0].system_id" in str(exc.value) and "255" in str(exc.value)
