"""Named reference trajectories with the paper's default sizes (NED, z down, w = 2 pi / period).

    hover                      (0, 0, -1.25)
    circle_vertical            (0, 0.4 cos wt, -(1.5 + 0.4 sin wt)),            P = 3.14 s
    circle_horizontal          (0.8 cos wt, 0.8 sin wt, -1.25),                  P = 3.14 s
    lemniscate_horizontal      (0.35 sin 2wt, 0.35 sin wt, -1.25),               P = 6.28 s
    lemniscate_vertical_short  (0, 0.4 sin wt, -(1.25 + 0.4 sin 2wt)),           P = 6.28 s
    lemniscate_vertical_tall   (0, 0.4 sin 2wt, -(1.25 + 0.4 sin wt)),           P = 6.28 s
    helix                      (0.6 cos wt, 0.6 sin wt, -(1.25 + 0.3 sin(wt/3))), P = 6.28 s

Source: the Newton-Raphson flow tracking paper's experiments (figures and
periods).  The helix is our choice: radius 0.6 m as in the authors' later
work, height oscillating at one third of the horizontal frequency, so it
repeats every 3 P.  ``scale`` multiplies the oscillation amplitudes (not the
altitude); ``center_ned_m`` is an offset added to the centres above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories import _checks
from nrd.trajectories.base import Trajectory
from nrd.trajectories.ramp import RampedTrajectory
from nrd.trajectories.sampling import analysis_window, sample_trajectory
from nrd.trajectories.sinusoid import SineTerm, SinusoidTrajectory

__all__ = ["make_trajectory", "list_trajectories", "trajectory_aliases", "describe", "trajectory_table"]

_HALF_PI = 0.5 * math.pi

# (axis, amplitude_m, frequency multiple of w, phase_rad)
_Terms = Sequence[tuple[int, float, float, float]]


@dataclass(frozen=True)
class _Spec:
    name: str
    center_ned_m: tuple[float, float, float]
    terms: _Terms
    default_period_s: float | None
    repeat_factor: int = 1  # repeat period = repeat_factor * period
    aliases: tuple[str, ...] = ()


_SPECS: tuple[_Spec, ...] = (
    _Spec("hover", (0.0, 0.0, -1.25), (), None),
    _Spec("circle_vertical", (0.0, 0.0, -1.5), ((1, 0.4, 1.0, _HALF_PI), (2, -0.4, 1.0, 0.0)), 3.14),
    _Spec("circle_horizontal", (0.0, 0.0, -1.25), ((0, 0.8, 1.0, _HALF_PI), (1, 0.8, 1.0, 0.0)), 3.14),
    _Spec(
        "lemniscate_horizontal",
        (0.0, 0.0, -1.25),
        ((0, 0.35, 2.0, 0.0), (1, 0.35, 1.0, 0.0)),
        6.28,
        aliases=("lemniscate",),
    ),
    _Spec("lemniscate_vertical_short", (0.0, 0.0, -1.25), ((1, 0.4, 1.0, 0.0), (2, -0.4, 2.0, 0.0)), 6.28),
    _Spec("lemniscate_vertical_tall", (0.0, 0.0, -1.25), ((1, 0.4, 2.0, 0.0), (2, -0.4, 1.0, 0.0)), 6.28),
    _Spec(
        "helix",
        (0.0, 0.0, -1.25),
        ((0, 0.6, 1.0, _HALF_PI), (1, 0.6, 1.0, 0.0), (2, -0.3, 1.0 / 3.0, 0.0)),
        6.28,
        repeat_factor=3,
    ),
)
_BY_NAME = {s.name: s for s in _SPECS}
_ALIASES = {a: s.name for s in _SPECS for a in s.aliases}


def trajectory_aliases() -> dict[str, str]:
    """{alias: canonical name}."""
    return dict(_ALIASES)


def list_trajectories(*, with_aliases: bool = False) -> list[str]:
    """Canonical names in registry order; ``with_aliases`` appends entries like
    ``'lemniscate (alias of lemniscate_horizontal)'`` for display."""
    names = [s.name for s in _SPECS]
    if with_aliases:
        names += [f"{a} (alias of {c})" for a, c in _ALIASES.items()]
    return names


def _spec(name: str) -> _Spec:
    if not isinstance(name, str):
        raise ValueError(f"trajectory name must be a string, got {name!r}")
    key = name.strip().lower().replace("-", "_")
    key = _ALIASES.get(key, key)
    if key not in _BY_NAME:
        known = ", ".join(list(_BY_NAME) + [f"{a} (= {c})" for a, c in _ALIASES.items()])
        raise ValueError(f"unknown trajectory {name!r}; known trajectories: {known}")
    return _BY_NAME[key]


def make_trajectory(
    name: str,
    *,
    period_s: float | None = None,
    yaw_period_s: float | None = None,
    ramp_s: float | None = None,
    center_ned_m: Sequence[float] = (0.0, 0.0, 0.0),
    scale: float = 1.0,
    yaw0_rad: float = 0.0,
) -> RampedTrajectory:
    """Registry trajectory ``name`` wrapped in a smooth ramp-in.

    period_s: > 0 s (default: the paper's; hover has none and ignores it).
    yaw_period_s: s per yaw turn, non-zero (negative spins the other way); None: fixed yaw0_rad.
    ramp_s: >= 0 s (default: one period; 0 for hover, one |yaw_period_s| for a spinning hover).
    center_ned_m: offset (m, NED) added to the trajectory's centre.
    scale: > 0, multiplies the oscillation amplitudes.
    """
    spec = _spec(name)
    period = spec.default_period_s if period_s is None else _checks.positive(period_s, "period_s", "s")
    scale = _checks.positive(scale, "scale")
    offset = _checks.vector3(center_ned_m, "center_ned_m")
    if spec.default_period_s is None:
        period = None
    if ramp_s is None:
        if period is not None:
            ramp_s = period
        else:
            ramp_s = 0.0 if yaw_period_s is None else abs(_checks.finite(yaw_period_s, "yaw_period_s"))
    ramp_s = _checks.non_negative(ramp_s, "ramp_s", "s")
    terms = []
    if period is not None:
        w = 2.0 * math.pi / period
        terms = [SineTerm(axis, scale * amp, mult * w, phase) for axis, amp, mult, phase in spec.terms]
    inner = SinusoidTrajectory(
        spec.name,
        np.asarray(spec.center_ned_m) + offset,
        terms,
        yaw0_rad=yaw0_rad,
        yaw_period_s=yaw_period_s,
        period_s=None if period is None else spec.repeat_factor * period,
        base_period_s=period,
    )
    return RampedTrajectory(inner, ramp_s)


def describe(traj: Trajectory, *, mass_kg: float | None = None, dt_s: float = 0.005) -> dict:
    """Peak figures over one period after the ramp (dense sampling at ``dt_s``).

    Keys: name, period_s (the sizing period), repeat_period_s, ramp_s,
    peak_speed_mps, peak_acc_mps2, peak_tilt_deg, peak_rate_radps (|w| of the
    flat body rates), peak_thrust_to_weight, min_thrust_to_weight, and
    peak_thrust_n / min_thrust_n when ``mass_kg`` is given.
    """
    t0, t1 = analysis_window(traj, after_ramp=True)
    s = sample_trajectory(traj, t0, t1, dt_s)
    tw = s.flat.thrust_n / GRAVITY_MPS2  # mass 1 kg batch: thrust / (m g)
    row = {
        "name": traj.name,
        "period_s": getattr(traj, "base_period_s", traj.period_s),
        "repeat_period_s": traj.period_s,
        "ramp_s": float(getattr(traj, "ramp_s", 0.0)),
        "peak_speed_mps": float(np.max(s.speed_mps)),
        "peak_acc_mps2": float(np.max(s.acc_mps2)),
        "peak_tilt_deg": float(np.degrees(np.max(s.flat.tilt_rad))),
        "peak_rate_radps": float(np.max(s.rate_radps)),
        "peak_thrust_to_weight": float(np.max(tw)),
        "min_thrust_to_weight": float(np.min(tw)),
    }
    if mass_kg is not None:
        m = _checks.positive(mass_kg, "mass_kg", "kg")
        row["peak_thrust_n"] = float(m * np.max(s.flat.thrust_n))
        row["min_thrust_n"] = float(m * np.min(s.flat.thrust_n))
    return row


def trajectory_table(
    names: Sequence[str] | None = None,
    *,
    period_s: float | None = None,
    mass_kg: float | None = None,
    dt_s: float = 0.005,
) -> list[dict]:
    """One :func:`describe` row per registry trajectory (default: all), plus ``aliases`` (tuple of str)."""
    rows = []
    for name in names if names is not None else list_trajectories():
        spec = _spec(name)
        row = describe(make_trajectory(spec.name, period_s=period_s), mass_kg=mass_kg, dt_s=dt_s)
        row["aliases"] = spec.aliases
        rows.append(row)
    return rows

