"""Waypoint trajectories: the minimum-jerk spline through timed waypoints, from YAML or CSV.

The spline minimizes ``integral |x'''|^2 dt`` through the waypoints with rest
at both ends (v = a = 0).  Its Euler-Lagrange equation is ``x^(6) = 0``, so it
is a quintic on each segment, with position, velocity, acceleration, jerk and
snap continuous at the interior waypoints (C^4).  Per segment i (duration h_i,
s = (t - t_i)/h_i in [0, 1]) ``p_i(s) = sum_k b_ik s^k``, and the 6N unknowns
solve one banded linear system:

    p_i(0) = w_i,  p_i(1) = w_(i+1)                       (2N rows)
    p_0'(0) = p_0''(0) = 0,  p_(N-1)'(1) = p_(N-1)''(1) = 0  (4 rows)
    p_i^(n)(1) / h_i^n = p_(i+1)^(n)(0) / h_(i+1)^n,  n = 1..4  (4(N-1) rows)

Yaw (unwrapped) is splined the same way.  Source: Flash & Hogan (1985) for the
minimum-jerk quintic; the spline is the natural piecewise-polynomial minimizer
(de Boor, "A Practical Guide to Splines", ch. on smoothing/interpolating splines).

Files (``load_waypoints``):

* YAML ``{frame: ned|enu, speed_mps: 0.5, min_segment_s: 1.0, name: str,
  waypoints: [{pos_m: [x, y, z], yaw_deg: 0, t_s: 0}, ...]}``; give ``t_s`` on
  every waypoint or on none (then times come from ``speed_mps``: segment time
  = max(distance / speed_mps, min_segment_s), so speed_mps is the mean speed; a
  rest-to-rest segment peaks at 15/8 of it).  ``yaw_deg`` defaults to the
  previous waypoint's (0 for the first); values are used as given (unwrapped:
  0 then 350 turns +350 deg).
* CSV with header ``t_s,x_m,y_m,z_m[,yaw_deg]``, NED; '#' starts a comment line.

Before the first time the first waypoint is held, after the last the last one, at rest.
"""

from __future__ import annotations

import bisect
import csv
import dataclasses
import math
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from scipy.linalg import solve_banded

from nrd.core.config import ConfigError, bounded, load_yaml, one_of
from nrd.core.frames import ned_from_enu, yaw_ned_from_enu
from nrd.trajectories import _checks
from nrd.trajectories.base import RefSample

__all__ = ["WaypointTrajectory", "load_waypoints", "waypoint_times_from_speed", "min_jerk_spline_coeffs"]

# d^n/ds^n s^k = k!/(k-n)! s^(k-n): _FALL[n, k] = k!/(k-n)! (0 for k < n)
_FALL = np.array([[math.perm(k, n) for k in range(6)] for n in range(5)], dtype=float)


def _system(h: np.ndarray) -> tuple[list[int], list[int], list[float]]:
    """Sparse (row, col, value) entries of the spline system for segment durations h (see module doc)."""
    n_seg = len(h)
    rows, cols, vals = [], [], []

    def put(r, c, v):
        rows.append(r)
        cols.append(c)
        vals.append(v)

    r = 0
    put(r, 1, 1.0)  # p_0'(0) = 0
    put(r + 1, 2, 1.0)  # p_0''(0) = 0
    r += 2
    for i in range(n_seg):
        c = 6 * i
        put(r, c, 1.0)  # p_i(0) = w_i
        for k in range(6):
            put(r + 1, c + k, 1.0)  # p_i(1) = w_(i+1)
        r += 2
        if i < n_seg - 1:
            ratio = h[i] / h[i + 1]
            for n in range(1, 5):  # h_i^n x (derivative continuity)
                for k in range(n, 6):
                    put(r, c + k, _FALL[n, k])
                put(r, c + 6 + n, -_FALL[n, n] * ratio**n)
                r += 1
    c = 6 * (n_seg - 1)
    for n in (1, 2):  # p_(N-1)^(n)(1) = 0
        for k in range(n, 6):
            put(r, c + k, _FALL[n, k])
        r += 1
    return rows, cols, vals


