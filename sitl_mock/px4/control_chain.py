"""PX4's controller cascade for the active mode, and the AUTO-mode navigator.

    position setpoint --mc_pos_control--> attitude + thrust --mc_att_control--> body rates
    body rates + thrust --mc_rate_control + control_allocator--> motor commands

* OFFBOARD rate setpoints go straight to the rate loop; attitude setpoints enter
  at the attitude controller; position/velocity/acceleration setpoints
  (SET_POSITION_TARGET_LOCAL_NED) at the position controller (PX4_MAVLINK.md).
* AUTO.LOITER / POSCTL hold the position where the mode was entered; AUTO.LAND
  holds x, y and descends at PX4's land speed; AUTO.RTL flies to home at the
  current altitude, then lands; AUTO.TAKEOFF climbs MIS_TAKEOFF_ALT at
  MPC_TKO_SPEED (sitl_mock.px4.position_control generators).
* Rates: the rate loop runs every tick (the physics rate, 250-1000 Hz), the
  attitude loop on every attitude estimate (SIH's 4 ms grid, 250 Hz), the position loop on
  every estimator output (the 8 ms grid, 125 Hz: PX4 runs mc_pos_control on each
  vehicle_local_position update).
* Hover thrust: PX4's hover-thrust estimator (MPC_USE_HTE, on by default) learns
  the real hover throttle in flight; the mock uses the vehicle's converged
  value, ``model.hover_throttle``, from take-off.
* Actuator mismatch (scenario ``vehicle.actuator_dead_s`` / ``actuator_lag_s``, [thrust, roll, pitch, yaw]):
  the rate-loop setpoint (thrust and body rates, whichever loop made it) reaches the rate controller
  through an added dead time (whole ticks, ``round(d / dt)``) and then a first-order lag (exact
  discretization ``y += (1 - e^{-dt/tau}) (x - y)``); 0 = none (the default: the setpoint as is).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Optional, Sequence

from nrd.core.frames import euler_from_quat
from sitl_mock.commander import LAND, LOITER, OFFBOARD, POSCTL, RTL, TAKEOFF
from sitl_mock.px4.allocation import Allocator
from sitl_mock.px4.attitude_control import AttitudeController
from sitl_mock.px4.attitude_reference import AttitudeReference
from sitl_mock.px4.params import Px4Params
from sitl_mock.px4.position_control import (PositionController, hold_setpoint, land_setpoint, takeoff_setpoint)
from sitl_mock.px4.rate_control import RateLoop
from sitl_mock.vehicle import VehicleModel

__all__ = ["ControlChain"]

NAN = float("nan")
#: RTL: within this horizontal distance of home the vehicle lands in place (rec. §6: 0.4 m -> lands in place)
RTL_LAND_RADIUS_M = 1.0


class ControlChain:
    """Stateful cascade (controller memories) driven by the simulator once per tick."""

    def __init__(self, model: VehicleModel, params: Px4Params, dt_s: float, *,
                 dead_s: Sequence[float] = (0.0, 0.0, 0.0, 0.0), lag_s: Sequence[float] = (0.0, 0.0, 0.0, 0.0)):
        self.params = params
        self._dead_ticks = tuple(max(0, round(float(d) / dt_s)) for d in dead_s)
        self._lag_a = tuple(1.0 - math.exp(-dt_s / float(tau)) if tau > 0.0 else 1.0 for tau in lag_s)
        self._mismatch = any(self._dead_ticks) or any(a != 1.0 for a in self._lag_a)
        self._sp_history: deque = deque(maxlen=max(self._dead_ticks) + 1)
        self._sp_lagged: Optional[list] = None
        self.dt_s = dt_s
        self.allocator = Allocator(model, params.mc_airmode)
        self.rate_loop = RateLoop(params, self.allocator, dt_s)
        self.attitude = AttitudeController(params)
        self.att_ref = AttitudeReference(params.mc_ref_w_n, params.mc_ref_ff, math.radians(params.mc_ref_ff_max))
        self.q_ref = (1.0, 0.0, 0.0, 0.0)  # what the attitude law tracks (sitl_mock.px4.attitude_reference)
        self._att_msg = None  # the attitude-mode setpoint last fed to the reference model, and when
        self._att_msg_t = 0.0
        self.position = PositionController(params, hover_thrust=model.hover_throttle)
        self.rate_state = self.rate_loop.initial_state()
        self.pos_state = self.position.initial_state()
        self.pos_every = max(1, round(0.008 / dt_s))
        self.att_every = max(1, round(0.004 / dt_s))
        self._k = 0
        self.quat_sp = (1.0, 0.0, 0.0, 0.0)
        self.rate_sp = (0.0, 0.0, 0.0)
        self.thrust_sp = 0.0
        self.yawspeed_sp = 0.0
        self.position_active = False
        self.last_traj = None
        self._nav_mode: Optional[tuple] = None
        self._nav_anchor = (0.0, 0.0, 0.0)
        self._nav_yaw = 0.0
        self._nav_t0 = 0.0
        self.takeoff_done = False

    # --- navigator (PX4's AUTO modes, simplified) ----------------------------------------

    def navigator_request(self, nav: tuple, truth, home_ned_m, t_s: float):
        """('position', setpoint) for the AUTO/POSCTL mode ``nav`` (or OFFBOARD without a setpoint: hold)."""
        if nav != self._nav_mode:
            self._nav_mode = nav
            self._nav_anchor = tuple(truth.pos_ned_m)
            self._nav_yaw = euler_from_quat(truth.quat_wxyz)[2]
            self._nav_t0 = t_s
            self.takeoff_done = False
            self.pos_state = self.position.initial_state() if nav == TAKEOFF else self.pos_state
        pos = truth.pos_ned_m
        height = max(0.0, -pos[2])
        if nav == LAND:
            return ("position", land_setpoint(self._nav_anchor, height, self._nav_yaw, self.params))
        if nav == RTL:
            dx, dy = home_ned_m[0] - pos[0], home_ned_m[1] - pos[1]
            if math.hypot(dx, dy) <= RTL_LAND_RADIUS_M:
                return ("position", land_setpoint(home_ned_m, height, self._nav_yaw, self.params))
            return ("position", hold_setpoint((home_ned_m[0], home_ned_m[1], self._nav_anchor[2]), self._nav_yaw))
        if nav == TAKEOFF:
            sp = takeoff_setpoint(t_s - self._nav_t0, self._nav_anchor, self.params.mis_takeoff_alt, self._nav_yaw,
                                  self.params)
            self.takeoff_done = math.isnan(sp.vel_ned_mps[2]) or sp.vel_ned_mps[2] == 0.0
            return ("position", sp)
        return ("position", hold_setpoint(self._nav_anchor, self._nav_yaw))  # LOITER, POSCTL, OFFBOARD w/o setpoint

    def leave_navigator(self) -> None:
        self._nav_mode = None

    # --- one tick ---------------------------------------------------------------------------

    def step(self, request, truth, estimate, armed: bool, landed: bool, t_s: float) -> tuple[float, float, float, float]:
        """Motor commands 0..1 for this tick."""
        kind, sp = request
        self._k += 1
        if kind == "rates":
            self.position_active = False
            self.rate_sp = sp.rates_frd_radps
            self.thrust_sp = sp.thrust
            self.att_ref.reset()
        else:
            if kind == "attitude":
                self.position_active = False
                self.quat_sp, self.thrust_sp, self.yawspeed_sp = sp.quat_wxyz, sp.thrust, sp.yaw_rate_radps
                if sp is not self._att_msg:  # a new setpoint: PX4 moves its reference once per setpoint
                    self.q_ref = self.att_ref.setpoint(self.quat_sp, self.yawspeed_sp, t_s - self._att_msg_t)
                    self._att_msg, self._att_msg_t = sp, t_s
            else:
                self.position_active = True
                self.last_traj = sp
                if self._k % self.pos_every == 0 or self._k == 1:
                    if not armed or landed and self.thrust_sp < 1e-3:
                        self.pos_state = self.position.initial_state()
                    yaw = euler_from_quat(estimate.quat_wxyz)[2]
                    self.pos_state, out = self.position.update(self.pos_state, sp, estimate.pos_ned_m,
                                                               estimate.vel_ned_mps, yaw, self.dt_s * self.pos_every)
                    self.quat_sp, self.thrust_sp = out.quat_sp_wxyz, out.thrust
                    self.yawspeed_sp = out.yawspeed_sp_radps if math.isfinite(out.yawspeed_sp_radps) else 0.0
                    self.q_ref = self.att_ref.setpoint(self.quat_sp, self.yawspeed_sp, self.dt_s * self.pos_every)
            if self._k % self.att_every == 0 or self._k == 1:
                rate_sp = self.attitude.rate_setpoint(estimate.quat_wxyz, self.q_ref, self.yawspeed_sp)
                if self.att_ref.ff_gain != 0.0:
                    ff = self.att_ref.feed_forward(estimate.quat_wxyz)
                    rate_sp = self.attitude.clip(tuple(r + f for r, f in zip(rate_sp, ff)))
                self.rate_sp = rate_sp
        if not armed:
            self.pos_state = self.position.initial_state()
            self.att_ref.reset()
        rate_sp, thrust_sp = self._actuator_mismatch(self.rate_sp, self.thrust_sp) if self._mismatch else \
            (self.rate_sp, self.thrust_sp)
        self.rate_state, motors = self.rate_loop.step(self.rate_state, truth.omega_frd_radps, rate_sp,
                                                      thrust_sp, armed=armed, landed=landed)
        return motors

    def _actuator_mismatch(self, rate_sp, thrust_sp):
        """(rates, thrust) after the added dead time and lag per channel (module docstring)."""
        if not self._mismatch:
            return rate_sp, thrust_sp
        now = (float(thrust_sp), *(float(v) for v in rate_sp))
        hist = self._sp_history
        if not hist:
            hist.extend([now] * hist.maxlen)  # before the first setpoint: as if held
        hist.append(now)
        delayed = [hist[-1 - n][c] for c, n in enumerate(self._dead_ticks)]
        if self._sp_lagged is None:
            self._sp_lagged = list(delayed)
        y = self._sp_lagged
        for c, a in enumerate(self._lag_a):
            y[c] += a * (delayed[c] - y[c])
        return (y[1], y[2], y[3]), y[0]

    # --- echoes for ATTITUDE_TARGET / POSITION_TARGET_LOCAL_NED --------------------------------

    def attitude_target(self):
        """(q, rates, thrust, type_mask) as PX4's ATTITUDE_TARGET reports the active setpoint."""
        return self.quat_sp, self.rate_sp, self.thrust_sp, 0

    def position_target(self):
        sp = self.last_traj
        if sp is None:
            return (NAN,) * 3, (NAN,) * 3, (NAN,) * 3, NAN, NAN
        return sp.pos_ned_m, sp.vel_ned_mps, sp.acc_ned_mps2, sp.yaw_rad, sp.yaw_rate_radps
