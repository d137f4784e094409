"""The fleet's shell: N daemons on one event loop and one clock, one coordinator, one run directory.

* :func:`run_fleet_sim` -- lockstep: one sitl_mock per vehicle in-process (its own system id, seed and scenario),
  every daemon on one :class:`nrd.core.clock.SharedSimClock` (time moves once every daemon sleeps).
* :func:`run_fleet_fly` -- real time on a :class:`nrd.core.clock.WallClock`: each vehicle over its own link
  (``connect``: UDP or serial, e.g. PX4 SITL instance N on ``udpin:127.0.0.1:14540+N``), or, without one, its own
  built-in sitl_mock process on 127.0.0.1.

Both refuse a plan that breaks the fleet's ``min_separation_m`` before any file or process exists
(:class:`nrd.fleet.plan.SeparationPlanError`), run every vehicle's preflight, fly the vehicles through
:class:`nrd.fleet.coordinator.FleetCoordinator` (gates, shared start, separation guard, one abort for all) and
write ``RUN/<vehicle>/`` (each vehicle's flight log and summary.json, as ``nrd fly`` writes them) and
``RUN/fleet.json`` (:func:`fleet_summary`).  Every daemon's log is closed and every mock stopped on every path.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import signal
import time
from pathlib import Path
from typing import Optional

from nrd.app.runner import doctor_preflight
from nrd.app.runtime import DaemonLock
from nrd.app.signals import SignalEscalation
from nrd.app.wiring import (EmbeddedMock, make_session, open_link, save_signing, vehicle_state, load_signing,
                            check_embedded_mock_inputs)
from nrd.core.clock import SharedSimClock, WallClock
from nrd.controllers.registry import make_controller
from nrd.daemon import LOG_COLUMNS, Daemon
from nrd.fleet.coordinator import FleetCoordinator, FleetMember, GateSettings
from nrd.fleet.formation import fleet_duration_s, separation_planner, vehicle_trajectory
from nrd.fleet.plan import SeparationPlanError
from nrd.flight.preflight import preflight
from nrd.records.flightlog import FlightLog, make_run_dir
from nrd.records.truth import TruthTracker, read_truth_log

__all__ = ["run_fleet_sim", "run_fleet_fly", "fleet_summary", "FLEET_SUMMARY_FILE"]

FLEET_SUMMARY_FILE = "fleet.json"
#: vehicle i's mock runs on seed + i x this (its noise independent of the others'; vehicle 0 as ``nrd sim``)
MOCK_SEED_STEP = 7919


class _Vehicle:
    """One vehicle's pieces while the fleet flies."""

    def __init__(self, loaded, traj, controller, warnings):
        self.loaded, self.traj, self.controller, self.warnings = loaded, traj, controller, warnings
        self.name = loaded.name
        self.cfg = loaded.cfg
        self.state = self.session = self.log = self.daemon = None
        self.truth = TruthTracker()
        self.summary: Optional[dict] = None
        self.mock = self.bench = self.transport = None
        self.mocap_parts = None
        self.viewer = None


def _prepare(fleet, duration_s: Optional[float]):
    """The plan (refused: SeparationPlanError), each vehicle's trajectory, controller and preflight warnings, and
    the planner the arm gate checks the measured ground points with (its paths after take-off sampled here)."""
    dur = fleet_duration_s(fleet, duration_s)
    planner = separation_planner(fleet, dur)
    plan = planner()
    if not plan.ok:
        raise SeparationPlanError(f"fleet {fleet.spec.name}: refused before anything arms: {plan.describe()}")
    out = []
    for v in fleet.vehicles:
        traj = vehicle_trajectory(fleet, v)
        try:
            warnings = preflight(v.cfg, traj, dur)
        except ValueError as exc:
            raise type(exc)(f"vehicle {v.name}: {exc}") from None
        out.append(_Vehicle(v, traj, make_controller(v.controller, v.cfg), warnings))
    return dur, plan, out, planner


def _horizon_s(fleet, vehicles) -> float:
    if fleet.spec.guard_horizon_s is not None:
        return fleet.spec.guard_horizon_s
    return max([float(getattr(v.controller, "horizon_s", 0.0) or 0.0) for v in vehicles] + [0.3])


