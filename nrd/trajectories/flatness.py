"""Differential flatness of the quadrotor (point mass with attitude), NED world / FRD body.

Model: ``m a = m g e3 - F R e3`` (R body -> world, F > 0 along -body z).
From acceleration a, jerk j, yaw psi and yaw rate psi' (Mellinger & Kumar,
ICRA 2011, "Minimum snap trajectory generation and control for quadrotors",
Sec. III, rewritten for NED/FRD and Z-Y-X Euler angles):

    u = g e3 - a,   F = m |u|,   z_b = R e3 = u / |u|
    dF/dt   = -m z_b . j
    dz_b/dt = -(j - z_b (z_b . j)) / |u|
    (q, -p, 0) = R^T dz_b/dt          (since dR/dt = R [w]x and w x e3 = (q, -p, 0))
    r = (psi' cos(theta) - q sin(phi)) / cos(phi)   (Z-Y-X: psi' = (q sin phi + r cos phi) / cos theta)

Roll and pitch come from z_b seen in the yaw-rotated frame,
``Rz(psi)^T z_b = (sin th cos ph, -sin ph, cos th cos ph)``:
``phi = atan2(-z'_y, hypot(z'_x, z'_z))``, ``theta = atan2(z'_x, z'_z)``.
This keeps the Z-Y-X yaw of R exactly equal to the reference yaw (the
Mellinger-Kumar choice ``y_b ~ z_b x (cos psi, sin psi, 0)`` does not: its
Euler yaw drifts from psi when the vehicle is tilted about both axes).
Singular at free fall (|u| = 0) and at roll = +-90 deg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories import _checks
from nrd.trajectories.base import RefSample

__all__ = ["FlatInputs", "FlatBatch", "flat_inputs", "flat_inputs_batch", "flat_thrust_rate"]

#: Below this |g e3 - a| (m/s^2) the thrust direction is undefined (free fall).
_FREE_FALL_MPS2 = 1e-9


class FlatInputs(NamedTuple):
    """Feedforward inputs at one instant: unpacks as ``thrust, rates, roll, pitch, yaw``."""

    thrust_n: float
    rates_frd_radps: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True)
class FlatBatch:
    """Flat outputs -> inputs for N instants (arrays of length N; rates (N, 3)).

    Entries are NaN (attitude, rates) where the reference is in free fall.
    """

    thrust_n: np.ndarray
    thrust_rate_nps: np.ndarray
    rates_frd_radps: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    tilt_rad: np.ndarray


def flat_inputs_batch(acc_ned_mps2, jerk_ned_mps3, yaw_rad, yaw_rate_radps, mass_kg: float,
                      gravity_mps2: float = GRAVITY_MPS2) -> FlatBatch:
    """Vectorized flatness map (module docstring) for arrays acc, jerk (N, 3) and yaw, yaw rate (N,);
    ``gravity_mps2``: the model's g (default standard gravity)."""
    m = _checks.positive(mass_kg, "mass_kg", "kg")
    a = np.atleast_2d(np.asarray(acc_ned_mps2, dtype=float))
    j = np.atleast_2d(np.asarray(jerk_ned_mps3, dtype=float))
    psi = np.atleast_1d(np.asarray(yaw_rad, dtype=float))
    dpsi = np.atleast_1d(np.asarray(yaw_rate_radps, dtype=float))
    if a.shape[-1] != 3 or j.shape != a.shape or psi.shape != a.shape[:-1] or dpsi.shape != psi.shape:
        raise ValueError(
            f"flat_inputs_batch needs acc and jerk of shape (N, 3) and yaw, yaw rate of shape (N,); "
            f"got {a.shape}, {j.shape}, {psi.shape}, {dpsi.shape}"
        )
    u = -a
    u[:, 2] += gravity_mps2
    n = np.linalg.norm(u, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        n_safe = np.where(n > _FREE_FALL_MPS2, n, np.nan)
        z = u / n_safe[:, None]
        zj = np.einsum("ij,ij->i", z, j)
        dz = -(j - z * zj[:, None]) / n_safe[:, None]
        cy, sy = np.cos(psi), np.sin(psi)
        zx = cy * z[:, 0] + sy * z[:, 1]
        zy = -sy * z[:, 0] + cy * z[:, 1]
        roll = np.arctan2(-zy, np.hypot(zx, z[:, 2]))
        pitch = np.arctan2(zx, z[:, 2])
        cr, sr = np.cos(roll), np.sin(roll)
        cp, sp = np.cos(pitch), np.sin(pitch)
        xb = np.stack([cy * cp, sy * cp, -sp], axis=1)
        yb = np.stack([cy * sp * sr - sy * cr, sy * sp * sr + cy * cr, cp * sr], axis=1)
        q = np.einsum("ij,ij->i", xb, dz)
        p = -np.einsum("ij,ij->i", yb, dz)
        r = (dpsi * cp - q * sr) / cr
        tilt = np.arccos(np.clip(z[:, 2], -1.0, 1.0))
    return FlatBatch(
        thrust_n=m * n,
        thrust_rate_nps=-m * zj,
        rates_frd_radps=np.stack([p, q, r], axis=1),
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=psi.copy(),
        tilt_rad=tilt,
    )


def _batch_of(sample: RefSample, mass_kg: float) -> FlatBatch:
    if not isinstance(sample, RefSample):
        raise ValueError(f"sample must be a RefSample (from Trajectory.sample(t)), got {type(sample).__name__}")
    fb = flat_inputs_batch(
        sample.acc_ned_mps2, sample.jerk_ned_mps3, sample.yaw_rad, sample.yaw_rate_radps, mass_kg
    )
    if not math.isfinite(fb.roll_rad[0]):
        raise ValueError(
            f"reference acceleration {np.asarray(sample.acc_ned_mps2).tolist()} m/s^2 equals gravity (free fall): "
            "the thrust direction is undefined; slow the trajectory down"
        )
    return fb


def flat_inputs(sample: RefSample, mass_kg: float) -> FlatInputs:
    """(thrust_n > 0, body rates FRD (p, q, r) rad/s, roll, pitch, yaw rad) of one reference sample.

    yaw is the reference yaw as given (unwrapped).
    """
    fb = _batch_of(sample, mass_kg)
    return FlatInputs(
        float(fb.thrust_n[0]),
        fb.rates_frd_radps[0],
        float(fb.roll_rad[0]),
        float(fb.pitch_rad[0]),
        float(fb.yaw_rad[0]),
    )


def flat_thrust_rate(sample: RefSample, mass_kg: float) -> float:
    """dF/dt = -m z_b . j (N/s): d|u|/dt = u . du/dt / |u| with du/dt = -j."""
    return float(_batch_of(sample, mass_kg).thrust_rate_nps[0])
