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
exit path; the embedded mock is stopped.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import dataclasses
import os
import signal
import subprocess
import time
import sys
from pathlib import Path
from typing import Callable, Optional, Sequence

from nrd.core.clock import SimClock, WallClock
from nrd.controllers.registry import make_controller
from nrd.app.mock_sched import batch_preexec
from nrd.app.signals import SignalEscalation
from nrd.daemon import Daemon
from nrd.records.ticks_schema import LOG_COLUMNS
from nrd.link.codec import MavCodec, signing_timestamp_from_unix
from nrd.flight.preflight import preflight
from nrd.app.mocap import build_mocap
from nrd.pose.mocap import PoseSourceError
from nrd.records.truth import TruthTracker, read_truth_log

__all__ = ["run_sim", "run_fly", "open_link", "EmbeddedMock", "COMPANION_IDS"]

#: our MAVLink identity: the vehicle's system, MAV_COMP_ID_ONBOARD_COMPUTER (191)
COMPANION_IDS = (1, 191)


def _session(cfg, clock, vehicle, send_bytes):
    """The MAVLink session; it hands its TIMESYNC to ``vehicle``'s PX4 pose source (set_link_timesync)."""
    from nrd.link.session import MavSession

    ln = cfg.link
    codec = _codec(ln, COMPANION_IDS)
    # a vision relay needs PX4's TIMESYNC to map our stamps: answer its requests with our clock (nrd.pose.relay)
    return MavSession(codec, send_bytes, clock, vehicle, heartbeat_hz=ln.heartbeat_hz, timesync_hz=ln.timesync_hz,
                      stream_rates_hz=dict(ln.stream_rates_hz), command_timeout_s=ln.command_timeout_s,
                      command_retries=ln.command_retries, answer_timesync=cfg.pose.mocap and cfg.pose.relay)


def _daemon_event(holder: dict, t: float, kind: str, **fields) -> None:
    """An event of the mocap source or its health into events.jsonl once the daemon exists."""
    d = holder.get("daemon")
    if d is not None:
        d._event(t, kind, **fields)


def _signing(link):
    """(key, TimestampStore) of ``link.signing_key_file``, or (None, None): nrd.link.signing."""
    if link.signing_key_file is None:
        return None, None
    from nrd.link.signing import TimestampStore, load_key

    return load_key(link.signing_key_file), TimestampStore(link.signing_key_file)


def _codec(link, ids):
    """The MAVLink codec for ``ids``: signed (and refusing unsigned frames) when the link has a key."""
    key, store = _signing(link)
    if key is None:
        return MavCodec(*ids)
    codec = MavCodec(*ids, signing_key=key, signing_timestamp=store.start())
    codec.timestamp_store = store  # the shell writes the timestamp back (save_signing)
    return codec


async def _keep_signing(codec) -> None:
    """Write the signing timestamp back every PERSIST_EVERY_S while the daemon runs (nrd.link.signing)."""
    from nrd.link.signing import PERSIST_EVERY_S

    while True:
        await asyncio.sleep(PERSIST_EVERY_S)
        save_signing(codec)


def save_signing(codec) -> None:
    """Write a signing codec's timestamp back to its key's timestamp file (a no-op when unsigned)."""
    store = getattr(codec, "timestamp_store", None)
    if store is not None and not store.save(codec.signing_timestamp) and store.failures == 1:
        print(f"nrd: warning: the signing timestamp could not be saved: {store.last_error}; signing goes on (the "
              "next start signs after the wall clock; free the disk before then)", file=sys.stderr, flush=True)


def _vehicle_state(cfg, clock):
    """The state cache; ``pose.source`` is authoritative and attached (PX4's source is built in)."""
    from nrd.pose import make_pose_source
    from nrd.telemetry.state import VehicleState

    mocap = bool(getattr(cfg.pose, "mocap", False))
    name = getattr(cfg.pose, "controller_source", cfg.pose.source)
    state = VehicleState(clock, pose_source=name, target_system=cfg.link.target_system,
                         target_component=cfg.link.target_component)
    if name not in state.sources and not mocap:
        state.add_source(make_pose_source(name, state, clock))
    return state  # a mocap source is attached by nrd.app.mocap.build_mocap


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


