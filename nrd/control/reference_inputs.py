"""The reference's own input profile u_ref(t) = [thrust_n, p, q, r], tabulated for the NR variants.

u_ref comes from differential flatness of the predictor's model (with linear
drag D, ``m v' = ... - D v``, the thrust also supplies D v: flatness is applied
to a + D v / m and j + D a / m):

* ``nonlinear`` -- :func:`nrd.trajectories.flatness.flat_inputs_batch` (thrust
  m |g e3 - a|, body rates from jerk and yaw rate);
* ``linear`` -- the flatness of the paper's hover linearization
  (:mod:`nrd.control.linear_predictor`: vx' = -g pitch, vy' = g roll,
  vz' = g - F/m, angles' = rates):  F = m (g - a_z), p = j_y / g, q = -j_x / g,
  r = yaw', with the jerk in the reference's heading frame (rotated by -yaw: the
  predictor is heading-aligned; the identity at yaw 0).  With it the linear model
  follows a constant-heading reference exactly.

``gravity_mps2`` is the model's g (:attr:`nrd.control.nr_flow.NRConfig.gravity_mps2`).

The reference is sampled on an absolute time grid of ``grid_s`` (default
10 ms), a chunk at a time, and linearly interpolated (error <= (w grid)^2 / 8 of
the amplitude, 2e-4 at w = 4 rad/s).  The table creeps ahead a row or two per
call (plain floats), so no tick pays for a large block.  A reference that changes
at run time (the mission's hold / return) bumps its ``version``; the table is then
rebuilt.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories.base import output_at
from nrd.trajectories.flatness import flat_inputs_batch

__all__ = ["ReferenceInputs", "linear_flat_inputs"]

_SCALAR_ROWS = 4  # at most this many new rows: plain floats (a numpy batch costs ~50 us whatever its size)
_AHEAD = 32  # rows the table keeps ahead of the latest request
_FREE_FALL = ("the reference is in free fall (|g e3 - a| = 0): its thrust direction is undefined; "
              "slow the trajectory down")


def linear_flat_inputs(acc_ned, jerk_ned, yaw_rate, mass_kg: float, g: float = GRAVITY_MPS2,
                       yaw=0.0) -> np.ndarray:
    """(N, 4) inputs of the hover-linear model that reproduce the reference (module docstring);
    ``yaw`` (rad, scalar or (N,)): the reference's heading, the frame of the jerk."""
    a = np.atleast_2d(np.asarray(acc_ned, dtype=float))
    j = np.atleast_2d(np.asarray(jerk_ned, dtype=float))
    cy, sy = np.cos(yaw), np.sin(yaw)
    out = np.empty((a.shape[0], 4))
    out[:, 0] = mass_kg * (g - a[:, 2])
    out[:, 1] = (cy * j[:, 1] - sy * j[:, 0]) / g
    out[:, 2] = -(cy * j[:, 0] + sy * j[:, 1]) / g
    out[:, 3] = np.asarray(yaw_rate, dtype=float)
    return out


