"""PX4's multicopter control allocation for a quadrotor: effectiveness, normalized pseudo-inverse, desaturation.

Facts reproduced from PX4 ``control_allocator`` (ActuatorEffectivenessRotors,
ControlAllocationPseudoInverse, ControlAllocationSequentialDesaturation):

* Effectiveness of rotor ``i`` (thrust axis ``-z``, position ``(px, py, 0)``,
  thrust coefficient ``ct``, moment ratio ``km``, PX4 CA_ROTORi_*): thrust
  ``ct (0, 0, -1)``; moment ``ct (r x axis) - ct km axis = ct (-py, px, km)``.
  Rows used: roll, pitch, yaw, thrust z (a flat quad has no x/y thrust).
  ``ct`` = one rotor's thrust at full command, ``F(1) / 4`` (it cancels in the
  normalization below).
* Mix ``M = pinv(B)``, columns normalized: roll and pitch share one scale, the
  larger of ``sqrt(|M_col|^2 / (n_col / 2))`` (n_col = entries with |m| > 1e-3);
  yaw by the column's largest entry; thrust by the mean norm of the actuators'
  thrust rows.  Entries below 1e-3 become 0.  For a symmetric quad-X this gives
  roll/pitch entries +-1/sqrt2, yaw +-1, thrust -1: a roll torque command of 1
  moves each motor by 0.707; a collective ``T`` puts every motor at ``T``.
* Desaturation gain along a column ``v`` for commands ``u`` outside [0, 1]:
  over the actuators with ``|v_i| >= 0.2``, ``k_i = (limit - u_i) / v_i`` for each
  saturated one; gain = min(0, min k) + max(0, max k); applied, then half of the
  gain recomputed on the result is applied again.
* MC_AIRMODE 0 (default): mix roll, pitch and thrust; desaturate along thrust but
  only ever REDUCING it (never raising the collective); desaturate along roll,
  then pitch; add yaw, desaturate along yaw with the upper limit raised by 15 %
  of the range (yaw keeps some authority at full thrust); reduce thrust again if
  needed.  MC_AIRMODE 1: thrust may move both ways for roll/pitch, yaw as above.
  MC_AIRMODE 2: full mix, thrust both ways, then yaw.  Finally every command is
  clipped to [0, 1].
* Achieved control = ``scale * (B u)`` (normalized units); ``unallocated = setpoint
  - achieved``.  The rate controller's anti-windup flags (PX4 mc_rate_control):
  when ``|unallocated torque|^2 >= 1e-6``, axis ``i`` is saturated positive if
  ``unallocated_i > eps``, negative if ``< -eps``.

Setup (pseudo-inverse) uses numpy once; :meth:`Allocator.allocate` is scalar.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from sitl_mock.vehicle import VehicleModel

__all__ = ["AllocationResult", "Allocator", "effectiveness_matrix", "normalized_mix"]

_FLT_EPS = 1.1920929e-07  # float32 epsilon (PX4 FLT_EPSILON)
_MIN_DESAT_EFFECTIVENESS = 0.2  # PX4: do not desaturate with weakly effective actuators
_YAW_MARGIN = 0.15  # PX4 mixYaw: upper limit raised by 15 % of the range for yaw


class AllocationResult(NamedTuple):
    """Motor commands 0..1 (PX4 rotor order), what they achieve and what was not achieved.

    ``achieved``: (roll, pitch, yaw, thrust) in the allocator's normalized units
    (thrust as collective 0..1); ``unallocated_torque``: torque setpoint minus
    achieved torque; ``saturation_positive/negative``: PX4's per-axis flags for the
    rate integrators; ``torque_achieved``: ``|unallocated torque|^2 < 1e-6``.
    """

    motor_cmd: tuple[float, float, float, float]
    achieved: tuple[float, float, float, float]
    unallocated_torque: tuple[float, float, float]
    saturation_positive: tuple[bool, bool, bool]
    saturation_negative: tuple[bool, bool, bool]
    torque_achieved: bool


def effectiveness_matrix(model: VehicleModel) -> np.ndarray:
    """4x4 ``B``: rows (roll, pitch, yaw, thrust_z), columns the rotors; ``ct (-py, px, km, -1)``."""
    ct = model.max_thrust_n / 4.0
    px, py, km = model.rotor_px_m, model.rotor_py_m, model.rotor_km
    return np.array(
        [
            [-ct * py[i] for i in range(4)],
            [ct * px[i] for i in range(4)],
            [ct * km[i] for i in range(4)],
            [-ct for _ in range(4)],
        ]
    )


def normalized_mix(B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(normalized mix ``M`` 4x4, column scales ``s``) with ``pinv(B) = M * s`` column-wise (see module)."""
    M = np.linalg.pinv(np.asarray(B, dtype=float))
    s = np.ones(4)
    rp = []
    for col in (0, 1):
        n = int(np.sum(np.abs(M[:, col]) > 1e-3))
        rp.append(math.sqrt(float(M[:, col] @ M[:, col]) / (n / 2.0)) if n > 0 else 1.0)
    s[0] = s[1] = max(rp)
    s[2] = float(np.max(M[:, 2]))
    norms = np.abs(M[:, 3])
    n_thrust = int(np.sum(norms > _FLT_EPS))
    s[3] = float(np.sum(norms)) / n_thrust if n_thrust else 1.0
    Mn = M.copy()
    if s[0] > _FLT_EPS:
        Mn[:, 0] /= s[0]
        Mn[:, 1] /= s[1]
    if s[2] > _FLT_EPS:
        Mn[:, 2] /= s[2]
    if s[3] > _FLT_EPS:
        Mn[:, 3] /= s[3]
    Mn[np.abs(Mn) < 1e-3] = 0.0
    return Mn, s