def _coordinator(fleet, vehicles, planner) -> FleetCoordinator:
    s = fleet.spec
    settings = GateSettings(settle_tolerance_m=s.settle_tolerance_m, settle_speed_mps=s.settle_speed_mps,
                            sync_timeout_s=s.sync_timeout_s, guard_m=s.guard_separation,
                            horizon_s=_horizon_s(fleet, vehicles),
                            period_s=max(1.0 / v.cfg.loop.rate_hz for v in vehicles))
    members = [FleetMember(v.name, v.daemon, tuple(v.loaded.spec.origin_room_ned_m)) for v in vehicles]
    coord = FleetCoordinator(members, settings, plan_check=planner)
    for v in vehicles:
        v.daemon.tick_hook = coord.step
    return coord


def _view(v: _Vehicle, rerun, dur: float, first):
    """This vehicle's live view in the fleet's one rerun recording (``first``: the view that opened the sink)."""
    if rerun is None:
        return None
    from nrd.viz.rerun_view import RerunView

    ctl, g = v.cfg.controller, v.cfg.guard
    return RerunView(rerun[0], rerun[1], traj=v.traj, geofence=(g.geofence_min_ned_m, g.geofence_max_ned_m),
                     limits={"rate_limit_radps": ctl.rate_limit_radps, "thrust_min_n": ctl.thrust_min_n,
                             "thrust_max_n": ctl.thrust_max_n}, path_duration_s=dur,
                     recording=first.rec if first is not None else None, vehicle=v.name,
                     origin_ned_m=v.loaded.spec.origin_room_ned_m, own_sink=first is None)


def _daemon(v: _Vehicle, clock, run_dir: Path, dur: float, on_progress, background: bool, viewer=None) -> Daemon:
    v.log = FlightLog(run_dir / v.name, LOG_COLUMNS, clock, background=background)
    progress = (lambda text, name=v.name: on_progress(f"{name}: {text}")) if on_progress is not None else None
    v.viewer = viewer
    d = Daemon(v.cfg, v.traj, v.controller, clock, v.session, v.state, v.cfg.make_guard(), v.log, duration_s=dur,
               on_progress=progress, viewer=viewer)
    d.truth_probe = v.truth.probe
    v.daemon = d
    return d


def _vehicle_row(v: _Vehicle) -> dict:
    s = v.summary or {}
    return {"outcome": s.get("outcome"), "abort_reason": s.get("abort_reason"), "landed": s.get("landed"),
            "disarmed": s.get("disarmed"), "rmse_m": s.get("rmse_m"), "truth_rmse_m": s.get("truth_rmse_m"),
            "max_error_m": s.get("max_error_m"), "target_system": v.loaded.spec.target_system,
            "origin_room_ned_m": list(v.loaded.spec.origin_room_ned_m),
            "tick_p99_ms": _tick_p99_ms(s), "log_dir": s.get("log_dir")}


def _tick_p99_ms(s: dict):
    """The whole tick's p99 (nrd.daemon.stages ``tick``; else the compute p99), ms."""
    tick = (s.get("tick_stages_us") or {}).get("tick") or s.get("compute_us") or {}
    p99 = tick.get("p99") if isinstance(tick, dict) else None
    return round(p99 / 1000.0, 3) if isinstance(p99, (int, float)) else None


