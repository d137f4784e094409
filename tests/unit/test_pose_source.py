"""The pose-source seam (nrd.pose): one accept path for every source, one authoritative source.

A synthetic mocap-like source (its own clock, a latency report per frame) stands in
for OptiTrack/Qualisys/Vicon.  Expected values are derived here: the accept rules
from their statement in nrd.pose.source's docstring, the clock mappings in closed
form (mocap: capture time = receive time - reported latency; PX4: TIMESYNC offset
D of a simulated exchange, or receive time minus half the round trip before it
converges), never from the code under test.
"""

from __future__ import annotations

import asyncio
import math
import threading
from types import SimpleNamespace

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

import nrd.pose as pose_registry
from nrd.app.config import DEFAULT_CONFIG, PoseSettings, load_app_config
from nrd.core.config import ConfigError
from nrd.link.codec import MavCodec
from nrd.link.session import MavSession
from nrd.link.timesync import TimeSync, ns_from_s
from nrd.pose import (ACCEPTED, MessagePoseSource, Pose, PoseSource, StreamMark, check_pose, make_pose_source,
                      pose_source_class, pose_source_names)
from nrd.pose.px4_odometry import Px4PoseSource
from nrd.telemetry.state import VehicleState
from tests.unit.test_vehicle_state import FakeClock, attitude_quaternion, heartbeat, local_position, odometry

NAN, INF = float("nan"), float("inf")
#: the mocap's clock runs D s ahead of the daemon's
D = 5000.0


class FakeMocap:
    """A mocap-like source: frames stamped on the mocap's clock (daemon + D), each with its latency report."""

    def __init__(self, sink, clock, *, name: str = "mocap"):
        self.name = name
        self.sink = sink
        self.clock = clock
        self.offset_s = None  # mocap clock - daemon clock, from the latest latency report
        self.started = self.stopped = 0

    async def start(self) -> None:
        self.started += 1

    async def stop(self) -> None:
        self.stopped += 1

    def frame(self, t_capture: float, latency_s: float, pos=(0.5, -0.5, -1.0), q=(1.0, 0.0, 0.0, 0.0),
              vel=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), body: str = "rb1", reset: int = 0) -> bool:
        """A frame captured at daemon time ``t_capture``, reaching us ``latency_s`` later."""
        t_recv = t_capture + latency_s
        t_mocap = t_capture + D
        self.offset_s = t_mocap - (t_recv - latency_s)
        return self.sink.accept_pose(Pose(t_recv, t_mocap, pos, vel, q, omega, body, reset, self.name))

    def pose_time_s(self, pose: Pose, default_latency_s: float = 0.0) -> float:
        return pose.t_sample_s - self.offset_s


def state_with_mocap(authoritative: str = "px4"):
    clock = FakeClock(100.0)
    v = VehicleState(clock, pose_source=authoritative)
    mocap = FakeMocap(v, clock)
    v.add_source(mocap)
    assert v.update(heartbeat(), 100.0)
    return v, mocap, clock


# --------------------------------------------------------------------------- authority


def test_a_second_source_is_kept_apart_when_px4_is_authoritative():
    v, mocap, clock = state_with_mocap("px4")
    assert mocap.frame(100.000, 0.004, pos=(9.0, 9.0, -9.0))
    assert v.pose is None and v.counters["poses"] == 0 and v.age("pose", 100.01) == math.inf
    assert v.poses_by_source["mocap"].pos_ned_m == (9.0, 9.0, -9.0)
    assert v.counters["other_source_poses"] == 1 and v.counters_by_source["mocap"][ACCEPTED] == 1
    assert v.update(odometry(t_usec=2_000_000, pos=(1.0, 2.0, -3.0)), 100.01)
    assert mocap.frame(100.010, 0.004, pos=(8.0, 8.0, -8.0))
    # vehicle.pose is PX4's, never the mocap's; both are there for a divergence check
    assert v.pose.provider == "px4" and v.pose.pos_ned_m == (1.0, 2.0, -3.0)
    assert v.poses_by_source["px4"] is v.pose and v.poses_by_source["mocap"].pos_ned_m == (8.0, 8.0, -8.0)
    assert v.counters["poses"] == 1 and v.counters["other_source_poses"] == 2
    assert v.state_vector()[:3] == [1.0, 2.0, -3.0]
    assert v.age("pose", 100.02) == pytest.approx(0.01)  # mocap frames did not refresh it


