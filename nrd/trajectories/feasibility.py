"""Check a trajectory against vehicle limits by dense sampling.

Quantities (flat inputs from :mod:`nrd.trajectories.flatness`): speed |v|,
acceleration |a|, tilt acos(z_b . e3), collective thrust F = m |g e3 - a|
(both its maximum and its minimum are checked) and body angular speed |w|
with w = (p, q, r) FRD.  The window is the ramp plus one repeat period, the
trajectory's duration, or [0, t_end_s].
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass
from typing import Any, Mapping

import numpy as np

from nrd.core.config import bounded, check_ranges, from_mapping
from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories.base import Trajectory
from nrd.trajectories.sampling import analysis_window, period_label, sample_trajectory

__all__ = ["VehicleLimits", "LimitCheck", "FeasibilityReport", "check_feasibility"]


@dataclass(frozen=True, kw_only=True)
class VehicleLimits:
    """Vehicle limits; every field is range-checked on construction (and by ``from_mapping``)."""

    mass_kg: float = bounded(MISSING, 0.0, lo_open=True, unit="kg")
    max_speed_mps: float = bounded(MISSING, 0.0, lo_open=True, unit="m/s")
    max_acc_mps2: float = bounded(MISSING, 0.0, lo_open=True, unit="m/s^2")
    max_tilt_deg: float = bounded(MISSING, 0.0, 90.0, lo_open=True, hi_open=True, unit="deg")
    thrust_min_n: float = bounded(0.0, 0.0, unit="N")
    thrust_max_n: float = bounded(MISSING, 0.0, lo_open=True, unit="N")
    max_rate_radps: float = bounded(MISSING, 0.0, lo_open=True, unit="rad/s", doc="body angular speed |w|")

    def __post_init__(self):
        check_ranges(self)
        if not self.thrust_min_n < self.thrust_max_n:
            raise ValueError(
                f"thrust_min_n ({self.thrust_min_n:g} N) must be below thrust_max_n ({self.thrust_max_n:g} N)"
            )

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "") -> "VehicleLimits":
        """From a config mapping (e.g. a YAML section); errors are ConfigError naming the key."""
        return from_mapping(cls, data, source=source)


@dataclass(frozen=True)
class LimitCheck:
    """One limit: ``peak`` (the max, or the min for a lower bound) at ``t_s`` against ``limit``."""

    key: str
    label: str
    unit: str
    peak: float
    t_s: float
    limit: float
    lower_bound: bool = False

    @property
    def ok(self) -> bool:
        return bool(self.peak >= self.limit) if self.lower_bound else bool(self.peak <= self.limit)

    def describe(self, context: str = "") -> str:
        ctx = f" ({context})" if context else ""
        at = f"{self.label} {self.peak:.2f} {self.unit} at t={self.t_s:.2f} s"
        if self.lower_bound:
            verdict = "is below" if not self.ok else "is above"
            return f"{at} {verdict} the {self.limit:.2f} {self.unit} minimum{ctx}"
        verdict = "exceeds" if not self.ok else "is within"
        return f"{at} {verdict} the {self.limit:.2f} {self.unit} limit{ctx}"


@dataclass(frozen=True)
class FeasibilityReport:
    """Per-limit results for one trajectory over the window [t0_s, t1_s]."""

    trajectory: str
    context: str
    t0_s: float
    t1_s: float
    checks: tuple[LimitCheck, ...]

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    @property
    def failures(self) -> tuple[LimitCheck, ...]:
        return tuple(c for c in self.checks if not c.ok)

    def check(self, key: str) -> LimitCheck:
        """The check named ``key`` (speed, acc, tilt, thrust_max, thrust_min, rate)."""
        for c in self.checks:
            if c.key == key:
                return c
        raise ValueError(f"no check {key!r}; checks: {', '.join(c.key for c in self.checks)}")

    def describe(self) -> str:
        """One line per failed limit, or a one-line 'feasible' summary."""
        if self.ok:
            span = f"t = {self.t0_s:.2f}..{self.t1_s:.2f} s"
            return f"{self.context}: feasible over {span} (all {len(self.checks)} limits met)"
        return "\n".join(c.describe(self.context) for c in self.failures)


def _peak(values: np.ndarray, t: np.ndarray, lowest: bool = False) -> tuple[float, float]:
    v = np.where(np.isfinite(values), values, -np.inf if lowest else np.inf)  # undefined attitude counts as a violation
    i = int(np.argmin(v) if lowest else np.argmax(v))
    return float(v[i]), float(t[i])


def check_feasibility(
    traj: Trajectory, limits: VehicleLimits, t_end_s: float | None = None, dt_s: float = 0.005,
    gravity_mps2: float = GRAVITY_MPS2,
) -> FeasibilityReport:
    """Sample ``traj`` every ``dt_s`` over its window and compare each quantity with ``limits``
    (flat inputs under gravity ``gravity_mps2``)."""
    if not isinstance(limits, VehicleLimits):
        raise ValueError(f"limits must be a VehicleLimits, got {type(limits).__name__}")
    t0, t1 = analysis_window(traj, t_end_s)
    s = sample_trajectory(traj, t0, t1, dt_s, gravity_mps2)
    m = limits.mass_kg
    specs = (
        ("speed", "speed", "m/s", s.speed_mps, limits.max_speed_mps, False),
        ("acc", "acceleration", "m/s^2", s.acc_mps2, limits.max_acc_mps2, False),
        ("tilt", "tilt", "deg", np.degrees(s.flat.tilt_rad), limits.max_tilt_deg, False),
        ("thrust_max", "thrust", "N", m * s.flat.thrust_n, limits.thrust_max_n, False),
        ("thrust_min", "thrust", "N", m * s.flat.thrust_n, limits.thrust_min_n, True),
        ("rate", "body rate", "rad/s", s.rate_radps, limits.max_rate_radps, False),
    )
    checks = []
    for key, label, unit, values, limit, lower in specs:
        peak, t_peak = _peak(values, s.t_s, lowest=lower)
        checks.append(LimitCheck(key, label, unit, peak, t_peak, float(limit), lower))
    context = f"{traj.name}, {period_label(traj)}"
    return FeasibilityReport(traj.name, context, float(t0), float(t1), tuple(checks))