def fleet_summary(fleet, mode: str, dur: float, plan, coord: FleetCoordinator, vehicles, wall_s: float) -> dict:
    """``fleet.json``: every vehicle's outcome and RMSE, the planned and the reached separation, what the fleet did."""
    rows = {v.name: _vehicle_row(v) for v in vehicles}
    done = all(r["outcome"] == "completed" for r in rows.values())
    live = coord.live_plan
    return {
        "fleet": fleet.spec.name, "file": str(fleet.path), "mode": mode, "duration_s": dur,
        "outcome": "completed" if done else "aborted",
        "vehicles": rows,
        "planned_separation_m": _finite_or_none(plan.min_separation_m),
        "planned_pair": list(plan.pair), "planned_t_s": plan.to_dict().get("t_s"), "planned_phase": plan.phase,
        "live_planned_separation_m": _finite_or_none(live.min_separation_m) if live is not None else None,
        "min_separation_m": round(coord.min_separation_m, 4) if coord.min_separation_m != float("inf") else None,
        "min_separation_pair": list(coord.min_separation_pair), "min_separation_t_s": coord.min_separation_t,
        "min_separation_limit_m": fleet.spec.min_separation_m, "guard_separation_m": fleet.spec.guard_separation,
        "guard_horizon_s": coord.settings.horizon_s,
        "breach": coord.breach, "aborted_by": coord.aborted_by, "abort_reason": coord.abort_reason,
        "refused": coord.refused, "t_start_tracking_s": coord.t_start_tracking,
        "events": [{"t_s": round(t, 3), "kind": k, **f} for t, k, f in coord.events],
        "wall_s": round(wall_s, 2),
    }


def _finite_or_none(x: float):
    """A distance for JSON: rounded, or None where there is none (a fleet of one has no pair: inf)."""
    return round(float(x), 4) if math.isfinite(x) else None


def _write_fleet_summary(run_dir: Path, summary: dict) -> None:
    tmp = run_dir / (FLEET_SUMMARY_FILE + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(summary, f, indent=2, default=str)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, run_dir / FLEET_SUMMARY_FILE)


def _close(vehicles) -> None:
    """Every exit path: signing timestamps saved, logs closed (flushed), links closed, mock processes stopped, the
    live views closed (the one that owns the recording's sink last)."""
    for v in sorted((v for v in vehicles if v.viewer is not None), key=lambda v: v.viewer.own_sink):
        with contextlib.suppress(Exception):
            v.viewer.close()
    for v in vehicles:
        if v.session is not None:
            save_signing(v.session.codec)
        if v.log is not None:
            v.log.close()
        if v.transport is not None:
            v.transport.close()
        if isinstance(v.mock, EmbeddedMock):
            v.mock.stop()



async def _fly_all(clock, vehicles) -> None:
    """Every daemon to its summary; a daemon that raises does not stop the others (its vehicle: no summary)."""
    async def one(v: _Vehicle):
        try:
            v.summary = await v.daemon.run()
        finally:
            if isinstance(clock, SharedSimClock):
                clock.leave()
    if isinstance(clock, SharedSimClock):
        for _ in vehicles:
            clock.join()
    results = await asyncio.gather(*(one(v) for v in vehicles), return_exceptions=True)
    for r in results:
        if isinstance(r, BaseException):
            raise r


