"""Acceleration-disturbance observer on the measured velocity (offset rejection for the NR variants).

The prediction model (:mod:`nrd.control.model`, with linear drag) misses a
slowly varying acceleration d (NED): wind, a mass or thrust-curve error, a
pull.  Per axis, with the measured velocity v and the model's acceleration
a_m = g e3 - (F / m) R e3 - (D / m) v (measured attitude, applied thrust F):

    v_hat' = a_m + d_hat + l1 (v - v_hat)
    d_hat' = l2 (v - v_hat)

The estimation error (v - v_hat, d - d_hat) obeys s^2 + l1 s + l2 = 0; both poles
at -w_o gives l1 = 2 w_o, l2 = w_o^2 (critically damped, bandwidth w_o rad/s),
so a constant d is estimated without bias.  Integrated by forward Euler with the
measured interval (w_o dt << 1).  d_hat is kept in a box |d_i| <= limit by the
same box barrier as the inputs (:func:`nrd.control.barriers.box_limited_rate`).
With an exact model d_hat stays 0 (measurement noise only).

**Drag, jointly** (``drag_adapt_radps`` > 0): the model's drag coefficient error dD per axis is estimated on the same
innovation, a_m using (D + dD), dD' = -gamma_D (v / m) e (gamma_D = (w_D m / V)^2 as :mod:`nrd.control.drag_estimate`,
dD kept in [-D, limit]).  With the parameter errors d~ = d - d_hat, dD~ = dD_true - dD the error obeys
e' = -l1 e + d~ - (v / m) dD~, d~' = -l2 e, dD~' = gamma_D (v / m) e, and V = e^2 / 2 + d~^2 / (2 l2) + dD~^2 / (2 gamma_D)
has V' = -l1 e^2 <= 0 for any velocity history: one model, two regressors (1 and v).  A constant force and a drag error
are told apart where v varies (a circle); at hover v = 0 holds dD.  Two separate observers on the same residual
(each seeing the other's part as its own error) estimate neither: real PX4 SITL, SIH_KDV 3, horizontal circle
0.106 m, and with a 3 m/s wind they aborted (docs/px4.md).

``axes``: the NED axes estimated (the others' d_hat stays 0).  nr-plus leaves z out when its thrust-gain
estimator runs (:mod:`nrd.control.thrust_gain`): at a steady thrust a vertical d and a thrust gain k explain the
same vertical velocity error, and two integrators on one residual are free to drift apart along that line: one
estimator per residual (z: k, x and y: d; docs/stability.md sections 8-10 analyse each channel with its own).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from nrd.control.barriers import box_limited_rate
from nrd.core.frames import GRAVITY_MPS2

__all__ = ["DisturbanceObserver"]


class DisturbanceObserver:
    """d_hat (NED, m/s^2) from velocity measurements (module docstring)."""

    def __init__(self, bandwidth_radps: float, mass_kg: float, drag_n_per_mps: Sequence[float] = (0.0, 0.0, 0.0),
                 limit_mps2: float = 3.0, g: float = GRAVITY_MPS2, axes: Sequence[bool] = (True, True, True),
                 drag_adapt_radps: float = 0.0, drag_limit_n_per_mps: float = 5.0, speed_ref_mps: float = 1.0,
                 kernels=None):
        """``kernels``: the compiled :mod:`nrd.control.kernels` (:func:`nrd.control.compiled.kernels`) to run each
        measurement as :func:`~nrd.control.kernels.observer_step`, or None for the plain-Python reference (the same
        expressions in the same order: tests/unit/test_disturbance_drag.py)."""
        if not bandwidth_radps > 0.0:
            raise ValueError(f"bandwidth_radps must be > 0, got {bandwidth_radps}")
        if not mass_kg > 0.0:
            raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
        self.l1 = 2.0 * bandwidth_radps
        self.l2 = bandwidth_radps * bandwidth_radps
        self.inv_m = 1.0 / mass_kg
        self.drag = tuple(float(d) * self.inv_m for d in drag_n_per_mps)
        self.limit = float(limit_mps2)
        self.g = float(g)
        self.base_drag = tuple(float(d) for d in drag_n_per_mps[:3])
        self.mass_kg = float(mass_kg)
        self.gamma_d = (drag_adapt_radps * self.mass_kg / speed_ref_mps) ** 2 if drag_adapt_radps > 0.0 else 0.0
        self.drag_lo = tuple(-d for d in self.base_drag)
        self.drag_hi = (float(drag_limit_n_per_mps),) * 3
        self.delta = [0.0, 0.0, 0.0]  #: dD (N/(m/s)): the drag the model misses, per axis (drag_adapt_radps > 0)
        self.axes = tuple(bool(a) for a in axes)
        if len(self.axes) != 3:
            raise ValueError(f"axes must be 3 booleans (x, y, z), got {axes}")
        self.v_hat = None
        self.d_hat = [0.0, 0.0, 0.0]
        self._step = getattr(kernels, "observer_step", None)
        if self._step is not None:
            self._par = np.array([self.l1, self.l2, self.limit, self.inv_m, self.g, *(float(a) for a in self.axes),
                                  self.gamma_d, *self.base_drag, *self.drag_lo, *self.drag_hi], dtype=float)

    @property
    def drag_n_per_mps(self) -> tuple[float, float, float]:
        """The drag to predict with: the model's plus dD (N/(m/s), NED axes)."""
        return tuple(b + d for b, d in zip(self.base_drag, self.delta))

    def reset(self) -> None:
        self.v_hat = None
        self.d_hat = [0.0, 0.0, 0.0]
        self.delta = [0.0, 0.0, 0.0]
        self.drag = tuple(d / self.mass_kg for d in self.base_drag)

    def model_acceleration(self, v, roll: float, pitch: float, yaw: float, thrust_n: float) -> list[float]:
        """a_m = g e3 - (F/m) R e3 - (D/m) v (Z-Y-X body z axis as :func:`nrd.core.frames.body_z_ned_from_euler`)."""
        sf, cf, st, ct, sp, cp = (math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch),
                                  math.sin(yaw), math.cos(yaw))
        a = thrust_n * self.inv_m
        z = (cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf)
        return [-a * z[0] - self.drag[0] * v[0], -a * z[1] - self.drag[1] * v[1],
                self.g - a * z[2] - self.drag[2] * v[2]]

    def update(self, v, roll: float, pitch: float, yaw: float, thrust_n: float, dt_s: float,
               adapt_drag: bool = True) -> list[float]:
        """One step with the measured velocity ``v`` (NED); returns d_hat.  ``adapt_drag=False`` holds dD."""
        v = [float(c) for c in v[:3]]
        if self.v_hat is None or not dt_s > 0.0:
            self.v_hat = v
            return list(self.d_hat)
        if self._step is not None:
            st = np.array([*self.v_hat, *self.d_hat, *self.delta, *self.drag], dtype=float)
            self._step(st, self._par, v[0], v[1], v[2], float(roll), float(pitch), float(yaw), float(thrust_n),
                       float(dt_s), bool(self.gamma_d > 0.0 and adapt_drag))
            w = st.tolist()
            self.v_hat, self.d_hat = w[0:3], w[3:6]
            if self.gamma_d > 0.0 and adapt_drag:
                self.delta, self.drag = w[6:9], tuple(w[9:12])
            return w[3:6]
        a_m = self.model_acceleration(v, roll, pitch, yaw, thrust_n)
        innov = [vi - vh for vi, vh in zip(v, self.v_hat)]
        self.v_hat = [vh + dt_s * (am + dh + self.l1 * e) for vh, am, dh, e in zip(self.v_hat, a_m, self.d_hat, innov)]
        rate = [self.l2 * e if on else 0.0 for e, on in zip(innov, self.axes)]
        lim = self.limit
        ones = (1.0, 1.0, 1.0)
        limited = box_limited_rate(self.d_hat, rate, (-lim,) * 3, (lim,) * 3, 1.0 / dt_s, ones, dt_s)
        self.d_hat = [d + dt_s * r for d, r in zip(self.d_hat, limited)]
        if self.gamma_d > 0.0 and adapt_drag:
            rate_d = [-self.gamma_d * vi * self.inv_m * e if on else 0.0 for vi, e, on in zip(v, innov, self.axes)]
            lim_d = box_limited_rate(self.delta, rate_d, self.drag_lo, self.drag_hi, 1.0 / dt_s, ones, dt_s)
            self.delta = [min(max(x + dt_s * r, lo), hi)
                          for x, r, lo, hi in zip(self.delta, lim_d, self.drag_lo, self.drag_hi)]
            self.drag = tuple(d * self.inv_m for d in self.drag_n_per_mps)
        return list(self.d_hat)
