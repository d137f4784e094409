"""nrd serve's start rules (nrd.service.supervisor.Service), on a stand-in vehicle state: every refusal names its
reason and the fix; an accepted start is queued; only an RC edge (never a level) starts from the switch."""

from __future__ import annotations

import math
from collections import deque
from types import SimpleNamespace

import dataclasses

import pytest

from nrd.app.config import load_app_config
from nrd.service.journal import JournalWriter
from nrd.service.protocol import Request
from nrd.service.sdnotify import SystemdNotifier
from nrd.service.supervisor import Service, ServiceLog


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t


class State:
    """The parts of nrd.telemetry.state.VehicleState the service reads."""

    pose_source = "px4"
    pose = None
    battery = None
    foreign = None

    def __init__(self, clock) -> None:
        self.clock = clock
        self.target = None
        self.heartbeat = None
        self.landed_state = None
        self.rc_channels = None
        self.rc_recent = deque(maxlen=64)
        self.rc_received = 0
        self.ch5 = None
        self.t_rc = -math.inf
        self.t_hb = -math.inf

    @property
    def mode_name(self):
        return self.heartbeat.mode_name if self.heartbeat is not None else None

    def age(self, name, t=None):
        t = self.clock.now() if t is None else t
        return t - {"heartbeat": self.t_hb, "rc": self.t_rc}.get(name, -math.inf)

    def rate_hz(self, name="pose", t=None):
        return 0.0

    def drain_statustexts(self, t=None):
        return []

    def link_up(self, *, armed=False, landed="ON_GROUND", mode="AUTO.LOITER"):
        self.target = (1, 1)
        self.t_hb = self.clock.now()
        self.heartbeat = SimpleNamespace(armed=armed, mode_name=mode)
        self.landed_state = SimpleNamespace(name=landed, on_ground=landed == "ON_GROUND")

    def rc(self, ch5_us: int):
        """The autopilot's RC stream reads ``ch5_us`` on the switch channel from the next tick on (one a tick)."""
        self.ch5 = ch5_us

    def boot_ms(self) -> int:
        return int(round((self.clock.now() - 40.0) * 1000))  # the autopilot booted 40 s into our clock

    def reading(self, ch5_us: int, t_recv: float, time_boot_ms: int) -> None:
        """One RC_CHANNELS as VehicleState keeps it (rc_channels, rc_recent, rc_received)."""
        self.rc_channels = ((1500, 1500, 1000, 1500, ch5_us, 1500, 1500, 1500), t_recv)
        self.rc_recent.append((time_boot_ms, self.rc_channels))
        self.rc_received += 1
        self.t_rc = t_recv


class Session:
    def tick(self, t):
        pass

    def drain_events(self):
        return []


def _make_service(tmp_path, *, label="udpin:127.0.0.1:14540", cfg=None, unsigned_udp=True):
    """A service on a stand-in state; ``unsigned_udp``: the config allows RC starts over unsigned UDP (#25 row 8)."""
    cfg = cfg if cfg is not None else load_app_config()
    if unsigned_udp is not None:
        cfg = dataclasses.replace(cfg, service=dataclasses.replace(cfg.service, rc_start_unsigned_udp=unsigned_udp))
    clock = Clock()
    return Service(cfg, clock, Session(), State(clock), run_root=tmp_path / "runs", connect_label=label,
                   vehicle_name="test", notifier=SystemdNotifier(None, env={}), journal=JournalWriter(enabled=False),
                   log=ServiceLog(tmp_path / "runs" / "service" / "events.jsonl"))


@pytest.fixture
def service(tmp_path):
    svc = _make_service(tmp_path)
    yield svc
    svc.log.close()


def _tick(svc, seconds: float, dt: float = 0.05):
    for _ in range(int(round(seconds / dt))):
        svc.clock.t += dt
        if svc.state.target is not None:
            svc.state.t_hb = svc.clock.t
        if svc.state.ch5 is not None:  # the autopilot's RC stream: one reading a tick (20 Hz), stamped by its clock
            svc.state.reading(svc.state.ch5, svc.clock.t, svc.state.boot_ms())
        svc._idle_tick(svc.clock.t)


def test_no_link_is_refused_naming_the_link(service):
    a = service.handle(Request("start"))
    assert not a["ok"] and "no autopilot HEARTBEAT yet on udpin:127.0.0.1:14540" in a["error"]


def test_accepted_then_a_second_start_is_refused_with_the_first_named(service):
    service.state.link_up()
    _tick(service, 0.1)
    a = service.handle(Request("start", traj="hover", duration_s=3.0))
    assert a["ok"] and a["started"]["traj"] == "hover" and a["started"]["source"] == "ctl"
    b = service.handle(Request("start", traj="circle_horizontal"))
    assert not b["ok"] and "a mission is in progress (hover with nr" in b["error"] and "nrd ctl abort" in b["error"]
    # an abort before it began: nothing was sent
    c = service.handle(Request("abort"))
    assert c["ok"] and "nothing was sent" in c["aborted"]
    assert not service.handle(Request("abort"))["ok"]