def run_fleet_sim(fleet, *, duration_s: Optional[float] = None, seed: Optional[int] = None, run_root=None,
                  on_progress=None, rerun=None) -> dict:
    """Fly the fleet in lockstep with one sitl_mock per vehicle; ``fleet.json``'s dict.  ``rerun``: (mode, target)
    of one live view with every vehicle (nrd.viz.rerun_view)."""
    from sitl_mock.lockstep import Lockstep
    from sitl_mock.scenarios import load_scenarios
    from sitl_mock.sim import SitlMock

    mocap = [v.name for v in fleet.vehicles if v.cfg.pose.mocap]
    if mocap:
        raise ValueError(f"fleet {fleet.spec.name}: nrd fleet sim flies on PX4's pose; {', '.join(mocap)} fly on "
                         "motion capture: fly it in real time with nrd fleet fly (one built-in sitl_mock streams "
                         "every body), or give those vehicles pose.source px4")
    dur, plan, vehicles, planner = _prepare(fleet, duration_s)
    clock = SharedSimClock(0.0)
    run_dir = make_run_dir(run_root or "runs", f"fleet-{fleet.spec.name}")
    for i, v in enumerate(vehicles):
        key, _ = load_signing(v.cfg.link)
        scenario = load_scenarios(v.cfg.sim.scenario)
        v.mock = SitlMock(v.cfg.sim.vehicle, scenario, seed=(scenario.seed if seed is None else seed) + MOCK_SEED_STEP * i,
                          system_id=v.loaded.spec.target_system, physics_rate_hz=v.cfg.sim.physics_rate_hz,
                          signing_key=key, signing_timestamp=0)
        v.bench = Lockstep(v.mock)
        v.state = vehicle_state(v.cfg, clock)
        v.session = make_session(v.cfg, clock, v.state, lambda data, b=v.bench: b.companion_send(data, clock.now()))

    def world(t: float) -> None:
        for v in vehicles:
            v.bench.run_until(t)
            v.truth.add_truth(v.mock.t_s / v.bench.rate, v.mock.state.pos_ned_m)
            got = v.bench.companion_receive(t)
            for t_arrive, data in got:
                v.session.on_bytes(data, t_arrive)
            if got and v.daemon is not None:
                v.daemon.notify_received()

    clock.world = world
    wall0 = time.monotonic()
    try:
        first = None
        for v in vehicles:
            _daemon(v, clock, run_dir, dur, on_progress, background=False, viewer=_view(v, rerun, dur, first))
            first = first or v.viewer
            v.daemon.summary_extra = {"vehicle": v.mock.nominal_model.name, "scenario": v.mock.scenario.name,
                                      "mode": "fleet-sim", "fleet": fleet.spec.name, "warnings": v.warnings}
        coord = _coordinator(fleet, vehicles, planner)
        asyncio.run(_fly_all(clock, vehicles))
        for v in vehicles:
            v.summary.update(v.truth.summary())
            v.log.write_summary(v.summary)
    finally:
        _close(vehicles)
    summary = fleet_summary(fleet, "sim", dur, plan, coord, vehicles, time.monotonic() - wall0)
    summary["run_dir"] = str(run_dir)
    _write_fleet_summary(run_dir, summary)
    return summary


def run_fleet_fly(fleet, *, duration_s: Optional[float] = None, run_root=None, on_progress=None, rerun=None,
                  control_socket=None) -> dict:
    """Fly the fleet in real time over each vehicle's link (none: the built-in sitl_mock), or through each vehicle's
    own ``nrd serve`` (``service:``, nrd.fleet.remote); ``fleet.json``'s dict.  ``control_socket``: a path where
    ``nrd ctl --socket PATH abort`` lands every vehicle (:func:`_control`)."""
    if fleet.vehicles[0].spec.service is not None:
        if rerun is not None:
            raise ValueError("--rerun: a fleet of services is viewed on each vehicle (nrd serve --rerun)")
        return asyncio.run(_fleet_services(fleet, duration_s, run_root, on_progress, control_socket))
    return asyncio.run(_fleet_fly(fleet, duration_s, run_root, on_progress, rerun, control_socket))


#: a fleet of services starts tracking this long after the last vehicle settled: the fleet_track requests reach
#: every computer first (a late one starts that vehicle at once: nrd.service.supervisor)
SERVICES_START_LEAD_S = 1.0


class _ServiceVehicle:
    """A vehicle flown by its own nrd serve: what fleet_summary reads."""

    def __init__(self, loaded, remote) -> None:
        self.loaded, self.remote, self.name = loaded, remote, loaded.name

    @property
    def summary(self):
        return self.remote.summary