def test_the_configured_source_is_authoritative_and_px4_is_kept_apart():
    v, mocap, clock = state_with_mocap("mocap")
    assert v.update(odometry(t_usec=2_000_000, pos=(1.0, 2.0, -3.0)), 100.01)  # valid, but not authoritative
    assert v.pose is None and v.poses_by_source["px4"].pos_ned_m == (1.0, 2.0, -3.0)
    assert v.counters["poses"] == 0 and v.counters["other_source_poses"] == 1
    assert mocap.frame(100.015, 0.005, pos=(0.5, -0.5, -1.0))
    assert v.pose.provider == "mocap" and v.pose.source == "rb1" and v.pose.t_recv == pytest.approx(100.02)
    assert v.counters["poses"] == 1 and v.state_vector()[:3] == [0.5, -0.5, -1.0]
    assert v.age("pose", 100.03) == pytest.approx(0.01) and v.rate_hz("pose", 100.03) == 1.0
    # PX4's fallback does not refresh the attitude age of a mocap-flown vehicle
    v.update(attitude_quaternion(t_ms=5000), 101.0)
    assert v.age("attitude", 101.0) == pytest.approx(101.0 - 100.02)


def test_poses_of_a_source_not_attached_are_rejected():
    v = VehicleState(FakeClock(0.0))
    stray = Pose(1.0, 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "rb1", 0,
                 "vicon")
    unnamed = Pose(1.0, 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "rb1")
    assert not v.accept_pose(stray) and not v.accept_pose(unnamed)
    assert v.pose is None and v.poses_by_source == {} and v.counters["pose_rejected_unknown_source"] == 2


def test_a_source_cannot_be_attached_twice_or_claim_the_caches_messages():
    v = VehicleState(FakeClock(0.0))
    with pytest.raises(ValueError, match="already attached"):
        v.add_source(Px4PoseSource(v))
    with pytest.raises(ValueError, match="already handled"):
        v.add_source(SimpleNamespace(name="echo", message_types=("ODOMETRY",), on_message=lambda m, t: False,
                                     start=lambda: None, stop=lambda: None, pose_time_s=lambda p, d=0.0: 0.0))
    with pytest.raises(ValueError, match="has no on_message"):
        v.add_source(SimpleNamespace(name="echo", message_types=("VISION_POSITION_ESTIMATE",)))
    with pytest.raises(ValueError, match="name"):
        v.add_source(SimpleNamespace(name=""))


# --------------------------------------------------------------------------- the same rules for every source


@pytest.mark.parametrize("authoritative", ["px4", "mocap"])
@pytest.mark.parametrize("kw, reason", [
    (dict(pos=(NAN, 0.0, 0.0)), "pose_rejected_nonfinite"),
    (dict(q=(1.0, INF, 0.0, 0.0)), "pose_rejected_nonfinite"),
    (dict(q=(0.5, 0.0, 0.0, 0.0)), "pose_rejected_quat"),
    (dict(vel=(0.0, 2e3, 0.0)), "pose_rejected_range"),
    (dict(pos=(0.0, 0.0)), "pose_rejected_shape"),
])
def test_accept_rules_apply_to_the_mocap_source_too(authoritative, kw, reason):
    v, mocap, clock = state_with_mocap(authoritative)
    assert not mocap.frame(100.0, 0.004, **kw)
    assert "mocap" not in v.poses_by_source and v.pose is None
    assert v.counters_by_source["mocap"][reason] == 1
    if authoritative == "mocap":
        assert v.counters[reason] == 1
    else:  # another source's rejections are not mixed into the authoritative source's counters
        assert v.counters[reason] == 0 and v.counters["other_source_poses_rejected"] == 1


@pytest.mark.parametrize("authoritative", ["px4", "mocap"])
def test_reordered_mocap_frames_are_dropped(authoritative):
    v, mocap, clock = state_with_mocap(authoritative)
    assert mocap.frame(100.00, 0.004, pos=(1.0, 0.0, 0.0))
    assert not mocap.frame(99.99, 0.030, pos=(2.0, 0.0, 0.0))  # captured earlier, arrived later
    assert not mocap.frame(100.00, 0.005, pos=(3.0, 0.0, 0.0))  # the same frame again
    assert v.poses_by_source["mocap"].pos_ned_m == (1.0, 0.0, 0.0)
    assert v.counters_by_source["mocap"]["pose_out_of_order"] == 2
    assert mocap.frame(50.0, 0.004, pos=(4.0, 0.0, 0.0), reset=1)  # the mocap restarted its clock
    # streams are per source: a PX4 sample with an older stamp than the mocap's is not "reordered"
    assert v.update(odometry(t_usec=1_000, pos=(5.0, 0.0, 0.0)), 100.1)
    assert v.poses_by_source["px4"].pos_ned_m == (5.0, 0.0, 0.0)
    # and per body: another rigid body of the same mocap is its own stream
    assert mocap.frame(40.0, 0.004, pos=(6.0, 0.0, 0.0), body="rb2", reset=1)


