"""A trajectory placed in the room: shifted in time, turned about a vertical axis and moved.

With R = R_z(rotation) (:func:`nrd.core.frames.rotmat_from_euler` (0, 0, rotation): NED, about the down
axis, positive turns North towards East), a = ``about_ned_m``, o = ``offset_ned_m``, s = ``time_shift_s``:

    p(t)     = a + o + R (q(t + s) - a)          q: the inner position
    p^(n)(t) = R q^(n)(t + s),  n = 1..4         (R, a, o constant: exact derivatives)
    yaw(t)   = inner yaw(t + s), rates likewise  (yaw is NOT turned by the rotation)

``place`` does this to a registry trajectory inside its ramp-in (the ramp warps the placed inner), so
every vehicle starts at rest and a phase (fraction of the base period added to the shift) holds through it.
"""

from __future__ import annotations

import math

import numpy as np

from nrd.core.frames import rotmat_from_euler
from nrd.trajectories import _checks
from nrd.trajectories.base import RefSample, Trajectory, output_at
from nrd.trajectories.ramp import RampedTrajectory, _stack_of
from nrd.trajectories.sinusoid import SinusoidTrajectory

__all__ = ["PlacedTrajectory", "place", "mean_position_ned_m"]

#: midpoint samples per period where a trajectory's mean position has no closed form
_MEAN_SAMPLES = 2000


class PlacedTrajectory:
    """``inner`` shifted by ``time_shift_s``, turned by ``rotation_rad`` about ``about_ned_m`` and moved by
    ``offset_ned_m`` (module docstring).  A negative shift needs a periodic inner (it is taken modulo the
    period: the position is the same; a yaw spin counts from the non-negative shift)."""

    def __init__(self, inner: Trajectory, *, time_shift_s: float = 0.0, rotation_rad: float = 0.0,
                 about_ned_m=(0.0, 0.0, 0.0), offset_ned_m=(0.0, 0.0, 0.0), name: str | None = None):
        if not callable(getattr(inner, "sample", None)):
            raise ValueError(f"inner must be a Trajectory (with sample(t_s)), got {type(inner).__name__}")
        self.inner = inner
        shift = _checks.finite(time_shift_s, "time_shift_s")
        if shift < 0.0:
            period = inner.period_s
            if period is None:
                raise ValueError(f"time_shift_s must be >= 0 s for an aperiodic trajectory "
                                 f"({getattr(inner, 'name', 'trajectory')!r}), got {shift!r}: shift it forward")
            shift %= period
        self.time_shift_s = shift
        self.rotation_rad = _checks.finite(rotation_rad, "rotation_rad")
        self.about_ned_m = _checks.vector3(about_ned_m, "about_ned_m")
        self.offset_ned_m = _checks.vector3(offset_ned_m, "offset_ned_m")
        self.name = str(getattr(inner, "name", "trajectory") if name is None else name)
        self._R = rotmat_from_euler(0.0, 0.0, self.rotation_rad)
        self._Rt = self._R.T.copy()
        self._c = self.about_ned_m + self.offset_ned_m - self._R @ self.about_ned_m  # p = c + R q
        self._r = tuple(float(v) for v in self._R.ravel())
        self._c3 = tuple(float(v) for v in self._c)

    # the inner's periods, as a ramp's: the same wrapper properties
    period_s = RampedTrajectory.period_s
    base_period_s = RampedTrajectory.base_period_s

    @property
    def duration_s(self) -> float | None:
        d = self.inner.duration_s
        return None if d is None else max(0.0, d - self.time_shift_s)

    def derivative_stack(self, t_s: float) -> np.ndarray:
        """(5, 4) stack of [x, y, z, yaw] derivatives 0..4: the inner's at t + s, the xyz rows turned by R."""
        t = _checks.time_s(t_s)
        out = np.array(_stack_of(self.inner, t + self.time_shift_s), dtype=float)
        out[:, :3] = out[:, :3] @ self._Rt
        out[0, :3] += self._c
        return out

    def sample(self, t_s: float) -> RefSample:
        return RefSample.from_stack(self.derivative_stack(t_s))

    def output_at(self, t_s: float) -> tuple[float, float, float, float]:
        """(x, y, z, yaw) at ``t_s``: c + R q(t + s) and the inner yaw (row 0 of the stack)."""
        t = _checks.time_s(t_s)
        x, y, z, yaw = output_at(self.inner, t + self.time_shift_s)
        r, c = self._r, self._c3
        return (c[0] + r[0] * x + r[1] * y + r[2] * z,
                c[1] + r[3] * x + r[4] * y + r[5] * z,
                c[2] + r[6] * x + r[7] * y + r[8] * z,
                yaw)

    def __repr__(self) -> str:
        return (f"PlacedTrajectory({self.inner!r}, time_shift_s={self.time_shift_s:g}, "
                f"rotation_rad={self.rotation_rad:g}, offset_ned_m={self.offset_ned_m.tolist()})")