async def _fleet_services(fleet, duration_s, run_root, on_progress, control_socket) -> dict:
    """The services' fleet (nrd.fleet.remote): start every mission held, coordinate over the polls, collect."""
    from nrd.fleet.formation import placement
    from nrd.fleet.remote import POLL_S, RemoteDaemon

    dur = fleet_duration_s(fleet, duration_s)
    planner = separation_planner(fleet, dur)
    plan = planner()
    if not plan.ok:
        raise SeparationPlanError(f"fleet {fleet.spec.name}: refused before anything arms: {plan.describe()}")
    clock = WallClock()
    say = on_progress or (lambda text: None)
    remotes = []
    for v in fleet.vehicles:
        path = Path(v.spec.service)
        remotes.append(RemoteDaemon(v.name, path if path.is_absolute() else fleet.path.parent / path, clock))
    vehicles = [_ServiceVehicle(v, r) for v, r in zip(fleet.vehicles, remotes)]
    senders = [asyncio.create_task(r.sender()) for r in remotes]
    wall0 = time.monotonic()
    server = None
    try:
        for v, r in zip(fleet.vehicles, remotes):
            why = await r.start(placement(fleet, v), dur, v.controller)
            if why is not None:
                for started in remotes[:remotes.index(r)]:
                    started.request_guard("fleet_abort", f"fleet: {v.name} refused: {why}")
                await asyncio.sleep(0.5)
                raise ValueError(f"fleet {fleet.spec.name}: {v.name}: {why}")
            say(f"{v.name}: mission accepted by its service ({r.path})")
        run_dir = make_run_dir(run_root or "runs", f"fleet-{fleet.spec.name}")  # every service flies: record it
        s = fleet.spec
        settings = GateSettings(settle_tolerance_m=s.settle_tolerance_m, settle_speed_mps=s.settle_speed_mps,
                                sync_timeout_s=s.sync_timeout_s, guard_m=s.guard_separation,
                                horizon_s=s.guard_horizon_s if s.guard_horizon_s is not None else 0.5,
                                period_s=max(POLL_S, 0.05), start_lead_s=SERVICES_START_LEAD_S)
        members = [FleetMember(v.name, r, tuple(v.spec.origin_room_ned_m)) for v, r in zip(fleet.vehicles, remotes)]
        coord = FleetCoordinator(members, settings, plan_check=planner)
        coord_ref = {"coord": coord}
        if control_socket is not None:
            from nrd.service.control import ControlServer

            server = ControlServer(Path(control_socket), _control(coord_ref, clock, fleet.spec.name))
            await server.start()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, lambda name=sig.name: coord.abort_all(clock.now(), f"operator: {name}"))
        deadline = clock.now() + dur + 240.0
        phases = {}
        while not all(r.mission.finished for r in remotes) and clock.now() < deadline:
            await asyncio.gather(*(r.poll() for r in remotes))
            coord.step(clock.now())
            for r in remotes:
                if phases.get(r.name) != r.mission.phase:
                    phases[r.name] = r.mission.phase
                    say(f"{r.name}: {r.mission.phase}")
            await asyncio.sleep(POLL_S)
        for r in remotes:
            if not r.mission.finished:
                r._lost(f"no end of its mission within {dur + 240.0:.0f} s")
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_signal_handler(sig)
        for t in senders:
            t.cancel()
        if server is not None:
            await server.close()
    summary = fleet_summary(fleet, "services", dur, plan, coord, vehicles, time.monotonic() - wall0)
    summary["run_dir"] = str(run_dir)
    summary["service_errors"] = {r.name: r.errors for r in remotes if r.errors}
    _write_fleet_summary(run_dir, summary)
    return summary


def _control(coord_ref: dict, clock, name: str):
    """The control socket's handler (nrd.service.protocol): ``abort`` lands every vehicle (``fleet_abort``: each
    brakes along its path, then lands); ``status`` and ``start`` are ``nrd serve``'s and refused with the fix."""
    def handle(req) -> dict:
        coord = coord_ref.get("coord")
        if req.cmd == "abort":
            if coord is None:
                return {"ok": False, "error": "the fleet is still starting; abort again in a second or send SIGINT"}
            coord.abort_all(clock.now(), "operator: nrd ctl abort")
            return {"ok": True, "aborted": f"every vehicle of fleet {name} takes its safe path (brake, land)"}
        return {"ok": False, "error": f"nrd fleet fly answers abort only (not {req.cmd}); its state is in the run "
                                      "directory's fleet.json and each vehicle's summary.json"}
    return handle