def min_jerk_spline_coeffs(times_s: Sequence[float], values: np.ndarray) -> np.ndarray:
    """Coefficients b (N, 6, m) in normalized segment time of the spline through ``values`` (N+1, m)."""
    t = np.asarray(times_s, dtype=float)
    w = np.asarray(values, dtype=float)
    h = np.diff(t)
    n_seg = len(h)
    rows, cols, vals = _system(h)
    rhs = np.zeros((6 * n_seg, w.shape[1]))
    r = 2
    for i in range(n_seg):
        rhs[r], rhs[r + 1] = w[i], w[i + 1]
        r += 6 if i < n_seg - 1 else 2
    rows_a, cols_a = np.array(rows), np.array(cols)
    lower, upper = int(np.max(rows_a - cols_a)), int(np.max(cols_a - rows_a))
    ab = np.zeros((lower + upper + 1, 6 * n_seg))
    ab[upper + rows_a - cols_a, cols_a] = vals
    b = solve_banded((lower, upper), ab, rhs)
    return b.reshape(n_seg, 6, w.shape[1])


def waypoint_times_from_speed(positions_ned_m, speed_mps: float, min_segment_s: float = 1.0) -> np.ndarray:
    """Times from 0: segment duration = max(|p_(i+1) - p_i| / speed_mps, min_segment_s)."""
    if not (math.isfinite(speed_mps) and speed_mps > 0):
        raise ValueError(f"speed_mps must be > 0 m/s, got {speed_mps!r}")
    if not (math.isfinite(min_segment_s) and min_segment_s > 0):
        raise ValueError(f"min_segment_s must be > 0 s, got {min_segment_s!r}")
    p = np.asarray(positions_ned_m, dtype=float)
    seg = np.maximum(np.linalg.norm(np.diff(p, axis=0), axis=1) / speed_mps, min_segment_s)
    return np.concatenate([[0.0], np.cumsum(seg)])


def _validated(times_s, positions_ned_m, yaws_rad) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.asarray(times_s, dtype=float).reshape(-1)
    p = np.asarray(positions_ned_m, dtype=float)
    if t.size < 2:
        raise ValueError(f"a waypoint trajectory needs at least 2 waypoints, got {t.size}; add a waypoint")
    if p.shape != (t.size, 3):
        raise ValueError(f"positions_ned_m must have shape ({t.size}, 3) (one [x, y, z] per time), got {p.shape}")
    y = np.zeros(t.size) if yaws_rad is None else np.asarray(yaws_rad, dtype=float).reshape(-1)
    if y.shape != t.shape:
        raise ValueError(f"yaws_rad must have one value per waypoint ({t.size}), got {y.size}")
    for what, arr in (("times_s", t), ("positions_ned_m", p), ("yaws_rad", y)):
        bad = np.argwhere(~np.isfinite(np.atleast_2d(arr.T).T))
        if bad.size:
            raise ValueError(f"{what} of waypoint {bad[0][0]} is not finite; give finite numbers")
    if t[0] < 0.0:
        raise ValueError(f"waypoint 0 has time {t[0]:g} s < 0; trajectories start at t = 0")
    for i in range(1, t.size):
        if not t[i] > t[i - 1]:
            raise ValueError(
                f"times must increase strictly: waypoint {i} has t={t[i]:g} s <= waypoint {i - 1}'s {t[i - 1]:g} s; "
                "give each waypoint a later time"
            )
    return t, p, y


