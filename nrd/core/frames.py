"""Frames, signs and attitude representations: the only module in nrd that flips a sign.

Conventions (used everywhere else in nrd and sitl_mock):

* World frame **NED** (x North, y East, z Down), as PX4's LOCAL_NED.  Body frame
  **FRD** (x Forward, y Right, z Down), as PX4's body frame.
* Quaternions are ``(w, x, y, z)``, Hamilton product, unit norm, and rotate body
  vectors into the world: ``v_world = R(q) v_body`` (MAVLink ATTITUDE_QUATERNION,
  ODOMETRY.q and SET_ATTITUDE_TARGET.q use this order and meaning).
* Euler angles are intrinsic **Z-Y-X** (yaw psi, then pitch theta, then roll phi):
  ``R = Rz(psi) Ry(theta) Rx(phi)``, the aerospace sequence used by PX4's
  ``matrix::Eulerf``.
* Other frames enter and leave only through the converters below:
  ENU/FLU (ROS REP-103), OptiTrack Motive Y-up (x forward, y up, z right) and
  Z-up (x forward, y left, z up).

Every converter between world frames is a proper rotation (det +1); between
NED and ENU it is the axis swap ``(x, y, z) -> (y, x, -z)``, which is its own
inverse.  A quaternion ``q_a`` expressed in frame ``a`` becomes ``q_b`` in frame
``b`` by ``q_b = q_ba * q_a * q_body``, where ``q_ba`` rotates ``a`` into ``b``
and ``q_body`` re-expresses the body axes (FLU -> FRD is a rotation of pi
about x).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "GRAVITY_MPS2",
    "quat_from_rotmat_rows",
    "ned_from_enu",
    "enu_from_ned",
    "yaw_ned_from_enu",
    "frd_from_flu",
    "flu_from_frd",
    "ned_from_optitrack_yup",
    "ned_from_optitrack_zup",
    "quat_ned_frd_from_enu_flu",
    "quat_enu_flu_from_ned_frd",
    "quat_ned_frd_from_optitrack_yup",
    "quat_ned_frd_from_optitrack_zup",
    "MOCAP_UP_AXES",
    "ned_from_mocap",
    "mocap_from_ned",
    "quat_ned_frd_from_mocap",
    "quat_mocap_from_ned_frd",
    "quat_from_rotmat_colmajor",
    "quat_multiply",
    "quat_multiply_tuple",
    "rotmat_rows_from_quat",
    "quat_conjugate",
    "quat_normalize",
    "quat_rotate",
    "quat_from_rotmat",
    "rotmat_from_quat",
    "rotmat_from_euler",
    "euler_from_rotmat",
    "quat_from_euler",
    "euler_from_quat",
    "euler_rates_from_body_rates_matrix",
    "body_z_ned_from_euler",
    "wrap_pi",
]

#: Standard gravity, m/s^2 (ISO 80000-3).  NED: gravity is +GRAVITY_MPS2 along z.
GRAVITY_MPS2 = 9.80665

# --- world-frame vector conversions -----------------------------------------------

#: NED <- ENU axis permutation (also ENU <- NED: it is an involution).
R_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: FRD <- FLU (also FLU <- FRD): rotation of pi about body x.
R_FRD_FLU = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
#: NED <- OptiTrack Motive Y-up (x forward, y up, z right): x_n = x, y_n = z, z_n = -y.
R_NED_OPTI_YUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
#: NED <- OptiTrack Z-up (x forward, y left, z up): x_n = x, y_n = -y, z_n = -z.
R_NED_OPTI_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def _vec3(v, name: str) -> np.ndarray:
    """``v`` as a float array of shape (..., 3), or ValueError naming the argument."""
    a = np.asarray(v, dtype=float)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"{name}: expected a 3-vector (or an array of them, shape (..., 3)), got shape {a.shape}")
    return a


def ned_from_enu(v_enu) -> np.ndarray:
    """ENU vector (East, North, Up) -> NED vector: ``(y, x, -z)``."""
    v = _vec3(v_enu, "v_enu")
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_from_ned(v_ned) -> np.ndarray:
    """NED vector -> ENU vector: ``(y, x, -z)`` (the same swap)."""
    v = _vec3(v_ned, "v_ned")
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def yaw_ned_from_enu(yaw_enu_rad):
    """Heading about ENU up (0 = East, counter-clockwise) -> about NED down (0 = North, clockwise).

    ``yaw_ned = pi/2 - yaw_enu``; affine, so an unwrapped multi-turn yaw stays
    unwrapped.  Works on scalars and arrays.  (Body FLU -> FRD does not change
    the heading: the forward axis is shared.)
    """
    return 0.5 * math.pi - np.asarray(yaw_enu_rad, dtype=float) if np.ndim(yaw_enu_rad) else 0.5 * math.pi - float(yaw_enu_rad)


def frd_from_flu(v_flu) -> np.ndarray:
    """FLU body vector (Forward, Left, Up) -> FRD body vector: ``(x, -y, -z)``."""
    v = _vec3(v_flu, "v_flu")
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def flu_from_frd(v_frd) -> np.ndarray:
    """FRD body vector -> FLU body vector: ``(x, -y, -z)`` (the same flip)."""
    v = _vec3(v_frd, "v_frd")
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


def ned_from_optitrack_yup(v_opti) -> np.ndarray:
    """OptiTrack Motive Y-up (x fwd, y up, z right) -> NED: ``(x, z, -y)``.

    Source: PX4 docs, "Using Vision or Motion Capture Systems"; Motive streams
    Y-up by default.
    """
    v = _vec3(v_opti, "v_opti")
    return np.stack([v[..., 0], v[..., 2], -v[..., 1]], axis=-1)


def ned_from_optitrack_zup(v_opti) -> np.ndarray:
    """OptiTrack Motive Z-up (x fwd, y left, z up) -> NED: ``(x, -y, -z)``."""
    v = _vec3(v_opti, "v_opti")
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


# --- quaternions ------------------------------------------------------------------


def quat_multiply_tuple(a, b) -> tuple[float, float, float, float]:
    """Hamilton product ``a * b`` of quaternions (w, x, y, z), as plain floats (hot paths)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions (w, x, y, z)."""
    return np.array(quat_multiply_tuple(a, b))


def quat_conjugate(q) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    w, x, y, z = q
    return np.array([w, -x, -y, -z], dtype=float)


def quat_normalize(q) -> np.ndarray:
    """Unit quaternion with non-negative w (q and -q are the same rotation).

    Raises ValueError for a zero or non-finite quaternion (it names no rotation)
    and for anything but 4 components.
    """
    q = np.asarray(q, dtype=float)
    if q.shape != (4,):
        raise ValueError(f"a quaternion has 4 components (w, x, y, z), got shape {q.shape}: {q.tolist()}")
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"quaternion {q.tolist()} has no direction (norm {n}); expected (w, x, y, z) of unit norm")
    q = q / n
    return -q if q[0] < 0.0 else q


def quat_rotate(q, v) -> np.ndarray:
    """Rotate vector ``v`` by unit quaternion ``q``: ``R(q) v``."""
    return rotmat_from_quat(q) @ np.asarray(v, dtype=float)


def rotmat_rows_from_quat(w: float, x: float, y: float, z: float) -> tuple[float, ...]:
    """R(q) of a unit quaternion as a row-major 9-tuple of floats (body -> world; hot paths)."""
    return (
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
        2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
        2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y),
    )  # fmt: skip


def rotmat_from_quat(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z); body -> world."""
    w, x, y, z = (float(c) for c in q)
    return np.array(rotmat_rows_from_quat(w, x, y, z)).reshape(3, 3)


