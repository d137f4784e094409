"""``--controller px4`` / ``px4-ff``: PX4's own cascade tracks position setpoints.

* ``px4`` -- the paper's baseline: SET_POSITION_TARGET_LOCAL_NED (84),
  LOCAL_NED, the reference position and yaw only;
* ``px4-ff`` -- the same plus the reference velocity and acceleration as
  feed-forward: the strongest fair baseline.

Before take-off (streaming so PX4 accepts OFFBOARD) both send a position hold
at the current pose.  No prediction: the horizon is 0 and the setpoint aims at
r(t); no diagnostics.
"""

from __future__ import annotations

import math
from typing import Any

from nrd.controllers.base import Setpoint

__all__ = ["PX4Controller", "make_px4", "make_px4_ff", "TYPE_MASK_POSITION", "TYPE_MASK_POSITION_FF"]

TYPE_MASK_POSITION = 0b100111111000  # velocity, acceleration and yaw rate ignored
TYPE_MASK_POSITION_FF = 0b100000000000  # yaw rate ignored


class PX4Controller:
    """``px4`` (position only) or ``px4-ff`` (position + velocity + acceleration feed-forward)."""

    def __init__(self, feed_forward: bool):
        self.name = "px4-ff" if feed_forward else "px4"
        self.feed_forward = feed_forward
        self.horizon_s = 0.0

    def bind_timesync(self, timesync: Any) -> None:
        """PX4 tracks on its own clock: nothing to sync."""

    def idle(self, t: float, vehicle) -> Setpoint:
        p = vehicle.pose.pos_ned_m if vehicle.pose is not None else (0.0, 0.0, 0.0)
        yaw = vehicle.state_vector()[8] if vehicle.pose is not None else 0.0
        return self._position(t, p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw, TYPE_MASK_POSITION)

    def track(self, t: float, dt: float, vehicle, reference) -> Setpoint:
        r = reference.sample(t)
        mask = TYPE_MASK_POSITION_FF if self.feed_forward else TYPE_MASK_POSITION
        sp = self._position(t, r.pos_ned_m, r.vel_ned_mps, r.acc_ned_mps2, r.yaw_rad, mask)
        sp.r_future = tuple(r.output)  # the horizon is 0: the setpoint is r(t)
        return sp

    def reset(self) -> None:
        """Stateless."""

    def drain_notes(self) -> list[str]:
        return []

    def describe(self) -> dict:
        return {"controller_variants": [], "controller_horizon_s": self.horizon_s, "controller_notes": [],
                "feed_forward": self.feed_forward}

    def _position(self, t, p, v, a, yaw, mask) -> Setpoint:
        fields = dict(time_boot_ms=int(t * 1000) & 0xFFFFFFFF, coordinate_frame=1, type_mask=mask,
                      x=float(p[0]), y=float(p[1]), z=float(p[2]), vx=float(v[0]), vy=float(v[1]), vz=float(v[2]),
                      afx=float(a[0]), afy=float(a[1]), afz=float(a[2]), yaw=float(math.remainder(yaw, 2 * math.pi)),
                      yaw_rate=0.0)
        return Setpoint("SET_POSITION_TARGET_LOCAL_NED", fields)


def make_px4(app_cfg) -> PX4Controller:
    """``px4``: position and yaw only (the paper's baseline)."""
    return PX4Controller(feed_forward=False)


def make_px4_ff(app_cfg) -> PX4Controller:
    """``px4-ff``: plus velocity and acceleration feed-forward."""
    return PX4Controller(feed_forward=True)
