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
    wn, we, wd = _floats(wind_ned_mps, 3, "wind_ned_mps")
    qw, qx, qy, qz = state.quat_wxyz
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotmat_rows_from_quat(qw, qx, qy, qz)
    thrust, *_ = _wrench(model, rotor_thrusts_n(model, state.motor_u))
    inv_m = 1.0 / model.mass_kg
    if state.on_ground and not _lifts_off(state, thrust, wn, we, wd, model):
        return (-_G * r20, -_G * r21, -_G * r22)
    vx, vy, vz = state.vel_ned_mps
    fx, fy, fz = _drag_body(model, r00, r01, r02, r10, r11, r12, r20, r21, r22, vx - wn, vy - we, vz - wd)
    return (fx * inv_m, fy * inv_m, (fz - thrust) * inv_m)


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


_LAST_THRUSTS: list = [None, None, None]  # (model, u, thrusts): the end-of-step thrusts are the next step's start


def rotor_thrusts_n(model: VehicleModel, u: Sequence[float]) -> tuple[float, float, float, float]:
    """Per-rotor thrust ``s_i F(u_i) / 4`` from the collective thrust model and the rotor efficiency s_i.

    A one-entry memo (same model object, equal actuator state) saves re-evaluating the
    thrust curve for the state a step ended in; it changes no result.
    """
    memo = _LAST_THRUSTS
    if memo[0] is model and memo[1] == u:
        return memo[2]
    force = model.thrust.force_from_throttle
    s = model.rotor_thrust_scale
    f = (0.25 * s[0] * force(u[0]), 0.25 * s[1] * force(u[1]), 0.25 * s[2] * force(u[2]), 0.25 * s[3] * force(u[3]))
    memo[0], memo[1], memo[2] = model, tuple(u), f
    return f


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


def _step_once(s: PhysicsState, cmd, wind, h: float, model: VehicleModel, ground_z: float,
               ext=_ZERO3) -> PhysicsState:
    # exact motor lag over the step (command held)
    up, down = model.motor_tau_up_s, model.motor_tau_down_s
    u0 = s.motor_u
    e_up = math.exp(-0.5 * h / up)
    e_dn = e_up if down == up else math.exp(-0.5 * h / down)
    u_half = []
    u_end = []
    for c, u in zip(cmd, u0):
        e = e_up if c > u else e_dn
        d = (u - c) * e
        u_half.append(c + d)
        u_end.append(c + d * e)
    f_a, f_b, f_c = rotor_thrusts_n(model, u0), rotor_thrusts_n(model, u_half), rotor_thrusts_n(model, u_end)
    wr_a, wr_b, wr_c = _wrench(model, f_a), _wrench(model, f_b), _wrench(model, f_c)
    u_new = tuple(u_end)
    wn, we, wd = wind

    if s.on_ground:
        resting = s._replace(motor_u=u_new)
        if not _lifts_off(resting, wr_c[0], wn, we, wd, model):
            return resting

    px_, py_, pz_ = s.pos_ned_m
    vx, vy, vz = s.vel_ned_mps
    qw, qx, qy, qz = s.quat_wxyz
    p, q, r = s.omega_frd_radps

    m_inv = 1.0 / model.mass_kg
    ex, ey, ez = ext[0] * m_inv, ext[1] * m_inv, ext[2] * m_inv
    ixx, iyy, izz = model.inertia_kgm2
    kw = model.angular_drag_nm_per_radps
    c1x, c1y, c1z = model.drag_linear_n_per_mps
    c2x, c2y, c2z = model.drag_quadratic_n_per_mps2
    jx, jy, jz = (izz - iyy), (ixx - izz), (iyy - ixx)

    def deriv(vx, vy, vz, qw, qx, qy, qz, p, q, r, wr):
        thrust, tx, ty, tz = wr
        # R(q), body -> world (scalar nrd.core.frames.rotmat_from_quat)
        yy, zz, xx = qy * qy, qz * qz, qx * qx
        xy, xz, yz = qx * qy, qx * qz, qy * qz
        wx_, wy_, wz_ = qw * qx, qw * qy, qw * qz
        r00, r01, r02 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz_), 2.0 * (xz + wy_)
        r10, r11, r12 = 2.0 * (xy + wz_), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx_)
        r20, r21, r22 = 2.0 * (xz - wy_), 2.0 * (yz + wx_), 1.0 - 2.0 * (xx + yy)
        an, ae, ad = vx - wn, vy - we, vz - wd
        bx = r00 * an + r10 * ae + r20 * ad
        by = r01 * an + r11 * ae + r21 * ad
        bz = r02 * an + r12 * ae + r22 * ad
        fx = -(c1x + c2x * abs(bx)) * bx
        fy = -(c1y + c2y * abs(by)) * by
        fz = -(c1z + c2z * abs(bz)) * bz - thrust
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

    h2 = 0.5 * h
    k1 = deriv(vx, vy, vz, qw, qx, qy, qz, p, q, r, wr_a)
    v1 = (vx + h2 * k1[0], vy + h2 * k1[1], vz + h2 * k1[2])
    k2 = deriv(*v1, qw + h2 * k1[3], qx + h2 * k1[4], qy + h2 * k1[5], qz + h2 * k1[6],
               p + h2 * k1[7], q + h2 * k1[8], r + h2 * k1[9], wr_b)  # fmt: skip
    v2 = (vx + h2 * k2[0], vy + h2 * k2[1], vz + h2 * k2[2])
    k3 = deriv(*v2, qw + h2 * k2[3], qx + h2 * k2[4], qy + h2 * k2[5], qz + h2 * k2[6],
               p + h2 * k2[7], q + h2 * k2[8], r + h2 * k2[9], wr_b)  # fmt: skip
    v3 = (vx + h * k3[0], vy + h * k3[1], vz + h * k3[2])
    k4 = deriv(*v3, qw + h * k3[3], qx + h * k3[4], qy + h * k3[5], qz + h * k3[6],
               p + h * k3[7], q + h * k3[8], r + h * k3[9], wr_c)  # fmt: skip
    h6 = h / 6.0
    # position: p' = v, with the velocity at each stage
    px_ += h6 * (vx + 2.0 * v1[0] + 2.0 * v2[0] + v3[0])
    py_ += h6 * (vy + 2.0 * v1[1] + 2.0 * v2[1] + v3[1])
    pz_ += h6 * (vz + 2.0 * v1[2] + 2.0 * v2[2] + v3[2])
    n = [a + h6 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in
         zip((vx, vy, vz, qw, qx, qy, qz, p, q, r), k1, k2, k3, k4)]  # fmt: skip
    qn = math.sqrt(n[3] * n[3] + n[4] * n[4] + n[5] * n[5] + n[6] * n[6])
    quat = (n[3] / qn, n[4] / qn, n[5] / qn, n[6] / qn)
    vel = (n[0], n[1], n[2])
    omega = (n[7], n[8], n[9])

    if pz_ < ground_z:
        return PhysicsState((px_, py_, pz_), vel, quat, omega, u_new, False)
    # reached the floor: vertical velocity removed; land unless the thrust lifts it
    contact = PhysicsState((px_, py_, ground_z), (vel[0], vel[1], min(vel[2], 0.0)), quat, omega, u_new, True)
    if _lifts_off(contact, wr_c[0], wn, we, wd, model):
        return contact._replace(on_ground=False)
    return PhysicsState((px_, py_, ground_z), (0.0, 0.0, 0.0), _level(quat), (0.0, 0.0, 0.0), u_new, True)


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
