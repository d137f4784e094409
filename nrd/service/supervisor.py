"""``nrd serve``: the long-running companion service.  The imperative shell around one :class:`nrd.daemon.Daemon`
per mission.

Always on: the link (HEARTBEAT, TIMESYNC, stream requests), the state cache, the pose relay (a mocap source is
started once and relayed to PX4 all the time), the control socket (:mod:`nrd.service.control`), the service's
own events (``LOG_ROOT/service/events.jsonl`` and the journal).  Between missions a light loop runs at
``service.idle_rate_hz``: it ticks the session, watches the RC offboard switch (:mod:`nrd.service.rc_start`) and
feeds the systemd watchdog; during a mission the daemon's own tick does both (``Daemon.tick_hook``), so WATCHDOG=1
comes only from a loop that runs (sd_notify(3); ``WatchdogSec`` restarts a wedged service).

Rules:

* **Starts**: the switch's rising edge (``service.rc_start``; the mission of ``service.traj`` ...) or
  ``nrd ctl start``.  One mission at a time; a second start is refused with the reason.  With neither, the
  service never arms (the dry-run default).
* **Refusals** (answered to ``nrd ctl``, logged for an RC start): no link; a vehicle found armed or in the air
  (the mission's own preflight rule, nrd.flight.mission; after a restart mid-air the service says so and refuses
  every start until PX4 reports it landed and disarmed); the RC offboard switch present and off (PX4 would take
  the vehicle back at once); less free space on the log root than ``service.min_free_mb``; a bad trajectory,
  controller or a preflight failure.
* **RC starts, whose switch** (#25 row 8): the switch is read from every RC_CHANNELS of the pinned autopilot
  (its ids: the state cache; its UDP address: the transport), each checked against the autopilot's own stream
  (:class:`nrd.service.rc_start.RcStreamCheck`: ``time_boot_ms`` increasing, at the stream's rate, advancing
  with the clock; the debounce on that clock); a reading that is not consistent makes the switch unknown.  Over
  an unsigned UDP link anyone on the network can send those frames: RC starts are refused at start-up there
  unless ``service.rc_start_unsigned_udp`` is true (the reason in ``nrd ctl status``; an edge is then logged as
  a refused start); serial / pty links and signed links (``link.signing_key_file``) are unchanged.
* **Hand-back**: the switch off, or ``nrd ctl abort``, takes the mission's safe path at once (guard
  ``rc_override``: stop commanding, PX4 keeps the vehicle; abort: hold, land, disarm).
* **Stop**: SIGTERM / SIGINT while idle ends the service; during a mission it is the mission's safe path (the
  escalation of :mod:`nrd.app.signals`) and the service ends once the mission has.  SIGUSR1 (``nrd kill``)
  force-disarms a mission in progress.
* READY=1 once the autopilot's HEARTBEAT is seen (the link is up); STATUS= the mode and the last error.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

from nrd.app.signals import SignalEscalation
from nrd.app.wiring import open_log
from nrd.controllers.registry import make_controller
from nrd.daemon import Daemon
from nrd.doctor.probe import ParamReader, preflight_problem
from nrd.flight.mission import already_flying, on_ground
from nrd.flight.preflight import preflight
from nrd.records.flightlog import json_safe
from nrd.service.journal import event_fields, event_priority
from nrd.service.protocol import Request
from nrd.service.rc_start import RcStreamCheck, RcSwitchEdge, switch_value
from nrd.service.rundirs import free_space_problem, rotate
from nrd.trajectories import list_trajectories, make_trajectory, trajectory_aliases

__all__ = ["Service", "ServiceLog", "MissionOrder", "rc_start_refusal"]

#: after the link is up, how long to wait for EXTENDED_SYS_STATE before judging "already flying" from the
#: HEARTBEAT alone (PX4 sends it at 5 Hz on the onboard link), s
_LANDED_STATE_WAIT_S = 2.0
#: a fleet mission held at a gate aborts when its coordinator has sent nothing for this long (it polls every
#: 50 ms: nrd.fleet.remote), s
FLEET_SILENCE_S = 20.0
#: STATUS= at most this often, s
_STATUS_EVERY_S = 1.0
#: an inconsistent RC_CHANNELS stream is logged at most this often, s
_RC_INCONSISTENT_EVERY_S = 5.0


@dataclass(frozen=True)
class MissionOrder:
    """A mission accepted to start: where it came from and what it flies."""

    source: str  # "ctl" | "rc" | "fleet"
    traj: Any
    controller: Any
    duration_s: Optional[float]
    warnings: tuple
    t_accepted: float
    cfg: Any = None  #: a fleet mission's config (mission.return_to path); None: the service's


#: what a fleet's coordinator reads of the last mission (``fleet_state``)
_FLEET_SUMMARY_KEYS = ("outcome", "abort_reason", "landed", "disarmed", "rmse_m", "truth_rmse_m", "max_error_m",
                       "tick_stages_us", "compute_us", "log_dir", "traj", "controller")


class ServiceLog:
    """The service's own events (outside missions): one JSON object per line, flushed at once; rotated at
    ``max_bytes`` to ``events.jsonl.1`` (one generation kept)."""

    def __init__(self, path: Path, max_bytes: int = 10_000_000) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.max_bytes = max_bytes
        self._f = open(self.path, "a", encoding="utf-8")

    def event(self, t: float, kind: str, **fields: Any) -> None:

        line = json.dumps({"t": round(t, 4), "unix": round(time.time(), 3), "kind": kind, **json_safe(fields)},
                          default=str)
        try:
            self._f.write(line + "\n")
            self._f.flush()
            if self._f.tell() > self.max_bytes:
                self._f.close()
                os.replace(self.path, self.path.with_name(self.path.name + ".1"))
                self._f = open(self.path, "a", encoding="utf-8")
        except (OSError, ValueError):
            pass  # a full disk (or a late event after close) must not stop the service: the journal still has it

    def close(self) -> None:
        try:
            self._f.close()
        except OSError:
            pass


class Service:
    """One vehicle's service (module docstring).  Built by :func:`nrd.service.serve.serve`."""

    def __init__(self, cfg, clock, session, state, *, run_root: Path, connect_label: str, vehicle_name: str,
                 notifier, journal, log: ServiceLog, mocap=None, on_progress: Optional[Callable[[str], None]] = None,
                 transport=None, viewer_factory: Optional[Callable[[Any, Any], Any]] = None) -> None:
        self.cfg = cfg
        self.clock = clock
        self.session = session
        self.state = state
        self.run_root = Path(run_root)
        self.connect_label = connect_label
        self.vehicle_name = vehicle_name
        self.notifier = notifier
        self.journal = journal
        self.log = log
        self.mocap = mocap
        self.on_progress = on_progress
        self.transport = transport
        self.viewer_factory = viewer_factory
        s = cfg.service
        self.settings = s
        self.guard_probe = cfg.make_guard()  # reads the RC switch exactly as the mission's guard does
        self.rc = RcSwitchEdge(cfg.guard.rc_switch_threshold_us, s.rc_hysteresis_us, s.rc_debounce_s)
        rc_rate = dict(cfg.link.stream_rates_hz).get("RC_CHANNELS") or 20.0
        self.rc_stream = RcStreamCheck(rate_hz=float(rc_rate))
        self._rc_seen = 0  #: state.rc_received already read
        self._rc_bad = 0  #: inconsistent RC_CHANNELS readings (#25 row 8)
        self._t_rc_bad = -math.inf
        #: why RC-switch starts are refused for this service's life (None: allowed), module docstring
        self.rc_start_refused = rc_start_refusal(cfg, getattr(transport, "kind", None), connect_label)
        self.period_s = 1.0 / s.idle_rate_hz
        self.t_start = clock.now()
        self.ready = False
        self.t_link_up: Optional[float] = None
        self.refusing: Optional[str] = None  #: why every start is refused (a vehicle flying at service start)
        self._boot_check = True
        self.daemon = None
        self.order: Optional[MissionOrder] = None  #: the mission in progress (or about to start)
        self._pending: Optional[MissionOrder] = None
        self.last_summary: Optional[dict] = None
        self.missions = 0
        self.last_error: Optional[str] = None
        self._shutdown: Optional[str] = None
        self._escalate = None
        self._wake = asyncio.Event()

        self._fleet_heard_t = -math.inf  #: the last fleet_* request (a held fleet mission watches it)
        self._fleet_stopped = False
        self.doctor_params = ParamReader()  #: the PX4 parameters nrd doctor's preflight reads, asked while idle
        self._t_status = -math.inf
        self.watchdog_sent = 0

    # --- requests (control socket, RC switch, signals) ----------------------------------------------

    def handle(self, req: Request) -> dict:
        """The control socket's handler: status, start, abort, and a fleet coordinator's fleet_* requests."""
        if req.cmd.startswith("fleet_"):
            self._fleet_heard_t = self.clock.now()
        if req.cmd == "fleet_start":
            self._fleet_stopped = False
        if req.cmd == "status":
            return {"ok": True, **self.status()}
        if req.cmd == "abort":
            return self.abort("nrd ctl abort")
        if req.cmd == "fleet_start":
            return self.start(req, source="fleet")
        if req.cmd.startswith("fleet_"):
            return self._fleet_request(req)
        return self.start(req, source="ctl")

    # --- a fleet's coordinator (nrd.fleet.remote; protocol: nrd.service.protocol) -------------------------

    def _fleet_request(self, req: Request) -> dict:
        """fleet_release / fleet_track / fleet_guard on the mission in progress; fleet_state at any time."""
        if req.cmd == "fleet_state":
            return self.fleet_state()
        d = self.daemon
        if d is None or self.order is None or self.order.source != "fleet":
            return {"ok": False, "error": f"{req.cmd}: no fleet mission in progress (fleet_start one first)"}
        t = self.clock.now()
        mission = d.mission
        if req.cmd == "fleet_release":
            mission.hold_arm = False
            self._event(t, "fleet", what="release", phase=mission.phase)
            return {"ok": True, "phase": mission.phase}
        if req.cmd == "fleet_track":
            if not mission.hold_track or mission.reference is None:
                return {"ok": False, "error": f"fleet_track: the mission is not settling at its start (phase "
                                              f"{mission.phase}); it takes one start time, once"}
            asked = t + (req.t_unix - time.time())
            t_local = max(asked, t)  # never in the past: a late request starts now, not part-way into the ramp
            mission.start_tracking_at(t_local)
            self._event(t, "fleet", what="track", t_local=t_local, late_s=max(0.0, t - asked), phase=mission.phase)
            return {"ok": True, "t_local": t_local, "in_s": t_local - t, "late_s": max(0.0, t - asked)}
        d.request_guard(req.kind, req.reason)
        self._event(t, "fleet", what="guard", kind=req.kind, reason=req.reason)
        return {"ok": True, "phase": mission.phase}

    def fleet_state(self) -> dict:
        """The mission's phase (and how long ago it began), its gates and start point, the pose, both clocks and the
        last mission's summary: what the fleet's coordinator reads every poll."""
        t = self.clock.now()
        d, pose = self.daemon, self.state.pose
        mission = None
        if d is not None:
            m = d.mission
            mission = {"phase": m.phase, "phase_age_s": t - m.t_phase, "outcome": m.outcome,
                       "abort_reason": m.abort_reason, "hold_arm": m.hold_arm, "hold_track": m.hold_track,
                       "start_ned_m": [float(v) for v in m.reference.start_ned_m] if m.reference is not None else None,
                       "stream_before_offboard_s": m.times.stream_before_offboard_s, "settle_s": m.times.settle_s,
                       "fleet": self.order is not None and self.order.source == "fleet"}
        last = self.last_summary or {}
        return {"ok": True, "t_unix": time.time(), "t_local": t, "missions": self.missions,
                "pending": self._pending is not None, "mission": mission,
                "pose": None if pose is None else {"pos_ned_m": [float(v) for v in pose.pos_ned_m],
                                                    "vel_ned_mps": [float(v) for v in pose.vel_ned_mps],
                                                    "age_s": t - pose.t_recv},
                "last_summary": {k: last.get(k) for k in _FLEET_SUMMARY_KEYS} if last else None,
                "error": self.last_error}

    def start(self, req: Request, *, source: str) -> dict:
        """Accept a mission or refuse it with the reason (module docstring)."""
        t = self.clock.now()
        problem = self._start_problem(t, source)
        if problem is None:
            try:
                order = self._fleet_order(req, t) if source == "fleet" else self._order(req, source, t)
            except ValueError as exc:  # ConfigError, PreflightError, an unknown trajectory
                problem = str(exc)
        if problem is not None:
            self._event(t, "start_refused", source=source, reason=problem)
            return {"ok": False, "error": problem}
        self._pending = order
        self._wake.set()
        self._event(t, "start_accepted", source=source, traj=order.traj.name, controller=order.controller.name,
                    duration_s=order.duration_s, warnings=list(order.warnings))
        return {"ok": True, "started": {"traj": order.traj.name, "controller": order.controller.name,
                                        "duration_s": order.duration_s, "source": source,
                                        "warnings": list(order.warnings)}}

    def _start_problem(self, t: float, source: str) -> Optional[str]:

        if self._shutdown is not None:
            return f"the service is stopping ({self._shutdown})"
        busy = self.order or self._pending
        if busy is not None:
            d = self.daemon
            phase = d.mission.phase if d is not None else "starting"
            return (f"a mission is in progress ({busy.traj.name} with {busy.controller.name}, phase {phase}, started "
                    f"by {busy.source} {t - busy.t_accepted:.1f} s ago); one at a time: `nrd ctl abort` first, or "
                    "wait for it to land")
        if not self.ready or self.state.target is None:
            return (f"no autopilot HEARTBEAT yet on {self.connect_label}: check the link (cable, baud rate, "
                    "--connect); `nrd ctl status` shows it")
        hb_age = self.state.age("heartbeat", t)
        if not hb_age <= self.cfg.guard.heartbeat_timeout_s:
            return f"the link is down: the last autopilot HEARTBEAT is {hb_age:.1f} s old on {self.connect_label}"
        if self.refusing is not None:
            return self.refusing
        flying = already_flying(self.state)
        if flying is not None and not self.cfg.mission.takeover:
            mode = self.state.mode_name or "unknown"
            return (f"the vehicle is {flying} (mode {mode}): nrd flies only a vehicle it arms itself; land and "
                    "disarm it first (or set mission.takeover: true)")
        switch = self.guard_probe.rc_switch_us(t, self.state)
        if source in ("ctl", "fleet") and switch is not None and switch < self.cfg.guard.rc_switch_threshold_us:
            return (f"the RC offboard switch (channel {self.cfg.guard.rc_offboard_channel}) reads {switch:.0f} us, "
                    "off: PX4 would take the vehicle back at once; the pilot starts with the switch (it flies "
                    f"service.traj {self.settings.traj})")

        doctor = preflight_problem(self.cfg, self.state, t, self.doctor_params)  # PX4's parameters: FAIL refuses
        if doctor is not None:
            return doctor
        return free_space_problem(self.run_root, self.settings.min_free_mb)

    def _order(self, req: Request, source: str, t: float) -> MissionOrder:

        names = list_trajectories() + sorted(trajectory_aliases())
        name = req.traj or self.settings.traj
        if name not in names:
            raise ValueError(f"unknown trajectory {name!r}; choose one of {', '.join(names)}")
        traj = make_trajectory(name, period_s=req.period_s)
        duration = req.duration_s
        warnings = preflight(self.cfg, traj, duration or self.cfg.mission.default_duration_s)
        controller = make_controller(req.controller or self.cfg.loop.controller, self.cfg)
        return MissionOrder(source, traj, controller, duration, tuple(warnings), t)

    def _fleet_order(self, req: Request, t: float) -> MissionOrder:
        """A fleet's mission: the placed trajectory (nrd.fleet.formation), returning along its path."""
        from nrd.fleet.formation import placed_trajectory

        try:
            traj = placed_trajectory(req.placement)
        except (TypeError, KeyError) as exc:
            raise ValueError(f"the placement is not valid ({exc}); nrd fleet sends one per vehicle") from None
        cfg = dataclasses.replace(self.cfg, mission=dataclasses.replace(self.cfg.mission, return_to="path"))
        warnings = preflight(cfg, traj, req.duration_s or cfg.mission.default_duration_s)
        controller = make_controller(req.controller or cfg.loop.controller, cfg)
        return MissionOrder("fleet", traj, controller, req.duration_s, tuple(warnings), t, cfg)

    def abort(self, reason: str) -> dict:
        """The mission in progress takes its safe path now (hold, land, disarm); nothing to abort is an error."""
        t = self.clock.now()
        if self._pending is not None and self.daemon is None:
            order, self._pending = self._pending, None
            self._event(t, "abort", reason=reason, what=f"{order.traj.name} before it started")
            return {"ok": True, "aborted": "the mission had not started yet; nothing was sent"}
        if self.daemon is None:
            return {"ok": False, "error": "no mission in progress; nothing to abort (`nrd ctl status` shows the state)"}
        self.daemon.request_stop(reason)
        self._event(t, "abort", reason=reason, phase=self.daemon.mission.phase)
        return {"ok": True, "aborted": f"safe path from phase {self.daemon.mission.phase}: hold, land, disarm"}

    def signal(self, name: str) -> None:
        """SIGTERM / SIGINT / SIGUSR1 (module docstring)."""
        t = self.clock.now()
        self._event(t, "signal", signal=name, mission=self.daemon is not None)
        if self.daemon is not None and self._escalate is not None:
            self._escalate(name)
            if name != "SIGUSR1":
                self._shutdown = self._shutdown or f"{name} received"
            return
        if name == "SIGUSR1":
            return  # nothing is flying: a kill has nothing to do
        self._pending = None
        self._shutdown = f"{name} received"
        self._wake.set()

    # --- the loop -------------------------------------------------------------------------------------

    async def run(self) -> dict:
        """Until a stop signal: idle ticks, and each accepted mission flown to its end.  The last summary."""
        clock = self.clock
        self.notifier.status(f"waiting for the autopilot's HEARTBEAT on {self.connect_label}")
        self._event(clock.now(), "service_start", connect=self.connect_label, pid=os.getpid(),
                    rc_start=self.settings.rc_start, run_root=str(self.run_root))
        if self.rc_start_refused is not None:
            self._event(clock.now(), "rc_start_refused", reason=self.rc_start_refused)
        t_next = clock.now()
        while self._shutdown is None:
            if self._pending is not None:
                await self._fly(self._pending)
                t_next = clock.now()
                continue
            await clock.sleep_until(t_next, wake=self._wake)
            t = clock.now()
            self._idle_tick(t)
            t_next += self.period_s
            if t_next < clock.now():  # late (a stall): no burst of catch-up ticks
                t_next = clock.now() + self.period_s
        self.notifier.stopping(f"stopping: {self._shutdown}")
        self._event(clock.now(), "service_stop", reason=self._shutdown, missions=self.missions)
        return self.last_summary or {}

    def _idle_tick(self, t: float) -> None:
        self.session.tick(t)
        self._drain(t)
        self._watch_vehicle(t)
        self.doctor_params.tick(t, self.session, self.state)  # PARAM_REQUEST_READ until answered (nrd.doctor)
        self._watch_switch(t, idle=True)
        self.notifier.watchdog(t)
        self._status_line(t)

    def _mission_tick(self, t: float) -> None:
        """The daemon's per-tick hook: the watchdog from its loop; the switch keeps being read (its edges during a
        mission start nothing: the guard's rc_override owns the hand-back)."""
        self._watch_switch(t, idle=False)
        self.notifier.watchdog(t)
        self._status_line(t)
        self._watch_fleet(t)

    def _watch_fleet(self, t: float) -> None:
        """A fleet mission still held at a gate (on the ground, or settling at its start) whose coordinator has been
        silent for FLEET_SILENCE_S takes its safe path: nobody is left to release it.  Once tracking it flies its
        mission on its own (its guard, PX4's failsafes), as any mission."""
        d, order = self.daemon, self.order
        if d is None or order is None or order.source != "fleet" or self._fleet_stopped:
            return
        m = d.mission
        if (m.hold_arm or m.hold_track) and not m.finished and t - self._fleet_heard_t > FLEET_SILENCE_S:
            self._fleet_stopped = True
            why = f"fleet: the coordinator went silent for {FLEET_SILENCE_S:g} s while the mission was held"
            d.request_stop(why)
            self._event(t, "fleet", what="coordinator_silent", reason=why, phase=m.phase)

    def _drain(self, t: float) -> None:
        for t_ev, kind, fields in self.session.drain_events():
            self._event(t_ev, "link", event=kind, **fields)
        for st in self.state.drain_statustexts(t):
            self._event(st.t_recv, "statustext", severity=st.severity, text=st.text)
        foreign = getattr(self.state, "foreign", None)
        if foreign is not None:
            for key, n, new in foreign.drain(t):
                self._event(t, "foreign", sender=key, messages=n, new=new)

    def _watch_vehicle(self, t: float) -> None:

        st = self.state
        if not self.ready and st.target is not None and st.heartbeat is not None:
            self.ready = True
            self.t_link_up = t
            self._event(t, "link_up", target=list(st.target), mode=st.mode_name)
            self.notifier.ready(self._status_text(t))
        if self.ready and self._boot_check and (st.landed_state is not None
                                                or t - self.t_link_up >= _LANDED_STATE_WAIT_S):
            self._boot_check = False
            flying = already_flying(st)
            if flying is not None and not self.cfg.mission.takeover:
                self.refusing = (f"the vehicle was already {flying} (mode {st.mode_name}) when this service started "
                                 "(a restart mid-air?): nrd will not command it; the pilot or PX4 must land and "
                                 "disarm it, then missions are allowed again")
                self.last_error = self.refusing
                self._event(t, "refusing", reason=self.refusing)
        if (self.refusing is not None and st.heartbeat is not None and not st.heartbeat.armed and on_ground(st)
                and _held(st, "armed_evidence", False, t) and _held(st, "landed_evidence", True, t)):
            # held over time (nrd.telemetry.evidence), not one message: a forged "disarmed, on the ground" pair
            # must not re-allow missions on a vehicle still in the air (#25)
            self._event(t, "refusing_cleared", reason="PX4 reports the vehicle landed and disarmed, consistently")
            self.refusing = None

    def _watch_switch(self, t: float, *, idle: bool) -> None:
        """Every new RC_CHANNELS of the autopilot, in order, through the stream check and the edge detector (on
        the autopilot's own clock); RC absent or stale: unknown (module docstring)."""
        st = self.state
        if self.guard_probe.rc_switch_us(t, st) is None:
            self.rc.update(t, None)
        received = getattr(st, "rc_received", 0)
        recent = getattr(st, "rc_recent", ())
        new = received - self._rc_seen
        self._rc_seen = received
        if new <= 0:
            return
        readings = list(recent)[-new:]
        if new > len(readings):  # more arrived between two ticks than are kept: a burst, not PX4's stream
            self._rc_inconsistent(t, f"{new} RC_CHANNELS between two {self.period_s * 1e3:.0f} ms ticks")
        channel = self.cfg.guard.rc_offboard_channel
        for boot_ms, rc in readings:
            problem = self.rc_stream.check(rc.t_recv if hasattr(rc, "t_recv") else rc[1], boot_ms)
            if problem is not None:
                self._rc_inconsistent(t, problem)
                continue
            values = rc.channels_us if hasattr(rc, "channels_us") else rc[0]
            edge = self.rc.update(boot_ms / 1000.0, switch_value(values, channel))
            if edge is not None:
                self._on_edge(t, edge, idle)

    def _rc_inconsistent(self, t: float, problem: str) -> None:
        self.rc.reset()
        self._rc_bad += 1
        if t - self._t_rc_bad >= _RC_INCONSISTENT_EVERY_S:
            self._t_rc_bad = t
            self._event(t, "rc_inconsistent", reason=problem, readings=self._rc_bad,
                        note="the switch reads unknown until the autopilot's own stream shows off, then on")

    def _on_edge(self, t: float, edge: str, idle: bool) -> None:
        self._event(t, "rc_switch", edge=edge, state=self.rc.state)
        if edge == "start" and idle and self.settings.rc_start and self._pending is None:
            if self.rc_start_refused is not None:
                self._event(t, "start_refused", source="rc", reason=self.rc_start_refused)
                return
            s = self.settings
            self.start(Request("start", s.traj, s.controller, s.period_s, s.duration_s), source="rc")

    # --- one mission ------------------------------------------------------------------------------------

    async def _fly(self, order: MissionOrder) -> None:

        cfg, clock = order.cfg or self.cfg, self.clock
        self._pending = None
        try:
            log = open_log(order.traj.name, order.controller.name, self.run_root, clock, background=True)
        except OSError as exc:  # the log root unwritable (full, read-only): nothing was sent; the service stays up
            self.last_error = f"{order.traj.name}: not started: {exc}"
            self._event(clock.now(), "start_failed", source=order.source, reason=str(exc))
            return
        self.order = order
        viewer = self.viewer_factory(order.traj, order.duration_s) if self.viewer_factory is not None else None
        summary: dict = {}
        try:
            daemon = Daemon(cfg, order.traj, order.controller, clock, self.session, self.state, cfg.make_guard(), log,
                            duration_s=order.duration_s, on_progress=self.on_progress, viewer=viewer)
            daemon.summary_extra = {"vehicle": self.vehicle_name, "mode": "serve", "started_by": order.source,
                                    "warnings": list(order.warnings), "connect": self.connect_label}
            daemon.tick_hook = self._mission_tick
            daemon.event_hook = self._journal_mission_event
            if order.source == "fleet":  # the fleet's gates: released by fleet_release / fleet_track
                daemon.mission.hold_arm = daemon.mission.hold_track = True
            if self.mocap is not None:
                daemon.mocap_source, daemon.vision_relay = self.mocap.source, self.mocap.relay
            self.daemon = daemon
            self._escalate = SignalEscalation(daemon)
            self._event(clock.now(), "mission_start", source=order.source, traj=order.traj.name,
                        controller=order.controller.name, log_dir=str(log.run_dir))
            summary = await daemon.run()
            if self.transport is not None:
                summary["transport"] = dataclasses.asdict(self.transport.counters)
            log.write_summary(summary)
        except Exception as exc:
            self.last_error = f"the mission crashed: {type(exc).__name__}: {exc}"
            self._event(clock.now(), "error", error=self.last_error)
            raise
        finally:
            log.close()
            if viewer is not None:
                viewer.close()
            self.daemon = None
            self._escalate = None
            self.order = None
            self.missions += 1
        self.last_summary = summary
        reason = summary.get("abort_reason")
        if summary.get("outcome") != "completed":
            self.last_error = f"{order.traj.name}: {summary.get('outcome')} ({reason})"
        self._event(clock.now(), "mission_end", outcome=summary.get("outcome"), reason=reason,
                    rmse_m=summary.get("rmse_m"), landed=summary.get("landed"), disarmed=summary.get("disarmed"),
                    log_dir=str(log.run_dir))
        deleted = rotate(self.run_root, keep_runs=self.settings.keep_runs, max_total_mb=self.settings.max_log_mb,
                         protect=(log.run_dir,))
        if deleted:
            self._event(clock.now(), "rotated", deleted=[str(p) for p in deleted])

    # --- status ------------------------------------------------------------------------------------

    def status(self) -> dict:
        """What ``nrd ctl status`` shows: link, mode, armed and landed state, pose health, mission, last summary."""
        t = self.clock.now()
        st = self.state
        hb = st.heartbeat
        hb_age = st.age("heartbeat", t)
        pose = st.pose
        health = getattr(st, "pose_health", None)
        health_summary = None
        if health is not None and hasattr(health, "summary"):
            try:
                health_summary = health.summary()
            except Exception:  # a status query must never fail on a field
                health_summary = None
        switch = self.guard_probe.rc_switch_us(t, st)
        d = self.daemon
        mission = None
        if self.order is not None:
            o = self.order
            mission = {"traj": o.traj.name, "controller": o.controller.name, "source": o.source,
                       "phase": d.mission.phase if d is not None else "starting",
                       "t_s": round(t - o.t_accepted, 2),
                       "log_dir": str(d.log.run_dir) if d is not None else None,
                       "abort_reason": d.mission.abort_reason if d is not None else None}
        last = None
        if self.last_summary:
            keys = ("traj", "controller", "outcome", "abort_reason", "rmse_m", "landed", "disarmed", "log_dir",
                    "started_by", "duration_s")
            last = {k: self.last_summary.get(k) for k in keys if k in self.last_summary}
        battery = st.battery
        return {
            "service": {"pid": os.getpid(), "uptime_s": round(t - self.t_start, 1), "connect": self.connect_label,
                        "ready": self.ready, "rc_start": self.settings.rc_start,
                        "rc_start_refused": self.rc_start_refused, "rc_inconsistent": self._rc_bad,
                        "missions": self.missions,
                        "refusing": self.refusing, "last_error": self.last_error,
                        "watchdog_s": self.notifier.watchdog_interval_s},
            "link": {"up": bool(self.ready and hb_age <= self.cfg.guard.heartbeat_timeout_s),
                     "heartbeat_age_s": None if not math.isfinite(hb_age) else round(hb_age, 2),
                     "target": list(st.target) if st.target is not None else None},
            "vehicle": {"mode": st.mode_name, "armed": None if hb is None else bool(hb.armed),
                        "landed_state": None if st.landed_state is None else st.landed_state.name,
                        "battery_pct": None if battery is None else battery.remaining_pct},
            "pose": {"source": st.pose_source, "age_ms": None if pose is None else round(st.age("pose", t) * 1e3, 1),
                     "rate_hz": round(st.rate_hz("pose", t), 1), "health": health_summary,
                     "mocap": None if self.mocap is None else self.cfg.pose.source,
                     "relay": None if self.mocap is None or self.mocap.relay is None else self.mocap.relay.stats()},
            "rc": {"present": switch is not None, "switch_us": switch, "switch": self.rc.state,
                   "channel": self.cfg.guard.rc_offboard_channel},
            "mission": mission,
            "last_mission": last,
        }

    def _status_text(self, t: float) -> str:
        st = self.state
        if not self.ready:
            return f"waiting for the autopilot's HEARTBEAT on {self.connect_label}"
        hb = st.heartbeat
        armed = "armed" if hb is not None and hb.armed else "disarmed"
        parts = [f"PX4 {st.mode_name or '?'} {armed}"]
        if self.order is not None:
            phase = self.daemon.mission.phase if self.daemon is not None else "starting"
            parts.append(f"mission {self.order.traj.name} {phase}")
        else:
            parts.append("idle")
        if self.refusing is not None:
            parts.append("refusing: vehicle flying at service start")
        elif self.last_error:
            parts.append(f"last error: {self.last_error}")
        return "; ".join(parts)

    def _status_line(self, t: float) -> None:
        if t - self._t_status >= _STATUS_EVERY_S:
            self._t_status = t
            self.notifier.status(self._status_text(t))

    # --- events ---------------------------------------------------------------------------------------

    def _event(self, t: float, kind: str, **fields: Any) -> None:
        self.log.event(t, kind, **fields)
        self._journal(t, kind, fields)
        if self.on_progress is not None and kind not in ("link", "foreign", "statustext"):
            detail = ", ".join(f"{k}={v}" for k, v in fields.items() if v not in (None, [], ""))
            self.on_progress(f"[service] {kind}" + (f": {detail}" if detail else ""))

    def _journal(self, t: float, kind: str, fields: dict) -> None:
        if not getattr(self.journal, "enabled", False):
            return

        text = fields.get("reason") or fields.get("text") or fields.get("phase") or fields.get("what") or ""
        self.journal.send(f"{kind}: {text}" if text else kind, event_priority(kind, fields),
                          **event_fields(kind, fields))

    def _journal_mission_event(self, t: float, kind: str, fields: dict) -> None:
        if kind in ("command", "link", "foreign", "controller"):
            return  # events.jsonl has them; the journal gets what an operator reads
        order = self.order
        self._journal(t, kind, {**fields, "mission": order.traj.name if order is not None else None})


