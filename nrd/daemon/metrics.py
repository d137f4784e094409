"""What the daemon measures over a flight, and the summary fields made from it.  Pure.

* Timing, over the streaming phases: compute time (tick start to setpoint
  written, us), deadline jitter (ms) and pose-to-command latency (ms); the live
  view's cost per tick (us), measured apart from compute.
* Tracking, over TRACK: the pose against r at the pose's time, RMSE per axis
  after ``transient_s`` of tracking (the paper's metric).
* The commanded input over TRACK, from any controller's generic setpoint: the
  largest |body rate| and the thrust range (rate + thrust setpoints only: NaN
  inputs are skipped), and the fraction of tracking ticks in which an input
  barrier acted.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from nrd.records.flightlog import summarize_samples

__all__ = ["FlightMetrics"]


def _round(v, n=4):
    return None if v is None else round(float(v), n)


class FlightMetrics:
    """Accumulates per-tick samples; :meth:`summary` turns them into summary.json fields."""

    def __init__(self, *, viewer: bool = False) -> None:
        self.samples: dict[str, list[float]] = {"compute_us": [], "jitter_ms": [], "latency_ms": []}
        if viewer:
            self.samples["viewer_us"] = []
        self.track_rows: list[tuple] = []  # (t_track, p(3), r(3))
        self.max_abs_rate = 0.0
        self.thrust_range = (math.inf, -math.inf)
        self.input_ticks = 0  # tracking ticks with a finite rate + thrust command
        self.barrier_ticks = 0
        self.track_ticks = 0

    def timing(self, compute_us: float, jitter_ms: float, latency_ms: float) -> None:
        s = self.samples
        s["compute_us"].append(compute_us)
        s["jitter_ms"].append(jitter_ms)
        if math.isfinite(latency_ms):
            s["latency_ms"].append(latency_ms)

    def viewer_cost(self, us: float) -> None:
        self.samples["viewer_us"].append(us)

    def tracking(self, t_track: float, pos_ned_m, ref_ned_m, sp) -> None:
        """One TRACK tick: the pose and r at its time; ``sp`` the setpoint sent (or None)."""
        self.track_rows.append((t_track, *pos_ned_m, *ref_ned_m))
        self.track_ticks += 1
        if sp is None:
            return
        u = sp.u
        if all(math.isfinite(x) for x in u):
            self.input_ticks += 1
            self.max_abs_rate = max(self.max_abs_rate, abs(u[1]), abs(u[2]), abs(u[3]))
            self.thrust_range = (min(self.thrust_range[0], u[0]), max(self.thrust_range[1], u[0]))
        if sp.barrier_active:
            self.barrier_ticks += 1

    def rmse(self, transient_s: float) -> tuple[Optional[float], dict]:
        """(3-D RMSE, per-axis RMSE) over the tracking after ``transient_s``; None without samples."""
        rows = np.array(self.track_rows) if self.track_rows else np.zeros((0, 7))
        keep = rows[:, 0] >= transient_s if len(rows) else np.zeros(0, bool)
        if not keep.any():
            return None, {"x": None, "y": None, "z": None}
        e = rows[keep, 1:4] - rows[keep, 4:7]
        rmse = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
        return rmse, {k: float(np.sqrt(np.mean(e[:, i] ** 2))) for i, k in enumerate("xyz")}

    def summary(self, transient_s: float) -> dict:
        rmse, axes = self.rmse(transient_s)
        has_inputs = self.input_ticks > 0
        out = {
            "rmse_m": _round(rmse),
            "rmse_axes_m": {k: _round(v) for k, v in axes.items()},
            "transient_s": transient_s,
            "max_abs_rate_rad_s": round(self.max_abs_rate, 4) if has_inputs else None,
            "thrust_range_n": [round(v, 4) for v in self.thrust_range] if has_inputs else None,
            "cbf_active_fraction": round(self.barrier_ticks / self.track_ticks, 4) if has_inputs else None,
            "compute_us": summarize_samples(self.samples["compute_us"]),
            "loop_jitter_ms": summarize_samples(self.samples["jitter_ms"]),
            "latency_ms": summarize_samples(self.samples["latency_ms"]),
        }
        if "viewer_us" in self.samples:
            v = self.samples["viewer_us"]
            out["viewer_us"] = {**summarize_samples(v), "max": round(max(v, default=0.0), 1)}
        return out
