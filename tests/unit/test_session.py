"""MavSession: unit tests against hand-made autopilot frames, then lockstep against sitl_mock.

Everything the session sends is decoded by an independent pymavlink parser (a
second codec) and checked against the MAVLink rules: HEARTBEAT fields and rate,
COMMAND_LONG confirmation counting, SET_MESSAGE_INTERVAL params, TIMESYNC.
"""

from __future__ import annotations

import math

import pytest

from nrd.link.codec import MavCodec
from nrd.link.session import DEFAULT_STREAM_RATES_HZ, MavSession
from nrd.telemetry.state import VehicleState
from sitl_mock.lockstep import Lockstep
from sitl_mock.sim import SitlMock

OURS = (1, 191)  # MAV_COMP_ID_ONBOARD_COMPUTER on the autopilot's system
PX4 = (1, 1)


class FakeClock:
    def __init__(self, t: float = 0.0):
        self.t = t

    def now(self) -> float:
        return self.t


class Wire:
    """Collects what the session sends and decodes it independently."""

    def __init__(self):
        self.frames: list[tuple[float, bytes]] = []
        self.decoder = MavCodec(9, 9)
        self.clock: FakeClock | None = None

    def __call__(self, data: bytes) -> None:
        self.frames.append((self.clock.t if self.clock else math.nan, bytes(data)))

    def messages(self, name: str | None = None):
        out = []
        for t, data in self.frames:
            for m in self.decoder.feed(data, datagram=True):
                if name is None or m.get_type() == name:
                    out.append((t, m))
        self.frames = []
        return out


def make_session(t0: float = 50.0, **kw):
    clock = FakeClock(t0)
    wire = Wire()
    wire.clock = clock
    session = MavSession(MavCodec(*OURS), wire, clock, VehicleState(clock), **kw)
    return session, wire, clock


_px4 = MavCodec(*PX4)


def px4_frame(name: str, **fields) -> bytes:
    return _px4.pack(name, **fields)


def px4_heartbeat() -> bytes:
    return px4_frame("HEARTBEAT", type=2, autopilot=12, base_mode=29, custom_mode=0x03040000, system_status=3,
                     mavlink_version=3)


def ack(command: int, result: int, target=OURS, progress=0) -> bytes:
    return px4_frame("COMMAND_ACK", command=command, result=result, progress=progress, result_param2=0,
                     target_system=target[0], target_component=target[1])


# --------------------------------------------------------------------------- unit: heartbeat, send, commands


