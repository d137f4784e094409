"""The reference's own input profile u_ref(t) = [thrust_n, p, q, r], tabulated for the NR variants.

u_ref comes from differential flatness of the predictor's model (with linear
drag D, ``m v' = ... - D v``, the thrust also supplies D v: flatness is applied
to a + D v / m and j + D a / m):

* ``nonlinear`` -- :func:`nrd.trajectories.flatness.flat_inputs_batch` (thrust
  m |g e3 - a|, body rates from jerk and yaw rate);
* ``linear`` -- the flatness of the paper's hover linearization
  (:mod:`nrd.control.linear_predictor`: vx' = -g pitch, vy' = g roll,
  vz' = g - F/m, angles' = rates):  F = m (g - a_z), p = j_y / g, q = -j_x / g,
  r = yaw'.  With it the linear model follows the reference exactly.

The reference is sampled on an absolute time grid of ``grid_s`` (default
10 ms), a chunk at a time, and linearly interpolated (error <= (w grid)^2 / 8 of
the amplitude, 2e-4 at w = 4 rad/s).  A reference that changes at run time (the
mission's hold / return) bumps its ``version``; the table is then rebuilt.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from nrd.frames import GRAVITY_MPS2
from nrd.trajectories.flatness import flat_inputs_batch

__all__ = ["ReferenceInputs", "linear_flat_inputs"]

_CHUNK = 64


def linear_flat_inputs(acc_ned, jerk_ned, yaw_rate, mass_kg: float, g: float = GRAVITY_MPS2) -> np.ndarray:
    """(N, 4) inputs of the hover-linear model that reproduce the reference (module docstring)."""
    a = np.atleast_2d(np.asarray(acc_ned, dtype=float))
    j = np.atleast_2d(np.asarray(jerk_ned, dtype=float))
    out = np.empty((a.shape[0], 4))
    out[:, 0] = mass_kg * (g - a[:, 2])
    out[:, 1] = j[:, 1] / g
    out[:, 2] = -j[:, 0] / g
    out[:, 3] = np.asarray(yaw_rate, dtype=float)
    return out


class ReferenceInputs:
    """u_ref(t) of a reference (anything with ``sample(t) -> RefSample``) for one model and mass."""

    def __init__(self, reference, mass_kg: float, model: str = "nonlinear", grid_s: float = 0.01,
                 drag_n_per_mps: Sequence[float] = (0.0, 0.0, 0.0)):
        if model not in ("linear", "nonlinear"):
            raise ValueError(f"model must be 'linear' or 'nonlinear', got {model!r}")
        if not mass_kg > 0.0:
            raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
        if not grid_s > 0.0:
            raise ValueError(f"grid_s must be > 0, got {grid_s}")
        self.reference = reference
        self.mass_kg = float(mass_kg)
        self.model = model
        self.grid_s = float(grid_s)
        self.drag_per_kg = np.asarray(drag_n_per_mps, dtype=float) / self.mass_kg
        self._reset()

    def _reset(self) -> None:
        self._version = getattr(self.reference, "version", 0)
        self._k0 = None  # grid index of row 0
        self._table = np.zeros((0, 7))  # u_ref (4), reference velocity NED (3)

    def _inputs_of(self, times: np.ndarray) -> np.ndarray:
        stacks = [self.reference.sample(float(t)) for t in times]
        vel = np.array([s.vel_ned_mps for s in stacks], dtype=float)
        acc = np.array([s.acc_ned_mps2 for s in stacks], dtype=float)
        jerk = np.array([s.jerk_ned_mps3 for s in stacks], dtype=float)
        yaw_rate = np.array([s.yaw_rate_radps for s in stacks], dtype=float)
        # linear drag m v' = ... - D v: the thrust must also supply D v, i.e. a -> a + D v / m, j -> j + D a / m
        acc_t = acc + self.drag_per_kg * vel
        jerk_t = jerk + self.drag_per_kg * acc
        if self.model == "linear":
            return np.column_stack([linear_flat_inputs(acc_t, jerk_t, yaw_rate, self.mass_kg), vel])
        yaw = np.array([s.yaw_rad for s in stacks], dtype=float)
        fb = flat_inputs_batch(acc_t, jerk_t, yaw, yaw_rate, self.mass_kg)
        out = np.column_stack([fb.thrust_n, fb.rates_frd_radps])
        if not np.all(np.isfinite(out)):
            raise ValueError("the reference is in free fall (|g e3 - a| = 0): its thrust direction is undefined; "
                             "slow the trajectory down")
        return np.column_stack([out, vel])

    def _ensure(self, k_lo: int, k_hi: int) -> None:
        """Rows for grid indices k_lo..k_hi (inclusive) exist."""
        if getattr(self.reference, "version", 0) != self._version:
            self._reset()
        if self._k0 is None or k_lo < self._k0:
            k0 = k_lo
            self._table = self._inputs_of(self.grid_s * np.arange(k0, k_hi + _CHUNK + 1))
            self._k0 = k0
            return
        have = self._k0 + self._table.shape[0] - 1
        if k_hi > have:
            new = np.arange(have + 1, k_hi + _CHUNK + 1)
            self._table = np.vstack([self._table, self._inputs_of(self.grid_s * new)])

    def at(self, times: Sequence[float]) -> np.ndarray:
        """(N, 4) u_ref at ``times`` (s, absolute, >= 0), linearly interpolated on the grid."""
        return self._interp(times)[:, :4]

    def velocities_at(self, times: Sequence[float]) -> np.ndarray:
        """(N, 3) reference velocity (NED, m/s) at ``times``, interpolated as :meth:`at`."""
        return self._interp(times)[:, 4:]

    def _interp(self, times: Sequence[float]) -> np.ndarray:
        t = np.maximum(np.asarray(times, dtype=float), 0.0)
        f = t / self.grid_s
        k = np.floor(f).astype(int)
        self._ensure(int(k.min()), int(k.max()) + 1)
        i = k - self._k0
        w = (f - k)[:, None]
        return self._table[i] * (1.0 - w) + self._table[i + 1] * w

    def output_at(self, t: float) -> list[float]:
        """r(t) = [x, y, z, yaw] of the reference (sampled, not tabulated)."""
        return self.reference.sample(max(0.0, float(t))).output.tolist()

    def at1(self, t: float) -> list[float]:
        """u_ref(t) as a list."""
        return self.at([t])[0].tolist()

