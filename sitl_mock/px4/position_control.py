"""PX4's multicopter position/velocity cascade (mc_pos_control PositionControl) and AUTO setpoint helpers.

This is the BASELINE nrd is compared against: PX4 fed a position setpoint, or
position + velocity + acceleration feed-forward (SET_POSITION_TARGET_LOCAL_NED ->
trajectory_setpoint).  Setpoint components that are NaN are not controlled, as in
PX4 (``addIfNotNan``: a NaN setpoint takes the controller's term, a NaN term
leaves the setpoint).  World NED, g = nrd.core.frames.GRAVITY_MPS2.

Per update (dt = time since the last local-position update):

* Velocity derivative for the D term: ``vel_dot = LPF1((v_k - v_{k-1}) / dt)``,
  ``y += a (x - y)``, ``a = b / (1 + b)``, ``b = 2 pi MPC_VELD_LP dt`` (PX4
  BlockDerivative; 0 on the first update).
* Position P: ``v_sp = vel_ff (+) Kp (p_sp - p)``, Kp = (MPC_XY_P, MPC_XY_P, MPC_Z_P);
  horizontal norm limited to MPC_XY_VEL_MAX giving priority to the position term
  (PX4 ControlMath::constrainXY); vertical to [-MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN].
* Velocity PID (accelerations): ``a_sp = acc_ff (+) (Kv e_v + I - Kd vel_dot)``,
  Kv/Ki/Kd = MPC_XY_VEL_{P,I,D}_ACC, MPC_Z_VEL_{P,I,D}_ACC.
* Acceleration -> thrust: body z (down axis) ``= normalize(-a_x, -a_y, g)``
  (MPC_ACC_DECOUPLE = 1; with 0: ``g - a_z``), tilt limited to MPC_TILTMAX_AIR;
  collective ``= (a_z hover/g - hover) / cos(tilt)``, at most ``-MPC_THR_MIN``;
  thrust vector ``= body_z * collective`` (normalized, NED; its norm is the
  collective throttle).
* Vertical priority: the z thrust is limited to ``sqrt(thr_max^2 - min(|xy|, margin)^2)``
  (MPC_THR_XY_MARG), then xy to ``sqrt(thr_max^2 - z^2)``.
* Anti-windup: z integrator frozen while the thrust is at MPC_THR_MIN (error
  pushing down) or MPC_THR_MAX (error pushing up); xy tracking anti-reset-windup
  ``e_xy -= (2 / Kv_xy) (a_sp,xy - a_produced,xy)``, ``a_produced = thr_xy g / hover``
  (Rundqwist 1990, as PX4); integral ``+= Ki e dt``, |I_z| <= g.
* Attitude setpoint from the thrust vector and yaw (PX4 ControlMath::thrustToAttitude):
  body z = -thrust direction, body x = normalize(y_C x body_z) with
  ``y_C = (-sin yaw, cos yaw, 0)`` (negated when upside down), body y = z x x.
  A NaN yaw setpoint holds the current yaw; a NaN yaw rate is 0.

Not modelled: PX4's hover-thrust estimator (MPC_USE_HTE), which adapts the
hover thrust in flight; here MPC_THR_HOVER (or ``hover_thrust``) is fixed and the
vertical integrator absorbs a mismatch.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional, Sequence

from nrd.core.frames import GRAVITY_MPS2, quat_from_rotmat_rows

from sitl_mock.px4.params import Px4Params

__all__ = [
    "TrajectorySetpoint",
    "PositionControlState",
    "PositionControlOutput",
    "PositionController",
    "constrain_xy",
    "limit_tilt",
    "thrust_to_attitude",
    "hold_setpoint",
    "takeoff_setpoint",
    "land_setpoint",
    "land_descent_speed",
]

NAN = float("nan")
_G = GRAVITY_MPS2
_F3 = tuple[float, float, float]


class TrajectorySetpoint(NamedTuple):
    """PX4 trajectory_setpoint (NED): NaN components are not controlled."""

    pos_ned_m: _F3 = (NAN, NAN, NAN)
    vel_ned_mps: _F3 = (NAN, NAN, NAN)
    acc_ned_mps2: _F3 = (NAN, NAN, NAN)
    yaw_rad: float = NAN
    yaw_rate_radps: float = NAN


class PositionControlState(NamedTuple):
    """Velocity integral (m/s^2) and the velocity-derivative filter's memory."""

    vel_int: _F3
    vel_prev: Optional[_F3]
    vel_dot: _F3