class WaypointTrajectory:
    """Minimum-jerk spline (module docstring) through (times_s[i], positions_ned_m[i], yaws_rad[i])."""

    def __init__(self, times_s, positions_ned_m, yaws_rad=None, *, name: str = "waypoints"):
        t, p, y = _validated(times_s, positions_ned_m, yaws_rad)
        self.name = str(name)
        self.times_s = t
        self.positions_ned_m = p
        self.yaws_rad = y
        self._t = t.tolist()
        self._h = np.diff(t)
        b = min_jerk_spline_coeffs(t, np.column_stack([p, y]))  # (N, 6, 4) in s = (t - t_i)/h_i
        # time-derivative tables: _d[i, n, m] = coefficient of s^m in d^n p_i/dt^n
        d = np.zeros((len(self._h), 5, 6, 4))
        for n in range(5):
            d[:, n, : 6 - n] = b[:, n:] * _FALL[n, n:][None, :, None] / self._h[:, None, None] ** n
        self._d = d
        self._first = self._hold(0)
        self._last = self._hold(-1)

    def _hold(self, i: int) -> np.ndarray:
        out = np.zeros((5, 4))
        out[0, :3] = self.positions_ned_m[i]
        out[0, 3] = self.yaws_rad[i]
        return out

    @property
    def period_s(self) -> float | None:
        return None

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])

    def derivative_stack(self, t_s: float) -> np.ndarray:
        """(5, 4) stack of [x, y, z, yaw] derivatives 0..4 at ``t_s``."""
        t = _checks.time_s(t_s)
        if t <= self._t[0]:
            return self._first.copy()
        if t >= self._t[-1]:
            return self._last.copy()
        i = min(bisect.bisect_right(self._t, t) - 1, len(self._h) - 1)
        s = (t - self._t[i]) / self._h[i]
        s2 = s * s
        powers = np.array([1.0, s, s2, s2 * s, s2 * s2, s2 * s2 * s])
        return powers @ self._d[i]

    def sample(self, t_s: float) -> RefSample:
        return RefSample.from_stack(self.derivative_stack(t_s))

    def output_at(self, t_s: float) -> tuple[float, float, float, float]:
        """(x, y, z, yaw) at ``t_s``: row 0 of :meth:`derivative_stack`, the segment's polynomial in s by Horner."""
        t = _checks.time_s(t_s)
        if t <= self._t[0] or t >= self._t[-1]:
            row = self._first[0] if t <= self._t[0] else self._last[0]
            return (float(row[0]), float(row[1]), float(row[2]), float(row[3]))
        i = min(bisect.bisect_right(self._t, t) - 1, len(self._h) - 1)
        s = (t - self._t[i]) / self._h[i]
        d = self._d[i][0]  # the position row's (6, 4) coefficients: powers of s by output
        out = []
        for j in range(4):
            c = d[:, j].tolist()
            out.append(float(c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))))))
        return (out[0], out[1], out[2], out[3])

    def __repr__(self) -> str:
        return f"WaypointTrajectory({self.name!r}, {len(self._t)} waypoints, duration_s={self.duration_s:g})"


# --- files ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, kw_only=True)
class _WaypointEntry:
    pos_m: tuple[float, float, float]
    yaw_deg: Optional[float] = None
    t_s: Optional[float] = bounded(None, 0.0, unit="s")


@dataclasses.dataclass(frozen=True, kw_only=True)
class _WaypointFile:
    waypoints: tuple[_WaypointEntry, ...]
    frame: str = one_of("ned", ("ned", "enu"))
    speed_mps: Optional[float] = bounded(None, 0.0, lo_open=True, unit="m/s")
    min_segment_s: float = bounded(1.0, 0.0, lo_open=True, unit="s")
    name: Optional[str] = None


def _from_yaml(path: Path) -> WaypointTrajectory:
    spec = load_yaml(path, _WaypointFile)
    src = str(path)
    wps = spec.waypoints
    if len(wps) < 2:
        raise ConfigError(src, "waypoints", f"needs at least 2 waypoints, got {len(wps)}; add a waypoint")
    pos = np.array([w.pos_m for w in wps], dtype=float)
    yaw_deg, last = [], 0.0
    for w in wps:
        last = last if w.yaw_deg is None else w.yaw_deg
        yaw_deg.append(last)
    yaw = np.radians(yaw_deg)
    if spec.frame == "enu":
        pos = ned_from_enu(pos)
        yaw = yaw_ned_from_enu(yaw)
    timed = [w.t_s is not None for w in wps]
    if any(timed):
        if not all(timed):
            i = timed.index(False)
            fix = "missing; give t_s on every waypoint or on none (and set speed_mps)"
            raise ConfigError(src, f"waypoints[{i}].t_s", fix)
        if spec.speed_mps is not None:
            fix = "given together with waypoint t_s; use either per-waypoint times or speed_mps"
            raise ConfigError(src, "speed_mps", fix)
        t = np.array([w.t_s for w in wps], dtype=float)
        _check_times(t, src, lambda i: f"waypoints[{i}].t_s")
    else:
        if spec.speed_mps is None:
            raise ConfigError(src, "speed_mps", "required when the waypoints have no t_s; e.g. speed_mps: 0.5")
        t = waypoint_times_from_speed(pos, spec.speed_mps, spec.min_segment_s)
    return WaypointTrajectory(t, pos, yaw, name=spec.name or path.stem)


