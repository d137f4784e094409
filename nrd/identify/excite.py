"""The identification flight's controller: a holding controller with the excitations laid over it.  Pure.

:class:`ExcitationController` honours the :class:`nrd.controllers.base.Controller` contract.  While tracking it
asks the holding controller (``identify.controller``, the paper's nr by default) for its setpoint, then, inside an
excitation window of :mod:`nrd.identify.plan` (time from ``reference.t_track``), overrides it: a rate pulse
replaces that axis's body rate (the other two stay under the holding controller), a throttle step adds to the
normalized thrust.  What is sent still passes the guard's command check (rates, thrust range).

Every tracking tick it appends one :data:`RECORD_COLUMNS` row (in memory; the shell writes ``identify.csv``): the
command as sent and the newest pose with the time it describes on the daemon's clock (PX4's stamp mapped by
TIMESYNC: ``VehicleState.pose_time_s``), and the link's round trip, so the fits measure the vehicle's dead time,
not the link's (:mod:`nrd.identify.analyze`).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["ExcitationController", "RECORD_COLUMNS"]

RECORD_COLUMNS = ("t_s", "t_rel_s", "excitation", "throttle", "p_cmd", "q_cmd", "r_cmd", "t_pose_s", "t_recv_s",
                  "px", "py", "pz", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "p", "q", "r", "rtt_s")


class ExcitationController:
    """``inner`` with the excitations of ``plan`` (a list of :class:`nrd.identify.plan.Excitation`) laid over it."""

    def __init__(self, inner: Any, plan: list) -> None:
        self.inner = inner
        self.plan = list(plan)
        self.name = f"identify-{inner.name}"
        self.horizon_s = inner.horizon_s
        self.rows: list[tuple] = []
        self._timesync = None
        self._last_pose_t = -math.inf

    def bind_timesync(self, timesync: Any) -> None:
        self._timesync = timesync
        self.inner.bind_timesync(timesync)

    def idle(self, t: float, vehicle: Any):
        return self.inner.idle(t, vehicle)

    def reset(self) -> None:
        self.inner.reset()

    def drain_notes(self) -> list[str]:
        return self.inner.drain_notes()

    def describe(self) -> dict:
        return {**self.inner.describe(), "identify": {"excitations": len(self.plan), "records": len(self.rows)}}

    def active(self, t_rel: float):
        """The excitation in force ``t_rel`` s into tracking, or None."""
        for ex in self.plan:
            if ex.t0_s <= t_rel < ex.t1_s:
                return ex
        return None

    def track(self, t: float, dt: float, vehicle: Any, reference: Any):
        sp = self.inner.track(t, dt, vehicle, reference)
        t_track = getattr(reference, "t_track", None)
        phase_of = getattr(reference, "phase_at", None)
        held = t >= getattr(reference, "_hold_from", math.inf)  # a safe path's hold: no more excitation
        in_track = t_track is not None and not held and (phase_of is None or phase_of(t) == "track")
        ex = self.active(t - t_track) if in_track else None
        f = sp.fields
        if ex is not None and sp.name == "SET_ATTITUDE_TARGET":
            if ex.kind == "rate":
                key = ("body_roll_rate", "body_pitch_rate", "body_yaw_rate")[ex.axis]
                f[key] = float(ex.value)
                u = list(sp.u)
                u[1 + ex.axis] = float(ex.value)
                sp.u = tuple(u)
            else:
                f["thrust"] = min(max(float(f["thrust"]) + ex.value, 0.0), 1.0)
                sp.throttle = f["thrust"]
        if in_track:
            self._record(t, t - t_track, ex, f, vehicle)
        return sp

    def _record(self, t: float, t_rel: float, ex, f: dict, vehicle: Any) -> None:
        pose = vehicle.pose
        if pose is None:
            return
        t_pose = float(vehicle.pose_time_s(pose))
        ts = self._timesync  # every matched reply's round trip: the link's delay even when too slow for the offset
        rtt = None if ts is None else (getattr(ts, "link_rtt_s", None) or getattr(ts, "rtt_s", None))
        p, v, q, w = pose.pos_ned_m, pose.vel_ned_mps, pose.quat_wxyz, pose.omega_frd_radps
        self.rows.append((t, t_rel, ex.label if ex is not None else "", float(f.get("thrust", math.nan)),
                          float(f.get("body_roll_rate", math.nan)), float(f.get("body_pitch_rate", math.nan)),
                          float(f.get("body_yaw_rate", math.nan)), t_pose, float(pose.t_recv),
                          p[0], p[1], p[2], v[0], v[1], v[2], q[0], q[1], q[2], q[3], w[0], w[1], w[2],
                          math.nan if rtt is None else float(rtt)))