class PositionControlOutput(NamedTuple):
    """Attitude setpoint (w, x, y, z), collective throttle 0..1 and the cascade's intermediates."""

    quat_sp_wxyz: tuple[float, float, float, float]
    thrust: float
    thrust_ned: _F3
    acc_sp_ned_mps2: _F3
    vel_sp_ned_mps: _F3
    yaw_sp_rad: float
    yawspeed_sp_radps: float
    valid: bool


def _fin(x: float) -> bool:
    """Finite (not NaN, not +-inf)."""
    return x - x == 0.0


def _add_if_not_nan(sp: float, add: float) -> float:
    """PX4 ControlMath::addIfNotNan: NaN setpoint takes ``add``; a NaN ``add`` leaves ``sp``."""
    if _fin(sp) and _fin(add):
        return sp + add
    if not _fin(sp):
        return add
    return sp


def _constrain(v: float, lo: float, hi: float) -> float:
    """PX4 math::constrain (NaN passes through)."""
    return lo if v < lo else (hi if v > hi else v)


def constrain_xy(v0: Sequence[float], v1: Sequence[float], vmax: float) -> tuple[float, float]:
    """``v0 + v1`` with norm at most ``vmax``, keeping ``v0`` (priority) and scaling only ``v1``.

    If ``|v0| >= vmax`` the result is ``v0`` scaled to ``vmax``; otherwise
    ``v0 + s v1/|v1|`` with ``s >= 0`` solving ``|v0 + s u1| = vmax`` (PX4 ControlMath::constrainXY).
    """
    x0, y0 = v0
    x1, y1 = v1
    sx, sy = x0 + x1, y0 + y1
    if math.hypot(sx, sy) <= vmax:
        return (sx, sy)
    n0 = math.hypot(x0, y0)
    if n0 >= vmax:
        return (x0 / n0 * vmax, y0 / n0 * vmax)
    if math.hypot(x1 - x0, y1 - y0) < 0.001:
        return (x0 / n0 * vmax, y0 / n0 * vmax)
    n1 = math.hypot(x1, y1)
    if n0 < 0.001:
        return (x1 / n1 * vmax, y1 / n1 * vmax)
    ux, uy = x1 / n1, y1 / n1
    m = ux * x0 + uy * y0
    c = x0 * x0 + y0 * y0 - vmax * vmax
    s = -m + math.sqrt(m * m - c)
    return (x0 + ux * s, y0 + uy * s)


def limit_tilt(body_unit: Sequence[float], max_angle_rad: float) -> _F3:
    """Unit vector tilted at most ``max_angle_rad`` from world down (0, 0, 1), in its own vertical plane."""
    bx, by, bz = body_unit
    dot = _constrain(bz, -1.0, 1.0)
    angle = min(math.acos(dot), max_angle_rad)
    rx, ry, rz = bx, by, bz - dot
    nr = math.sqrt(rx * rx + ry * ry + rz * rz)
    if nr * nr < 1.1920929e-07:
        rx, ry, rz, nr = 1.0, 0.0, 0.0, 1.0
    s, c = math.sin(angle), math.cos(angle)
    return (s * rx / nr, s * ry / nr, c + s * rz / nr)


def thrust_to_attitude(thrust_ned: Sequence[float], yaw_rad: float) -> tuple[float, float, float, float]:
    """Attitude (w, x, y, z) whose body z is opposite the thrust vector, heading ``yaw_rad``."""
    tx, ty, tz = (float(v) for v in thrust_ned)
    n = math.sqrt(tx * tx + ty * ty + tz * tz)
    zx, zy, zz = (-tx / n, -ty / n, -tz / n) if n > 1e-5 else (0.0, 0.0, 1.0)
    cx, cy = -math.sin(yaw_rad), math.cos(yaw_rad)  # y_C, the desired yaw direction rotated by pi/2
    if abs(zz) > 1e-6:
        xx, xy, xz = cy * zz, -cx * zz, cx * zy - cy * zx  # y_C x body_z
        if zz < 0.0:
            xx, xy, xz = -xx, -xy, -xz
        nx = math.sqrt(xx * xx + xy * xy + xz * xz)
        xx, xy, xz = xx / nx, xy / nx, xz / nx
    else:
        xx, xy, xz = 0.0, 0.0, 1.0
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx  # body_z x body_x
    return quat_from_rotmat_rows(xx, yx, zx, xy, yy, zy, xz, yz, zz)