class Allocator:
    """Quadrotor allocation with PX4's normalization and MC_AIRMODE desaturation (see module)."""

    __slots__ = ("airmode", "B", "mix", "scale", "_roll", "_pitch", "_yaw", "_thr", "_b", "_s", "_motor_rows", "_idle")

    def __init__(self, model: VehicleModel, airmode: int = 0):
        if airmode not in (0, 1, 2):
            raise ValueError(f"airmode (MC_AIRMODE) must be 0, 1 or 2, got {airmode!r}")
        self.airmode = int(airmode)
        self.B = effectiveness_matrix(model)
        self.mix, self.scale = normalized_mix(self.B)
        cols = [tuple(float(v) for v in self.mix[:, j]) for j in range(4)]
        self._roll, self._pitch, self._yaw, self._thr = cols
        self._b = tuple(tuple(float(v) for v in row) for row in self.B)
        self._s = tuple(float(v) for v in self.scale)
        self._motor_rows = tuple(zip(self._roll, self._pitch, self._yaw, self._thr))  # per motor (R, P, Y, T)
        z3 = (False, False, False)
        self._idle = AllocationResult((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), z3, z3, True)

    def idle(self) -> AllocationResult:
        """All motors at 0 with nothing requested (disarmed / before the first allocation)."""
        return self._idle

    def allocate(self, torque_sp: Sequence[float], thrust: float) -> AllocationResult:
        """Motor commands for normalized torque (roll, pitch, yaw) and collective ``thrust`` (0..1)."""
        tr, tp, ty = torque_sp
        return self._allocate(float(tr), float(tp), float(ty), float(thrust))

    def _allocate(self, tr: float, tp: float, ty: float, thrust: float) -> AllocationResult:
        """:meth:`allocate` on plain floats (the rate loop's own torque and thrust).

        MC_AIRMODE 0/1 with every command inside [0, 1] before and after adding yaw: no desaturation
        step has a saturated actuator, so the mix is the result (decided without the gains)."""
        tz = -thrust  # PX4 thrust setpoint z = -collective
        if self.airmode != 2:
            (r0, p0, y0, t0), (r1, p1, y1, t1), (r2, p2, y2, t2), (r3, p3, y3, t3) = self._motor_rows
            u0, u1 = r0 * tr + p0 * tp + t0 * tz, r1 * tr + p1 * tp + t1 * tz
            u2, u3 = r2 * tr + p2 * tp + t2 * tz, r3 * tr + p3 * tp + t3 * tz
            if 0.0 <= u0 <= 1.0 and 0.0 <= u1 <= 1.0 and 0.0 <= u2 <= 1.0 and 0.0 <= u3 <= 1.0:
                u0, u1, u2, u3 = u0 + y0 * ty, u1 + y1 * ty, u2 + y2 * ty, u3 + y3 * ty
                if 0.0 <= u0 <= 1.0 and 0.0 <= u1 <= 1.0 and 0.0 <= u2 <= 1.0 and 0.0 <= u3 <= 1.0:
                    return self._result((u0, u1, u2, u3), tr, tp, ty)
        return self._result(self._desaturated(tr, tp, ty, tz), tr, tp, ty)

    def _desaturated(self, tr: float, tp: float, ty: float, tz: float) -> list:
        """The mix with PX4's desaturation sequence for the airmode (module docstring)."""
        R, P, Y, T = self._roll, self._pitch, self._yaw, self._thr
        if self.airmode == 2:
            u = [R[i] * tr + P[i] * tp + Y[i] * ty + T[i] * tz for i in range(4)]
            _desaturate(u, T, False, 1.0)
            _desaturate(u, Y, False, 1.0)
        else:
            u = [R[0] * tr + P[0] * tp + T[0] * tz, R[1] * tr + P[1] * tp + T[1] * tz,
                 R[2] * tr + P[2] * tp + T[2] * tz, R[3] * tr + P[3] * tp + T[3] * tz]  # fmt: skip
            if self.airmode == 0:
                _desaturate(u, T, True, 1.0)
                _desaturate(u, R, False, 1.0)
                _desaturate(u, P, False, 1.0)
            else:
                _desaturate(u, T, False, 1.0)
            u[0] += Y[0] * ty
            u[1] += Y[1] * ty
            u[2] += Y[2] * ty
            u[3] += Y[3] * ty
            _desaturate(u, Y, False, 1.0 + _YAW_MARGIN)
            _desaturate(u, T, True, 1.0)
        return u

    def _result(self, u: list, tr: float, tp: float, ty: float) -> AllocationResult:
        """Clip ``u`` to [0, 1]; achieved = ``s * (B u)``, unallocated torque and PX4's saturation flags."""
        u0, u1, u2, u3 = u
        cmd = (0.0 if u0 < 0.0 else (1.0 if u0 > 1.0 else u0), 0.0 if u1 < 0.0 else (1.0 if u1 > 1.0 else u1),
               0.0 if u2 < 0.0 else (1.0 if u2 > 1.0 else u2), 0.0 if u3 < 0.0 else (1.0 if u3 > 1.0 else u3))
        c0, c1, c2, c3 = cmd
        (b0, b1, b2, b3), s = self._b, self._s
        a0 = s[0] * (b0[0] * c0 + b0[1] * c1 + b0[2] * c2 + b0[3] * c3)
        a1 = s[1] * (b1[0] * c0 + b1[1] * c1 + b1[2] * c2 + b1[3] * c3)
        a2 = s[2] * (b2[0] * c0 + b2[1] * c1 + b2[2] * c2 + b2[3] * c3)
        a3 = s[3] * (b3[0] * c0 + b3[1] * c1 + b3[2] * c2 + b3[3] * c3)
        n0, n1, n2 = tr - a0, tp - a1, ty - a2
        ok = n0 * n0 + n1 * n1 + n2 * n2 < 1e-6
        if ok:
            pos = neg = _NO_FLAGS
        else:
            pos = (n0 > _FLT_EPS, n1 > _FLT_EPS, n2 > _FLT_EPS)
            neg = (n0 < -_FLT_EPS, n1 < -_FLT_EPS, n2 < -_FLT_EPS)
        return AllocationResult(cmd, (a0, a1, a2, -a3), (n0, n1, n2), pos, neg, ok)


