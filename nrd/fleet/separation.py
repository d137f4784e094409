"""Live separation prediction: each pair of vehicles at constant velocity over a short horizon (room NED, m, m/s).

With d = p_b - p_a and w = v_b - v_a the pair's distance is |d + w t|, and its minimum over [0, H] is at

    t* = clamp(-(d . w) / |w|^2, 0, H)      (t* = 0 for w = 0),     d_min = |d + w t*|

(|d + w t|^2 is a quadratic in t with its vertex at -(d . w) / |w|^2).  A common velocity adds nothing to w.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations
from typing import Mapping, Sequence

__all__ = ["Breach", "closest_approach", "breaches", "min_pair_distance"]


def _vec3(value, what: str) -> tuple[float, float, float]:
    """``value`` as 3 finite floats; ValueError naming ``what`` otherwise."""
    try:
        x, y, z = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be 3 numbers (north, east, down), got {value!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{what} must be finite, got {[x, y, z]}")
    return x, y, z


def _non_negative(value, what: str, unit: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if not (math.isfinite(x) and x >= 0.0):
        raise ValueError(f"{what} must be a finite number >= 0 {unit}, got {value!r}")
    return x


def _closest(d: Sequence[float], w: Sequence[float], horizon_s: float) -> tuple[float, float]:
    ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    t = 0.0 if ww == 0.0 else min(max(-(d[0] * w[0] + d[1] * w[1] + d[2] * w[2]) / ww, 0.0), horizon_s)
    return math.sqrt(sum((d[i] + w[i] * t) ** 2 for i in range(3))), t


def closest_approach(p_a, v_a, p_b, v_b, horizon_s: float) -> tuple[float, float]:
    """(d_min_m, t_at_s): the least distance of two points at constant velocity over [0, horizon_s] and when."""
    pa, va = _vec3(p_a, "p_a"), _vec3(v_a, "v_a")
    pb, vb = _vec3(p_b, "p_b"), _vec3(v_b, "v_b")
    h = _non_negative(horizon_s, "horizon_s", "s")
    return _closest([pb[i] - pa[i] for i in range(3)], [vb[i] - va[i] for i in range(3)], h)


@dataclass(frozen=True)
class Breach:
    """Pair ``a`` < ``b`` now ``distance_m`` apart, predicted ``predicted_m`` apart ``t_ahead_s`` from now."""

    a: str
    b: str
    distance_m: float
    predicted_m: float
    t_ahead_s: float


def breaches(states: Mapping[str, tuple], guard_m: float, horizon_s: float) -> list[Breach]:
    """Every pair (sorted names, sorted pairs) of ``states`` {name: (pos_ned_m, vel_ned_mps)} whose predicted
    minimum distance over [0, horizon_s] is below ``guard_m``."""
    guard = _non_negative(guard_m, "guard_m", "m")
    h = _non_negative(horizon_s, "horizon_s", "s")
    pv = {}
    for name, state in states.items():
        try:
            pos, vel = state
        except (TypeError, ValueError):
            raise ValueError(f"states[{name!r}] must be (pos_ned_m, vel_ned_mps), got {state!r}") from None
        pv[name] = (_vec3(pos, f"states[{name!r}] position"), _vec3(vel, f"states[{name!r}] velocity"))
    out = []
    for a, b in combinations(sorted(pv), 2):
        (pa, va), (pb, vb) = pv[a], pv[b]
        d = [pb[i] - pa[i] for i in range(3)]
        d_min, t = _closest(d, [vb[i] - va[i] for i in range(3)], h)
        if d_min < guard:
            out.append(Breach(a, b, math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2), d_min, t))
    return out


def min_pair_distance(positions: Mapping[str, Sequence[float]]) -> tuple[float, str, str]:
    """(d, a, b): the closest pair now (a < b; the first in sorted order on a tie); (inf, "", "") below 2."""
    pts = {name: _vec3(p, f"positions[{name!r}]") for name, p in positions.items()}
    best = (math.inf, "", "")
    for a, b in combinations(sorted(pts), 2):
        d = math.dist(pts[a], pts[b])
        if d < best[0]:
            best = (d, a, b)
    return best
