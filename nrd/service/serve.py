"""Wiring of ``nrd serve``: the link, the state cache, the mocap relay, the control socket, systemd, the embedded
mock, and one :class:`nrd.service.supervisor.Service` over them (the imperative shell; rules in that module).

With no ``connect`` (and no ``link.connect`` in the config) the built-in sitl_mock runs beside it on 127.0.0.1, as
with ``nrd fly``.  Every exit path closes the logs, the socket and the transport and stops the mock.
"""

from __future__ import annotations

import asyncio
import os
from pathlib import Path
from typing import Callable, Optional

from nrd.core.clock import WallClock

__all__ = ["serve", "run_serve", "EMBEDDED_MOCK_LIFETIME_S"]

#: the embedded mock's --duration under ``nrd serve`` (it runs as long as the service: 30 days)
EMBEDDED_MOCK_LIFETIME_S = 30 * 86400.0


async def serve(cfg, *, connect: Optional[str] = None, run_root="runs", vehicle: Optional[str] = None,
                scenario: Optional[str] = None, on_progress: Optional[Callable[[str], None]] = None,
                notifier=None, journal=None, socket_path: Optional[Path] = None,
                on_ready: Optional[Callable[[object], None]] = None) -> dict:
    """Run the service until a stop signal; the last mission's summary (``on_ready(service)`` once it listens)."""
    from nrd.app.mocap import build_mocap
    from nrd.app.wiring import (MOCK_LOG_FILE, check_embedded_mock_inputs, embedded_mock, mocap_address, open_link,
                                vehicle_state)
    from nrd.app.runtime import DaemonLock
    from nrd.pose.mocap import PoseSourceError
    from nrd.service.control import ControlServer, control_socket_path
    from nrd.service.journal import JournalWriter
    from nrd.service.sdnotify import SystemdNotifier
    from nrd.service.supervisor import Service, ServiceLog, install_signal_handlers

    if connect is None and cfg.pose.source == "vicon" and cfg.pose.address is None:
        raise PoseSourceError("pose.source vicon: the embedded sitl_mock streams NatNet and QTM only; give "
                              "pose.address (the Vicon host) for a real Vicon system")
    if connect is None:  # the embedded mock's own inputs: a clear error now, not a mock that dies
        check_embedded_mock_inputs(cfg, vehicle, scenario)
    run_root = Path(run_root)
    notifier = notifier if notifier is not None else SystemdNotifier()
    journal = journal if journal is not None else JournalWriter(identifier="nrd")
    socket_path = Path(socket_path) if socket_path is not None else control_socket_path(cfg.service.control_socket)
    lock = DaemonLock(connect) if connect is not None else DaemonLock(
        "embedded sitl_mock", key=f"embedded-serve-{os.getpid()}")
    lock.acquire()  # one daemon per link: a second serve or fly on the same port / device stops here
    clock = WallClock()
    state = vehicle_state(cfg, clock)
    holder: dict = {}

    def on_received() -> None:
        d = holder.get("service")
        if d is not None and d.daemon is not None:
            d.daemon.notify_received()

    def on_transport_event(ev) -> None:
        s = holder.get("service")
        if s is not None:
            target = s.daemon.log if s.daemon is not None else None
            if target is not None:
                target.event(ev.t, "transport", event=ev.kind, detail=ev.detail, attempt=ev.attempt)
            else:
                s.log.event(ev.t, "transport", event=ev.kind, detail=ev.detail, attempt=ev.attempt)

    service_dir = run_root / "service"
    log = ServiceLog(service_dir / "events.jsonl")
    transport, session = open_link(cfg, clock, state, connect, on_received=on_received, on_event=on_transport_event)
    mock = None
    server = None
    parts = None
    loop = asyncio.get_running_loop()
    sigs: list = []
    try:
        await transport.open()
        label = connect or f"embedded sitl_mock -> udpin:127.0.0.1:{transport.local_address[1]}"
        if connect is None:
            mock = embedded_mock(cfg, transport.local_address[1], EMBEDDED_MOCK_LIFETIME_S,
                                 service_dir / MOCK_LOG_FILE, vehicle=vehicle, scenario=scenario)
        service = Service(cfg, clock, session, state, run_root=run_root, connect_label=label,
                          vehicle_name=(vehicle or cfg.sim.vehicle) if connect is None else cfg.vehicle.name,
                          notifier=notifier, journal=journal, log=log, on_progress=on_progress, transport=transport)
        holder["service"] = service
        if cfg.pose.mocap:  # the relay runs all the time, missions or not
            address = await mocap_address(cfg, mock)
            parts = build_mocap(cfg, clock, state, session,
                                lambda t, kind, **f: service._event(t, kind, **f), address=address)
            service.mocap = parts
            await parts.source.start()
        else:
            for source in state.sources.values():
                await source.start()
        server = ControlServer(socket_path, service.handle)
        await server.start()
        sigs = install_signal_handlers(service, loop)
        lock.publish(str(service_dir))  # nrd kill finds this service now
        watch = asyncio.create_task(_watch_mock(mock, service)) if mock is not None else None
        if on_ready is not None:
            on_ready(service)
        try:
            return await service.run()
        finally:
            if watch is not None:
                watch.cancel()
    finally:
        for sig in sigs:
            loop.remove_signal_handler(sig)
        if server is not None:
            await server.close()
        if parts is not None:
            await parts.source.stop()
        transport.close()
        log.close()
        if mock is not None:
            mock.stop()
        notifier.close()
        journal.close()
        lock.release()


async def _watch_mock(mock, service, poll_s: float = 0.5) -> None:
    """The embedded mock exiting ends the service with its error (there is no vehicle left to serve)."""
    while mock.proc.poll() is None:
        await asyncio.sleep(poll_s)
    service.last_error = f"the embedded sitl_mock exited ({mock.proc.returncode}): {mock.last_error()}"
    if service.daemon is not None:
        service.daemon.request_stop(service.last_error)
    service.signal("SIGTERM")


def run_serve(cfg, **kw) -> dict:
    """:func:`serve` on a fresh event loop (the CLI)."""
    return asyncio.run(serve(cfg, **kw))
