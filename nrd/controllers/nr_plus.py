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

Timing (latency compensation): the one-way link latency is half the TIMESYNC
round trip (:attr:`nrd.link.timesync.TimeSync.link_rtt_s`; ``latency_default_s``
before the first reply); the pose's time is its autopilot stamp mapped by the
TIMESYNC offset when that has converged, else its receive time minus the
one-way latency; the command reaches PX4 one one-way latency after it is sent.
Without latency compensation both are taken as now (the paper's assumption).

Feasibility: a tracked reference beyond the barrier box flies with
``infeasible_horizon_s`` (when set), decided on the first tracked tick and said
once through :meth:`NRPlusController.drain_notes`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional

from nrd.control.nr_flow import NRConfig
from nrd.control.nr_plus import Measurement
from nrd.control.nr_plus import NRPlusController as NRPlusFlow
from nrd.control.reference_inputs import ReferenceInputs
from nrd.controllers.base import Setpoint
from nrd.controllers.nr import NRController
from nrd.link.timesync import one_way_latency_s

__all__ = ["NRPlusController", "make", "make_variants"]


class NRPlusController(NRController):
    """NR flow with variants (:mod:`nrd.control.nr_plus`; timing and feasibility: module docstring)."""

    def __init__(self, config: NRConfig, thrust_model, name: str = "nr-plus"):
        self.name = name
        self.config = config
        self.thrust_model = thrust_model
        self.controller = NRPlusFlow(config)
        self.horizon_s = config.horizon_s
        self.timesync = None  # nrd.link.timesync.TimeSync (bind_timesync)
        self._engaged = False
        self._reference = None
        self._inputs: Optional[ReferenceInputs] = None
        self.feasibility_checked = False
        self.notes: list[str] = []  # what the controller decided on its own (all so far)
        self._drained = 0

    def bind_timesync(self, timesync: Any) -> None:
        """The link's time sync: pose ages and the round trip for latency compensation."""
        self.timesync = timesync

    def timing(self, t: float, vehicle) -> tuple[float, float]:
        """(t_pose, t_arrive) in the controller's clock (module docstring): the pose's time mapped by its own
        source (``vehicle.pose_time_s``), the command's arrival one uplink latency (TIMESYNC) after ``t``."""
        pose = vehicle.pose
        if not self.config.latency_compensation or pose is None:
            return t, t
        one_way = one_way_latency_s(self.timesync, self.config.latency_default_s)
        return min(vehicle.pose_time_s(pose, self.config.latency_default_s), t), t + one_way

    def _choose_horizon(self, reference) -> None:
        """Feasibility handling: a tracked trajectory beyond the barrier box flies with ``infeasible_horizon_s``
        (the short horizons are validated on feasible references only; the preflight warning says so)."""
        c = self.config
        traj = getattr(reference, "traj", None)
        if traj is None or not c.infeasible_horizon_s > 0.0 or self.feasibility_checked:
            return
        from nrd.flight.preflight import controller_limits_report

        self.feasibility_checked = True
        report = controller_limits_report(c, traj)
        if not report.ok and c.infeasible_horizon_s != c.horizon_s:
            slow = dataclasses.replace(c, horizon_s=c.infeasible_horizon_s, horizons_s=(0.0, 0.0, 0.0, 0.0))
            self.controller = NRPlusFlow(slow)
            self.horizon_s = slow.horizon_s
            why = "; ".join(report.describe().splitlines())
            self.notes.append(f"reference beyond the barrier limits ({why}): horizon "
                              f"{slow.horizon_s:g} s instead of {c.horizon_s:g} s")

    def track(self, t: float, dt: float, vehicle, reference) -> Setpoint:
        t_pose, t_a = self.timing(t, vehicle)
        if not self._engaged:
            self._choose_horizon(reference)
            self.controller.reset(t_s=t_a)
            self._engaged = True
        if reference is not self._reference:
            self._reference = reference
            self._inputs = ReferenceInputs(reference, self.config.mass_kg, self.config.predictor,
                                           drag_n_per_mps=self.config.drag_n_per_mps)
        step = self.controller.step(Measurement(vehicle.state_vector(), t_pose, t_a), self._inputs, dt)
        cmd = self.thrust_model.throttle_from_force(step.u[0])
        sp = self._rates(t, step.u, cmd, step)
        sp.r_future = tuple(reference.sample(t_a + self.horizon_s).output)
        return sp

    def reset(self) -> None:
        """The next :meth:`track` starts afresh: input at hover, integral and actuator model at rest.
        The horizon chosen for the reference (feasibility) is kept: it was said once, before take-off."""
        self._engaged = False

    def describe(self) -> dict:
        out = super().describe()
        c = self.config
        out.update(latency_compensation=c.latency_compensation, infeasible_horizon_s=c.infeasible_horizon_s,
                   horizons_s=[float(h) for h in self.controller.horizons_s])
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
