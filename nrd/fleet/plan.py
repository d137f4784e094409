"""The planned separation of a fleet mission, checked before anything arms.

Each vehicle's whole flight is its :class:`nrd.flight.mission.MissionReference` (take-off from its ground point,
settle, track, return to the start), in the room at p_room = p_local + origin_room_ned_m (NED-aligned frames).

* Timed: every reference sampled on one shared grid t_k = k dt, 0 <= t_k <= max t_end (they take off together
  and track from one shared start); a vehicle counts until its own t_end.  Per pair: min_k |p_b(t_k) - p_a(t_k)|.
* Any timing (arming latencies, PX4's own landing pace): the take-off segments (ground -> start) and the landing
  segments (NAV_LAND descends vertically: start -> the point below it at its ground's height) of every pair,
  by the closed-form segment distance :func:`segment_distance`; and the landing segment of a vehicle that ends
  first against every point the other still flies after that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations
from typing import Optional, Sequence

import numpy as np

from nrd.fleet.separation import _non_negative, _vec3
from nrd.trajectories.base import output_at

__all__ = ["PlannedVehicle", "PairSeparation", "SeparationPlan", "SeparationPlanError", "segment_distance",
           "check_separation_plan", "require_separation"]

TAKEOFF_ANY = "takeoff (any timing)"
LANDING_ANY = "landing (any timing)"
_FIX = "move their origins / offsets apart, change the phases, or lower min_separation_m"


@dataclass(frozen=True)
class PlannedVehicle:
    """``reference``: its MissionReference in its local NED frame; ``origin_room_ned_m``: that frame's origin."""

    name: str
    reference: object
    origin_room_ned_m: tuple

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"PlannedVehicle.name must be a non-empty string, got {self.name!r}")
        missing = [a for a in ("output_at", "phase_at", "t_end", "start_ned_m", "takeoff")
                   if not hasattr(self.reference, a)]
        if missing:
            raise ValueError(f"vehicle {self.name!r}: reference must be a nrd.flight.mission.MissionReference "
                             f"(missing {', '.join(missing)}), got {type(self.reference).__name__}")
        object.__setattr__(self, "origin_room_ned_m",
                           _vec3(self.origin_room_ned_m, f"vehicle {self.name!r}: origin_room_ned_m"))


@dataclass(frozen=True)
class PairSeparation:
    """A pair's worst case: ``distance_m`` at ``t_s`` (nan: any timing) in ``phase``."""

    a: str
    b: str
    distance_m: float
    t_s: float
    phase: str

    def to_dict(self) -> dict:
        return {"pair": [self.a, self.b], "distance_m": self.distance_m,
                "t_s": None if math.isnan(self.t_s) else self.t_s, "phase": self.phase}


@dataclass(frozen=True)
class SeparationPlan:
    """The smallest planned distance over everything (``pair``, ``t_s``, ``phase``) against ``limit_m``;
    ``violations``: one worst case per pair below the limit, worst first."""

    min_separation_m: float
    pair: tuple
    t_s: float
    phase: str
    violations: tuple
    limit_m: float

    @property
    def ok(self) -> bool:
        return not self.violations

    def describe(self) -> str:
        if not self.pair[0]:
            return "fewer than 2 vehicles: no separation to keep"
        when = f"({self.phase})" if math.isnan(self.t_s) else f"at t = {self.t_s:.2f} s ({self.phase})"
        head = f"{self.pair[0]} and {self.pair[1]} are planned {self.min_separation_m:.3f} m apart {when}"
        if self.ok:
            return f"{head}: at least min_separation_m {self.limit_m:g} m everywhere"
        more = f" ({len(self.violations)} pairs below it)" if len(self.violations) > 1 else ""
        return f"{head}, below min_separation_m {self.limit_m:g} m{more}: {_FIX}"

    def to_dict(self) -> dict:
        return {"planned_separation_m": None if math.isinf(self.min_separation_m) else self.min_separation_m,
                "pair": list(self.pair), "t_s": None if math.isnan(self.t_s) else self.t_s, "phase": self.phase,
                "violations": [v.to_dict() for v in self.violations], "limit_m": self.limit_m, "ok": self.ok}


