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


def _time_steps(controller: NRController, n: int, warmup: int, seed: int) -> list[float]:
    update = controller.update
    return _timed([(lambda x=x, r=r, u=u: update(u, x, r, 0.01)) for x, r, u in _states(n + warmup, seed)], warmup)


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


def _time_nr_plus_steps(n: int, warmup: int, seed: int, compiled=None) -> list[float]:
    """One :meth:`nrd.control.nr_plus.NRPlusController.step` with the recommended set (``nr_plus`` defaults):
    latency compensation, actuator history, reference input profile (tabulated), drag, nonlinear RK4 with
    the exact Jacobian, integral, barriers -- on the horizontal circle with the same perturbed states.
    Their random inputs put the Newton step far outside the box: every tick runs all three rungs of the
    large-error ladder (the worst case).  ``compiled`` as :class:`NRPlusController` (False: the reference)."""
    from nrd.control.nr_plus import Measurement

    ctl, ref, _ = _nr_plus(compiled)

    def call(i, x, u):
        ctl.u = u
        ctl.step(Measurement(x, 3.0 + 0.01 * i - 0.015, 3.0 + 0.01 * i + 0.0075), ref, 0.01)

    calls = [(lambda i=i, x=x, u=u: call(i, x, u)) for i, (x, _, u) in enumerate(_states(n + warmup, seed))]
    return _timed(calls, warmup)


def _time_nr_plus_tracking(n: int, warmup: int, seed: int) -> tuple[list[float], float]:
    """The in-flight tick of nr-plus: closed loop on the horizontal circle, the plant the controller's own
    point-mass model (:func:`nrd.control.nr_plus.propagate_state`, the command applied as sent) started on the
    reference, measured with tracking-sized noise (2 mm, 1 cm/s, 0.2 deg): mostly the base horizon alone.
    Returns (us per step, the share of timed steps on which the ladder was engaged)."""
    ctl, ref, traj = _nr_plus(None)
    rng = np.random.default_rng(seed)
    s = traj.sample(0.0)
    x = [*s.pos_ned_m, *s.vel_ned_mps, 0.0, 0.0, float(s.yaw_rad)]
    clock = time.perf_counter_ns
    samples, engaged = [], []
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        _track(ctl, ref, x, rng, n + warmup + 100, warmup + 100, clock, samples, engaged)
    finally:
        if gc_was_enabled:
            gc.enable()
    return samples, sum(engaged) / max(1, len(engaged))


def _track(ctl, ref, x, rng, ticks, skip, clock, samples, engaged) -> None:
    from nrd.control.nr_plus import Measurement, propagate_state

    for k in range(ticks):  # 1 s to settle onto the circle first (the start is not ramped)
        t = 0.01 * (k + 1)
        x = propagate_state(x, ctl.u, 0.01, ctl.config.mass_kg)
        meas = Measurement((np.asarray(x) + rng.normal(0.0, [0.002] * 3 + [0.01] * 3 + [0.0035] * 3)).tolist(),
                           t - 0.015, t + 0.0075)
        t0 = clock()
        ctl.step(meas, ref, 0.01)
        t1 = clock()
        if k >= skip:
            samples.append((t1 - t0) / 1000.0)
            engaged.append(ctl.blend > 0.0)


def bench_controller(n_linear: int = 20000, n_nonlinear: int = 2000, seed: int = 1) -> dict:
    """{"linear_step_us", "nonlinear_step_us", "nr_plus_step_us", "nr_plus_tracking_step_us",
    "nr_plus_python_step_us"}: each {median, p99, max, n} in us; ``nr_plus_tracking_ladder_share``; ``backend``
    (:func:`nrd.control.compiled.backend`: which path ran); ``ratios`` (issue #27's: nr-plus median / linear
    median, nr-plus p99 / its median, the reference path / the compiled one)."""
    from nrd.control.compiled import backend

    lin = NRController(NRConfig(predictor="linear"))
    nonlin = NRController(NRConfig(predictor="nonlinear"))
    out = {
        "linear_step_us": summarize(_time_steps(lin, n_linear, 500, seed)),
        "nonlinear_step_us": summarize(_time_steps(nonlin, n_nonlinear, 50, seed)),
        "nr_plus_step_us": summarize(_time_nr_plus_steps(n_nonlinear, 50, seed)),
    }
    tracking, share = _time_nr_plus_tracking(n_nonlinear, 50, seed)
    out["nr_plus_tracking_step_us"] = summarize(tracking)
    out["nr_plus_tracking_ladder_share"] = round(share, 3)
    out["nr_plus_python_step_us"] = summarize(_time_nr_plus_steps(max(100, n_nonlinear // 4), 20, seed,
                                                                  compiled=False))
    out["backend"] = backend().as_dict()
    lin_m, plus = out["linear_step_us"]["median"], out["nr_plus_step_us"]
    out["ratios"] = {"nr_plus_over_linear": round(plus["median"] / lin_m, 2),
                     "nr_plus_tracking_over_linear": round(out["nr_plus_tracking_step_us"]["median"] / lin_m, 2),
                     "nr_plus_p99_over_median": round(plus["p99"] / plus["median"], 2),
                     "python_over_compiled": round(out["nr_plus_python_step_us"]["median"] / plus["median"], 2)}
    return out