def test_heartbeat_fields_and_rate_without_any_autopilot():
    s, wire, clock = make_session(t0=10.0)
    times = []
    for k in range(1001):  # 10 s of 100 Hz ticks, nothing received
        clock.t = 10.0 + 0.01 * k
        s.tick(clock.t)
        times += [t for t, _ in wire.messages("HEARTBEAT")]
    # what the session sent, decoded by another parser
    s2, wire2, _ = make_session()
    s2.tick(0.0)
    (_, hb), = wire2.messages("HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode, hb.system_status) == (18, 8, 0, 0, 4)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == OURS
    assert len(times) == 11 and times[0] == 10.0
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert max(gaps) <= 1.0 + 1e-9  # at least 1 Hz
    assert s.counters["heartbeats_sent"] == 11 and s.counters["frames_sent"] == 11
    assert s.counters["timesync_sent"] == 0 and s.counters["commands_sent"] == 0  # no target: nothing else


def test_heartbeat_rate_is_kept_with_jittery_ticks_and_resyncs_after_a_stall():
    s, wire, clock = make_session(heartbeat_hz=2.0)
    t = 0.0
    for k in range(400):
        t += 0.009 if k % 2 else 0.013  # irregular ticks, 11 ms mean
        s.tick(t)
    hb = s.counters["heartbeats_sent"]
    assert hb == pytest.approx(t * 2.0, abs=1.0)
    s.tick(t + 10.0)  # a 10 s stall: one heartbeat, then the grid restarts (no burst of 20)
    s.tick(t + 10.01)
    assert s.counters["heartbeats_sent"] == hb + 1


def test_bad_session_parameters():
    with pytest.raises(ValueError, match="heartbeat_hz"):
        make_session(heartbeat_hz=0.5)
    with pytest.raises(ValueError, match="not in pymavlink"):
        make_session(stream_rates_hz={"NOT_A_MESSAGE": 10})
    with pytest.raises(ValueError, match="stream_rates_hz"):
        make_session(stream_rates_hz={"ODOMETRY": -5})


def test_send_fills_the_target_and_needs_it():
    s, wire, clock = make_session()
    with pytest.raises(RuntimeError, match="target"):
        s.send("SET_ATTITUDE_TARGET", time_boot_ms=0, type_mask=128, q=[1, 0, 0, 0], body_roll_rate=0,
               body_pitch_rate=0, body_yaw_rate=0, thrust=0.5)
    with pytest.raises(RuntimeError, match="target"):
        s.command(400, 1)
    s.send("HEARTBEAT", type=18, autopilot=8, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)
    s.on_bytes(px4_heartbeat(), 50.0)
    assert s.target == (1, 1)
    s.send("SET_ATTITUDE_TARGET", time_boot_ms=0, type_mask=128, q=[1, 0, 0, 0], body_roll_rate=0.1,
           body_pitch_rate=0, body_yaw_rate=0, thrust=0.5)
    s.send("SET_ATTITUDE_TARGET", target_system=0, target_component=0, time_boot_ms=0, type_mask=128,
           q=[1, 0, 0, 0], body_roll_rate=0, body_pitch_rate=0, body_yaw_rate=0, thrust=0.5)
    msgs = wire.messages("SET_ATTITUDE_TARGET")
    assert [(m.target_system, m.target_component) for _, m in msgs] == [(1, 1), (0, 0)]
    assert msgs[0][1].body_roll_rate == pytest.approx(0.1) and msgs[0][1].type_mask == 128


def test_command_is_retried_with_incremented_confirmation_then_fails():
    s, wire, clock = make_session(stream_rates_hz={}, command_timeout_s=0.5, command_retries=3)
    s.on_bytes(px4_heartbeat(), 50.0)
    h = s.command(176, 1, 6)  # DO_SET_MODE OFFBOARD
    assert (h.t_sent, h.result, h.done, h.failed_reason, h.t_ack) == (50.0, None, False, None, None)
    t = 50.0
    while t < 53.0:
        t = round(t + 0.01, 6)
        clock.t = t
        s.tick(t)
    sent = wire.messages("COMMAND_LONG")
    assert [m.confirmation for _, m in sent] == [0, 1, 2, 3]
    assert [round(ts - 50.0, 6) for ts, _ in sent] == [0.0, 0.5, 1.0, 1.5]
    for _, m in sent:
        assert (m.command, m.param1, m.param2, m.param3, m.target_system, m.target_component) == (176, 1, 6, 0, 1, 1)
    assert h.done and h.result is None and h.result_name == "NO_ACK" and "no COMMAND_ACK after 4 attempts" in h.failed_reason
    c = s.counters
    assert (c["commands_sent"], c["command_resends"], c["commands_timed_out"], c["commands_acked"]) == (1, 3, 1, 0)
    assert s.drain_events()[-1][1] == "command_failed"
    # a late ACK changes nothing
    s.on_bytes(ack(176, 0), 53.1)
    assert h.result is None and s.counters["acks_unmatched"] == 1


def test_ack_matching():
    s, wire, clock = make_session(stream_rates_hz={})
    s.on_bytes(px4_heartbeat(), 50.0)
    arm = s.command(400, 1)
    mode = s.command(176, 1, 6)
    s.on_bytes(ack(400, 0, target=(42, 1)), 50.01)  # addressed to someone else
    s.on_bytes(MavCodec(2, 1).pack("COMMAND_ACK", command=400, result=0, progress=0, result_param2=0,
                                   target_system=1, target_component=191), 50.01)  # from another system
    assert not arm.done and s.counters["acks_unmatched"] == 1
    s.on_bytes(ack(176, 0, target=(0, 0)), 50.012)  # broadcast target is fine
    s.on_bytes(ack(400, 1), 50.015)
    assert (mode.result, mode.accepted, mode.t_ack) == (0, True, 50.012)
    assert (arm.result, arm.result_name, arm.accepted, arm.done) == (1, "TEMPORARILY_REJECTED", False, True)
    assert arm.latency_s == pytest.approx(0.015)
    c = s.counters
    assert (c["commands_acked"], c["commands_refused"], c["acks_unmatched"]) == (2, 1, 1)
    assert len(wire.messages("COMMAND_LONG")) == 2
    clock.t = 52.0
    s.tick(52.0)
    assert wire.messages("COMMAND_LONG") == []  # answered: no resends


def test_in_progress_stops_resends_and_waits_for_the_final_ack():
    s, wire, clock = make_session(stream_rates_hz={}, in_progress_timeout_s=3.0)
    s.on_bytes(px4_heartbeat(), 50.0)
    h = s.command(21)
    s.on_bytes(ack(21, 5, progress=10), 50.05)
    for k in range(1, 200):
        s.tick(50.0 + 0.01 * k)
    assert h.in_progress and h.progress == 10 and h.result is None and not h.done
    assert len(wire.messages("COMMAND_LONG")) == 1  # no resends while in progress
    s.on_bytes(ack(21, 0), 52.5)
    assert h.result == 0 and h.done
    h2 = s.command(21)
    s.on_bytes(ack(21, 5), 53.0)
    s.tick(56.1)
    assert h2.done and h2.result is None and "IN_PROGRESS" in h2.failed_reason


def test_commands_addressed_to_us_are_answered_unsupported_broadcasts_ignored():
    s, wire, clock = make_session(stream_rates_hz={})
    s.on_bytes(px4_heartbeat(), 50.0)
    cmd = dict(command=211, confirmation=0, param1=0, param2=0, param3=0, param4=0, param5=0, param6=0, param7=0)
    s.on_bytes(px4_frame("COMMAND_LONG", target_system=0, target_component=0, **cmd), 50.1)  # PX4's gripper broadcast
    s.on_bytes(px4_frame("COMMAND_LONG", target_system=1, target_component=0, **cmd), 50.1)
    assert wire.messages("COMMAND_ACK") == []
    s.on_bytes(px4_frame("COMMAND_LONG", target_system=1, target_component=191, **cmd), 50.2)
    ((_, a),) = wire.messages("COMMAND_ACK")
    assert (a.command, a.result, a.target_system, a.target_component) == (211, 3, 1, 1)
    assert s.counters["commands_received"] == 3


def test_stream_requests_states():
    rates = {"ODOMETRY": 100, "HEARTBEAT": 2, "ATTITUDE_QUATERNION": 0, "LOCAL_POSITION_NED": 50}
    answers = {331: 0, 0: 4, 31: 0, 32: 1}  # ODOMETRY accepted, HEARTBEAT FAILED, AQ accepted, LPN temp. rejected
    s, wire, clock = make_session(stream_rates_hz=rates, stream_retry_s=1.0, max_stream_attempts=3)
    s.tick(50.0)
    assert wire.messages("COMMAND_LONG") == []  # no target yet
    s.on_bytes(px4_heartbeat(), 50.0)
    sent, t = {}, 50.0
    for k in range(4):  # one SET_MESSAGE_INTERVAL in flight at a time: the ACK names only the command id
        t += 0.01
        s.tick(t)
        (_, m), = wire.messages("COMMAND_LONG")
        assert m.command == 511 and m.confirmation == 0
        sent[int(m.param1)] = m
        s.on_bytes(ack(511, answers[int(m.param1)]), t + 0.005)
    assert sent[331].param2 == 10_000 and sent[32].param2 == 20_000 and sent[31].param2 == -1  # interval us, -1 stop
    assert sent[0].param2 == 500_000
    s.tick(t + 0.01)
    st = s.streams
    assert st["ODOMETRY"].state == "accepted" and st["ATTITUDE_QUATERNION"].state == "accepted"
    assert st["HEARTBEAT"].state == "refused" and "FAILED" in st["HEARTBEAT"].reason
    assert st["LOCAL_POSITION_NED"].state == "retry"
    assert list(s.refused_streams()) == ["HEARTBEAT"] and not s.streams_settled
    t_next = st["LOCAL_POSITION_NED"].t_next
    for _ in range(2):  # LPN: temporarily rejected again and again, up to max_stream_attempts (3) requests
        s.tick(t_next - 0.01)
        assert wire.messages("COMMAND_LONG") == []  # waits stream_retry_s
        s.tick(t_next)
        (_, m), = wire.messages("COMMAND_LONG")
        assert m.param1 == 32
        s.on_bytes(ack(511, 1), t_next + 0.01)
        s.tick(t_next + 0.02)
        t_next = st["LOCAL_POSITION_NED"].t_next
    assert st["LOCAL_POSITION_NED"].state == "refused" and st["LOCAL_POSITION_NED"].attempts == 3
    assert "TEMPORARILY_REJECTED" in st["LOCAL_POSITION_NED"].reason and s.streams_settled
    for k in range(500):  # nothing is requested again
        s.tick(t_next + 0.01 * k)
    assert wire.messages("COMMAND_LONG") == []
    kinds = [e[1] for e in s.drain_events()]
    assert kinds.count("stream_accepted") == 2 and kinds.count("stream_refused") == 2


def test_commands_with_the_same_id_wait_for_each_other():
    s, wire, clock = make_session(stream_rates_hz={})
    s.on_bytes(px4_heartbeat(), 50.0)
    a, b, other = s.command(400, 1), s.command(400, 0), s.command(176, 1, 6)
    assert [m.command for _, m in wire.messages("COMMAND_LONG")] == [400, 176]
    assert b.t_sent is None and not b.done and s.queued == [b]
    clock.t = 50.2
    s.on_bytes(ack(400, 0), 50.2)  # a's ACK: b goes out now
    assert a.result == 0 and b.t_sent == 50.2
    (_, m), = wire.messages("COMMAND_LONG")
    assert (m.command, m.param1, m.confirmation) == (400, 0, 0)
    s.on_bytes(ack(400, 2), 50.25)
    assert b.result == 2 and other.result is None
    # the kill path does not queue: force-disarm replaces a pending arm at once
    arm = s.command(400, 1)
    queued = s.command(400, 1)
    kill = s.command(400, 0, 21196, supersede=True)
    assert [(m.param1, m.param2) for _, m in wire.messages("COMMAND_LONG")] == [(1, 0), (0, 21196)]
    assert "superseded" in arm.failed_reason and "superseded" in queued.failed_reason and arm.done
    assert s.pending == [other, kill] and s.queued == []
    s.on_bytes(ack(400, 0), 50.3)
    assert kill.accepted and arm.result is None


def test_streams_are_requested_again_after_the_autopilot_comes_back():
    s, wire, clock = make_session(stream_rates_hz={"ODOMETRY": 100})
    s.on_bytes(px4_heartbeat(), 50.0)
    s.tick(50.0)
    s.on_bytes(ack(511, 0), 50.01)
    s.tick(50.02)
    assert s.streams["ODOMETRY"].state == "accepted"
    wire.messages()
    s.on_bytes(px4_heartbeat(), 50.9)  # normal 1 Hz heartbeat: nothing happens
    s.tick(51.0)
    assert wire.messages("COMMAND_LONG") == []
    s.on_bytes(px4_heartbeat(), 60.0)  # 9 s silence (reboot): request again
    s.tick(60.0)
    (_, m), = wire.messages("COMMAND_LONG")
    assert (m.command, m.param1, m.confirmation) == (511, 331, 0)
    assert [e[1] for e in s.events][-1] == "relink" and s.streams["ODOMETRY"].state == "requested"


def test_timesync_requests_and_replies():
    s, wire, clock = make_session(stream_rates_hz={}, timesync_hz=10.0)
    s.tick(50.0)
    assert wire.messages("TIMESYNC") == []  # before the target is known: none
    s.on_bytes(px4_heartbeat(), 50.0)
    t = 50.0
    for k in range(10):
        t = 50.0 + 0.1 * k
        s.tick(t)
        (_, req), = wire.messages("TIMESYNC")
        assert req.tc1 == 0 and req.ts1 == round(t * 1e9)
        # the autopilot's clock reads 7.0 s when ours reads 50.0 s; 1 ms each way
        s.on_bytes(px4_frame("TIMESYNC", tc1=round((t + 0.001 - 43.0) * 1e9), ts1=req.ts1), t + 0.002)
    assert s.timesync.converged and s.timesync.offset_s == pytest.approx(-43.0, abs=1e-8)
    assert s.timesync.rtt_s == pytest.approx(0.002, abs=1e-8)
    # PX4's own requests are not answered by default
    s.on_bytes(px4_frame("TIMESYNC", tc1=0, ts1=123), t + 0.01)
    assert wire.messages("TIMESYNC") == [] and s.counters["timesync_requests_received"] == 1
    # ... and are with answer_timesync
    s2, wire2, clock2 = make_session(stream_rates_hz={}, answer_timesync=True)
    s2.on_bytes(px4_heartbeat(), 50.0)
    s2.on_bytes(px4_frame("TIMESYNC", tc1=0, ts1=123), 50.5)
    (_, rep), = wire2.messages("TIMESYNC")
    assert (rep.tc1, rep.ts1) == (50_500_000_000, 123)


def test_on_bytes_handles_any_chunking_and_garbage():
    s, wire, clock = make_session(stream_rates_hz={})
    data = b"\x00garbage" + px4_heartbeat() + px4_frame("EXTENDED_SYS_STATE", vtol_state=0, landed_state=2)
    got = []
    for i in range(0, len(data), 7):
        got += s.on_bytes(data[i:i + 7], 50.0)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "EXTENDED_SYS_STATE"]
    assert s.vehicle.landed_state.state == 2 and s.counters["garbage_bytes"] > 0


