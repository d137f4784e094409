"""VehicleState: every parser path with real MAVLink frames (encoded and decoded by the codec).

Expected values are derived by hand (rotations of simple attitudes, unit
conversions of common.xml) or come from the PX4 SITL recording (HEARTBEAT
base/custom modes, STATUSTEXT chunks), never from the code under test.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nrd.core.frames import quat_multiply
from nrd.link.codec import MavCodec, message_class
from nrd.telemetry.state import AGE_NAMES, Pose, VehicleState

NAN, INF = float("nan"), float("inf")
PX4 = (1, 1)


class FakeClock:
    def __init__(self, t: float = 0.0):
        self.t = t

    def now(self) -> float:
        return self.t


_encoders: dict[tuple[int, int], MavCodec] = {}
_decoder = MavCodec(1, 191)


def frame(name: str, src=PX4, **fields):
    """A real pymavlink message: packed by a codec with sysid/compid ``src``, decoded by ours."""
    enc = _encoders.setdefault(src, MavCodec(*src))
    msgs = _decoder.feed(enc.pack(name, **fields), datagram=True)
    assert len(msgs) == 1
    return msgs[0]


def heartbeat(src=PX4, *, type=2, autopilot=12, base_mode=29, custom_mode=0x03040000, system_status=3):
    return frame("HEARTBEAT", src, type=type, autopilot=autopilot, base_mode=base_mode, custom_mode=custom_mode,
                 system_status=system_status, mavlink_version=3)


COV = [NAN] + [0.0] * 20


def odometry(t_usec=1_000_000, pos=(1.0, 2.0, -3.0), vel=(0.1, 0.2, 0.3), q=(1.0, 0.0, 0.0, 0.0),
             omega=(0.01, 0.02, 0.03), frame_id=1, child=1, quality=0, reset=0, src=PX4):
    return frame("ODOMETRY", src, time_usec=t_usec, frame_id=frame_id, child_frame_id=child, x=pos[0], y=pos[1],
                 z=pos[2], q=list(q), vx=vel[0], vy=vel[1], vz=vel[2], rollspeed=omega[0], pitchspeed=omega[1],
                 yawspeed=omega[2], pose_covariance=COV, velocity_covariance=COV, reset_counter=reset,
                 estimator_type=0, quality=quality)


def local_position(t_ms=500, pos=(1.0, 2.0, -3.0), vel=(0.1, 0.2, 0.3)):
    return frame("LOCAL_POSITION_NED", time_boot_ms=t_ms, x=pos[0], y=pos[1], z=pos[2], vx=vel[0], vy=vel[1],
                 vz=vel[2])


def attitude_quaternion(t_ms=500, q=(1.0, 0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0)):
    return frame("ATTITUDE_QUATERNION", time_boot_ms=t_ms, q1=q[0], q2=q[1], q3=q[2], q4=q[3], rollspeed=omega[0],
                 pitchspeed=omega[1], yawspeed=omega[2], repr_offset_q=[0.0] * 4)


def statustext(text: bytes, text_id: int, seq: int, severity=6, src=PX4):
    return frame("STATUSTEXT", src, severity=severity, text=text, id=text_id, chunk_seq=seq)


def chunks(text: str, text_id: int, severity=6, src=PX4):
    raw = text.encode()
    return [statustext(raw[i:i + 50], text_id, k, severity, src) for k, i in enumerate(range(0, len(raw), 50))]


@pytest.fixture
def clock():
    return FakeClock(100.0)


@pytest.fixture
def vs(clock):
    v = VehicleState(clock)
    assert v.update(heartbeat(), 100.0)
    return v


def f32(x: float) -> float:
    """x after a float32 round trip (MAVLink floats are float32)."""
    import struct

    return struct.unpack("<f", struct.pack("<f", x))[0]


# --------------------------------------------------------------------------- target / HEARTBEAT


def test_target_comes_from_the_autopilot_heartbeat_only(clock):
    v = VehicleState(clock)
    assert not v.update(heartbeat((255, 190), type=6, autopilot=8), 1.0)  # QGC-like GCS
    assert not v.update(heartbeat((1, 191), type=18, autopilot=8), 1.1)  # another companion
    assert not v.update(heartbeat((1, 100), type=30, autopilot=8), 1.2)  # camera: autopilot INVALID
    assert not v.update(heartbeat((9, 9), type=6, autopilot=12), 1.3)  # a GCS type, whatever its autopilot field
    assert v.target is None and v.heartbeat is None and v.age("heartbeat", 2.0) == math.inf
    # telemetry before the target is known is not used
    assert not v.update(odometry(), 1.4) and v.pose is None
    assert v.counters["ignored_no_target"] == 1
    assert v.update(heartbeat(PX4), 1.5)
    assert (v.target_system, v.target_component) == (1, 1) and v.target == (1, 1)
    # a second autopilot on the link, a GCS and a companion later: ignored, the target stays
    assert not v.update(heartbeat((2, 1), custom_mode=6 << 16), 1.6)
    assert not v.update(heartbeat((255, 190), type=6, autopilot=8), 1.7)
    assert v.target == (1, 1) and v.heartbeat.t_recv == 1.5 and v.counters["foreign_heartbeats"] == 1
    # telemetry from anyone but the target is ignored
    assert not v.update(odometry(src=(2, 1)), 1.8) and v.pose is None
    assert v.counters["ignored_source"] == 1


@pytest.mark.parametrize(
    "base, custom, status, mode, armed",
    [  # the recording's HEARTBEATs (README §1, §3, §5, §6)
        (29, 0x03040000, 3, "AUTO.LOITER", False),
        (157, 0x03040000, 4, "AUTO.LOITER", True),
        (1, 393216, 3, "OFFBOARD", False),
        (129, 393216, 4, "OFFBOARD", True),
        (157, 0x05040000, 5, "AUTO.RTL", True),
        (157, 0x06040000, 4, "AUTO.LAND", True),
        (81, 3 << 16, 4, "POSCTL", False),
    ],
)
def test_heartbeat_decoding(clock, base, custom, status, mode, armed):
    v = VehicleState(clock)
    v.update(heartbeat(base_mode=base, custom_mode=custom, system_status=status), 5.0)
    hb = v.heartbeat
    assert (hb.mode_name, hb.armed, hb.system_status, hb.base_mode, hb.custom_mode) == (mode, armed, status, base, custom)
    assert hb.main_mode == (custom >> 16) & 0xFF and hb.sub_mode == custom >> 24
    assert v.armed is armed and v.mode_name == mode and hb.t == 5.0


def test_non_px4_autopilot_is_no_target_unless_pinned_and_gets_no_px4_mode_names(clock):
    v = VehicleState(clock)
    assert not v.update(heartbeat(autopilot=3, custom_mode=4), 1.0)  # ArduPilot: not PX4, not pinned
    assert v.target is None and v.counters["foreign_heartbeats"] == 1
    v = VehicleState(clock, target_system=1)
    v.update(heartbeat(autopilot=3, custom_mode=4), 1.0)  # pinned: taken; custom_mode is not PX4's encoding
    assert v.target == (1, 1) and v.heartbeat.mode_name == "CUSTOM(4)"


def test_a_foreign_autopilot_before_px4_is_not_targeted_when_pinned(clock):
    """A 'PX4' HEARTBEAT from sysid 42 arrives first: unpinned it would become the target (the old behaviour);
    pinned to system 1 it is counted and ignored, and the real PX4 is the target."""
    v = VehicleState(clock, target_system=1, target_component=1)
    assert not v.update(heartbeat((42, 1)), 1.0)
    assert not v.update(heartbeat((1, 2)), 1.05)  # right system, wrong component
    assert v.target is None and v.counters["foreign_heartbeats"] == 2
    assert v.update(heartbeat(PX4), 1.1) and v.target == (1, 1)
    assert not v.update(odometry(src=(42, 1)), 1.2) and v.pose is None


@pytest.mark.parametrize("kw", [dict(target_system=0), dict(target_system=256), dict(target_system=True),
                                dict(target_component=1.5)])
def test_a_bad_pin_is_refused(clock, kw):
    with pytest.raises(ValueError, match="MAVLink id"):
        VehicleState(clock, **kw)


# --------------------------------------------------------------------------- ODOMETRY


def test_odometry_local_ned(vs):
    assert vs.update(odometry(t_usec=2_345_678), 101.0)
    p = vs.pose
    assert isinstance(p, Pose) and p.source == "ODOMETRY" and p.t_recv == 101.0
    assert p.t_sample_s == pytest.approx(2.345678, abs=1e-12)
    assert p.pos_ned_m == pytest.approx((1.0, 2.0, -3.0)) and p.vel_ned_mps == pytest.approx((0.1, 0.2, 0.3))
    assert p.quat_wxyz == (1.0, 0.0, 0.0, 0.0) and p.omega_frd_radps == pytest.approx((0.01, 0.02, 0.03))


H = math.sqrt(0.5)


@pytest.mark.parametrize(
    "q, v_body, v_ned",
    [
        # yaw +90 deg (facing East): forward is East
        ((H, 0.0, 0.0, H), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
        # yaw +90 deg: right is South
        ((H, 0.0, 0.0, H), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0)),
        # pitch +30 deg (nose up, about body y): forward is North and up (-z)
        ((math.cos(math.radians(15)), 0.0, math.sin(math.radians(15)), 0.0), (1.0, 0.0, 0.0),
         (math.cos(math.radians(30)), 0.0, -math.sin(math.radians(30)))),
        # roll +90 deg (right wing down): body right points down
        ((H, H, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        # level, no yaw: body = NED
        ((1.0, 0.0, 0.0, 0.0), (0.3, -0.4, 0.5), (0.3, -0.4, 0.5)),
    ],
)
def test_odometry_body_frd_velocity_is_rotated_to_ned(vs, q, v_body, v_ned):
    """PX4 <= 1.13: child_frame_id BODY_FRD (12), velocity in body axes; v_ned = R(q) v_body."""
    assert vs.update(odometry(q=q, vel=v_body, child=12), 101.0)
    assert vs.pose.vel_ned_mps == pytest.approx(v_ned, abs=1e-6)
    assert vs.pose.pos_ned_m == pytest.approx((1.0, 2.0, -3.0))  # positions are NED either way


def test_odometry_ned_velocity_is_not_rotated(vs):
    assert vs.update(odometry(q=(H, 0.0, 0.0, H), vel=(1.0, 0.0, 0.0), child=1), 101.0)
    assert vs.pose.vel_ned_mps == pytest.approx((1.0, 0.0, 0.0), abs=1e-7)


@pytest.mark.parametrize("frame_id, child", [(20, 1), (21, 1), (0, 1), (12, 12), (1, 20), (1, 21), (1, 0), (1, 8)])
def test_odometry_other_frames_are_rejected(vs, frame_id, child):
    assert not vs.update(odometry(frame_id=frame_id, child=child), 101.0)
    assert vs.pose is None and vs.counters["pose_rejected_frame"] == 1 and vs.age("pose") == math.inf


def test_odometry_quality_minus_one_means_failed(vs):
    assert not vs.update(odometry(quality=-1), 101.0)
    assert vs.pose is None and vs.counters["pose_rejected_failed"] == 1
    assert vs.update(odometry(quality=0), 101.1)  # 0 = unknown quality (what PX4 sends): accepted


BAD = [NAN, INF, -INF]


@pytest.mark.parametrize("field", ["pos", "vel", "q", "omega"])
@pytest.mark.parametrize("index", [0, 2])
@pytest.mark.parametrize("bad", BAD)
def test_nonfinite_poses_are_rejected_counted_and_not_cached(vs, clock, field, index, bad):
    assert vs.update(odometry(t_usec=1_000_000), 101.0)
    good = vs.pose
    values = {"pos": [1.0, 2.0, -3.0], "vel": [0.1, 0.2, 0.3], "q": [1.0, 0.0, 0.0, 0.0], "omega": [0.0, 0.0, 0.0]}
    values[field][index] = bad
    assert not vs.update(odometry(t_usec=1_010_000, **{field: tuple(values[field])}), 101.01)
    assert vs.pose is good and vs.counters["pose_rejected_nonfinite"] == 1 and vs.counters["poses"] == 1
    assert vs.age("pose", 101.5) == pytest.approx(0.5)  # the rejected sample did not refresh the age
    assert all(math.isfinite(x) for x in vs.state_vector())


def test_nonfinite_body_velocity_is_rejected(vs):
    assert not vs.update(odometry(vel=(NAN, 0.0, 0.0), child=12), 101.0)
    assert vs.pose is None and vs.counters["pose_rejected_nonfinite"] == 1


@pytest.mark.parametrize("q, ok", [((0.0, 0.0, 0.0, 0.0), False), ((2.0, 0.0, 0.0, 0.0), False),
                                   ((0.5, 0.0, 0.0, 0.0), False), ((1.05, 0.0, 0.0, 0.0), True),
                                   ((-1.0, 0.0, 0.0, 0.0), True), ((-H, 0.0, 0.0, -H), True)])
def test_quaternion_norm_and_sign(vs, q, ok):
    assert vs.update(odometry(q=q), 101.0) is ok
    if ok:
        qq = vs.pose.quat_wxyz
        assert math.fsum(x * x for x in qq) == pytest.approx(1.0, abs=1e-12) and qq[0] >= 0.0
        # same rotation: q and -q, and the normalized q, are parallel
        n = math.sqrt(sum(x * x for x in q))
        assert abs(sum(a * b / n for a, b in zip(q, qq))) == pytest.approx(1.0, abs=1e-7)
    else:
        assert vs.pose is None and vs.counters["pose_rejected_quat"] == 1


@pytest.mark.parametrize("kw", [dict(pos=(2e5, 0.0, 0.0)), dict(vel=(0.0, -5e3, 0.0)), dict(omega=(0.0, 0.0, 2e3))])
def test_implausible_magnitudes_are_rejected(vs, kw):
    assert not vs.update(odometry(**kw), 101.0)
    assert vs.pose is None and vs.counters["pose_rejected_range"] == 1


def test_reordered_and_duplicate_samples_are_dropped(vs):
    assert vs.update(odometry(t_usec=2_000_000, pos=(2.0, 0.0, 0.0)), 101.00)
    assert not vs.update(odometry(t_usec=1_990_000, pos=(1.0, 0.0, 0.0)), 101.01)  # late datagram
    assert not vs.update(odometry(t_usec=2_000_000, pos=(1.0, 0.0, 0.0)), 101.02)  # duplicate
    assert vs.pose.pos_ned_m[0] == 2.0 and vs.counters["pose_out_of_order"] == 2
    # a changed reset counter with a 1 m jump and no LOCAL_POSITION_NED to show it: not believed (#25 row 10,
    # nrd.pose.crosscheck; it used to skip the order and stamp checks and be taken)
    assert not vs.update(odometry(t_usec=1_000_000, pos=(3.0, 0.0, 0.0), reset=1), 101.03)
    assert vs.counters["pose_rejected_reset"] == 1 and vs.pose.pos_ned_m[0] == 2.0
    # autopilot rebooted (its clock restarted) and nothing came for > 1 s: accepted again
    assert vs.update(odometry(t_usec=300_000, pos=(5.0, 0.0, 0.0)), 102.5)
    assert vs.pose.pos_ned_m[0] == 5.0 and vs.pose.reset_counter == 0


def test_a_stamp_far_ahead_is_rejected_and_cannot_lock_out_real_poses(vs):
    """One ODOMETRY with time_usec 2^63 (spoofed or corrupt) used to be accepted, and then every real sample
    was 'out of order' for 1 s (pose stale -> land).  Now it is rejected and the stream flies on."""
    t_us = 2_000_000
    assert vs.update(odometry(t_usec=t_us, pos=(1.0, 0.0, 0.0)), 101.00)
    assert not vs.update(odometry(t_usec=2 ** 63, pos=(9.0, 9.0, 9.0)), 101.005)
    assert vs.counters["pose_rejected_stamp"] == 1
    for k in range(1, 101):  # the next 100 real poses, 10 ms apart
        assert vs.update(odometry(t_usec=t_us + 10_000 * k, pos=(1.0 + 0.001 * k, 0.0, 0.0)), 101.00 + 0.01 * k)
    assert vs.counters["pose_out_of_order"] == 0 and vs.pose.pos_ned_m[0] == pytest.approx(1.1)


def test_a_stamp_ahead_by_the_receive_gap_plus_the_bound_passes(vs):
    """The bound: lead = (stamp gap) - (receive gap); 0.5 s passes, more fails (binary-exact values)."""
    assert vs.update(odometry(t_usec=2_000_000), 100.0)
    assert vs.update(odometry(t_usec=2_750_000), 100.25)  # stamp +0.75 s over a 0.25 s receive gap: lead 0.5
    assert not vs.update(odometry(t_usec=3_500_001), 100.5)  # lead 0.500001
    assert vs.counters["pose_rejected_stamp"] == 1


# --------------------------------------------------------------------------- LOCAL_POSITION_NED + ATTITUDE_QUATERNION


def test_fallback_pose_without_odometry(vs):
    q = (math.cos(0.25), 0.0, 0.0, math.sin(0.25))  # yaw 0.5 rad
    assert not vs.update(local_position(t_ms=400), 100.0)  # no attitude yet: no pose
    assert vs.pose is None
    assert vs.update(attitude_quaternion(t_ms=410, q=q, omega=(0.1, 0.2, 0.3)), 100.01)
    assert vs.update(local_position(t_ms=420, pos=(4.0, 5.0, -6.0), vel=(0.5, 0.0, -0.5)), 100.02)
    p = vs.pose
    assert p.source == "LOCAL_POSITION_NED+ATTITUDE_QUATERNION"
    assert p.t_sample_s == pytest.approx(0.420) and p.t_recv == 100.02
    assert p.pos_ned_m == pytest.approx((4.0, 5.0, -6.0)) and p.vel_ned_mps == pytest.approx((0.5, 0.0, -0.5))
    assert p.quat_wxyz == pytest.approx(q, abs=1e-7) and p.omega_frd_radps == pytest.approx((0.1, 0.2, 0.3))
    assert vs.state_vector()[8] == pytest.approx(0.5, abs=1e-6)
    # attitude more than 0.1 s older than the position: no pose from it
    assert not vs.update(local_position(t_ms=700), 100.25)
    assert vs.pose is p


def test_odometry_is_preferred_over_the_fallback(vs):
    assert vs.update(odometry(t_usec=1_000_000), 100.0)
    vs.update(attitude_quaternion(), 100.01)
    assert not vs.update(local_position(t_ms=1010, pos=(9.0, 9.0, 9.0)), 100.02)
    assert vs.pose.source == "ODOMETRY"
    # ODOMETRY stops for more than 0.5 s: the fallback takes over
    vs.update(attitude_quaternion(t_ms=1600), 100.60)
    assert vs.update(local_position(t_ms=1610, pos=(9.0, 9.0, 9.0)), 100.61)
    assert vs.pose.source.startswith("LOCAL_POSITION_NED") and vs.pose.pos_ned_m == (9.0, 9.0, 9.0)


def test_nonfinite_attitude_or_local_position_is_rejected(vs):
    assert not vs.update(attitude_quaternion(q=(NAN, 0.0, 0.0, 0.0)), 100.0)
    assert vs.counters["attitude_rejected"] == 1
    vs.update(attitude_quaternion(), 100.0)
    assert not vs.update(local_position(pos=(NAN, 0.0, 0.0)), 100.01)
    assert vs.pose is None and vs.counters["pose_rejected_nonfinite"] == 1


# --------------------------------------------------------------------------- state vector


def test_state_vector_euler_zyx(vs):
    roll, pitch, yaw = 0.1, -0.2, 1.0
    qx = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
    qy = (math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0)
    qz = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    q = quat_multiply(quat_multiply(qz, qy), qx)  # R = Rz Ry Rx
    vs.update(odometry(pos=(1.0, -2.0, -3.0), vel=(0.5, 0.25, -0.125), q=tuple(q)), 101.0)
    x = vs.state_vector()
    assert len(x) == 9
    assert x[:6] == pytest.approx([1.0, -2.0, -3.0, 0.5, 0.25, -0.125])
    assert x[6:] == pytest.approx([roll, pitch, yaw], abs=1e-6)


def test_state_vector_without_pose_raises(vs):
    with pytest.raises(RuntimeError, match="no pose"):
        vs.state_vector()


# --------------------------------------------------------------------------- ages and rates


def test_ages_on_the_injected_clock(clock):
    v = VehicleState(clock)
    for name in AGE_NAMES:
        assert v.age(name) == math.inf
    v.update(heartbeat(), 100.0)
    v.update(odometry(), 100.5)
    v.update(frame("EXTENDED_SYS_STATE", vtol_state=0, landed_state=1), 100.6)
    v.update(frame("SYS_STATUS", **_sys_status(12600, 150, 80)), 100.7)
    v.update(_rc([1500] * 8, 8), 100.8)
    v.update(statustext(b"Takeoff detected\t", 2, 0), 100.9)
    clock.t = 101.0
    assert v.age("heartbeat") == pytest.approx(1.0)
    assert v.age("pose") == pytest.approx(0.5) and v.age("attitude") == pytest.approx(0.5)
    assert v.age("landed") == pytest.approx(0.4)
    assert v.age("battery") == pytest.approx(0.3)
    assert v.age("rc") == pytest.approx(0.2)
    assert v.age("statustext") == pytest.approx(0.1)
    clock.t = 103.5  # nothing received: ages grow with the clock
    assert v.age("pose") == pytest.approx(3.0)
    assert v.age("pose", t=100.75) == pytest.approx(0.25)  # explicit time instead of the clock
    with pytest.raises(ValueError, match="unknown state field"):
        v.age("gps")
    with pytest.raises(ValueError, match="unknown state field"):
        v.rate_hz("gps")


def test_pose_rate_over_the_last_second(vs, clock):
    t0 = 100.0
    for k in range(200):  # 100 Hz for 2 s
        assert vs.update(odometry(t_usec=1_000_000 + 10_000 * k), t0 + 0.01 * k)
    clock.t = t0 + 1.995
    assert vs.rate_hz("pose") == pytest.approx(100.0, abs=1.0)
    assert vs.rate_hz("pose", t=t0 + 1.995 + 0.5) == pytest.approx(50.0, abs=1.0)  # stream stopped
    assert vs.rate_hz("pose", t=t0 + 3.0) == 0.0
    # 8/16 ms alternating intervals (PX4's estimator grid), 12 ms mean: 83.3 Hz
    v2 = VehicleState(clock)
    v2.update(heartbeat(), 0.0)
    t, k = 0.0, 0
    while t < 3.0:
        v2.update(odometry(t_usec=int(t * 1e6) + 1), t)
        t += 0.008 if k % 2 == 0 else 0.016
        k += 1
    assert v2.rate_hz("pose", t=2.9) == pytest.approx(1.0 / 0.012, abs=1.5)


# --------------------------------------------------------------------------- landed, battery, RC


def test_landed_state(vs):
    vs.update(frame("EXTENDED_SYS_STATE", vtol_state=0, landed_state=2), 101.0)
    ls = vs.landed_state
    assert (ls.state, ls.name, ls.in_air, ls.on_ground, ls.t_recv) == (2, "IN_AIR", True, False, 101.0)
    vs.update(frame("EXTENDED_SYS_STATE", vtol_state=0, landed_state=1), 102.0)
    assert vs.landed_state.on_ground and vs.landed_state.name == "ON_GROUND"
    vs.update(frame("EXTENDED_SYS_STATE", vtol_state=0, landed_state=9), 103.0)
    assert vs.landed_state.name == "LANDED_STATE(9)" and not vs.landed_state.in_air


def _sys_status(mv, ca, pct):
    return dict(onboard_control_sensors_present=0, onboard_control_sensors_enabled=0,
                onboard_control_sensors_health=0, load=0, voltage_battery=mv, current_battery=ca,
                battery_remaining=pct, drop_rate_comm=0, errors_comm=0, errors_count1=0, errors_count2=0,
                errors_count3=0, errors_count4=0)


def _battery_status(cells_mv, ca=-1, pct=-1, bid=0, ext=(0, 0, 0, 0)):
    volts = list(cells_mv) + [65535] * (10 - len(cells_mv))
    return frame("BATTERY_STATUS", id=bid, battery_function=0, type=1, temperature=32767, voltages=volts,
                 current_battery=ca, current_consumed=-1, energy_consumed=-1, battery_remaining=pct,
                 voltages_ext=list(ext))


def test_battery_from_sys_status_and_battery_status(vs):
    vs.update(frame("SYS_STATUS", **_sys_status(16_200, 1_234, 76)), 101.0)  # mV, cA, %
    b = vs.battery
    assert (b.voltage_v, b.current_a, b.remaining_pct, b.source) == (pytest.approx(16.2), pytest.approx(12.34), 76,
                                                                     "SYS_STATUS")
    # unknown values (UINT16_MAX mV, -1 cA, -1 %): the last known ones are kept
    vs.update(frame("SYS_STATUS", **_sys_status(65535, -1, -1)), 101.2)
    assert (vs.battery.voltage_v, vs.battery.current_a, vs.battery.remaining_pct) == (
        pytest.approx(16.2), pytest.approx(12.34), 76)
    assert vs.battery.t_recv == 101.2
    # BATTERY_STATUS: 4 cells of 3.9 V (unused cells UINT16_MAX), 5.5 A, 61 %
    vs.update(_battery_status([3900] * 4, ca=550, pct=61), 101.4)
    assert (vs.battery.voltage_v, vs.battery.current_a, vs.battery.remaining_pct, vs.battery.source) == (
        pytest.approx(15.6), pytest.approx(5.5), 61, "BATTERY_STATUS")
    # a single total in cell 0 and cells 11..14 in voltages_ext (0 = unused)
    vs.update(_battery_status([3000] * 10, ext=(3000, 3000, 0, 0)), 101.6)
    assert vs.battery.voltage_v == pytest.approx(36.0)
    # another battery (id 1) does not overwrite battery 0
    assert not vs.update(_battery_status([1000], ca=100, pct=5, bid=1), 101.8)
    assert vs.battery.remaining_pct == 61


def test_battery_never_known(clock):
    v = VehicleState(clock)
    v.update(heartbeat(), 0.0)
    v.update(frame("SYS_STATUS", **_sys_status(65535, -1, -1)), 1.0)
    assert (v.battery.voltage_v, v.battery.current_a, v.battery.remaining_pct) == (None, None, None)


def _rc(channels, chancount, rssi=255):
    ch = list(channels) + [65535] * (18 - len(channels))
    return frame("RC_CHANNELS", time_boot_ms=0, chancount=chancount, rssi=rssi,
                 **{f"chan{i + 1}_raw": ch[i] for i in range(18)})


def test_rc_channels(vs):
    vs.update(_rc([1500, 1500, 1000, 1500, 2000, 1100, 65535, 1500], 8), 101.0)
    rc = vs.rc_channels
    channels, t = rc  # a (channels_us, t_recv) pair
    assert t == 101.0 and len(channels) == 8 and channels[4] == 2000
    assert rc.channel(5) == 2000 and rc.channel(1) == 1500
    assert rc.channel(7) is None  # UINT16_MAX: unused
    assert rc.channel(9) is None and rc.channel(0) is None
    vs.update(_rc([1500] * 4, 4), 101.1)
    assert vs.rc_channels.channel(5) is None  # only 4 channels present
    vs.update(_rc([1500] * 18, 200), 101.2)  # chancount beyond 18: clipped
    assert len(vs.rc_channels.channels_us) == 18


# --------------------------------------------------------------------------- STATUSTEXT


ARMING_DENIED = "Arming denied: Resolve system health failures first\t"  # recording §3: two chunks


def test_statustext_chunks_are_joined(vs):
    c0, c1 = chunks(ARMING_DENIED, 7, severity=2)
    assert c0.text == ARMING_DENIED[:50] and c1.text == "t\t"  # as recorded: '...failures firs' + 't\t'
    vs.update(c0, 101.0)
    assert len(vs.statustexts) == 0  # a full 50-byte chunk: more follows
    vs.update(c1, 101.01)
    (st_,) = vs.statustexts
    assert st_.raw == ARMING_DENIED and st_.text == ARMING_DENIED.rstrip("\t")
    assert (st_.severity, st_.id, st_.source, st_.complete, st_.t_recv) == (2, 7, (1, 1), True, 101.01)
    assert vs.drain_statustexts() == [st_] and vs.drain_statustexts() == []


def test_statustext_single_chunk_and_id_zero(vs):
    vs.update(statustext(b"Preflight Fail: no heading reference", 0, 0, severity=2), 101.0)  # PX4's first text: id 0
    vs.update(statustext(b"Armed by external command\t", 1, 0), 101.1)
    texts = list(vs.statustexts)
    assert [t.text for t in texts] == ["Preflight Fail: no heading reference", "Armed by external command"]
    assert texts[1].raw == "Armed by external command\t" and all(t.complete for t in texts)
    # a spec-style sender repeating id 0 texts: each is a text
    vs.update(statustext(b"hello", 0, 0, src=(1, 2)), 101.2)
    vs.update(statustext(b"hello", 0, 0, src=(1, 2)), 101.3)
    assert [t.text for t in vs.statustexts][-2:] == ["hello", "hello"]


def test_statustext_duplicates_and_reordering(vs):
    text = "x" * 50 + "y" * 50 + "z" * 10 + "\t"
    c = chunks(text, 12)
    for m in (c[1], c[0], c[0], c[2]):  # reordered and duplicated
        vs.update(m, 101.0)
    vs.update(c[2], 101.01)  # duplicate of the last chunk after completion
    assert [t.raw for t in vs.statustexts] == [text] and vs.statustexts[0].complete
    assert vs.counters["statustexts"] == 1


def test_statustext_lost_chunk_is_flushed_incomplete(vs):
    c0, c1 = chunks(ARMING_DENIED, 3)
    vs.update(c0, 101.0)  # chunk 1 lost
    vs.update(odometry(), 101.5)
    assert len(vs.statustexts) == 0
    vs.update(odometry(t_usec=2_000_000), 102.1)  # > 1 s after the last chunk: emitted as it is
    (st_,) = vs.statustexts
    assert st_.raw == ARMING_DENIED[:50] and st_.complete  # chunks 0..0 present; an exact 50-byte text looks the same
    # a lost first chunk: incomplete, emitted when the next text starts
    vs.update(c1, 103.0)
    vs.update(statustext(b"Takeoff detected\t", 4, 0), 103.1)
    assert [(t.raw, t.complete) for t in list(vs.statustexts)[1:]] == [("t\t", False), ("Takeoff detected\t", True)]


def test_statustext_from_other_components_is_kept_with_its_source(clock):
    v = VehicleState(clock)
    v.update(statustext(b"camera ready", 5, 0, src=(1, 100)), 1.0)  # before any target: still a text
    assert v.statustexts[0].source == (1, 100) and v.statustexts[0].text == "camera ready"


def test_statustext_non_utf8_bytes_do_not_raise(vs):
    assert vs.update(statustext(b"\xff\xfe bad \x80", 9, 0), 101.0)
    assert "bad" in vs.statustexts[-1].text


def test_drain_statustexts_closes_timed_out_texts(vs):
    vs.update(chunks(ARMING_DENIED, 3)[0], 101.0)
    assert vs.drain_statustexts(t=101.5) == []
    (st_,) = vs.drain_statustexts(t=102.5)
    assert st_.raw == ARMING_DENIED[:50]


def test_undrained_statustexts_are_bounded_and_the_drops_counted(clock):
    v = VehicleState(clock, max_undrained_statustexts=3)
    for k in range(5):
        v.update(statustext(f"text {k}".encode(), k + 1, 0), 1.0 + k)
    got = v.drain_statustexts()
    assert isinstance(got, list) and [t.text for t in got] == ["text 2", "text 3", "text 4"]  # the newest, in order
    assert v.counters["statustexts_dropped"] == 2 and v.counters["statustexts"] == 5
    assert v.drain_statustexts() == [] and len(v.statustexts) == 5


# --------------------------------------------------------------------------- odd input


def test_non_messages_and_unknown_types_are_ignored(vs):
    assert not vs.update(object(), 101.0)
    assert vs.counters["malformed"] == 1
    assert not vs.update(frame("PING", time_usec=0, seq=0, target_system=0, target_component=0), 101.0)
    with pytest.raises(ValueError, match="t_recv"):
        vs.update(odometry(), NAN)


_INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
               "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
               "int64_t": (-2**63, 2**63 - 1)}
_F32 = st.floats(width=32, allow_nan=True, allow_infinity=True)
_SPECIAL_F = st.sampled_from([0.0, -0.0, 1.0, -1.0, NAN, INF, -INF, 1e30, -1e-30, 3.4e38])


def _field_strategy(ftype: str, length: int):
    if ftype == "char":
        return st.binary(max_size=length)
    if ftype in ("float", "double"):
        scalar = st.one_of(_F32, _SPECIAL_F)
    else:
        lo, hi = _INT_RANGES[ftype]
        scalar = st.one_of(st.integers(lo, hi), st.sampled_from([lo, hi, 0, 1]))
    return st.lists(scalar, min_size=length, max_size=length) if length else scalar


def message_strategy(name: str):
    cls = message_class(name)
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    return st.fixed_dictionaries({f: _field_strategy(types[f], lengths.get(f, 0)) for f in cls.fieldnames})


PARSED = ["HEARTBEAT", "ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "EXTENDED_SYS_STATE", "SYS_STATUS",
          "BATTERY_STATUS", "RC_CHANNELS", "STATUSTEXT"]


@pytest.mark.parametrize("name", PARSED)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_random_field_values_never_raise(name, data):
    """Any field values a sender can put on the wire: no exception, and a cached pose is always sane."""
    v = VehicleState(FakeClock(0.0))
    v.update(heartbeat(), 0.0)
    v.update(attitude_quaternion(), 0.5)  # so that LOCAL_POSITION_NED can form a pose
    fields = data.draw(message_strategy(name))
    m = frame(name, **fields)
    v.update(m, 0.51)
    v.update(m, 0.52)  # and a duplicate
    v.drain_statustexts(t=10.0)
    p = v.pose
    if p is not None:
        values = (*p.pos_ned_m, *p.vel_ned_mps, *p.quat_wxyz, *p.omega_frd_radps, p.t_sample_s)
        assert all(math.isfinite(x) for x in values)
        assert math.fsum(x * x for x in p.quat_wxyz) == pytest.approx(1.0, abs=1e-9)
        assert all(math.isfinite(x) for x in v.state_vector())
    assert v.counters["malformed"] == 0  # no exception reached the safety net either
    if name == "HEARTBEAT":
        assert v.heartbeat is None or v.heartbeat.armed == bool(fields["base_mode"] & 128)


@settings(max_examples=150, deadline=None)
@given(pos=st.tuples(_F32, _F32, _F32), vel=st.tuples(_F32, _F32, _F32), q=st.tuples(_F32, _F32, _F32, _F32),
       child=st.sampled_from([1, 12]))
def test_random_odometry_is_either_rejected_or_sane(pos, vel, q, child):
    v = VehicleState(FakeClock(0.0))
    v.update(heartbeat(), 0.0)
    accepted = v.update(odometry(pos=pos, vel=vel, q=q, child=child), 0.1)
    finite = all(math.isfinite(x) for x in (*pos, *vel, *q))
    if not finite:
        assert not accepted and v.pose is None and v.counters["pose_rejected_nonfinite"] == 1
    if accepted:
        n = math.sqrt(math.fsum(x * x for x in q))
        assert 0.9 <= n <= 1.1
        assert v.pose.pos_ned_m == tuple(f32(x) for x in pos)
        # speed is frame-independent: |v_ned| == |v_body|
        assert math.hypot(*v.pose.vel_ned_mps) == pytest.approx(math.hypot(*(f32(x) for x in vel)), rel=1e-5,
                                                               abs=1e-9)
    rejected = sum(val for k, val in v.counters.items() if k.startswith("pose_rejected"))
    assert accepted + rejected == 1


# --- other systems: counted by sender and message, reported at a bounded rate (issue #14) ------------------------


def test_foreign_messages_are_counted_by_sender_and_kind_never_used(clock):
    from nrd.telemetry.foreign import MAX_KEYS, OVERFLOW_KEY, REPORT_EVERY_S

    vs = VehicleState(clock)
    vs.update(heartbeat(), 0.0)
    pose_before = vs.pose
    for k in range(5):
        vs.update(odometry(t_usec=1_000_000 + k, pos=(9.0, 9.0, -9.0), src=(42, 1)), 0.01 * k)
    vs.update(heartbeat(src=(42, 1)), 0.05)
    vs.update(frame("SYSTEM_TIME", (255, 190), time_unix_usec=0, time_boot_ms=0), 0.06)  # not a handled kind
    assert vs.pose is pose_before and vs.foreign.counts == {"42/1 ODOMETRY": 5, "42/1 HEARTBEAT": 1,
                                                            "255/190 SYSTEM_TIME": 1}
    first = vs.foreign.drain(0.1)
    assert sorted(k for k, _, _ in first) == ["255/190 SYSTEM_TIME", "42/1 HEARTBEAT", "42/1 ODOMETRY"]
    vs.update(odometry(src=(42, 1)), 0.2)
    assert vs.foreign.drain(0.2 + REPORT_EVERY_S / 2) == []  # rate-limited
    assert vs.foreign.drain(0.2 + REPORT_EVERY_S) == [("42/1 ODOMETRY", 6, 1)]
    for sysid in range(100, 100 + 2 * MAX_KEYS):  # a flood of forged sender ids: bounded keys
        vs.update(odometry(src=(sysid % 250 + 1, 7)), 20.0)
    assert len(vs.foreign.counts) <= MAX_KEYS + 1 and vs.foreign.counts[OVERFLOW_KEY] > 0
    assert vs.foreign.total == 5 + 1 + 1 + 1 + 2 * MAX_KEYS


@pytest.mark.slow
def test_foreign_statustexts_cost_bounded_memory(clock):
    """Issue #14: 40,000 foreign STATUSTEXTs once kept 12 MB for good (the daemon drains the queue every tick).
    8,000 here (tracemalloc is slow); 40,000 measured 0.42 MB."""
    import tracemalloc

    vs = VehicleState(clock)
    vs.update(heartbeat(), 0.0)
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        for i in range(8_000):
            for m in chunks(f"foreign text number {i} " * 3, i & 0xFFFF, src=(77, 1)):
                vs.update(m, i * 0.001)
            if i % 100 == 0:  # 10 ticks' worth at 100 Hz of 1,000 texts/s
                vs.drain_statustexts(i * 0.001)
        grown = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
    assert vs.counters["statustexts"] == 8_000 and grown < 1_000_000, grown