def _open_log(traj_name: str, controller: str, run_root, clock, *, background: bool = False):
    """The run's flight log; ``background``: its writes on a writer thread (real time: the loop never waits on
    the disk, nrd.records.flightlog)."""
    from nrd.records.flightlog import FlightLog, make_run_dir

    run_dir = make_run_dir(run_root or "runs", f"{traj_name}-{controller}")
    return FlightLog(run_dir, LOG_COLUMNS, clock, background=background)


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

    key, _store = _signing(cfg.link)
    mock = SitlMock(vehicle or cfg.sim.vehicle, scenario if scenario is not None else cfg.sim.scenario, seed=seed,
                    physics_rate_hz=cfg.sim.physics_rate_hz, signing_key=key,
                    signing_timestamp=signing_timestamp_from_unix(time.time()) if key is not None else 0)
    if cfg.pose.mocap:
        mock.set_up_for_vision()  # a lab's PX4 fuses the relayed motion capture
    bench = Lockstep(mock)
    clock = SimClock(0.0)
    state = _vehicle_state(cfg, clock)
    session = _session(cfg, clock, state, lambda data: bench.companion_send(data, clock.now()))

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
    log = _open_log(traj.name, controller.name, run_root, clock)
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
        from sitl_mock.scenarios import load_scenarios
        from sitl_mock.vehicle import load_vehicle

        load_vehicle(vehicle or cfg.sim.vehicle)
        load_scenarios(scenario if scenario is not None else cfg.sim.scenario)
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
    state = _vehicle_state(cfg, clock)
    holder = {}

    def on_received() -> None:
        if "daemon" in holder:
            holder["daemon"].notify_received()

    def on_transport_event(ev) -> None:  # opened, peer, lost, reopened, ...: into events.jsonl once the log is open
        if "daemon" in holder:
            holder["daemon"].log.event(ev.t, "transport", event=ev.kind, detail=ev.detail, attempt=ev.attempt)

    transport, session = open_link(cfg, clock, state, connect, on_received=on_received, on_event=on_transport_event)
    await transport.open()
    log = _open_log(traj.name, controller.name, run_root, clock, background=True)
    mock = None
    mocap_proto = None
    if connect is None:
        if cfg.pose.mocap and cfg.pose.address is None:  # the embedded mock is the motion-capture system too
            mocap_proto = cfg.pose.source
        mock = EmbeddedMock(vehicle or cfg.sim.vehicle, scenario if scenario is not None else cfg.sim.scenario,
                            transport.local_address[1], (duration_s or cfg.mission.default_duration_s) + 180.0,
                            log.run_dir / MOCK_LOG_FILE, cfg.link.signing_key_file, mocap=mocap_proto,
                            truth_log=log.run_dir / TRUTH_LOG_FILE,
                            preexec=batch_preexec() if cfg.sim.mock_batch else None)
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
    keeper = asyncio.create_task(_keep_signing(session.codec)) if getattr(session.codec, "timestamp_store", None) \
        else None
    try:
        if cfg.pose.mocap:
            address = cfg.pose.address
            if mocap_proto is not None:
                address = await mock.mocap_address()
            parts = build_mocap(cfg, clock, state, session, lambda t, kind, **f: _daemon_event(holder, t, kind, **f),
                                address=address)
            daemon.mocap_source, daemon.vision_relay = parts.source, parts.relay
            await parts.source.start()  # a PoseSourceError (bad address, unknown body, no frames): exit 2
        link_lock.publish(str(log.run_dir))  # the signal handlers are in: nrd kill may find this daemon now
        await _doctor_preflight(cfg, session, state, clock, daemon)  # a FAIL: the mission ends before it starts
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


async def _doctor_preflight(cfg, session, state, clock, daemon) -> None:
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