def rc_start_refusal(cfg, transport_kind: Optional[str], connect_label: str) -> Optional[str]:
    """Why RC-switch starts are refused on this link, or None (module docstring: unsigned UDP needs
    ``service.rc_start_unsigned_udp``).  The link's kind: the transport's, else read from ``connect_label``."""
    s = cfg.service
    if not s.rc_start or s.rc_start_unsigned_udp or cfg.link.signing_key_file is not None:
        return None
    kind = transport_kind
    if kind is None:
        kind = "udp" if any(p in connect_label for p in ("udpin:", "udpout:", "udp:")) else "serial"
    if not str(kind).startswith("udp"):
        return None
    return (f"RC-switch starts are refused: {connect_label} is an unsigned UDP link, where any program on the "
            "network can send RC_CHANNELS with the autopilot's ids; sign the link (link.signing_key_file, `nrd "
            "keygen`) or set service.rc_start_unsigned_udp: true to accept that; `nrd ctl start` still works")


def install_signal_handlers(service: Service, loop: asyncio.AbstractEventLoop) -> list:
    """SIGINT, SIGTERM, SIGUSR1 -> :meth:`Service.signal`; the signals installed (to remove them)."""
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)
    for sig in sigs:
        loop.add_signal_handler(sig, service.signal, sig.name)
    return list(sigs)


def _held(state, name: str, value, t: float) -> bool:
    """``state.<name>`` (a :class:`nrd.telemetry.evidence.HeldValue`) holds ``value`` at ``t``; a state without
    one (a test double): True, the latest message alone decides as before."""
    ev = getattr(state, name, None)
    return True if ev is None else ev.believed(t) == value
