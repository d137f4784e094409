"""sitl_mock.px4.position_control: closed forms of PX4's cascade, its limits and the AUTO helpers.

Hand derivations used: at the setpoint with no error the acceleration setpoint is 0 and the
collective is MPC_THR_HOVER; an acceleration feed-forward a tilts the thrust by atan(a/g) and
scales it by 1/cos; the tilt never exceeds MPC_TILTMAX_AIR; velocity feed-forward passes to
the velocity setpoint unchanged when the position term is 0.  Closed loop: the
baseline flies the SIH quad from PX4's cascade down to the motors and lands at the speeds the
recording shows (README section 7: ~0.65 m/s, then ~0.31 m/s for the last 0.7 m).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.core.frames import GRAVITY_MPS2, euler_from_quat, rotmat_from_quat
from sitl_mock.px4.params import Px4Params
from sitl_mock.px4.position_control import (
    NAN,
    PositionController,
    TrajectorySetpoint,
    constrain_xy,
    hold_setpoint,
    land_descent_speed,
    land_setpoint,
    takeoff_setpoint,
    thrust_to_attitude,
)

G = GRAVITY_MPS2
P = Px4Params()


def one_step(setpoint, pos=(0.0, 0.0, -2.0), vel=(0.0, 0.0, 0.0), yaw=0.0, params=P, hover=None, dt=0.008):
    c = PositionController(params, hover)
    return c.update(c.initial_state(), setpoint, pos, vel, yaw, dt)


def tilt_of(q) -> float:
    return math.acos(float(np.clip(rotmat_from_quat(q)[2, 2], -1.0, 1.0)))


@pytest.mark.parametrize("hover", [0.5, 0.4903, 0.77])
def test_hover_at_the_setpoint_gives_hover_thrust(hover):
    _, out = one_step(hold_setpoint((0.0, 0.0, -2.0), 0.3), params=P, hover=hover)
    assert out.valid
    assert out.thrust == pytest.approx(hover, abs=1e-12)
    assert out.acc_sp_ned_mps2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert euler_from_quat(out.quat_sp_wxyz) == pytest.approx((0.0, 0.0, 0.3), abs=1e-12)


def test_default_hover_is_mpc_thr_hover():
    _, out = one_step(hold_setpoint((0.0, 0.0, -2.0), 0.0))
    assert out.thrust == pytest.approx(0.5)


@given(st.floats(5.0, 1000.0), st.floats(-math.pi, math.pi))
@settings(max_examples=40, deadline=None)
def test_tilt_limit_for_large_position_errors(dist, heading):
    sp = hold_setpoint((dist * math.cos(heading), dist * math.sin(heading), -2.0), 0.0)
    _, out = one_step(sp, vel=(-5.0 * math.cos(heading), -5.0 * math.sin(heading), 0.0))
    assert tilt_of(out.quat_sp_wxyz) == pytest.approx(math.radians(45.0), abs=1e-9)
    thr = np.array(out.thrust_ned)
    # thrust leans towards the target, within the limit
    assert thr[:2] @ np.array([math.cos(heading), math.sin(heading)]) > 0
    assert math.acos(-thr[2] / np.linalg.norm(thr)) <= math.radians(45.0) + 1e-9


def test_velocity_feed_forward_passes_through():
    sp = TrajectorySetpoint((NAN, NAN, NAN), (1.0, -0.5, 0.2), (NAN, NAN, NAN), 0.0, NAN)
    _, out = one_step(sp, vel=(1.0, -0.5, 0.2))
    assert out.vel_sp_ned_mps == pytest.approx((1.0, -0.5, 0.2))
    assert out.acc_sp_ned_mps2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert out.thrust == pytest.approx(0.5) and tilt_of(out.quat_sp_wxyz) == pytest.approx(0.0, abs=1e-9)
    # position + velocity feed-forward: v_sp = v_ff + Kp e
    sp = TrajectorySetpoint((0.1, 0.0, -2.0), (1.0, 0.0, 0.0), (NAN, NAN, NAN), 0.0, NAN)
    _, out = one_step(sp)
    assert out.vel_sp_ned_mps == pytest.approx((1.0 + 0.95 * 0.1, 0.0, 0.0))


def test_acceleration_feed_forward_tilts_and_scales():
    a = 2.0
    sp = TrajectorySetpoint((0.0, 0.0, -2.0), (0.0, 0.0, 0.0), (a, 0.0, 0.0), 0.0, NAN)
    _, out = one_step(sp)
    tilt = math.atan2(a, G)
    assert tilt_of(out.quat_sp_wxyz) == pytest.approx(tilt, abs=1e-12)
    assert out.thrust == pytest.approx(0.5 / math.cos(tilt), abs=1e-12)
    roll, pitch, _ = euler_from_quat(out.quat_sp_wxyz)
    assert pitch == pytest.approx(-tilt, abs=1e-12) and roll == pytest.approx(0.0, abs=1e-12)  # nose down


def test_velocity_limits():
    _, out = one_step(hold_setpoint((0.0, 0.0, -100.0), 0.0))  # 98 m up: MPC_Z_VEL_MAX_UP
    assert out.vel_sp_ned_mps[2] == pytest.approx(-3.0)
    _, out = one_step(hold_setpoint((0.0, 0.0, 100.0), 0.0))
    assert out.vel_sp_ned_mps[2] == pytest.approx(1.5)
    _, out = one_step(hold_setpoint((300.0, 400.0, -2.0), 0.0))
    assert math.hypot(*out.vel_sp_ned_mps[:2]) == pytest.approx(12.0)


def test_vertical_priority_keeps_a_horizontal_margin():
    sp = TrajectorySetpoint((NAN, NAN, NAN), (5.0, 0.0, -3.0), (NAN, NAN, NAN), 0.0, NAN)
    _, out = one_step(sp, vel=(0.0, 0.0, 3.0))  # far too slow up and sideways: both saturate
    thr = out.thrust_ned
    assert math.sqrt(sum(v * v for v in thr)) == pytest.approx(1.0, abs=1e-12)  # MPC_THR_MAX
    assert math.hypot(thr[0], thr[1]) == pytest.approx(0.3, abs=1e-12)  # MPC_THR_XY_MARG
    assert thr[2] == pytest.approx(-math.sqrt(1 - 0.09), abs=1e-12)


def test_minimum_thrust():
    sp = TrajectorySetpoint((NAN, NAN, NAN), (0.0, 0.0, 1.5), (NAN, NAN, NAN), 0.0, NAN)
    _, out = one_step(sp, vel=(0.0, 0.0, -3.0))
    assert out.thrust == pytest.approx(0.12)


def test_vertical_integrator_freezes_at_minimum_thrust_and_is_bounded_by_g():
    c = PositionController(P)
    s = c.initial_state()
    sp = TrajectorySetpoint((NAN, NAN, NAN), (0.0, 0.0, 1.5), (NAN, NAN, NAN), 0.0, NAN)
    for _ in range(50):
        s, out = c.update(s, sp, (0, 0, -2), (0, 0, -3.0), 0.0, 0.01)
    assert s.vel_int[2] == 0.0 and out.thrust == pytest.approx(0.12)
    # asking to climb with a low hover thrust (0.3): the thrust never saturates, the integral stops at -g
    c = PositionController(P, hover_thrust=0.3)
    s = c.initial_state()
    sp = TrajectorySetpoint((NAN, NAN, NAN), (0.0, 0.0, -0.2), (NAN, NAN, NAN), 0.0, NAN)
    for _ in range(3000):
        s, out = c.update(s, sp, (0, 0, -2), (0, 0, 0.0), 0.0, 0.01)
    assert s.vel_int[2] == pytest.approx(-G) and out.thrust < 1.0


def test_integrator_rate_and_horizontal_anti_windup():
    c = PositionController(P)
    sp = TrajectorySetpoint((NAN, NAN, NAN), (0.1, 0.0, 0.0), (NAN, NAN, NAN), 0.0, NAN)
    s, _ = c.update(c.initial_state(), sp, (0, 0, -2), (0, 0, 0), 0.0, 0.01)
    assert s.vel_int[0] == pytest.approx(0.4 * 0.1 * 0.01)  # Ki e dt, unsaturated
    # saturated horizontally: ARW feeds back the acceleration that could not be produced
    sp = TrajectorySetpoint((NAN, NAN, NAN), (10.0, 0.0, 0.0), (NAN, NAN, NAN), 0.0, NAN)
    s, out = c.update(c.initial_state(), sp, (0, 0, -2), (0, 0, 0), 0.0, 0.01)
    produced = out.thrust_ned[0] * G / 0.5
    e_arw = 10.0 - (2.0 / 1.8) * (out.acc_sp_ned_mps2[0] - produced)
    assert s.vel_int[0] == pytest.approx(0.4 * e_arw * 0.01)
    assert s.vel_int[0] < 0.4 * 10.0 * 0.01


def test_velocity_derivative_d_term():
    c = PositionController(P)
    sp = TrajectorySetpoint((NAN, NAN, NAN), (0.0, 0.0, 0.0), (NAN, NAN, NAN), 0.0, NAN)
    s1, out = c.update(c.initial_state(), sp, (0, 0, -2), (0, 0, 0), 0.0, 0.01)
    s, out = c.update(s1, sp, (0, 0, -2), (0.1, 0, 0), 0.0, 0.01)
    b = 2 * math.pi * 5.0 * 0.01
    vdot = b / (1 + b) * (0.1 / 0.01)
    assert s.vel_dot[0] == pytest.approx(vdot)
    # the output uses the integral from before this update
    assert out.acc_sp_ned_mps2[0] == pytest.approx(-1.8 * 0.1 + s1.vel_int[0] - 0.2 * vdot)


def test_nan_yaw_holds_current_heading_and_invalid_pairs():
    _, out = one_step(TrajectorySetpoint((0, 0, -2), (0, 0, 0)), yaw=1.2)
    assert out.yaw_sp_rad == 1.2 and out.yawspeed_sp_radps == 0.0
    assert euler_from_quat(out.quat_sp_wxyz)[2] == pytest.approx(1.2)
    _, out = one_step(TrajectorySetpoint((0.0, NAN, -2.0), (0, 0, 0)))  # x without y
    assert not out.valid


@given(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), st.tuples(st.floats(-20, 20), st.floats(-20, 20)), st.floats(0.1, 15))
@settings(max_examples=200, deadline=None)
def test_constrain_xy(v0, v1, vmax):
    out = constrain_xy(v0, v1, vmax)
    s = (v0[0] + v1[0], v0[1] + v1[1])
    if math.hypot(*s) <= vmax:
        assert out == pytest.approx(s)
    else:
        assert math.hypot(*out) == pytest.approx(vmax, rel=1e-9)
        if math.hypot(*v0) >= vmax:  # the priority term alone is kept (scaled)
            assert out[0] * v0[1] - out[1] * v0[0] == pytest.approx(0.0, abs=1e-6 * vmax * math.hypot(*v0))


@given(st.floats(-math.pi, math.pi), st.floats(0.0, 1.0), st.floats(-math.pi, math.pi))
@settings(max_examples=100, deadline=None)
def test_thrust_to_attitude(az, tilt, yaw):
    thr = 0.6 * np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), -math.cos(tilt)])
    q = thrust_to_attitude(thr, yaw)
    R = rotmat_from_quat(q)
    assert R[:, 2] == pytest.approx(-thr / np.linalg.norm(thr), abs=1e-9)  # body z opposite the thrust
    # heading: body x projected on the horizontal plane points at yaw (body x is orthogonal to y_C)
    assert R[:, 0] @ np.array([-math.sin(yaw), math.cos(yaw), 0.0]) == pytest.approx(0.0, abs=1e-9)
    assert R[:, 0] @ np.array([math.cos(yaw), math.sin(yaw), 0.0]) > 0


def test_land_speeds():
    # MPC_LAND_CRWL 0.3 below MPC_LAND_ALT3 1 m (distance sensor), MPC_LAND_SPEED 0.7 below ALT2 5 m,
    # MPC_Z_V_AUTO_DN 1.5 above ALT1 10 m, linear in between
    assert land_descent_speed(0.5, P) == 0.3
    assert land_descent_speed(1.0, P) == 0.3
    assert land_descent_speed(1.01, P) == 0.7
    assert land_descent_speed(0.5, P, range_valid=False) == 0.7
    assert land_descent_speed(7.5, P) == pytest.approx(0.7 + 0.5 * 0.8)
    assert land_descent_speed(30.0, P) == 1.5
    sp = land_setpoint((1.0, 2.0, -3.0), 3.0, 0.5, P)
    assert sp.pos_ned_m[:2] == (1.0, 2.0) and math.isnan(sp.pos_ned_m[2])
    assert sp.vel_ned_mps[2] == 0.7 and math.isnan(sp.vel_ned_mps[0])


def test_takeoff_profile():
    # linear velocity ramp over MPC_TKO_RAMP_T = 3 s to MPC_TKO_SPEED = 1.5 m/s
    sp = takeoff_setpoint(1.0, (0.0, 0.0, 0.0), 10.0, 0.0, P)
    assert sp.vel_ned_mps[2] == pytest.approx(-0.5) and sp.pos_ned_m[2] == pytest.approx(-0.5 * 1.5 * 1.0 / 3.0)
    sp = takeoff_setpoint(5.0, (0.0, 0.0, 0.0), 10.0, 0.0, P)
    assert sp.vel_ned_mps[2] == pytest.approx(-1.5) and sp.pos_ned_m[2] == pytest.approx(-1.5 * (5.0 - 1.5))
    sp = takeoff_setpoint(60.0, (1.0, 2.0, -0.1), 2.5, 0.3, P)
    assert sp.pos_ned_m == pytest.approx((1.0, 2.0, -2.6)) and sp.vel_ned_mps == (0.0, 0.0, 0.0)


# --- closed loop: PX4's cascade flying the SIH quad -----------------------------------------------


def fly(model_name, setpoint_fn, seconds, start=(0.0, 0.0, -2.0), params=P, on_ground=False):
    """Position control on the 8 ms estimator grid, attitude on the 4 ms grid, rate loop at 500 Hz."""
    from sitl_mock.physics import initial_state, step
    from sitl_mock.px4.allocation import Allocator
    from sitl_mock.px4.attitude_control import AttitudeController
    from sitl_mock.px4.rate_control import RateLoop
    from sitl_mock.vehicle import load_vehicle

    m = load_vehicle(model_name)
    dt = 0.002
    loop = RateLoop(params, Allocator(m, params.mc_airmode), dt)
    att = AttitudeController(params)
    pc = PositionController(params, hover_thrust=m.hover_throttle)
    h = m.hover_throttle
    s = initial_state(m, start, motor_u=(0.0,) * 4 if on_ground else (h,) * 4)
    ls, ps = loop.initial_state(), pc.initial_state()
    out = None
    rate_sp, thrust = (0.0, 0.0, 0.0), h
    log = []
    for k in range(round(seconds / dt)):
        t = k * dt
        if k % 4 == 0:
            yaw = euler_from_quat(s.quat_wxyz)[2]
            ps, out = pc.update(ps, setpoint_fn(t, s), s.pos_ned_m, s.vel_ned_mps, yaw, 0.008)
        if k % 2 == 0:
            rate_sp = att.rate_setpoint(s.quat_wxyz, out.quat_sp_wxyz, out.yawspeed_sp_radps)
            thrust = out.thrust
        ls, cmd = loop.step(ls, s.omega_frd_radps, rate_sp, thrust, landed=s.on_ground)
        s = step(s, cmd, (0.0, 0.0, 0.0), dt, m)
        log.append((t + dt, *s.pos_ned_m, *s.vel_ned_mps, tilt_of(s.quat_wxyz), s.on_ground))
    return np.array(log, dtype=float)


def test_closed_loop_position_step_and_hold():
    log = fly("sih_quadx", lambda t, s: hold_setpoint((2.0, -1.0, -3.0), 0.5), 10.0)
    x, y, z = log[:, 1], log[:, 2], log[:, 3]
    # P 0.95 with the velocity PID: ~8 % overshoot, then the integral (built against SIH's drag) unwinds slowly
    assert x.max() < 2.0 + 0.1 * 2.0 and abs(z[-1] + 3.0) < 0.01
    assert abs(x[-1] - 2.0) < 0.06 and abs(y[-1] + 1.0) < 0.03 and (x[-1] - 2.0) * (y[-1] + 1.0) < 0  # along the step
    assert log[:, 7].max() < math.radians(45.0)
    # x500 model hovers at 0.77 while MPC_THR_HOVER is 0.5: with hover_thrust from the model it still holds
    log = fly("x500", lambda t, s: hold_setpoint((0.0, 0.0, -2.0), 0.0), 4.0)
    assert np.abs(log[-250:, 3] + 2.0).max() < 0.02


def test_closed_loop_land_speeds_match_the_recording():
    # README section 7 / events.json 7c: NAV_LAND at 2.02 m; descent ~0.65 m/s, slowing to ~0.31 m/s for the
    # last 0.7 m; touchdown 5.13 s after the command (about 0.1 s of it is the mode switch, not modelled here)
    hold = (0.0, 0.0, 0.0)
    log = fly("sih_quadx", lambda t, s: land_setpoint(hold, -s.pos_ned_m[2], 0.0, P), 7.0, start=(0.0, 0.0, -2.02))
    t, z, vz, ground = log[:, 0], log[:, 3], log[:, 6], log[:, 8].astype(bool)
    fast = (-z > 1.2) & (-z < 1.9)
    slow = (-z > 0.1) & (-z < 0.6)
    assert np.mean(vz[fast]) == pytest.approx(0.65, abs=0.08)
    assert np.mean(vz[slow]) == pytest.approx(0.31, abs=0.03)
    assert ground.any() and t[np.argmax(ground)] == pytest.approx(5.13 - 0.1, abs=0.6)