class PositionController:
    """PX4's position -> velocity -> acceleration -> thrust/attitude cascade (module docstring)."""

    __slots__ = ("kp", "kv", "ki", "kd", "vel_xy_max", "vel_up", "vel_dn", "tilt", "thr_min", "thr_max",
                 "xy_margin", "hover", "veld_lp_hz", "decouple")  # fmt: skip

    def __init__(self, params: Px4Params, hover_thrust: float | None = None):
        p = params
        self.kp: _F3 = (p.mpc_xy_p, p.mpc_xy_p, p.mpc_z_p)
        self.kv: _F3 = (p.mpc_xy_vel_p_acc, p.mpc_xy_vel_p_acc, p.mpc_z_vel_p_acc)
        self.ki: _F3 = (p.mpc_xy_vel_i_acc, p.mpc_xy_vel_i_acc, p.mpc_z_vel_i_acc)
        self.kd: _F3 = (p.mpc_xy_vel_d_acc, p.mpc_xy_vel_d_acc, p.mpc_z_vel_d_acc)
        self.vel_xy_max = p.mpc_xy_vel_max
        self.vel_up = p.mpc_z_vel_max_up
        self.vel_dn = p.mpc_z_vel_max_dn
        self.tilt = math.radians(p.mpc_tiltmax_air)
        self.thr_min = max(p.mpc_thr_min, 10e-4)  # PX4: keep a thrust vector to infer the attitude
        self.thr_max = p.mpc_thr_max
        self.xy_margin = p.mpc_thr_xy_marg
        h = p.mpc_thr_hover if hover_thrust is None else float(hover_thrust)
        if not 0.0 < h < 1.0:
            raise ValueError(f"hover_thrust must be in (0, 1), got {hover_thrust!r}")
        self.hover = h
        self.veld_lp_hz = p.mpc_veld_lp
        self.decouple = bool(p.mpc_acc_decouple)

    def initial_state(self) -> PositionControlState:
        return PositionControlState((0.0, 0.0, 0.0), None, (0.0, 0.0, 0.0))

    def update(
        self,
        state: PositionControlState,
        setpoint,
        pos_ned_m: Sequence[float],
        vel_ned_mps: Sequence[float],
        yaw_rad: float,
        dt_s: float,
    ) -> tuple[PositionControlState, PositionControlOutput]:
        """(new state, output) for ``setpoint`` (a :class:`TrajectorySetpoint` or any object with
        its fields, e.g. sitl_mock.setpoints.PositionSetpoint) and the estimated state."""
        dt = float(dt_s)
        if not dt > 0.0:
            raise ValueError(f"dt_s must be positive, got {dt_s!r}")
        px, py, pz = map(float, pos_ned_m)
        vel = tuple(map(float, vel_ned_mps))
        vx, vy, vz = vel

        # velocity derivative (PX4 BlockDerivative with MPC_VELD_LP)
        if state.vel_prev is None:
            vel_dot = (0.0, 0.0, 0.0)
        else:
            b = 2.0 * math.pi * self.veld_lp_hz * dt
            a = b / (1.0 + b) if self.veld_lp_hz > 0.0 else 1.0
            (qx, qy, qz), (d0, d1, d2) = state.vel_prev, state.vel_dot
            vel_dot = (d0 + a * ((vx - qx) / dt - d0), d1 + a * ((vy - qy) / dt - d1), d2 + a * ((vz - qz) / dt - d2))

        # position P
        kp = self.kp
        sp_pos, sp_vel, sp_acc = setpoint.pos_ned_m, setpoint.vel_ned_mps, setpoint.acc_ned_mps2
        p0, p1, p2 = (sp_pos[0] - px) * kp[0], (sp_pos[1] - py) * kp[1], (sp_pos[2] - pz) * kp[2]
        v0, v1, v2 = (_add_if_not_nan(float(sp_vel[0]), p0), _add_if_not_nan(float(sp_vel[1]), p1),
                      _add_if_not_nan(float(sp_vel[2]), p2))  # fmt: skip
        p0, p1 = (p0 if _fin(p0) else 0.0), (p1 if _fin(p1) else 0.0)
        v0, v1 = constrain_xy((p0, p1), (v0 - p0, v1 - p1), self.vel_xy_max)
        v2 = _constrain(v2, -self.vel_up, self.vel_dn)

        # velocity PID -> acceleration setpoint
        e0, e1, e2 = v0 - vx, v1 - vy, v2 - vz
        kv, kd = self.kv, self.kd
        i0, i1, i2 = state.vel_int
        w0, w1, w2 = vel_dot
        acc_sp = (_add_if_not_nan(float(sp_acc[0]), e0 * kv[0] + i0 - w0 * kd[0]),
                  _add_if_not_nan(float(sp_acc[1]), e1 * kv[1] + i1 - w1 * kd[1]),
                  _add_if_not_nan(float(sp_acc[2]), e2 * kv[2] + i2 - w2 * kd[2]))  # fmt: skip

        # acceleration -> thrust vector
        thr = self._acceleration_control(acc_sp)

        # vertical anti-windup
        if (thr[2] >= -self.thr_min and e2 >= 0.0) or (thr[2] <= -self.thr_max and e2 <= 0.0):
            e2 = 0.0
        # vertical priority with a horizontal margin
        thr_xy = math.hypot(thr[0], thr[1])
        tmax2 = self.thr_max * self.thr_max
        alloc_h = min(thr_xy, self.xy_margin)
        thr[2] = max(thr[2], -math.sqrt(tmax2 - alloc_h * alloc_h))
        txy2 = tmax2 - thr[2] * thr[2]
        txy_max = math.sqrt(txy2) if txy2 > 0.0 else 0.0
        if thr_xy > txy_max:
            thr[0] *= txy_max / thr_xy
            thr[1] *= txy_max / thr_xy
        # horizontal tracking anti-reset-windup
        arw = 2.0 / kv[0]
        g_h = _G / self.hover
        e0 -= arw * (acc_sp[0] - thr[0] * g_h)
        e1 -= arw * (acc_sp[1] - thr[1] * g_h)
        ki = self.ki
        n2 = i2 + (e2 if _fin(e2) else 0.0) * ki[2] * dt
        new_int = (i0 + (e0 if _fin(e0) else 0.0) * ki[0] * dt, i1 + (e1 if _fin(e1) else 0.0) * ki[1] * dt,
                   math.copysign(min(abs(n2), _G), n2))  # fmt: skip

        yaw_sp = float(setpoint.yaw_rad)
        yaw_sp = yaw_sp if _fin(yaw_sp) else float(yaw_rad)
        yawspeed = float(setpoint.yaw_rate_radps)
        yawspeed = yawspeed if _fin(yawspeed) else 0.0

        valid = (_fin(thr[0]) and _fin(thr[1]) and _fin(thr[2]) and _fin(acc_sp[0]) and _fin(acc_sp[1])
                 and _fin(acc_sp[2]) and _fin(sp_pos[0]) == _fin(sp_pos[1]) and _fin(sp_vel[0]) == _fin(sp_vel[1])
                 and _fin(sp_acc[0]) == _fin(sp_acc[1]))  # fmt: skip
        if valid:
            q_sp = thrust_to_attitude(thr, yaw_sp)
            thrust = math.sqrt(thr[0] * thr[0] + thr[1] * thr[1] + thr[2] * thr[2])
        else:
            q_sp, thrust = (NAN, NAN, NAN, NAN), NAN
        new_state = PositionControlState(new_int, vel, vel_dot)  # type: ignore[arg-type]
        out = PositionControlOutput(q_sp, thrust, (thr[0], thr[1], thr[2]), acc_sp, (v0, v1, v2), yaw_sp, yawspeed,
                                    valid)  # fmt: skip
        return new_state, out

    def _acceleration_control(self, acc_sp: Sequence[float]) -> list[float]:
        ax, ay, az = acc_sp
        zf = _G if self.decouple else _G - az
        n = math.sqrt(ax * ax + ay * ay + zf * zf)
        body_z = limit_tilt((-ax / n, -ay / n, zf / n), self.tilt)
        collective = az * (self.hover / _G) - self.hover
        collective /= body_z[2]
        collective = min(collective, -self.thr_min)
        return [body_z[0] * collective, body_z[1] * collective, body_z[2] * collective]