def _one_mock_for_all(vehicles) -> Optional[str]:
    """Why the vehicles cannot share one sitl_mock process (sitl_mock's fleet mode: one vehicle model, consecutive
    system ids, one signing key, every ground on the floor, one pose source), or None when they can."""
    if any(v.cfg.link.connect is not None for v in vehicles):
        return "a vehicle has its own link"
    first = vehicles[0]
    if len({v.cfg.sim.vehicle for v in vehicles}) > 1:
        return "the vehicles' sim.vehicle models differ"
    if [v.loaded.spec.target_system for v in vehicles] != list(range(first.loaded.spec.target_system,
                                                                      first.loaded.spec.target_system + len(vehicles))):
        return "the target systems are not consecutive"
    if len({v.cfg.link.signing_key_file for v in vehicles}) > 1:
        return "the vehicles' signing keys differ"
    if len({v.cfg.pose.source for v in vehicles}) > 1 or any(v.cfg.pose.address for v in vehicles):
        return "the vehicles' pose sources differ"
    if any(abs(v.loaded.ground_room_ned_m[2]) > 1e-9 for v in vehicles):
        return "a ground point is off the floor (z != 0)"
    return None


def _shared_mock(vehicles, run_dir: Path, lifetime_s: float) -> EmbeddedMock:
    """One sitl_mock process flying every vehicle (module docstring); on motion capture it is the mocap system too,
    one server streaming every body (``pose.body`` of each vehicle), each vehicle starting at its ground point in
    the room (PX4 fuses the room frame); on PX4's pose each flies its own world from its local origin."""
    first = vehicles[0]
    mocap = first.cfg.pose.source if first.cfg.pose.mocap else None
    extra = []
    for i, v in enumerate(vehicles):
        if v.cfg.sim.scenario:
            extra += ["--vehicle-scenario", f"{i}:{v.cfg.sim.scenario}"]
    if mocap:
        extra += ["--start-ned", ";".join(",".join(f"{c:g}" for c in v.loaded.ground_room_ned_m) for v in vehicles),
                  "--mocap-bodies", ",".join(v.cfg.pose.body for v in vehicles)]
    mock = EmbeddedMock(first.cfg.sim.vehicle, None, [v.transport.local_address[1] for v in vehicles], lifetime_s,
                        run_dir / "sitl_mock.log", first.cfg.link.signing_key_file, mocap=mocap,
                        truth_log=[run_dir / v.name / "truth.csv" for v in vehicles],
                        system_id=first.loaded.spec.target_system, extra_args=extra)
    mock.mocap = mocap
    return mock


async def _start_mocap(v: _Vehicle, clock, address) -> None:
    """The vehicle's motion-capture source (its body from the shared stream), attached and started."""
    from nrd.app.mocap import build_mocap

    d = v.daemon
    parts = build_mocap(v.cfg, clock, v.state, v.session, lambda t, kind, **f: d._event(t, kind, **f),
                        address=address)
    d.mocap_source, d.vision_relay = parts.source, parts.relay
    v.mocap_parts = parts
    await parts.source.start()


