"""From the identification flight's record to the vehicle's numbers, each with a 95 % interval.  Pure.

Input: the rows of :class:`nrd.identify.excite.ExcitationController` (:data:`~nrd.identify.excite.RECORD_COLUMNS`).
Timing: a command counts from when PX4 received it, ``t_s + rtt/2`` (the median TIMESYNC round trip of the record,
the link's own delay split evenly), and a response at the time PX4 stamped it (mapped to our clock by TIMESYNC);
so the dead times are the vehicle's (rate loop, motors, estimator), not the link's.

* **hover throttle** u_h: the level of the sent throttle over the hover window (``fit_mean``);
* **thrust**: the base thrust curve's scale s with ``s F(u_h) = m g`` (mass given: the config's or ``--mass``), or
  the effective mass ``F(u_h) / g`` (``--thrust-known``);
* **thrust lag**: dead time and lag of the vertical specific force ``(g - a_z) / R_33`` (a from PX4's velocity)
  after the throttle, over the throttle-step window (:func:`~nrd.identify.fits.fit_lag`);
* **rate loop** p, q, r: dead time and first-order lag of the body rate after the rate command, over the axis's
  pulses (nr-plus's model form); the second order (underdamped) is fitted too and BIC's choice reported;
* **drag** x, y: ``a_drag = a - f_thrust`` against the velocity over the legs' cruise: ``a_drag = -d v``; in N/(m/s)
  with the mass (nr-plus's ``drag_n_per_mps``).

A number whose fit is not usable -- its channel not excited by the flight, R^2 below ``identify.min_r2``, an
interval wider than ``identify.max_rel_ci`` of it, or an interval reaching the edge of the search grid (a lag
beyond :data:`nrd.identify.fits.TAU_GRID_S`) -- is not identified: ``Result.fallbacks`` names it with the reason,
``Result.warnings`` says so, and the written config keeps the base config's value for it; every number that was
identified is kept.  Only a record too short to fit anything, or a flight that identified nothing, is a problem
(``Result.problems``: nothing is written, :mod:`nrd.identify.run`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from nrd.core.frames import GRAVITY_MPS2
from nrd.identify.excite import RECORD_COLUMNS
from nrd.identify.fits import (Estimate, Fit, effective_mass, fit_drag, fit_lag_pair, fit_mean,
                                hover_thrust_scale)
from nrd.identify.plan import cruise_windows, excitations

__all__ = ["Result", "analyze", "record_array"]

_C = {name: i for i, name in enumerate(RECORD_COLUMNS)}
_CHANNELS = ("thrust", "p", "q", "r")


@dataclass
class Result:
    """The identified numbers (Estimates), the fits behind them, and why any is refused."""

    hover_throttle: Optional[Estimate] = None
    thrust_scale: Optional[Estimate] = None  #: s with s F_base(u) = F_true(u) (mass given)
    mass_kg: Optional[Estimate] = None  #: the effective mass F_base(u_h) / g (thrust curve given)
    dead_s: dict = field(default_factory=dict)  #: channel -> Estimate
    tau_s: dict = field(default_factory=dict)  #: channel -> Estimate (first-order or the equivalent lag)
    models: dict = field(default_factory=dict)  #: channel -> 'fopdt' | 'sopdt'
    drag_per_s: dict = field(default_factory=dict)  #: axis -> Estimate of d (1/s)
    fits: dict = field(default_factory=dict)  #: name -> Fit
    link_rtt_s: float = math.nan
    problems: list = field(default_factory=list)  #: any of these: nothing is written
    warnings: list = field(default_factory=list)  #: a number not identified, the base config's kept
    #: what was not identified and why: 'thrust', 'p', 'q', 'r' (a lag channel), 'drag_x', 'drag_y', 'hover'
    fallbacks: dict = field(default_factory=dict)

    def fall_back(self, key: str, label: str, why: str, kept: str) -> None:
        """``key`` is not identified (``why``): the base config's ``kept`` stays, with a warning."""
        self.fallbacks[key] = why
        self.warnings.append(f"{label}: {why}; the base config's {kept} is kept")

    def to_dict(self) -> dict:
        est = lambda e: None if e is None else e.to_dict()  # noqa: E731
        return {"hover_throttle": est(self.hover_throttle), "thrust_scale": est(self.thrust_scale),
                "mass_kg": est(self.mass_kg), "dead_s": {k: est(v) for k, v in self.dead_s.items()},
                "tau_s": {k: est(v) for k, v in self.tau_s.items()}, "models": dict(self.models),
                "drag_per_s": {k: est(v) for k, v in self.drag_per_s.items()},
                "fits": {k: v.to_dict() for k, v in self.fits.items()},
                "link_rtt_ms": None if not math.isfinite(self.link_rtt_s) else round(self.link_rtt_s * 1e3, 2),
                "problems": list(self.problems), "warnings": list(self.warnings),
                "fallbacks": dict(self.fallbacks)}


