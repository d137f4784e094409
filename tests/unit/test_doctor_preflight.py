"""nrd doctor's preflight (nrd.doctor.probe.preflight_doctor) in lockstep with sitl_mock, and nrd serve's start
rule on the parameters it caches (nrd.service.supervisor.Service._start_problem).  Read-only: no COMMAND_LONG
but SET_MESSAGE_INTERVAL leaves nrd."""

from __future__ import annotations

import asyncio

import pytest

from nrd.app.config import load_app_config
from nrd.app.runner import _session, _vehicle_state
from nrd.core.clock import SimClock
from nrd.doctor.checks import FAIL, PARAMS, SIH_PARAMS
from nrd.doctor.probe import ParamReader, preflight_doctor, preflight_problem, refusal
from nrd.link.codec import MavCodec


def _lockstep(cfg, scenario):
    from sitl_mock.lockstep import Lockstep
    from sitl_mock.sim import SitlMock

    mock = SitlMock(cfg.sim.vehicle, scenario, physics_rate_hz=cfg.sim.physics_rate_hz)
    bench = Lockstep(mock)
    clock = SimClock(0.0)
    state = _vehicle_state(cfg, clock)
    sent = []
    decoder = MavCodec(255, 0)

    def send(data):
        sent.extend(decoder.feed(data))
        bench.companion_send(data, clock.now())

    session = _session(cfg, clock, state, send)

    def world(t):
        bench.run_until(t)
        for t_arrive, data in bench.companion_receive(t):
            session.on_bytes(data, t_arrive)

    clock.world = world
    return mock, clock, state, session, sent


@pytest.mark.parametrize("scenario,failed", [(None, []), ("doctor_offboard_loss_none",
                                                          ["offboard-loss-timeout", "offboard-loss-action"]),
                                             ("doctor_tiny_rate_limit", ["rate-limits"]),
                                             ("doctor_bad_hover", ["hover-throttle"]),
                                             ("doctor_battery_low", ["battery"])])
def test_preflight_doctor_in_lockstep(scenario, failed):
    cfg = load_app_config(None)
    mock, clock, state, session, sent = _lockstep(cfg, scenario)
    results = asyncio.run(preflight_doctor(cfg, session, state, clock))
    assert [r.name for r in results if r.level == FAIL] == failed
    # every parameter read (PARAM_REQUEST_READ by name); SIH's (and SYS_*) are not sitl_mock's: PARAM_ERROR
    assert all(n in state.params for n in PARAMS if n not in SIH_PARAMS)
    assert clock.now() < 3.0  # it stops once answered
    kinds = {m.get_type() for m in sent}
    assert kinds <= {"HEARTBEAT", "TIMESYNC", "COMMAND_LONG", "PARAM_REQUEST_READ"}
    assert {m.command for m in sent if m.get_type() == "COMMAND_LONG"} == {511}  # SET_MESSAGE_INTERVAL only
    assert not mock.armed
    assert (refusal(results) is None) == (not failed)


def test_preflight_doctor_without_a_link_returns_nothing():
    cfg = load_app_config(None)
    clock = SimClock(0.0, world=lambda t: None)
    state = _vehicle_state(cfg, clock)
    session = _session(cfg, clock, state, lambda data: None)
    assert asyncio.run(preflight_doctor(cfg, session, state, clock, link_wait_s=1.0)) == []
    assert clock.now() == pytest.approx(1.0)


def test_param_reader_reasks_every_half_second_and_gives_up():
    class S:
        target = (1, 1)
        params: dict = {}

    class Sess:
        def __init__(self):
            self.asked = []

        def send(self, name, **f):
            self.asked.append(f["param_id"].decode())

    st, sess = S(), Sess()
    r = ParamReader(("COM_OF_LOSS_T", "RC_MAP_OFFB_SW"), give_up_s=2.0)
    for k in range(60):  # 3 s at 20 Hz
        r.tick(k * 0.05, sess, st)
        if k == 10:
            st.params = {"COM_OF_LOSS_T": 1.0}
    assert sess.asked.count("COM_OF_LOSS_T") == 2  # t = 0, 0.5; answered at 0.5
    assert sess.asked.count("RC_MAP_OFFB_SW") == 5  # 0, 0.5, 1.0, 1.5, 2.0; then given up
    assert r.values(st.params) == {"COM_OF_LOSS_T": 1.0, "RC_MAP_OFFB_SW": None}


# --- nrd serve ---------------------------------------------------------------------------------------------------


def test_service_refuses_a_start_on_a_fail_level_parameter(tmp_path):
    from tests.unit.test_service_refusals import Clock, Session, State, _tick
    from nrd.service.journal import JournalWriter
    from nrd.service.protocol import Request
    from nrd.service.sdnotify import SystemdNotifier
    from nrd.service.supervisor import Service, ServiceLog

    class ParamSession(Session):
        def __init__(self):
            self.asked = []

        def send(self, name, **f):
            self.asked.append(f["param_id"].decode())

    clock = Clock()
    state = State(clock)
    state.params = {}
    session = ParamSession()
    svc = Service(load_app_config(), clock, session, state, run_root=tmp_path / "runs",
                  connect_label="udpin:127.0.0.1:14540", vehicle_name="test",
                  notifier=SystemdNotifier(None, env={}), journal=JournalWriter(enabled=False),
                  log=ServiceLog(tmp_path / "runs" / "service" / "events.jsonl"))
    try:
        state.link_up()
        _tick(svc, 0.1)
        assert set(session.asked) == set(PARAMS)  # the idle loop asks for what the doctor reads
        state.params = {"COM_OBL_RC_ACT": 5}  # Hold: keeps flying with nobody in control
        a = svc.handle(Request("start", traj="hover"))
        assert not a["ok"] and a["error"].startswith("nrd doctor: offboard-loss-action: COM_OBL_RC_ACT is 5 (Hold)")
        assert "fix: set COM_OBL_RC_ACT 4 (Land)" in a["error"]
        state.params = {"COM_OBL_RC_ACT": 4}
        assert svc.handle(Request("start", traj="hover"))["ok"]
        assert preflight_problem(svc.cfg, state, clock.now()) is None
    finally:
        svc.log.close()