def quat_from_rotmat(R) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method, stable for any R)."""
    R = np.asarray(R, dtype=float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    return quat_normalize(q)


def quat_from_rotmat_rows(r00, r01, r02, r10, r11, r12, r20, r21, r22) -> tuple[float, float, float, float]:
    """:func:`quat_from_rotmat` (Shepperd's method, then normalized, w >= 0) of R given row by row as plain
    floats: a tuple, no array (hot paths: sitl_mock's PX4 position control)."""
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (n - n == 0.0 and n >= 1e-12):
        raise ValueError(f"quaternion {[w, x, y, z]} has no direction (norm {n}); expected (w, x, y, z) of unit norm")
    w, x, y, z = w / n, x / n, y / n, z / n
    return (-w, -x, -y, -z) if w < 0.0 else (w, x, y, z)


# --- Euler angles (Z-Y-X) -----------------------------------------------------------


def rotmat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)``: body FRD -> world NED."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def euler_from_rotmat(R) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad of ``R = Rz Ry Rx``; pitch in [-pi/2, pi/2].

    At gimbal lock (|pitch| = pi/2) roll is set to 0 and yaw absorbs the rest.  Lock is decided on
    cos(pitch) = hypot(R21, R22) < 1e-9 (below it roll and yaw are not separable in float64), and pitch is
    atan2(sin, cos): a test on |sin(pitch)| near 1 (1e-12 of it is 1.4e-6 rad of pitch) lost the sign of
    cos(pitch) within 1.4e-6 rad of the lock and turned the rotation by up to 2.8e-6 rad.
    """
    R = np.asarray(R, dtype=float)
    sp = -R[2, 0]
    cp = math.hypot(R[2, 1], R[2, 2])
    pitch = math.atan2(sp, cp)
    if cp < 1e-9:
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    else:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of the Z-Y-X Euler angles (w >= 0)."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    q = np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )
    return -q if q[0] < 0.0 else q


def euler_from_quat(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad of a unit quaternion (w, x, y, z): :func:`euler_from_rotmat` of ``R(q)``
    on plain floats (no array; the same numbers)."""
    w, x, y, z = q
    r00, r01, _, r10, r11, _, r20, r21, r22 = rotmat_rows_from_quat(float(w), float(x), float(y), float(z))
    cp = math.hypot(r21, r22)
    pitch = math.atan2(-r20, cp)
    if cp < 1e-9:
        return 0.0, pitch, math.atan2(-r01, r11)
    return math.atan2(r21, r22), pitch, math.atan2(r10, r00)


def euler_rates_from_body_rates_matrix(roll_rad: float, pitch_rad: float) -> np.ndarray:
    """W(roll, pitch) with ``(roll', pitch', yaw')^T = W (p, q, r)^T`` for Z-Y-X Euler angles.

    W = [[1, sin(phi) tan(theta), cos(phi) tan(theta)],
         [0, cos(phi),            -sin(phi)],
         [0, sin(phi)/cos(theta), cos(phi)/cos(theta)]]
    (singular at pitch = +-pi/2).
    """
    sr, cr = math.sin(roll_rad), math.cos(roll_rad)
    cp = math.cos(pitch_rad)
    tp = math.tan(pitch_rad)
    return np.array([[1.0, sr * tp, cr * tp], [0.0, cr, -sr], [0.0, sr / cp, cr / cp]])


def body_z_ned_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Third column of R: the body z (down) axis expressed in NED.

    Collective thrust F > 0 acts along -body z, so its world force is ``-F * body_z``.
    """
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr])


def wrap_pi(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """Angle (float or array) wrapped into [-pi, pi): ``(a + pi) mod 2 pi - pi``.

    The float modulo of a tiny negative ``a + pi`` rounds up to 2 pi, giving +pi:
    that case is mapped to -pi.  ValueError for NaN or infinite angles.
    """
    if isinstance(angle_rad, float) or np.ndim(angle_rad) == 0:  # the float test first: the controller's hot path
        a = float(angle_rad)
        if not math.isfinite(a):
            raise ValueError(f"wrap_pi: angle must be finite, got {a!r}")
        w = (a + math.pi) % (2.0 * math.pi) - math.pi
        return -math.pi if w >= math.pi else w
    a = np.asarray(angle_rad, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError("wrap_pi: angles must be finite, got NaN or inf")
    w = (a + math.pi) % (2.0 * math.pi) - math.pi
    return np.where(w >= math.pi, -math.pi, w)


# --- attitude in other frames -------------------------------------------------------

def quat_ned_frd_from_enu_flu(q_enu_flu) -> np.ndarray:
    """Attitude of an FLU body in ENU (ROS) -> attitude of the FRD body in NED (PX4).

    ``R_ned_frd = R_NED_ENU R_enu_flu R_FLU_FRD``; both outer factors are proper
    rotations (pi about (1,1,0)/sqrt2 and pi about x) and their own inverses.
    """
    R = R_NED_ENU @ rotmat_from_quat(quat_normalize(q_enu_flu)) @ R_FRD_FLU
    return quat_from_rotmat(R)


def quat_enu_flu_from_ned_frd(q_ned_frd) -> np.ndarray:
    """Inverse of :func:`quat_ned_frd_from_enu_flu`."""
    R = R_NED_ENU @ rotmat_from_quat(quat_normalize(q_ned_frd)) @ R_FRD_FLU
    return quat_from_rotmat(R)


def quat_ned_frd_from_optitrack_yup(q_opti) -> np.ndarray:
    """Rigid-body attitude from Motive Y-up -> NED/FRD.

    The rigid body's local axes are Motive's axes at creation (x fwd, y up, z right),
    so both world and body are re-expressed by the same proper rotation M:
    ``R_ned_frd = M R_opti M^T``; for quaternions the vector part is rotated by M:
    ``(w, x, y, z) -> (w, x, z, -y)``.
    """
    w, x, y, z = quat_normalize(q_opti)
    return quat_normalize([w, x, z, -y])


def quat_ned_frd_from_optitrack_zup(q_opti) -> np.ndarray:
    """Rigid-body attitude from Motive Z-up (x fwd, y left, z up) -> NED/FRD: ``(w, x, -y, -z)``."""
    w, x, y, z = quat_normalize(q_opti)
    return quat_normalize([w, x, -y, -z])


# --- motion-capture frames (scalar, for the pose hot path) ------------------------------

#: the world conventions a mocap system streams in: Motive's default Y-up (x fwd, y up, z right) and the Z-up of
#: Motive's Z-up option, Qualisys QTM and Vicon (x fwd, y left, z up); the rigid body's axes are the world's at its
#: creation, so one proper rotation re-expresses both (:func:`quat_ned_frd_from_optitrack_yup`)
MOCAP_UP_AXES = ("y-up", "z-up")


def _mocap_up(up: str) -> bool:
    if up == "y-up":
        return True
    if up == "z-up":
        return False
    raise ValueError(f"mocap frame {up!r}: choose one of {', '.join(MOCAP_UP_AXES)}")


def ned_from_mocap(p, up: str) -> tuple[float, float, float]:
    """A mocap world vector -> NED: Y-up ``(x, z, -y)``, Z-up ``(x, -y, -z)`` (PX4 docs, "Motion Capture")."""
    x, y, z = float(p[0]), float(p[1]), float(p[2])
    return (x, z, -y) if _mocap_up(up) else (x, -y, -z)


def mocap_from_ned(p_ned, up: str) -> tuple[float, float, float]:
    """Inverse of :func:`ned_from_mocap`: NED -> Y-up ``(n, -d, e)``, Z-up ``(n, -e, -d)``."""
    n, e, d = float(p_ned[0]), float(p_ned[1]), float(p_ned[2])
    return (n, -d, e) if _mocap_up(up) else (n, -e, -d)


def quat_ned_frd_from_mocap(q_wxyz, up: str) -> tuple[float, float, float, float]:
    """A rigid body's attitude in the mocap frame -> body FRD in NED: the vector part rotated as
    :func:`ned_from_mocap` (``M R M^T`` for the proper rotation M); not normalised."""
    w = float(q_wxyz[0])
    x, y, z = ned_from_mocap(q_wxyz[1:4], up)
    return (w, x, y, z)


def quat_mocap_from_ned_frd(q_ned_frd, up: str) -> tuple[float, float, float, float]:
    """Inverse of :func:`quat_ned_frd_from_mocap`."""
    w = float(q_ned_frd[0])
    x, y, z = mocap_from_ned(q_ned_frd[1:4], up)
    return (w, x, y, z)


def quat_from_rotmat_colmajor(m9) -> tuple[float, float, float, float]:
    """Unit quaternion (w >= 0) of a rotation matrix given as 9 values column by column (QTM RT 6D:
    ``[r11 r21 r31 r12 ...]``, QTM RT protocol "6DOF data")."""
    R = np.array([[m9[0], m9[3], m9[6]], [m9[1], m9[4], m9[7]], [m9[2], m9[5], m9[8]]], dtype=float)
    q = quat_from_rotmat(R)
    if q[0] < 0.0:
        q = -q
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
