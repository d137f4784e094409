"""The companion daemon's tick loop: one task, fixed rate, absolute deadlines, injected clock.

Each tick (``loop.rate_hz``, 100 Hz default):

1. the link session sends what is due (HEARTBEAT, TIMESYNC, stream requests,
   command retries); received bytes were already fed to it by the transport; what
   it and the autopilot reported since the last tick (command results, stream
   refusals, STATUSTEXT) goes to events.jsonl;
2. the mission advances (:mod:`nrd.flight.mission`);
3. the safety guard checks the vehicle, independently of the controller
   (:mod:`nrd.flight.guard`, the one keeper of guard events and overrun counts);
   an event switches the mission to its safe path;
4. while the mission streams, the controller (:mod:`nrd.controllers`, through the
   :class:`~nrd.controllers.base.Controller` contract) computes the setpoint, the
   guard validates it (never sends NaN or out-of-range), and it is sent;
5. then the session sends what is due (HEARTBEAT, TIMESYNC, stream requests,
   command retries: never before the setpoint), and what it and the autopilot
   reported since the last tick (command results, stream refusals, STATUSTEXT)
   goes to events.jsonl;
6. one row goes to the flight log (:mod:`nrd.daemon.log_rows`), the metrics
   (:mod:`nrd.daemon.metrics`) and the live view.

Tracking error: the received pose against the reference at the time that pose
describes, mapped by the pose's own source (``VehicleState.pose_time_s``; PX4: its stamp
via TIMESYNC, or its receive time minus half the round trip), as a motion-capture log compares them.

The mission clock: the reference runs on the mission's time (:meth:`nrd.flight.mission.Mission.reference_time`,
:mod:`nrd.flight.clock_hold`), the local clock held while the autopilot's clock stands still.  The controller gets
that time and its step (0 while held), and sees the vehicle through :class:`MissionClockVehicle` (a pose's time
mapped onto it), so the reference, the pose ages and the command history share one clock; the guard gets the
autopilot's lag (``clock_stall`` beyond ``guard.max_clock_stall_s``).  With nothing held every time is the local
one, bit for bit.

Schedules: ``deadline`` wakes at t0 + k * period (an overrun skips deadlines when
more than 5 periods behind, rather than bursting); ``pose`` wakes on each new
pose or 2 periods after the last tick (watchdog), and its 'jitter' is the wake-up
delay after the pose's receive time (or the watchdog deadline).  Nothing in the
loop waits on I/O: the only await is the clock's ``sleep_until``.
"""

from __future__ import annotations

import gc
import math
import sys
import time
from typing import Callable, Optional

from nrd.controllers.registry import make_controller
from nrd.core.clock import Wake
from nrd.core.quantiles import BoundedQuantiles
from nrd.daemon.log_rows import tick_row
from nrd.daemon.metrics import FlightMetrics
from nrd.daemon.stages import LOG, STAGES, VIEWER
from nrd.daemon.summary import flight_summary
from nrd.flight.mission import Mission, MissionTimes, Phase
from nrd.link.mavlink_ids import FORCE_DISARM_MAGIC, MAV_SEVERITY_NAMES, MavCmd
from nrd.records.ticks_schema import LOG_COLUMNS
from nrd.trajectories.base import output_at

#: at most this long after the mission ends, the loop keeps reading the link until PX4's armed / landed state is held
#: over time (nrd.telemetry.evidence: 1.1-2.1 s after a change at PX4's 1 Hz HEARTBEAT), s
EVIDENCE_WAIT_S = 2.5

__all__ = ["Daemon", "MissionClockVehicle", "mission_times"]


def mission_times(cfg, duration_s: Optional[float]) -> MissionTimes:
    """The mission's phase durations from ``cfg`` (``mission``, ``link``); ``duration_s`` None: the default."""
    m, ln = cfg.mission, cfg.link
    return MissionTimes(stream_before_offboard_s=m.stream_before_offboard_s,
                        command_timeout_s=ln.command_timeout_s * (ln.command_retries + 1) + 0.5,
                        takeoff_duration_s=m.takeoff_duration_s, settle_s=m.settle_s,
                        duration_s=duration_s if duration_s is not None else m.default_duration_s,
                        return_duration_s=m.return_duration_s, return_along_path=m.return_to == "path",
                        land_timeout_s=m.land_timeout_s,
                        link_timeout_s=m.autopilot_wait_s, pose_timeout_s=m.pose_wait_s)