# --- AUTO-mode setpoint generators (PX4 FlightTaskAuto, simplified) --------------------------------


def hold_setpoint(pos_ned_m: Sequence[float], yaw_rad: float) -> TrajectorySetpoint:
    """Position hold (AUTO.LOITER) at ``pos_ned_m`` with heading ``yaw_rad``, zero velocity feed-forward."""
    x, y, z = (float(v) for v in pos_ned_m)
    return TrajectorySetpoint((x, y, z), (0.0, 0.0, 0.0), (NAN, NAN, NAN), float(yaw_rad), NAN)


def takeoff_setpoint(
    t_s: float, start_pos_ned_m: Sequence[float], height_m: float, yaw_rad: float, params: Px4Params
) -> TrajectorySetpoint:
    """Vertical climb of ``height_m`` above ``start_pos_ned_m`` at MPC_TKO_SPEED, ``t_s`` after the start.

    The climb rate ramps linearly from 0 to MPC_TKO_SPEED over MPC_TKO_RAMP_T
    (PX4's smooth-takeoff ramp, simplified to a linear velocity ramp), then holds;
    the position setpoint is the integral of that rate, and at ``height_m`` the
    setpoint becomes a hold.
    """
    x0, y0, z0 = (float(v) for v in start_pos_ned_m)
    v, ramp, t = params.mpc_tko_speed, params.mpc_tko_ramp_t, max(float(t_s), 0.0)
    if ramp > 0.0 and t < ramp:
        climbed, rate = 0.5 * v * t * t / ramp, v * t / ramp
    else:
        climbed, rate = v * (t - 0.5 * ramp), v
    if climbed >= height_m:
        return hold_setpoint((x0, y0, z0 - height_m), yaw_rad)
    return TrajectorySetpoint((x0, y0, z0 - climbed), (0.0, 0.0, -rate), (NAN, NAN, NAN), float(yaw_rad), NAN)


