"""One ticks.csv row (:data:`nrd.records.ticks_schema.LOG_COLUMNS`) from what a tick saw and did.

Pure: numbers in, a tuple out.  The controller's own values come only through the
generic :class:`nrd.controllers.base.Setpoint` (``u``, ``throttle``,
``saturation``, ``r_future``, ``diagnostics``), so any registered controller
fills the same columns (NaN where it has no such value).
"""

from __future__ import annotations

import math
from typing import Optional

from nrd.controllers.base import NAN4
from nrd.core.frames import euler_from_quat

__all__ = ["tick_row"]

_NAN3 = (math.nan,) * 3
_RHO = ("rho_x", "rho_y", "rho_z", "rho_yaw")
_ETA = ("eta_thrust", "eta_p", "eta_q", "eta_r")


def tick_row(t: float, phase: str, heartbeat, pose, pose_age_ms: float, r_now, r_future: Optional[tuple], sp,
             err_m: float, compute_us: float, jitter_ms: float, latency_ms: float, guard_kind: str) -> tuple:
    """The row in LOG_COLUMNS order (``r_now``: the reference output (x, y, z, yaw) or None; ``sp``: Setpoint
    or None)."""
    mode = heartbeat.mode_name if heartbeat is not None else ""
    armed = int(bool(heartbeat.armed)) if heartbeat is not None else -1
    if pose is not None:
        p, vel, att = tuple(pose.pos_ned_m), tuple(pose.vel_ned_mps), euler_from_quat(pose.quat_wxyz)
    else:
        p = vel = att = _NAN3
    r = tuple(r_now) if r_now is not None else NAN4
    rT = tuple(r_future) if r_future is not None else NAN4
    if sp is not None:
        d = sp.diagnostics
        rho = tuple(d.get(k, math.nan) for k in _RHO) if d else NAN4
        eta = tuple(d.get(k, math.nan) for k in _ETA) if d else NAN4
        u, throttle, sat = tuple(sp.u), sp.throttle, sp.saturation
    else:
        rho = eta = u = NAN4
        throttle, sat = math.nan, 0
    return (round(t, 6), phase, mode, armed, *p, *vel, *att, *r, *rT, *rho, *u, throttle, sat, *eta, err_m,
            round(compute_us, 2), round(jitter_ms, 4), latency_ms, pose_age_ms, guard_kind)
