"""Drag estimator: the linear drag the model misses, per axis, from the measured velocity.  Pure.

The prediction's drag is -(D / m) v (``drag_n_per_mps``, linear per NED axis, as PX4 SIH's SIH_KDV: F = -KDV v).
A vehicle with more drag than configured (SIH_KDV 3 against 1: real PX4 SITL, nr-plus on the horizontal circle flew
a 0.37 m radius instead of 0.8, 20 deg behind) meets a force that turns with the velocity: on the circle a 2 rad/s
rotating one, which neither the offset integral (a constant) nor an additive observer of 2 rad/s follows.
Estimating the coefficient removes it along every velocity at once.

Adaptive observer (per axis i, e = v - v_hat, applied thrust F, body z axis b in NED):

    v_hat_i' = g e3_i - (F / m) b_i - ((D_i + dD_i) / m) v_i + l1 e_i
    dD_i'    = -gamma (v_i / m) e_i

(gradient along d a_i / d dD_i = -v_i / m).  With dD_tilde = dD_true - dD the error obeys
e' = -l1 e - (v / m) dD_tilde, dD_tilde' = gamma (v / m) e: s^2 + l1 s + gamma v^2 / m^2 = 0, critically damped at w
for speed ``speed_ref_mps`` with l1 = 2 w, gamma = (w m / V)^2 (faster when flying faster; nothing to learn at
hover, where v = 0 holds dD).  dD is kept in [-D_i, limit] (the total drag never negative) by the box barrier of
:func:`nrd.control.barriers.box_limited_rate`.  Forward Euler with the measured interval (w dt << 1).
"""

from __future__ import annotations

from typing import Sequence

from nrd.control.barriers import box_limited_rate
from nrd.core.frames import GRAVITY_MPS2, body_z_ned_from_euler

__all__ = ["DragEstimator"]


class DragEstimator:
    """dD (N/(m/s), per NED axis): the drag the model misses (module docstring)."""

    def __init__(self, bandwidth_radps: float, mass_kg: float, drag_n_per_mps: Sequence[float],
                 limit_n_per_mps: float = 5.0, speed_ref_mps: float = 1.0, g: float = GRAVITY_MPS2):
        for name, value in (("bandwidth_radps", bandwidth_radps), ("mass_kg", mass_kg),
                            ("limit_n_per_mps", limit_n_per_mps), ("speed_ref_mps", speed_ref_mps)):
            if not value > 0.0:
                raise ValueError(f"{name} must be > 0, got {value}")
        self.m = float(mass_kg)
        self.l1 = 2.0 * bandwidth_radps
        self.gamma = (bandwidth_radps * self.m / speed_ref_mps) ** 2
        self.base = tuple(float(d) for d in drag_n_per_mps[:3])
        self.lo = tuple(-d for d in self.base)
        self.hi = (float(limit_n_per_mps),) * 3
        self.g = float(g)
        self.v_hat = None
        self.delta = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        self.v_hat = None
        self.delta = [0.0, 0.0, 0.0]

    @property
    def drag_n_per_mps(self) -> tuple[float, float, float]:
        """The drag coefficients to predict with: the model's plus the estimate (N/(m/s), NED axes)."""
        return tuple(b + d for b, d in zip(self.base, self.delta))

    def update(self, v: Sequence[float], roll: float, pitch: float, yaw: float, thrust_n: float, dt: float,
               adapt: bool = True) -> tuple[float, float, float]:
        """The drag coefficients after a velocity ``v`` (NED m/s) at attitude (Z-Y-X rad) with ``thrust_n`` (N, the
        model's units) applied over the last ``dt`` s; ``adapt=False`` holds the estimate."""
        v = [float(x) for x in v[:3]]
        if self.v_hat is None or not dt > 0.0 or not adapt:
            self.v_hat = v
            return self.drag_n_per_mps
        b = body_z_ned_from_euler(roll, pitch, yaw)  # the thrust acts along -b
        f = float(thrust_n) / self.m
        d = self.drag_n_per_mps
        e = [vi - hi for vi, hi in zip(v, self.v_hat)]
        a = [-f * b[0] - d[0] / self.m * v[0], -f * b[1] - d[1] / self.m * v[1], self.g - f * b[2] - d[2] / self.m * v[2]]
        self.v_hat = [h + dt * (ai + self.l1 * ei) for h, ai, ei in zip(self.v_hat, a, e)]
        rate = [-self.gamma * vi / self.m * ei for vi, ei in zip(v, e)]
        limited = box_limited_rate(self.delta, rate, self.lo, self.hi, 1.0 / dt, (1.0, 1.0, 1.0), dt)
        self.delta = [min(max(x + dt * r, lo), hi) for x, r, lo, hi in zip(self.delta, limited, self.lo, self.hi)]
        return self.drag_n_per_mps
