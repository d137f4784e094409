"""The imperative shell: wire a daemon to a link and a clock, for ``nrd fly`` and ``nrd sim``.

* :func:`run_sim` -- lockstep: sitl_mock in-process on a :class:`nrd.core.clock.SimClock`,
  joined by an in-memory link carrying the real MAVLink bytes through the
  scenario's impairments.  Faster than real time.
* :func:`run_fly` -- real time on a :class:`nrd.core.clock.WallClock` over a real
  transport (UDP or serial, pymavlink-style connection string).  With no
  connection string it starts the built-in sitl_mock as a separate process on
  127.0.0.1 (an ephemeral port) and flies against it, like PX4 SITL.

Both run the same :class:`nrd.daemon.Daemon`, write the flight log and
``summary.json``, and return the summary.  Logs are closed (flushed) on every
exit path; the embedded mock is stopped.  The link, the vehicle state, the flight log and the embedded mock
are opened by :mod:`nrd.app.wiring`, as for ``nrd serve`` and ``nrd doctor``.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import dataclasses
import os
import signal
import time
from typing import Optional, Sequence

from nrd.core.clock import SimClock, WallClock
from nrd.controllers.registry import make_controller
from nrd.app.signals import SignalEscalation
from nrd.app.wiring import (COMPANION_IDS, MOCK_LOG_FILE, TRUTH_LOG_FILE, EmbeddedMock, check_embedded_mock_inputs,
                            embedded_mock, keep_signing, load_signing, make_session, mocap_address, open_link,
                            open_log, save_signing, vehicle_state)
from nrd.app.wiring import _preexec, mock_exit_text  # noqa: F401  (tests import them from here: the old names)
from nrd.daemon import Daemon
from nrd.link.codec import signing_timestamp_from_unix
from nrd.flight.preflight import preflight
from nrd.app.mocap import build_mocap
from nrd.pose.mocap import PoseSourceError
from nrd.records.truth import TruthTracker, read_truth_log

__all__ = ["run_sim", "run_fly", "open_link", "EmbeddedMock", "COMPANION_IDS", "doctor_preflight"]

#: the old names of make_session and vehicle_state (nrd.app.wiring since issue #28), for the tests that import them
_session, _vehicle_state = make_session, vehicle_state


def _daemon_event(holder: dict, t: float, kind: str, **fields) -> None:
    """An event of the mocap source or its health into events.jsonl once the daemon exists."""
    d = holder.get("daemon")
    if d is not None:
        d._event(t, kind, **fields)


@contextlib.asynccontextmanager
async def _pose_sources(state):
    """Start every attached pose source (PX4's: nothing to do), stop them on the way out."""
    started = []
    try:
        for source in state.sources.values():
            await source.start()
            started.append(source)
        yield
    finally:
        for source in reversed(started):
            await source.stop()


async def _run_daemon(daemon, state) -> dict:
    async with _pose_sources(state):
        return await daemon.run()


def run_sim(cfg, traj, controller: str = "nr", *, vehicle: Optional[str] = None, scenario: Optional[str] = None,
            duration_s: Optional[float] = None, seed: Optional[int] = None, run_root=None, on_progress=None,
            viewer=None, signals: Sequence[tuple[float, str]] = ()) -> dict:
    """Fly one mission in lockstep with sitl_mock; the summary dict (``viewer``: a live view, closed at the end).

    ``signals``: (sim time s, 'SIGINT' | 'SIGTERM' | 'SIGUSR1') delivered through the same escalation as
    real signals (:class:`nrd.app.signals.SignalEscalation`), for testing the operator's paths in lockstep.
    """
    warnings = preflight(cfg, traj, duration_s or cfg.mission.default_duration_s)
    if isinstance(controller, str):  # a name (a refusal, ConfigError, before any file or process exists) or a Controller
        controller = make_controller(controller, cfg)
    from sitl_mock.lockstep import Lockstep
    from sitl_mock.sim import SitlMock

    key, _store = load_signing(cfg.link)
    mock = SitlMock(vehicle or cfg.sim.vehicle, scenario if scenario is not None else cfg.sim.scenario, seed=seed,
                    physics_rate_hz=cfg.sim.physics_rate_hz, signing_key=key,
                    signing_timestamp=signing_timestamp_from_unix(time.time()) if key is not None else 0)
    if cfg.pose.mocap:
        mock.set_up_for_vision()  # a lab's PX4 fuses the relayed motion capture
    bench = Lockstep(mock)
    clock = SimClock(0.0)
    state = vehicle_state(cfg, clock)
    session = make_session(cfg, clock, state, lambda data: bench.companion_send(data, clock.now()))

    holder = {}
    pending = sorted((float(ts), name) for ts, name in signals)
    truth = TruthTracker()
    parts, model, frames = None, None, []
    if cfg.pose.mocap:  # sitl_mock's mocap model, its frames handed over at their send times (nrd.pose.lockstep_mocap)
        import numpy as np

        from sitl_mock.mocap import MocapModel, stream_frame

        parts = build_mocap(cfg, clock, state, session, lambda t, kind, **f: _daemon_event(holder, t, kind, **f),
                            lockstep=True)
        sc = mock.scenario
        proto = cfg.pose.source if cfg.pose.source != "vicon" else "qtm"
        model = MocapModel(sc.mocap, np.random.default_rng(sc.seed + 15485863), stream_frame(sc.mocap, proto),
                           sc.events)

    def world(t: float) -> None:
        while pending and pending[0][0] <= t and "signals" in holder:
            holder["signals"](pending.pop(0)[1])
        bench.run_until(t)
        t_truth = mock.t_s / bench.rate  # on nrd's clock (the autopilot's may run at Scenario.clock_rate of it)
        truth.add_truth(t_truth, mock.state.pos_ned_m)
        got = bench.companion_receive(t)
        for t_arrive, data in got:
            session.on_bytes(data, t_arrive)
        fresh = False
        if model is not None:
            frames.extend(model.step(t_truth, mock.state.pos_ned_m, mock.state.quat_wxyz))  # mocap: nrd's clock
            while frames and frames[0].t_send_s <= t:
                f = frames.pop(0)
                fresh |= parts.source.on_frame(f, f.t_send_s)
        if (got or fresh) and "daemon" in holder:
            holder["daemon"].notify_received()

    clock.world = world
    log = open_log(traj.name, controller.name, run_root, clock)
    summary = None
    try:
        daemon = Daemon(cfg, traj, controller, clock, session, state, cfg.make_guard(), log, duration_s=duration_s,
                        on_progress=on_progress, viewer=viewer)
        holder["daemon"] = daemon
        holder["signals"] = SignalEscalation(daemon)
        daemon.truth_probe = truth.probe
        if parts is not None:
            daemon.mocap_source, daemon.vision_relay = parts.source, parts.relay
        daemon.summary_extra = {"vehicle": mock.nominal_model.name, "scenario": mock.scenario.name, "mode": "sim",
                                "warnings": warnings}
        summary = asyncio.run(_run_daemon(daemon, state))
        summary.update(truth.summary())
        if parts is not None:
            summary["px4_vision"] = dict(getattr(mock, "vision_stats", {}) or {})
        log.write_summary(summary)
    finally:
        save_signing(session.codec)
        log.close()
        if viewer is not None:
            viewer.close()
    return summary


async def _fly(cfg, traj, controller, connect, duration_s, run_root, vehicle, scenario, on_progress, viewer=None):
    warnings = preflight(cfg, traj, duration_s or cfg.mission.default_duration_s)
    if isinstance(controller, str):  # a name (a refusal, ConfigError, before any file or process exists) or a Controller
        controller = make_controller(controller, cfg)
    if connect is None and cfg.pose.source == "vicon" and cfg.pose.address is None:
        raise PoseSourceError("pose.source vicon: the embedded sitl_mock streams NatNet and QTM only (the Vicon "
                              "DataStream protocol is closed); give --pose vicon:HOST for a real Vicon system")
    if connect is None:  # the embedded mock's own inputs, checked here: a clear error now, not a mock that dies
        check_embedded_mock_inputs(cfg, vehicle, scenario)
    from nrd.app.runtime import DaemonLock
    from nrd.link.transport import make_transport

    # one daemon per link (nrd.app.runtime): a second one on the same port or serial device stops here
    link_lock = DaemonLock(connect) if connect is not None else DaemonLock(
        "embedded sitl_mock", key=f"embedded-{os.getpid()}-{next(_EMBEDDED_RUNS)}")
    link_lock.acquire()
    try:
        return await _fly_locked(cfg, traj, controller, connect, duration_s, run_root, vehicle, scenario,
                                 on_progress, viewer, warnings, link_lock)
    finally:
        link_lock.release()


async def _fly_locked(cfg, traj, controller, connect, duration_s, run_root, vehicle, scenario, on_progress, viewer,
                      warnings, link_lock):
    from nrd.link.transport import make_transport

    clock = WallClock()
    state = vehicle_state(cfg, clock)
    holder = {}

    def on_received() -> None:
        if "daemon" in holder:
            holder["daemon"].notify_received()

    def on_transport_event(ev) -> None:  # opened, peer, lost, reopened, ...: into events.jsonl once the log is open
        if "daemon" in holder:
            holder["daemon"].log.event(ev.t, "transport", event=ev.kind, detail=ev.detail, attempt=ev.attempt)

    transport, session = open_link(cfg, clock, state, connect, on_received=on_received, on_event=on_transport_event)
    await transport.open()
    log = open_log(traj.name, controller.name, run_root, clock, background=True)
    mock = None
    if connect is None:  # the embedded mock (and the motion-capture system too, when the config flies on one)
        mock = embedded_mock(cfg, transport.local_address[1], (duration_s or cfg.mission.default_duration_s) + 180.0,
                             log.run_dir / MOCK_LOG_FILE, vehicle=vehicle, scenario=scenario,
                             truth_log=log.run_dir / TRUTH_LOG_FILE)
    summary = None
    loop = asyncio.get_running_loop()
    daemon = Daemon(cfg, traj, controller, clock, session, state, cfg.make_guard(), log, duration_s=duration_s,
                    on_progress=on_progress, viewer=viewer)
    holder["daemon"] = daemon
    truth = TruthTracker()
    daemon.truth_probe = truth.probe
    parts = None
    daemon.summary_extra = {
        "vehicle": (vehicle or cfg.sim.vehicle) if connect is None else cfg.vehicle.name, "mode": "fly",
        "warnings": warnings,
        "connect": connect or f"embedded sitl_mock -> udpin:127.0.0.1:{transport.local_address[1]}"}
    escalate = SignalEscalation(daemon)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
        loop.add_signal_handler(sig, escalate, sig.name)
    watch = asyncio.create_task(mock.watch(daemon)) if mock is not None else None
    keeper = asyncio.create_task(keep_signing(session.codec)) if getattr(session.codec, "timestamp_store", None) \
        else None
    try:
        if cfg.pose.mocap:
            address = await mocap_address(cfg, mock)
            parts = build_mocap(cfg, clock, state, session, lambda t, kind, **f: _daemon_event(holder, t, kind, **f),
                                address=address)
            daemon.mocap_source, daemon.vision_relay = parts.source, parts.relay
            await parts.source.start()  # a PoseSourceError (bad address, unknown body, no frames): exit 2
        link_lock.publish(str(log.run_dir))  # the signal handlers are in: nrd kill may find this daemon now
        await doctor_preflight(cfg, session, state, clock, daemon)  # a FAIL: the mission ends before it starts
        summary = await _run_daemon(daemon, state)
        summary["transport"] = dataclasses.asdict(transport.counters)
        note = _explain_refusal(summary, cfg, state, session, transport)
        if note is not None:
            daemon._event(clock.now(), "link_diagnosis", detail=note)
        if mock is not None:  # the mock writes its truth when it stops
            mock.stop()
            summary.update(read_truth_log(log.run_dir / TRUTH_LOG_FILE, truth).summary())
        if mock is not None and mock.failure is not None:
            summary["abort_reason"] = summary.get("abort_reason") or mock.failure
            summary["embedded_mock"] = mock.failure
        log.write_summary(summary)
    finally:
        if parts is not None:
            await parts.source.stop()
        if watch is not None:
            watch.cancel()
        if keeper is not None:
            keeper.cancel()
        save_signing(session.codec)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
            loop.remove_signal_handler(sig)
        log.close()
        if viewer is not None:
            viewer.close()
        transport.close()
        if mock is not None:
            mock.stop()
    return summary


async def doctor_preflight(cfg, session, state, clock, daemon) -> None:
    """nrd doctor's parameter checks before the mission (:func:`nrd.doctor.probe.preflight_doctor`: it ticks the
    session, nothing is armed or commanded): each result in events.jsonl (``doctor``) and in the summary
    (``doctor``); a FAIL refuses the mission before anything is sent to fly (``summary['refused']``, exit 2),
    as the mocap preflight's refusals do."""
    from nrd.doctor.probe import preflight_doctor, refusal
    from nrd.flight.mission import Phase

    results = await preflight_doctor(cfg, session, state, clock)
    t = clock.now()
    for r in results:
        daemon._event(t, "doctor", name=r.name, level=r.level, detail=r.detail, fix=r.fix)
    daemon.summary_extra["doctor"] = [dataclasses.asdict(r) for r in results]
    why = refusal(results)
    if why is not None:
        mission = daemon.mission
        mission.refused = why
        mission._fail(t, f"preflight: {why}", "exit")
        mission._go(t, Phase.DONE)


def _explain_refusal(summary: dict, cfg, state, session, transport) -> Optional[str]:
    """A refusal before take-off (no HEARTBEAT, a preflight refusal) names who was heard on the link (issue #25
    rows 11, 12: :func:`nrd.telemetry.foreign.link_refusal_note`): appended to ``abort_reason``, and kept in the
    summary as ``link_diagnosis``."""
    from nrd.telemetry.foreign import link_refusal_note

    reason = summary.get("abort_reason") or ""
    if summary.get("outcome") == "completed" or not reason.startswith(("no autopilot HEARTBEAT", "preflight:")):
        return None
    roster = getattr(session, "autopilot_roster", None)
    codec = session.codec
    pin = getattr(transport, "pin", None)
    peer = transport.peer if pin is not None and pin.pinned else None
    note = link_refusal_note(state.target, peer, roster.heartbeats if roster is not None else {},
                             getattr(codec, "unsigned_by_system", {}), getattr(codec, "bad_signature_by_system", {}),
                             cfg.link.target_system)
    if note is not None:
        summary["abort_reason"] = f"{reason}; {note}"
        summary["link_diagnosis"] = note
    return note


def run_fly(cfg, traj, controller: str = "nr", *, connect: Optional[str] = None, duration_s: Optional[float] = None,
            run_root=None, vehicle: Optional[str] = None, scenario: Optional[str] = None, on_progress=None,
            viewer=None) -> dict:
    """Fly one mission in real time (``connect`` None: the config's link, or the built-in mock); the summary."""
    connect = connect if connect is not None else cfg.link.connect
    return asyncio.run(_fly(cfg, traj, controller, connect, duration_s, run_root, vehicle, scenario, on_progress,
                            viewer))


_EMBEDDED_RUNS = itertools.count(1)  # embedded-mock flights of this process (each its own runtime record)
