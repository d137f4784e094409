"""NR flow variants beyond the paper (issue #7), through the same NR flow and barrier machinery.

Per tick at time t, with t_a = t + (uplink latency) the time the command
reaches PX4 (t_a = t without latency compensation):

1. **Latency compensation** (``latency_compensation``): the pose, sampled at
   t_p, is predicted forward to t_a with the model and the input applied over
   [t_p, t_a], known from the commands already sent
   (:meth:`nrd.control.actuator_lag.ActuatorModel.applied_at`; :func:`propagate_state`, RK4).
2. **Input profile** (``input_profile``): future commands are assumed to follow
   the reference's own input profile,  c(t_a + s) = u + u_ref(t_a + s + L) - u_ref(t_a + L),
   with u_ref from differential flatness (:mod:`nrd.control.reference_inputs`)
   and L the actuator's lead (dead time + tau with lag compensation, else 0);
   ``profile_limit`` clips each sample of u + Delta into the barrier box, or
   scales Delta per channel so the whole profile fits (graceful degradation on
   rate-infeasible references).  The flow adds the profile's slope:
   udot = alpha J^-1 e + u_ref'(t_a + L).
3. **Actuator lag** (``lag_compensation``): the plant sees the command after a
   dead time d and a first-order lag tau per channel
   (:mod:`nrd.control.actuator_lag`): u_eff(s) = w_hist(s) + G(s) u + w_Delta(s)
   with G(s) = 1 - exp(-(s - d)/tau) for s > d (0 before), w_hist the response
   to the commands already sent, w_Delta the lagged profile (exact first-order-
   hold steps on the grid).
4. **Drag** (``drag_n_per_mps``): linear drag -D v / m in the prediction (along
   the reference's velocity profile, plus the current velocity error) and in
   the reference inputs (the thrust supplies D v).
   ``enhanced_feedforward`` (for comparison, the issue's "enhanced" NR) adds
   J^-1 (r'(t+T) - J_x f) to the flow, J_x f being the predicted output velocity at
   the horizon (exact for the held input).
5. **Disturbance observer** (``disturbance_observer_radps``): an acceleration
   disturbance d_hat estimated from the measured velocity
   (:mod:`nrd.control.disturbance`) is added to the prediction over the horizon.
6. **Prediction**: rho_i = y_i(t_a + T_i) under u_eff (per-channel horizons T_i,
   ``horizons_s``), with exact d rho/du (:mod:`nrd.control.profile_predictor`).
7. **Offset rejection** (``offset_ki_per_s``): an integral z of the *measured*
   error r(t_p) - y(t_p) shifts the target, e = r(t_a + T) + z - rho.  Anti-
   windup through the barriers: z is frozen on every tick where the input box
   barrier is active, and its own box I-CBF keeps |z_i| <= ``offset_limit_m``.
   With an exact model the measured error is zero and so is z: it costs nothing.
8. **NR step and barriers**: direction = J^-1 e + u_ref'/alpha, limited by the
   box I-CBF of :mod:`nrd.control.barriers` (u stays in the box, provably).
9. **Large-error ladder** (``large_error_horizon_s``, ``mid_error_horizon_s``): while the
   Newton step leaves the box the direction blends into a longer horizon's flow
   (:meth:`NRPlusController._schedule`): base -> middle rung -> long, each rung on its own step.
10. **Thrust gain** (``thrust_gain_radps``): the plant's thrust gain k_hat (mass or thrust-curve
    error) estimated in flight (:mod:`nrd.control.thrust_gain`); the thrust to send is u[0] / k_hat
    (:attr:`NRPlusController.thrust_gain`), so every rung's model holds.
11. **Rate-loop lag** (``rate_lag_adapt_s``): the roll/pitch time constant of the actuator model learnt in
    flight from the commands sent and the pose's body rates (:mod:`nrd.control.rate_lag`); the prediction's lag
    is rebuilt on every rung when it moves (:meth:`NRPlusController.set_rate_tau`).
12. **Drag error** (``drag_adapt_radps``): the drag the model misses, estimated by the disturbance observer on its
    own innovation (:mod:`nrd.control.disturbance`; :mod:`nrd.control.drag_estimate` where the observer is off), on
    every rung.  Off by default:
    ``velocity_fusion_s`` (the velocity pulled toward the position's derivative, :meth:`NRPlusController._fuse_velocity`).

With every option off this module is not used: ``nr`` is the paper's
:class:`nrd.control.nr_flow.NRController` exactly.

:class:`NRPlus` is the whole of ``--controller nr-plus`` as a library object: the
flow above, the reference's input table (:class:`nrd.control.reference_inputs.ReferenceInputs`)
and the feasibility fallback (a trajectory beyond the barrier box,
:func:`nrd.control.barriers.barrier_box_report`, flies with ``infeasible_horizon_s``);
:func:`nr_plus_config` is the recommended set (``NR_PLUS_DEFAULTS``) on a base config.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from nrd.control.actuator_lag import ActuatorModel, CompiledActuatorModel, LagParams, foh_lag_step, step_response
from nrd.control.barriers import barrier_box_report, box_limited_rate
from nrd.control.disturbance import DisturbanceObserver
from nrd.control.drag_estimate import DragEstimator
from nrd.control.nr_flow import NRConfig, NRStep, box_limited_euler, hover_input, wrap_yaw
from nrd.control.profile_predictor import make_profile_predictor
from nrd.control.rate_lag import RateLagEstimator
from nrd.control.reference_inputs import ReferenceInputs
from nrd.control.thrust_gain import ThrustGainEstimator
from nrd.control.yaw import yaw_error
from nrd.core.frames import GRAVITY_MPS2

__all__ = ["NRPlus", "NRPlusController", "Measurement", "NR_PLUS_DEFAULTS", "nr_plus_config", "propagate_state",
           "limit_profile"]

#: The recommended variant set (issue #7; measured in docs/benchmarks.md, ``nrd bench variants``): what
#: ``--controller nr-plus`` changes in ``controller`` (YAML ``nr_plus``, :class:`nrd.app.config.NRPlusConfig`).
#: Keys are NRConfig's.
NR_PLUS_DEFAULTS: dict = {
    "predictor": "nonlinear",
    # with the input profile and the actuator model in the prediction a short horizon is stable and rejects
    # disturbances (wind) far better: T 0.8 / 0.6 / 0.4 / 0.3 s gave 0.023 / 0.012 / 0.006 / 0.005 m on the
    # vertical tall lemniscate (realistic); the rate-infeasible fast tall lemniscate diverges below 0.8 s.
    # 0.3 s re-derived on real PX4 SITL (issue #24: the five paper rows 0.010-0.013 m against 0.028-0.064 at 0.6 s;
    # sitl_mock had made 0.6 s look as good): its margin is 48 ms of unmodelled delay on this vehicle's loop, 20-28 ms
    # on PX4 SIH's (docs/stability.md sections 3 and 7); transients go to the 0.6 s and 1.15 s rungs below
    "horizon_s": 0.3,
    "infeasible_horizon_s": 0.8,
    "alpha": (30.0, 30.0, 30.0, 30.0),
    "gamma": 1.0,
    "rk4_step_s": 0.2,  # RK4 steps of at most 0.2 s (0.1 s gives the same RMSE at twice the cost)
    "input_profile": True,
    "enhanced_feedforward": False,  # the "enhanced" NR: measured in nrd bench variants (+enhanced), not better
    "lag_compensation": True,
    # x500v2_paper (the default vehicle): `nrd bench identify --vehicle x500v2_paper` (PX4's inner loop with its
    # default gains as sitl_mock runs it; true body rate; thrust = sum of the rotor thrusts)
    "actuator_dead_s": (0.0, 0.007, 0.007, 0.103),
    "actuator_tau_s": (0.013, 0.019, 0.019, 0.107),
    "offset_ki_per_s": (0.5, 0.5, 0.5, 0.0),
    "offset_limit_m": 0.5,
    # shared by every rung of the ladder (issue #24): with a steady 3 m/s wind the 0.3 s flow's step leaves the box,
    # the long rung takes over with the integral frozen and settles 0.55 m off (real PX4 SITL and sitl_mock); with
    # the wind's force estimated every rung predicts it: 0.009-0.013 m on PX4, nominal rows within 5 %
    "disturbance_observer_radps": 2.0,
    "disturbance_limit_mps2": 3.0,
    "latency_compensation": True,
    "latency_default_s": 0.0,
    "profile_limit": "scale",  # clip made the fast tall lemniscate 0.48 m (nr 0.23); scale keeps the shape
    "drag_n_per_mps": (0.248, 0.248, 0.0),  # x500 rotor drag linearized at hover (configs/vehicles/x500v2_paper.yaml)
    "horizons_s": (0.0, 0.0, 0.0, 0.0),
    # large errors / saturation (docs/stability.md): blend in a long flow while the base flow's Newton step leaves
    # the barrier box (0.3 s diverged from a 0.2 m step, a 2 m/s kick, an un-ramped start).  Its horizon is the
    # time the rate box needs to bring the largest tilt back (nrd.control.stopping.untilt_time_s: 1.14 s for the
    # x500v2 and SIH in the paper's 0.8 rad/s box), rounded up; the paper's 0.8 s overshot a 3.6 m/s stop by 0.4 m
    "large_error_horizon_s": 1.15,
    "large_error_on": 0.5,
    "large_error_full": 1.0,
    "large_error_release_s": 0.5,
    # the ladder's middle rung (issue #24): 0.3 s's linear region is 17-26 mm of error (|J| q_max), 0.6 s's 0.2 m;
    # blending straight into 1.15 s from 0.5 fired on the horizontal circle's own 20 mm errors (real PX4: 0.050 m,
    # at 2.0: 0.012 m) and, with a mass error, latched the long flow's offset (PX4: 1 m low, aborted)
    "mid_error_horizon_s": 0.6,
    "mid_error_on": 2.0,
    "mid_error_full": 4.0,
    # mass / thrust-curve error estimated in flight (nrd.control.thrust_gain, vertical; the observer's z then off),
    # with the rate loop's roll/pitch lag learnt in flight (nrd.control.rate_lag): real PX4 SITL with SIH_MASS 1.15
    # and MC_ROLL/PITCHRATE_K 0.6, nrd not told, five paper rows 0.013-0.131 -> 0.009-0.013 m (issue #24; alone the
    # thrust gain had made the vertical circle 0.156 m there: the unknown lag's limit cycle fed it)
    "thrust_gain_radps": 1.0,
    "thrust_gain_limit": 0.3,
    "velocity_fusion_s": 0.0,
    # the drag the model misses, estimated by the disturbance observer on its own innovation (nrd.control.disturbance;
    # issue #24: real PX4 SITL, SIH_KDV 3, horizontal circle at the vehicle's rate limits 0.219 -> 0.020 m)
    "drag_adapt_radps": 2.0,
    "drag_adapt_limit_n_per_mps": 5.0,
    "rate_lag_adapt_s": 3.0,
}


def nr_plus_config(base: Optional[NRConfig] = None, **overrides) -> NRConfig:
    """``base`` (default NRConfig(): the paper's vehicle, mass and limits) with the recommended variant set
    (:data:`NR_PLUS_DEFAULTS`) and then ``overrides`` (NRConfig keys): what ``--controller nr-plus`` flies."""
    import dataclasses

    return dataclasses.replace(base if base is not None else NRConfig(), **{**NR_PLUS_DEFAULTS, **overrides})

_ZERO3 = (0.0, 0.0, 0.0)

#: the offset integral waits while the large-error blend is above this (the transient is not an offset)
_BLEND_FREEZE = 0.1

#: RK4 step of the latency compensation (s): the applied input changes within a tick
_PROPAGATE_STEP_S = 0.025
#: the rate-lag factor's change (log) that rebuilds the prediction's lag (nrd.control.rate_lag)
_RATE_FACTOR_STEP = math.log(1.02)


@dataclass(frozen=True)
class Measurement:
    """What the controller knows of the vehicle this tick, on the controller's clock.

    The two times carry the two latencies separately: ``t_pose_s = t - pose age`` (how old
    the pose is when the tick runs at t: estimator and downlink) and ``t_arrive_s = t +
    command delay`` (how long this tick's command takes to reach the autopilot: the
    uplink's one-way latency).  :meth:`from_ages` builds it from the two ages.
    """

    x: Sequence[float]  #: state vector of the pose (nrd.telemetry.state.VehicleState.state_vector)
    t_pose_s: float  #: time the pose describes = tick time - pose age (s)
    t_arrive_s: float  #: when this tick's command reaches the autopilot = tick time + command delay (s)
    #: the pose's body rates (p, q, r FRD, rad/s; PX4: ODOMETRY's filtered gyro), None where the source has none
    rates_frd_radps: Optional[Sequence[float]] = None

    @classmethod
    def from_ages(cls, x: Sequence[float], t_s: float, pose_age_s: float = 0.0,
                  command_delay_s: float = 0.0, rates_frd_radps: Optional[Sequence[float]] = None) -> "Measurement":
        """The measurement of a tick at ``t_s`` whose pose is ``pose_age_s`` old and whose command reaches the
        autopilot ``command_delay_s`` later (both >= 0, finite; ValueError naming the bad one otherwise)."""
        for name, v in (("t_s", t_s), ("pose_age_s", pose_age_s), ("command_delay_s", command_delay_s)):
            if not math.isfinite(v) or (name != "t_s" and v < 0.0):
                raise ValueError(f"{name} must be finite{'' if name == 't_s' else ' and >= 0'} (s), got {v!r}")
        return cls(x, t_s - pose_age_s, t_s + command_delay_s, rates_frd_radps)


def propagate_state(x: Sequence[float], u, duration_s: float, mass_kg: float,
                    g: float = GRAVITY_MPS2, max_step_s: float = 0.05) -> list[float]:
    """x after ``duration_s`` of the point-mass model (:mod:`nrd.control.model`) (RK4).

    ``u``: the input [thrust_n, p, q, r], held; or a function of the elapsed time s
    (0 <= s <= duration_s) giving it, evaluated at each RK4 stage's time.
    Body z axis in NED: R e3 = (cos psi sin th cos ph + sin psi sin ph, sin psi sin th cos ph - cos psi sin ph,
    cos th cos ph) (Z-Y-X); Euler rates W(ph, th) (p, q, r) as :func:`nrd.core.frames.euler_rates_from_body_rates_matrix`.
    """
    x = [float(v) for v in x[:9]]
    if not duration_s > 0.0:
        return x
    n = max(1, math.ceil(duration_s / max_step_s))
    h = duration_s / n
    sin, cos = math.sin, math.cos
    held = None if callable(u) else tuple(float(v) for v in u[:4])

    def f(s, inp):
        F, p, q, r = inp
        a = F / mass_kg
        ph, th, psi = s[6], s[7], s[8]
        sf, cf, st, ct, sp, cp = sin(ph), cos(ph), sin(th), cos(th), sin(psi), cos(psi)
        w = q * sf + r * cf
        return (s[3], s[4], s[5], -a * (cp * st * cf + sp * sf), -a * (sp * st * cf - cp * sf), g - a * ct * cf,
                p + w * st / ct, q * cf - r * sf, w / ct)

    u_end = held if held is not None else u(0.0)
    for k in range(n):
        u0 = u_end
        u_mid = held if held is not None else u((k + 0.5) * h)
        u_end = held if held is not None else u((k + 1) * h)
        k1 = f(x, u0)
        k2 = f([v + 0.5 * h * b for v, b in zip(x, k1)], u_mid)
        k3 = f([v + 0.5 * h * b for v, b in zip(x, k2)], u_mid)
        k4 = f([v + h * b for v, b in zip(x, k3)], u_end)
        x = [v + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for v, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
    return x


def limit_profile(u: Sequence[float], delta, lo: Sequence[float], hi: Sequence[float], mode: str):
    """Keep u + delta[j] inside [lo, hi] per channel: ``clip`` each sample, or ``scale`` delta by the largest
    k in [0, 1] for which every sample fits (the profile's shape kept, its amplitude reduced):
    k_i = clip(min(1, min_j room_i / delta_ji over the samples that point at a limit), 0, 1), room the
    distance from u_i to that limit.  ``delta`` a list of rows (a list returned) or an (n, 4) array (an array)."""
    as_list = not isinstance(delta, np.ndarray)
    d = np.asarray(delta, dtype=float).reshape(-1, 4)
    ua, lo_a, hi_a = np.asarray(u, dtype=float)[:4], np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if mode == "clip":
        out = np.clip(ua + d, lo_a, hi_a) - ua
    else:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # a subnormal delta: room / d is inf
            ratio = np.where(d > 0.0, (hi_a - ua) / d, np.where(d < 0.0, (lo_a - ua) / d, np.inf))
        k = np.clip(np.minimum(ratio.min(axis=0, initial=np.inf), 1.0), 0.0, 1.0)
        out = d * k
    return out.tolist() if as_list else out


class NRPlusController:
    """The NR flow with the options of :class:`NRConfig` beyond the paper (module docstring)."""

    def __init__(self, config: NRConfig, compiled: Optional[bool] = None):
        """``compiled``: None runs numba's kernels where :mod:`nrd.control.compiled` chose them, False the
        plain-Python reference path, True insists on the kernels (ValueError where they cannot run)."""
        self.config = c = config
        self.predictor = make_profile_predictor(c.predictor, c.mass_kg, c.channel_horizons_s, c.rk4_step_s,
                                                c.gravity_mps2, compiled=compiled)
        self.grid = self.predictor.grid_s
        self.horizons_s = self.predictor.horizons_s
        self.alpha = tuple(float(a) for a in c.alpha)
        self.lower, self.upper = c.lower, c.upper
        self._diag_rows = np.arange(4 * (len(self.grid) + 2))  # time k of the profile lookup is channel k % 4 of row k // 4
        self._diag_cols = np.tile(np.arange(4), len(self.grid) + 2)
        self._grid_arr = np.asarray(self.grid, dtype=float)
        self._lo, self._hi = np.asarray(self.lower), np.asarray(self.upper)
        #: the compiled rung (nrd.control.kernels.rung_solve) where the predictor is compiled; None: plain Python
        self._fused = getattr(self.predictor, "kernels", None)
        if self._fused is not None:
            self._k_steps = np.asarray(self.predictor.n_steps, dtype=np.int64)
            self._k_out = np.zeros(17)
            self._k_scale = c.profile_limit != "clip"
            # the kernel's scalar arguments, of the types its warm-up compiled (nrd.control.compiled.warm_up): a
            # YAML integer (g: 10) must not make numba compile a new version in the middle of a flight
            self._k_lagged = bool(c.lag_compensation)
            self._k_h = float(self.predictor.step_s)
            self._k_mass = float(c.mass_kg)
            self._k_inv_m = 1.0 / float(c.mass_kg)
            self._k_g = float(c.gravity_mps2)
        self._drag_set = None  # the drag (N/(m/s)) _set_drag last set
        self._shared: Optional[tuple] = None  # this tick's _shared_inputs (the base's, handed to every rung)
        self._apply_lag(LagParams(tuple(c.actuator_dead_s), tuple(c.actuator_tau_s)) if c.lag_compensation
                        else LagParams.none())
        #: the rate loop's time constant estimated in flight (nrd.control.rate_lag): p, q's tau = config's x factor
        self.rate_lag = RateLagEstimator(c.actuator_dead_s[1:3], c.actuator_tau_s[1:3], adapt_s=c.rate_lag_adapt_s,
                                         kernels=self._fused) \
            if c.rate_lag_adapt_s > 0.0 and c.lag_compensation and min(c.actuator_tau_s[1:3]) > 0.0 else None
        self.ki = tuple(float(k) for k in c.offset_ki_per_s)
        #: one estimator per residual (nrd.control.disturbance): z is the thrust-gain estimator's where it runs; with
        #: drag_adapt_radps the observer estimates the drag error on its own innovation (the separate drag estimator
        #: only without the observer)
        self.observer = DisturbanceObserver(c.disturbance_observer_radps, c.mass_kg, c.drag_n_per_mps,
                                            c.disturbance_limit_mps2, c.gravity_mps2,
                                            axes=(True, True, not c.thrust_gain_radps > 0.0),
                                            drag_adapt_radps=c.drag_adapt_radps,
                                            drag_limit_n_per_mps=c.drag_adapt_limit_n_per_mps, kernels=self._fused) \
            if c.disturbance_observer_radps > 0.0 else None
        self.drag = tuple(d / c.mass_kg for d in c.drag_n_per_mps) if any(d > 0.0 for d in c.drag_n_per_mps) else None
        #: thrust-gain estimator (nrd.control.thrust_gain): the thrust to send is u[0] / thrust_gain
        self.gain_estimator = ThrustGainEstimator(c.thrust_gain_radps, c.mass_kg, c.drag_n_per_mps,
                                                  c.thrust_gain_limit, c.gravity_mps2, kernels=self._fused) \
            if c.thrust_gain_radps > 0.0 else None
        #: drag estimator (nrd.control.drag_estimate): the prediction's drag is the model's plus its estimate
        self.drag_estimator = DragEstimator(c.drag_adapt_radps, c.mass_kg, c.drag_n_per_mps,
                                            c.drag_adapt_limit_n_per_mps, g=c.gravity_mps2) \
            if c.drag_adapt_radps > 0.0 and self.observer is None else None
        if c.drag_adapt_radps > 0.0 and self.drag is None:
            self.drag = (0.0, 0.0, 0.0)
        #: False holds the estimators' estimates (on the ground: the adapter's mission phase)
        self.adapting = True
        self.integrate = any(k > 0.0 for k in self.ki)
        self.u = self.hover_input()
        self.z = [0.0, 0.0, 0.0, 0.0]
        self.actuator = ActuatorModel(self.lag, self.u) if self._fused is None else \
            CompiledActuatorModel(self.lag, self.u, self._fused)
        self._rate_factor = 1.0  #: the rate-lag factor the prediction was built with
        self._t_last: Optional[float] = None
        #: large-error schedule (docs/stability.md): the flow at large_error_horizon_s, sharing u, z and the
        #: actuator model; ``blend`` is its weight in the direction (0: the base horizon alone)
        self.blend = 0.0
        self._large = False
        self._long: Optional[NRPlusController] = None
        self._pose_prev = None  # (t, p, v) of the last new pose (velocity_fusion_s)
        self._x_now: Optional[list] = None  # the state at t_a of this tick (_solve)
        self._v_bias = [0.0, 0.0, 0.0]
        #: the disturbance estimate this tick (the base's observer's), handed to the schedule's rungs, which have
        #: none of their own: every horizon predicts with the same d_hat (a wind's force is removed on each)
        self._d_now: Optional[list] = None
        self._d_shared: Optional[list] = None
        self._on, self._full = c.large_error_on, c.large_error_full
        if c.large_error_horizon_s > max(self.horizons_s):
            import dataclasses

            zero = (0.0, 0.0, 0.0, 0.0)
            if max(self.horizons_s) < c.mid_error_horizon_s < c.large_error_horizon_s:
                # a ladder: the base blends into the middle flow (mid_error_on/full), which blends into the long one
                # (large_error_on/full, on its own step) as its own schedule
                nxt = dataclasses.replace(c, horizon_s=c.mid_error_horizon_s, horizons_s=zero, mid_error_horizon_s=0.0)
                self._on, self._full = c.mid_error_on, c.mid_error_full
            else:
                nxt = dataclasses.replace(c, horizon_s=c.large_error_horizon_s, horizons_s=zero,
                                          large_error_horizon_s=0.0, mid_error_horizon_s=0.0)
            self._long = NRPlusController(nxt, compiled=compiled)
            flow = self._long
            while flow is not None:  # every rung shares the base's actuator model; one observer update a tick
                flow.actuator, flow.observer, flow = self.actuator, None, flow._long
            self._k_span = self._ladder_span()
            hover = self.hover_input()[0]
            self._room = (min(c.thrust_max_n - hover, hover - c.thrust_min_n), *c.rate_limit_radps)

    def hover_input(self) -> tuple[float, float, float, float]:
        """u at hover: thrust m g, zero rates (clipped into the thrust limits)."""
        return hover_input(self.config)

    def _apply_lag(self, lag: LagParams) -> None:
        """Everything the prediction derives from the actuator model ``lag`` (dead time, tau per channel)."""
        self.lag = lag
        self.lead_s = tuple(d + t for d, t in zip(lag.dead_s, lag.tau_s))
        # per channel (dead time, tau): its step response on the grid and its lag map, kept for the channels whose
        # lag did not change (the rate-lag estimator moves p and q's tau alone: nrd.control.rate_lag) and shared by
        # channels with the same lag; only the current lag's entries are kept
        old = getattr(self, "_lag_columns", {})
        cols = {}
        for key in zip(lag.dead_s, lag.tau_s):
            if key not in cols:
                cols[key] = old.get(key) or (tuple(step_response(s, key[0], key[1]) for s in self.grid),
                                             _lag_map(self.grid, key[1]))
        self._lag_columns = cols
        per_channel = [cols[key] for key in zip(lag.dead_s, lag.tau_s)]
        #: d u_eff(s_j) / du per channel: the actuator's unit step response (1 without lag)
        self.gain = [tuple(col[0][j] for col in per_channel) for j in range(len(self.grid))]
        grid = self._grid_arr
        dead = np.asarray(lag.dead_s)
        self._delayed_offsets = np.maximum(grid[:, None] - dead[None, :], 0.0) + np.asarray(self.lead_s)[None, :]
        self._lead = np.asarray(self.lead_s)
        self._before_dead = grid[:, None] <= dead[None, :]
        self._lag_maps = np.stack([col[1] for col in per_channel])
        # the reference lookups' span (s from t_a): the profile's times and the grid, the lead (+ dt)
        self._k_off_lo = min(0.0, float(self._delayed_offsets.min()), float(self._lead.min()))
        self._k_off_hi = max(float(self._delayed_offsets.max()), float(self._grid_arr[-1]))
        self._k_lead_hi = float(self._lead.max())
        self._k_span = self._ladder_span()
        if self._fused is not None:
            self._k_dead = np.asarray(lag.dead_s, dtype=float)
            self._k_tau = np.asarray(lag.tau_s, dtype=float)
            self._k_gain = np.asarray(self.gain, dtype=float)

    def _ladder_span(self) -> tuple[float, float, float]:
        """(lowest offset, highest offset, highest lead) (s from t_a) of the reference lookups of this flow and every
        rung of its ladder: the table :meth:`_shared_inputs` asks for covers them all."""
        lo, hi, lead = self._k_off_lo, self._k_off_hi, self._k_lead_hi
        flow = getattr(self, "_long", None)
        while flow is not None:
            lo, hi, lead = min(lo, flow._k_off_lo), max(hi, flow._k_off_hi), max(lead, flow._k_lead_hi)
            flow = flow._long
        return lo, hi, lead

    def set_rate_tau(self, tau_p_s: float, tau_q_s: float) -> None:
        """Predict with the rate loop's p, q time constants ``tau_p_s``, ``tau_q_s`` (s) from now on, on this flow,
        every rung of its ladder and the actuator model they share (its recorded commands kept:
        :mod:`nrd.control.rate_lag`)."""
        t = self.lag.tau_s
        lag = LagParams(self.lag.dead_s, (t[0], float(tau_p_s), float(tau_q_s), t[3]))
        flows = []
        flow = self
        while flow is not None:
            flow._apply_lag(lag)
            flows.append(flow)
            flow = flow._long
        for flow in flows:  # each span after every rung's lag is the new one
            flow._k_span = flow._ladder_span()
        self.actuator.set_params(lag)

    def _set_drag(self, drag_n_per_mps) -> None:
        """The prediction's drag (N/(m/s)) on this flow and every rung of its ladder (nothing to do when unchanged:
        the observer's estimate holds still while it does not adapt)."""
        if drag_n_per_mps == self._drag_set:
            return
        self._drag_set = drag_n_per_mps
        flow = self
        while flow is not None:
            flow.drag = tuple(d / flow.config.mass_kg for d in drag_n_per_mps)
            flow = flow._long

    @property
    def thrust_gain(self) -> float:
        """k_hat: the plant's thrust gain relative to the model's (1 without the estimator); send u[0] / k_hat N."""
        return self.gain_estimator.k_hat if self.gain_estimator is not None else 1.0

    def reset(self, u0: Optional[Sequence[float]] = None, t_s: float = -math.inf) -> None:
        """Input to ``u0`` (default hover), integral to 0, actuator model at rest at u0 from ``t_s``."""
        self.u = self.hover_input() if u0 is None else tuple(float(v) for v in u0)
        self.z = [0.0, 0.0, 0.0, 0.0]
        self.actuator.reset(self.u, t_s)
        if self.observer is not None:
            self.observer.reset()
            if self.observer.gamma_d > 0.0:
                self._set_drag(self.observer.drag_n_per_mps)
        if self.gain_estimator is not None:
            self.gain_estimator.reset()
        if self.drag_estimator is not None:
            self.drag_estimator.reset()
            self._set_drag(self.drag_estimator.drag_n_per_mps)
        if self.rate_lag is not None:
            self.rate_lag.reset()  # its factor (the vehicle's) is kept
        self._pose_prev, self._v_bias = None, [0.0, 0.0, 0.0]
        self._t_last = None
        self.blend = 0.0
        self._large = False
        if self._long is not None and self._long._long is not None:
            self._long.blend, self._long._large = 0.0, False

    # ------------------------------------------------------------------ pieces

    def _target(self, t_a: float, ref) -> list[float]:
        """r_i(t_a + T_i) + z_i (one reference sample when the horizons are equal)."""
        hs = self.horizons_s
        if hs[0] == hs[1] == hs[2] == hs[3]:
            r = ref.output_at(t_a + hs[0])
            return [ri + zi for ri, zi in zip(r, self.z)]
        return [ref.output_at(t_a + T)[i] + self.z[i] for i, T in enumerate(hs)]

    def _reference_rows(self, t_a: float, ref, dt: float, profile: bool) -> tuple[Optional[np.ndarray], Optional[np.ndarray]]:
        """u_ref at the profile's times ((n + 2, 4): grid per channel, t_a + L, t_a + L + dt) and v_ref on the
        grid ((n, 3)), from one table lookup (the two halves a tick needs; None where not needed)."""
        n = len(self.grid)
        times = []
        if profile:
            T = np.empty((n + 2, 4))
            T[:n] = t_a + self._delayed_offsets
            T[n] = t_a + self._lead
            T[n + 1] = t_a + self._lead + dt
            times.append(T.ravel())
        if self.drag:
            times.append(t_a + self._grid_arr)
        if not times:
            return None, None
        R = ref.rows_at(np.concatenate(times))
        m = 4 * (n + 2) if profile else 0
        U = R[self._diag_rows, self._diag_cols].reshape(n + 2, 4) if profile else None
        V = R[m:, 4:] if self.drag else None
        return U, V

    def _drag(self, x, V: np.ndarray) -> list[list[float]]:
        """Drag acceleration -(D/m) v(s) on the grid, with v(s) = v + v_ref(t_a + s) - v_ref(t_a)
        (the vehicle keeps its velocity error over the horizon; u-independent, so J is unchanged).
        ``V``: v_ref on the grid (NED, m/s), row 0 at s = 0."""
        k = self.drag
        v0 = (x[3] - V[0, 0], x[4] - V[0, 1], x[5] - V[0, 2])
        return [[-k[i] * (v0[i] + V[j, i]) for i in range(3)] for j in range(len(self.grid))]

    def _profile(self, u, U: np.ndarray, dt: float):
        """(Delta(s_j - d_i) on the grid after limiting (0 for s_j <= d_i), as an (n, 4) array; the slope (4)).

        Channel i of the future command at t_a + sigma is u_i + Delta_i(sigma),
        Delta_i(sigma) = u_ref,i(t_a + sigma + L_i) - u_ref,i(t_a + L_i); the plant
        sees it d_i later.  ``U``: u_ref at the times of :meth:`_reference_rows`.
        """
        n = len(self.grid)
        ua = np.asarray(u, dtype=float)
        delta = U[:n] - U[n]
        lo, hi = self._lo, self._hi
        if self.config.profile_limit == "clip":
            delta = np.clip(ua + delta, lo, hi) - ua
        else:
            delta = limit_profile(ua, delta, lo, hi, "scale")
        delta[self._before_dead] = 0.0
        ff = (np.clip(ua + U[n + 1] - U[n], lo, hi) - ua) / dt
        return delta, ff.tolist()

    def _effective_input(self, t_a: float, delta):
        """base_j (u-independent part of u_eff(s_j)) from the command history and the lagged profile."""
        n = len(self.grid)
        if not self.config.lag_compensation:
            return delta.tolist() if delta is not None else [[0.0] * 4 for _ in range(n)]
        hist = self.actuator.history_array(t_a, self.grid)
        if delta is None:
            return hist
        return hist + np.einsum("ijk,ki->ji", self._lag_maps, delta)

    # ------------------------------------------------------------------ the update

    def step(self, meas: Measurement, ref, dt_s: float) -> NRStep:
        """One tick: the new command u (stored) and what produced it.

        ``ref`` is a :class:`nrd.control.reference_inputs.ReferenceInputs` (u_ref
        and r of the reference).  Raises ValueError on non-finite numbers.
        """
        c = self.config
        dt = dt_s if dt_s < c.dt_max_s else c.dt_max_s
        u = self.u
        t_a = meas.t_arrive_s
        if self._t_last is None:
            self.actuator.reset(u, t_a)
        if c.velocity_fusion_s > 0.0:
            meas = self._fuse_velocity(meas)
        if self.gain_estimator is not None and dt > 0.0:
            x = meas.x
            k = self.gain_estimator.k_hat
            self.gain_estimator.update(x[3:6], x[6], x[7], x[8], self.actuator.applied_at(meas.t_pose_s)[0] / k, dt,
                                       adapt=self.adapting)
        if self.drag_estimator is not None and dt > 0.0:
            x = meas.x
            self._set_drag(self.drag_estimator.update(x[3:6], x[6], x[7], x[8],
                                                      self.actuator.applied_at(meas.t_pose_s)[0], dt,
                                                      adapt=self.adapting))
        elif self.observer is not None and self.observer.gamma_d > 0.0:
            self._set_drag(self.observer.drag_n_per_mps)  # the joint estimate after the last pose
        if self.rate_lag is not None:
            self._adapt_rate_lag(meas)
        rho, err, nr, enh, ff = self._solve(meas, ref, dt, u)
        if not all(math.isfinite(v) for v in nr) or not math.isfinite(dt):
            raise ValueError(f"non-finite controller input: state {list(meas.x)}, dt {dt_s}")
        if dt <= 0.0:
            return NRStep(tuple(u), tuple(nr), (0.0,) * 4, tuple(rho), tuple(err), 0.0)
        alpha = self.alpha
        direction = [n + f / a for n, f, a in zip(nr, ff, alpha)]
        if enh is not None:  # udot = J^-1 (alpha e + r'(t+T) - J_x f): the unscaled direction gains enh / alpha
            direction = [d + v / a for d, v, a in zip(direction, enh, alpha)]
        if self._long is not None:
            direction = self._schedule(meas, ref, dt, u, nr, direction)
        new_u, limited = box_limited_euler(u, direction, self.lower, self.upper, c.gamma, alpha, dt)
        eta = tuple(0.0 if v is d else v - d for v, d in zip(limited, direction))
        if self.integrate:  # frozen while the barrier acts or the large-error schedule is engaged
            self._integrate(meas, ref, dt, self._large or self.blend > _BLEND_FREEZE or any(e != 0.0 for e in eta))
        self.u = new_u
        self.actuator.applied(t_a)  # the model's state to t_a (done already by the lag prediction when on)
        self.actuator.command(t_a, self.u)  # without lag_compensation: applied from t_a on (LagParams.none)
        if self.rate_lag is not None:
            self.rate_lag.command(t_a, self.u[1], self.u[2])
        self._t_last = t_a
        return NRStep(self.u, tuple(nr), eta, tuple(rho), tuple(err), dt)

    def _adapt_rate_lag(self, meas: Measurement) -> None:
        """The rate loop's p, q time constant from this pose's body rates (:mod:`nrd.control.rate_lag`); the
        prediction is rebuilt when the factor has moved 2 % from the one it predicts with."""
        est = self.rate_lag
        f = est.update(meas.t_pose_s, meas.rates_frd_radps, adapt=self.adapting)
        if abs(math.log(f / self._rate_factor)) > _RATE_FACTOR_STEP:
            self.set_rate_tau(*est.tau_s)
            self._rate_factor = f

    def _fuse_velocity(self, meas: Measurement) -> Measurement:
        """The measurement with its velocity made consistent with its position at low frequency: v + b, with b the
        first-order low-pass (``velocity_fusion_s``) of (p_k - p_{k-1}) / dt - (v_k + v_{k-1}) / 2 over new poses
        (the trapezoid rule: exact for a consistent estimate, whose b stays 0).  PX4 SITL's EKF2 (SIH's GPS) reports
        a velocity that differs from its own position's derivative by 1-2 cm/s of bias and 1.7-2.4 cm/s (1 s windows)
        of slow wander: 5-7 mm of prediction error at T 0.3 s, which the controller tracks."""
        x = [float(v) for v in meas.x[:9]]
        prev = self._pose_prev
        if prev is None or meas.t_pose_s < prev[0]:
            self._pose_prev, self._v_bias = (meas.t_pose_s, x[:3], x[3:6]), [0.0, 0.0, 0.0]
        elif meas.t_pose_s - prev[0] > 1e-4:
            dtp = meas.t_pose_s - prev[0]
            a = dtp / (self.config.velocity_fusion_s + dtp)
            self._v_bias = [b + a * ((p - q) / dtp - 0.5 * (v + w) - b)
                            for b, p, q, v, w in zip(self._v_bias, x[:3], prev[1], x[3:6], prev[2])]
            self._pose_prev = (meas.t_pose_s, x[:3], x[3:6])
        x[3:6] = [v + b for v, b in zip(x[3:6], self._v_bias)]
        return Measurement(x, meas.t_pose_s, meas.t_arrive_s, meas.rates_frd_radps)

    def _solve(self, meas: Measurement, ref, dt: float, u, x_now: Optional[list] = None):
        """(rho, e, J^-1 e, the enhanced term or None, the profile's slope u_ref') of this flow at input ``u``.

        ``x_now``: the state at t_a when already propagated (the ladder's rungs share the base's: the same
        pose, actuator model and model constants give the same state); kept in ``_x_now`` for the rungs."""
        c = self.config
        t_a = meas.t_arrive_s
        if x_now is not None:
            x = x_now
        else:
            x = [float(v) for v in meas.x[:9]]
            if c.latency_compensation and t_a > meas.t_pose_s:
                t_p, applied_at = meas.t_pose_s, self.actuator.applied_at
                if self._fused is not None:
                    x = self._propagate_compiled(x, t_p, t_a)
                else:
                    x = propagate_state(x, lambda s: applied_at(t_p + s), t_a - t_p, c.mass_kg, c.gravity_mps2,
                                        max_step_s=_PROPAGATE_STEP_S)
        self._x_now = x
        tabulated = hasattr(ref, "table_for")
        if self._fused is not None and not c.enhanced_feedforward and tabulated:
            return self._solve_compiled(meas, ref, dt, u, x, rung=x_now is not None)
        if tabulated and x_now is None:
            self._ladder_table(t_a, ref, dt)  # the rows the compiled path's base asks for (the same table)
        profile = c.input_profile and dt > 0.0
        U, V = self._reference_rows(t_a, ref, dt, profile)
        if profile:
            delta, ff = self._profile(u, U, dt)
        else:
            delta, ff = None, (0.0, 0.0, 0.0, 0.0)
        base = self._effective_input(t_a, delta)
        target = self._target(t_a, ref)
        acc_extra = self._drag(x, V) if self.drag else None
        d = self._d_now = self._observe(meas, dt) if self.observer is not None else self._d_shared
        if d is not None:
            if acc_extra is None:
                acc_extra = [d] * len(self.grid)
            else:
                acc_extra = [[a0 + d[0], a1 + d[1], a2 + d[2]] for a0, a1, a2 in acc_extra]
        if c.enhanced_feedforward:
            rate = [ref.output_rate_at(t_a + T)[i] for i, T in enumerate(self.horizons_s)]
            rho, err, nr, enh = self.predictor.predict_and_solve(x, u, base, self.gain, target, wrap_yaw, acc_extra, rate)
        else:
            rho, err, nr = self.predictor.predict_and_solve(x, u, base, self.gain, target, wrap_yaw, acc_extra)
            enh = None
        return rho, err, nr, enh, ff

    def _propagate_compiled(self, x: list, t_p: float, t_a: float) -> list:
        """:func:`propagate_state` from the pose's time to t_a under the applied input, as one compiled call
        (:func:`nrd.control.kernels.propagate`; the input at the same stage times)."""
        c = self.config
        duration = t_a - t_p
        n = max(1, math.ceil(duration / _PROPAGATE_STEP_S))
        h = duration / n
        times = [t_p + 0.0]
        for k in range(n):
            times.append(t_p + (k + 0.5) * h)
            times.append(t_p + (k + 1) * h)
        inputs = self.actuator.applied_many(np.array(times, dtype=float))  # applied_at of each, one call
        # every argument of the types the warm-up compiled (nrd.control.compiled.warm_up): a YAML integer (g: 10)
        # must not make numba compile a new version in the middle of a flight
        out = self._fused.propagate(np.asarray(x, dtype=float), inputs, float(h), int(n), self._k_mass, self._k_g,
                                    np.empty(9))
        return out.tolist()

    def _solve_compiled(self, meas: Measurement, ref, dt: float, u, x, rung: bool = False):
        """:meth:`_solve` after the latency compensation as one compiled call (:func:`nrd.control.kernels.rung_solve`,
        the same equations; tests/unit/test_compiled_kernels.py compares the two).  ``rung``: a rung of the ladder,
        which reads the base's :meth:`_shared_inputs` of this tick."""
        c = self.config
        t_a = meas.t_arrive_s
        target = self._target(t_a, ref)
        if rung:
            shared = self._shared  # the base's, this tick (_schedule)
        else:
            shared = self._shared = self._shared_inputs(meas, ref, dt, u, x)
        xa, ua, t_a, dt, tab, k0, grid_ref, w0, active, te, cc, count, drag, has_drag, d, has_d = shared
        out = self._fused.rung_solve(
            xa, ua, t_a, dt, tab, k0, grid_ref, self._delayed_offsets, self._lead, self._grid_arr,
            self._before_dead, self._lo, self._hi, c.input_profile and dt > 0.0, self._k_scale, self._k_lagged,
            self._lag_maps, self._k_dead, self._k_tau, w0, active, te, cc, count, drag, has_drag, d, has_d,
            self._k_gain, self._k_h, self._k_steps, self._k_inv_m, self._k_g, np.array(target, dtype=float),
            self._k_out)
        if out[12] != 0.0:
            raise np.linalg.LinAlgError("d rho/du is singular (no control authority at this thrust/attitude)")
        v = out.tolist()
        return v[0:4], v[4:8], v[8:12], None, v[13:17]

    def _shared_inputs(self, meas: Measurement, ref, dt: float, u, x) -> tuple:
        """What every compiled rung of this tick reads, made once by the ladder's base: (x and u as arrays,
        t_a, dt, the reference table over the whole ladder's lookup span (``_k_span``), the actuator's pending
        arrays at t_a, the drag and the disturbance d_hat (this pose's observer update) as arrays and whether
        they act).  The rungs' ``_shared`` is set to it by :meth:`_schedule`; all of them are read-only."""
        t_a = float(meas.t_arrive_s)
        dt = float(dt)
        tab, k0, grid_ref = self._ladder_table(t_a, ref, dt)
        pending = self.actuator.pending_arrays(t_a)  # moves the model to t_a, before the observer reads it
        d = self._d_now = self._observe(meas, dt) if self.observer is not None else self._d_shared
        drag = self.drag
        return (np.array(x, dtype=float), np.array(u, dtype=float), t_a, dt, tab, int(k0), float(grid_ref),
                *pending, np.array(drag if drag else _ZERO3, dtype=float), bool(drag),
                np.array(d if d is not None else _ZERO3, dtype=float), d is not None)

    def _ladder_table(self, t_a: float, ref, dt: float):
        """``ref.table_for`` over the lookups of this tick on every rung of the ladder (:meth:`_ladder_span`), asked
        once by the base on both paths: the table's rows are then made the same way (one at a time as it creeps
        ahead, in a batch where it jumps) whichever rungs engage, and whichever path runs."""
        lo, hi, lead = self._k_span
        eps = 1e-6  # the table covers every lookup time, whatever their rounding
        return ref.table_for(t_a + lo - eps, max(t_a + hi, t_a + lead + max(dt, 0.0)) + eps)

    def _schedule(self, meas: Measurement, ref, dt: float, u, nr, direction) -> list[float]:
        """The large-error horizon schedule (docs/stability.md): the direction blended with the long-horizon flow's.

        s = max_i |(J^-1 e)_i| / room_i is the base flow's Newton step against the barrier box (room: the rate
        limits; for thrust the smaller margin of m g to its limits).  Its linear analysis holds only while the NR
        fixed point u + J^-1 e stays inside the box; the long horizon's J grows as T^3, so its step fits.  Weight
        lam = clip((s - on) / (full - on), 0, 1), taken at once when it rises, released with the time constant
        ``large_error_release_s`` (hysteresis: the base horizon returns only after the error has settled).
        With a middle rung (``mid_error_horizon_s``) the thresholds here are ``mid_error_on``/``mid_error_full`` and
        the rung's direction is its own schedule into the long flow (``large_error_on``/``full`` on its step).
        """
        c = self.config
        s = max(abs(n) / r for n, r in zip(nr, self._room))
        target = min(1.0, max(0.0, (s - self._on) / (self._full - self._on)))
        self._large = target > 0.0  # a transient: the offset integral waits (it is for steady offsets)
        if target >= self.blend:
            self.blend = target
        else:
            keep = math.exp(-dt / c.large_error_release_s) if c.large_error_release_s > 0.0 else 0.0
            self.blend = target + (self.blend - target) * keep
            if self.blend < 1e-4:
                self.blend = 0.0
        lam = self.blend
        long = self._long
        if lam == 0.0:
            if long._long is not None:
                long.blend = 0.0  # the middle rung's own blend starts afresh the next time it is engaged
            return direction
        long.z, long._d_shared, long._shared = self.z, self._d_now, self._shared
        _, _, nr_l, enh_l, ff_l = long._solve(meas, ref, dt, u, self._x_now)
        d_long = [n + f / a for n, f, a in zip(nr_l, ff_l, long.alpha)]
        if enh_l is not None:
            d_long = [d + v / a for d, v, a in zip(d_long, enh_l, long.alpha)]
        if long._long is not None:  # the middle rung: its own schedule into the long flow
            d_long = long._schedule(meas, ref, dt, u, nr_l, d_long)
        return [(1.0 - lam) * d + lam * dl for d, dl in zip(direction, d_long)]

    def _observe(self, meas: Measurement, dt: float) -> list[float]:
        """d_hat after this pose (nrd.control.disturbance), with the thrust applied at the pose's time."""
        thrust = self.actuator.applied_at(meas.t_pose_s)[0]
        x = meas.x
        return self.observer.update(x[3:6], x[6], x[7], x[8], thrust, dt, adapt_drag=self.adapting)

    def _integrate(self, meas: Measurement, ref, dt: float, saturated: bool) -> None:
        """z' = ki (r(t_p) - y(t_p)), frozen while the input barrier acts, |z| kept <= offset_limit_m (box I-CBF)."""
        if saturated:
            return
        r = ref.output_at(meas.t_pose_s)
        y = meas.x
        e = (r[0] - y[0], r[1] - y[1], r[2] - y[2], yaw_error(r[3], y[8]))
        lim = self.config.offset_limit_m
        rate = [k * ei for k, ei in zip(self.ki, e)]
        ones = (1.0, 1.0, 1.0, 1.0)
        limited = box_limited_rate(self.z, rate, (-lim,) * 4, (lim,) * 4, 1.0 / dt, ones, dt)
        self.z = [zi + dt * v for zi, v in zip(self.z, limited)]


class NRPlus:
    """nr-plus as a library object (``--controller nr-plus`` without the daemon): build it from a config and a
    plain trajectory, call :meth:`step` with the state and the time.

    * ``config``: an :class:`NRConfig` (default :func:`nr_plus_config`: the recommended set on the paper's vehicle);
    * ``reference``: anything with ``sample(t) -> RefSample`` (``nrd.trajectories.make_trajectory(...)``), or an
      object whose ``traj`` attribute is the tracked trajectory (the daemon's mission reference);
    * feasibility: the tracked trajectory is checked once against the barrier box (thrust limits, the smallest
      rate limit, :func:`nrd.control.barriers.barrier_box_report`); beyond it, with ``infeasible_horizon_s`` set,
      the flow is rebuilt at that horizon and :attr:`notes` says why.  A plain trajectory is checked too.
    * :meth:`step` takes the pose age and the command delay separately (:meth:`Measurement.from_ages`); they
      count only with ``latency_compensation`` (without it both are taken as 0, the paper's assumption).
    """

    def __init__(self, config: Optional[NRConfig] = None, reference=None):
        self.config = config if config is not None else nr_plus_config()
        self.flow = NRPlusController(self.config)  #: the NR flow with the variants (replaced by the fallback)
        self.horizon_s = self.config.horizon_s  #: the horizon flown (infeasible_horizon_s after the fallback)
        self.notes: list[str] = []  #: what the controller decided on its own, in words
        self.feasibility_checked = False
        self.reference = None
        self.inputs: Optional[ReferenceInputs] = None
        self._engaged = False
        if reference is not None:
            self.set_reference(reference)

    def set_reference(self, reference) -> None:
        """Track ``reference`` from now on: its input table is (re)built; the first trajectory seen is checked
        against the barrier box (:meth:`choose_horizon`)."""
        self.choose_horizon(reference)
        c = self.config
        self.reference = reference
        self.inputs = ReferenceInputs(reference, c.mass_kg, c.predictor, drag_n_per_mps=c.drag_n_per_mps,
                                      gravity_mps2=c.gravity_mps2)

    def choose_horizon(self, reference) -> None:
        """Feasibility fallback: a tracked trajectory beyond the barrier box flies with ``infeasible_horizon_s``
        (the short horizons are validated on feasible references only).  Checked once, on the first tracked
        trajectory: ``reference.traj`` when the reference has one (None: not yet tracking, nothing checked),
        else the reference itself."""
        c = self.config
        traj = reference.traj if hasattr(reference, "traj") else reference
        if traj is None or not hasattr(traj, "sample") or not c.infeasible_horizon_s > 0.0 \
                or self.feasibility_checked:
            return
        self.feasibility_checked = True
        report = barrier_box_report(c, traj)
        if not report.ok and c.infeasible_horizon_s != c.horizon_s:
            import dataclasses

            # the reference itself keeps the box saturated: a large-error blend would fly it at the long
            # horizon all along (fast vertical tall lemniscate: 0.31 m against 0.22 m at the plain 0.8 s)
            slow = dataclasses.replace(c, horizon_s=c.infeasible_horizon_s, horizons_s=(0.0, 0.0, 0.0, 0.0),
                                       large_error_horizon_s=0.0, mid_error_horizon_s=0.0)
            self.flow = NRPlusController(slow)
            self.horizon_s = slow.horizon_s
            why = "; ".join(report.describe().splitlines())
            self.notes.append(f"reference beyond the barrier limits ({why}): horizon "
                              f"{slow.horizon_s:g} s instead of {c.horizon_s:g} s")

    @property
    def u(self) -> tuple[float, float, float, float]:
        """The current input [thrust_n, p, q, r] (N, rad/s FRD)."""
        return self.flow.u

    def reset(self) -> None:
        """The next :meth:`step` starts afresh: input at hover, integral and actuator model at rest there.
        The horizon chosen for the reference is kept."""
        self._engaged = False

    def step_measurement(self, meas: Measurement, dt_s: float) -> NRStep:
        """One tick from a :class:`Measurement` (the daemon's path; :meth:`step` builds one)."""
        if self.inputs is None:
            raise ValueError("no reference: pass one to NRPlus(config, reference) or call set_reference first")
        if not self._engaged:
            self.flow.reset(t_s=meas.t_arrive_s)
            self._engaged = True
        return self.flow.step(meas, self.inputs, dt_s)

    def step(self, x: Sequence[float], t_s: float, dt_s: float, pose_age_s: float = 0.0,
             command_delay_s: float = 0.0) -> NRStep:
        """The command for the tick at ``t_s`` (s, the reference's clock) after ``dt_s`` (s) from the last.

        ``x`` = [px, py, pz, vx, vy, vz, roll, pitch, yaw] (NED, m, m/s, Z-Y-X rad) of a pose ``pose_age_s``
        old; the command reaches the autopilot ``command_delay_s`` after ``t_s``.  Returns the
        :class:`NRStep` (``u`` = [thrust_n, p, q, r]); ValueError on non-finite numbers."""
        if self.config.latency_compensation:
            meas = Measurement.from_ages(x, t_s, pose_age_s, command_delay_s)
        else:
            meas = Measurement.from_ages(x, t_s)
        return self.step_measurement(meas, dt_s)


def _lag_map(grid: Sequence[float], tau_s: float) -> np.ndarray:
    """L (n x n) with w = L c: the first-order lag's response on the grid to input samples c_j,
    linear between samples, from w(0) = 0 (exact first-order-hold steps, :func:`foh_lag_step`, whose
    w_j = e w_{j-1} + (tau/h (1 - e) - e) c_{j-1} + (1 - tau/h (1 - e)) c_j, e = exp(-h / tau), gives L row by row)."""
    n = len(grid)
    L = np.zeros((n, n))
    if tau_s <= 0.0:  # no lag: w = c from the first step on
        L[1:, 1:] = np.eye(n - 1)
        return L
    for j in range(1, n):
        h = grid[j] - grid[j - 1]
        e = math.exp(-h / tau_s)
        f = tau_s / h * (1.0 - e)
        L[j] = e * L[j - 1]
        L[j, j - 1] += f - e
        L[j, j] += 1.0 - f
    return L