class MissionClockVehicle:
    """The vehicle-state cache as a controller sees it on the mission clock: ``pose_time_s`` mapped by
    ``reference_time`` (local -> mission time); everything else is the cache's own."""

    __slots__ = ("_vehicle", "_to_mission")

    def __init__(self, vehicle, reference_time: Callable[[float], float]) -> None:
        self._vehicle = vehicle
        self._to_mission = reference_time

    def __getattr__(self, name):
        return getattr(self._vehicle, name)

    def pose_time_s(self, pose=None, default_latency_s: float = 0.0) -> float:
        return self._to_mission(self._vehicle.pose_time_s(pose, default_latency_s))


def _json_float(v: float):
    return None if isinstance(v, float) and not math.isfinite(v) else v


class Daemon:
    """Wires session, vehicle state, mission, guard, controller and log on one clock.

    ``controller``: a :class:`~nrd.controllers.base.Controller`, or a registered name to build one from ``cfg``.
    """

    def __init__(self, cfg, traj, controller, clock, session, vehicle, guard, log, *,
                 duration_s: Optional[float] = None, perf_counter: Callable[[], float] = time.perf_counter,
                 on_progress: Optional[Callable[[str], None]] = None, viewer=None):
        self.cfg = cfg
        self.traj = traj
        self.clock = clock
        self.session = session
        self.vehicle = vehicle
        self.guard = guard
        self.log = log
        self.perf = perf_counter
        self.times = mission_times(cfg, duration_s)
        self.mission = Mission(traj, self.times, self._command, takeover=bool(getattr(cfg.mission, "takeover", False)))
        self.controller = make_controller(controller, cfg) if isinstance(controller, str) else controller
        self.controller_name = self.controller.name
        self.timesync = getattr(session, "timesync", None)
        self.controller.bind_timesync(self.timesync)
        prepare = getattr(self.controller, "prepare", None)  # optional (nrd.controllers.base): before any tick
        if prepare is not None:
            prepare(traj)
        self._vehicle_on_mission_clock = MissionClockVehicle(vehicle, self.mission.reference_time)
        self._tau = 0.0  # the mission time of the tick being run
        self.period_s = 1.0 / cfg.loop.rate_hz
        self.schedule = cfg.loop.schedule
        self.metrics = FlightMetrics(viewer=viewer is not None, transient_s=cfg.mission.transient_s)
        self.viewer = viewer  # optional live view: on_tick(t, row) / on_event(t, kind, fields) / close()
        self.on_progress = on_progress
        self.pose_event: Optional[Wake] = None  # set by notify_received() on a new pose (schedule 'pose')
        self._overran = False  # the last tick overran its period (the guard counts)
        self._stop_reason: Optional[str] = None
        self._kill = False
        self._land_reason: Optional[str] = None
        self._guard_requests: list[tuple[str, str]] = []  # (kind, reason) from outside the loop (a fleet's guard)
        self._last_mode = None
        self._last_phase = None
        self._poses_seen = 0
        self._c2s_ms = math.nan
        self._stages = [0.0] * len(STAGES)
        self.capture_to_send_ms = BoundedQuantiles()  #: per setpoint: the pose's capture (its source's mapping) to the wire
        #: called on tracking ticks after the transient with (time the pose describes, reference position): the shell
        #: compares the reference with a simulator's truth there (the RMSE against truth, not against the measurement)
        self.truth_probe: Optional[Callable[[float, tuple], None]] = None
        self.summary_extra: dict = {}  # the shell's fields (vehicle, mode, connect, ...), in every checkpoint too
        #: the shell's per-tick call after the tick's work (``nrd serve``: the systemd watchdog, the RC switch)
        self.tick_hook: Optional[Callable[[float], None]] = None
        #: the shell's copy of every event (``nrd serve``: the journal)
        self.event_hook: Optional[Callable[[float, str, dict], None]] = None
        self._checkpoint_phase: Optional[str] = None
        self._mission_drained = 0  # mission.events already in events.jsonl
        self._t_start = 0.0
        self._wall_start = 0.0
        self._log_degraded: Optional[dict] = None  # the flight log's first write failure, once seen

    # --- external requests (signals) --------------------------------------------------------

    def request_stop(self, reason: str) -> None:
        self._stop_reason = reason

    def request_kill(self) -> None:
        self._kill = True

    def request_land(self, reason: str) -> None:
        """Land now (the operator's second stop signal): the guard's ``operator_land``, no hold first."""
        self._land_reason = reason

    def request_guard(self, kind: str, reason: str) -> None:
        """Raise guard event ``kind`` (:data:`nrd.flight.guard.ACTIONS`: ``separation``, ``fleet_abort``) at the
        next tick, as if the guard had found it: a fleet's coordinator (nrd.fleet.coordinator) lands this vehicle."""
        self._guard_requests.append((kind, reason))

    def notify_received(self) -> None:
        """Called by the shell after received bytes were fed to the session: wakes a pose-scheduled loop."""
        n = self.vehicle.counters.get("poses", 0)
        if n != self._poses_seen:
            self._poses_seen = n
            if self.pose_event is not None:
                self.pose_event.set()

    def _command(self, command: int, *params: float):
        self._event(self.clock.now(), "command", command=command, params=[_json_float(p) for p in params])
        force = command == MavCmd.COMPONENT_ARM_DISARM and len(params) > 1 and params[1] == FORCE_DISARM_MAGIC
        return self.session.command(command, *params, supersede=force)  # the kill path never waits behind an arm

    # --- the loop ------------------------------------------------------------------------------

    async def run(self) -> dict:
        """The mission from the first tick to the summary.  For its length the heap that exists at its start is
        out of the garbage collector's full scans (``gc.freeze()``, ``gc.unfreeze()`` at the end, also on an
        exception): a full collection visits every tracked object, and in a process with a large heap (a pytest
        worker, a long-lived service) one took 376 ms and stopped the setpoint stream (``command_gap``); the objects
        the flight itself makes are collected as usual.  No ``gc.collect()`` first: in such a heap it is the same
        full scan, before every mission (the garbage frozen with the heap waits for the unfreeze: one flight's)."""
        gc.freeze()
        try:
            return await self._run()
        finally:
            gc.unfreeze()

    async def _run(self) -> dict:
        clock = self.clock
        t_start = self._t_start = clock.now()
        wall_start = self._wall_start = time.monotonic()
        if self.schedule == "pose":
            await self._run_pose_scheduled()
        else:
            await self._run_deadlines(t_start)
        for _ in range(3):  # let the last commands leave and their acknowledgements arrive
            await clock.sleep_until(clock.now() + self.period_s)
            self.session.tick(clock.now())
            self._drain_link(clock.now())
        t_end = clock.now() + EVIDENCE_WAIT_S
        while self._evidence_pending(clock.now()) and clock.now() < t_end:
            await clock.sleep_until(clock.now() + self.period_s)  # the summary's armed / landed: PX4's held word
            self.session.tick(clock.now())
            self._drain_link(clock.now())
        self._drain_mission_events()
        return {**flight_summary(self, clock.now() - t_start, time.monotonic() - wall_start), **self.summary_extra}

    def _evidence_pending(self, t: float) -> bool:
        """A mission that ended before PX4's armed state (and landed state, where streamed) was held over time
        (:mod:`nrd.telemetry.evidence`; a refusal on the ground ends at PX4's first HEARTBEAT) while the link is
        alive: the summary waits for it rather than report a disarm PX4 has not said consistently (#25)."""
        v = self.vehicle
        if not float(v.age("heartbeat", t)) <= 1.5:
            return False
        pending = [getattr(v, "armed_evidence", None)]
        if getattr(v, "landed", None) is not None:
            pending.append(getattr(v, "landed_evidence", None))
        return any(ev is not None and ev.believed(t) is None for ev in pending)

    async def _run_deadlines(self, t_start: float) -> None:
        clock = self.clock
        k = 0  # deadlines t_start + k * period: absolute, no accumulated rounding
        t_next = t_start
        while not self.mission.finished:
            await clock.sleep_until(t_next)
            t = clock.now()
            self._tick(t, (t - t_next) * 1000.0)
            k += 1
            t_next = t_start + k * self.period_s
            now = clock.now()
            self._overran = now > t_next
            if now > t_next + 5 * self.period_s:  # far behind: skip deadlines rather than burst
                k = int((now - t_start) / self.period_s) + 1
                t_next = t_start + k * self.period_s

    async def _run_pose_scheduled(self) -> None:
        clock = self.clock
        self.pose_event = Wake()
        t_last = clock.now()
        while not self.mission.finished:
            deadline = t_last + 2.0 * self.period_s  # > the 16 ms pose gaps of PX4's 8 ms grid at 100 Hz
            await clock.sleep_until(deadline, wake=self.pose_event)
            t = clock.now()
            pose = self.vehicle.pose
            woke_on_pose = pose is not None and pose.t_recv > t_last and t < deadline
            self._tick(t, (t - (pose.t_recv if woke_on_pose else deadline)) * 1000.0)
            self._overran = clock.now() - t > self.period_s
            t_last = t

    def _tick(self, t: float, jitter_ms: float) -> None:
        perf = self.perf
        c0 = perf()
        v = self.vehicle
        mission = self.mission
        if self._kill:
            self._kill = False
            self._guard_event(t, self.guard.kill(t, "force disarm requested (nrd kill / signal)", phase=mission.phase))
        if self._stop_reason is not None:
            mission.request_stop(t, self._stop_reason)
            self._event(t, "stop", reason=self._stop_reason)
            self._stop_reason = None
        if self._land_reason is not None:
            self._guard_event(t, self.guard.trigger(t, "operator_land", self._land_reason, phase=mission.phase))
            self._land_reason = None
        while self._guard_requests:
            kind, why = self._guard_requests.pop(0)
            self._guard_event(t, self.guard.trigger(t, kind, why, phase=mission.phase))
        mission.step(t, v)
        self._drain_mission_events()
        if self.on_progress is not None and mission.phase != self._last_phase:
            self._last_phase = mission.phase
            note = f" ({mission.abort_reason})" if mission.abort_reason and mission.phase in ("done", "land", "hold") else ""
            self.on_progress(f"[{t:7.2f} s] {mission.phase}{note}")
        ref = mission.reference
        pose = v.pose
        airborne = mission.flying  # airborne phases, and a takeover's hold before OFFBOARD
        tau = self._tau = mission.reference_time(t)  # the mission clock (t itself unless the autopilot stalled)
        # the reference at the time the pose describes: the tracking error compares like with like
        t_ref = min(v.pose_time_s(pose), t) if pose is not None else t
        r_now = output_at(ref, max(mission.reference_time(t_ref), 0.0)) if airborne else None  # (x, y, z, yaw)
        err = math.nan
        if r_now is not None and pose is not None:
            p, rp = pose.pos_ned_m, r_now
            err = math.sqrt((p[0] - rp[0]) ** 2 + (p[1] - rp[1]) ** 2 + (p[2] - rp[2]) ** 2)
        c2 = perf()
        if mission.phase in Phase.STREAMING and mission.outcome is None:
            ev = self.guard.check(t, v, phase=mission.phase, tracking_error_m=err, overrun=self._overran,
                                  expect_offboard=mission.phase in Phase.AIRBORNE and mission.phase != Phase.HOLD,
                                  clock_stall_s=mission.clock.stall_s if mission.clock.started else None)
            if ev is not None:
                self._guard_event(t, ev)
        c3 = c4 = c5 = c6 = perf()
        sp = None
        latency_ms = math.nan
        self._c2s_ms = math.nan
        if mission.streaming and pose is not None:
            dt = self.period_s if jitter_ms < 1000.0 * self.period_s else self.period_s + jitter_ms / 1000.0
            if airborne:
                held = mission.clock.held_last_s if mission.phase in Phase.AIRBORNE else 0.0
                if mission.phase in Phase.AIRBORNE and mission.clock.rate != 1.0:
                    dt *= mission.clock.rate  # the autopilot's time (nrd.flight.clock_hold: its clock's rate)
                if held != 0.0:  # the mission clock's step: none while held, a little more while paying back
                    dt = max(0.0, dt - held)
                sp = self.controller.track(tau, dt, self._vehicle_on_mission_clock, ref)
            else:
                sp = self.controller.idle(t, v)
            for note in self.controller.drain_notes():
                self._event(t, "controller", note=note)
            c4 = perf()
            bad = self.guard.validate_command(sp.fields)
            c5 = perf()
            if bad is not None:
                self._guard_event(t, self.guard.trigger(t, "bad_command", bad, phase=mission.phase))
                sp = None
            else:
                self.session.send(sp.name, **sp.fields)
                t_sent = self.clock.now()
                self.guard.note_setpoint(t_sent)
                latency_ms = (t_sent - pose.t_recv) * 1000.0
                self._c2s_ms = (t_sent - t_ref) * 1000.0
                self.capture_to_send_ms.add(self._c2s_ms)  # the whole budget: capture to the wire
            c6 = perf()
        compute_us = (c6 - c0) * 1e6
        # the link's periodic sends (HEARTBEAT, TIMESYNC, stream requests, command resends) after the setpoint
        # left: they never delay it (a TIMESYNC every 10th tick, a HEARTBEAT every 100th, each a syscall)
        self.session.tick(t)
        self._drain_link(t)
        c7 = perf()
        # stage durations (nrd.daemon.stages.STAGES order; log and viewer filled in by _record); the mission's
        # stage counts from the tick's start (the operator's requests taken before its step)
        self._stages = [*self.session.take_rx_times(), c7 - c6, c2 - c0, (c3 - c2) + (c5 - c4), c4 - c3, c6 - c5,
                        0.0, 0.0]
        self._record(t, jitter_ms, compute_us, latency_ms, sp, r_now, err)
        if self.tick_hook is not None:
            self.tick_hook(t)

    # --- events ---------------------------------------------------------------------------------

    def _drain_mission_events(self) -> None:
        """The mission's phase changes, aborts and takeover into events.jsonl (a handful per flight)."""
        evs = self.mission.events
        for t_ev, kind, what, note in evs[self._mission_drained:]:
            if isinstance(what, dict):  # fields of their own (clock_stall: what, lag_s, held_s, ...)
                self._event(t_ev, kind, **what, note=note)
                continue
            key = {"phase": "phase", "abort": "action", "takeover": "found", "disarmed_in_air": "mode",
                   "autopilot_reboot": "detail"}.get(kind, "what")
            self._event(t_ev, kind, **{key: what}, note=note)
        self._mission_drained = len(evs)

    def _event(self, t: float, kind: str, /, **fields) -> None:
        self.log.event(t, kind, **fields)
        if self.event_hook is not None:
            self.event_hook(t, kind, fields)
        if self.viewer is not None:
            try:
                self.viewer.on_event(t, kind, fields)
            except OSError as exc:
                self._viewer_failed(t, exc)

    def _on_log_degraded(self, t: float) -> None:
        """The flight log failed a write (nrd.records.flightlog): said once; ``log.on_write_error`` land takes
        the safe path, continue flies on (nrd.records.log_settings)."""
        d = self.log.degraded
        self._log_degraded = d
        rule = getattr(getattr(self.cfg, "log", None), "on_write_error", "continue")
        self._event(t, "log_degraded", file=d.get("file"), error=d.get("error"), errno=d.get("errno"), rule=rule)
        if self.on_progress is not None:
            self.on_progress(f"[{t:7.2f} s] logging degraded ({d.get('file')}: {d.get('error')}): "
                             + ("landing (log.on_write_error land)" if rule == "land" else "the mission goes on"))
        if rule == "land" and not self.mission.finished:
            self.request_stop(f"the flight log cannot be written ({d.get('file')}: {d.get('error')}; "
                              "log.on_write_error land)")

    def _viewer_failed(self, t: float, exc: OSError) -> None:
        viewer, self.viewer = self.viewer, None
        self._event(t, "viewer_failed", error=f"{type(exc).__name__}: {exc}")
        print(f"nrd: warning: the live view stopped ({exc}); the flight goes on", file=sys.stderr, flush=True)
        try:
            viewer.close()
        except Exception:
            pass

    def _guard_event(self, t: float, ev) -> None:
        """A guard event that became the latched one (None: it did not escalate, nothing to do)."""
        if ev is None:
            return
        self._event(t, "guard", kind=ev.kind, reason=ev.reason, action=ev.action)
        self.mission.guard_event(t, ev, self.vehicle)

    def _drain_link(self, t: float) -> None:
        """What the session and the autopilot reported since the last tick, into events.jsonl (bounded there)."""
        for t_ev, kind, fields in self.session.drain_events():
            self._event(t_ev, "link", event=kind, **fields)
        foreign = getattr(self.vehicle, "foreign", None)
        if foreign is not None:
            for key, n, new in foreign.drain(t):
                self._event(t, "foreign", sender=key, messages=n, new=new)
        for st in self.vehicle.drain_statustexts(t):
            self._event(st.t_recv, "statustext", severity=MAV_SEVERITY_NAMES.get(st.severity, str(st.severity)),
                        text=st.text, source=list(st.source), id=st.id, complete=st.complete)

    # --- logging and metrics -------------------------------------------------------------------------

    def _record(self, t, jitter_ms, compute_us, latency_ms, sp, r_now, err) -> None:
        v = self.vehicle
        mission = self.mission
        hb = v.heartbeat
        mode = (hb.mode_name, bool(hb.armed)) if hb is not None else ("", None)
        if mode != self._last_mode:
            self._event(t, "mode", mode=mode[0], armed=mode[1])
            self._last_mode = mode
        pose = v.pose
        r_future = None
        if sp is not None and sp.r_future is not None:
            r_future = sp.r_future
        elif r_now is not None:
            r_future = output_at(mission.reference, self._tau + self.controller.horizon_s)
        latched = self.guard.latched
        perf = self.perf
        l0 = perf()
        row = tick_row(t, mission.phase, hb, pose, v.age("pose") * 1000.0 if pose is not None else math.nan,
                       r_now, r_future, sp, err, compute_us, jitter_ms, latency_ms,
                       latched.kind if latched is not None else "")
        self.log.append(row)
        if self._log_degraded is None and getattr(self.log, "degraded", None) is not None:
            self._on_log_degraded(t)
        stages = self._stages
        v0 = perf()
        stages[LOG] = v0 - l0
        metrics = self.metrics
        if self.viewer is not None:  # after the setpoint left; its cost is measured apart from compute_us
            fields = dict(zip(LOG_COLUMNS, row))
            if pose is not None:
                fields["p_meas"], fields["q_meas"], fields["r_meas"] = pose.omega_frd_radps
            fields["capture_to_send_ms"] = self._c2s_ms  # the latency budget's whole: capture -> the wire
            try:
                self.viewer.on_tick(t, fields)
            except OSError as exc:  # the live view's recording (rerun save) failed: the flight goes on without it
                self._viewer_failed(t, exc)
            stages[VIEWER] = perf() - v0
            metrics.viewer_cost(stages[VIEWER] * 1e6)
        if mission.phase in Phase.STREAMING:
            metrics.timing(compute_us, jitter_ms, latency_ms)
            metrics.stages.add(stages)
        if mission.phase == Phase.TRACK and r_now is not None and pose is not None:
            metrics.tracking(self._tau - mission.reference.t_track, pose.pos_ned_m, r_now, sp)
            if self.truth_probe is not None and self._tau - mission.reference.t_track >= metrics.transient_s:
                self.truth_probe(min(v.pose_time_s(pose), t), r_now[:3])
        if mission.phase != self._checkpoint_phase:
            self._checkpoint(t)

    def _checkpoint(self, t: float) -> None:
        """summary.json of the flight so far, at each phase change (atomic: a SIGKILL leaves a valid one).

        Written after the tick's setpoint left; the final summary replaces it (``partial`` false)."""
        self._checkpoint_phase = self.mission.phase
        partial = {**flight_summary(self, t - self._t_start, time.monotonic() - self._wall_start),
                   **self.summary_extra, "partial": True, "phase": self.mission.phase}
        self.log.write_summary(partial, wait=False)  # queued behind the rows: the tick never waits on its fsync