def test_send_errors_are_counted_not_raised():
    clock = FakeClock(0.0)

    def broken(_data):
        raise OSError("ENOBUFS")

    s = MavSession(MavCodec(*OURS), broken, clock, VehicleState(clock))
    s.tick(0.0)
    assert s.counters["send_errors"] == 1


def test_default_streams():
    assert DEFAULT_STREAM_RATES_HZ["ODOMETRY"] == 100.0


def test_session_events_for_the_flight_log():
    s, wire, clock = make_session(stream_rates_hz={"HEARTBEAT": 2.0}, command_timeout_s=0.5, command_retries=1,
                                  timesync_hz=10.0)
    s.on_bytes(px4_heartbeat(), 50.0)
    ((t, kind, f),) = s.drain_events()
    assert (t, kind, f) == (50.0, "target_acquired", {"sysid": 1, "compid": 1, "autopilot": 12, "type": 2})
    # SET_MESSAGE_INTERVAL HEARTBEAT: FAILED (PX4's answer) -> the final ACK and the refusal
    s.tick(50.0)
    s.on_bytes(ack(511, 4), 50.004)
    s.tick(50.01)
    (_, k1, res), (_, k2, ref) = [e for e in s.drain_events() if e[1] != "timesync_converged"]
    assert (k1, res["command"], res["command_name"], res["result"], res["result_name"]) == (
        "command_result", 511, "SET_MESSAGE_INTERVAL", 4, "FAILED")
    assert res["latency_s"] == pytest.approx(0.004) and (res["attempts"], res["retries"]) == (1, 0)
    assert (k2, ref["name"], ref["result"], ref["result_name"]) == ("stream_refused", "HEARTBEAT", 4, "FAILED")
    assert "refused: FAILED after 1 request(s)" in ref["reason"]
    # a command answered after one resend: latency from the first send, retries 1
    clock.t = 50.1
    h = s.command(176, 1, 6)
    s.tick(50.6)
    s.on_bytes(ack(176, 0), 50.65)
    (_, kind, f), = s.drain_events()
    assert (kind, f["command_name"], f["result_name"], f["attempts"], f["retries"]) == (
        "command_result", "DO_SET_MODE", "ACCEPTED", 2, 1)
    assert f["latency_s"] == pytest.approx(0.55) == h.latency_s
    # IN_PROGRESS once, then the final ACK
    clock.t = 51.0
    s.command(21)
    s.on_bytes(ack(21, 5, progress=10), 51.01)
    s.on_bytes(ack(21, 5, progress=20), 51.02)
    s.on_bytes(ack(21, 0), 51.03)
    assert [(e[1], e[2].get("progress"), e[2].get("result_name")) for e in s.drain_events()] == [
        ("command_in_progress", 10, None), ("command_result", None, "ACCEPTED")]
    # no ACK at all: failed with the attempts; a superseded command is said too
    clock.t = 52.0
    s.command(400, 1)
    s.tick(52.5)
    s.tick(53.0)
    (_, kind, f), = s.drain_events()
    assert (kind, f["command_name"], f["attempts"]) == ("command_failed", "COMPONENT_ARM_DISARM", 2)
    s.command(400, 1)
    s.command(400, 0, 21196, supersede=True)
    (_, kind, f), = s.drain_events()
    assert (kind, f["command"], f["attempts"]) == ("command_superseded", 400, 1)
    # TIMESYNC converging is an event (once)
    for k in range(8):
        t = 54.0 + 0.1 * k
        s.tick(t)
        for _, req in wire.messages("TIMESYNC"):
            s.on_bytes(px4_frame("TIMESYNC", tc1=round((t + 0.001 - 43.0) * 1e9), ts1=req.ts1), t + 0.002)
    conv = [e for e in s.drain_events() if e[1] == "timesync_converged"]
    assert len(conv) == 1 and conv[0][2]["offset_s"] == pytest.approx(-43.0, abs=1e-6)