def land_descent_speed(dist_to_ground_m: float, params: Px4Params, range_valid: bool = True) -> float:
    """PX4 AUTO.LAND descent rate (m/s, positive down).

    MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below MPC_LAND_ALT2, linear
    in between; MPC_LAND_CRWL at or below MPC_LAND_ALT3 when a distance sensor reads
    the ground (SIH has one: the recording descends at ~0.65 m/s, then ~0.31 m/s
    for the last 0.7 m, rec. §7).
    """
    d = float(dist_to_ground_m)
    lo, hi = params.mpc_land_alt2, params.mpc_land_alt1
    v_lo, v_hi = params.mpc_land_speed, params.mpc_z_v_auto_dn
    if d <= lo:
        v = v_lo
    elif d >= hi:
        v = v_hi
    else:
        v = v_lo + (d - lo) / (hi - lo) * (v_hi - v_lo)
    if range_valid and d <= params.mpc_land_alt3:
        v = params.mpc_land_crwl
    return v


def land_setpoint(
    hold_pos_ned_m: Sequence[float], dist_to_ground_m: float, yaw_rad: float, params: Px4Params, range_valid: bool = True
) -> TrajectorySetpoint:
    """AUTO.LAND: hold x, y of ``hold_pos_ned_m``, descend at :func:`land_descent_speed` (z position free)."""
    x, y, _ = (float(v) for v in hold_pos_ned_m)
    vz = land_descent_speed(dist_to_ground_m, params, range_valid)
    return TrajectorySetpoint((x, y, NAN), (NAN, NAN, vz), (NAN, NAN, NAN), float(yaw_rad), NAN)
