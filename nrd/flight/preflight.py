"""Checks before anything flies: the trajectory against the vehicle and the geofence.

* Feasibility (``nrd.trajectories.check_feasibility``) against the VEHICLE's limits
  (speed, acceleration, tilt, thrust, body rate): a failure refuses the flight,
  naming the limit, the peak and when it occurs.
* The controller's own barrier limits (e.g. the paper's +-0.8 rad/s) are not a
  reason to refuse: the integral barriers saturate gracefully (the paper flew its
  fast lemniscates that way); exceeding them is reported as a warning.
* Geofence: every point of the mission (take-off from the start, the trajectory over
  its tracking time, the return) inside the guard's box, with the first violation named.

The link, pose and PX4 readiness checks run live in the mission (WAIT_LINK, WAIT_POSE).
"""

from __future__ import annotations

import numpy as np

from nrd.control.barriers import barrier_box_report
from nrd.trajectories import check_feasibility

__all__ = ["PreflightError", "preflight", "controller_limits_report"]


class PreflightError(ValueError):
    """The mission must not start; the message lists every reason."""


def controller_limits_report(controller, traj, duration_s: float | None = None):
    """The trajectory against the controller's own barrier box (thrust limits, the smallest rate limit on |w|):
    :func:`nrd.control.barriers.barrier_box_report` (the pure check; nr-plus's fallback uses it too)."""
    return barrier_box_report(controller, traj, duration_s)


def preflight(cfg, traj, duration_s: float) -> list[str]:
    """Warnings (the flight may go); raises PreflightError with every failure otherwise."""
    failures, warnings = [], []
    report = check_feasibility(traj, cfg.vehicle_limits(), t_end_s=duration_s)
    if not report.ok:
        failures.append(f"trajectory infeasible for the vehicle: {report.describe()}")
    ctrl = controller_limits_report(cfg.controller, traj, duration_s)
    if not ctrl.ok:
        plus = cfg.nr_plus.apply(cfg.controller)
        fallback = plus.infeasible_horizon_s
        note = (f"; nr-plus scales its reference input profile into the limits (profile_limit: {plus.profile_limit})"
                + (f" and flies it with its fallback horizon {fallback:g} s (nr_plus.infeasible_horizon_s)"
                   if fallback > 0.0 else ""))
        warnings.append(f"beyond the controller's barrier limits (it will saturate, tracking degrades): "
                        f"{ctrl.describe()}{note}")
    fence = cfg.guard
    ts = np.arange(0.0, duration_s + 1e-9, 0.01)
    pts = np.array([traj.sample(float(t)).pos_ned_m for t in ts])
    start = np.asarray(cfg.mission.start_ned_m, dtype=float)
    pts = np.vstack([pts, start, [start[0], start[1], pts[0][2]]])
    lo, hi = np.asarray(fence.geofence_min_ned_m), np.asarray(fence.geofence_max_ned_m)
    outside = np.any((pts < lo) | (pts > hi), axis=1)
    if outside.any():
        p = pts[int(np.argmax(outside))]
        failures.append(f"geofence: the mission reaches ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m NED, outside the "
                        f"box {tuple(lo)}..{tuple(hi)} m (guard.geofence_min_ned_m / geofence_max_ned_m)")
    if failures:
        raise PreflightError("preflight failed: " + "; ".join(failures))
    return warnings