def test_undrained_events_are_bounded_and_the_drops_counted():
    s, wire, clock = make_session(stream_rates_hz={}, max_undrained_events=5)
    s.on_bytes(px4_heartbeat(), 50.0)  # target_acquired: event 1
    for k in range(7):  # events 2..8: command results
        s.command(176, 1, k)
        s.on_bytes(ack(176, 0), 50.0)
    got = s.drain_events()
    assert len(got) == 5 and [e[1] for e in got] == ["command_result"] * 5
    assert [int(s.commands[i].params[1]) for i in range(2, 7)] == list(range(2, 7))  # the newest five, in order
    assert s.counters["events"] == 8 and s.counters["events_dropped"] == 3
    assert s.drain_events() == [] and isinstance(got, list)
    assert len(s.events) == 8  # the recent-events ring keeps its own (larger) window
    with pytest.raises(ValueError, match="max_undrained_events"):
        make_session(max_undrained_events=0)


# --------------------------------------------------------------------------- lockstep with sitl_mock

#: our clock runs OFFSET s ahead of PX4 boot time (a companion that booted earlier)
OFFSET = 1000.0


class Bench:
    """SitlMock + Lockstep + MavSession on one simulated clock; records what reaches the mock."""

    def __init__(self, scenario=None, **session_kw):
        self.mock = SitlMock("sih_quadx", scenario)
        self.ls = Lockstep(self.mock)
        self.clock = FakeClock(OFFSET)
        self.t = 0.0
        self.sent: list[tuple[float, bytes]] = []
        self.vehicle = VehicleState(self.clock)
        self.session = MavSession(MavCodec(*OURS), self._send, self.clock, self.vehicle, **session_kw)
        self.at_px4: list[tuple[float, object]] = []  # (PX4 time, message) decoded at the mock's input
        self._probe = MavCodec(7, 7)
        receive = self.mock.receive

        def probe(data, t_s, **kw):
            self.at_px4 += [(t_s, m) for m in self._probe.feed(data, datagram=True)]
            return receive(data, t_s, **kw)

        self.mock.receive = probe

    def _send(self, data: bytes) -> None:
        self.sent.append((self.t, data))
        self.ls.companion_send(data, self.t)

    def step(self, t: float) -> None:
        self.t = t
        self.clock.t = t + OFFSET
        self.ls.run_until(t)
        for t_arrive, data in self.ls.companion_receive(t):
            self.session.on_bytes(data, t_arrive + OFFSET, datagram=True)
        self.session.tick(t + OFFSET)

    def run(self, t_end: float, dt: float = 0.01, until=None) -> None:
        k = int(round(self.t / dt))
        while self.t < t_end - 1e-9:
            k += 1
            self.step(round(k * dt, 9))
            if until is not None and until():
                return

    def sent_messages(self, name: str):
        dec = MavCodec(8, 8)
        return [(t, m) for t, d in self.sent for m in dec.feed(d, datagram=True) if m.get_type() == name]