def record_array(rows: Sequence[tuple]) -> tuple[np.ndarray, list]:
    """(float array of the numeric columns, excitation labels) of the recorded rows."""
    labels = [r[_C["excitation"]] for r in rows]
    num = np.array([[math.nan if i == _C["excitation"] else float(v) for i, v in enumerate(r)] for r in rows],
                   dtype=float)
    return num, labels


def _unique_poses(R: np.ndarray) -> np.ndarray:
    """The rows whose pose is new (a pose held over two ticks is one sample), in time order."""
    t = R[:, _C["t_pose_s"]]
    keep = np.ones(len(t), dtype=bool)
    keep[1:] = np.diff(t) > 1e-6
    return R[keep]


def _window(t_rel: np.ndarray, t0: float, t1: float) -> np.ndarray:
    return (t_rel >= t0) & (t_rel < t1)


def _rot33_and_col(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R[2, 2] and R[:2, 2] (body z in NED) of unit quaternions w, x, y, z (rows)."""
    w, x, y, z = q.T
    r02 = 2.0 * (x * z + w * y)
    r12 = 2.0 * (y * z - w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    return r22, np.column_stack([r02, r12])


#: the acceleration's smoothing: a Savitzky-Golay derivative (quadratic, ACCEL_WINDOW_S wide) of the velocity
#: resampled on a uniform ACCEL_GRID_S grid: symmetric, so it adds no lag (a lag would bias the thrust dead time)
ACCEL_GRID_S = 0.005
ACCEL_WINDOW_S = 0.095


def _accel(P: np.ndarray) -> np.ndarray:
    """NED acceleration from PX4's velocity at its sample times (zero-phase smoothed derivative, above)."""
    from scipy.signal import savgol_filter

    t = P[:, _C["t_pose_s"]]
    v = P[:, [_C["vx"], _C["vy"], _C["vz"]]]
    if len(t) < 8:
        return np.gradient(v, t, axis=0)
    grid = np.arange(t[0], t[-1], ACCEL_GRID_S)
    n_win = int(round(ACCEL_WINDOW_S / ACCEL_GRID_S)) | 1
    out = np.empty_like(v)
    for i in range(3):
        vg = np.interp(grid, t, v[:, i])
        ag = savgol_filter(vg, n_win, 2, deriv=1, delta=ACCEL_GRID_S, mode="interp")
        out[:, i] = np.interp(t, grid, ag)
    return out


def analyze(rows: Sequence[tuple], settings, thrust_model, mass_kg: float, *, thrust_known: bool = False) -> Result:
    """The numbers of the module docstring from the record ``rows``; ``thrust_model`` the base config's."""
    res = Result()
    if len(rows) < 200:
        res.problems.append(f"only {len(rows)} records of tracking: the identification flight did not complete its "
                            "sequence")
        return res
    R, _labels = record_array(rows)
    rtt = R[:, _C["rtt_s"]]
    res.link_rtt_s = float(np.nanmedian(rtt)) if np.isfinite(rtt).any() else 0.0
    up = res.link_rtt_s / 2.0  # the link's one-way delay: the commands reach PX4 this much later
    t_rel = R[:, _C["t_rel_s"]]
    t_cmd = R[:, _C["t_s"]] + up
    P = _unique_poses(R)
    tp_rel = P[:, _C["t_rel_s"]] - (P[:, _C["t_s"]] - P[:, _C["t_pose_s"]])  # the pose's own time, from tracking
    t_pose = P[:, _C["t_pose_s"]]
    ex = excitations(settings)
    s = settings

    # hover throttle: the sent throttle's level over the hover window (its second half: settled)
    hw = _window(t_rel, 0.5 * s.hover_s, s.hover_s)
    fit = fit_mean(R[hw, _C["throttle"]], unit="")
    res.fits["hover_throttle"] = fit
    res.hover_throttle = fit.params.get("mean") if fit.problem is None else None
    if res.hover_throttle is None:
        res.fall_back("hover", "hover throttle", f"no steady hover was recorded ({fit.problem})",
                      "mass and thrust curve")
    else:
        if thrust_known:
            res.mass_kg = effective_mass(thrust_model, res.hover_throttle, GRAVITY_MPS2)
        else:
            res.thrust_scale = hover_thrust_scale(thrust_model, mass_kg, res.hover_throttle, GRAVITY_MPS2)

    # the rate loop, per axis: the body rate after the commands sent (pulses and the holding controller's own)
    for axis, name in enumerate(("p", "q", "r")):
        mine = [e for e in ex if e.kind == "rate" and e.axis == axis]
        t0, t1 = mine[0].t0_s - 0.5, mine[-1].t1_s + s.recover_s
        cw = _window(t_rel, t0, t1)
        pw = _window(tp_rel, t0 + 0.2, t1)
        _take_lag(res, name, t_cmd[cw], R[cw, _C[f"{name}_cmd"]], t_pose[pw], P[pw, _C[name]], s.min_r2)

    # thrust: the vertical specific force after the throttle
    steps = [e for e in ex if e.kind == "throttle"]
    t0, t1 = steps[0].t0_s - 0.5, steps[-1].t1_s + s.recover_s
    cw = _window(t_rel, t0, t1)
    pw = _window(tp_rel, t0 + 0.2, t1)
    a = _accel(P)
    r22, r_h = _rot33_and_col(P[:, [_C["qw"], _C["qx"], _C["qy"], _C["qz"]]])
    f_spec = (GRAVITY_MPS2 - a[:, 2]) / np.clip(r22, 0.5, None)  # thrust / m, from the vertical balance
    _take_lag(res, "thrust", t_cmd[cw], R[cw, _C["throttle"]], t_pose[pw], f_spec[pw], s.min_r2)

    # drag over the legs' cruise: a_drag = a - f_thrust_horizontal, f from the vertical balance
    if s.leg_length_m > 0.0:
        f_h = -f_spec[:, None] * r_h  # thrust acts along body -z
        a_drag = a[:, :2] - f_h
        v = P[:, [_C["vx"], _C["vy"]]]
        for axis, name in enumerate(("x", "y")):
            wins = [(w0, w1) for (w0, w1, ax) in cruise_windows(s) if ax == axis]
            sel = np.zeros(len(P), dtype=bool)
            for w0, w1 in wins:
                sel |= _window(tp_rel, w0 + 0.3, w1)  # the cruise, after the ramp's transient
            fits = fit_drag(np.column_stack([v[sel, axis], np.zeros(sel.sum()), np.zeros(sel.sum())]),
                            np.column_stack([a_drag[sel, axis], np.zeros(sel.sum()), np.zeros(sel.sum())]))
            f = fits["x"]
            res.fits[f"drag_{name}"] = f
            d = f.params.get("d_per_s") or next(iter(f.params.values()), None)
            why = f.problem
            if why is None and d is not None and not (d.hi - d.lo) / 2.0 <= max(s.max_rel_ci * abs(d.value),
                                                                               DRAG_CI_HALF_PER_S):
                why = (f"d = {d.value:.3g} 1/s has a 95 % interval [{d.lo:.3g}, {d.hi:.3g}], wider than "
                       f"identify.max_rel_ci {s.max_rel_ci:g} of it (gusts? fly longer legs, leg_length_m)")
            if why is not None:
                res.fall_back(f"drag_{name}", f"drag {name}", why, "drag")
            elif d is not None:
                res.drag_per_s[name] = d
    else:
        for name in ("x", "y"):
            res.fall_back(f"drag_{name}", f"drag {name}", "not excited: identify.leg_length_m is 0 (no legs flown)",
                          "drag")

    # the quality gates: a channel that fails one keeps the base config's numbers; the others are kept
    for key in ("thrust", "p", "q", "r"):
        f = res.fits.get(f"fopdt_{key}")
        if f is None:
            continue
        why = _lag_gate(f, s)
        if why is not None:
            res.dead_s.pop(key, None)
            res.tau_s.pop(key, None)
            res.fall_back(key, f"{key} lag", why, f"{key} dead time and lag")
    if res.hover_throttle is None and not res.dead_s and not res.drag_per_s:
        res.problems.append("nothing was identified: " + "; ".join(res.warnings))
    return res


#: a drag coefficient's interval half-width accepted whatever its value, 1/s (a near-zero drag)
DRAG_CI_HALF_PER_S = 0.03
#: a dead time may sit at 0 (a motor with no delay); its interval is judged by its width: this much is always
#: accepted, s
DEAD_CI_WIDTH_S = 0.025


def _lag_gate(fit: Fit, s) -> Optional[str]:
    """Why a lag fit is refused, or None: its own problem, R^2 below ``min_r2``, a lag whose 95 % interval is
    wider than ``max_rel_ci`` of it, a dead time whose interval is wider than ``max_rel_ci`` of the response time
    (dead time + lag), and at least DEAD_CI_WIDTH_S."""
    if fit.problem:
        return fit.problem
    if not fit.r2 >= s.min_r2:
        return f"{fit.model} fit R^2 {fit.r2:.3g} is below identify.min_r2 {s.min_r2:g}"
    tau = fit.params.get("tau_s") if fit.model == "fopdt" else fit.params.get("tau_eq_s")
    if tau is not None and not (tau.hi - tau.lo) / 2.0 <= s.max_rel_ci * abs(tau.value):
        return (f"the lag {tau.value * 1e3:.1f} ms has a 95 % interval [{tau.lo * 1e3:.1f}, {tau.hi * 1e3:.1f}] ms, "
                f"wider than identify.max_rel_ci {s.max_rel_ci:g} of it")
    dead = fit.params.get("dead_s")
    allowed = max(DEAD_CI_WIDTH_S, s.max_rel_ci * (dead.value + (tau.value if tau is not None else 0.0))) \
        if dead is not None else 0.0
    if dead is not None and not dead.hi - dead.lo <= allowed:
        return (f"the dead time {dead.value * 1e3:.1f} ms has a 95 % interval [{dead.lo * 1e3:.1f}, "
                f"{dead.hi * 1e3:.1f}] ms, wider than {allowed * 1e3:.0f} ms (identify.max_rel_ci of the "
                "response time, at least 25 ms)")
    return None


def _take_lag(res: Result, name: str, t_cmd, u, t_y, y, min_r2: float) -> None:
    """The model BIC prefers (reported: ``models``, ``fits['lag_<name>']``) and the first-order fit whose dead time
    and lag nr-plus's model takes (``dead_s``, ``tau_s``, ``fits['fopdt_<name>']``): nr-plus models a dead time
    and a first-order lag, and the best such pair is the FOPDT least-squares fit, not the second order's
    equivalent."""
    first, best = fit_lag_pair(t_cmd, u, t_y, y, min_r2=min_r2)
    res.fits[f"lag_{name}"] = best
    res.models[name] = best.model
    res.fits[f"fopdt_{name}"] = first
    if first.params.get("dead_s") is not None:
        res.dead_s[name] = first.params["dead_s"]
    if first.params.get("tau_s") is not None:
        res.tau_s[name] = first.params["tau_s"]
