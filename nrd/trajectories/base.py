"""The trajectory contract every reference in nrd honours.

A trajectory is a pure, deterministic function of time t (s, t >= 0 from the
start of tracking) returning a :class:`RefSample` in NED: position, velocity,
acceleration, jerk and snap (analytic, not finite-differenced), yaw and its
first two derivatives (yaw unwrapped: multi-turn references keep counting).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["RefSample", "Trajectory", "output_at"]


@dataclass(frozen=True)
class RefSample:
    """Reference at one instant; NED, SI units; yaw unwrapped (rad)."""

    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    acc_ned_mps2: np.ndarray
    jerk_ned_mps3: np.ndarray
    snap_ned_mps4: np.ndarray
    yaw_rad: float = 0.0
    yaw_rate_radps: float = 0.0
    yaw_acc_radps2: float = 0.0

    @classmethod
    def from_stack(cls, stack: np.ndarray) -> "RefSample":
        """Sample from a (5, 4) derivative stack (see :meth:`stack`)."""
        return cls(
            stack[0, :3],
            stack[1, :3],
            stack[2, :3],
            stack[3, :3],
            stack[4, :3],
            float(stack[0, 3]),
            float(stack[1, 3]),
            float(stack[2, 3]),
        )

    def stack(self) -> np.ndarray:
        """(5, 4) array: row n is the n-th time derivative (n = 0..4) of
        [x, y, z, yaw]; the yaw column's rows 3 and 4 (yaw jerk, snap) are 0."""
        out = np.zeros((5, 4))
        out[0, :3] = self.pos_ned_m
        out[1, :3] = self.vel_ned_mps
        out[2, :3] = self.acc_ned_mps2
        out[3, :3] = self.jerk_ned_mps3
        out[4, :3] = self.snap_ned_mps4
        out[:3, 3] = (self.yaw_rad, self.yaw_rate_radps, self.yaw_acc_radps2)
        return out

    @property
    def output(self) -> np.ndarray:
        """The controller's output vector r = [x, y, z, yaw] (paper Sec. III, y = C x)."""
        return np.array([self.pos_ned_m[0], self.pos_ned_m[1], self.pos_ned_m[2], self.yaw_rad])


@runtime_checkable
class Trajectory(Protocol):
    """Contract: ``name``, ``period_s`` (None if aperiodic), ``duration_s``
    (None if endless) and ``sample(t)``.  ``sample`` must be defined for every
    t >= 0 (an ended trajectory holds its final point at rest) and its
    derivatives must be the exact time derivatives of its position and yaw."""

    name: str

    @property
    def period_s(self) -> float | None: ...

    @property
    def duration_s(self) -> float | None: ...

    def sample(self, t_s: float) -> RefSample: ...


def output_at(traj, t_s: float) -> tuple[float, float, float, float]:
    """r(t) = (x, y, z, yaw) of ``traj`` at ``t_s``: its ``output_at`` where it has one (the position only,
    no derivative stack), else ``tuple(traj.sample(t_s).output)``; the same numbers either way."""
    f = getattr(traj, "output_at", None)
    if f is not None:
        return f(t_s)
    s = traj.sample(t_s)
    p = s.pos_ned_m
    return (float(p[0]), float(p[1]), float(p[2]), float(s.yaw_rad))
