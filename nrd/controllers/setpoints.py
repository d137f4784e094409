"""What the companion streams each tick, per controller (``--controller``).

* ``nr`` -- the Newton-Raphson flow controller (:mod:`nrd.control.nr_flow`): body
  rates and collective thrust, SET_ATTITUDE_TARGET (82) with type_mask 128
  (attitude ignored; all three rates valid, as PX4 requires), thrust converted
  from newtons to PX4's normalized throttle only here (:mod:`nrd.core.thrust_models`).
* ``nr-plus`` -- the NR flow with the variants beyond the paper
  (:mod:`nrd.control.nr_plus`: input-profile, actuator-lag-aware and
  latency-compensated prediction, offset rejection), configured by the
  ``nr_plus`` section (:class:`nrd.app.config.NRPlusConfig`) on top of
  ``controller``; the same message.  ``nr`` with variants switched on in
  ``controller`` runs through the same code.
* ``px4`` -- the paper's baseline: SET_POSITION_TARGET_LOCAL_NED (84), LOCAL_NED,
  the reference position and yaw only; PX4's own cascade tracks it.
* ``px4-ff`` -- the same plus the reference velocity and acceleration as
  feed-forward: the strongest fair baseline.

Before take-off (streaming so PX4 accepts OFFBOARD) ``nr`` sends zero rates and a
low idle thrust; ``px4``/``px4-ff`` send a position hold at the current pose.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Optional

from nrd.control.nr_flow import NRConfig, NRController, NRStep
from nrd.control.nr_plus import Measurement, NRPlusController
from nrd.control.reference_inputs import ReferenceInputs
from nrd.core.frames import GRAVITY_MPS2
from nrd.link.timesync import one_way_latency_s, pose_time_s

__all__ = ["Setpoint", "NRSetpoints", "PX4Setpoints", "make_setpoints", "CONTROLLERS"]

CONTROLLERS = ("nr", "nr-plus", "px4", "px4-ff")
TYPE_MASK_RATES = 128  # attitude ignored, roll/pitch/yaw rates and thrust used
TYPE_MASK_POSITION = 0b100111111000  # velocity, acceleration and yaw rate ignored
TYPE_MASK_POSITION_FF = 0b100000000000  # yaw rate ignored
IDLE_THRUST_FRACTION = 0.3  # of the hover thrust, before take-off


@dataclass
class Setpoint:
    """One message to send and what produced it (for the log)."""

    name: str
    fields: dict
    u: tuple = (math.nan,) * 4  # NR input [thrust_n, p, q, r] (NaN for position setpoints)
    throttle: float = math.nan
    saturation: int = 0
    step: Optional[NRStep] = None
    r_future: Optional[tuple] = None  # r(t + T) the controller used (logged, not sampled again)


class NRSetpoints:
    name = "nr"

    def __init__(self, config: NRConfig, thrust_model):
        self.config = config
        self.thrust_model = thrust_model
        self.controller = NRController(config)
        self.horizon_s = config.horizon_s
        self._engaged = False

    def idle(self, t: float, vehicle) -> Setpoint:
        f = IDLE_THRUST_FRACTION * self.config.mass_kg * GRAVITY_MPS2
        cmd = self.thrust_model.throttle_from_force(max(f, self.thrust_model.min_force_n))
        self._engaged = False
        return self._rates(t, (f, 0.0, 0.0, 0.0), cmd, None)

    def track(self, t: float, dt: float, vehicle, reference) -> Setpoint:
        if not self._engaged:
            self.controller.reset()  # hover input: the integrator starts at m g
            self._engaged = True
        x = vehicle.state_vector()
        r_future = reference.sample(t + self.horizon_s).output
        step = self.controller.step(x, r_future, dt)
        cmd = self.thrust_model.throttle_from_force(step.u[0])
        sp = self._rates(t, step.u, cmd, step)
        sp.r_future = tuple(r_future)
        return sp

    def _rates(self, t, u, cmd, step) -> Setpoint:
        fields = dict(time_boot_ms=int(t * 1000) & 0xFFFFFFFF, type_mask=TYPE_MASK_RATES, q=[1.0, 0.0, 0.0, 0.0],
                      body_roll_rate=u[1], body_pitch_rate=u[2], body_yaw_rate=u[3], thrust=cmd.throttle)
        return Setpoint("SET_ATTITUDE_TARGET", fields, tuple(u), cmd.throttle, cmd.saturation, step)


class NRPlusSetpoints(NRSetpoints):
    """NR flow with variants (:mod:`nrd.control.nr_plus`).

    Timing (latency compensation): the one-way link latency is half the
    TIMESYNC round trip (:attr:`nrd.link.timesync.TimeSync.link_rtt_s`;
    ``latency_default_s`` before the first reply); the pose's time is its
    autopilot stamp mapped by the TIMESYNC offset when that has converged,
    else its receive time minus the one-way latency; the command reaches PX4
    one one-way latency after it is sent.  Without latency compensation both
    are taken as now (the paper's assumption).
    """

    def __init__(self, config: NRConfig, thrust_model, name: str = "nr-plus"):
        self.name = name
        self.config = config
        self.thrust_model = thrust_model
        self.controller = NRPlusController(config)
        self.horizon_s = config.horizon_s
        self.timesync = None  # nrd.link.timesync.TimeSync, set by the daemon
        self._engaged = False
        self._reference = None
        self._inputs: Optional[ReferenceInputs] = None
        self.feasibility_checked = False
        self.notes: list[str] = []  # what the controller decided on its own (logged by the daemon)

    def timing(self, t: float, pose) -> tuple[float, float]:
        """(t_pose, t_arrive) in the controller's clock (class docstring)."""
        if not self.config.latency_compensation or pose is None:
            return t, t
        one_way = one_way_latency_s(self.timesync, self.config.latency_default_s)
        return min(pose_time_s(pose, self.timesync, self.config.latency_default_s), t), t + one_way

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
            self.controller = NRPlusController(slow)
            self.horizon_s = slow.horizon_s
            why = "; ".join(report.describe().splitlines())
            self.notes.append(f"reference beyond the barrier limits ({why}): horizon "
                              f"{slow.horizon_s:g} s instead of {c.horizon_s:g} s")

    def track(self, t: float, dt: float, vehicle, reference) -> Setpoint:
        t_pose, t_a = self.timing(t, vehicle.pose)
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


class PX4Setpoints:
    """``px4`` (position only) or ``px4-ff`` (position + velocity + acceleration feed-forward)."""

    def __init__(self, feed_forward: bool):
        self.name = "px4-ff" if feed_forward else "px4"
        self.feed_forward = feed_forward
        self.horizon_s = 0.0
        self._hold = None

    def idle(self, t: float, vehicle) -> Setpoint:
        p = vehicle.pose.pos_ned_m if vehicle.pose is not None else (0.0, 0.0, 0.0)
        yaw = vehicle.state_vector()[8] if vehicle.pose is not None else 0.0
        return self._position(t, p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw, TYPE_MASK_POSITION)

    def track(self, t: float, dt: float, vehicle, reference) -> Setpoint:
        r = reference.sample(t)
        mask = TYPE_MASK_POSITION_FF if self.feed_forward else TYPE_MASK_POSITION
        return self._position(t, r.pos_ned_m, r.vel_ned_mps, r.acc_ned_mps2, r.yaw_rad, mask)

    def _position(self, t, p, v, a, yaw, mask) -> Setpoint:
        fields = dict(time_boot_ms=int(t * 1000) & 0xFFFFFFFF, coordinate_frame=1, type_mask=mask,
                      x=float(p[0]), y=float(p[1]), z=float(p[2]), vx=float(v[0]), vy=float(v[1]), vz=float(v[2]),
                      afx=float(a[0]), afy=float(a[1]), afz=float(a[2]), yaw=float(math.remainder(yaw, 2 * math.pi)),
                      yaw_rate=0.0)
        return Setpoint("SET_POSITION_TARGET_LOCAL_NED", fields)


def make_setpoints(name: str, nr_config: NRConfig, thrust_model, nr_plus_config: Optional[NRConfig] = None):
    """The setpoint source for ``--controller name``; ``nr-plus`` flies ``nr_plus_config``
    (default: ``nr_config`` with the recommended variants, :func:`nrd.app.config.nr_plus_defaults`)."""
    if name == "nr":
        if nr_config.variants:
            return NRPlusSetpoints(nr_config, thrust_model, name="nr")
        return NRSetpoints(nr_config, thrust_model)
    if name == "nr-plus":
        if nr_plus_config is None:
            from nrd.app.config import NRPlusConfig

            nr_plus_config = NRPlusConfig().apply(nr_config)
        return NRPlusSetpoints(nr_plus_config, thrust_model)
    if name in ("px4", "px4-ff"):
        return PX4Setpoints(feed_forward=name == "px4-ff")
    raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