def test_an_accepted_pose_is_normalised():
    v, mocap, clock = state_with_mocap("mocap")
    h = math.sqrt(0.5)
    assert mocap.frame(100.0, 0.004, q=(-1.05 * h, 0.0, 0.0, -1.05 * h), pos=(1, 2, 3))  # ints, norm 1.05, w < 0
    p = v.pose
    assert p.quat_wxyz == pytest.approx((h, 0.0, 0.0, h), abs=1e-12)
    assert all(type(x) is float for x in (*p.pos_ned_m, *p.quat_wxyz, p.t_recv, p.t_sample_s))


_F = st.floats(allow_nan=True, allow_infinity=True, width=64)
_SMALL = st.floats(-2.0, 2.0)
_BIG = st.one_of(st.floats(-2e5, 2e5), st.sampled_from([NAN, INF, -INF, 1e5, -1e5, 1e3, -1e3]))


@settings(max_examples=300, deadline=None)
@given(p=st.tuples(_BIG, _BIG, _BIG), v=st.tuples(_BIG, _BIG, _BIG), w=st.tuples(_BIG, _BIG, _BIG),
       q=st.tuples(_SMALL, _SMALL, _SMALL, st.one_of(_SMALL, st.just(NAN))), t=_F)
def test_check_pose_accepts_exactly_what_the_rules_say(p, v, w, q, t):
    """Every field against its rule, derived independently; an accepted quaternion is the same rotation."""
    pose = Pose(1.0, t, p, v, q, w, "s", 0, "x")
    out, verdict = check_pose(pose)
    values = (t, *p, *v, *q, *w)
    if not all(math.isfinite(x) for x in values):
        expected = "pose_rejected_nonfinite"
    elif not 0.9 <= math.sqrt(math.fsum(x * x for x in q)) <= 1.1:
        expected = "pose_rejected_quat"
    elif max(map(abs, p)) > 1e5 or max(map(abs, v)) > 1e3 or max(map(abs, w)) > 1e3:
        expected = "pose_rejected_range"
    else:
        expected = ACCEPTED
    assert verdict == expected
    if expected == ACCEPTED:
        n = math.sqrt(math.fsum(x * x for x in q))
        assert out.quat_wxyz[0] >= 0.0 and math.fsum(x * x for x in out.quat_wxyz) == pytest.approx(1.0, abs=1e-12)
        assert abs(sum(a * b / n for a, b in zip(q, out.quat_wxyz))) == pytest.approx(1.0, abs=1e-9)
        assert (out.pos_ned_m, out.vel_ned_mps, out.omega_frd_radps) == (p, v, w)
    else:
        assert out is None


@settings(max_examples=200, deadline=None)
@given(steps=st.lists(st.tuples(st.floats(-0.05, 0.05), st.floats(0.0, 0.6), st.booleans()), min_size=1,
                      max_size=40))
def test_reorder_rule_over_a_stream(steps):
    """Replaying a stream through the rule: a sample is taken iff it is newer than the last taken one, or
    its reset counter changed, or the last taken one is 1 s old (receive times)."""
    t_sample, t_recv, reset, last = 10.0, 0.0, 0, None
    for d_sample, d_recv, bump in steps:
        t_sample += d_sample
        t_recv += d_recv
        reset += int(bump)
        pose = Pose(t_recv, t_sample, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                    "s", reset, "x")
        out, verdict = check_pose(pose, last)
        expect = (last is None or t_sample > last.t_sample_s or reset != last.reset_counter
                  or t_recv - last.t_recv >= 1.0)
        assert (verdict == ACCEPTED) is expect and (verdict == "pose_out_of_order") is (not expect)
        if expect:
            last = StreamMark(t_sample, t_recv, reset)


# --------------------------------------------------------------------------- clock mappings


