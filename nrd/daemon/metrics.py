"""What the daemon measures over a flight, and the summary fields made from it.  Pure.

* Timing, over the streaming phases: compute time (tick start to setpoint
  written, us), deadline jitter (ms) and pose-to-command latency (ms); the live
  view's cost per tick (us), measured apart from compute; where each tick's time
  went, per stage (:mod:`nrd.daemon.stages`, summary ``tick_stages_us``).
* Tracking, over TRACK: the pose against r at the pose's time, RMSE per axis
  after ``transient_s`` of tracking (the paper's metric).

Memory is bounded whatever the flight's length (issue #14: per-tick lists grew
27 kB/s): timing goes into :class:`nrd.core.quantiles.BoundedQuantiles` (exact for
the first 30,000 samples, a 1 % histogram after), tracking into running sums of the
squared error per axis from ``transient_s`` on.
* The commanded input over TRACK, from any controller's generic setpoint: the
  largest |body rate| and the thrust range (rate + thrust setpoints only: NaN
  inputs are skipped), and the fraction of tracking ticks in which an input
  barrier acted.
"""

from __future__ import annotations

import math
from typing import Optional


from nrd.core.quantiles import BoundedQuantiles
from nrd.daemon.stages import TickStages

__all__ = ["FlightMetrics"]


def _round(v, n=4):
    return None if v is None else round(float(v), n)


class FlightMetrics:
    """Accumulates per-tick samples; :meth:`summary` turns them into summary.json fields."""

    def __init__(self, *, viewer: bool = False, transient_s: float = 0.0) -> None:
        self.samples: dict[str, BoundedQuantiles] = {k: BoundedQuantiles() for k in
                                                     ("compute_us", "jitter_ms", "latency_ms")}
        if viewer:
            self.samples["viewer_us"] = BoundedQuantiles()
        self.stages = TickStages()  #: per-stage time of the streaming ticks (nrd.daemon.stages)
        self.transient_s = float(transient_s)
        self._sq_err = [0.0, 0.0, 0.0]  # sum of (p - r)^2 per axis over tracking ticks after transient_s
        self._n_err = 0
        self.max_abs_rate = 0.0
        self.thrust_range = (math.inf, -math.inf)
        self.input_ticks = 0  # tracking ticks with a finite rate + thrust command
        self.barrier_ticks = 0
        self.track_ticks = 0

    def timing(self, compute_us: float, jitter_ms: float, latency_ms: float) -> None:
        s = self.samples
        s["compute_us"].add(compute_us)
        s["jitter_ms"].add(jitter_ms)
        s["latency_ms"].add(latency_ms)  # non-finite (no pose yet) is skipped

    def viewer_cost(self, us: float) -> None:
        self.samples["viewer_us"].add(us)

    def tracking(self, t_track: float, pos_ned_m, ref_ned_m, sp) -> None:
        """One TRACK tick: the pose and r at its time; ``sp`` the setpoint sent (or None)."""
        if t_track >= self.transient_s:
            for i in range(3):
                e = float(pos_ned_m[i]) - float(ref_ned_m[i])
                self._sq_err[i] += e * e
            self._n_err += 1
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

    def rmse(self) -> tuple[Optional[float], dict]:
        """(3-D RMSE, per-axis RMSE) over the tracking after ``transient_s``; None without samples."""
        n = self._n_err
        if n == 0:
            return None, {"x": None, "y": None, "z": None}
        rmse = math.sqrt(sum(self._sq_err) / n)
        return rmse, {k: math.sqrt(self._sq_err[i] / n) for i, k in enumerate("xyz")}

    def summary(self, transient_s: Optional[float] = None) -> dict:
        if transient_s is not None and float(transient_s) != self.transient_s:
            raise ValueError(f"these metrics cut {self.transient_s:g} s of transient, not {transient_s:g} s: "
                             "pass transient_s when they are made")
        transient_s = self.transient_s
        rmse, axes = self.rmse()
        has_inputs = self.input_ticks > 0
        out = {
            "rmse_m": _round(rmse),
            "rmse_axes_m": {k: _round(v) for k, v in axes.items()},
            "transient_s": transient_s,
            "max_abs_rate_rad_s": round(self.max_abs_rate, 4) if has_inputs else None,
            "thrust_range_n": [round(v, 4) for v in self.thrust_range] if has_inputs else None,
            "cbf_active_fraction": round(self.barrier_ticks / self.track_ticks, 4) if has_inputs else None,
            "compute_us": self.samples["compute_us"].summary(),
            "loop_jitter_ms": self.samples["jitter_ms"].summary(),
            "latency_ms": self.samples["latency_ms"].summary(),
            "tick_stages_us": self.stages.summary(),
        }
        if "viewer_us" in self.samples:
            v = self.samples["viewer_us"]
            out["viewer_us"] = {**v.summary(), "max": round(v.max if v.count else 0.0, 1)}
        return out
