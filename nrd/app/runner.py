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
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Optional

from nrd.core.clock import SimClock, WallClock
from nrd.controllers.registry import make_controller
from nrd.daemon import Daemon
from nrd.records.ticks_schema import LOG_COLUMNS
from nrd.link.codec import MavCodec
from nrd.flight.preflight import preflight

__all__ = ["run_sim", "run_fly", "COMPANION_IDS"]

#: our MAVLink identity: the vehicle's system, MAV_COMP_ID_ONBOARD_COMPUTER (191)
COMPANION_IDS = (1, 191)


def _session(cfg, clock, vehicle, send_bytes):
    """The MAVLink session; it hands its TIMESYNC to ``vehicle``'s PX4 pose source (set_link_timesync)."""
    from nrd.link.session import MavSession

    codec = MavCodec(*COMPANION_IDS)
    ln = cfg.link
    return MavSession(codec, send_bytes, clock, vehicle, heartbeat_hz=ln.heartbeat_hz, timesync_hz=ln.timesync_hz,
                      stream_rates_hz=dict(ln.stream_rates_hz), command_timeout_s=ln.command_timeout_s,
                      command_retries=ln.command_retries)


def _vehicle_state(cfg, clock):
    """The state cache; ``pose.source`` is authoritative and attached (PX4's source is built in)."""
    from nrd.pose import make_pose_source
    from nrd.telemetry.state import VehicleState

    name = cfg.pose.source
    state = VehicleState(clock, pose_source=name)
    if name not in state.sources:
        state.add_source(make_pose_source(name, state, clock))
    return state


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


def _open_log(traj_name: str, controller: str, run_root, clock):
    from nrd.records.flightlog import FlightLog, make_run_dir

    run_dir = make_run_dir(run_root or "runs", f"{traj_name}-{controller}")
    return FlightLog(run_dir, LOG_COLUMNS, clock)


def run_sim(cfg, traj, controller: str = "nr", *, vehicle: Optional[str] = None, scenario: Optional[str] = None,
            duration_s: Optional[float] = None, seed: Optional[int] = None, run_root=None, on_progress=None,
            viewer=None) -> dict:
    """Fly one mission in lockstep with sitl_mock; the summary dict (``viewer``: a live view, closed at the end)."""
    warnings = preflight(cfg, traj, duration_s or cfg.mission.default_duration_s)
    controller = make_controller(controller, cfg)  # a refusal (ConfigError) before any file or process exists
    from sitl_mock.lockstep import Lockstep
    from sitl_mock.sim import SitlMock

    mock = SitlMock(vehicle or cfg.sim.vehicle, scenario if scenario is not None else cfg.sim.scenario, seed=seed,
                    physics_rate_hz=cfg.sim.physics_rate_hz)
    bench = Lockstep(mock)
    clock = SimClock(0.0)
    state = _vehicle_state(cfg, clock)
    session = _session(cfg, clock, state, lambda data: bench.companion_send(data, clock.now()))

    holder = {}

    def world(t: float) -> None:
        bench.run_until(t)
        got = bench.companion_receive(t)
        for t_arrive, data in got:
            session.on_bytes(data, t_arrive)
        if got and "daemon" in holder:
            holder["daemon"].notify_received()

    clock.world = world
    log = _open_log(traj.name, controller.name, run_root, clock)
    summary = None
    try:
        daemon = Daemon(cfg, traj, controller, clock, session, state, cfg.make_guard(), log, duration_s=duration_s,
                        on_progress=on_progress, viewer=viewer)
        holder["daemon"] = daemon
        summary = asyncio.run(_run_daemon(daemon, state))
        summary["vehicle"] = mock.nominal_model.name
        summary["scenario"] = mock.scenario.name
        summary["mode"] = "sim"
        summary["warnings"] = warnings
        log.write_summary(summary)
    finally:
        log.close()
        if viewer is not None:
            viewer.close()
    return summary


async def _fly(cfg, traj, controller, connect, duration_s, run_root, vehicle, scenario, on_progress, viewer=None):
    warnings = preflight(cfg, traj, duration_s or cfg.mission.default_duration_s)
    controller = make_controller(controller, cfg)  # a refusal (ConfigError) before any file or process exists
    from nrd.link.transport import make_transport

    clock = WallClock()
    state = _vehicle_state(cfg, clock)
    holder = {}
    def on_bytes(data: bytes, t: float) -> None:
        holder["session"].on_bytes(data, t, datagram=transport.datagram)
        if "daemon" in holder:
            holder["daemon"].notify_received()

    transport = make_transport(connect or "udpin:127.0.0.1:0", on_bytes, clock=clock.now)
    session = _session(cfg, clock, state, lambda data: transport.send(data))
    holder["session"] = session
    await transport.open()
    mock_proc = None
    if connect is None:
        port = transport.local_address[1]
        mock_proc = _start_mock(vehicle or cfg.sim.vehicle, scenario if scenario is not None else cfg.sim.scenario,
                                port, (duration_s or cfg.mission.default_duration_s) + 180.0)
    log = _open_log(traj.name, controller.name, run_root, clock)
    summary = None
    loop = asyncio.get_running_loop()
    daemon = Daemon(cfg, traj, controller, clock, session, state, cfg.make_guard(), log, duration_s=duration_s,
                    on_progress=on_progress, viewer=viewer)
    holder["daemon"] = daemon
    for sig, name in ((signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM")):
        loop.add_signal_handler(sig, daemon.request_stop, f"{name} received")
    loop.add_signal_handler(signal.SIGUSR1, daemon.request_kill)
    pid_file = _pid_file()
    try:
        pid_file.write_text(str(os.getpid()))
        summary = await _run_daemon(daemon, state)
        summary["vehicle"] = (vehicle or cfg.sim.vehicle) if connect is None else cfg.vehicle.name
        summary["mode"] = "fly"
        summary["warnings"] = warnings
        summary["connect"] = connect or f"embedded sitl_mock -> udpin:127.0.0.1:{transport.local_address[1]}"
        log.write_summary(summary)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
            loop.remove_signal_handler(sig)
        with contextlib.suppress(OSError):
            pid_file.unlink()
        log.close()
        if viewer is not None:
            viewer.close()
        transport.close()
        if mock_proc is not None:
            mock_proc.terminate()
            try:
                mock_proc.wait(5.0)
            except subprocess.TimeoutExpired:
                mock_proc.kill()
    return summary


def run_fly(cfg, traj, controller: str = "nr", *, connect: Optional[str] = None, duration_s: Optional[float] = None,
            run_root=None, vehicle: Optional[str] = None, scenario: Optional[str] = None, on_progress=None,
            viewer=None) -> dict:
    """Fly one mission in real time (``connect`` None: the config's link, or the built-in mock); the summary."""
    connect = connect if connect is not None else cfg.link.connect
    return asyncio.run(_fly(cfg, traj, controller, connect, duration_s, run_root, vehicle, scenario, on_progress,
                            viewer))


def _start_mock(vehicle: str, scenario: Optional[str], port: int, duration_s: float) -> subprocess.Popen:
    """The built-in sitl_mock on 127.0.0.1, sending to our port (PX4 SITL's convention, ephemeral ports)."""
    cmd = [sys.executable, "-m", "sitl_mock", "--vehicle", vehicle, "--remote", f"127.0.0.1:{port}", "--local-port", "0",
           "--duration", f"{duration_s:.0f}"]
    if scenario:
        cmd += ["--scenario", scenario]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _pid_file() -> Path:
    base = os.environ.get("XDG_RUNTIME_DIR") or "/tmp"
    return Path(base) / "nrd.pid"