class ReferenceInputs:
    """u_ref(t) of a reference (anything with ``sample(t) -> RefSample``) for one model and mass."""

    def __init__(self, reference, mass_kg: float, model: str = "nonlinear", grid_s: float = 0.01,
                 drag_n_per_mps: Sequence[float] = (0.0, 0.0, 0.0), gravity_mps2: float = GRAVITY_MPS2):
        if model not in ("linear", "nonlinear"):
            raise ValueError(f"model must be 'linear' or 'nonlinear', got {model!r}")
        if not mass_kg > 0.0:
            raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
        if not grid_s > 0.0:
            raise ValueError(f"grid_s must be > 0, got {grid_s}")
        if not (math.isfinite(gravity_mps2) and gravity_mps2 > 0.0):
            raise ValueError(f"gravity_mps2 must be finite and > 0, got {gravity_mps2}")
        self.g = float(gravity_mps2)
        self.reference = reference
        self.mass_kg = float(mass_kg)
        self.model = model
        self.grid_s = float(grid_s)
        self.drag_per_kg = np.asarray(drag_n_per_mps, dtype=float) / self.mass_kg
        self._drag_floats = tuple(float(v) for v in self.drag_per_kg)
        self._reset()

    def _reset(self) -> None:
        self._version = getattr(self.reference, "version", 0)
        self._k0 = None  # grid index of row 0
        self._buf = np.zeros((256, 7))  # rows: u_ref (4), reference velocity NED (3); capacity doubles
        self._n = 0

    def _inputs_of(self, times) -> np.ndarray:
        """(N, 7) rows for ``times``: a few rows in plain floats (each tick), many with numpy."""
        if len(times) <= _SCALAR_ROWS:
            return np.array([self._row(float(t)) for t in times]).reshape(len(times), 7)
        stacks = [self.reference.sample(float(t)) for t in times]
        vel = np.array([s.vel_ned_mps for s in stacks], dtype=float)
        acc = np.array([s.acc_ned_mps2 for s in stacks], dtype=float)
        jerk = np.array([s.jerk_ned_mps3 for s in stacks], dtype=float)
        yaw_rate = np.array([s.yaw_rate_radps for s in stacks], dtype=float)
        # linear drag m v' = ... - D v: the thrust must also supply D v, i.e. a -> a + D v / m, j -> j + D a / m
        acc_t = acc + self.drag_per_kg * vel
        jerk_t = jerk + self.drag_per_kg * acc
        yaw = np.array([s.yaw_rad for s in stacks], dtype=float)
        if self.model == "linear":
            return np.column_stack([linear_flat_inputs(acc_t, jerk_t, yaw_rate, self.mass_kg, self.g, yaw), vel])
        fb = flat_inputs_batch(acc_t, jerk_t, yaw, yaw_rate, self.mass_kg, gravity_mps2=self.g)
        out = np.column_stack([fb.thrust_n, fb.rates_frd_radps])
        if not np.all(np.isfinite(out)):
            raise ValueError(_FREE_FALL)
        return np.column_stack([out, vel])

    def _row(self, t: float) -> list[float]:
        """One row in plain floats: the same maps as the batch path (module docstring and
        :mod:`nrd.trajectories.flatness`), for the one or two rows a tick adds."""
        stack_of = getattr(self.reference, "derivative_stack", None)
        if stack_of is not None:  # the (5, 4) stack as plain floats: no RefSample, no numpy scalars
            S = stack_of(t).tolist()
            v, a, j, psi, dpsi = S[1], S[2], S[3], S[0][3], S[1][3]
        else:
            s = self.reference.sample(t)
            v, a, j = s.vel_ned_mps.tolist(), s.acc_ned_mps2.tolist(), s.jerk_ned_mps3.tolist()
            psi, dpsi = float(s.yaw_rad), float(s.yaw_rate_radps)
        d = self._drag_floats
        ax, ay, az = a[0] + d[0] * v[0], a[1] + d[1] * v[1], a[2] + d[2] * v[2]
        jx, jy, jz = j[0] + d[0] * a[0], j[1] + d[1] * a[1], j[2] + d[2] * a[2]
        g, m = self.g, self.mass_kg
        if self.model == "linear":
            cy, sy = math.cos(psi), math.sin(psi)  # the jerk in the heading frame
            return [m * (g - az), (cy * jy - sy * jx) / g, -(cy * jx + sy * jy) / g, dpsi,
                    float(v[0]), float(v[1]), float(v[2])]
        ux, uy, uz = -ax, -ay, g - az
        n = math.sqrt(ux * ux + uy * uy + uz * uz)
        if not n > 1e-9:
            raise ValueError(_FREE_FALL)
        zx, zy, zz = ux / n, uy / n, uz / n
        zj = zx * jx + zy * jy + zz * jz
        dzx, dzy, dzz = -(jx - zx * zj) / n, -(jy - zy * zj) / n, -(jz - zz * zj) / n
        cy, sy = math.cos(psi), math.sin(psi)
        zpx, zpy = cy * zx + sy * zy, -sy * zx + cy * zy
        roll = math.atan2(-zpy, math.hypot(zpx, zz))
        pitch = math.atan2(zpx, zz)
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        q = cy * cp * dzx + sy * cp * dzy - sp * dzz
        p = -((cy * sp * sr - sy * cr) * dzx + (sy * sp * sr + cy * cr) * dzy + cp * sr * dzz)
        r = (dpsi * cp - q * sr) / cr
        return [m * n, p, q, r, float(v[0]), float(v[1]), float(v[2])]

    def _append(self, rows: np.ndarray) -> None:
        need = self._n + rows.shape[0]
        if need > self._buf.shape[0]:
            grown = np.zeros((max(need, 2 * self._buf.shape[0]), 7))
            grown[: self._n] = self._buf[: self._n]
            self._buf = grown
        self._buf[self._n: need] = rows
        self._n = need

    def _ensure(self, k_lo: int, k_hi: int) -> None:
        """Rows for grid indices k_lo..k_hi (inclusive) exist, and the table creeps ahead of them.

        The first call (and one after the reference changed) builds the rows at once;
        after that each call adds what it needs plus one row, up to ``_AHEAD`` rows
        ahead, so no tick pays for a large block (a batch of 16 rows was tried, issue #27: the rows' trajectory
        samples dominate, so it saved < 1 us a tick on average and made every 16th tick 300 us).
        """
        if getattr(self.reference, "version", 0) != self._version:
            self._reset()
        if self._k0 is None or k_lo < self._k0:
            self._reset()
            self._k0 = k_lo
            self._append(self._inputs_of(self.grid_s * np.arange(k_lo, k_hi + 1)))
            return
        have = self._k0 + self._n - 1
        if k_hi > have:
            self._append(self._inputs_of(self.grid_s * np.arange(have + 1, k_hi + 2)))
        elif have < k_hi + _AHEAD:
            self._append(self._inputs_of([self.grid_s * (have + 1)]))

    def at(self, times: Sequence[float]) -> np.ndarray:
        """(N, 4) u_ref at ``times`` (s, absolute, >= 0), linearly interpolated on the grid."""
        return self._interp(times)[:, :4]

    def rows_at(self, times: Sequence[float]) -> np.ndarray:
        """(N, 7) [thrust_n, p, q, r, vn, ve, vd] at ``times``: u_ref and the reference velocity (NED, m/s),
        interpolated as :meth:`at`."""
        return self._interp(times)

    def _interp(self, times: Sequence[float]) -> np.ndarray:
        t = np.maximum(np.asarray(times, dtype=float), 0.0)
        f = t / self.grid_s
        k = np.floor(f).astype(int)
        self._ensure(int(k.min()), int(k.max()) + 1)
        i = k - self._k0
        w = (f - k)[:, None]
        tab = self._buf
        return tab[i] * (1.0 - w) + tab[i + 1] * w

    def table_for(self, t_lo: float, t_hi: float) -> tuple[np.ndarray, int, float]:
        """(table, k0, grid_s) covering [t_lo, t_hi] (s, absolute) for a compiled lookup
        (:func:`nrd.control.kernels.rung_solve`): row i of ``table`` is the grid point k0 + i, every time in
        the span has its two rows, exactly as :meth:`rows_at` would use them.  Valid until the next call."""
        k_lo = math.floor(max(t_lo, 0.0) / self.grid_s)
        k_hi = math.floor(max(t_hi, 0.0) / self.grid_s)
        self._ensure(k_lo, k_hi + 1)
        return self._buf, self._k0, self.grid_s

    def output_at(self, t: float) -> list[float]:
        """r(t) = [x, y, z, yaw] of the reference (sampled, not tabulated; its position alone where the
        reference has ``output_at``: :func:`nrd.trajectories.base.output_at`, the same numbers)."""
        return list(output_at(self.reference, max(0.0, float(t))))

    def output_rate_at(self, t: float) -> list[float]:
        """r'(t) = [vx, vy, vz, yaw rate] of the reference (sampled)."""
        s = self.reference.sample(max(0.0, float(t)))
        return [float(s.vel_ned_mps[0]), float(s.vel_ned_mps[1]), float(s.vel_ned_mps[2]), float(s.yaw_rate_radps)]

    def at1(self, t: float) -> list[float]:
        """u_ref(t) as a list."""
        return self.at([t])[0].tolist()