def test_lockstep_session_with_sitl_mock():
    b = Bench(stream_rates_hz={"ODOMETRY": 100.0, "HEARTBEAT": 2.0, "EXTENDED_SYS_STATE": 5.0})
    s, v = b.session, b.vehicle
    b.run(0.5)
    assert v.target == (1, 1) and v.heartbeat.mode_name == "AUTO.LOITER"
    arm = s.command(400, 1)  # before PX4 reaches STANDBY: rec. §3 TEMPORARILY_REJECTED + a 2-chunk STATUSTEXT
    b.run(6.0)
    b.ls.run_until(b.t)  # deliver what the last tick sent

    # our HEARTBEAT reaches PX4 at >= 1 Hz
    hb_times = [t for t, m in b.at_px4 if m.get_type() == "HEARTBEAT"]
    assert all((m.type, m.autopilot, m.system_status) == (18, 8, 4) for t, m in b.at_px4 if m.get_type() == "HEARTBEAT")
    assert len(hb_times) >= 6 and max(b2 - a for a, b2 in zip(hb_times, hb_times[1:])) <= 1.0 + 1e-6
    assert hb_times[0] <= 0.02

    # SET_MESSAGE_INTERVAL: ODOMETRY 100 Hz accepted, the pose rate becomes ~100 Hz; HEARTBEAT refused, once
    assert s.streams["ODOMETRY"].state == "accepted" and s.streams["EXTENDED_SYS_STATE"].state == "accepted"
    assert s.streams["HEARTBEAT"].state == "refused" and s.streams["HEARTBEAT"].result == 4
    interval_cmds = [(int(m.param1), m.param2) for t, m in b.at_px4 if m.get_type() == "COMMAND_LONG" and m.command == 511]
    assert sorted(interval_cmds) == [(0, 500_000.0), (245, 200_000.0), (331, 10_000.0)]  # each sent once
    rate = v.rate_hz("pose")
    assert rate == pytest.approx(100.0, abs=2.0)
    assert v.pose.source == "ODOMETRY" and v.age("pose") < 0.02
    assert v.landed_state.on_ground and v.age("landed") < 0.25

    # TIMESYNC: offset = PX4 boot time - our clock = -OFFSET, within PX4's 4 ms stamp grid + RTT/2
    ts = s.timesync
    assert ts.converged and 0.0 <= ts.rtt_s < 0.010
    assert abs(ts.offset_s + OFFSET) <= 0.004 + ts.rtt_s / 2.0
    assert ts.local_from_remote(v.pose.t_sample_s) == pytest.approx(v.pose.t_recv, abs=0.02)

    # the early arm: TEMPORARILY_REJECTED; PX4's text, chunked in two, joined
    assert arm.result == 1 and arm.latency_s < 0.05
    texts = [t for t in v.statustexts if t.text.startswith("Arming denied")]
    assert len(texts) == 1
    assert texts[0].raw == "Arming denied: Resolve system health failures first\t" and texts[0].complete
    assert texts[0].text == "Arming denied: Resolve system health failures first" and texts[0].severity == 2

    # counters count: what we sent is what the mock decoded; nothing bad on either side
    c = s.counters
    assert c["frames_sent"] == len(b.sent) == len(b.at_px4)
    assert c["heartbeats_sent"] == len(hb_times)
    assert c["timesync_sent"] == len([1 for _, m in b.at_px4 if m.get_type() == "TIMESYNC"])
    assert c["commands_sent"] == 4 and c["commands_acked"] == 4 and c["commands_refused"] == 2
    assert c["commands_timed_out"] == 0 and c["command_resends"] == 0
    assert c["bad_crc"] == 0 and c["dropped"] == 0 and c["frames_received"] == c["messages_received"] > 1000
    assert c["vehicle_poses"] > 400 and c["vehicle_pose_rejected_nonfinite"] == 0
    assert c["timesync_good"] == c["timesync_replies"] >= c["timesync_sent"] - 1  # the last one may be in flight


