"""nrd serve's start rules (nrd.service.supervisor.Service), on a stand-in vehicle state: every refusal names its
reason and the fix; an accepted start is queued; only an RC edge (never a level) starts from the switch."""

from __future__ import annotations

import math
from types import SimpleNamespace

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
        self.rc_channels = ((1500, 1500, 1000, 1500, ch5_us, 1500, 1500, 1500), self.clock.now())
        self.t_rc = self.clock.now()


class Session:
    def tick(self, t):
        pass

    def drain_events(self):
        return []


@pytest.fixture
def service(tmp_path):
    clock = Clock()
    svc = Service(load_app_config(), clock, Session(), State(clock), run_root=tmp_path / "runs",
                  connect_label="udpin:127.0.0.1:14540", vehicle_name="test",
                  notifier=SystemdNotifier(None, env={}), journal=JournalWriter(enabled=False),
                  log=ServiceLog(tmp_path / "runs" / "service" / "events.jsonl"))
    yield svc
    svc.log.close()


def _tick(svc, seconds: float, dt: float = 0.05):
    for _ in range(int(round(seconds / dt))):
        svc.clock.t += dt
        if svc.state.target is not None:
            svc.state.t_hb = svc.clock.t
        if svc.state.rc_channels is not None:
            svc.state.t_rc = svc.clock.t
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