def open_link(cfg, clock, state, connect: Optional[str], *, on_received, on_event):
    """(transport, session) for ``connect`` (None: udpin on an ephemeral port of 127.0.0.1, for the embedded mock);
    received bytes go to the session, then ``on_received()``.  udpin: the autopilot is its address as well as its
    ids (nrd.link.peer_pin): the first datagram with the target's frames pins its address, every later one keeps it
    (heard), other senders are dropped unread by the transport; after ``guard.heartbeat_timeout_s`` of silence a
    datagram from a new address is parsed but applied only if it holds the target's HEARTBEAT (the pin moves)."""
    from nrd.link.transport import make_transport

    from nrd.link.mavlink_ids import MAV_AUTOPILOT_INVALID, MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER
    from nrd.link.peer_pin import has_heartbeat
    from nrd.telemetry.foreign import AutopilotRoster

    holder = {}
    roster = AutopilotRoster()  # every autopilot HEARTBEAT heard, by address (a refusal names them: _explain_refusal)

    def _from_target(msgs, target):
        return [m for m in msgs if (m.get_srcSystem(), m.get_srcComponent()) == target]

    def _note_autopilots(msgs, address) -> None:
        for m in msgs:
            if m.get_type() == "HEARTBEAT" and int(m.autopilot) != MAV_AUTOPILOT_INVALID \
                    and int(m.type) not in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER):
                roster.heard(address, m.get_srcSystem(), m.get_srcComponent())

    def on_refused(data: bytes, address, t: float) -> None:  # udpin: a datagram the pin dropped unread
        if has_heartbeat(data) and roster.wants_peek(address, t):  # who it claims to be, for a refusal only
            if "peek" not in holder:
                holder["peek"] = MavCodec(255, 0)
            _note_autopilots(holder["peek"].feed(data, datagram=True), address)

    def on_bytes(data: bytes, t: float) -> None:
        session = holder["session"]
        if getattr(transport, "candidate", False):  # udpin, the autopilot silent: a new address (peer_pin)
            msgs = session.parse(data, datagram=True)
            target = state.target
            ours = _from_target(msgs, target) if target is not None else []
            hb = any(m.get_type() == "HEARTBEAT" for m in ours)
            if not hb or transport.pin_peer(transport.last_addr, heartbeat=True) != "repinned":
                transport.refuse(transport.last_addr, data)
                return
            session.apply(msgs, t)
            _note_autopilots(msgs, transport.last_addr)
        else:
            msgs = session.on_bytes(data, t, datagram=transport.datagram)
            _note_autopilots(msgs, getattr(transport, "last_addr", None) or transport.peer)
            target = state.target
            if target is not None and getattr(transport, "kind", "") == "udpin" and _from_target(msgs, target):
                transport.pin_peer(transport.last_addr)  # pinned, or the autopilot heard at its pinned address
        on_received()

    transport = make_transport(connect or "udpin:127.0.0.1:0", on_bytes, clock=clock.now, on_event=on_event,
                               pin_silence_s=cfg.guard.heartbeat_timeout_s, accept_candidates=True)
    if hasattr(transport, "pin"):
        transport.on_refused = on_refused
    session = _session(cfg, clock, state, lambda data: transport.send(data))
    session.autopilot_roster = roster
    holder["session"] = session
    return transport, session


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

#: the embedded mock's stdout and stderr, in the run directory
MOCK_LOG_FILE = "sitl_mock.log"
#: the embedded mock's true position (t_s,x,y,z on the shared monotonic clock): the RMSE against truth
TRUTH_LOG_FILE = "truth.csv"


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Linux: SIGTERM this child when its parent dies (prctl PR_SET_PDEATHSIG), so no mock outlives nrd."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


def _preexec(then: Optional[Callable[[], None]]):
    """The child's preexec_fn: ``then`` (its scheduling policy), and on Linux die with the parent."""
    if not sys.platform.startswith("linux"):
        return None
    if then is None:
        return _die_with_parent

    def both() -> None:  # pragma: no cover - runs in the child between fork and exec
        then()
        _die_with_parent()

    return both


_DISK_FULL_BYTES = 1 << 20  #: less free space than this on the log disk, and a mock with no output: the disk did it