def test_mocap_time_is_the_capture_time_from_its_latency_report():
    v, mocap, clock = state_with_mocap("mocap")
    assert mocap.frame(100.000, 0.012)
    assert v.pose.t_sample_s == pytest.approx(100.0 + D)
    assert v.pose_time_s() == pytest.approx(100.000, abs=1e-9)  # capture time = 100.012 - 0.012
    assert v.pose_time_s(v.pose, default_latency_s=0.5) == pytest.approx(100.000, abs=1e-9)  # its own report wins
    mocap.offset_s -= 1.0  # a mapping that says "later than received": clamped to the receive time
    assert v.pose_time_s() == v.pose.t_recv


def exchange(ts: TimeSync, t0: float, D_px4: float, a: float, b: float):
    """A TIMESYNC round trip: PX4's clock = ours + D_px4, uplink a, downlink b."""
    req = ts.request(t0)
    ts.on_timesync(ns_from_s(t0 + a + D_px4), req["ts1"], t0 + a + b)


def test_px4_time_is_the_timesync_offset_else_receive_time_minus_half_the_round_trip():
    v = VehicleState(FakeClock(100.0))
    v.update(heartbeat(), 100.0)
    ts = TimeSync(min_samples=5)
    v.set_link_timesync(ts)
    assert v.sources["px4"].timesync is ts
    # captured at our 100.000 (PX4 time 100.000 - 95 = 5.000 s), received 6 ms later
    assert v.update(odometry(t_usec=5_000_000), 100.006)
    assert v.pose_time_s() == pytest.approx(100.006 - 0.0)  # no reply yet, no default
    assert v.pose_time_s(default_latency_s=0.002) == pytest.approx(100.004)
    exchange(ts, 99.0, -95.0, 0.003, 0.003)  # one good reply: rtt 6 ms, not converged yet
    assert not ts.converged
    assert v.pose_time_s(default_latency_s=0.002) == pytest.approx(100.006 - 0.003, abs=1e-9)
    for k in range(5):
        exchange(ts, 99.1 + 0.1 * k, -95.0, 0.001, 0.001)
    assert ts.converged
    assert v.pose_time_s() == pytest.approx(100.000, abs=1e-8)  # 5.000 s - (-95 s): the capture time
    # the PX4 source's own mapping is nrd.link.timesync.pose_time_s, unchanged
    assert v.sources["px4"].pose_time_s(v.pose) == pytest.approx(100.000, abs=1e-8)


def test_the_session_hands_its_timesync_to_the_px4_source():
    clock = FakeClock(0.0)
    v = VehicleState(clock)
    s = MavSession(MavCodec(1, 191), lambda data: None, clock, v)
    assert v.sources["px4"].timesync is s.timesync


# --------------------------------------------------------------------------- protocols, registry, lifecycle


def test_the_sources_satisfy_the_protocols():
    v = VehicleState(FakeClock(0.0))
    px4 = v.sources["px4"]
    assert isinstance(px4, MessagePoseSource) and isinstance(px4, PoseSource) and px4.name == "px4"
    assert set(px4.message_types) == {"ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ATTITUDE"}
    mocap = FakeMocap(v, None)
    assert isinstance(mocap, PoseSource) and not isinstance(mocap, MessagePoseSource)
    asyncio.run(px4.start())  # a message-fed source: nothing to start or stop
    asyncio.run(px4.stop())


def test_px4_fallback_still_flows_through_the_seam():
    v = VehicleState(FakeClock(100.0))
    v.update(heartbeat(), 100.0)
    v.update(attitude_quaternion(t_ms=410), 100.01)
    assert v.update(local_position(t_ms=420, pos=(4.0, 5.0, -6.0)), 100.02)
    assert (v.pose.provider, v.pose.source) == ("px4", "LOCAL_POSITION_NED+ATTITUDE_QUATERNION")
    assert v.counters_by_source["px4"][ACCEPTED] == 1


def test_registry():
    assert pose_source_names() == ("px4", "natnet", "qtm", "vicon")
    assert pose_source_class("px4") is Px4PoseSource
    with pytest.raises(ValueError, match="unknown pose source 'optitrack'; registered: px4, natnet, qtm, vicon"):
        pose_source_class("optitrack")
    v = VehicleState(FakeClock(0.0), pose_source="other")
    src = make_pose_source("px4", v, None)
    assert isinstance(src, Px4PoseSource) and src.sink is v


