"""The identification flight's schedule and reference (nrd.identify.plan, nrd.identify.excite): the trajectory
contract (exact derivatives), the cruise at constant speed, the geofence, and the excitation layer's rules."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from nrd.app.config import load_app_config
from nrd.controllers.base import Setpoint
from nrd.identify.excite import RECORD_COLUMNS, ExcitationController
from nrd.identify.plan import LEG_RAMP_S, cruise_windows, excitations, reference
from nrd.identify.settings import IdentifySettings

S = IdentifySettings()


def test_the_schedule_per_axis_and_the_throttle_steps():
    ex = excitations(S)
    assert [e.label for e in ex] == ["p+0.6", "p-0.6", "q+0.6", "q-0.6", "r+0.8", "r-0.8", "throttle+0.05",
                                     "throttle-0.05"]
    assert ex[0].t0_s == S.hover_s
    for a, b in zip(ex, ex[1:]):
        assert b.t0_s == pytest.approx(a.t1_s + S.recover_s)  # recover_s of hover control after each


def test_the_reference_derivatives_are_exact_and_it_ends_at_rest_where_it_began():
    r = reference(S, (0.0, 0.0, -1.25))
    dt = 1e-4
    for t in np.linspace(0.0, r.duration_s, 997):
        a, b = r.sample(t - dt / 2 if t > dt else t), r.sample(t + dt / 2 if t > dt else t + dt)
        h = dt if t > dt else dt
        s = r.sample(t)
        np.testing.assert_allclose((b.pos_ned_m - a.pos_ned_m) / h, s.vel_ned_mps, atol=2e-4)
        np.testing.assert_allclose((b.vel_ned_mps - a.vel_ned_mps) / h, s.acc_ned_mps2, atol=2e-3)
    end = r.sample(r.duration_s + 5.0)
    np.testing.assert_allclose(end.pos_ned_m, [0.0, 0.0, -1.25], atol=1e-9)
    np.testing.assert_allclose(end.vel_ned_mps, 0.0, atol=1e-12)


def test_the_cruise_is_at_leg_speed_and_the_acceleration_bounded_by_the_quintic_ramp():
    r = reference(S, (0.0, 0.0, -1.25))
    for t0, t1, axis in cruise_windows(S):
        for t in np.linspace(t0, t1, 20, endpoint=False):
            assert abs(abs(r.sample(t).vel_ned_mps[axis]) - S.leg_speed_mps) < 1e-9
    acc = max(np.abs(r.sample(t).acc_ned_mps2).max() for t in np.arange(0.0, r.duration_s, 0.005))
    assert acc == pytest.approx(1.875 * S.leg_speed_mps / LEG_RAMP_S, rel=1e-3)  # max of 30 tau^2 (1 - tau)^2


def test_the_shipped_sequence_passes_the_preflight_and_the_geofence():
    from nrd.flight.preflight import preflight

    cfg = load_app_config()
    r = reference(cfg.identify, (0.0, 0.0, -1.25))
    preflight(cfg, r, r.duration_s)  # raises on an infeasible or fenced-out mission


class _Inner:
    name, horizon_s = "nr", 0.8

    def __init__(self):
        self.calls = 0

    def bind_timesync(self, ts):
        pass

    def idle(self, t, v):
        return Setpoint("SET_ATTITUDE_TARGET", {"thrust": 0.1, "body_roll_rate": 0.0, "body_pitch_rate": 0.0,
                                                "body_yaw_rate": 0.0})

    def track(self, t, dt, v, ref):
        self.calls += 1
        return Setpoint("SET_ATTITUDE_TARGET", {"thrust": 0.47, "body_roll_rate": 0.01, "body_pitch_rate": 0.02,
                                                "body_yaw_rate": 0.03}, (16.0, 0.01, 0.02, 0.03), 0.47)

    def reset(self):
        pass

    def drain_notes(self):
        return []

    def describe(self):
        return {}


class _Vehicle:
    pose = SimpleNamespace(pos_ned_m=(0, 0, -1.25), vel_ned_mps=(0, 0, 0), quat_wxyz=(1, 0, 0, 0),
                           omega_frd_radps=(0.0, 0.0, 0.0), t_recv=0.0)

    def pose_time_s(self, pose):
        return 0.0


class _Ref:
    t_track = 10.0
    _hold_from = math.inf

    def phase_at(self, t):
        return "track" if t >= self.t_track else "settle"


def test_the_layer_overrides_one_axis_in_its_window_and_records_each_tracking_tick():
    c = ExcitationController(_Inner(), excitations(S))
    ref, v = _Ref(), _Vehicle()
    before = c.track(9.0, 0.01, v, ref)  # settle: untouched, not recorded
    assert before.fields["body_roll_rate"] == 0.01 and c.rows == []
    sp = c.track(10.0 + S.hover_s + 0.1, 0.01, v, ref)  # inside p+0.6
    assert sp.fields["body_roll_rate"] == 0.6 and sp.fields["body_pitch_rate"] == 0.02 and sp.u[1] == 0.6
    ex = excitations(S)
    sp = c.track(10.0 + ex[6].t0_s + 0.01, 0.01, v, ref)  # throttle+0.05
    assert sp.fields["thrust"] == pytest.approx(0.52) and sp.throttle == pytest.approx(0.52)
    assert len(c.rows) == 2 and len(c.rows[0]) == len(RECORD_COLUMNS)
    assert c.rows[0][RECORD_COLUMNS.index("excitation")] == "p+0.6"


def test_no_excitation_once_a_safe_path_holds():
    c = ExcitationController(_Inner(), excitations(S))
    ref = _Ref()
    ref._hold_from = 12.0
    sp = c.track(10.0 + S.hover_s + 0.1, 0.01, _Vehicle(), ref)
    assert sp.fields["body_roll_rate"] == 0.01