def test_a_vehicle_flying_at_service_start_is_refused_until_it_landed_and_disarmed(service):
    service.state.link_up(armed=True, landed="IN_AIR", mode="AUTO.LOITER")
    _tick(service, 0.1)
    assert service.refusing and "when this service started" in service.refusing
    a = service.handle(Request("start"))
    assert not a["ok"] and "will not command it" in a["error"]
    assert "REFUSING" not in str(service.status()) and service.status()["service"]["refusing"] == service.refusing
    service.state.link_up(armed=False, landed="ON_GROUND")
    _tick(service, 0.1)
    assert service.refusing is None and service.handle(Request("start", traj="hover"))["ok"]


def test_a_ctl_start_with_the_rc_switch_off_is_refused(service):
    service.state.link_up()
    service.state.rc(1000)
    _tick(service, 0.5)
    a = service.handle(Request("start"))
    assert not a["ok"] and "offboard switch (channel 5) reads 1000 us, off" in a["error"]


def test_the_switch_on_at_boot_starts_nothing_its_rising_edge_starts_the_configured_mission(service):
    service.state.link_up()
    service.state.rc(2000)
    _tick(service, 2.0)
    assert service._pending is None  # a level
    service.state.rc(1000)
    _tick(service, 0.5)
    service.state.rc(2000)
    _tick(service, 0.1)
    assert service._pending is None  # not debounced yet (0.2 s)
    _tick(service, 0.3)
    order = service._pending
    assert order is not None and order.source == "rc" and order.traj.name.startswith("lemniscate")


def test_disk_space_below_the_minimum_is_refused(service, monkeypatch):
    import dataclasses

    service.settings = dataclasses.replace(service.settings, min_free_mb=1e7)
    service.state.link_up()
    _tick(service, 0.1)
    a = service.handle(Request("start"))
    assert not a["ok"] and "min_free_mb" in a["error"]


@pytest.mark.parametrize("req, words", [
    (Request("start", traj="nope"), "unknown trajectory 'nope'"),
    (Request("start", controller="nope"), "nope"),
])
def test_bad_mission_arguments_are_refused_not_raised(service, req, words):
    service.state.link_up()
    _tick(service, 0.1)
    a = service.handle(req)
    assert not a["ok"] and words in a["error"]


def test_status_before_the_link_is_complete_and_json_clean(service):
    import json

    from nrd.service.protocol import encode

    s = service.handle(Request("status"))
    assert s["ok"] and s["link"]["up"] is False and s["mission"] is None and s["vehicle"]["armed"] is None
    json.loads(encode(s))
    from nrd.service.cli import format_status

    assert "link: DOWN" in format_status(s)


# --- #25 row 8: the RC switch over an unsigned UDP link, forged RC_CHANNELS ------------------------------------


def _edge(svc):
    """The switch on at boot, then off 0.5 s, then on 0.5 s: a real rising edge of the autopilot's own stream."""
    svc.state.link_up()
    svc.state.rc(2000)
    _tick(svc, 1.0)
    svc.state.rc(1000)
    _tick(svc, 0.5)
    svc.state.rc(2000)
    _tick(svc, 0.5)


def test_rc_starts_over_unsigned_udp_are_refused_at_start_up_and_status_says_why(tmp_path):
    svc = _make_service(tmp_path, unsigned_udp=None)  # the shipped default: not allowed
    try:
        why = svc.status()["service"]["rc_start_refused"]
        assert "unsigned UDP" in why and "service.rc_start_unsigned_udp: true" in why and "signing" in why
        _edge(svc)
        assert svc._pending is None  # the edge was seen and refused
        events = (tmp_path / "runs" / "service" / "events.jsonl").read_text()
        assert '"start_refused"' in events and "unsigned UDP" in events
        assert svc.handle(Request("start"))["ok"]  # nrd ctl start is the operator's own: still allowed
    finally:
        svc.log.close()


@pytest.mark.parametrize("label", ["/dev/ttyAMA0:921600", "pty"])
def test_serial_links_keep_rc_starts(tmp_path, label):
    svc = _make_service(tmp_path, label=label, unsigned_udp=None)
    try:
        assert svc.status()["service"]["rc_start_refused"] is None
        _edge(svc)
        assert svc._pending is not None and svc._pending.source == "rc"
    finally:
        svc.log.close()


def test_a_signed_udp_link_keeps_rc_starts(tmp_path):
    key = tmp_path / "key"
    key.write_text("ab" * 32 + "\n")
    key.chmod(0o600)
    cfg = load_app_config()
    cfg = dataclasses.replace(cfg, link=dataclasses.replace(cfg.link, signing_key_file=str(key)))
    svc = _make_service(tmp_path, cfg=cfg, unsigned_udp=None)
    try:
        assert svc.status()["service"]["rc_start_refused"] is None
        _edge(svc)
        assert svc._pending is not None
    finally:
        svc.log.close()


