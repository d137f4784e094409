"""Rigid-body quadrotor physics: pure functions of (state, motor command, wind, dt, vehicle).

Equations (world NED, body FRD, quaternion (w, x, y, z) rotating body -> world as in
:mod:`nrd.core.frames`; ``R = R(q)``):

* ``p' = v``;  ``m v' = m g e_z + R (F_rotor + F_drag) + F_ext``  (``F_ext``: a scenario push, NED);  ``F_rotor = (0, 0, -sum f_i)``;
  ``F_drag,k = -(c1_k a_k + c2_k |a_k| a_k)``, ``a = R^T (v - wind)`` (air-relative, body axes).
* ``q' = 1/2 q (x) (0, omega)``  (body rates, Hamilton product).
* ``I omega' = tau - omega x I omega - k_w omega``, ``tau = sum (-py_i f_i, px_i f_i, km_i f_i)``
  (rotor position x thrust along -z, plus the KM reaction torques; PX4 CA_ROTORi_*).
* Rotor ``i`` thrust ``f_i = F(u_i) / 4`` with ``F`` the vehicle's COLLECTIVE thrust model
  (:mod:`nrd.core.thrust_models`, via ``ThrustModel.force_from_throttle``).
* Motor lag on the normalized actuator state, first order with separate time constants:
  ``u_i' = (c_i - u_i) / tau``, ``tau = tau_up`` if ``c_i > u_i`` else ``tau_down``
  (the Gazebo motor plugin's filter).  For the Gazebo ``w = w_min + span u`` maps this is the
  same lag on rotor speed.  With the command held over a step (zero-order hold) the sign of
  ``c - u`` cannot change, so the lag is solved exactly: ``u(t) = c + (u0 - c) e^{-t/tau}``;
  the RK4 stages use that exact ``u`` at ``t``, ``t + h/2`` and ``t + h``.
* Integration: classic RK4 on (p, v, q, omega) with steps of at most ``MAX_STEP_S`` (2 ms,
  500 Hz); a longer ``dt`` is split into equal sub-steps.  q is renormalized after each step.
* Floor at ``z = ground_z_ned_m`` (0 by default; NED, so ``z <= ground`` is on or above
  the floor).  On the ground the vehicle is held level at rest (yaw kept) until the net
  vertical force lifts it.  Crossing the floor in flight: ``z`` clamped, vertical velocity
  removed; if the thrust cannot hold the weight the vehicle lands (velocity and rates
  zeroed, attitude levelled to the floor, ``on_ground``), else it slides on with
  its horizontal velocity and rates.

Plain floats and ``math`` only (no numpy): one 2 ms step costs tens of microseconds.
:func:`step` checks its inputs; the simulator's own tick, whose inputs it produced itself, calls the
same RK4 step through ``_step_fast`` / ``_specific_force_fast`` (no checks, the vehicle's constants
read once per model, the thrusts of the state a step ended in remembered for the next).
The rotation matrix is ``nrd.core.frames.rotmat_rows_from_quat``; the quaternion kinematics
``q (x) (0, omega)`` is expanded inline (tests/unit/test_sitl_physics.py checks it
against ``nrd.core.frames.quat_multiply``).  Run ``python -m
sitl_mock.physics`` for the per-step cost.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from nrd.core.frames import GRAVITY_MPS2, euler_from_quat, quat_from_euler, rotmat_rows_from_quat

from sitl_mock.vehicle import VehicleModel

__all__ = ["MAX_STEP_S", "PhysicsState", "initial_state", "step", "specific_force_frd", "rotor_wrench_frd", "rotor_thrusts_n"]

#: Longest RK4 step, s (500 Hz); ``step`` splits a longer dt into equal sub-steps.
MAX_STEP_S = 0.002

_G = GRAVITY_MPS2
_ZERO3 = (0.0, 0.0, 0.0)


class PhysicsState(NamedTuple):
    """Vehicle state; plain floats and tuples (hashable, cheap to copy).

    ``pos_ned_m``, ``vel_ned_mps``: world NED.  ``quat_wxyz``: body FRD -> NED, unit.
    ``omega_frd_radps``: body rates (p, q, r).  ``motor_u``: the 4 lagged normalized
    actuator states (0..1, PX4 rotor order).  ``on_ground``: resting on the floor.
    """

    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    omega_frd_radps: tuple[float, float, float]
    motor_u: tuple[float, float, float, float]
    on_ground: bool


def initial_state(
    model: VehicleModel,
    pos_ned_m: Sequence[float] = (0.0, 0.0, 0.0),
    yaw_rad: float = 0.0,
    *,
    motor_u: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
    ground_z_ned_m: float = 0.0,
) -> PhysicsState:
    """At rest, level, heading ``yaw_rad``, at ``pos_ned_m``.

    With ``z >= ground_z_ned_m`` (the default) the vehicle rests on the floor
    (``z = ground``, ``on_ground``); a ``z`` above the floor gives a vehicle at rest in
    the air (it falls unless ``motor_u`` holds it).  ``model`` is accepted for symmetry
    with :func:`step` (every vehicle starts the same way).
    """
    x, y, z = _floats(pos_ned_m, 3, "pos_ned_m")
    u = tuple(min(max(c, 0.0), 1.0) for c in _floats(motor_u, 4, "motor_u"))
    yaw = float(yaw_rad)
    if not math.isfinite(yaw):
        raise ValueError(f"yaw_rad must be finite, got {yaw_rad!r}")
    on_ground = z >= ground_z_ned_m
    q = (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))
    return PhysicsState((x, y, min(z, ground_z_ned_m)), (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0), u, on_ground)


def rotor_wrench_frd(motor_u: Sequence[float], model: VehicleModel) -> tuple[float, tuple[float, float, float]]:
    """(collective thrust N along -z, rotor torque N m in FRD) for actuator states ``motor_u``."""
    thrust, tx, ty, tz = _wrench(model, rotor_thrusts_n(model, _floats(motor_u, 4, "motor_u")))
    return thrust, (tx, ty, tz)


def specific_force_frd(
    state: PhysicsState,
    motor_cmd: Sequence[float],
    wind_ned_mps: Sequence[float],
    model: VehicleModel,
) -> tuple[float, float, float]:
    """What an ideal accelerometer reads in body FRD, m/s^2: ``(F_rotor + F_drag + F_ground) / m``.

    Uses the state's actuator levels (``motor_cmd`` only acts through the lag and is
    accepted for the interface).  Hovering: (0, 0, -g).  Resting on the floor the
    ground carries what the rotors do not: the reading is ``R^T (0, 0, -g)``.  Free
    fall without drag: 0.
    """
    del motor_cmd  # the force depends on the lagged state, not on the new command
    return _specific_force_fast(state, _floats(wind_ned_mps, 3, "wind_ned_mps"), model)


def step(
    state: PhysicsState,
    motor_cmd: Sequence[float],
    wind_ned_mps: Sequence[float],
    dt_s: float,
    model: VehicleModel,
    *,
    ground_z_ned_m: float = 0.0,
    ext_force_ned_n: Sequence[float] | None = None,
) -> PhysicsState:
    """State after ``dt_s`` seconds with ``motor_cmd`` (4 values, clamped to 0..1) held.

    ``ext_force_ned_n``: an external force on the body (N, world NED, held over the step; a scenario's
    ``push``), added to ``m v'``; ignored while the vehicle rests on the floor (the floor holds it).

    Pure: the same inputs give the same output.  ``dt_s`` longer than ``MAX_STEP_S`` is
    split into equal RK4 sub-steps.  ValueError for a non-positive or non-finite
    ``dt_s``, NaN commands or a command/wind of the wrong length.
    """
    h = float(dt_s)
    if not (h > 0.0 and math.isfinite(h)):
        raise ValueError(f"dt_s must be a positive finite number of seconds, got {dt_s!r}")
    cmd = tuple(_clamp01(c) for c in _floats(motor_cmd, 4, "motor_cmd"))
    wind = _floats(wind_ned_mps, 3, "wind_ned_mps")
    ext = _ZERO3 if ext_force_ned_n is None else _floats(ext_force_ned_n, 3, "ext_force_ned_n")
    for u in state.motor_u:
        if u - u != 0.0:
            model.thrust.force_from_throttle(u)  # the thrust model's ValueError for a non-finite actuator state
    n = 1 if h <= MAX_STEP_S else math.ceil(h / MAX_STEP_S - 1e-9)
    h /= n
    for _ in range(n):
        state = _step_once(state, cmd, wind, h, model, ground_z_ned_m, ext)
    return state


# --- internals -------------------------------------------------------------------------------


def _floats(values: Sequence[float], n: int, what: str) -> tuple[float, ...]:
    try:
        t = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected {n} numbers, got {values!r}") from None
    if len(t) != n:
        raise ValueError(f"{what}: expected {n} numbers, got {len(t)}: {values!r}")
    for v in t:
        if v != v or v in (math.inf, -math.inf):
            raise ValueError(f"{what}: expected finite numbers, got {values!r}")
    return t


def _clamp01(c: float) -> float:
    return 0.0 if c < 0.0 else (1.0 if c > 1.0 else c)


class _Kernel:
    """A vehicle's constants, read once instead of on every step.

    ``q_i = s_i / 4`` (rotor i's share of the collective force, times its efficiency); ``rigid``: the
    constants of :func:`_deriv` (drag coefficients negated, inertia, its differences, damping, 1/m);
    for the sub-step ``h`` last asked for, ``e_up/e_dn = exp(-h / (2 tau))`` (the exact lag over half a step).
    """

    __slots__ = ("model", "force", "q", "m_inv", "rigid", "h", "e_up", "e_dn")

    def __init__(self, model: VehicleModel):
        self.model = model
        self.force = model.thrust._force_function()
        s = model.rotor_thrust_scale
        self.q = (0.25 * s[0], 0.25 * s[1], 0.25 * s[2], 0.25 * s[3])
        self.m_inv = 1.0 / model.mass_kg
        ixx, iyy, izz = model.inertia_kgm2
        c1x, c1y, c1z = model.drag_linear_n_per_mps
        c2x, c2y, c2z = model.drag_quadratic_n_per_mps2
        self.rigid = (-c1x, -c1y, -c1z, -c2x, -c2y, -c2z, self.m_inv, ixx, iyy, izz, izz - iyy, ixx - izz, iyy - ixx,
                      model.angular_drag_nm_per_radps)  # fmt: skip
        self.h = None

    def lag(self, h: float) -> tuple[float, float]:
        """(e_up, e_dn) for sub-step ``h``."""
        if h != self.h:
            up, down = self.model.motor_tau_up_s, self.model.motor_tau_down_s
            self.e_up = math.exp(-0.5 * h / up)
            self.e_dn = self.e_up if down == up else math.exp(-0.5 * h / down)
            self.h = h
        return self.e_up, self.e_dn


_KERNEL: list = [None]  # the last vehicle's kernel: sitl_mock steps one vehicle


def _kernel(model: VehicleModel) -> _Kernel:
    k = _KERNEL[0]
    if k is None or k.model is not model:
        k = _KERNEL[0] = _Kernel(model)
    return k


def _thrusts(k: _Kernel, u) -> tuple[tuple, tuple]:
    """(``f_i = s_i F(u_i) / 4``, their :func:`_wrench`) for a finite actuator state ``u``."""
    force = k.force
    q0, q1, q2, q3 = k.q
    u0, u1, u2, u3 = u
    f = (q0 * force(u0), q1 * force(u1), q2 * force(u2), q3 * force(u3))
    return f, _wrench(k.model, f)


_LAST_THRUSTS: list = [None, None, None, None]  # (model, u, thrusts, wrench) of the last actuator state evaluated


def rotor_thrusts_n(model: VehicleModel, u: Sequence[float]) -> tuple[float, float, float, float]:
    """Per-rotor thrust ``s_i F(u_i) / 4`` from the collective thrust model and the rotor efficiency s_i.

    A one-entry memo (same model object, equal actuator state) saves re-evaluating the
    thrust curve for the state a step ended in; it changes no result.
    """
    memo = _LAST_THRUSTS
    if memo[0] is model and (memo[1] is u or memo[1] == u):
        return memo[2]
    force = model.thrust.force_from_throttle
    s = model.rotor_thrust_scale
    f = (0.25 * s[0] * force(u[0]), 0.25 * s[1] * force(u[1]), 0.25 * s[2] * force(u[2]), 0.25 * s[3] * force(u[3]))
    memo[0], memo[1], memo[2], memo[3] = model, tuple(u), f, None
    return f


def _thrusts_and_wrench(k: _Kernel, u) -> tuple[tuple, tuple]:
    """(rotor thrusts, wrench) of actuator state ``u``, through the one-entry memo."""
    memo = _LAST_THRUSTS
    if memo[0] is k.model and (memo[1] is u or memo[1] == u):
        if memo[3] is None:
            memo[3] = _wrench(k.model, memo[2])
        return memo[2], memo[3]
    f, w = _thrusts(k, u)
    memo[0], memo[1], memo[2], memo[3] = k.model, u, f, w
    return f, w


def _wrench(model: VehicleModel, f: Sequence[float]) -> tuple[float, float, float, float]:
    """(thrust, tau_x, tau_y, tau_z): ``sum f``, ``-sum py f``, ``sum px f``, ``sum km f``."""
    px, py, km = model.rotor_px_m, model.rotor_py_m, model.rotor_km
    f0, f1, f2, f3 = f
    return (
        f0 + f1 + f2 + f3,
        -(py[0] * f0 + py[1] * f1 + py[2] * f2 + py[3] * f3),
        px[0] * f0 + px[1] * f1 + px[2] * f2 + px[3] * f3,
        km[0] * f0 + km[1] * f1 + km[2] * f2 + km[3] * f3,
    )


def _drag_body(model, r00, r01, r02, r10, r11, r12, r20, r21, r22, an, ae, ad):
    """Body-axis drag force for air-relative NED velocity (an, ae, ad)."""
    c1x, c1y, c1z = model.drag_linear_n_per_mps
    c2x, c2y, c2z = model.drag_quadratic_n_per_mps2
    bx = r00 * an + r10 * ae + r20 * ad
    by = r01 * an + r11 * ae + r21 * ad
    bz = r02 * an + r12 * ae + r22 * ad
    return (-(c1x + c2x * abs(bx)) * bx, -(c1y + c2y * abs(by)) * by, -(c1z + c2z * abs(bz)) * bz)


def _lifts_off(state: PhysicsState, thrust: float, wn: float, we: float, wd: float, model: VehicleModel) -> bool:
    """On the floor: does the net vertical force (thrust, weight, drag at rest) point up?"""
    r = rotmat_rows_from_quat(*state.quat_wxyz)
    fx, fy, fz = _drag_body(model, *r, -wn, -we, -wd)
    down = model.mass_kg * _G + r[6] * fx + r[7] * fy + r[8] * (fz - thrust)
    return down < 0.0


def _level(quat_wxyz) -> tuple[float, float, float, float]:
    """Same heading, roll = pitch = 0 (the floor's attitude)."""
    _, _, yaw = euler_from_quat(quat_wxyz)
    return tuple(float(c) for c in quat_from_euler(0.0, 0.0, yaw))  # type: ignore[return-value]


def _lag(cmd, u0, e_up: float, e_dn: float) -> tuple[tuple, tuple]:
    """Exact motor lag, command held: ``u(t) = c + (u0 - c) e^{-t/tau}`` at h/2 and h (tau by the sign of c - u0)."""
    c0, c1, c2, c3 = cmd
    v0, v1, v2, v3 = u0
    e0 = e_up if c0 > v0 else e_dn
    e1 = e_up if c1 > v1 else e_dn
    e2 = e_up if c2 > v2 else e_dn
    e3 = e_up if c3 > v3 else e_dn
    d0, d1, d2, d3 = (v0 - c0) * e0, (v1 - c1) * e1, (v2 - c2) * e2, (v3 - c3) * e3
    return (c0 + d0, c1 + d1, c2 + d2, c3 + d3), (c0 + d0 * e0, c1 + d1 * e1, c2 + d2 * e2, c3 + d3 * e3)


def _deriv(vx, vy, vz, qw, qx, qy, qz, p, q, r, wr, rigid, air):
    """(v', q', omega') of the module docstring's equations (p' = v is the caller's).

    ``wr``: (thrust, tau); ``rigid``: :attr:`_Kernel.rigid`; ``air``: (wind NED, F_ext / m).
    ``R(q)`` is formed with the doubled components (``2 qx qy = qx (2 qy)``: the same floats).
    """
    thrust, tx, ty, tz = wr
    n1x, n1y, n1z, n2x, n2y, n2z, m_inv, ixx, iyy, izz, jx, jy, jz, kw = rigid
    wn, we, wd, ex, ey, ez = air
    x2, y2, z2 = qx + qx, qy + qy, qz + qz
    xx, yy, zz = qx * x2, qy * y2, qz * z2
    xy, xz, yz = qx * y2, qx * z2, qy * z2
    wx_, wy_, wz_ = qw * x2, qw * y2, qw * z2
    r00, r01, r02 = 1.0 - (yy + zz), xy - wz_, xz + wy_
    r10, r11, r12 = xy + wz_, 1.0 - (xx + zz), yz - wx_
    r20, r21, r22 = xz - wy_, yz + wx_, 1.0 - (xx + yy)
    an, ae, ad = vx - wn, vy - we, vz - wd
    bx = r00 * an + r10 * ae + r20 * ad
    by = r01 * an + r11 * ae + r21 * ad
    bz = r02 * an + r12 * ae + r22 * ad
    fx = (n1x + n2x * (bx if bx >= 0.0 else -bx)) * bx  # -(c1 + c2 |b|) b
    fy = (n1y + n2y * (by if by >= 0.0 else -by)) * by
    fz = (n1z + n2z * (bz if bz >= 0.0 else -bz)) * bz - thrust
    return (
        (r00 * fx + r01 * fy + r02 * fz) * m_inv + ex,
        (r10 * fx + r11 * fy + r12 * fz) * m_inv + ey,
        (r20 * fx + r21 * fy + r22 * fz) * m_inv + _G + ez,
        # q' = 1/2 q (x) (0, p, q, r)
        0.5 * (-qx * p - qy * q - qz * r),
        0.5 * (qw * p + qy * r - qz * q),
        0.5 * (qw * q - qx * r + qz * p),
        0.5 * (qw * r + qx * q - qy * p),
        # Euler's equations with angular damping
        (tx - jx * q * r - kw * p) / ixx,
        (ty - jy * r * p - kw * q) / iyy,
        (tz - jz * p * q - kw * r) / izz,
    )


def _step_once(s: PhysicsState, cmd, wind, h: float, model: VehicleModel, ground_z: float,
               ext=_ZERO3) -> PhysicsState:
    """One RK4 step of (p, v, q, omega) with the exact motor lag (module docstring); inputs already checked."""
    k = _kernel(model)
    u_half, u_new = _lag(cmd, s.motor_u, *((k.e_up, k.e_dn) if k.h == h else k.lag(h)))
    wr_a = _thrusts_and_wrench(k, s.motor_u)[1]
    wr_b = _thrusts(k, u_half)[1]
    f_c, wr_c = _thrusts(k, u_new)
    memo = _LAST_THRUSTS
    memo[0], memo[1], memo[2], memo[3] = model, u_new, f_c, wr_c  # the next step starts here
    wn, we, wd = wind

    if s.on_ground:
        resting = s._replace(motor_u=u_new)
        if not _lifts_off(resting, wr_c[0], wn, we, wd, model):
            return resting

    px_, py_, pz_ = s.pos_ned_m
    vx, vy, vz = s.vel_ned_mps
    qw, qx, qy, qz = s.quat_wxyz
    p, q, r = s.omega_frd_radps
    m_inv, rigid = k.m_inv, k.rigid
    air = (wn, we, wd, ext[0] * m_inv, ext[1] * m_inv, ext[2] * m_inv)

    h2 = 0.5 * h
    a0, a1, a2, a3, a4, a5, a6, a7, a8, a9 = _deriv(vx, vy, vz, qw, qx, qy, qz, p, q, r, wr_a, rigid, air)
    v1x, v1y, v1z = vx + h2 * a0, vy + h2 * a1, vz + h2 * a2
    b0, b1, b2, b3, b4, b5, b6, b7, b8, b9 = _deriv(
        v1x, v1y, v1z, qw + h2 * a3, qx + h2 * a4, qy + h2 * a5, qz + h2 * a6, p + h2 * a7, q + h2 * a8,
        r + h2 * a9, wr_b, rigid, air)  # fmt: skip
    v2x, v2y, v2z = vx + h2 * b0, vy + h2 * b1, vz + h2 * b2
    c0, c1, c2, c3, c4, c5, c6, c7, c8, c9 = _deriv(
        v2x, v2y, v2z, qw + h2 * b3, qx + h2 * b4, qy + h2 * b5, qz + h2 * b6, p + h2 * b7, q + h2 * b8,
        r + h2 * b9, wr_b, rigid, air)  # fmt: skip
    v3x, v3y, v3z = vx + h * c0, vy + h * c1, vz + h * c2
    d0, d1, d2, d3, d4, d5, d6, d7, d8, d9 = _deriv(
        v3x, v3y, v3z, qw + h * c3, qx + h * c4, qy + h * c5, qz + h * c6, p + h * c7, q + h * c8,
        r + h * c9, wr_c, rigid, air)  # fmt: skip
    h6 = h / 6.0
    # position: p' = v, with the velocity at each stage
    px_ += h6 * (vx + 2.0 * v1x + 2.0 * v2x + v3x)
    py_ += h6 * (vy + 2.0 * v1y + 2.0 * v2y + v3y)
    pz_ += h6 * (vz + 2.0 * v1z + 2.0 * v2z + v3z)
    vel = (vx + h6 * (a0 + 2.0 * b0 + 2.0 * c0 + d0), vy + h6 * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
           vz + h6 * (a2 + 2.0 * b2 + 2.0 * c2 + d2))  # fmt: skip
    nw, nx = qw + h6 * (a3 + 2.0 * b3 + 2.0 * c3 + d3), qx + h6 * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
    ny, nz = qy + h6 * (a5 + 2.0 * b5 + 2.0 * c5 + d5), qz + h6 * (a6 + 2.0 * b6 + 2.0 * c6 + d6)
    omega = (p + h6 * (a7 + 2.0 * b7 + 2.0 * c7 + d7), q + h6 * (a8 + 2.0 * b8 + 2.0 * c8 + d8),
             r + h6 * (a9 + 2.0 * b9 + 2.0 * c9 + d9))  # fmt: skip
    qn = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    quat = (nw / qn, nx / qn, ny / qn, nz / qn)

    if pz_ < ground_z:
        return PhysicsState((px_, py_, pz_), vel, quat, omega, u_new, False)
    # reached the floor: vertical velocity removed; land unless the thrust lifts it
    contact = PhysicsState((px_, py_, ground_z), (vel[0], vel[1], min(vel[2], 0.0)), quat, omega, u_new, True)
    if _lifts_off(contact, wr_c[0], wn, we, wd, model):
        return contact._replace(on_ground=False)
    return PhysicsState((px_, py_, ground_z), (0.0, 0.0, 0.0), _level(quat), (0.0, 0.0, 0.0), u_new, True)


# --- the simulator's unchecked path (inputs produced by sitl_mock itself) ---------------------------


def _step_fast(state: PhysicsState, motor_cmd, wind_ned_mps, dt_s: float, model: VehicleModel,
               ext_force_ned_n=None) -> PhysicsState:
    """:func:`step` for inputs sitl_mock made itself: a 4-tuple command, a 3-tuple wind and ``dt_s <= MAX_STEP_S``.
    A command outside [0, 1] (or NaN) takes the checked path (clamped, or its ValueError)."""
    c0, c1, c2, c3 = motor_cmd
    if not (0.0 <= c0 <= 1.0 and 0.0 <= c1 <= 1.0 and 0.0 <= c2 <= 1.0 and 0.0 <= c3 <= 1.0):
        return step(state, motor_cmd, wind_ned_mps, dt_s, model, ext_force_ned_n=ext_force_ned_n)
    ext = _ZERO3 if ext_force_ned_n is None else ext_force_ned_n
    if dt_s <= MAX_STEP_S:
        return _step_once(state, motor_cmd, wind_ned_mps, dt_s, model, 0.0, ext)
    n = math.ceil(dt_s / MAX_STEP_S - 1e-9)
    h = dt_s / n
    for _ in range(n):
        state = _step_once(state, motor_cmd, wind_ned_mps, h, model, 0.0, ext)
    return state


def _specific_force_fast(state: PhysicsState, wind_ned_mps, model: VehicleModel) -> tuple[float, float, float]:
    """:func:`specific_force_frd` without its checks (a 3-tuple wind of finite floats, the simulator's own):
    ``(F_drag(R^T (v - wind)) + (0, 0, -T)) / m`` in the air, ``R^T (0, 0, -g)`` resting on the floor."""
    k = _kernel(model)
    thrust = _thrusts_and_wrench(k, state.motor_u)[1][0]
    wn, we, wd = wind_ned_mps
    if state.on_ground and not _lifts_off(state, thrust, wn, we, wd, model):
        r = rotmat_rows_from_quat(*state.quat_wxyz)
        return (-_G * r[6], -_G * r[7], -_G * r[8])
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotmat_rows_from_quat(*state.quat_wxyz)
    vx, vy, vz = state.vel_ned_mps
    an, ae, ad = vx - wn, vy - we, vz - wd
    bx = r00 * an + r10 * ae + r20 * ad
    by = r01 * an + r11 * ae + r21 * ad
    bz = r02 * an + r12 * ae + r22 * ad
    n1x, n1y, n1z, n2x, n2y, n2z = k.rigid[:6]
    inv_m = k.m_inv
    return ((n1x + n2x * (bx if bx >= 0.0 else -bx)) * bx * inv_m, (n1y + n2y * (by if by >= 0.0 else -by)) * by * inv_m,
            ((n1z + n2z * (bz if bz >= 0.0 else -bz)) * bz - thrust) * inv_m)  # fmt: skip


def _rotor_thrusts_fast(model: VehicleModel, u) -> tuple[float, float, float, float]:
    """:func:`rotor_thrusts_n` of the simulator's own actuator state (usually the memo of the last step)."""
    return _thrusts_and_wrench(_kernel(model), u)[0]


def _benchmark(n: int = 20000) -> None:
    """Median wall time of one 2 ms step, per shipped vehicle (hover in the air, a light wind)."""
    import statistics
    import time

    from sitl_mock.vehicle import list_vehicles, load_vehicle

    for name in list_vehicles():
        model = load_vehicle(name)
        h = model.hover_throttle
        s = initial_state(model, (0.0, 0.0, -10.0), motor_u=(h, h, h, h))
        cmd = (h + 0.01, h - 0.01, h + 0.005, h - 0.005)
        wind = (1.0, -0.5, 0.1)
        samples = []
        for _ in range(n // 100):
            t0 = time.perf_counter()
            for _ in range(100):
                s = step(s, cmd, wind, 0.002, model)
            samples.append((time.perf_counter() - t0) / 100)
        print(f"{name:14s} median {statistics.median(samples) * 1e6:6.1f} us per 2 ms step ({n} steps)")


if __name__ == "__main__":
    _benchmark()
