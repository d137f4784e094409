"""A quintic transition between two full states: position, velocity and acceleration at both ends.

Per axis ``x(s) = sum_k c_k s^k`` (k = 0..5, s in [0, D]) with
x(0) = p0, x'(0) = v0, x''(0) = a0, x(D) = p1, x'(D) = v1, x''(D) = a1: the unique
quintic, i.e. the minimum-jerk path between the two states (jerk is then a
quadratic in s).  Used where a mission joins a moving trajectory (its end, flown at
speed) to a hold: position, velocity and acceleration stay continuous, so
r(t + T) has no kink for the controller.  After D it holds p1 at rest (with v1 = a1
= 0 for a hold).
"""

from __future__ import annotations

import numpy as np

from nrd.trajectories.base import RefSample

__all__ = ["QuinticTransition"]


def _coefficients(p0, v0, a0, p1, v1, a1, D: float) -> np.ndarray:
    """(6, n) coefficients c_0..c_5 for n axes."""
    M = np.array([
        [1, 0, 0, 0, 0, 0],
        [0, 1, 0, 0, 0, 0],
        [0, 0, 2, 0, 0, 0],
        [1, D, D**2, D**3, D**4, D**5],
        [0, 1, 2 * D, 3 * D**2, 4 * D**3, 5 * D**4],
        [0, 0, 2, 6 * D, 12 * D**2, 20 * D**3],
    ], dtype=float)
    rhs = np.vstack([p0, v0, a0, p1, v1, a1]).astype(float)
    return np.linalg.solve(M, rhs)


class QuinticTransition:
    """Trajectory from a full start state to a full end state over ``duration_s`` (then holds)."""

    period_s = None

    def __init__(self, start: RefSample, end_pos_ned_m, end_yaw_rad: float, duration_s: float, *,
                 name: str = "transition"):
        if not duration_s > 0.0:
            raise ValueError(f"duration_s must be > 0, got {duration_s}")
        self.name = name
        self._D = float(duration_s)
        z = np.zeros(4)
        p0 = np.append(np.asarray(start.pos_ned_m, float), start.yaw_rad)
        v0 = np.append(np.asarray(start.vel_ned_mps, float), start.yaw_rate_radps)
        a0 = np.append(np.asarray(start.acc_ned_mps2, float), start.yaw_acc_radps2)
        p1 = np.append(np.asarray(end_pos_ned_m, float), end_yaw_rad)
        self._c = _coefficients(p0, v0, a0, p1, z, z, self._D)  # (6, 4): x, y, z, yaw
        self._end = p1
        self._cols = tuple(tuple(float(v) for v in self._c[:, i]) for i in range(4))  # per output, c_0..c_5
        self._end_out = tuple(float(v) for v in p1)

    @property
    def duration_s(self) -> float:
        return self._D

    def output_at(self, t_s: float) -> tuple[float, float, float, float]:
        """(x, y, z, yaw) at ``t_s``: each output's quintic by Horner's rule (the end after D)."""
        if t_s >= self._D:
            return self._end_out
        s = max(float(t_s), 0.0)
        out = []
        for c0, c1, c2, c3, c4, c5 in self._cols:
            out.append(c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5)))))
        return (out[0], out[1], out[2], out[3])

    def sample(self, t_s: float) -> RefSample:
        s = min(max(float(t_s), 0.0), self._D)
        c = self._c
        powers = np.array([s**k for k in range(6)])
        d = [powers @ c]
        for order in range(1, 5):  # derivative of order `order`
            coef = np.array([0.0 if k < order else np.prod(np.arange(k - order + 1, k + 1)) * s ** (k - order)
                             for k in range(6)])
            d.append(coef @ c)
        if t_s >= self._D:
            d = [self._end] + [np.zeros(4)] * 4
        return RefSample(d[0][:3], d[1][:3], d[2][:3], d[3][:3], d[4][:3], float(d[0][3]), float(d[1][3]),
                         float(d[2][3]))