def _forged_tick(svc, forged):
    """One 50 ms idle period: the autopilot's reading (on) at its start, then the forged 'off' readings at
    (offset s, time_boot_ms; None: the real clock's stamp at that time), then the service's tick."""
    st = svc.state
    t0 = svc.clock.t
    st.reading(st.ch5, t0, st.boot_ms())
    for dt, boot in forged:
        st.reading(1000, t0 + dt, boot if boot is not None else st.boot_ms() + int(round(dt * 1000)))
    svc.clock.t = t0 + 0.05
    st.t_hb = svc.clock.t
    svc._idle_tick(svc.clock.t)


def test_a_forged_burst_of_switch_off_then_the_real_on_is_no_edge(service):
    """The attack of #25 row 8 on the state the service reads: 1 s of RC_CHANNELS 'off' at 1 kHz (stamped with a
    clock of their own), then only the autopilot's real 'on' stream.  Before: the service saw off, then on: a
    start.  Now the forged readings break the stream's order, rate and clock: the switch is unknown, no edge."""
    service.state.link_up()
    service.state.rc(2000)
    _tick(service, 1.0)
    for k in range(20):  # 1 s: every 50 ms the real reading, then 40 forged ones, the last read by the tick
        _forged_tick(service, [(0.010 + 0.001 * i, 900_000 + k * 50 + i) for i in range(40)])
    _tick(service, 1.0)  # the real stream only: on
    assert service._pending is None and service.missions == 0
    events = (service.log.path).read_text()
    assert '"rc_inconsistent"' in events


def test_forged_readings_with_plausible_stamps_still_make_no_edge(service):
    """A forger copying the autopilot's clock (its stamps between the real ones, 'off'): never a debounced off."""
    service.state.link_up()
    service.state.rc(2000)
    _tick(service, 1.0)
    for _ in range(20):
        _forged_tick(service, [(0.025, None)])
    _tick(service, 1.0)
    assert service._pending is None


def test_a_log_root_that_cannot_be_written_at_start_fails_the_start_not_the_service(service, monkeypatch):
    """#25 row 9: the run directory cannot be made (a full or read-only log disk): the start fails with the
    reason, nothing is sent, the service goes on."""
    import asyncio

    from nrd.records import flightlog
    from nrd.service.supervisor import MissionOrder

    def full(*a, **k):
        raise flightlog.FlightLogError("cannot create the run directory runs/x: No space left on device")

    monkeypatch.setattr(flightlog, "make_run_dir", full)
    order = MissionOrder("ctl", SimpleNamespace(name="hover"), SimpleNamespace(name="nr"), None, (), 0.0)
    asyncio.run(service._fly(order))
    assert service.order is None and service.daemon is None and "No space left" in service.last_error
    assert '"start_failed"' in service.log.path.read_text()


def test_a_forged_landed_and_disarmed_pair_does_not_clear_the_refusal(service):
    """#25: the restart-mid-air refusal clears only on PX4's held word (nrd.telemetry.evidence), not on one forged
    HEARTBEAT "disarmed" + EXTENDED_SYS_STATE "on ground" between the real autopilot's reports."""
    from nrd.telemetry.evidence import HeldValue

    st = service.state
    st.armed_evidence, st.landed_evidence = HeldValue(1.0), HeldValue(0.2)
    st.link_up(armed=True, landed="IN_AIR", mode="AUTO.RTL")

    n = [0]

    def real(seconds, armed, on_ground):
        for _ in range(int(round(seconds / 0.2))):  # EXTENDED_SYS_STATE at 5 Hz, HEARTBEAT at 1 Hz
            _tick(service, 0.2)
            t = service.clock.t
            st.landed_evidence.observe(t, on_ground)
            n[0] += 1
            if n[0] % 5 == 0:
                st.armed_evidence.observe(t, armed)
            st.link_up(armed=armed, landed="ON_GROUND" if on_ground else "IN_AIR", mode="AUTO.RTL")

    real(3.0, True, False)
    assert service.refusing
    t = service.clock.t + 0.01  # the forged pair, between two real reports
    st.armed_evidence.observe(t, False)
    st.landed_evidence.observe(t, True)
    st.link_up(armed=False, landed="ON_GROUND")
    _tick(service, 0.05)
    assert service.refusing, "one forged pair cleared the refusal"
    real(1.0, True, False)  # the real autopilot: still flying
    assert service.refusing and not service.handle(Request("start"))["ok"]
    real(3.0, False, True)  # it lands and disarms: held after 1-2 s, the refusal clears
    assert service.refusing is None and service.handle(Request("start", traj="hover"))["ok"]
