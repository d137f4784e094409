"""``nrd bench controller``: wall time of one full NR controller step.

One step = prediction, Jacobian solve, barrier functions and integration
(:meth:`nrd.control.nr_flow.NRController.update`), measured with
``time.perf_counter_ns`` around each call on a stream of realistic states
(a vehicle flying the horizontal circle with small attitude and velocity
perturbations, seeded), after a warm-up.  Reports median and p99 in
microseconds.  Timing lives only here, never in unit tests.
"""

from __future__ import annotations

import gc
import math
import time

import numpy as np

from nrd.bench.stats import summarize
from nrd.control.nr_flow import NRConfig, NRController

__all__ = ["bench_controller"]


def _states(n: int, seed: int) -> list[tuple[list[float], list[float], tuple[float, ...]]]:
    rng = np.random.default_rng(seed)
    out = []
    w, R = 2.0, 0.8
    for k in range(n):
        t = 0.01 * k
        x = [R * math.cos(w * t), R * math.sin(w * t), -1.25, -R * w * math.sin(w * t), R * w * math.cos(w * t), 0.0,
             0.0, 0.0, 0.0]
        x = (np.array(x) + rng.normal(0.0, [0.02] * 3 + [0.05] * 3 + [0.05, 0.05, 0.02])).tolist()
        r = [R * math.cos(w * (t + 0.8)), R * math.sin(w * (t + 0.8)), -1.25, 0.0]
        u = (16.6 + rng.normal(0.0, 0.5), *rng.uniform(-0.8, 0.8, 3))
        out.append((x, r, u))
    return out


def _timed(calls, warmup: int) -> list[float]:
    """Wall time (us) of each call in ``calls`` after the first ``warmup``, the garbage collector off."""
    clock = time.perf_counter_ns
    samples = []
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for i, call in enumerate(calls):
            t0 = clock()
            call()
            t1 = clock()
            if i >= warmup:
                samples.append((t1 - t0) / 1000.0)
    finally:
        if gc_was_enabled:
            gc.enable()
    return samples


def _step_calls(controller: NRController, n: int, seed: int) -> list:
    update = controller.update
    return [(lambda x=x, r=r, u=u: update(u, x, r, 0.01)) for x, r, u in _states(n, seed)]


def _nr_plus(compiled):
    from nrd.app.config import NRPlusConfig
    from nrd.control.nr_plus import NRPlusController
    from nrd.control.reference_inputs import ReferenceInputs
    from nrd.trajectories import make_trajectory

    cfg = NRPlusConfig().apply(NRConfig())
    ctl = NRPlusController(cfg, compiled=compiled)
    traj = make_trajectory("circle_horizontal", period_s=3.14)
    ref = ReferenceInputs(traj, cfg.mass_kg, cfg.predictor, drag_n_per_mps=cfg.drag_n_per_mps)
    ctl.reset(None, 0.0)
    return ctl, ref, traj


def _nr_plus_calls(n: int, seed: int, compiled=None) -> list:
    """One :meth:`nrd.control.nr_plus.NRPlusController.step` each with the recommended set (``nr_plus`` defaults):
    latency compensation, actuator history, reference input profile (tabulated), drag, nonlinear RK4 with
    the exact Jacobian, integral, barriers -- on the horizontal circle with the same perturbed states.
    Their random inputs put the Newton step far outside the box: every tick runs all three rungs of the
    large-error ladder (the worst case).  ``compiled`` as :class:`NRPlusController` (False: the reference)."""
    from nrd.control.nr_plus import Measurement

    ctl, ref, _ = _nr_plus(compiled)

    def call(i, x, u):
        ctl.u = u
        ctl.step(Measurement(x, 3.0 + 0.01 * i - 0.015, 3.0 + 0.01 * i + 0.0075), ref, 0.01)

    return [(lambda i=i, x=x, u=u: call(i, x, u)) for i, (x, _, u) in enumerate(_states(n, seed))]


class _Tracking:
    """The in-flight tick of nr-plus: closed loop on the horizontal circle, the plant the controller's own
    point-mass model (:func:`nrd.control.nr_plus.propagate_state`, the command applied as sent) started on the
    reference, measured with tracking-sized noise (2 mm, 1 cm/s, 0.2 deg): mostly the base horizon alone.  The
    pose carries body rates as PX4's does (so the rate-lag estimator runs, as in flight): the commanded rates
    through a first-order lag of the config's time constants, with 0.005 rad/s of noise.
    :meth:`run` flies on from where the last call stopped; ``engaged`` counts the timed steps on the ladder."""

    def __init__(self, seed: int):
        self.ctl, self.ref, traj = _nr_plus(None)
        self.rng = np.random.default_rng(seed)
        s = traj.sample(0.0)
        self.x = [*s.pos_ned_m, *s.vel_ned_mps, 0.0, 0.0, float(s.yaw_rad)]
        self.k = 0
        self.rates = [0.0, 0.0, 0.0]
        self._keep = [math.exp(-0.01 / tau) if tau > 0.0 else 0.0 for tau in self.ctl.config.actuator_tau_s[1:4]]
        self.engaged = 0
        self.timed = 0

    def run(self, ticks: int, timed: bool = True) -> list[float]:
        """``ticks`` closed-loop ticks; their step times (us) when ``timed``."""
        from nrd.control.nr_plus import Measurement, propagate_state

        ctl, ref, rng, clock = self.ctl, self.ref, self.rng, time.perf_counter_ns
        samples = []
        for _ in range(ticks):
            self.k += 1
            t = 0.01 * self.k
            self.x = propagate_state(self.x, ctl.u, 0.01, ctl.config.mass_kg)
            self.rates = [c + (w - c) * a for w, c, a in zip(self.rates, ctl.u[1:4], self._keep)]
            meas = Measurement((np.asarray(self.x) + rng.normal(0.0, [0.002] * 3 + [0.01] * 3 + [0.0035] * 3)).tolist(),
                               t - 0.015, t + 0.0075, (np.asarray(self.rates) + rng.normal(0.0, 0.005, 3)).tolist())
            t0 = clock()
            ctl.step(meas, ref, 0.01)
            t1 = clock()
            if timed:
                samples.append((t1 - t0) / 1000.0)
                self.timed += 1
                self.engaged += ctl.blend > 0.0
        return samples