def mean_position_ned_m(traj: Trajectory) -> np.ndarray:
    """The centre: mean position over one period (closed form for sinusoids and placed ones; midpoint rule
    otherwise), over the duration if aperiodic and finite; a hover's (no terms) is its point."""
    if isinstance(traj, RampedTrajectory):
        traj = traj.inner
    if isinstance(traj, PlacedTrajectory):
        return traj._c + traj._R @ mean_position_ned_m(traj.inner)
    if isinstance(traj, SinusoidTrajectory):  # sin terms average to 0 unless omega = 0 (a constant a sin(phi))
        c = traj.center_ned_m
        for term in traj.terms:
            if term.omega_radps == 0.0:
                c[term.axis] += term.amplitude_m * math.sin(term.phase_rad)
        return c
    span = traj.period_s if traj.period_s is not None else traj.duration_s
    if span is None:
        raise ValueError(f"trajectory {getattr(traj, 'name', '?')!r} has neither a period nor a duration, so no "
                         "centre: pass about_ned_m")
    if span == 0.0:
        return np.array(traj.sample(0.0).pos_ned_m, dtype=float)
    ts = (np.arange(_MEAN_SAMPLES) + 0.5) * (span / _MEAN_SAMPLES)
    return np.mean([output_at(traj, float(t))[:3] for t in ts], axis=0)


def place(traj: Trajectory, *, time_shift_s: float = 0.0, phase: float = 0.0, rotation_rad: float = 0.0,
          offset_ned_m=(0.0, 0.0, 0.0), about_ned_m=None):
    """``traj`` placed (:class:`PlacedTrajectory`) with shift = time_shift_s + phase * base period, turned about
    ``about_ned_m`` (None: its centre, :func:`mean_position_ned_m`).  A RampedTrajectory keeps its ramp:
    ``RampedTrajectory(PlacedTrajectory(traj.inner, ...), traj.ramp_s)``."""
    ramp = traj.ramp_s if isinstance(traj, RampedTrajectory) else None
    inner = traj.inner if ramp is not None else traj
    if not callable(getattr(inner, "sample", None)):
        raise ValueError(f"traj must be a Trajectory (with sample(t_s)), got {type(inner).__name__}")
    shift = _checks.finite(time_shift_s, "time_shift_s")
    phase = _checks.finite(phase, "phase")
    if phase != 0.0:
        base = getattr(inner, "base_period_s", inner.period_s)
        if base is None:
            raise ValueError(f"phase={phase:g} needs a periodic trajectory; {getattr(inner, 'name', '?')!r} has no "
                             "period: use time_shift_s (s) instead, or phase=0")
        shift += phase * base
    about = mean_position_ned_m(inner) if about_ned_m is None else about_ned_m
    placed = PlacedTrajectory(inner, time_shift_s=shift, rotation_rad=rotation_rad, about_ned_m=about,
                              offset_ned_m=offset_ned_m)
    return placed if ramp is None else RampedTrajectory(placed, ramp)
