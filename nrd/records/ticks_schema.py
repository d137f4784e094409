"""The columns of ticks.csv: one row per daemon tick (:mod:`nrd.daemon.log_rows` builds them).

Units and frames: positions m (NED), velocities m/s (NED), attitude rad (Z-Y-X Euler
of body FRD), ``r*`` the reference r(t) at the pose's time, ``rT*`` r(t + T) the
controller aimed at, ``rho_*`` its prediction at t + T and ``eta_*`` its barrier
terms (:data:`nrd.controllers.base.DIAGNOSTIC_COLUMNS`, NaN for a controller that
has none), ``u_*`` the commanded [thrust N, p, q, r rad/s] (NaN for position
setpoints), ``throttle`` what went to PX4, ``err_m`` |p - r|, timing in us / ms,
``guard`` the kind of the last guard event.
"""

from __future__ import annotations

__all__ = ["LOG_COLUMNS"]

LOG_COLUMNS = (
    "t_s", "phase", "mode", "armed", "px", "py", "pz", "vx", "vy", "vz", "roll", "pitch", "yaw",
    "rx", "ry", "rz", "ryaw", "rTx", "rTy", "rTz", "rTyaw", "rho_x", "rho_y", "rho_z", "rho_yaw",
    "u_thrust_n", "u_p", "u_q", "u_r", "throttle", "thrust_sat", "eta_thrust", "eta_p", "eta_q", "eta_r",
    "err_m", "compute_us", "jitter_ms", "latency_ms", "pose_age_ms", "guard",
)
