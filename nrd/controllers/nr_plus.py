"""``--controller nr-plus`` and ``nr-variants``: the NR flow with the variants beyond the paper.

:mod:`nrd.control.nr_plus` (input-profile, actuator-lag-aware and
latency-compensated prediction, drag, offset rejection, ...) behind
:class:`nrd.controllers.base.Controller`; the same message as ``nr``
(SET_ATTITUDE_TARGET, body rates + throttle, :mod:`nrd.controllers.nr`).

* ``nr-plus`` flies the ``nr_plus`` section (:class:`nrd.app.config.NRPlusConfig`,
  the recommended set) applied on top of ``controller`` (its mass and limits);
* ``nr-variants`` flies the ``controller`` section with exactly the variant
  switches set there (one variant at a time in ``nrd bench variants``); with
  none switched on it is the paper's controller (the same code as ``nr``).

A thin adapter: the controller itself, its reference-input table and the
feasibility fallback are the library's :class:`nrd.control.nr_plus.NRPlus`; this
module feeds it the vehicle's pose and the link's timing, and turns its input into
the message.

Timing (latency compensation): the pose age is the tick time minus the pose's time
(``vehicle.pose_time_s``: its autopilot stamp mapped by the TIMESYNC offset when that
has converged, else its receive time minus the one-way latency); the command delay
is the one-way link latency, half the TIMESYNC round trip
(:attr:`nrd.link.timesync.TimeSync.link_rtt_s`; ``latency_default_s`` before the
first reply).  Without latency compensation both are 0 (the paper's assumption).

Feasibility: a tracked reference beyond the barrier box flies with
``infeasible_horizon_s`` (when set), decided on the first tracked tick and said
once through :meth:`NRPlusController.drain_notes`.
"""

from __future__ import annotations

from typing import Any, Optional

from nrd.control.nr_flow import NRConfig
from nrd.control.nr_plus import Measurement, NRPlus
from nrd.controllers.base import Setpoint
from nrd.controllers.nr import NRController
from nrd.link.timesync import one_way_latency_s
from nrd.trajectories.base import output_at

__all__ = ["NRPlusController", "make", "make_variants", "gyro_rates"]

#: mission phases in which nr-plus's estimators adapt (hovering at the start, tracking, flying back): in the air,
#: where thrust and drag act on the vehicle (nrd.control.thrust_gain, nrd.control.drag_estimate)
_ADAPT_PHASES = ("settle", "track", "return")


#: the pose provider whose body rates are the autopilot's gyro (nrd.pose.POSE_SOURCES["px4"]: ODOMETRY, its
#: filtered gyro); a motion-capture pose's rate is a finite difference over its velocity window
_GYRO_PROVIDER = "px4"


def gyro_rates(pose) -> Optional[tuple]:
    """The pose's body rates where they are PX4's gyro, else None (the rate-lag estimator then holds the config's
    tau: a motion-capture rate lags by half its differencing window, which the estimator would learn as rate-loop
    lag and over-predict with; docs/stability.md section 10)."""
    if pose is None or getattr(pose, "provider", None) != _GYRO_PROVIDER:
        return None
    return getattr(pose, "omega_frd_radps", None)


