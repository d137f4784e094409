"""The companion daemon's control loop: one task, fixed rate, absolute deadlines, injected clock.

Each tick (``loop.rate_hz``, 100 Hz default):

1. the link session sends what is due (HEARTBEAT, TIMESYNC, stream requests,
   command retries); received bytes were already fed to it by the transport;
2. the mission advances (:mod:`nrd.flight.mission`);
3. the safety guard checks the vehicle, independently of the controller
   (:mod:`nrd.flight.guard`); an event switches the mission to its safe path;
4. while the mission streams, the controller computes the setpoint
   (:mod:`nrd.controllers.setpoints`), the guard validates it (never sends NaN or
   out-of-range), and it is sent;
5. one row goes to the flight log.

Tracking error: the received pose against the reference at the time that pose
describes (:func:`nrd.link.timesync.pose_time_s`: its stamp via TIMESYNC, or its
receive time minus half the round trip), as a motion-capture log compares them.

Measured per tick: compute time (tick start to setpoint written), deadline
jitter (wake-up minus deadline) and pose-to-command latency (pose receive time to
SET_ATTITUDE_TARGET written).  Nothing in the loop waits on I/O: the only await
is the clock's ``sleep_until`` the next deadline.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Optional

import numpy as np

from nrd.core.frames import euler_from_quat
from nrd.flight.mission import Mission, MissionTimes, Phase
from nrd.controllers.setpoints import make_setpoints
from nrd.link.timesync import pose_time_s

__all__ = ["Daemon", "LOG_COLUMNS"]

LOG_COLUMNS = (
    "t_s", "phase", "mode", "armed", "px", "py", "pz", "vx", "vy", "vz", "roll", "pitch", "yaw",
    "rx", "ry", "rz", "ryaw", "rTx", "rTy", "rTz", "rTyaw", "rho_x", "rho_y", "rho_z", "rho_yaw",
    "u_thrust_n", "u_p", "u_q", "u_r", "throttle", "thrust_sat", "eta_thrust", "eta_p", "eta_q", "eta_r",
    "err_m", "compute_us", "jitter_ms", "latency_ms", "pose_age_ms", "guard",
)


class Daemon:
    """Wires session, vehicle state, mission, guard, controller and log on one clock."""

    def __init__(self, cfg, traj, controller: str, clock, session, vehicle, guard, log, *,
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
        m = cfg.mission
        ln = cfg.link
        self.times = MissionTimes(stream_before_offboard_s=m.stream_before_offboard_s,
                                  command_timeout_s=ln.command_timeout_s * (ln.command_retries + 1) + 0.5,
                                  takeoff_duration_s=m.takeoff_duration_s, settle_s=m.settle_s,
                                  duration_s=duration_s if duration_s is not None else m.default_duration_s,
                                  return_duration_s=m.return_duration_s, land_timeout_s=m.land_timeout_s)
        self.mission = Mission(traj, self.times, self._command)
        self.setpoints = make_setpoints(controller, cfg.controller, cfg.vehicle.thrust_model.build(),
                                        cfg.nr_plus.apply(cfg.controller))
        if hasattr(self.setpoints, "timesync"):
            self.setpoints.timesync = getattr(session, "timesync", None)
        self.controller_name = controller
        self.is_nr = controller in ("nr", "nr-plus")
        self._notes_logged = 0
        self.period_s = 1.0 / cfg.loop.rate_hz
        self.overruns = 0
        self.consecutive_overruns = 0
        self.samples = {"compute_us": [], "jitter_ms": [], "latency_ms": []}
        self.track_rows = []  # (t, pos(3), ref(3)) during TRACK, for the RMSE
        self.max_abs_rate = 0.0
        self.thrust_range = (math.inf, -math.inf)  # commanded thrust over tracking, N (NR controllers)
        self.cbf_ticks = 0
        self.track_ticks = 0
        self.guard_events = []
        self._stop_reason: Optional[str] = None
        self._kill = False
        self._last_mode = None
        self.on_progress = on_progress
        self._last_phase = None
        self.schedule = cfg.loop.schedule
        self.pose_event = None  # asyncio.Event set by notify_received() when a new pose arrived (schedule 'pose')
        self._poses_seen = 0
        self.viewer = viewer  # optional live view: on_tick(t, row) / on_event(t, kind, fields) / close()
        if viewer is not None:
            self.samples["viewer_us"] = []

    # --- external requests (signals) --------------------------------------------------------

    def request_stop(self, reason: str) -> None:
        self._stop_reason = reason

    def request_kill(self) -> None:
        self._kill = True

    def notify_received(self) -> None:
        """Called by the shell after received bytes were fed to the session: wakes a pose-scheduled loop."""
        n = self.vehicle.counters.get("poses", 0)
        if n != self._poses_seen:
            self._poses_seen = n
            if self.pose_event is not None:
                self.pose_event.set()

    def _command(self, command: int, *params: float):
        self._event(self.clock.now(), "command", command=command, params=[_json_float(p) for p in params])
        force = command == 400 and len(params) > 1 and params[1] == 21196
        return self.session.command(command, *params, supersede=force)  # the kill path never waits behind an arm

    # --- the loop ------------------------------------------------------------------------------

    async def run(self) -> dict:
        if self.schedule == "pose":
            return await self._run_pose_scheduled()
        clock = self.clock
        t_start = clock.now()
        k = 0  # deadlines t_start + k * period: absolute, no accumulated rounding
        t_next = t_start
        wall_start = time.monotonic()
        while not self.mission.finished:
            await clock.sleep_until(t_next)
            t = clock.now()
            jitter_ms = (t - t_next) * 1000.0
            self._tick(t, jitter_ms)
            k += 1
            t_next = t_start + k * self.period_s
            if clock.now() > t_next:  # the tick took longer than a period
                self.overruns += 1
                self.consecutive_overruns += 1
                if clock.now() > t_next + 5 * self.period_s:  # far behind: skip deadlines rather than burst
                    k = int((clock.now() - t_start) / self.period_s) + 1
                    t_next = t_start + k * self.period_s
            else:
                self.consecutive_overruns = 0
        for _ in range(3):  # let the last commands leave and their acknowledgements arrive
            k += 1
            await clock.sleep_until(t_start + k * self.period_s)
            self.session.tick(clock.now())
        return self._summary(clock.now() - t_start, time.monotonic() - wall_start)

    async def _run_pose_scheduled(self) -> dict:
        """Tick on each new pose (event-driven), or 2 periods after the last tick if none came (watchdog).

        'jitter' here is the wake-up delay: tick start minus the pose's receive time
        (or minus the watchdog deadline).
        """
        import asyncio

        clock = self.clock
        self.pose_event = asyncio.Event()
        t_start = clock.now()
        wall_start = time.monotonic()
        t_last = t_start
        while not self.mission.finished:
            deadline = t_last + 2.0 * self.period_s  # > the 16 ms pose gaps of PX4's 8 ms grid at 100 Hz
            await clock.sleep_until(deadline, wake=self.pose_event)
            t = clock.now()
            pose = self.vehicle.pose
            woke_on_pose = pose is not None and pose.t_recv > t_last and t < deadline
            ref = pose.t_recv if woke_on_pose else deadline
            self._tick(t, (t - ref) * 1000.0)
            if clock.now() - t > self.period_s:
                self.overruns += 1
                self.consecutive_overruns += 1
            else:
                self.consecutive_overruns = 0
            t_last = t
        for _ in range(3):
            await clock.sleep_until(clock.now() + self.period_s)
            self.session.tick(clock.now())
        return self._summary(clock.now() - t_start, time.monotonic() - wall_start)

    def _tick(self, t: float, jitter_ms: float) -> None:
        c0 = self.perf()
        v = self.vehicle
        self.session.tick(t)
        mission = self.mission
        if self._kill:
            self._kill = False
            self._guard_event(t, "kill", "force disarm requested (nrd kill / signal)", "force_disarm")
        if self._stop_reason is not None:
            mission.request_stop(t, self._stop_reason)
            self._event(t, "stop", reason=self._stop_reason)
            self._stop_reason = None
        mission.step(t, v)
        if self.on_progress is not None and mission.phase != self._last_phase:
            self._last_phase = mission.phase
            note = f" ({mission.abort_reason})" if mission.abort_reason and mission.phase in ("done", "land", "hold") else ""
            self.on_progress(f"[{t:7.2f} s] {mission.phase}{note}")
        ref = mission.reference
        # the reference at the time the pose describes (TIMESYNC; nrd.link.timesync.pose_time_s): the tracking
        # error compares like with like, as a motion-capture log does (not the pose with r(now))
        t_ref = min(pose_time_s(v.pose, getattr(self.session, "timesync", None)), t) if v.pose is not None else t
        r_now = ref.sample(max(t_ref, 0.0)) if ref is not None and mission.phase in Phase.AIRBORNE else None
        err = math.nan
        if r_now is not None and v.pose is not None:
            err = float(np.linalg.norm(np.asarray(v.pose.pos_ned_m) - r_now.pos_ned_m))
        if mission.phase in Phase.STREAMING and mission.outcome is None:
            ev = self.guard.check(t, v, phase=mission.phase, tracking_error_m=err,
                                  overrun=self.consecutive_overruns > 0,
                                  expect_offboard=mission.phase in Phase.AIRBORNE and mission.phase != Phase.HOLD)
            if ev is not None:
                self._guard_event(t, ev.kind, ev.reason, ev.action, ev)
        sp = None
        latency_ms = math.nan
        if mission.streaming and v.pose is not None:
            dt = self.period_s if jitter_ms < 1000.0 * self.period_s else self.period_s + jitter_ms / 1000.0
            sp = self.setpoints.track(t, dt, v, ref) if ref is not None and mission.phase in Phase.AIRBORNE \
                else self.setpoints.idle(t, v)
            for note in getattr(self.setpoints, "notes", ())[self._notes_logged:]:
                self._event(t, "controller", note=note)
                self._notes_logged += 1
            bad = self.guard.validate_command(sp.fields)
            if bad is not None:
                self._guard_event(t, "bad_command", bad, "abort_land")
                sp = None
            else:
                self.session.send(sp.name, **sp.fields)
                latency_ms = (self.clock.now() - v.pose.t_recv) * 1000.0
        compute_us = (self.perf() - c0) * 1e6
        self._record(t, jitter_ms, compute_us, latency_ms, sp, r_now, err)

    def _event(self, t: float, kind: str, /, **fields) -> None:
        self.log.event(t, kind, **fields)
        if self.viewer is not None:
            self.viewer.on_event(t, kind, fields)

    def _guard_event(self, t, kind, reason, action, ev=None) -> None:
        if ev is None:
            from types import SimpleNamespace

            ev = SimpleNamespace(t=t, kind=kind, reason=reason, action=action)
        self.guard_events.append({"t_s": round(t, 3), "kind": kind, "reason": reason, "action": action})
        self._event(t, "guard", kind=kind, reason=reason, action=action)
        self.mission.guard_event(t, ev, self.vehicle)

    # --- logging and metrics -------------------------------------------------------------------------

    def _record(self, t, jitter_ms, compute_us, latency_ms, sp, r_now, err) -> None:
        v = self.vehicle
        mission = self.mission
        hb = v.heartbeat
        mode = hb.mode_name if hb is not None else ""
        armed = bool(hb.armed) if hb is not None else None
        if (mode, armed) != self._last_mode:
            self._event(t, "mode", mode=mode, armed=armed)
            self._last_mode = (mode, armed)
        nan4 = (math.nan,) * 4
        if v.pose is not None:
            p = tuple(v.pose.pos_ned_m)
            vel = tuple(v.pose.vel_ned_mps)
            att = euler_from_quat(v.pose.quat_wxyz)
            pose_age_ms = v.age("pose") * 1000.0
        else:
            p = vel = (math.nan,) * 3
            att = (math.nan,) * 3
            pose_age_ms = math.nan
        r = tuple(r_now.output) if r_now is not None else nan4
        step = sp.step if sp is not None else None
        if sp is not None and sp.r_future is not None:
            rT = sp.r_future
        else:
            rT = tuple(mission.reference.sample(t + self.setpoints.horizon_s).output) if r_now is not None else nan4
        rho = tuple(step.rho) if step is not None else nan4
        u = tuple(sp.u) if sp is not None else nan4
        eta = tuple(step.eta) if step is not None else nan4
        row = (round(t, 6), mission.phase, mode, int(bool(hb.armed)) if hb is not None else -1, *p, *vel,
               *att, *r, *rT, *rho, *u, sp.throttle if sp is not None else math.nan,
               sp.saturation if sp is not None else 0, *eta, err, round(compute_us, 2),
               round(jitter_ms, 4), latency_ms, pose_age_ms,
               self.guard_events[-1]["kind"] if self.guard_events else "")
        self.log.append(row)
        if self.viewer is not None:  # after the setpoint left; its cost is measured apart from compute_us
            v0 = self.perf()
            fields = dict(zip(LOG_COLUMNS, row))
            if v.pose is not None:
                fields["p_meas"], fields["q_meas"], fields["r_meas"] = v.pose.omega_frd_radps
            self.viewer.on_tick(t, fields)
            self.samples["viewer_us"].append((self.perf() - v0) * 1e6)
        if mission.phase in Phase.STREAMING:
            self.samples["compute_us"].append(compute_us)
            self.samples["jitter_ms"].append(jitter_ms)
            if math.isfinite(latency_ms):
                self.samples["latency_ms"].append(latency_ms)
        if mission.phase == Phase.TRACK and r_now is not None and v.pose is not None:
            t_track = t - mission.reference.t_track
            self.track_rows.append((t_track, *p, *r_now.pos_ned_m))
            self.track_ticks += 1
            if step is not None:
                self.max_abs_rate = max(self.max_abs_rate, max(abs(x) for x in step.u[1:]))
                self.thrust_range = (min(self.thrust_range[0], step.u[0]), max(self.thrust_range[1], step.u[0]))
                if any(e != 0.0 for e in step.eta):
                    self.cbf_ticks += 1

    def _summary(self, sim_s: float, wall_s: float) -> dict:
        from nrd.records.flightlog import rmse_m, summarize_samples

        transient = self.cfg.mission.transient_s
        rows = np.array(self.track_rows) if self.track_rows else np.zeros((0, 7))
        keep = rows[:, 0] >= transient if len(rows) else np.zeros(0, bool)
        if keep.any():
            e = rows[keep, 1:4] - rows[keep, 4:7]
            rmse = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
            axes = {k: float(np.sqrt(np.mean(e[:, i] ** 2))) for i, k in enumerate("xyz")}
        else:
            rmse, axes = None, {"x": None, "y": None, "z": None}
        hb = self.vehicle.heartbeat
        mission = self.mission
        return {
            "traj": getattr(self.traj, "name", str(self.traj)),
            "controller": self.controller_name,
            "rate_limit_radps": list(self.cfg.controller.rate_limit_radps),
            "thrust_limits_n": [self.cfg.controller.thrust_min_n, self.cfg.controller.thrust_max_n],
            "vehicle": self.cfg.vehicle.name,
            "duration_s": self.times.duration_s,
            "rmse_m": _round(rmse),
            "rmse_axes_m": {k: _round(v) for k, v in axes.items()},
            "transient_s": transient,
            "controller_variants": list(getattr(getattr(self.setpoints, "config", None), "variants", ())),
            "controller_horizon_s": getattr(self.setpoints, "horizon_s", None),
            "controller_notes": list(getattr(self.setpoints, "notes", ())),
            "max_abs_rate_rad_s": round(self.max_abs_rate, 4) if self.is_nr else None,
            "thrust_range_n": [round(v, 4) for v in self.thrust_range] if self.is_nr and self.track_ticks and
            math.isfinite(self.thrust_range[0]) else None,
            "cbf_active_fraction": round(self.cbf_ticks / self.track_ticks, 4) if self.track_ticks and
            self.is_nr else None,
            "compute_us": summarize_samples(self.samples["compute_us"]),
            "loop_jitter_ms": summarize_samples(self.samples["jitter_ms"]),
            "latency_ms": summarize_samples(self.samples["latency_ms"]),
            "overruns": self.overruns,
            **({"viewer_us": {**summarize_samples(self.samples["viewer_us"]),
                              "max": round(max(self.samples["viewer_us"], default=0.0), 1)}}
               if self.viewer is not None else {}),
            "outcome": mission.outcome or "aborted",
            "abort_reason": mission.abort_reason,
            "guard_events": self.guard_events,
            "landed": self.vehicle.landed_state is not None and bool(self.vehicle.landed_state.on_ground),
            "disarmed": hb is not None and not hb.armed,
            "link": self.session.counters,
            "log_dir": str(self.log.run_dir),
            "sim_time_s": round(sim_s, 3),
            "realtime_factor": round(sim_s / wall_s, 2) if wall_s > 0 else None,
        }


def _round(v, n=4):
    return None if v is None else round(float(v), n)


def _json_float(v: float):
    return None if isinstance(v, float) and not math.isfinite(v) else v
