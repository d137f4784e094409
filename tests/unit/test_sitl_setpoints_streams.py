"""Offboard setpoint acceptance (type_mask semantics) and telemetry stream scheduling."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sitl_mock.setpoints import (AttitudeSetpoint, PositionSetpoint, RateSetpoint, addressed_to,
                                 parse_attitude_target, parse_position_target)
from sitl_mock.streams import MSG_IDS, StreamScheduler

Q = (1.0, 0.0, 0.0, 0.0)


def test_rates_and_thrust_with_attitude_ignored():
    sp = parse_attitude_target(128, Q, 0.1, -0.2, 0.3, 0.49)
    assert sp == RateSetpoint((0.1, -0.2, 0.3), 0.49)


def test_type_mask_130_is_dropped_entirely():
    """rec. §9: attitude and pitch rate ignored -> neither setpoint nor offboard signal."""
    assert parse_attitude_target(130, Q, 0.3, 0.0, 0.0, 0.49) is None
    assert parse_attitude_target(129, Q, 0.3, 0.0, 0.0, 0.49) is None


def test_yaw_rate_ignore_and_throttle_ignore():
    assert parse_attitude_target(128 | 4, Q, 0.1, 0.1, 9.0, 0.5).rates_frd_radps[2] == 0.0
    assert parse_attitude_target(128 | 64, Q, 0.0, 0.0, 0.0, 0.7).thrust == 0.0  # the vehicle falls


def test_attitude_setpoint_normalizes_quaternion_and_clamps_thrust():
    sp = parse_attitude_target(0, (2.0, 0.0, 0.0, 0.0), 0, 0, 0, 1.7)
    assert isinstance(sp, AttitudeSetpoint) and sp.quat_wxyz == (1.0, 0.0, 0.0, 0.0) and sp.thrust == 1.0
    assert parse_attitude_target(0, (0.0, 0.0, 0.0, 0.0), 0, 0, 0, 0.5) is None


@given(tm=st.integers(0, 255), vals=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=4, max_size=4))
def test_parser_never_raises_and_never_returns_non_finite(tm, vals):
    sp = parse_attitude_target(tm, Q, *vals)
    if isinstance(sp, RateSetpoint):
        assert all(math.isfinite(v) for v in sp.rates_frd_radps) and 0.0 <= sp.thrust <= 1.0


def test_position_target_masks():
    sp = parse_position_target(1, 0b110111111000, (1, 2, -3), (9, 9, 9), (9, 9, 9), 0.5, 0.0)
    assert isinstance(sp, PositionSetpoint) and sp.pos_ned_m == (1.0, 2.0, -3.0)
    assert all(math.isnan(v) for v in sp.vel_ned_mps + sp.acc_ned_mps2) and math.isnan(sp.yaw_rate_radps)
    assert parse_position_target(8, 0, (0, 0, 0), (0, 0, 0), (0, 0, 0), 0, 0) is None  # only LOCAL_NED
    assert parse_position_target(1, 0b111111111, (0, 0, 0), (0, 0, 0), (0, 0, 0), 0, 0) is None  # nothing set


def test_addressing():
    assert addressed_to(1, 1, 1, 1) and addressed_to(0, 0, 1, 1) and addressed_to(1, 0, 1, 1)
    assert not addressed_to(42, 1, 1, 1) and not addressed_to(1, 99, 1, 1)


def _count(s, name, t0, t1, dt=0.002):
    n, t, stamps = 0, t0, []
    k = int(round(t0 / dt))
    while k * dt < t1 - 1e-9:
        k += 1
        if name in s.due(k * dt):
            n += 1
            stamps.append(k * dt)
    return n, stamps


@pytest.mark.parametrize("name,hz", [("ATTITUDE", 100), ("ODOMETRY", 30), ("HEARTBEAT", 1), ("LOCAL_POSITION_NED", 30)])
def test_default_rates(name, hz):
    n, _ = _count(StreamScheduler(), name, 0.0, 10.0)
    assert abs(n - 10 * hz) <= 1


def test_set_interval_rules_and_grid():
    s = StreamScheduler()
    assert s.set_interval(MSG_IDS["HEARTBEAT"], 500000, 1.0) == 4  # rec. §2: FAILED
    assert s.set_interval(9999, 100000, 1.0) == 4
    assert s.set_interval(MSG_IDS["ODOMETRY"], 10000, 1.0) == 0
    assert s.interval_us(MSG_IDS["ODOMETRY"]) == 10000
    n, stamps = _count(s, "ODOMETRY", 1.0, 6.0)
    assert abs(n - 500) <= 2  # 100 Hz on average
    gaps = {round(b - a, 3) for a, b in zip(stamps, stamps[1:])}
    assert gaps <= {0.008, 0.016}  # rec. §2: stamps 8/16 ms apart (estimator grid)
    assert s.set_interval(MSG_IDS["HIGHRES_IMU"], -1, 6.0) == 0
    assert _count(s, "HIGHRES_IMU", 6.0, 7.0)[0] == 0
    assert s.set_interval(MSG_IDS["HIGHRES_IMU"], 0, 7.0) == 0
    assert abs(_count(s, "HIGHRES_IMU", 7.0, 9.0)[0] - 100) <= 1
    with pytest.raises(ValueError, match="unknown stream"):
        StreamScheduler(defaults={"NOPE": 1.0})
