"""summary.json of one flight: what was flown, how well, how it ended.  Pure: reads a finished daemon.

Fields: the trajectory, controller (name, its :meth:`describe` fields) and the
barrier box of the config's ``controller`` section (what ``nrd report`` draws);
the metrics (:class:`nrd.daemon.metrics.FlightMetrics`: RMSE, timing, input
ranges); the guard's record (latched events in order, overrun count); the
mission's outcome; the autopilot's clock stalls (``clock_stalls``, :meth:`nrd.flight.clock_hold.ClockHold.summary`:
count, longest, total reference time held, the largest lag); the vehicle's last landed and armed state; the link counters;
where the log is and whether it could be written (``log_degraded``, the first error, bytes lost:
nrd.records.flightlog); simulated time and the real-time factor; ``partial`` (true in
the checkpoints the daemon writes at each phase change, false in the final one).
"""

from __future__ import annotations

__all__ = ["flight_summary"]


def flight_summary(daemon, sim_s: float, wall_s: float) -> dict:
    cfg, mission, vehicle, guard = daemon.cfg, daemon.mission, daemon.vehicle, daemon.guard
    hb = vehicle.heartbeat
    landed = vehicle.landed_state
    ctl = cfg.controller
    return {
        "traj": getattr(daemon.traj, "name", str(daemon.traj)),
        "controller": daemon.controller_name,
        "rate_limit_radps": list(ctl.rate_limit_radps),
        "thrust_limits_n": [ctl.thrust_min_n, ctl.thrust_max_n],
        "vehicle": cfg.vehicle.name,
        "duration_s": daemon.times.duration_s,
        **daemon.controller.describe(),
        **daemon.metrics.summary(cfg.mission.transient_s),
        "overruns": guard.overruns,
        "outcome": mission.outcome or "aborted",
        "abort_reason": mission.abort_reason,
        "clock_stalls": mission.clock.summary(),
        "guard_events": [{"t_s": round(e.t, 3), "kind": e.kind, "reason": e.reason, "action": e.action}
                         for e in guard.events],
        # what PX4 reported consistently over time (nrd.telemetry.evidence), not its latest message (#25 rows 2, 4)
        "landed": _held(vehicle, "landed_evidence", True, landed is not None and bool(landed.on_ground), daemon),
        "disarmed": _held(vehicle, "armed_evidence", False, hb is not None and not hb.armed, daemon),
        "link": daemon.session.counters,
        "vehicle_state": dict(getattr(vehicle, "counters", {})),  # the state cache's: poses, rejections, foreign, reboots
        "foreign_messages": dict(getattr(getattr(vehicle, "foreign", None), "counts", {})),
        "log_dir": str(daemon.log.run_dir),
        "sim_time_s": round(sim_s, 3),
        "realtime_factor": round(sim_s / wall_s, 2) if wall_s > 0 else None,
        "pose_source": vehicle.pose_source,
        "capture_to_send_ms": daemon.capture_to_send_ms.summary(),
        **({"refused": mission.refused} if getattr(mission, "refused", None) else {}),
        **_mocap(daemon, sim_s),
        **_log_health(daemon.log),
        "partial": False,
    }


def _held(vehicle, name: str, value, latest: bool, daemon) -> bool:
    """``vehicle.<name>`` (a :class:`nrd.telemetry.evidence.HeldValue`) last held ``value``; without one, ``latest``."""
    ev = getattr(vehicle, name, None)
    return latest if ev is None else ev.believed(daemon.clock.now()) == value


def _log_health(log) -> dict:
    """``log_degraded`` (and, when true, the first write error, the counts and the bytes lost):
    :meth:`nrd.records.flightlog.FlightLog.degradation`; a log without it (a test double) is not degraded."""
    degradation = getattr(log, "degradation", None)
    return degradation() if callable(degradation) else {"log_degraded": False}


def _mocap(daemon, t) -> dict:
    """The mocap source's statistics, its health, the vision relay and the latency budget per hop."""
    src = getattr(daemon, "mocap_source", None)
    if src is None:
        return {}
    stats = src.stats(daemon.clock.now())
    out = {"mocap": stats}
    health = getattr(daemon.vehicle, "pose_health", None)
    if health is not None:
        out["mocap_health"] = health.summary()
    relay = getattr(daemon, "vision_relay", None)
    if relay is not None:
        out["vision_relay"] = relay.stats()
        out["vision_relayed"] = relay.sent
    timing = daemon.metrics.summary(daemon.cfg.mission.transient_s)
    out["latency_budget_ms"] = {
        "capture_to_receive": stats["capture_to_receive_ms"],
        "velocity_filter_lag": stats["velocity_lag_ms"],
        "receive_to_send": timing.get("latency_ms"),
        "capture_to_send": daemon.capture_to_send_ms.summary(),
    }
    return out