_NO_FLAGS = (False, False, False)


def _gain(v: Sequence[float], u: Sequence[float], upper: float) -> float:
    """``min(0, min k) + max(0, max k)``, ``k_i = (limit - u_i) / v_i`` over the saturated actuators with |v_i| >= 0.2."""
    k_min = 0.0
    k_max = 0.0
    for vi, ui in zip(v, u):
        if -_MIN_DESAT_EFFECTIVENESS < vi < _MIN_DESAT_EFFECTIVENESS:
            continue
        if ui < 0.0:
            k = -ui / vi
            k_min = k if k < k_min else k_min
            k_max = k if k > k_max else k_max
        if ui > upper:
            k = (upper - ui) / vi
            k_min = k if k < k_min else k_min
            k_max = k if k > k_max else k_max
    return k_min + k_max


def _desaturate(u: list, v: Sequence[float], positive_only: bool, upper: float) -> None:
    """In place: ``u += g v`` then ``u += g2/2 v``; ``positive_only`` skips a negative first gain (along the thrust column, whose entries are negative, a positive gain lowers the collective).

    Every ``u`` inside [0, upper] means a zero gain: nothing to do (the common case, decided without the gain)."""
    if min(u) >= 0.0 and max(u) <= upper:
        return
    g = _gain(v, u, upper)
    if positive_only and g < 0.0:
        return
    for i in range(4):
        u[i] += g * v[i]
    g = 0.5 * _gain(v, u, upper)
    for i in range(4):
        u[i] += g * v[i]
