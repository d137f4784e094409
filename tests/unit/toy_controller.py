"""A toy controller written against the contract alone (tests/unit/test_controller_contract.py registers it).

``toy-lead``: PX4 position setpoints aimed ``LEAD_S`` ahead on the reference (position and
yaw only); before take-off a hold at the current pose.  It imports nothing of nrd's
controllers but the Setpoint type (and frames for its yaw): what a new controller needs.
"""

from __future__ import annotations

import math

from nrd.controllers.base import Setpoint
from nrd.core.frames import euler_from_quat

LEAD_S = 0.1
_POSITION_ONLY = 0b100111111000  # SET_POSITION_TARGET_LOCAL_NED: velocity, acceleration and yaw rate ignored


class ToyLead:
    name = "toy-lead"
    horizon_s = LEAD_S

    def __init__(self) -> None:
        self.notes: list[str] = []
        self._drained = 0
        self._engaged = False

    def bind_timesync(self, timesync) -> None:
        pass

    def idle(self, t, vehicle) -> Setpoint:
        self._engaged = False
        pose = vehicle.pose
        x, y, z = pose.pos_ned_m if pose is not None else (0.0, 0.0, 0.0)
        yaw = euler_from_quat(pose.quat_wxyz)[2] if pose is not None else 0.0
        return self._setpoint(t, (x, y, z), yaw)

    def track(self, t, dt, vehicle, reference) -> Setpoint:
        if not self._engaged:
            self._engaged = True
            self.notes.append(f"engaged at t = {t:.2f} s, aiming {LEAD_S:g} s ahead")
        r = reference.sample(t + LEAD_S)
        sp = self._setpoint(t, r.pos_ned_m, r.yaw_rad)
        sp.r_future = tuple(float(v) for v in r.output)
        return sp

    def reset(self) -> None:
        self._engaged = False

    def drain_notes(self) -> list[str]:
        new = self.notes[self._drained:]
        self._drained = len(self.notes)
        return new

    def describe(self) -> dict:
        return {"controller_variants": [], "controller_horizon_s": LEAD_S, "controller_notes": list(self.notes)}

    @staticmethod
    def _setpoint(t, p, yaw) -> Setpoint:
        fields = dict(time_boot_ms=int(t * 1000) & 0xFFFFFFFF, coordinate_frame=1, type_mask=_POSITION_ONLY,
                      x=float(p[0]), y=float(p[1]), z=float(p[2]), vx=0.0, vy=0.0, vz=0.0, afx=0.0, afy=0.0,
                      afz=0.0, yaw=float(math.remainder(yaw, 2 * math.pi)), yaw_rate=0.0)
        return Setpoint("SET_POSITION_TARGET_LOCAL_NED", fields)


def make(app_cfg) -> ToyLead:
    return ToyLead()
