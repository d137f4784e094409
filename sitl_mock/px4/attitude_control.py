"""PX4's multicopter quaternion attitude controller (mc_att_control AttitudeControl), pure.

Rule (q: body FRD -> NED attitude, qd: setpoint; all products Hamilton, from
:mod:`nrd.core.frames`):

1. Reduced attitude first: ``q_tilt`` = shortest rotation (world frame) taking the
   current body z axis ``e_z = R(q) e3`` onto the desired ``e_z,d = R(qd) e3``;
   ``qd_red = q_tilt * q`` (if ``e_z`` and ``e_z,d`` are opposite, ``qd_red = qd``).
2. Yaw de-prioritized: ``q_mix = qd_red^-1 * qd`` (a pure rotation about body z,
   canonical w >= 0); ``qd' = qd_red * (cos(w acos(q_mix.w)), 0, 0, sin(w asin(q_mix.z)))``,
   ``w`` = MC_YAW_WEIGHT.
3. Error ``qe = q^-1 * qd'`` (canonical), ``e = 2 qe.xyz`` (sin of half the angle times
   the axis, twice); rate setpoint ``= K e`` with K = (MC_ROLL_P, MC_PITCH_P,
   MC_YAW_P / w): the division undoes the yaw weight for small yaw errors, so a
   small error ``e`` gives ``rate = (MC_ROLL_P, MC_PITCH_P, MC_YAW_P) e``.
4. Yaw-rate feed-forward about WORLD z, expressed in body axes:
   ``rate += R(q)^T e3 * yawspeed_sp``.
5. Each axis clipped to +-MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MC_YAWRATE_MAX.
"""

from __future__ import annotations

import math
from typing import Sequence

from nrd.core.frames import quat_multiply_tuple as quat_multiply

from sitl_mock.px4.params import Px4Params

__all__ = ["AttitudeController", "shortest_rotation_quat"]


def shortest_rotation_quat(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    """Unit quaternion of the smallest rotation taking direction ``a`` onto ``b`` (w, x, y, z).

    ``q ~ (|a||b| + a.b, a x b)``, normalized; for opposite vectors, a half turn
    about an axis perpendicular to ``a`` (the one closest to the basis axis least
    aligned with ``a``).
    """
    ax, ay, az = (float(v) for v in a)
    bx, by, bz = (float(v) for v in b)
    return _shortest_rotation(ax, ay, az, bx, by, bz)


def _shortest_rotation(ax: float, ay: float, az: float, bx: float, by: float, bz: float):
    """:func:`shortest_rotation_quat` on plain floats."""
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    dot = ax * bx + ay * by + az * bz
    na = math.sqrt((ax * ax + ay * ay + az * az) * (bx * bx + by * by + bz * bz))
    w = na + dot
    if w <= 1e-12 * max(na, 1e-300):
        # opposite: rotate by pi about a x e_k, e_k the basis axis least aligned with a
        k = min(range(3), key=lambda i: abs((ax, ay, az)[i]))
        e = [0.0, 0.0, 0.0]
        e[k] = 1.0
        cx, cy, cz = ay * e[2] - az * e[1], az * e[0] - ax * e[2], ax * e[1] - ay * e[0]
        w = 0.0
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def _conj(q) -> tuple[float, float, float, float]:
    return (q[0], -q[1], -q[2], -q[3])


def _canonical(q) -> tuple[float, float, float, float]:
    """``q`` or ``-q``, whichever has ``w >= 0``."""
    w, x, y, z = q
    return (-w, -x, -y, -z) if w < 0.0 else (w, x, y, z)


class AttitudeController:
    """PX4 attitude P control with reduced-attitude priority (see the module docstring)."""

    __slots__ = ("gain", "yaw_weight", "rate_max")

    def __init__(self, params: Px4Params):
        yw = min(max(params.mc_yaw_weight, 0.0), 1.0)
        k_yaw = params.mc_yaw_p / yw if yw > 1e-4 else params.mc_yaw_p
        self.gain = (params.mc_roll_p, params.mc_pitch_p, k_yaw)
        self.yaw_weight = yw
        self.rate_max = (
            math.radians(params.mc_rollrate_max),
            math.radians(params.mc_pitchrate_max),
            math.radians(params.mc_yawrate_max),
        )

    def clip(self, rates: Sequence[float]) -> tuple[float, float, float]:
        """Each axis within +-MC_ROLLRATE_MAX / MC_PITCHRATE_MAX / MC_YAWRATE_MAX (rule 5)."""
        lim = self.rate_max
        return tuple(min(max(float(r), -m), m) for r, m in zip(rates, lim))  # type: ignore[return-value]

    def rate_setpoint(
        self, quat_wxyz: Sequence[float], quat_sp_wxyz: Sequence[float], yawspeed_sp_radps: float = 0.0
    ) -> tuple[float, float, float]:
        """Body-rate setpoint (FRD, rad/s) for attitude ``quat_wxyz`` and setpoint ``quat_sp_wxyz``."""
        q = tuple(map(float, quat_wxyz))
        qd = tuple(map(float, quat_sp_wxyz))
        w, x, y, z = q
        dw, dx, dy, dz = qd
        # third columns of R(q), R(qd) (body z in world) and the third row of R(q) (world z in body)
        e_z = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
        q_tilt = _shortest_rotation(*e_z, 2.0 * (dx * dz + dw * dy), 2.0 * (dy * dz - dw * dx),
                                    1.0 - 2.0 * (dx * dx + dy * dy))
        if abs(q_tilt[1]) > 1.0 - 1e-5 or abs(q_tilt[2]) > 1.0 - 1e-5:
            qd_red = qd
        else:
            qd_red = quat_multiply(q_tilt, q)
        qm = _canonical(quat_multiply(_conj(qd_red), qd))
        mw = min(max(qm[0], -1.0), 1.0)
        mz = min(max(qm[3], -1.0), 1.0)
        yw = self.yaw_weight
        q_yaw = (math.cos(yw * math.acos(mw)), 0.0, 0.0, math.sin(yw * math.asin(mz)))
        qd_mixed = quat_multiply(qd_red, q_yaw)
        qe = _canonical(quat_multiply(_conj(q), qd_mixed))
        k = self.gain
        r0, r1, r2 = 2.0 * qe[1] * k[0], 2.0 * qe[2] * k[1], 2.0 * qe[3] * k[2]
        if yawspeed_sp_radps - yawspeed_sp_radps == 0.0:  # finite
            # world z in body axes = third row of R (R^T e3)
            r0 += 2.0 * (x * z - w * y) * yawspeed_sp_radps
            r1 += 2.0 * (y * z + w * x) * yawspeed_sp_radps
            r2 += e_z[2] * yawspeed_sp_radps
        lim = self.rate_max
        return (
            min(max(r0, -lim[0]), lim[0]),
            min(max(r1, -lim[1]), lim[1]),
            min(max(r2, -lim[2]), lim[2]),
        )