async def _fleet_fly(fleet, duration_s, run_root, on_progress, rerun=None, control_socket=None) -> dict:
    dur, plan, vehicles, planner = _prepare(fleet, duration_s)
    for v in vehicles:
        if v.cfg.link.connect is None:
            check_embedded_mock_inputs(v.cfg)
    shared_ok = _one_mock_for_all(vehicles)  # None: one sitl_mock process flies them all
    if shared_ok is not None and any(v.cfg.pose.mocap and v.cfg.link.connect is None and not v.cfg.pose.address
                                     for v in vehicles):
        raise ValueError(f"fleet {fleet.spec.name}: its vehicles fly on the built-in motion capture, which needs one "
                         f"sitl_mock for all of them, but {shared_ok}; give them one vehicle model, consecutive "
                         "target_system ids and grounds on the floor, or a real mocap system (pose.address)")
    clock = WallClock()
    loop = asyncio.get_running_loop()
    wall0 = time.monotonic()
    coord = None
    escalations = []
    first = None
    coord_ref: dict = {}
    server = None
    locks: list = []
    if control_socket is not None:
        from nrd.service.control import ControlServer

        server = ControlServer(Path(control_socket), _control(coord_ref, clock, fleet.spec.name))
        await server.start()  # a live socket of another process, or a path that is not a socket: an OSError now
    try:
        run_dir = make_run_dir(run_root or "runs", f"fleet-{fleet.spec.name}")
        for v in vehicles:
            v.state = vehicle_state(v.cfg, clock)
            v.transport, v.session = open_link(
                v.cfg, clock, v.state, v.cfg.link.connect,
                on_received=lambda v=v: v.daemon.notify_received() if v.daemon is not None else None,
                on_event=lambda ev, v=v: v.daemon.log.event(ev.t, "transport", event=ev.kind, detail=ev.detail,
                                                             attempt=ev.attempt) if v.daemon is not None else None)
            await v.transport.open()
            _daemon(v, clock, run_dir, dur, on_progress, background=True, viewer=_view(v, rerun, dur, first))
            first = first or v.viewer
            if v.cfg.link.connect is None and shared_ok is not None:
                v.mock = EmbeddedMock(v.cfg.sim.vehicle, v.cfg.sim.scenario, v.transport.local_address[1], dur + 180.0,
                                      run_dir / v.name / "sitl_mock.log", v.cfg.link.signing_key_file,
                                      truth_log=run_dir / v.name / "truth.csv",
                                      system_id=v.loaded.spec.target_system)
            v.daemon.summary_extra = {
                "vehicle": v.cfg.sim.vehicle if v.mock is not None else v.cfg.vehicle.name, "mode": "fleet-fly",
                "fleet": fleet.spec.name, "warnings": v.warnings,
                "connect": v.cfg.link.connect or f"embedded sitl_mock -> udpin:127.0.0.1:{v.transport.local_address[1]}"}
        if shared_ok is None:
            shared = _shared_mock(vehicles, run_dir, dur + 180.0)
            for v in vehicles:
                v.mock = shared
                v.daemon.summary_extra["connect"] += f" (one sitl_mock for the fleet, system {v.loaded.spec.target_system})"
        mocap = [v for v in vehicles if v.cfg.pose.mocap]
        for v in mocap:
            address = v.cfg.pose.address or (await v.mock.mocap_address() if v.mock is not None else None)
            await _start_mocap(v, clock, address)
        for v in vehicles:  # one daemon per link: a second nrd on a vehicle's port or device stops here
            if v.cfg.link.connect is not None:
                lock = DaemonLock(v.cfg.link.connect)
                lock.acquire()
                locks.append(lock)
                lock.publish(str(run_dir / v.name))
        # nrd doctor's parameter checks on every vehicle at once (each ticks its own session); a FAIL refuses that
        # vehicle's mission, and the coordinator then lands (here: keeps on the ground) every other one
        await asyncio.gather(*(doctor_preflight(v.cfg, v.session, v.state, clock, v.daemon) for v in vehicles))
        coord = coord_ref["coord"] = _coordinator(fleet, vehicles, planner)
        escalations = [SignalEscalation(v.daemon) for v in vehicles]

        def on_signal(name: str) -> None:
            if coord is not None:
                coord.abort_all(clock.now(), f"operator: {name}")
            for esc in escalations:
                esc(name)

        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
            loop.add_signal_handler(sig, on_signal, sig.name)
        watches = [asyncio.create_task(v.mock.watch(v.daemon)) for v in vehicles if v.mock is not None]
        try:
            await _fly_all(clock, vehicles)
        finally:
            for w in watches:
                w.cancel()
        for v in vehicles:
            if v.mock is not None:
                v.mock.stop()
        for v in vehicles:
            v.summary["transport"] = dict(vars(v.transport.counters)) if hasattr(v.transport, "counters") else {}
            if v.mock is not None:
                v.summary.update(read_truth_log(run_dir / v.name / "truth.csv", v.truth).summary())
                if v.mock.failure is not None:
                    v.summary["embedded_mock"] = v.mock.failure
            v.log.write_summary(v.summary)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
            with contextlib.suppress(Exception):
                loop.remove_signal_handler(sig)
        for v in vehicles:
            if v.mocap_parts is not None:
                with contextlib.suppress(Exception):
                    await v.mocap_parts.source.stop()
        if server is not None:
            await server.close()
        _close(vehicles)
        for lock in locks:
            lock.release()
    summary = fleet_summary(fleet, "fly", dur, plan, coord, vehicles, time.monotonic() - wall0)
    summary["run_dir"] = str(run_dir)
    _write_fleet_summary(run_dir, summary)
    return summary
