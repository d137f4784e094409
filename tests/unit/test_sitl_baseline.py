"""PX4's native position control in sitl_mock (the baseline nrd is compared against):
SET_POSITION_TARGET_LOCAL_NED with position only, and with velocity/acceleration feed-forward."""

from __future__ import annotations

import math

import numpy as np

from sitl_mock.sim import SitlMock
from tests.conformance.companion import ScriptedCompanion

POS_ONLY = 0b100111111000  # velocity, acceleration, yaw rate ignored (yaw used)
POS_VEL_ACC = 0b100000000000  # only yaw rate ignored


def _position_flight(ref, mask, until_s, vehicle="x500v2_paper"):
    c = ScriptedCompanion(SitlMock(vehicle, seed=0))

    def make(t, latest):
        p, v, a = ref(t)
        return c.mav.set_position_target_local_ned_encode(int(t * 1000), 1, 1, 1, mask, *p, *v, *a, 0.0, 0.0)

    c.stream("SET_POSITION_TARGET_LOCAL_NED", make, 50.0, start_s=4.5)
    c.command_at(5.5, 176, 1, 6, 0)
    c.command_at(6.0, 400, 1)
    c.run_until(until_s)
    return c


def test_position_hold_climbs_and_holds():
    c = _position_flight(lambda t: ((0.5, -0.3, -1.5), (0, 0, 0), (0, 0, 0)), POS_ONLY, 16.0)
    assert c.mode == "OFFBOARD" and c.armed
    lp = c.latest["LOCAL_POSITION_NED"]
    assert abs(lp.x - 0.5) < 0.05 and abs(lp.y + 0.3) < 0.05 and abs(lp.z + 1.5) < 0.05
    assert max(abs(r.msg.roll) for r in c.messages("ATTITUDE")) < math.radians(45.0)  # MPC_TILTMAX_AIR


def _circle(period_s, radius=0.8, start=12.0):
    w = 2 * math.pi / period_s

    def ref(t):
        if t < start:
            return (radius, 0.0, -1.25), (0, 0, 0), (0, 0, 0)
        s = t - start
        return ((radius * math.cos(w * s), radius * math.sin(w * s), -1.25),
                (-radius * w * math.sin(w * s), radius * w * math.cos(w * s), 0.0),
                (-radius * w * w * math.cos(w * s), -radius * w * w * math.sin(w * s), 0.0))

    return ref


def _rmse(c, ref, t0, t1):
    errs = [np.linalg.norm(np.array([r.msg.x, r.msg.y, r.msg.z]) - np.array(ref(r.t_s)[0]))
            for r in c.messages("LOCAL_POSITION_NED") if t0 <= r.t_s < t1]
    return float(np.sqrt(np.mean(np.square(errs))))


def test_feed_forward_beats_position_only_on_a_circle():
    ref = _circle(6.28)
    pos_only = _rmse(_position_flight(ref, POS_ONLY, 26.0), ref, 16.0, 26.0)
    with_ff = _rmse(_position_flight(ref, POS_VEL_ACC, 26.0), ref, 16.0, 26.0)
    # position-only P (0.95/s) lags: steady error about R w / sqrt(Kp^2 + w^2) ~ R w / Kp for w >> Kp
    assert pos_only > 0.3
    assert with_ff < 0.5 * pos_only
