"""The wiring every command shares: the link (pinned, signed), the vehicle state with its pose source, the flight
log, and the built-in sitl_mock as a child process -- what ``nrd fly`` (:mod:`nrd.app.runner`), ``nrd serve``
(:mod:`nrd.service.serve`) and ``nrd doctor`` (:mod:`nrd.doctor.probe`) open, by these public names.

It imports nothing of the runner, the service or the doctor: they all sit on it (issue #28).
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Callable, Optional, Sequence

from nrd.app.mock_sched import batch_preexec
from nrd.link.codec import MavCodec
from nrd.pose.mocap import PoseSourceError
from nrd.records.ticks_schema import LOG_COLUMNS

__all__ = ["COMPANION_IDS", "make_session", "load_signing", "keep_signing", "save_signing", "vehicle_state",
           "open_log", "open_link", "MOCK_LOG_FILE", "TRUTH_LOG_FILE", "mock_exit_text", "EmbeddedMock",
           "embedded_mock", "mocap_address", "check_embedded_mock_inputs"]

#: our MAVLink identity: the vehicle's system, MAV_COMP_ID_ONBOARD_COMPUTER (191)
COMPANION_IDS = (1, 191)


def make_session(cfg, clock, vehicle, send_bytes):
    """The MAVLink session of our identity (COMPANION_IDS); it hands its TIMESYNC to ``vehicle``'s PX4 pose source
    (set_link_timesync)."""
    from nrd.link.session import MavSession

    ln = cfg.link
    codec = _codec(ln, COMPANION_IDS)
    # a vision relay needs PX4's TIMESYNC to map our stamps: answer its requests with our clock (nrd.pose.relay)
    return MavSession(codec, send_bytes, clock, vehicle, heartbeat_hz=ln.heartbeat_hz, timesync_hz=ln.timesync_hz,
                      stream_rates_hz=dict(ln.stream_rates_hz), command_timeout_s=ln.command_timeout_s,
                      command_retries=ln.command_retries, answer_timesync=cfg.pose.mocap and cfg.pose.relay)


def load_signing(link):
    """(key, TimestampStore) of ``link.signing_key_file``, or (None, None): nrd.link.signing."""
    if link.signing_key_file is None:
        return None, None
    from nrd.link.signing import TimestampStore, load_key

    return load_key(link.signing_key_file), TimestampStore(link.signing_key_file)


def _codec(link, ids):
    """The MAVLink codec for ``ids``: signed (and refusing unsigned frames) when the link has a key."""
    key, store = load_signing(link)
    if key is None:
        return MavCodec(*ids)
    codec = MavCodec(*ids, signing_key=key, signing_timestamp=store.start())
    codec.timestamp_store = store  # the shell writes the timestamp back (save_signing)
    return codec


async def keep_signing(codec) -> None:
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


def vehicle_state(cfg, clock):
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


def open_log(traj_name: str, controller: str, run_root, clock, *, background: bool = False):
    """The run's flight log; ``background``: its writes on a writer thread (real time: the loop never waits on
    the disk, nrd.records.flightlog)."""
    from nrd.records.flightlog import FlightLog, make_run_dir

    run_dir = make_run_dir(run_root or "runs", f"{traj_name}-{controller}")
    return FlightLog(run_dir, LOG_COLUMNS, clock, background=background)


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
    roster = AutopilotRoster()  # every autopilot HEARTBEAT heard, by address (a refusal names them: nrd.app.runner)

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
    session = make_session(cfg, clock, state, lambda data: transport.send(data))
    session.autopilot_roster = roster
    holder["session"] = session
    return transport, session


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

    def __init__(self, vehicle: str, scenario: Optional[str], port, duration_s: float, log_path: Path,
                 signing_key_file: Optional[str] = None, mocap: Optional[str] = None,
                 truth_log=None, preexec: Optional[Callable[[], None]] = None,
                 system_id: int = 1, extra_args: Sequence[str] = ()):
        """``port`` (and ``truth_log``): one, or one per vehicle of a fleet in one mock (sitl_mock's
        ``--remote P1,P2,...``: vehicle i is system ``system_id + i``); ``extra_args``: more sitl_mock options
        (a fleet's ``--start-ned``, ``--vehicle-scenario``, ``--mocap-bodies``)."""
        ports = [port] if isinstance(port, int) else list(port)
        cmd = [sys.executable, "-m", "sitl_mock", "--vehicle", vehicle,
               "--remote", ",".join(f"127.0.0.1:{p}" for p in ports), "--local-port", "0",
               "--duration", f"{duration_s:.0f}"]
        if system_id != 1:  # a fleet's vehicle: its own MAVLink system id (nrd.fleet)
            cmd += ["--system-id", str(int(system_id))]
        if mocap:  # a motion-capture stream of its true pose (NatNet / QTM) on an ephemeral port of 127.0.0.1
            cmd += ["--mocap", mocap, "--mocap-port", "0"]
        if truth_log is not None:
            logs = [truth_log] if isinstance(truth_log, (str, Path)) else list(truth_log)
            cmd += ["--truth-log", ",".join(str(p) for p in logs)]
        cmd += [str(a) for a in extra_args]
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




def embedded_mock(cfg, port: int, lifetime_s: float, log_path: Path, *, vehicle: Optional[str] = None,
                  scenario: Optional[str] = None, truth_log: Optional[Path] = None) -> EmbeddedMock:
    """The built-in sitl_mock of ``nrd fly`` / ``nrd serve`` without --connect, from the config: its vehicle and
    scenario (the arguments over ``cfg.sim``), the link's signing key, a motion-capture server of the config's
    protocol when the config flies on motion capture without an address (the mock is the mocap system too:
    ``mock.mocap``), SCHED_BATCH when ``cfg.sim.mock_batch`` (:mod:`nrd.app.mock_sched`)."""
    proto = cfg.pose.source if cfg.pose.mocap and cfg.pose.address is None else None
    mock = EmbeddedMock(vehicle or cfg.sim.vehicle, scenario if scenario is not None else cfg.sim.scenario, port,
                        lifetime_s, log_path, cfg.link.signing_key_file, mocap=proto, truth_log=truth_log,
                        preexec=batch_preexec() if cfg.sim.mock_batch else None)
    mock.mocap = proto
    return mock


async def mocap_address(cfg, mock: Optional[EmbeddedMock]):
    """Where the motion capture streams: the config's ``pose.address``, or the embedded mock's own server when it
    is the mocap system (:func:`embedded_mock`)."""
    if mock is not None and getattr(mock, "mocap", None) is not None:
        return await mock.mocap_address()
    return cfg.pose.address


def check_embedded_mock_inputs(cfg, vehicle: Optional[str] = None, scenario: Optional[str] = None) -> None:
    """The embedded mock's vehicle and scenario (the arguments over ``cfg.sim``) loaded here first: a bad name is
    one clear error now (ValueError from sitl_mock's loaders), not a mock that dies after start."""
    from sitl_mock.scenarios import load_scenarios
    from sitl_mock.vehicle import load_vehicle

    load_vehicle(vehicle or cfg.sim.vehicle)
    load_scenarios(scenario if scenario is not None else cfg.sim.scenario)