class SeparationPlanError(ValueError):
    """A fleet plan that breaks its minimum separation (refused before anything arms)."""


def _clamp01(x: float) -> float:
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


def segment_distance(p0, p1, q0, q1) -> float:
    """Least |P(s) - Q(u)| over s, u in [0, 1], P = p0 + s (p1 - p0), Q = q0 + u (q1 - q0).

    With d1 = p1 - p0, d2 = q1 - q0, r = p0 - q0, a = d1.d1, e = d2.d2, b = d1.d2, c = d1.r, f = d2.r:
    s = clamp((b f - c e) / (a e - b^2)) (0 when parallel), u = (b s + f) / e; if u leaves [0, 1] it is
    clamped and s = clamp((b u - c) / a) again; a zero-length segment is a point (Ericson, Real-Time
    Collision Detection, 5.1.9)."""
    p0, p1, q0, q1 = (np.asarray(v, dtype=float) for v in (p0, p1, q0, q1))
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    tiny = 1e-24
    if a <= tiny and e <= tiny:
        s = u = 0.0
    elif a <= tiny:
        s, u = 0.0, _clamp01(f / e)
    else:
        c = float(d1 @ r)
        if e <= tiny:
            s, u = _clamp01(-c / a), 0.0
        else:
            b = float(d1 @ d2)
            denom = a * e - b * b
            s = _clamp01((b * f - c * e) / denom) if denom > 1e-12 * a * e else 0.0
            u = (b * s + f) / e
            if u < 0.0 or u > 1.0:
                u = _clamp01(u)
                s = _clamp01((b * u - c) / a)
    return float(np.linalg.norm(p0 + s * d1 - q0 - u * d2))


