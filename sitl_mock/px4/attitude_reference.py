"""PX4's attitude reference model (mc_att_control AttitudeControl in PX4 main, 2026): pure.

PX4 main no longer hands the attitude setpoint straight to the attitude P law: each new
``vehicle_attitude_setpoint`` ``q_d`` (with the time ``dt`` since the previous one) moves a reference
attitude ``q_ref`` through a critically damped second-order model of natural frequency
``w`` = MC_REF_W_N (default 50 rad/s), and the P law (sitl_mock.px4.attitude_control) tracks
``q_ref``. Per axis, in the tangent space of ``q_ref``, with ``e`` the small-angle error from
``q_ref`` to ``q_d`` (``2 imag(q_ref^-1 q_d)``) and ``c`` the model's rate::

    e' = -c,   c' = w^2 e - 2 w c        (A = [[0, -1], [w^2, -2 w]], eigenvalue -w twice)

held over ``dt`` (``q_d`` constant between setpoints) and discretised exactly:
``exp(A dt) = exp(-w dt) (I + (A + w I) dt)`` because ``(A + w I)^2 = 0``. So
``c <- exp(-w dt) (w^2 dt e + (1 - w dt) c)`` and ``q_ref`` turns by the integral of the rate over
``dt``, ``e(0) - e(dt) = (1 - a) e + b c`` with ``a = (1 + w dt) exp(-w dt)``,
``b = dt exp(-w dt)``, plus the commanded yaw rate about world z times ``dt``. With a yaw-rate command
the model's own rate about world z is removed (the heading setpoint follows the measured yaw there).
The first setpoint (or ``dt <= 0``) snaps ``q_ref`` to it. Its group delay at low frequency is
``2 / w``: 40 ms at the default, which PX4 SITL's .ulg shows (the logged rate setpoint is
MC_ROLL_P x the attitude error against the setpoint taken ~40 ms late) and sitl_mock lacked.

The model's rate ``c`` is fed forward to the rate setpoint scaled by MC_REF_FF (default 0: off) and
capped per axis at MC_REF_FF_MAX (deg/s; 0 = no cap), rotated into the current body frame.
"""

from __future__ import annotations

import math
from typing import Sequence

from nrd.core.frames import quat_multiply_tuple as quat_multiply

__all__ = ["AttitudeReference"]

_Q = tuple[float, float, float, float]


def _conj(q: Sequence[float]) -> _Q:
    return (q[0], -q[1], -q[2], -q[3])


def _rotate(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """``v`` rotated by unit quaternion ``q`` (q v q^-1)."""
    p = quat_multiply(quat_multiply(q, (0.0, v[0], v[1], v[2])), _conj(q))
    return (p[1], p[2], p[3])


def _exp(phi: Sequence[float]) -> _Q:
    """Unit quaternion of the rotation vector ``phi`` (axis x angle)."""
    ang = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    if ang < 1e-12:
        return (1.0, 0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2])
    k = math.sin(0.5 * ang) / ang
    return (math.cos(0.5 * ang), phi[0] * k, phi[1] * k, phi[2] * k)


def _normalized(q: Sequence[float]) -> _Q:
    n = math.sqrt(sum(v * v for v in q))
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


class AttitudeReference:
    """The reference attitude PX4's attitude law tracks (module docstring); ``w_n`` in rad/s."""

    __slots__ = ("w_n", "ff_gain", "ff_max", "q_ref", "rate", "initialized")

    def __init__(self, w_n: float = 50.0, ff_gain: float = 0.0, ff_max_radps: float = 0.0) -> None:
        self.w_n = max(float(w_n), 0.1)
        self.ff_gain = float(ff_gain)
        self.ff_max = float(ff_max_radps)
        self.q_ref: _Q = (1.0, 0.0, 0.0, 0.0)
        self.rate = (0.0, 0.0, 0.0)  # the model's error-driven rate c, in q_ref's body frame
        self.initialized = False

    def reset(self) -> None:
        self.initialized = False

    def setpoint(self, q_d: Sequence[float], yawspeed_radps: float, dt_s: float) -> _Q:
        """A new attitude setpoint ``dt_s`` after the previous one: the reference attitude after it."""
        qd = _normalized(q_d)
        if not self.initialized or not dt_s > 0.0:
            self.q_ref, self.rate, self.initialized = qd, (0.0, 0.0, 0.0), True
            return self.q_ref
        w, dt = self.w_n, float(dt_s)
        q_inv = _conj(self.q_ref)
        yaw_axis = _rotate(q_inv, (0.0, 0.0, 1.0))  # world down axis in q_ref's body frame
        cmd = yawspeed_radps if math.isfinite(yawspeed_radps) else 0.0
        q_err = quat_multiply(q_inv, qd)
        if q_err[0] < 0.0:
            q_err = (-q_err[0], -q_err[1], -q_err[2], -q_err[3])
        e = (2.0 * q_err[1], 2.0 * q_err[2], 2.0 * q_err[3])
        emt = math.exp(-w * dt)
        a, b = (1.0 + w * dt) * emt, dt * emt
        g, d = w * w * dt * emt, (1.0 - w * dt) * emt
        c = self.rate
        turn = tuple((1.0 - a) * e[i] + b * c[i] + cmd * yaw_axis[i] * dt for i in range(3))
        c = tuple(g * e[i] + d * c[i] for i in range(3))
        if cmd != 0.0:
            along = sum(c[i] * yaw_axis[i] for i in range(3))
            c = tuple(c[i] - along * yaw_axis[i] for i in range(3))
        self.rate = c
        self.q_ref = _normalized(quat_multiply(self.q_ref, _exp(turn)))
        return self.q_ref

    def feed_forward(self, q: Sequence[float]) -> tuple[float, float, float]:
        """MC_REF_FF x the model's rate in the current body frame (``q``), each axis capped at MC_REF_FF_MAX."""
        if self.ff_gain == 0.0 or not self.initialized:
            return (0.0, 0.0, 0.0)
        q_rel = quat_multiply(_conj(q), self.q_ref)
        ff = _rotate(q_rel, self.rate)
        out = [self.ff_gain * v for v in ff]
        if self.ff_max > 0.0:
            out = [min(max(v, -self.ff_max), self.ff_max) for v in out]
        return (out[0], out[1], out[2])
