"""The Newton-Raphson flow tracking controller (paper eq. 7 with Algorithm 1).

    udot = alpha * ( J^-1 (r(t+T) - rho(x, u)) + eta ),   J = d rho / du,

integrated by forward Euler with the *measured* tick interval dt (capped at
``dt_max_s``); the controller's state is the current input
u = [thrust_n, p, q, r] (N, rad/s FRD).  alpha is per channel
[thrust, p, q, r]; eta is the integral-CBF correction of :mod:`nrd.control.barriers`
that keeps thrust and rates inside their limits.  The yaw component of the
error is the shortest angle.  Conversion of thrust to a throttle happens only at
the output, in :mod:`nrd.core.thrust_models`.

Paper defaults: alpha 30 on every channel, T = 0.8 s, gamma 1, rates within
+-0.8 rad/s, 100 Hz.  Thrust limits 0.5..27 N are the authors' code's, for their
1.69 kg x500 v2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from nrd.core.config import ConfigError, bounded, one_of
from nrd.control.barriers import Barrier, box_limited_rate, icbf_correction
from nrd.control.linear_predictor import LinearPredictor
from nrd.control.model import point_mass_dynamics
from nrd.control.nonlinear_predictor import NonlinearPredictor
from nrd.core.frames import GRAVITY_MPS2, wrap_pi

__all__ = ["NRConfig", "NRStep", "NRController", "make_predictor", "hover_input", "box_limited_euler", "wrap_yaw"]


@dataclass(frozen=True)
class NRConfig:
    """Parameters of the NR flow controller (YAML section ``controller``)."""

    predictor: str = one_of("linear", ("linear", "nonlinear"), doc="prediction model rho")
    horizon_s: float = bounded(0.8, 0.05, 5.0, unit="s", doc="prediction horizon T")
    alpha: tuple[float, float, float, float] = bounded((30.0, 30.0, 30.0, 30.0), 0.0, 1000.0, lo_open=True,
                                                       doc="NR speed-up per channel [thrust, p, q, r]")
    gamma: float = bounded(1.0, 0.0, 1000.0, lo_open=True, doc="I-CBF gain (effective alpha*gamma)")
    rate_limit_radps: tuple[float, float, float] = bounded((0.8, 0.8, 0.8), 0.0, 20.0, lo_open=True, unit="rad/s",
                                                           doc="|p|, |q|, |r| limits")
    thrust_min_n: float = bounded(0.5, 0.0, 1000.0, unit="N")
    thrust_max_n: float = bounded(27.0, 0.0, 1000.0, lo_open=True, unit="N")
    mass_kg: float = bounded(1.69, 0.01, 100.0, unit="kg", doc="vehicle mass used by the predictor")
    gravity_mps2: float = bounded(GRAVITY_MPS2, 1.0, 30.0, unit="m/s^2",
                                  doc="gravity g of every prediction model (default: standard gravity)")
    rk4_step_s: float = bounded(0.05, 0.001, 1.0, unit="s", doc="RK4 step of the nonlinear predictor")
    dt_max_s: float = bounded(0.05, 0.001, 1.0, unit="s", doc="cap on the measured tick interval")
    tilt_limit_deg: float = bounded(0.0, 0.0, 80.0, unit="deg", doc="optional tilt I-CBF (0 = off)")
    # --- variants beyond the paper (nrd.control.nr_plus); all off = the paper's controller exactly
    input_profile: bool = False  #: predict with u + u_ref(t+s) - u_ref(t) and feed u_ref' forward
    enhanced_feedforward: bool = False  #: add J^-1 (r'(t+T) - d rho/dt) to the flow ("enhanced" NR, for comparison)
    lag_compensation: bool = False  #: model the actuator's dead time + first-order lag in the prediction
    actuator_dead_s: tuple[float, float, float, float] = bounded((0.004, 0.038, 0.038, 0.038), 0.0, 0.5, unit="s",
                                                                 doc="actuator dead time [thrust, p, q, r]")
    actuator_tau_s: tuple[float, float, float, float] = bounded((0.0125, 0.051, 0.051, 0.051), 0.0, 1.0, unit="s",
                                                                doc="actuator time constant [thrust, p, q, r]")
    offset_ki_per_s: tuple[float, float, float, float] = bounded((0.0, 0.0, 0.0, 0.0), 0.0, 20.0, unit="1/s",
                                                                 doc="integral gain on the measured error [x, y, z, yaw] (0 = off)")
    offset_limit_m: float = bounded(0.5, 0.0, 5.0, lo_open=True, unit="m", doc="bound on the integral's target shift")
    disturbance_observer_radps: float = bounded(0.0, 0.0, 20.0, unit="rad/s",
                                                doc="bandwidth of the acceleration-disturbance observer (0 = off)")
    disturbance_limit_mps2: float = bounded(3.0, 0.0, 20.0, lo_open=True, unit="m/s^2",
                                            doc="bound on the estimated disturbance")
    thrust_gain_radps: float = bounded(0.0, 0.0, 10.0, unit="rad/s",
                                       doc="bandwidth of the thrust-gain estimator (mass / thrust-curve error; 0 = off)")
    thrust_gain_limit: float = bounded(0.3, 0.0, 0.9, lo_open=True,
                                       doc="the estimated thrust gain is kept within 1 +- this")
    drag_adapt_radps: float = bounded(0.0, 0.0, 10.0, unit="rad/s",
                                      doc="bandwidth (at 1 m/s) of the estimator of the drag the model misses (0 = off)")
    drag_adapt_limit_n_per_mps: float = bounded(5.0, 0.0, 100.0, lo_open=True, unit="N/(m/s)",
                                                doc="the largest extra drag it may estimate")
    rate_lag_adapt_s: float = bounded(0.0, 0.0, 60.0, unit="s",
                                      doc="time constant of the in-flight estimate of the rate loop's roll/pitch "
                                          "lag (nrd.control.rate_lag; 0 = off, the configured actuator_tau_s)")
    velocity_fusion_s: float = bounded(0.0, 0.0, 10.0, unit="s",
                                       doc="time constant of the velocity's correction toward the position's derivative "
                                           "(an estimator whose velocity disagrees with its position; 0 = off)")
    latency_compensation: bool = False  #: predict the pose forward to the time the command reaches PX4
    latency_default_s: float = bounded(0.0, 0.0, 0.5, unit="s", doc="one-way link latency before TIMESYNC measures it")
    profile_limit: str = one_of("clip", ("clip", "scale"), doc="reference input profile beyond the limits: clip each "
                                "sample, or scale the whole profile to fit")
    drag_n_per_mps: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), 0.0, 100.0, unit="N/(m/s)",
                                                         doc="linear drag [x, y, z] in the prediction and the reference inputs")
    infeasible_horizon_s: float = bounded(0.0, 0.0, 5.0, unit="s",
                                          doc="horizon for a reference beyond the rate/thrust limits (0 = horizon_s)")
    horizons_s: tuple[float, float, float, float] = bounded((0.0, 0.0, 0.0, 0.0), 0.0, 5.0, unit="s",
                                                            doc="per-channel horizon [x, y, z, yaw] (0 = horizon_s)")
    # --- large-error horizon schedule (nrd.control.nr_plus, docs/stability.md); 0 = off (the paper has none)
    large_error_horizon_s: float = bounded(0.0, 0.0, 5.0, unit="s",
                                           doc="long horizon blended in while the NR step leaves the barrier box (0 = off)")
    large_error_on: float = bounded(0.5, 0.0, 10.0, doc="NR step / box room at which the long horizon starts to blend in")
    large_error_full: float = bounded(1.0, 0.0, 10.0, lo_open=True,
                                      doc="NR step / box room at which the long horizon takes over fully")
    large_error_release_s: float = bounded(0.5, 0.0, 60.0, unit="s",
                                           doc="time constant of the blend's return to the base horizon")
    mid_error_horizon_s: float = bounded(0.0, 0.0, 5.0, unit="s",
                                         doc="middle horizon of the schedule, between horizon_s and large_error_horizon_s: "
                                             "the base blends into it, it into the long one (0 = off; not used "
                                             "at or below horizon_s)")
    mid_error_on: float = bounded(0.5, 0.0, 20.0, doc="base NR step / box room at which the middle horizon starts to "
                                                      "blend in")
    mid_error_full: float = bounded(1.0, 0.0, 20.0, lo_open=True,
                                    doc="base NR step / box room at which the middle horizon takes over fully")

    def __post_init__(self):
        g = self.gravity_mps2
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not 1.0 <= g <= 30.0:
            raise ConfigError("", "gravity_mps2", f"{g!r} m/s^2 is outside the allowed range [1, 30] m/s^2 "
                                                  f"(standard gravity {GRAVITY_MPS2})")
        if self.thrust_min_n >= self.thrust_max_n:
            raise ValueError(f"thrust_min_n ({self.thrust_min_n} N) must be below thrust_max_n ({self.thrust_max_n} N)")
        if self.large_error_horizon_s > 0.0 and not self.large_error_on < self.large_error_full:
            raise ValueError(f"large_error_on ({self.large_error_on}) must be below large_error_full "
                             f"({self.large_error_full})")
        if self.mid_error_horizon_s > 0.0 and self.large_error_horizon_s > 0.0:
            # a rung at or below the base horizon (a longer horizon_s set over the defaults) is simply not used
            if not self.mid_error_horizon_s < self.large_error_horizon_s:
                raise ValueError(f"mid_error_horizon_s ({self.mid_error_horizon_s} s) must be below "
                                 f"large_error_horizon_s ({self.large_error_horizon_s} s), or be 0 (off)")
            if not self.mid_error_on < self.mid_error_full:
                raise ValueError(f"mid_error_on ({self.mid_error_on}) must be below mid_error_full "
                                 f"({self.mid_error_full})")
        if self.predictor == "nonlinear" and self.rk4_step_s > self.horizon_s:
            raise ValueError(f"rk4_step_s ({self.rk4_step_s} s) must not exceed horizon_s ({self.horizon_s} s)")
        if self.variants:
            from nrd.control.profile_predictor import horizon_steps

            horizon_steps(self.channel_horizons_s, self.rk4_step_s)  # ValueError if a horizon is not whole steps
        hover = self.mass_kg * self.gravity_mps2
        if not self.thrust_min_n < hover < self.thrust_max_n:
            raise ValueError(
                f"hover thrust m*g = {hover:.2f} N for mass_kg {self.mass_kg} lies outside "
                f"[thrust_min_n, thrust_max_n] = [{self.thrust_min_n}, {self.thrust_max_n}] N; raise thrust_max_n or check mass_kg"
            )

    @property
    def variants(self) -> tuple[str, ...]:
        """The beyond-the-paper options switched on (empty: the paper's controller)."""
        on = []
        if self.input_profile:
            on.append("input_profile")
        if self.lag_compensation:
            on.append("lag_compensation")
        if self.enhanced_feedforward:
            on.append("enhanced_feedforward")
        if any(k > 0.0 for k in self.offset_ki_per_s):
            on.append("offset_rejection")
        if self.latency_compensation:
            on.append("latency_compensation")
        if any(h > 0.0 for h in self.horizons_s):
            on.append("channel_horizons")
        if any(d > 0.0 for d in self.drag_n_per_mps):
            on.append("drag")
        if self.disturbance_observer_radps > 0.0:
            on.append("disturbance_observer")
        if self.thrust_gain_radps > 0.0:
            on.append("thrust_gain_radps")
        if self.drag_adapt_radps > 0.0:
            on.append("drag_adapt_radps")
        if self.rate_lag_adapt_s > 0.0:
            on.append("rate_lag_adapt_s")
        if self.large_error_horizon_s > 0.0:
            on.append("large_error_horizon_s")  # named as its key (nrd.controllers.nr maps other names to keys)
        return tuple(on)

    @property
    def channel_horizons_s(self) -> tuple[float, float, float, float]:
        """Horizon of each output [x, y, z, yaw] (horizons_s with 0 replaced by horizon_s)."""
        return tuple(h if h > 0.0 else self.horizon_s for h in self.horizons_s)

    @property
    def lower(self) -> tuple[float, float, float, float]:
        r = self.rate_limit_radps
        return (self.thrust_min_n, -r[0], -r[1], -r[2])

    @property
    def upper(self) -> tuple[float, float, float, float]:
        r = self.rate_limit_radps
        return (self.thrust_max_n, r[0], r[1], r[2])


@dataclass(frozen=True)
class NRStep:
    """One controller update: the new input and what produced it."""

    u: tuple[float, float, float, float]
    udot_nr: tuple[float, ...]
    eta: tuple[float, ...]
    rho: tuple[float, ...]
    error: tuple[float, ...]
    dt_s: float


def hover_input(config: NRConfig) -> tuple[float, float, float, float]:
    """u at hover for ``config``: thrust m g, zero rates (clipped into the thrust limits)."""
    f = min(max(config.mass_kg * config.gravity_mps2, config.thrust_min_n), config.thrust_max_n)
    return (f, 0.0, 0.0, 0.0)


def box_limited_euler(u: Sequence[float], direction: Sequence[float], lower: Sequence[float],
                      upper: Sequence[float], gamma: float, alpha: Sequence[float],
                      dt: float) -> tuple[tuple[float, ...], list[float]]:
    """One forward-Euler step of the NR flow under the box I-CBF: (new u, limited direction).

    ``limited`` = :func:`nrd.control.barriers.box_limited_rate` of ``direction``;
    new u_i = u_i + alpha_i dt limited_i, clipped into [lower_i, upper_i] when u_i
    already lies there (a rounding guard only: the barrier keeps it there).  ``dt > 0``.
    """
    limited = box_limited_rate(u, direction, lower, upper, gamma, alpha, dt)
    new_u = []
    for ui, vi, ai, lo, hi in zip(u, limited, alpha, lower, upper):
        v = ui + ai * dt * vi
        if lo <= ui <= hi:  # rounding guard only: the barrier already keeps v in [lo, hi]
            v = lo if v < lo else (hi if v > hi else v)
        new_u.append(v)
    return tuple(new_u), limited


def make_predictor(config: NRConfig):
    """The predictor named by ``config.predictor`` under ``config.gravity_mps2``; the linear one heading-aligned
    (:mod:`nrd.control.linear_predictor`: the paper's at yaw 0, bit for bit)."""
    g = config.gravity_mps2
    if config.predictor == "linear":
        return LinearPredictor(config.mass_kg, config.horizon_s, g, heading_aligned=True)
    return NonlinearPredictor(config.mass_kg, config.horizon_s, config.rk4_step_s, g)


class NRController:
    """NR flow + I-CBF.  Deterministic: the only state is the input u."""

    def __init__(self, config: NRConfig | None = None, barriers: Sequence[Barrier] = (), gamma_general: float | None = None):
        self.config = config or NRConfig()
        self.predictor = make_predictor(self.config)
        self.alpha = tuple(float(a) for a in self.config.alpha)
        self.lower = self.config.lower
        self.upper = self.config.upper
        bar = list(barriers)
        if self.config.tilt_limit_deg > 0.0:
            from nrd.control.barriers import TiltBarrier

            bar.append(TiltBarrier(math.radians(self.config.tilt_limit_deg)))
        self.barriers = tuple(bar)
        #: gain of the general I-CBFs on the real input rate (default alpha_min * gamma, see barriers.py)
        self.gamma_general = gamma_general if gamma_general is not None else min(self.alpha) * self.config.gamma
        self.u = self.hover_input()

    def hover_input(self) -> tuple[float, float, float, float]:
        """u at hover: thrust m g, zero rates (clipped into the thrust limits)."""
        return hover_input(self.config)

    def reset(self, u0: Sequence[float] | None = None) -> None:
        """Set the controller state (default: hover input)."""
        if u0 is None:
            self.u = self.hover_input()
            return
        u0 = tuple(float(v) for v in u0)
        if len(u0) != 4 or not all(math.isfinite(v) for v in u0):
            raise ValueError(f"u0 must be 4 finite numbers [thrust_n, p, q, r], got {u0}")
        self.u = u0

    def update(self, u: Sequence[float], x: Sequence[float], r_future: Sequence[float], dt_s: float) -> NRStep:
        """Pure update: the input after one tick of length ``dt_s`` from input ``u`` at state ``x``.

        ``x`` = [px, py, pz, vx, vy, vz, roll, pitch, yaw] (NED, rad), ``r_future`` =
        r(t+T) = [x, y, z, yaw].  Raises ValueError on non-finite numbers (nothing
        is integrated then).
        """
        dt = dt_s if dt_s < self.config.dt_max_s else self.config.dt_max_s
        rho, err, nr = self.predictor.predict_and_solve(x, u, r_future, wrap_yaw)
        if not all(math.isfinite(v) for v in nr) or not math.isfinite(dt):
            raise ValueError(f"non-finite controller input: state {list(x)}, reference {list(r_future)}, dt {dt_s}")
        if dt <= 0.0:
            return NRStep(tuple(u), tuple(nr), (0.0,) * 4, tuple(rho), tuple(err), 0.0)
        alpha = self.alpha
        direction = nr
        if self.barriers:
            direction = self._general_barriers(u, x, nr)
        new_u, limited = box_limited_euler(u, direction, self.lower, self.upper, self.config.gamma, alpha, dt)
        eta = tuple(0.0 if v is n else v - n for v, n in zip(limited, nr))
        return NRStep(new_u, tuple(nr), eta, tuple(rho), tuple(err), dt)

    def step(self, x: Sequence[float], r_future: Sequence[float], dt_s: float) -> NRStep:
        """:meth:`update` from the stored input, storing the result."""
        result = self.update(self.u, x, r_future, dt_s)
        self.u = result.u
        return result

    def _general_barriers(self, u, x, nr) -> list[float]:
        """Apply each general I-CBF to the real rate alpha*nr; return the corrected unscaled direction."""
        xa = np.asarray(x, dtype=float)
        ua = np.asarray(u, dtype=float)
        alpha = np.asarray(self.alpha)
        udot = alpha * np.asarray(nr, dtype=float)
        xdot = point_mass_dynamics(xa, ua, self.config.mass_kg, self.config.gravity_mps2)
        for b in self.barriers:
            udot = udot + icbf_correction(b, xa, ua, xdot, udot, self.gamma_general)
        return (udot / alpha).tolist()


#: An angle as the shortest signed angle in [-pi, pi) (the predictors' yaw-error wrap; the compiled kernels
#: apply the same wrap themselves, :mod:`nrd.control.kernels`)
wrap_yaw = wrap_pi