def test_lockstep_command_without_ack_is_retried_then_failed(tmp_path):
    """The uplink is cut for the first 5 s: nothing we send reaches PX4, so nothing is acknowledged."""
    scenario = tmp_path / "uplink_cut.yaml"
    scenario.write_text("name: uplink_cut\nevents:\n  - {t_s: 0, kind: link_outage, duration_s: 5, direction: uplink}\n")
    b = Bench(str(scenario), stream_rates_hz={"ODOMETRY": 100.0}, command_timeout_s=0.5, command_retries=3,
              stream_retry_s=1.0)
    s, v = b.session, b.vehicle
    b.run(0.2)
    assert v.target == (1, 1)  # the downlink works
    cmd = s.command(512, 148)  # REQUEST_MESSAGE AUTOPILOT_VERSION
    b.run(4.0)
    assert cmd.done and cmd.result is None and "no COMMAND_ACK after 4 attempts" in cmd.failed_reason
    sent = [(t, m) for t, m in b.sent_messages("COMMAND_LONG") if m.command == 512]
    assert [m.confirmation for _, m in sent] == [0, 1, 2, 3]
    assert [round(t - sent[0][0], 3) for t, _ in sent] == [0.0, 0.5, 1.0, 1.5]
    assert s.streams["ODOMETRY"].state in ("requested", "retry") and s.streams["ODOMETRY"].attempts >= 2
    first = [m for _, m in b.sent_messages("COMMAND_LONG") if m.command == 511][:4]
    assert [m.confirmation for m in first] == [0, 1, 2, 3]
    timed_out = s.counters["commands_timed_out"]
    assert timed_out >= 2 and s.counters["commands_acked"] == 0
    assert any(e[1] == "stream_no_ack" for e in s.events) and any(e[1] == "command_failed" for e in s.events)
    assert not s.timesync.converged  # no replies either
    # the uplink returns at 5 s: the stream request is issued again and accepted
    b.run(8.0)
    assert s.streams["ODOMETRY"].state == "accepted"
    assert v.rate_hz("pose") == pytest.approx(100.0, abs=2.0)
    assert s.timesync.converged