def _timed_gc_off(fn):
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        return fn()
    finally:
        if gc_was_enabled:
            gc.enable()


def _median(values) -> float:
    v = sorted(values)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def bench_controller(n_linear: int = 20000, n_nonlinear: int = 2000, seed: int = 1, rounds: int = 10) -> dict:
    """{"linear_step_us", "nonlinear_step_us", "nr_plus_step_us", "nr_plus_tracking_step_us",
    "nr_plus_python_step_us"}: each {median, p99, max, n} in us; ``nr_plus_tracking_ladder_share``; ``backend``
    (:func:`nrd.control.compiled.backend`: which path ran); ``ratios`` (issue #27's) and ``rounds``.

    The linear, nonlinear, nr-plus and tracking steps are timed interleaved, in ``rounds`` rounds of a
    ``1/rounds`` share of each: this VM's speed moves by up to 2x between seconds (the linear step 9 us in one
    run, 16 us in the next), so a ratio of two medians measured a minute apart says more about the machine than
    about the code.  ``ratios``: the median over rounds of each round's nr-plus median / linear median (and
    tracking / linear), nr-plus p99 / its median over all steps, the reference path / the compiled one (timed
    after, apart).  ``rounds`` keeps each round's medians."""
    from nrd.control.compiled import backend

    rounds = max(1, min(int(rounds), n_linear, n_nonlinear))
    lin_calls = _step_calls(NRController(NRConfig(predictor="linear")), n_linear + 500, seed)
    nonlin_calls = _step_calls(NRController(NRConfig(predictor="nonlinear")), n_nonlinear + 50, seed)
    plus_calls = _nr_plus_calls(n_nonlinear + 50, seed)
    tracking = _Tracking(seed)
    for warm in (lin_calls[:500], nonlin_calls[:50], plus_calls[:50]):
        _timed(warm, len(warm))
    tracking.run(150, timed=False)  # 1 s to settle onto the circle first (the start is not ramped), then warm-up
    samples = {"linear": [], "nonlinear": [], "nr_plus": [], "tracking": []}
    per_round = {"linear": [], "nonlinear": [], "nr_plus": [], "tracking": []}

    def slice_of(calls, skip, n, r):
        return calls[skip + r * n // rounds: skip + (r + 1) * n // rounds]

    for r in range(rounds):
        got = {"linear": _timed(slice_of(lin_calls, 500, n_linear, r), 0),
               "nonlinear": _timed(slice_of(nonlin_calls, 50, n_nonlinear, r), 0),
               "nr_plus": _timed(slice_of(plus_calls, 50, n_nonlinear, r), 0),
               "tracking": _timed_gc_off(lambda: tracking.run((r + 1) * n_nonlinear // rounds
                                                              - r * n_nonlinear // rounds))}
        for key, v in got.items():
            samples[key].extend(v)
            per_round[key].append(round(_median(v), 3))
    out = {"linear_step_us": summarize(samples["linear"]),
           "nonlinear_step_us": summarize(samples["nonlinear"]),
           "nr_plus_step_us": summarize(samples["nr_plus"]),
           "nr_plus_tracking_step_us": summarize(samples["tracking"]),
           "nr_plus_tracking_ladder_share": round(tracking.engaged / max(1, tracking.timed), 3)}
    python = _nr_plus_calls(max(100, n_nonlinear // 4) + 20, seed, compiled=False)
    out["nr_plus_python_step_us"] = summarize(_timed(python, 20))
    out["backend"] = backend().as_dict()
    plus = out["nr_plus_step_us"]
    lin = per_round["linear"]
    out["ratios"] = {
        "nr_plus_over_linear": round(_median([p / q for p, q in zip(per_round["nr_plus"], lin)]), 2),
        "nr_plus_tracking_over_linear": round(_median([p / q for p, q in zip(per_round["tracking"], lin)]), 2),
        "nr_plus_p99_over_median": round(plus["p99"] / plus["median"], 2),
        "python_over_compiled": round(out["nr_plus_python_step_us"]["median"] / plus["median"], 2)}
    out["rounds"] = {"n": rounds, **{f"{k}_median_us": v for k, v in per_round.items()}}
    return out