def _check_times(t: np.ndarray, src: str, key) -> None:
    for i in range(1, len(t)):
        if not t[i] > t[i - 1]:
            raise ConfigError(
                src, key(i), f"{t[i]:g} s is not after waypoint {i - 1}'s {t[i - 1]:g} s; times must increase strictly"
            )


_CSV_REQUIRED = ("t_s", "x_m", "y_m", "z_m")
_CSV_COLUMNS = _CSV_REQUIRED + ("yaw_deg",)


def _from_csv(path: Path) -> WaypointTrajectory:
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ConfigError(src, "", "not a text file (expected UTF-8 CSV)") from None
    numbered = enumerate(text.splitlines(), start=1)
    lines = [(n, ln) for n, ln in numbered if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ConfigError(src, "", f"empty file; expected a header {','.join(_CSV_REQUIRED)}[,yaw_deg] and rows")
    header_line, header = lines[0][0], [c.strip().lower() for c in next(csv.reader([lines[0][1]]))]
    unknown = [c for c in header if c not in _CSV_COLUMNS]
    missing = [c for c in _CSV_REQUIRED if c not in header]
    if unknown or missing or len(set(header)) != len(header):
        if unknown:
            problem = f"unknown column {unknown[0]!r}"
        else:
            problem = f"missing column {missing[0]!r}" if missing else "repeated column"
        fix = "expected header t_s,x_m,y_m,z_m[,yaw_deg] (NED)"
        raise ConfigError(src, f"line {header_line} (header)", f"{problem}; {fix}")
    rows = []
    for k, (n, ln) in enumerate(lines[1:]):
        cells = next(csv.reader([ln]))
        where = f"line {n} (waypoint {k})"
        if len(cells) != len(header):
            raise ConfigError(src, where, f"expected {len(header)} values ({','.join(header)}), got {len(cells)}")
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            raise ConfigError(src, where, f"not all numbers: {ln.strip()!r}; write plain decimal numbers") from None
        if not all(math.isfinite(v) for v in vals):
            raise ConfigError(src, where, f"non-finite value in {ln.strip()!r}")
        rows.append(dict(zip(header, vals)))
    if len(rows) < 2:
        raise ConfigError(src, "", f"needs at least 2 waypoint rows, got {len(rows)}; add a waypoint")
    t = np.array([r["t_s"] for r in rows])
    if t[0] < 0:
        raise ConfigError(src, f"line {lines[1][0]} (waypoint 0)", f"t_s = {t[0]:g} s < 0; times start at 0")
    _check_times(t, src, lambda i: f"line {lines[i + 1][0]} (waypoint {i}) t_s")
    pos = np.array([[r["x_m"], r["y_m"], r["z_m"]] for r in rows])
    yaw = np.radians([r.get("yaw_deg", 0.0) for r in rows])
    return WaypointTrajectory(t, pos, yaw, name=path.stem)


def load_waypoints(path: str | Path) -> WaypointTrajectory:
    """Waypoint trajectory from a ``.yaml``/``.yml`` or ``.csv`` file (formats in the module docstring)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(str(p), "", "file not found; pass the path of an existing .yaml or .csv waypoint file")
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return _from_yaml(p)
    if suffix == ".csv":
        return _from_csv(p)
    raise ConfigError(str(p), "", f"unknown waypoint file type {suffix!r}; use .yaml, .yml or .csv")