def mock_exit_text(lines: list, rc, run_dir: Path, free_bytes: Optional[int]) -> str:
    """What an early exit of the embedded mock says: its last output line, or its exit code.  When that output could
    not be written (none, and under 1 MiB free) or is itself ENOSPC, the log root is named with the errno and the
    fix: the mock is not at fault (issue #25 row 15: it read "the embedded sitl_mock exited (1): exit code 1")."""
    last = lines[-1] if lines else f"exit code {rc}"
    nospace = "No space left on device" in last or "Errno 28" in last
    if not nospace and (lines or free_bytes is None or free_bytes >= _DISK_FULL_BYTES):
        return last
    root = Path(run_dir).parent
    free = "" if free_bytes is None else f", {free_bytes} bytes free"
    return (f"{last}: the log root {root} is full (ENOSPC, No space left on device{free}): the mock could not "
            f"write its output in {Path(run_dir).name}, not the mock's fault; free space there or pass --log-root "
            "DIR on another disk")


class EmbeddedMock:
    """The built-in sitl_mock as a child process on 127.0.0.1, sending to our port (PX4 SITL's convention).

    Its output goes to ``log_path`` (never an unread pipe, which would block it once full); it dies with
    nrd (PR_SET_PDEATHSIG on Linux, and :meth:`stop` on every exit path); :meth:`watch` turns an early exit
    (a bad ``--vehicle`` or ``--scenario``, a crash) into a stop of the mission with the mock's own last
    error line, instead of a wait for a HEARTBEAT that never comes.
    """

    def __init__(self, vehicle: str, scenario: Optional[str], port: int, duration_s: float, log_path: Path,
                 signing_key_file: Optional[str] = None, mocap: Optional[str] = None,
                 truth_log: Optional[Path] = None, preexec: Optional[Callable[[], None]] = None):
        cmd = [sys.executable, "-m", "sitl_mock", "--vehicle", vehicle, "--remote", f"127.0.0.1:{port}",
               "--local-port", "0", "--duration", f"{duration_s:.0f}"]
        if mocap:  # a motion-capture stream of its true pose (NatNet / QTM) on an ephemeral port of 127.0.0.1
            cmd += ["--mocap", mocap, "--mocap-port", "0"]
        if truth_log is not None:
            cmd += ["--truth-log", str(truth_log)]
        if signing_key_file:  # the mock signs with the same key, as a PX4 set up with SETUP_SIGNING would
            cmd += ["--signing-key-file", signing_key_file]
        if scenario:
            cmd += ["--scenario", scenario]
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
                                     preexec_fn=_preexec(preexec))
        self.failure: Optional[str] = None

    def last_error(self) -> str:
        """The last non-empty line of the mock's output (its error message), or its exit code; a full log disk is
        said as such (:func:`mock_exit_text`)."""
        try:
            lines = [ln.strip() for ln in self.log_path.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            lines = []
        try:
            st = os.statvfs(self.log_path.parent)
            free = st.f_bavail * st.f_frsize
        except OSError:
            free = None
        return mock_exit_text(lines, self.proc.poll(), self.log_path.parent, free)

    async def mocap_address(self, timeout_s: float = 15.0, poll_s: float = 0.05) -> str:
        """HOST:PORT of the mock's motion-capture server, from the line it prints when it is up."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while loop.time() < deadline:
            try:
                text = self.log_path.read_text(errors="replace")
            except OSError:
                text = ""
            for line in text.splitlines():
                if line.startswith("nrd-sitl: mocap ") and " on " in line:
                    return line.split(" on ", 1)[1].split()[0]
            if self.proc.poll() is not None:
                break
            await asyncio.sleep(poll_s)
        raise PoseSourceError(f"the embedded sitl_mock started no motion-capture stream within {timeout_s:g} s: "
                        f"{self.last_error()}")

    async def watch(self, daemon, poll_s: float = 0.2) -> None:
        """Until cancelled: if the mock exits, stop the mission with its error (see the class docstring)."""
        while self.proc.poll() is None:
            await asyncio.sleep(poll_s)
        self.failure = f"the embedded sitl_mock exited ({self.proc.returncode}): {self.last_error()}"
        daemon.request_stop(self.failure)

    def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM (the mock finishes its tick and writes its truth log), SIGKILL after ``timeout_s``; idempotent."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


