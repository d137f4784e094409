"""Dense sampling of a trajectory into arrays, and the analysis window used by
:mod:`~nrd.trajectories.registry` (describe) and :mod:`~nrd.trajectories.feasibility`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories import _checks
from nrd.trajectories.base import Trajectory
from nrd.trajectories.flatness import FlatBatch, flat_inputs_batch

__all__ = ["SampledTrajectory", "sample_trajectory", "analysis_window", "period_label"]

#: Window length (s) used for a trajectory with neither a period nor a duration (e.g. hover).
_STATIC_WINDOW_S = 1.0


@dataclass(frozen=True)
class SampledTrajectory:
    """``stack[i]`` is the (5, 4) derivative stack (see RefSample.stack) at ``t_s[i]``; flat inputs for mass 1 kg."""

    t_s: np.ndarray
    stack: np.ndarray
    flat: FlatBatch

    @property
    def speed_mps(self) -> np.ndarray:
        return np.linalg.norm(self.stack[:, 1, :3], axis=1)

    @property
    def acc_mps2(self) -> np.ndarray:
        return np.linalg.norm(self.stack[:, 2, :3], axis=1)

    @property
    def rate_radps(self) -> np.ndarray:
        """Angular speed |w| of the body (rad/s)."""
        return np.linalg.norm(self.flat.rates_frd_radps, axis=1)


def analysis_window(traj: Trajectory, t_end_s: float | None = None, *, after_ramp: bool = False) -> tuple[float, float]:
    """(t0, t1) covering the ramp plus one repeat period, or the whole duration.

    ``after_ramp``: start at the end of the ramp (one clean period).  A
    trajectory with neither period nor duration gets a 1 s window.
    """
    ramp = float(getattr(traj, "ramp_s", 0.0) or 0.0)
    if t_end_s is not None:
        end = _checks.positive(t_end_s, "t_end_s", "s")
    elif traj.duration_s is not None:
        end = float(traj.duration_s)
    elif traj.period_s is not None:
        end = ramp + float(traj.period_s)
    else:
        end = ramp + _STATIC_WINDOW_S
    return (min(ramp, end) if after_ramp else 0.0), end


def sample_trajectory(traj: Trajectory, t0_s: float, t1_s: float, dt_s: float = 0.005,
                      gravity_mps2: float = GRAVITY_MPS2) -> SampledTrajectory:
    """Sample ``traj`` on ``t0, t0 + dt, ..., t1`` (t1 included); flat inputs under gravity ``gravity_mps2``."""
    dt = _checks.positive(dt_s, "dt_s", "s")
    t0 = _checks.non_negative(t0_s, "t0_s", "s")
    t1 = _checks.finite(t1_s, "t1_s")
    if t1 < t0:
        raise ValueError(f"sampling window ends ({t1:g} s) before it starts ({t0:g} s); pass t1_s >= t0_s")
    n = int(math.floor((t1 - t0) / dt + 1e-9)) + 1
    if n > 5_000_000:
        raise ValueError(f"{n} samples requested ({t1 - t0:g} s at dt_s={dt:g} s); use a larger dt_s")
    t = t0 + dt * np.arange(n)
    if t[-1] < t1 - 1e-12:
        t = np.append(t, t1)
    f = getattr(traj, "derivative_stack", None)
    if f is not None:
        stack = np.array([f(float(ti)) for ti in t])
    else:
        stack = np.array([traj.sample(float(ti)).stack() for ti in t])
    flat = flat_inputs_batch(stack[:, 2, :3], stack[:, 3, :3], stack[:, 0, 3], stack[:, 1, 3], 1.0,
                             gravity_mps2=gravity_mps2)
    return SampledTrajectory(t, stack, flat)


def period_label(traj: Trajectory) -> str:
    """'period 3.14 s', 'duration 12.00 s' or 'static' for messages."""
    p = getattr(traj, "base_period_s", None) or traj.period_s
    if p is not None:
        return f"period {p:.2f} s"
    if traj.duration_s is not None:
        return f"duration {traj.duration_s:.2f} s"
    return "static"
