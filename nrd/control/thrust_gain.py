"""Thrust-gain estimator: the plant's acceleration per newton of commanded thrust, relative to the model's.  Pure.

A mass error, a thrust-curve error or a weak battery scale every component of the thrust's acceleration by one
factor k (plant) against the controller's model: a = g e3 - k (F / m) b - (D / m) v, with F the thrust sent
(N, the controller's thrust model), b the body z axis in NED (R e3; the thrust acts along -b), m the model's
mass.  An additive acceleration estimate (:mod:`nrd.control.disturbance`) sees that factor as a disturbance
that turns with the attitude (on the horizontal circle: a 2 rad/s rotating one, which a 2 rad/s observer
tracks with a large phase error); estimating k itself removes it in every direction at once, the way PX4's
hover-thrust estimator (MPC_USE_HTE, mc_hover_thrust_estimator) removes a hover-throttle error.

Adaptive observer on the measured vertical velocity v_z (NED down), with e = v_z - v_hat:

    v_hat' = g - k_hat (F / m) b_z - (D_z / m) v_z + l1 e
    k_hat' = -gamma (F / m) b_z e

(gradient of the prediction error along d a_z / d k = -(F / m) b_z).  Vertical only: k is as observable there
(the weight balance at hover, the thrust's changes in flight) and the horizontal residual belongs to the
disturbance observer (:mod:`nrd.control.disturbance`, x and y).  Along all of b, a steady wind's force, which this
model lacks, leaves a horizontal e = d / l1 that b_x e_x turns into a drift of k_hat on every tilted stretch (real
PX4 SITL, 3 m/s wind, horizontal circle: 0.021 m with the full projection; sitl_mock 0.019 -> 0.008 m vertical-only).  With k_tilde = k - k_hat the error obeys, along
b at hover (F / m = g / k_hat ~ g): e' = -l1 e - g k_tilde, k_tilde' = gamma g e, i.e. s^2 + l1 s + gamma g^2 = 0:
both poles at -w (bandwidth w rad/s) for l1 = 2 w, gamma = w^2 / g^2.  A constant k is estimated without bias.
Forward Euler with the measured interval (w dt << 1); k_hat kept within 1 +- ``limit`` by the box barrier of
:func:`nrd.control.barriers.box_limited_rate`.

The controller then sends F = u / k_hat for its model-units thrust u, so the plant sees k / k_hat u -> u: its
model is right again, on every horizon of its schedule.  Adapt only in the air (on the ground the thrust does
not accelerate the vehicle and k_hat would run to its bound): :meth:`ThrustGainEstimator.update` with
``adapt=False`` holds k_hat and keeps v_hat on the measurement.
"""

from __future__ import annotations

from typing import Sequence

from nrd.control.barriers import box_limited_rate
from nrd.core.frames import GRAVITY_MPS2, body_z_ned_from_euler

__all__ = ["ThrustGainEstimator"]


class ThrustGainEstimator:
    """k_hat (plant thrust gain / model's) from velocity, attitude and the thrust sent (module docstring)."""

    def __init__(self, bandwidth_radps: float, mass_kg: float, drag_n_per_mps: Sequence[float] = (0.0, 0.0, 0.0),
                 limit: float = 0.3, g: float = GRAVITY_MPS2, kernels=None):
        """``kernels``: the compiled :mod:`nrd.control.kernels` (:func:`nrd.control.compiled.kernels`) to run each
        adapting measurement as :func:`~nrd.control.kernels.thrust_gain_step`, or None for the plain-Python
        reference (the same expressions in the same order: tests/unit/test_thrust_gain.py)."""
        for name, value, ok in (("bandwidth_radps", bandwidth_radps, bandwidth_radps > 0.0),
                                ("mass_kg", mass_kg, mass_kg > 0.0), ("limit", limit, 0.0 < limit < 1.0)):
            if not ok:
                raise ValueError(f"{name} must be {'in (0, 1)' if name == 'limit' else '> 0'}, got {value}")
        self.l1 = 2.0 * bandwidth_radps
        self.gamma = bandwidth_radps * bandwidth_radps / (g * g)
        self.inv_m = 1.0 / mass_kg
        self.drag = tuple(float(d) * self.inv_m for d in drag_n_per_mps)
        self.limit = float(limit)
        self.g = float(g)
        self.v_hat = None
        self.k_hat = 1.0
        self._step = getattr(kernels, "thrust_gain_step", None)

    def reset(self, k_hat: float = 1.0) -> None:
        self.v_hat = None
        self.k_hat = float(k_hat)

    def update(self, v: Sequence[float], roll: float, pitch: float, yaw: float, thrust_sent_n: float, dt: float,
               adapt: bool = True) -> float:
        """k_hat after a velocity measurement ``v`` (NED m/s) at attitude (Z-Y-X rad) with ``thrust_sent_n`` (N)
        acting since the last one, ``dt`` s ago."""
        v = [float(x) for x in v[:3]]
        if self.v_hat is None or not dt > 0.0:
            self.v_hat = v
            return self.k_hat
        if not adapt:
            self.v_hat = v
            return self.k_hat
        if self._step is not None:
            vh2, self.k_hat = self._step(v[2], float(roll), float(pitch), float(thrust_sent_n), float(dt),
                                         float(self.v_hat[2]), float(self.k_hat), self.inv_m, self.g, self.drag[2],
                                         self.l1, self.gamma, self.limit)
            self.v_hat = [v[0], v[1], vh2]
            return self.k_hat
        bz = body_z_ned_from_euler(roll, pitch, yaw)[2]  # the thrust acts along -b
        f = float(thrust_sent_n) * self.inv_m
        e = v[2] - self.v_hat[2]
        a = self.g - self.k_hat * f * bz - self.drag[2] * v[2]
        self.v_hat = [v[0], v[1], self.v_hat[2] + dt * (a + self.l1 * e)]
        rate = -self.gamma * f * bz * e
        lo, hi = 1.0 - self.limit, 1.0 + self.limit
        limited = box_limited_rate([self.k_hat], [rate], (lo,), (hi,), 1.0 / dt, (1.0,), dt)
        self.k_hat = min(max(self.k_hat + dt * limited[0], lo), hi)
        return self.k_hat