def test_the_runner_attaches_and_runs_the_configured_source(monkeypatch):
    from nrd.app import runner

    monkeypatch.setitem(pose_registry.POSE_SOURCES, "mocap", f"{__name__}:FakeMocap")
    clock = FakeClock(0.0)
    state = runner._vehicle_state(SimpleNamespace(pose=SimpleNamespace(source="mocap"), link=SimpleNamespace(
        target_system=None, target_component=None)), clock)
    mocap = state.sources["mocap"]
    assert state.pose_source == "mocap" and isinstance(mocap, FakeMocap) and mocap.sink is state

    class Daemon:
        async def run(self):
            assert mocap.started == 1 and mocap.stopped == 0
            return {"ok": True}

    assert asyncio.run(runner._run_daemon(Daemon(), state)) == {"ok": True}
    assert (mocap.started, mocap.stopped) == (1, 1)
    px4_only = runner._vehicle_state(load_app_config(None), clock)
    assert px4_only.pose_source == "px4" and list(px4_only.sources) == ["px4"]


def test_a_thread_source_hands_poses_over_on_the_event_loop():
    """The contract for a thread/socket client: hop onto the loop with call_soon_threadsafe."""
    clock = FakeClock(100.0)
    v = VehicleState(clock, pose_source="mocap")

    class ThreadMocap(FakeMocap):
        async def start(self):
            loop = asyncio.get_running_loop()

            def client():
                for k in range(5):
                    t = 100.0 + 0.01 * k
                    pose = Pose(t + 0.004, t + D, (float(k), 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0),
                                (0.0, 0.0, 0.0), "rb1", 0, self.name)
                    loop.call_soon_threadsafe(self.sink.accept_pose, pose)

            self.thread = threading.Thread(target=client)
            self.thread.start()

        async def stop(self):
            self.thread.join()

    src = ThreadMocap(v, clock)
    v.add_source(src)

    async def fly():
        await src.start()
        await src.stop()
        for _ in range(10):
            await asyncio.sleep(0)

    asyncio.run(fly())
    assert v.counters["poses"] == 5 and v.pose.pos_ned_m == (4.0, 0.0, 0.0)


# --------------------------------------------------------------------------- config


def test_pose_source_config(tmp_path):
    assert load_app_config(None).pose == PoseSettings(source="px4")
    data = yaml.safe_load(DEFAULT_CONFIG.read_text(encoding="utf-8"))
    data["pose"] = {"source": "optitrack"}
    path = tmp_path / "app.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        load_app_config(path)
    assert (err.value.source, err.value.key) == (str(path), "pose.source")
    assert "'optitrack' is not allowed; choose one of px4" in str(err.value)
    data["pose"] = {"source": "px4", "rate_hz": 100}
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        load_app_config(path)
    assert err.value.key == "pose.rate_hz" and "allowed keys here: address, body" in str(err.value)
    with pytest.raises(ConfigError, match="choose one of px4, natnet, qtm, vicon"):
        PoseSettings(source="optitrack")


def test_a_late_burst_after_a_stall_of_our_loop_locks_nothing_out():
    """Found flying nrd serve with its event loop blocked 1.5 s: the kernel queued the 100 Hz stream, the loop read
    the burst late, and the stamp rule measured every fresh sample after it as 'ahead' by the stall (rejected for
    good).  With the on-time receive of the mark (next_mark) the fresh ones are taken; a corrupt stamp still is not."""
    from nrd.pose.source import next_mark

    def pose(ts, tr):
        return Pose(tr, ts, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), "s", 0, "x")

    last = None
    for k in range(100):  # on time: sample k / 100 received 5 ms later
        p, verdict = check_pose(pose(k / 100, k / 100 + 0.005), last)
        assert verdict == ACCEPTED
        last = next_mark(p, last)
    for k in range(100, 180):  # the stall: 0.8 s of samples queued, read in a burst at 2.50 s
        p, verdict = check_pose(pose(k / 100, 2.5 + 1e-4 * (k - 100)), last)
        assert verdict == ACCEPTED
        last = next_mark(p, last)
    for k in range(250, 300):  # fresh again: the source's clock kept running while the burst was queued
        p, verdict = check_pose(pose(k / 100, k / 100 + 0.005 + 0.01), last)
        assert verdict == ACCEPTED, k
        last = next_mark(p, last)
    _, verdict = check_pose(pose(2.0 ** 40, 3.1), last)
    assert verdict == "pose_rejected_stamp"