def _point_segment_distances(points: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """|x - (p0 + s (p1 - p0))| at the s in [0, 1] nearest each row x of ``points``."""
    d = p1 - p0
    dd = float(d @ d)
    s = np.zeros(len(points)) if dd == 0.0 else np.clip((points - p0) @ d / dd, 0.0, 1.0)
    return np.linalg.norm(points - p0 - s[:, None] * d, axis=1)


def _local_path(v: PlannedVehicle, grid: np.ndarray, memo: Optional[dict]) -> np.ndarray:
    """``v``'s reference positions on ``grid`` (its local frame).  From the end of the take-off on, a
    MissionReference does not depend on its ground point (it settles at the trajectory's start, tracks it and
    returns there); with a ``memo`` those samples are taken once per vehicle and reused while its trajectory
    (the same object) and phase times are unchanged, and only the take-off is sampled again."""
    ref = v.reference
    if memo is None or not hasattr(ref, "t_settle"):
        return np.array([output_at(ref, float(t))[:3] for t in grid])
    k = int(np.searchsorted(grid, float(ref.t_settle), side="left"))  # grid[k:] >= t_settle
    key = (v.name, len(grid), float(grid[-1]), float(ref.t_settle), float(ref.t_track), float(ref.t_return),
           float(ref.t_end), type(getattr(ref, "back", None)).__name__)
    hit = memo.get(key)
    if hit is None or hit[0] is not getattr(ref, "traj", None):
        hit = memo[key] = (getattr(ref, "traj", None), np.array([output_at(ref, float(t))[:3] for t in grid[k:]]))
    head = [output_at(ref, float(t))[:3] for t in grid[:k]]
    return np.vstack([np.array(head).reshape(k, 3), hit[1]]) if k else hit[1].copy()


def check_separation_plan(vehicles: Sequence[PlannedVehicle], min_separation_m: float, *,
                          dt_s: float = 0.02, memo: Optional[dict] = None) -> SeparationPlan:
    """The planned separation of ``vehicles`` against ``min_separation_m`` (module docstring).

    ``memo``: a dict the caller keeps between checks of one fleet (:func:`_local_path`): the check at the arm gate,
    from the measured ground points, then samples only the take-offs (it ran inside the fleet's loop, ~20 ms)."""
    limit = _non_negative(min_separation_m, "min_separation_m", "m")
    dt = _non_negative(dt_s, "dt_s", "s")
    if dt == 0.0:
        raise ValueError("dt_s must be > 0 s (the plan's sampling step; 0.02 s by default)")
    vehicles = list(vehicles)
    for v in vehicles:
        if not isinstance(v, PlannedVehicle):
            raise ValueError(f"vehicles must be PlannedVehicle(name, reference, origin_room_ned_m), got {v!r}")
    names = [v.name for v in vehicles]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"vehicle names must be unique, repeated: {', '.join(dup)}")
    if len(vehicles) < 2:
        return SeparationPlan(math.inf, ("", ""), math.nan, "", (), limit)
    t_end = max(float(v.reference.t_end) for v in vehicles)
    grid = np.arange(int(math.floor(t_end / dt)) + 1) * dt
    if grid[-1] < t_end:
        grid = np.append(grid, t_end)
    paths, takeoffs, landings, ends = {}, {}, {}, {}
    for v in vehicles:
        ref, o = v.reference, np.array(v.origin_room_ned_m)
        ground = np.array(output_at(ref.takeoff, 0.0)[:3]) + o
        start = np.asarray(ref.start_ned_m, dtype=float) + o
        ends[v.name] = float(ref.t_end)
        paths[v.name] = _local_path(v, grid, memo) + o
        takeoffs[v.name] = (ground, start)
        stop = np.array(output_at(ref, float(ref.t_end))[:3]) + o  # where the return ends: the start, or on the path
        landings[v.name] = (stop, np.array([stop[0], stop[1], ground[2]]))
    by_name = {v.name: v for v in vehicles}
    worst = []
    for a, b in combinations(sorted(names), 2):
        cases = []
        flying = (grid <= ends[a]) & (grid <= ends[b])
        if flying.any():
            dist = np.where(flying, np.linalg.norm(paths[b] - paths[a], axis=1), np.inf)
            k = int(np.argmin(dist))
            t = float(grid[k])
            pa, pb = by_name[a].reference.phase_at(t), by_name[b].reference.phase_at(t)
            cases.append((float(dist[k]), t, pa if pa == pb else f"{a}: {pa}, {b}: {pb}"))
        cases.append((segment_distance(*takeoffs[a], *takeoffs[b]), math.nan, TAKEOFF_ANY))
        cases.append((segment_distance(*landings[a], *landings[b]), math.nan, LANDING_ANY))
        for lander, other in ((a, b), (b, a)):  # one lands (at its own pace) while the other still flies
            later = (grid > ends[lander]) & (grid <= ends[other])
            if later.any():
                cases.append((float(_point_segment_distances(paths[other][later], *landings[lander]).min()),
                              math.nan, LANDING_ANY))
        d, t, phase = min(cases, key=lambda c: c[0])
        worst.append(PairSeparation(a, b, d, t, phase))
    top = min(worst, key=lambda w: w.distance_m)
    violations = tuple(sorted((w for w in worst if w.distance_m < limit), key=lambda w: w.distance_m))
    return SeparationPlan(top.distance_m, (top.a, top.b), top.t_s, top.phase, violations, limit)


def require_separation(vehicles: Sequence[PlannedVehicle], min_separation_m: float, *,
                       dt_s: float = 0.02) -> SeparationPlan:
    """:func:`check_separation_plan`, raising :class:`SeparationPlanError` (its ``describe()``) when not ok."""
    plan = check_separation_plan(vehicles, min_separation_m, dt_s=dt_s)
    if not plan.ok:
        raise SeparationPlanError(f"planned separation refused: {plan.describe()}")
    return plan
