"""Smooth ramp-in by time warp: start any trajectory at rest, with no step in any derivative.

``sample(t) = inner.sample(tau(t))`` with the warp (T = ramp_s, x = t / T)

    tau'(t) = s(x) = 35 x^4 - 84 x^5 + 70 x^6 - 20 x^7          (septic smootherstep)
    tau(t)  = T S(x),  S(x) = 7 x^5 - 14 x^6 + 10 x^7 - 5/2 x^8  (S' = s, S(1) = 1/2)
    tau''   = s'(x) / T,    s'   = 140 x^3 (1 - x)^3
    tau'''  = s''(x) / T^2, s''  = 420 x^2 (1 - x)^2 (1 - 2 x)
    tau'''' = s'''(x) / T^3, s''' = 840 x (1 - x) (5 x^2 - 5 x + 1)

for ``t <= T`` and ``tau = t - T/2`` after.  s, s', s'', s''' vanish at x = 0
and s = 1, s' = s'' = s''' = 0 at x = 1, so tau is C^4 and the warped position
is C^4 (snap continuous) whenever the inner one is.

Chain rule (Faa di Bruno to 4th order), X^(k) the inner derivatives at tau,
tau_n the n-th derivative of tau(t):

    x'    = X' tau_1
    x''   = X'' tau_1^2 + X' tau_2
    x'''  = X''' tau_1^3 + 3 X'' tau_1 tau_2 + X' tau_3
    x'''' = X'''' tau_1^4 + 6 X''' tau_1^2 tau_2 + X'' (3 tau_2^2 + 4 tau_1 tau_3) + X' tau_4

The same first three rows give yaw, yaw rate and yaw acceleration.  At t = 0
every tau_n (n >= 1) is 0, so velocity, acceleration, jerk, snap and yaw rate
are exactly zero.  Source: Faa di Bruno's formula; smootherstep of order 3
(Perlin-style polynomial with 3 vanishing derivatives at both ends).
"""

from __future__ import annotations

import numpy as np

from nrd.trajectories import _checks
from nrd.trajectories.base import RefSample, Trajectory, output_at

__all__ = ["RampedTrajectory", "RampOut", "ramp_warp"]


def ramp_warp(t_s: float, ramp_s: float) -> tuple[float, float, float, float, float]:
    """(tau, tau', tau'', tau''', tau'''') of the ramp warp at ``t_s`` (see module docstring)."""
    if ramp_s <= 0.0:
        return t_s, 1.0, 0.0, 0.0, 0.0
    if t_s >= ramp_s:
        return t_s - 0.5 * ramp_s, 1.0, 0.0, 0.0, 0.0
    T = ramp_s
    x = t_s / T
    y = 1.0 - x
    x2 = x * x
    x4 = x2 * x2
    tau = T * x4 * x * (7.0 + x * (-14.0 + x * (10.0 - 2.5 * x)))
    d1 = x4 * (35.0 + x * (-84.0 + x * (70.0 - 20.0 * x)))
    d2 = 140.0 * (x * y) ** 3 / T
    d3 = 420.0 * (x * y) ** 2 * (1.0 - 2.0 * x) / (T * T)
    d4 = 840.0 * x * y * (5.0 * x2 - 5.0 * x + 1.0) / (T * T * T)
    return tau, d1, d2, d3, d4


def _warped(inner: np.ndarray, d1: float, d2: float, d3: float, d4: float) -> np.ndarray:
    """The (5, 4) stack of X(tau(t)) from X's stack at tau and tau's derivatives (the chain rule above)."""
    d1s = d1 * d1
    chain = np.array(
        [
            [1.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, d1, 0.0, 0.0, 0.0],
            [0.0, d2, d1s, 0.0, 0.0],
            [0.0, d3, 3.0 * d1 * d2, d1s * d1, 0.0],
            [0.0, d4, 3.0 * d2 * d2 + 4.0 * d1 * d3, 6.0 * d1s * d2, d1s * d1s],
        ]
    )
    out = chain @ inner
    out[3:, 3] = 0.0  # yaw is specified to 2nd order only
    return out


def _stack_of(traj, t_s: float) -> np.ndarray:
    f = getattr(traj, "derivative_stack", None)
    return f(t_s) if f is not None else traj.sample(t_s).stack()