class NRPlusController(NRController):
    """NR flow with variants (:mod:`nrd.control.nr_plus`; timing and feasibility: module docstring)."""

    def __init__(self, config: NRConfig, thrust_model, name: str = "nr-plus"):
        self.name = name
        self.config = config
        self.thrust_model = thrust_model
        self.plus = NRPlus(config)  #: the library object: flow, reference inputs, feasibility fallback
        self.timesync = None  # nrd.link.timesync.TimeSync (bind_timesync)
        self.notes: list[str] = self.plus.notes  # what the controller decided on its own (all so far)
        self._drained = 0

    @property
    def controller(self):
        """The NR flow flown now (:class:`nrd.control.nr_plus.NRPlusController`; the fallback's after it)."""
        return self.plus.flow

    @property
    def horizon_s(self) -> float:
        return self.plus.horizon_s

    @property
    def feasibility_checked(self) -> bool:
        return self.plus.feasibility_checked

    @property
    def _engaged(self) -> bool:  # idle() (the base adapter) disengages: the library object restarts
        return self.plus._engaged

    @_engaged.setter
    def _engaged(self, value: bool) -> None:
        self.plus._engaged = bool(value)

    def bind_timesync(self, timesync: Any) -> None:
        """The link's time sync: pose ages and the round trip for latency compensation."""
        self.timesync = timesync

    def ages(self, t: float, vehicle) -> tuple[float, float]:
        """(pose age, command delay) in s at tick time ``t`` (module docstring): ``t`` minus the pose's time
        mapped by its own source (``vehicle.pose_time_s``, never after ``t``), and the uplink's one-way latency
        (TIMESYNC).  (0, 0) without latency compensation or pose."""
        pose = vehicle.pose
        if not self.config.latency_compensation or pose is None:
            return 0.0, 0.0
        one_way = one_way_latency_s(self.timesync, self.config.latency_default_s)
        return t - min(vehicle.pose_time_s(pose, self.config.latency_default_s), t), one_way

    def prepare(self, traj) -> None:
        """Before the first tick (:mod:`nrd.controllers.base`): the feasibility check of ``traj`` against the
        barrier box (:meth:`nrd.control.nr_plus.NRPlus.choose_horizon`; beyond it the flight uses
        ``infeasible_horizon_s``, the preflight warning says so).  It samples the whole trajectory (30-40 ms): in
        the first take-off tick it held the loop that long (pose 44-58 ms old, 2026-12-25)."""
        self.plus.choose_horizon(traj)

    def track(self, t: float, dt: float, vehicle, reference) -> Setpoint:
        pose_age, delay = self.ages(t, vehicle)
        meas = Measurement.from_ages(vehicle.state_vector(), t, pose_age, delay, gyro_rates(vehicle.pose))
        if not self.plus._engaged:
            self.plus.choose_horizon(reference)
        if reference is not self.plus.reference:
            self.plus.set_reference(reference)
        flow = self.plus.flow
        if flow.gain_estimator is not None or flow.drag_estimator is not None or flow.rate_lag is not None \
                or flow.observer is not None:
            phase_at = getattr(reference, "phase_at", None)  # the mission's: the estimators adapt in the air only
            flow.adapting = phase_at is None or phase_at(t) in _ADAPT_PHASES
        step = self.plus.step_measurement(meas, dt)
        cmd = self.thrust_model.throttle_from_force(step.u[0] / self.plus.flow.thrust_gain)
        sp = self._rates(t, step.u, cmd, step)
        sp.r_future = output_at(reference, meas.t_arrive_s + self.horizon_s)  # the position and yaw alone
        return sp

    def reset(self) -> None:
        """The next :meth:`track` starts afresh: input at hover, integral and actuator model at rest.
        The horizon chosen for the reference (feasibility) is kept: it was said once, before take-off."""
        self.plus.reset()

    def describe(self) -> dict:
        out = super().describe()
        c = self.config
        out.update(latency_compensation=c.latency_compensation, infeasible_horizon_s=c.infeasible_horizon_s,
                   horizons_s=[float(h) for h in self.controller.horizons_s])
        flow = self.plus.flow
        if flow.rate_lag is not None:  # what the estimators learnt of the vehicle (at the end of the flight)
            out.update(rate_lag_factor=round(flow.rate_lag.factor, 4),
                       rate_tau_ms=[round(1e3 * t, 2) for t in flow.rate_lag.tau_s])
        if flow.gain_estimator is not None:
            out.update(thrust_gain=round(flow.thrust_gain, 4))
        return out


def make(app_cfg) -> NRPlusController:
    """``nr-plus``: the ``nr_plus`` section applied on top of ``controller``."""
    return NRPlusController(app_cfg.nr_plus.apply(app_cfg.controller), app_cfg.vehicle.thrust_model.build())


def make_variants(app_cfg) -> NRController:
    """``nr-variants``: the ``controller`` section with exactly its variant switches (none: the paper's code)."""
    c, tm = app_cfg.controller, app_cfg.vehicle.thrust_model.build()
    if c.variants:
        return NRPlusController(c, tm, name="nr-variants")
    return NRController(c, tm, name="nr-variants")
