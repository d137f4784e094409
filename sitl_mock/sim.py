"""SitlMock: one simulated PX4 quadrotor on a MAVLink byte link, advanced by the caller's clock.

The whole autopilot is a deterministic function of (configuration, seed, the
bytes received and when): ``receive(data, t)`` feeds companion bytes,
``advance(t)`` simulates up to PX4 boot time ``t`` and returns the frames PX4
sent, each with its send time.  The real-time endpoint (UDP, serial) and the
lockstep runner both drive this one class; neither it nor anything it calls
reads a clock.

Per tick (``physics_rate_hz``, default 500 Hz):
scenario events -> commander (modes, failsafe, land detector) -> PX4 control
chain for the active mode (position -> attitude -> rate loop -> allocation) ->
rigid-body physics (RK4) with wind -> battery -> estimator -> telemetry due on
its grid.  Command answers and texts go out on the next tick (recorded ACK
latency 1.5-15 ms).  STATUSTEXT is held until ``statustext_ready_s``
(rec. §3: none delivered before ~2.6 s after boot).

A ``clock_stall`` event stops the autopilot for its ``duration_s`` on the caller's clock, as a SIGSTOP of PX4
SITL or a host stall does to lockstep SIH (measured on PX4 SITL, 0.5 s: nothing sent meanwhile, the stamps resume
where they stopped, 0.5 s behind the wall clock from then on): no physics, control, estimator or telemetry; bytes
received wait (a socket's buffer) and are handled when it resumes, the requests answered then; every stamp sent
afterwards (time since boot, TIMESYNC's tc1) is behind by the time stood still.

Vision from the companion (ODOMETRY with estimator_type VISION/VIO in LOCAL_NED/LOCAL_FRD,
VISION_POSITION_ESTIMATE) is fused by :mod:`sitl_mock.vision_fusion` when ``vision_fusion``
is on (constructor or YAML ``estimator.vision_fusion``), per EKF2_EV_CTRL / EKF2_HGT_REF;
otherwise it is only counted (:attr:`SitlMock.vision_stats`).  Its stamp is the arrival time
until PX4's TIMESYNC (the companion's replies to the mock's requests) has 500 round trips
under 10 ms, then ``time_usec`` mapped to PX4 boot time, never later than the arrival.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from typing import Optional, Sequence

import numpy as np

from nrd.core.frames import euler_from_quat
from nrd.link.codec import MavCodec
from nrd.link.mavlink_ids import MavCmd, MavResult
from nrd.link.px4_modes import BASE_MODE_ARMED, BASE_MODE_AUTO, BASE_MODE_CUSTOM, BASE_MODE_GUIDED, \
    BASE_MODE_STABILIZE, AutoSubMode, MainMode, custom_mode
from nrd.link.timesync import TimeSync
from sitl_mock import telemetry as tm
from sitl_mock.battery import battery_step, initial_battery
from sitl_mock.commander import LANDED, OFFBOARD, POSCTL, TAKEOFF, Ack, Commander, Text
from sitl_mock.estimator import Estimator
from sitl_mock.physics import _rotor_thrusts_fast, _specific_force_fast, initial_state
from sitl_mock.physics import _step_fast as _physics_step_fast
from sitl_mock.px4.control_chain import ControlChain
from sitl_mock.px4.params import Px4Params
from sitl_mock.scenarios import FUTURE_STAMP_US, Scenario, load_scenarios
from sitl_mock.setpoints import (AttitudeSetpoint, PositionSetpoint, RateSetpoint, addressed_to,
                                 parse_attitude_target, parse_position_target)
from sitl_mock.streams import DEFAULT_RATES_HZ, MSG_IDS, StreamScheduler
from sitl_mock.vehicle import VehicleModel, load_vehicle
from sitl_mock.vision_fusion import EvParams, VisionFusion, VisionSample
from sitl_mock.wind import WindModel, _wind_step_fast, initial_wind_state

__all__ = ["SitlMock"]

STATUSTEXT_READY_S = 2.6
#: AUTOPILOT_VERSION as the recorded PX4 build reports it (rec. header)
CAPABILITIES = 59647
_MSG_ID_AUTOPILOT_VERSION = 148
#: the HEARTBEAT of the ``spoof_heartbeat`` / ``foreign_autopilot`` events: armed AUTO.LOITER (PX4's base_mode 157)
_LOITER_ARMED = (BASE_MODE_CUSTOM | BASE_MODE_AUTO | BASE_MODE_GUIDED | BASE_MODE_STABILIZE | BASE_MODE_ARMED,
                 custom_mode(MainMode.AUTO, AutoSubMode.LOITER), 4)  # base_mode, custom_mode, MAV_STATE_ACTIVE
#: PX4 timesync: only round trips below 10 ms count (PX4_MAVLINK.md "TIMESYNC")
TIMESYNC_MAX_RTT_S = 0.010
#: PX4 stamps vision with its arrival time until TIMESYNC has 500 good samples (PX4_MAVLINK.md "Motion capture")
TIMESYNC_CONVERGENCE_SAMPLES = 500
#: our TIMESYNC requests a reply may answer (the requester's timeout, nrd.link.timesync's default)
_TIMESYNC_REQUEST_TIMEOUT_S = 1.0
#: ODOMETRY.estimator_type EKF2 fuses: MAV_ESTIMATOR_TYPE_VISION 2, VIO 3 (MOCAP 6 goes to another topic)
_EV_ESTIMATOR_TYPES = (2, 3)
#: ODOMETRY.frame_id PX4's receiver takes as vision: MAV_FRAME_LOCAL_NED 1, MAV_FRAME_LOCAL_FRD 20
_EV_FRAMES = (1, 20)
_ON_GROUND = LANDED["ON_GROUND"]
_NO_THRUST = (0.0, 0.0, 0.0, 0.0)


class _NormalBuffer(np.random.Generator):
    """A Generator on ``rng``'s bit stream whose standard normals are drawn ahead in blocks.

    numpy draws n normals in one call exactly as n single draws, so the k-th normal asked of this
    object is the k-th ``rng`` would have given: every consumer keeps its numbers.  Only
    ``standard_normal`` is buffered (nothing else draws from a SitlMock's ``rng``)."""

    _BLOCK = 4096

    def __init__(self, rng: np.random.Generator):
        super().__init__(rng.bit_generator)
        self._buf: list = []
        self._i = 0

    def standard_normal(self, size=None, dtype=np.float64, out=None):
        """The next ``size`` normals as a list of floats (a float for ``size`` None)."""
        if dtype is not np.float64 or out is not None:
            raise TypeError("_NormalBuffer.standard_normal: only float64 draws without ``out``")
        if size is None:
            return self._take(1)[0]
        return self._take(size if type(size) is int else int(np.prod(size)))

    def _take(self, n: int) -> list:
        i, j = self._i, self._i + n
        if j > len(self._buf):
            self._buf = self._buf[i:] + super().standard_normal(max(self._BLOCK, n)).tolist()
            i, j = 0, n
        self._i = j
        return self._buf[i:j]


class SitlMock:
    """A PX4 SITL stand-in.  See the module docstring for the data flow."""

    def __init__(self, vehicle: str | VehicleModel = "x500v2_paper", scenario: Scenario | str | None = None, *,
                 seed: Optional[int] = None, system_id: int = 1, component_id: int = 1,
                 physics_rate_hz: float = 500.0, stream_rates_hz: Optional[dict] = None,
                 start_pos_ned_m: Sequence[float] = (0.0, 0.0, 0.0), start_yaw_rad: float = 0.0, px4_params=None,
                 signing_key: Optional[bytes] = None, signing_timestamp: int = 0,
                 vision_fusion: Optional[bool] = None):
        if not 250.0 <= physics_rate_hz <= 1000.0:
            raise ValueError(f"physics_rate_hz {physics_rate_hz} is outside 250..1000 Hz (PX4's rate loop range)")
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenarios(scenario)
        self.nominal_model = vehicle if isinstance(vehicle, VehicleModel) else load_vehicle(vehicle)
        self.model = self._mismatched(self.nominal_model)
        self.system_id, self.component_id = int(system_id), int(component_id)
        self.dt_s = 1.0 / physics_rate_hz
        self.rng = np.random.default_rng(self.scenario.seed if seed is None else seed)
        self.px4 = px4_params or self.scenario.px4
        self.commander = Commander(dataclasses.replace(self.scenario.commander, rc_present=self.scenario.rc.present),
                                   px4=self.px4)
        self.chain = ControlChain(self.model, self.px4, self.dt_s, dead_s=self.scenario.vehicle.actuator_dead_s,
                                  lag_s=self.scenario.vehicle.actuator_lag_s)
        self.estimator = Estimator(self.scenario.estimator, self.rng)
        # MAVLink 2 signing optional; a receiver takes a new signed stream only within 1 min of its own timestamp, so
        # a signing mock starts from the wall clock (the caller's: sitl_mock reads no clock itself)
        self.codec = MavCodec(self.system_id, self.component_id, signing_key=signing_key,
                              signing_timestamp=signing_timestamp if signing_key is not None else 0)
        self.streams = StreamScheduler(defaults=self._stream_defaults(stream_rates_hz))
        self.state = initial_state(self.model, tuple(start_pos_ned_m), start_yaw_rad)
        self.home_ned_m = tuple(float(v) for v in start_pos_ned_m)
        self.wind = initial_wind_state(self.scenario.wind, self.rng)
        self.battery = initial_battery(self.scenario.battery)
        self.consumed_mah = 0.0
        self.rc_offboard_on = self.scenario.rc.offboard_switch_on
        self.t_s = 0.0
        self._k = 0
        self.setpoint = None
        self.motor_cmd = (0.0, 0.0, 0.0, 0.0)
        self._pending: list = []  # (name, fields) to send on the next tick
        self._texts: list = []  # (severity, text) waiting for STATUSTEXT_READY_S
        self._text_id = 0
        self._events = list(self.scenario.events)
        self._pose_blocked_until = -math.inf
        self._frozen_until = -math.inf  # clock_stall: PX4 stands still until then (caller's clock)
        self._held_bytes: list = []  # (bytes, datagram) received while it stood still
        self._heartbeat_blocked_until = -math.inf
        self._uplink_blocked_until = -math.inf
        self._downlink_blocked_until = -math.inf
        self._forced_until = -math.inf
        # telemetry faults (scenario events pose_nan, pose_future_stamp, spoof_heartbeat, foreign_autopilot)
        self._pose_nan_until = -math.inf
        self._future_stamp_until = -math.inf
        self._future_stamp_once = False
        self._spoof_pending = False
        self._foreign_until = -math.inf
        self._foreign_codec: Optional[MavCodec] = None
        self._foreign_offset = (0.0, 0.0, 0.0)
        self._push_force_ned_n: Optional[tuple] = None  # a push in progress: (force N NED, ticks left)
        self._push_ticks_left = 0
        self._boot_t0_s = 0.0  # PX4's boot on this clock: every stamp sent is time since boot (autopilot_reboot moves it)
        # vision (ODOMETRY / VISION_POSITION_ESTIMATE from the companion) and PX4's TIMESYNC offset
        self.vision_fusion = self.scenario.estimator.vision_fusion if vision_fusion is None else bool(vision_fusion)
        self._vision_seed = int(self.scenario.seed if seed is None else seed)
        self._vision_counts = dict(received=0, fused=0, fused_yaw=0, rejected_gate=0, ignored_type=0, ignored_frame=0,
                                   ignored_old=0, ignored_disabled=0, resets=0)
        self._vision_last = dict(innovation_m=math.nan, sample_boot_s=math.nan)
        self._ev_cache: tuple = (None, EvParams())
        self._timesync = self._new_timesync()
        self._ts_sent: dict[int, float] = {}  # ts1 of our TIMESYNC requests -> send time (this clock)
        self.vision: Optional[VisionFusion] = None
        self._vision_rng: Optional[np.random.Generator] = None
        if self.vision_fusion:
            self._start_vision(0.0)
        self.estimator.update(0.0, self.state, aid=self._vision_aid())
        self.estimate = self.estimator.sample(0.0, "odometry")
        self.attitude_estimate = self.estimator.sample(0.0, "attitude")
        self.accel_frd = (0.0, 0.0, -9.80665)

    # --- configuration helpers -------------------------------------------------------

    def set_up_for_vision(self) -> None:
        """Fuse relayed vision as a PX4 set up for motion capture does (``--mocap``): vision fusion on, and
        EKF2_EV_CTRL / EKF2_HGT_REF as :func:`lab_vision_params` where the scenario left PX4's defaults."""
        if not self.vision_fusion:
            self.vision_fusion = True
            self._start_vision(self.t_s)
        self.px4 = lab_vision_params(self.px4)
        self.commander.px4 = self.px4

    def _mismatched(self, m: VehicleModel) -> VehicleModel:
        v = self.scenario.vehicle
        if v.mass_scale == 1.0 and v.thrust_scale == 1.0 and v.motor_tau_scale == 1.0 and v.drag_scale == 1.0:
            return m
        return dataclasses.replace(m, mass_kg=m.mass_kg * v.mass_scale,
                                   inertia_kgm2=tuple(i * v.mass_scale for i in m.inertia_kgm2),
                                   rotor_thrust_scale=tuple(s * v.thrust_scale for s in m.rotor_thrust_scale),
                                   motor_tau_up_s=m.motor_tau_up_s * v.motor_tau_scale,
                                   motor_tau_down_s=m.motor_tau_down_s * v.motor_tau_scale,
                                   drag_linear_n_per_mps=tuple(c * v.drag_scale for c in m.drag_linear_n_per_mps),
                                   drag_quadratic_n_per_mps2=tuple(c * v.drag_scale
                                                                   for c in m.drag_quadratic_n_per_mps2))

    def _stream_defaults(self, overrides: Optional[dict]) -> dict:
        rates = dict(DEFAULT_RATES_HZ)
        if not self.scenario.rc.present:
            rates.pop("RC_CHANNELS", None)
        rates.update(overrides or {})
        return rates

    # --- link ------------------------------------------------------------------------

    def receive(self, data: bytes, t_s: float, *, datagram: bool = False) -> None:
        """Bytes from the companion arriving at PX4 time ``t_s`` (any chunking; ``datagram``:
        the chunk holds whole frames, as a UDP datagram does)."""
        if t_s < self._uplink_blocked_until:
            return
        if t_s < self._frozen_until:  # clock_stall: PX4 reads them when it runs again
            self._held_bytes.append((data, datagram))
            return
        for msg in self.codec.feed(data, datagram=datagram):
            self._handle(msg, t_s)

    def advance(self, t_s: float) -> list[tuple[float, bytes]]:
        """Simulate up to ``t_s``; the frames sent meanwhile as (send time, bytes)."""
        out: list[tuple[float, bytes]] = []
        while (self._k + 1) * self.dt_s <= t_s + 1e-12:
            self._k += 1
            self.t_s = self._k * self.dt_s
            self._tick(out)
        return out

    # --- message handling ----------------------------------------------------------------

    def _handle(self, msg, t_s: float) -> None:
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            if not addressed_to(msg.target_system, msg.target_component, self.system_id, self.component_id):
                return
            sp = parse_attitude_target(msg.type_mask, msg.q, msg.body_roll_rate, msg.body_pitch_rate,
                                       msg.body_yaw_rate, msg.thrust)
            self._accept_setpoint(sp, t_s)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if not addressed_to(msg.target_system, msg.target_component, self.system_id, self.component_id):
                return
            sp = parse_position_target(msg.coordinate_frame, msg.type_mask, (msg.x, msg.y, msg.z),
                                       (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz), msg.yaw, msg.yaw_rate)
            self._accept_setpoint(sp, t_s)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg, t_s)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request: answer with PX4 boot time in ns on the 4 ms grid (rec. §10)
                boot_ns = int(round(math.floor((t_s - self._boot_t0_s) / 0.004) * 0.004 * 1e9))
                self._pending.append(("TIMESYNC", dict(tc1=boot_ns, ts1=msg.ts1)))
            else:
                self._timesync_reply(int(msg.tc1), int(msg.ts1), t_s)
        elif kind in ("ODOMETRY", "VISION_POSITION_ESTIMATE"):
            self._vision_message(kind, msg, t_s)
        elif kind == "PARAM_REQUEST_READ":
            if addressed_to(msg.target_system, msg.target_component, self.system_id, self.component_id):
                self._param_read(msg.param_id, msg.param_index)
        elif kind == "PARAM_REQUEST_LIST":
            if addressed_to(msg.target_system, msg.target_component, self.system_id, self.component_id):
                values = self._param_values()
                for i, name in enumerate(values):
                    self._pending.append(self._param_value(name, i, values))
        elif kind == "PARAM_SET":
            if addressed_to(msg.target_system, msg.target_component, self.system_id, self.component_id):
                self._param_set(msg.param_id, msg.param_value)

    def _accept_setpoint(self, sp, t_s: float) -> None:
        if sp is None:
            return  # dropped entirely: not even an offboard signal (rec. §9)
        self.setpoint = sp
        self.commander.on_offboard_signal(t_s)

    def _command(self, msg, t_s: float) -> None:
        if not addressed_to(msg.target_system, msg.target_component, self.system_id, self.component_id):
            return  # rec. §9: silence for another system/component
        params = (msg.param1, msg.param2, msg.param3, msg.param4,
                  getattr(msg, "param5", getattr(msg, "x", 0.0)), getattr(msg, "param6", getattr(msg, "y", 0.0)),
                  getattr(msg, "param7", getattr(msg, "z", 0.0)))
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.commander.on_command(msg.command, params, src, t_s) is not None:
            return
        result = self._stream_command(msg.command, params, t_s)
        self.commander.outbox.append(Ack(msg.command, result, src[0], src[1]))

    def _stream_command(self, command: int, p: tuple, t_s: float) -> int:
        if command == MavCmd.SET_MESSAGE_INTERVAL:
            return self.streams.set_interval(int(p[0]), float(p[1]), t_s)
        if command == MavCmd.GET_MESSAGE_INTERVAL:
            self._pending.append(("MESSAGE_INTERVAL", dict(message_id=int(p[0]),
                                                           interval_us=self.streams.interval_us(int(p[0])))))
            return MavResult.ACCEPTED
        if command in (MavCmd.REQUEST_MESSAGE, MavCmd.REQUEST_AUTOPILOT_CAPABILITIES):
            wanted = _MSG_ID_AUTOPILOT_VERSION if command == MavCmd.REQUEST_AUTOPILOT_CAPABILITIES else int(p[0])
            if wanted == _MSG_ID_AUTOPILOT_VERSION:
                self._pending.append(self._autopilot_version())
                return MavResult.ACCEPTED
            name = {v: k for k, v in MSG_IDS.items()}.get(wanted)
            if name is None:
                return MavResult.FAILED
            self._pending.append(self._build(name))
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED

    def _autopilot_version(self):
        return ("AUTOPILOT_VERSION", dict(capabilities=CAPABILITIES, flight_sw_version=0x01080080,
                                          middleware_sw_version=0, os_sw_version=0, board_version=0,
                                          flight_custom_version=b"00000000", middleware_custom_version=b"00000000",
                                          os_custom_version=b"00000000", vendor_id=0, product_id=0, uid=1))

    # --- parameters (PX4 parameter protocol; ints encoded bytewise, rec. §2) -----------

    def _param_values(self) -> dict:
        return self.px4.to_param_values()

    def _param_value(self, name: str, index: int, values: dict):
        v = values[name]
        if isinstance(v, int) and not isinstance(v, bool):
            ptype, wire = 6, struct.unpack("<f", struct.pack("<i", int(v)))[0]  # MAV_PARAM_TYPE_INT32, bytewise
        else:
            ptype, wire = 9, float(v)  # MAV_PARAM_TYPE_REAL32
        return ("PARAM_VALUE", dict(param_id=name.encode(), param_value=wire, param_type=ptype,
                                    param_count=len(values), param_index=index))

    def _param_read(self, param_id, index: int) -> None:
        name = param_id.decode(errors="replace").rstrip("\x00") if isinstance(param_id, bytes) else str(param_id)
        values = self._param_values()
        names = list(values)
        if index >= 0 and name == "":
            name = names[index] if index < len(names) else ""
        if name in values:
            self._pending.append(self._param_value(name, names.index(name), values))
        else:
            self._pending.append(("PARAM_ERROR", dict(target_system=0, target_component=0, param_id=name.encode(),
                                                      param_index=index, error=1)))

    def _param_set(self, param_id, value: float) -> None:
        name = param_id.decode(errors="replace").rstrip("\x00") if isinstance(param_id, bytes) else str(param_id)
        values = self._param_values()
        if name not in values:
            self._pending.append(("PARAM_ERROR", dict(target_system=0, target_component=0, param_id=name.encode(),
                                                      param_index=-1, error=1)))
            return
        if isinstance(values[name], int) and not isinstance(values[name], bool):
            value = struct.unpack("<i", struct.pack("<f", value))[0]
        try:
            self.px4 = self.px4.with_param(name, value)
        except ValueError:
            pass  # PX4 keeps the old value and echoes it
        self.commander.px4 = self.px4
        values = self._param_values()
        self._pending.append(self._param_value(name, list(values).index(name), values))

    # --- one tick ---------------------------------------------------------------------------

    _normals = None  # the buffered standard normals of ``rng``, from the first tick on (_buffer_rng)

    def _tick(self, out: list) -> None:
        t = self.t_s
        if self._normals is None:
            self._buffer_rng()
        if (self._events and self._events[0].t_s <= t) or t >= self._forced_until:
            self._apply_events(t)
        if t < self._frozen_until:  # clock_stall: nothing runs; the time since boot falls behind by this tick
            self._boot_t0_s = round(self._boot_t0_s / self.dt_s + 1.0) * self.dt_s  # whole ticks, as t_s is
            return
        if self._held_bytes:
            held, self._held_bytes = self._held_bytes, []
            for data, datagram in held:
                self.receive(data, t, datagram=datagram)
        cmdr = self.commander
        state = self.state
        cmdr.update(t, state.on_ground)
        if cmdr.outbox:
            self._commander_events(cmdr.drain())
        chain = self.chain
        self.motor_cmd = chain.step(self._control_request(), state, self.estimate, cmdr.armed,
                                    cmdr.landed_state == _ON_GROUND, t)
        if chain.takeoff_done and cmdr.nav_state == TAKEOFF:
            cmdr.takeoff_complete()
        model = self.model
        self.accel_frd = _specific_force_fast(state, self._wind_velocity(), model)
        self.wind = _wind_step_fast(self.wind, self.dt_s, self.rng)
        push = None
        if self._push_ticks_left > 0:
            push, self._push_ticks_left = self._push_force_ned_n, self._push_ticks_left - 1
        self.state = _physics_step_fast(state, self.motor_cmd, self._wind_velocity(), self.dt_s, model, push)
        self._battery_tick()
        if self.vision is not None:
            self._vision_predict(t)
        est = self.estimator
        est.update(t, self.state, chain.rate_state.gyro.rate,  # ATTITUDE rates: PX4's filtered gyro
                   aid=None if self.vision is None else self._vision_aid())
        self.estimate = est._latest("odometry")  # = est.sample(t, ...): every stamp up to t is published
        self.attitude_estimate = est._latest("attitude")
        self._emit(t, out)

    def _buffer_rng(self) -> None:
        """From now on ``rng``'s standard normals (wind gusts, estimator noise, wind events) come in blocks:
        the same numbers in the same order (:class:`_NormalBuffer`)."""
        buffered = _NormalBuffer(self.rng)
        if self.estimator._rng is self.rng:
            self.estimator._rng = buffered
        self.rng = self._normals = buffered

    def _wind_velocity(self) -> tuple[float, float, float]:
        """``self.wind.velocity_ned_mps``, formed once per wind state."""
        w = self.wind
        if self._wind_memo[0] is not w:
            self._wind_memo = (w, w.velocity_ned_mps)
        return self._wind_memo[1]

    _wind_memo: tuple = (None, None)

    def _commander_events(self, events: list) -> None:
        """The commander's answers and texts, sent on the next tick."""
        for ev in events:
            if isinstance(ev, Ack):
                self._pending.append(("COMMAND_ACK", dict(command=ev.command, result=ev.result, progress=0,
                                                          result_param2=0, target_system=ev.target_system,
                                                          target_component=ev.target_component)))
            elif isinstance(ev, Text):
                self._texts.append((ev.severity, ev.text))

    def _control_request(self):
        """What PX4 flies now: ('rates', RateSetpoint) / ('attitude', ...) / ('position', PositionSetpoint)."""
        cmdr = self.commander
        nav = cmdr.nav_state
        sp = self.setpoint
        if nav == OFFBOARD and sp is not None:
            self.chain.leave_navigator()
            kind = type(sp)
            if kind is RateSetpoint or isinstance(sp, RateSetpoint):
                return ("rates", sp)
            if kind is AttitudeSetpoint or isinstance(sp, AttitudeSetpoint):
                return ("attitude", sp)
            return ("position", sp)
        return self.chain.navigator_request(nav, self.state, self.home_ned_m, self.t_s)

    def _battery_tick(self) -> None:
        thrusts = _rotor_thrusts_fast(self.model, self.state.motor_u) if self.commander.armed else _NO_THRUST
        self.battery = battery_step(self.battery, thrusts, self.dt_s, self.scenario.battery)
        self.consumed_mah += self.battery.current_a * self.dt_s / 3.6

    # --- scenario events --------------------------------------------------------------------

    def _apply_events(self, t: float) -> None:
        while self._events and self._events[0].t_s <= t:
            ev = self._events.pop(0)
            until = t + ev.duration_s
            if ev.kind == "pose_dropout":
                self._pose_blocked_until = until
            elif ev.kind == "heartbeat_stop":
                self._heartbeat_blocked_until = until
            elif ev.kind == "link_outage":
                if ev.direction in ("uplink", "both"):
                    self._uplink_blocked_until = until
                if ev.direction in ("downlink", "both"):
                    self._downlink_blocked_until = until
            elif ev.kind == "rc_offboard_switch":
                self.rc_offboard_on = ev.switch_on
                if not ev.switch_on and self.commander.intention == OFFBOARD:
                    self.commander.switch_rc_mode(POSCTL)
            elif ev.kind == "battery_soc":
                self.battery = dataclasses.replace(self.battery, soc=ev.soc)
            elif ev.kind == "motor_efficiency":
                scale = list(self.model.rotor_thrust_scale)
                scale[ev.motor % 4] *= ev.factor
                self.model = dataclasses.replace(self.model, rotor_thrust_scale=tuple(scale))
            elif ev.kind in ("reject_arm", "reject_mode"):
                code = MavResult[ev.result]
                if ev.kind == "reject_arm":
                    self.commander.force_results(arm=code, mode=self.commander._forced_mode_result)
                else:
                    self.commander.force_results(arm=self.commander._forced_arm_result, mode=code)
                self._forced_until = max(self._forced_until, until) if ev.duration_s > 0 else math.inf
            elif ev.kind == "wind":
                w = self.wind.model
                self.wind = initial_wind_state(WindModel(ev.mean_ned_mps, w.gust_sigma_mps, w.gust_tau_s), self.rng)
            elif ev.kind == "mass_scale":
                m = self.model
                self.model = dataclasses.replace(m, mass_kg=self.nominal_model.mass_kg * ev.scale)
            elif ev.kind == "push":
                self._push(ev)
            elif ev.kind == "force_disarm":  # another system's MAV_CMD_COMPONENT_ARM_DISARM(0, 21196), no ACK to us
                self.commander.on_command(int(MavCmd.COMPONENT_ARM_DISARM), (0.0, 21196.0), (255, 190), t)
                self.commander.outbox = [m for m in self.commander.outbox if not isinstance(m, Ack)]
            elif ev.kind == "clock_stall":
                self._frozen_until = max(self._frozen_until, until)
            elif ev.kind == "autopilot_reboot":
                self._reboot(t)
            elif ev.kind == "pilot_takeoff":  # another system arms it and takes off (AUTO.TAKEOFF, then LOITER)
                self.commander.pilot_takeoff(t)
            elif ev.kind == "pose_nan":
                self._pose_nan_until = until
            elif ev.kind == "pose_future_stamp":
                self._future_stamp_until = until
                self._future_stamp_once = ev.duration_s <= 0.0
            elif ev.kind == "spoof_heartbeat":
                self._spoof_pending = True
            elif ev.kind == "foreign_autopilot":
                self._foreign_until = until
                self._foreign_codec = MavCodec(int(ev.system_id), 1)
                self._foreign_offset = tuple(float(v) for v in ev.offset_ned_m)
            elif ev.kind == "pose_jump":
                c = self.estimator.config
                self.estimator.config = dataclasses.replace(
                    c, pos_bias_m=tuple(b + o for b, o in zip(c.pos_bias_m, ev.offset_ned_m)))
        if t >= self._forced_until:
            self.commander.force_results(None, None)
            self._forced_until = math.inf

    def _reboot(self, t: float) -> None:
        """PX4 restarts (a watchdog, a brown-out): the motors stop at once, the commander comes back disarmed in its
        boot mode, and every stamp sent restarts from 0 (time since boot).  Simplified: the 4.5 s UNINIT of a real
        boot is not replayed (the commander's boot_standby_s is on the absolute clock), nor the stream set-up."""
        self._boot_t0_s = t
        self._timesync = self._new_timesync()  # PX4's timesync and EKF2 restart with it
        self._ts_sent.clear()
        if self.vision is not None:
            self._start_vision(t - self.dt_s)  # the state now is the previous tick's
        self.commander = Commander(dataclasses.replace(self.scenario.commander, rc_present=self.scenario.rc.present),
                                   px4=self.px4)
        self.setpoint = None
        self._texts.append((6, "[boot] PX4 restarted"))

    def _push(self, ev) -> None:
        """A force impulse J on the true body: instantaneous (Δv = J / m) or J / (n dt) over n whole ticks."""
        m = self.model.mass_kg
        j = tuple(float(v) for v in ev.impulse_ns) if any(v != 0.0 for v in ev.impulse_ns) \
            else tuple(float(v) * m for v in ev.dv_mps)
        if ev.duration_s <= 0.0:
            if not self.state.on_ground:  # resting on the floor, the floor takes it
                v = self.state.vel_ned_mps
                self.state = self.state._replace(vel_ned_mps=tuple(a + b / m for a, b in zip(v, j)))
            return
        n = max(1, round(ev.duration_s / self.dt_s))
        self._push_force_ned_n = tuple(b / (n * self.dt_s) for b in j)
        self._push_ticks_left = n

    # --- vision (EKF2 external vision) and TIMESYNC ------------------------------------------

    @staticmethod
    def _new_timesync() -> TimeSync:
        """PX4's timesync: round trips < 10 ms, converged after 500 of them (module constants)."""
        return TimeSync(max_rtt_s=TIMESYNC_MAX_RTT_S, window=TIMESYNC_CONVERGENCE_SAMPLES,
                        min_samples=TIMESYNC_CONVERGENCE_SAMPLES, request_timeout_s=_TIMESYNC_REQUEST_TIMEOUT_S)

    def _timesync_reply(self, tc1_ns: int, ts1_ns: int, t_s: float) -> None:
        """A companion's TIMESYNC reply (tc1 = its clock, ns; ts1 echoed) to one of our recent requests: one
        round trip on PX4 boot time (the wire ts1 need not be; the send time recorded is)."""
        sent = self._ts_sent.pop(ts1_ns, None)
        self._timesync.counters["replies"] += 1
        if sent is None or sent < self._boot_t0_s:
            self._timesync.counters["unmatched"] += 1
            return
        boot = self._boot_t0_s
        self._timesync.add_sample(tc1_ns, int(round((sent - boot) * 1e9)), int(round((t_s - boot) * 1e9)), t_s)

    def _remember_request(self, ts1_ns: int, t_s: float) -> None:
        """Keep our TIMESYNC requests of the last second (insertion order = time order) for matching replies."""
        sent = self._ts_sent
        while sent and next(iter(sent.values())) < t_s - _TIMESYNC_REQUEST_TIMEOUT_S:
            del sent[next(iter(sent))]
        sent[ts1_ns] = t_s

    def _ev_params(self) -> EvParams:
        if self._ev_cache[0] is not self.px4:
            self._ev_cache = (self.px4, EvParams.from_px4(self.px4))
        return self._ev_cache[1]

    def _start_vision(self, t: float) -> None:
        """(Re)start the vision fusion on the true state at ``t`` (EKF2 initialises, then resets to vision)."""
        s = self.state
        self.vision = VisionFusion(t, s.pos_ned_m, s.vel_ned_mps, euler_from_quat(s.quat_wxyz)[2], self.dt_s)
        self._vision_prev_vel = tuple(s.vel_ned_mps)
        if self.scenario.estimator.accel_noise_std_mps2 > 0.0 and self._vision_rng is None:
            # its own stream: the estimator's and the wind's draws stay as without vision
            self._vision_rng = np.random.default_rng([self._vision_seed, 0x45563146])

    def _vision_predict(self, t: float) -> None:
        """The IMU step: the physics' NED acceleration over the tick + accel bias + noise (EstimatorConfig)."""
        c = self.estimator.config
        v = self.state.vel_ned_mps
        a = [(v[i] - self._vision_prev_vel[i]) / self.dt_s + c.accel_bias_mps2[i] for i in range(3)]
        if self._vision_rng is not None and c.accel_noise_std_mps2 > 0.0:
            n = self._vision_rng.standard_normal(3)
            a = [a[i] + c.accel_noise_std_mps2 * float(n[i]) for i in range(3)]
        self._vision_prev_vel = tuple(v)
        self.vision.predict(t, a, euler_from_quat(self.state.quat_wxyz)[2], self._ev_params())

    def _vision_aid(self):
        return None if self.vision is None else self.vision.aid(self._ev_params())

    def _vision_message(self, kind: str, msg, t_s: float) -> None:
        """ODOMETRY (estimator_type VISION/VIO, frame LOCAL_NED/LOCAL_FRD) or VISION_POSITION_ESTIMATE (NED) from the
        companion, stamped as PX4 does: arrival time until TIMESYNC converged, then time_usec mapped (never later
        than the arrival), minus EKF2_EV_DELAY.  LOCAL_FRD is taken as NED-aligned."""
        n = self._vision_counts
        n["received"] += 1
        if kind == "ODOMETRY":
            if msg.estimator_type not in _EV_ESTIMATOR_TYPES:
                n["ignored_type"] += 1
                return
            if msg.frame_id not in _EV_FRAMES:
                n["ignored_frame"] += 1
                return
            cov = list(msg.pose_covariance)
            q = list(msg.q)
            yaw = euler_from_quat(q)[2] if all(math.isfinite(v) for v in q) and any(v != 0.0 for v in q) else math.nan
            stamp_us = msg.time_usec
        else:
            cov = list(getattr(msg, "covariance", None) or [math.nan] * 21)
            yaw = float(msg.yaw)
            stamp_us = msg.usec
        if self.vision is None:
            n["ignored_disabled"] += 1
            return
        var = (cov[0], cov[6], cov[11]) if math.isfinite(cov[0]) else (math.nan,) * 3
        reset_counter = getattr(msg, "reset_counter", None)
        p = self._ev_params()
        t_sample = self._vision_time(stamp_us, t_s)
        self._vision_last["sample_boot_s"] = t_sample - self._boot_t0_s
        sample = VisionSample(t_sample - p.delay_s, (float(msg.x), float(msg.y), float(msg.z)), var, yaw,
                              None if reset_counter is None else int(reset_counter))
        out = self.vision.fuse(sample, p)
        n["fused"] += out.fused
        n["fused_yaw"] += out.fused_yaw
        n["rejected_gate"] += out.rejected_gate
        n["ignored_old"] += out.ignored_old
        n["resets"] += out.reset
        if not math.isnan(out.innovation_m):
            self._vision_last["innovation_m"] = out.innovation_m

    def _vision_time(self, stamp_us: int, t_s: float) -> float:
        """A vision sample's time on this clock: time_usec mapped through TIMESYNC once converged (clamped to the
        arrival), else the arrival time (PX4_MAVLINK.md "Motion capture into PX4")."""
        if self._timesync.converged:
            return min(self._timesync.local_from_remote(stamp_us * 1e-6) + self._boot_t0_s, t_s)
        return t_s

    @property
    def vision_stats(self) -> dict:
        """The vision input, for tests and tools.  Counters: received, fused (position), fused_yaw, rejected_gate,
        ignored_type (not VISION/VIO), ignored_frame, ignored_old (before the kept history or out of order),
        ignored_disabled (fusion off), resets.  last_innovation_m; time_source 'arrival' / 'timesync';
        last_sample_boot_s (the last sample's PX4 boot time, before EKF2_EV_DELAY); position_unaided (no accepted
        vision for EKF2_NOAID_TOUT); enabled; aided_axes_ned (EKF2_EV_CTRL / EKF2_HGT_REF: which position axes vision
        may aid; all False on PX4 main's defaults); timesync_samples, timesync_offset_s (companion - PX4 boot, s),
        timesync_rejected_rtt."""
        ts = self._timesync
        unaided = self.vision is not None and self.vision.unaided(self.t_s, self._ev_params())
        return dict(self._vision_counts, last_innovation_m=self._vision_last["innovation_m"],
                    time_source="timesync" if ts.converged else "arrival",
                    last_sample_boot_s=self._vision_last["sample_boot_s"], position_unaided=unaided,
                    enabled=self.vision is not None, aided_axes_ned=self._ev_params().axes(),
                    timesync_samples=ts.n_samples, timesync_offset_s=ts.offset_s,
                    timesync_rejected_rtt=ts.counters["rejected_rtt"])

    # --- telemetry -------------------------------------------------------------------------

    def _emit(self, t: float, out: list) -> None:
        if t >= self._downlink_blocked_until:
            if self._pending:
                pending, self._pending = self._pending, []
                for name, fields in pending:
                    out.append((t, self.codec.pack(name, **fields)))
            if t >= STATUSTEXT_READY_S and self._texts:
                for sev, text in self._texts:
                    for name, fields in tm.statustext_chunks(sev, text, self._text_id):
                        out.append((t, self.codec.pack(name, **fields)))
                    self._text_id = (self._text_id + 1) & 0xFFFF
                self._texts = []
            if self._spoof_pending:  # spoof_heartbeat: one HEARTBEAT with PX4's own ids, not PX4's state
                self._spoof_pending = False
                name, fields = tm.heartbeat(*_LOITER_ARMED)
                out.append((t, self.codec.pack(name, **fields)))
        for name in self.streams.due(t):
            if name == "HEARTBEAT" and t < self._heartbeat_blocked_until:
                continue
            if name in ("ODOMETRY", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT") and t < self._pose_blocked_until:
                continue
            if name == "POSITION_TARGET_LOCAL_NED" and not self.chain.position_active:
                continue  # rec. §1: absent in OFFBOARD rate mode
            if t < self._downlink_blocked_until:
                continue
            msg_name, fields = self._build(name)
            if self._boot_t0_s:
                fields = _since_boot(fields, self._boot_t0_s)
            if name == "ODOMETRY":
                fields = self._odometry_faults(t, fields)
            out.append((t, self.codec.pack(msg_name, **fields)))
            if name in ("HEARTBEAT", "ODOMETRY") and t < self._foreign_until:
                out.append((t, self._foreign_frame(name)))

    def _odometry_faults(self, t: float, fields: dict) -> dict:
        """ODOMETRY as sent under ``pose_nan`` (x, y, z NaN) / ``pose_future_stamp`` (time_usec far ahead)."""
        if t < self._pose_nan_until:
            fields = dict(fields, x=math.nan, y=math.nan, z=math.nan)
        if t < self._future_stamp_until or self._future_stamp_once:
            fields = dict(fields, time_usec=FUTURE_STAMP_US)
            self._future_stamp_once = False
        return fields

    def _foreign_frame(self, name: str) -> bytes:
        """``foreign_autopilot``: the other system's HEARTBEAT (armed AUTO.LOITER) or ODOMETRY (our reported pose
        shifted by the event's offset), packed with its own system id."""
        if name == "HEARTBEAT":
            msg_name, fields = tm.heartbeat(*_LOITER_ARMED)
            return self._foreign_codec.pack(msg_name, **fields)
        e = self.estimate
        shifted = e._replace(pos_ned_m=tuple(p + o for p, o in zip(e.pos_ned_m, self._foreign_offset)))
        msg_name, fields = tm.odometry(shifted)
        return self._foreign_codec.pack(msg_name, **fields)

    def _build(self, name: str):
        e = self.estimate
        c = self.commander
        t = self.t_s
        if name == "HEARTBEAT":
            return tm.heartbeat(c.base_mode, c.custom_mode, c.system_status(t))
        if name == "ATTITUDE":
            return tm.attitude(self.attitude_estimate)
        if name == "ATTITUDE_QUATERNION":
            return tm.attitude_quaternion(self.attitude_estimate)
        if name == "LOCAL_POSITION_NED":
            return tm.local_position_ned(e)
        if name == "ODOMETRY":
            return tm.odometry(e)
        if name == "HIGHRES_IMU":
            return tm.highres_imu(self.attitude_estimate, self.accel_frd)
        if name == "EXTENDED_SYS_STATE":
            return tm.extended_sys_state(c.landed_state)
        if name == "SYS_STATUS":
            return tm.sys_status(self.battery.voltage_v, self.battery.current_a, self._remaining_pct())
        if name == "BATTERY_STATUS":
            return tm.battery_status(self.scenario.battery.cells, self.battery.voltage_v, self.battery.current_a,
                                     self.consumed_mah, self._remaining_pct())
        if name == "RC_CHANNELS":
            ch = [1500, 1500, 1000, 1500, 2000 if self.rc_offboard_on else 1000, 1500, 1500, 1500]
            return tm.rc_channels(t, ch)
        if name == "TIMESYNC":
            msg = tm.timesync_request(t)
            self._remember_request(msg[1]["ts1"], t)
            return msg
        if name == "SYSTEM_TIME":
            return tm.system_time(t)
        if name == "GLOBAL_POSITION_INT":
            return tm.global_position_int(e)
        if name == "ALTITUDE":
            return tm.altitude(e)
        if name == "VFR_HUD":
            return tm.vfr_hud(e, sum(self.motor_cmd) / 4.0)
        if name == "HOME_POSITION":
            return tm.home_position()
        if name == "ATTITUDE_TARGET":
            q, rates, thrust, mask = self.chain.attitude_target()
            return tm.attitude_target(t, q, rates, thrust, mask)
        if name == "POSITION_TARGET_LOCAL_NED":
            return tm.position_target_local_ned(t, *self.chain.position_target())
        raise KeyError(name)

    def _remaining_pct(self) -> int:
        return int(round(100.0 * self.battery.soc))

    # --- introspection for tests and tools ----------------------------------------------------

    @property
    def mode(self) -> tuple[int, int]:
        return self.commander.nav_state

    @property
    def armed(self) -> bool:
        return self.commander.armed


def lab_vision_params(px4):
    """PX4 as PX4's motion-capture guide sets it up: EKF2_EV_CTRL 15 (horizontal and vertical position, velocity,
    yaw) and EKF2_HGT_REF 3 (vision), where the scenario left PX4's defaults (0 and 1: no vision fused)."""
    if px4.ekf2_ev_ctrl == 0 and px4.ekf2_hgt_ref == 1:
        return dataclasses.replace(px4, ekf2_ev_ctrl=15, ekf2_hgt_ref=3)
    return px4


def _since_boot(fields: dict, boot_t0_s: float) -> dict:
    """``fields`` with its boot-time stamps (``time_boot_ms``, ``time_usec``) counted from ``boot_t0_s``."""
    out = dict(fields)
    if "time_boot_ms" in out:
        out["time_boot_ms"] = max(0, int(out["time_boot_ms"] - round(boot_t0_s * 1e3)))
    if "time_usec" in out:
        out["time_usec"] = max(0, int(out["time_usec"] - round(boot_t0_s * 1e6)))
    return out