class RampedTrajectory:
    """``inner`` slowed down at the start so that it begins at rest; ramp_s = 0 means no ramp.

    After ``ramp_s`` the reference is ``inner`` delayed by ``ramp_s / 2``.
    """

    def __init__(self, inner: Trajectory, ramp_s: float):
        if not callable(getattr(inner, "sample", None)):
            raise ValueError(f"inner must be a Trajectory (with sample(t_s)), got {type(inner).__name__}")
        self.inner = inner
        self.ramp_s = _checks.non_negative(ramp_s, "ramp_s", "s")
        self.name = getattr(inner, "name", "trajectory")

    @property
    def period_s(self) -> float | None:
        return self.inner.period_s

    @property
    def base_period_s(self) -> float | None:
        return getattr(self.inner, "base_period_s", self.inner.period_s)

    @property
    def duration_s(self) -> float | None:
        d = self.inner.duration_s
        if d is None or self.ramp_s == 0.0:
            return d
        if d >= 0.5 * self.ramp_s:
            return d + 0.5 * self.ramp_s
        lo, hi = 0.0, self.ramp_s  # tau is increasing: bisect tau(t) = d inside the ramp
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ramp_warp(mid, self.ramp_s)[0] < d else (lo, mid)
        return hi

    def warp(self, t_s: float) -> tuple[float, float, float, float, float]:
        """(tau, tau', tau'', tau''', tau'''') at ``t_s``."""
        return ramp_warp(_checks.time_s(t_s), self.ramp_s)

    def derivative_stack(self, t_s: float) -> np.ndarray:
        """(5, 4) stack of [x, y, z, yaw] derivatives 0..4 at ``t_s`` (chain rule above)."""
        tau, d1, d2, d3, d4 = self.warp(t_s)
        inner = _stack_of(self.inner, tau)
        if d1 == 1.0 and d2 == 0.0 and d3 == 0.0 and d4 == 0.0:
            return inner
        return _warped(inner, d1, d2, d3, d4)

    def sample(self, t_s: float) -> RefSample:
        t = _checks.time_s(t_s)
        if t >= self.ramp_s:
            return self.inner.sample(t - 0.5 * self.ramp_s)
        return RefSample.from_stack(self.derivative_stack(t))

    def output_at(self, t_s: float) -> tuple[float, float, float, float]:
        """(x, y, z, yaw) at ``t_s``: ``inner`` at the warped time tau(t) (row 0 of the chain rule)."""
        t = _checks.time_s(t_s)
        if t >= self.ramp_s:
            return output_at(self.inner, t - 0.5 * self.ramp_s)
        return output_at(self.inner, self.warp(t)[0])

    def __repr__(self) -> str:
        return f"RampedTrajectory({self.inner!r}, ramp_s={self.ramp_s:g})"


class RampOut:
    """``traj`` from its time ``t_start_s`` on, slowed smoothly to rest over ``ramp_s``, then held there: the ramp-in
    mirrored.  Its own time s starts at 0: ``sample(s) = traj.sample(u(s))`` with (w = the ramp warp's tau)

        u(s) = t_start + T/2 - w(T - s),  u' = w'(T - s),  u'' = -w''(T - s),  u''' = w'''(T - s),
        u'''' = -w''''(T - s)

    for 0 <= s <= T (u'(0) = 1, u'(T) = 0, every higher derivative 0 at both ends: C^4 joins), u = t_start + T/2
    after.  A fleet's return (``mission.return_to: path``): every vehicle slows along its own path on the same
    warp, so the formation's spacing holds down to rest."""

    period_s = None

    def __init__(self, traj: Trajectory, t_start_s: float, ramp_s: float, *, name: str = "ramp_out"):
        if not callable(getattr(traj, "sample", None)):
            raise ValueError(f"traj must be a Trajectory (with sample(t_s)), got {type(traj).__name__}")
        self.traj = traj
        self.t_start_s = _checks.non_negative(t_start_s, "t_start_s", "s")
        self.ramp_s = _checks.positive(ramp_s, "ramp_s", "s")
        self.name = name

    @property
    def duration_s(self) -> float:
        return self.ramp_s

    def warp(self, s_s: float) -> tuple[float, float, float, float, float]:
        """(u, u', u'', u''', u'''') at ``s_s`` (class docstring)."""
        T = self.ramp_s
        s = min(max(float(s_s), 0.0), T)
        w, d1, d2, d3, d4 = ramp_warp(T - s, T)
        return self.t_start_s + 0.5 * T - w, d1, -d2, d3, -d4

    def derivative_stack(self, s_s: float) -> np.ndarray:
        u, d1, d2, d3, d4 = self.warp(s_s)
        inner = _stack_of(self.traj, u)
        return _warped(inner, d1, d2, d3, d4)

    def sample(self, s_s: float) -> RefSample:
        return RefSample.from_stack(self.derivative_stack(s_s))

    def output_at(self, s_s: float) -> tuple[float, float, float, float]:
        return output_at(self.traj, self.warp(s_s)[0])
