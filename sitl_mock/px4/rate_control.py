"""PX4's multicopter rate loop: gyro filtering, the K-form rate PID, and the loop with allocation.

Gyro filtering (PX4 ``sensors/vehicle_angular_velocity``, published as
``vehicle_angular_velocity``: ``xyz`` and ``xyz_derivative``), per axis at the
loop's sample rate ``fs``:

* ``rate = LPF2(gyro)``: 2nd-order Butterworth, cutoff IMU_GYRO_CUTOFF (40 Hz),
  bilinear transform with pre-warping; pass-through when the cutoff is 0 or
  >= fs/2 (as PX4's LowPassFilter2p).  This is also what PX4 reports as
  ATTITUDE.rollspeed/pitchspeed/yawspeed.
* ``accel = LPF1((rate_k - rate_{k-1}) fs)``: the derivative of the FILTERED rate
  (PX4 differentiates after the IMU_GYRO_CUTOFF lowpass), then a first-order
  lowpass ``y += a (x - y)``, ``a = dt / (dt + 1/(2 pi f_c))``, f_c =
  IMU_DGYRO_CUTOFF (20 Hz); pass-through when f_c is 0 or >= fs/2.

Rate PID (PX4 ``mc_rate_control`` + ``lib/rate_control``), per axis, K-form
``out = K (P e + I int e dt + D d(e)/dt)`` implemented as PX4 does:

* gains ``Kp = K P``, ``Ki = K I``, ``Kd = K D`` (MC_*RATE_K/P/I/D), feed-forward FF;
* ``torque = Kp e + integral - Kd accel + FF rate_sp``, ``e = rate_sp - rate``: the
  derivative acts on the measurement (``-d(rate)/dt``), not on the error, so a
  setpoint step gives no derivative kick;
* after the output, the integral advances (forward Euler, the OLD integral is in
  this step's output): ``int += f(e) Ki e dt`` with PX4's I-factor
  ``f(e) = max(0, 1 - (e / 400 deg/s)^2)``, clamped to +-MC_xR_INT_LIM; while the
  allocator reports positive (negative) saturation on an axis, a positive
  (negative) error does not integrate (``e -> min(e, 0)`` / ``max(e, 0)``);
* the integral is frozen while landed (or maybe-landed) and held at 0 while
  disarmed; a non-finite torque is output as 0 (PX4 mc_rate_control);
* the yaw torque then passes a first-order lowpass at MC_YAW_TQ_CUTOFF (2 Hz).

The torque is normalized (1 = the allocator's full normalized authority on the
axis) and, as in PX4, not clipped here: the allocator desaturates and reports
what it could not produce.  The saturation flags the PID uses are those of the
PREVIOUS allocation (PX4's rate controller reads control_allocator_status,
published after the last allocation).

Everything is scalar (``math``), fixed sample time per controller instance.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from sitl_mock.px4.allocation import AllocationResult, Allocator
from sitl_mock.px4.params import Px4Params

__all__ = [
    "GyroFilterState",
    "GyroFilter",
    "RateControlState",
    "RateController",
    "RateLoopState",
    "RateLoop",
    "butterworth2_coefficients",
    "alpha_lowpass_coefficient",
]

_F3 = tuple[float, float, float]
_B3 = tuple[bool, bool, bool]
_NO_SAT: _B3 = (False, False, False)

#: PX4 lib/rate_control: the I gain fades with the rate error, to 0 at 400 deg/s
I_FACTOR_RATE_RADPS = math.radians(400.0)


def _sample_time(dt_s: float) -> float:
    """The loop's fixed sample time; ValueError outside (0, 0.02] s (PX4 caps dt at 20 ms)."""
    dt = float(dt_s)
    if not (0.0 < dt <= 0.02):
        raise ValueError(f"dt_s must be in (0, 0.02] s (rate loop 50 Hz or faster), got {dt_s!r}")
    return dt


def butterworth2_coefficients(sample_hz: float, cutoff_hz: float) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of a 2nd-order Butterworth lowpass, bilinear transform with pre-warping.

    ``y_k = b0 x_k + b1 x_{k-1} + b2 x_{k-2} - a1 y_{k-1} - a2 y_{k-2}``;
    ``w = tan(pi fc / fs)``, ``c = 1 + sqrt2 w + w^2``: ``b0 = w^2/c``, ``b1 = 2 b0``,
    ``b2 = b0``, ``a1 = 2 (w^2 - 1)/c``, ``a2 = (1 - sqrt2 w + w^2)/c``.  Pass-through
    (1, 0, 0, 0, 0) when ``cutoff_hz <= 0`` or ``>= sample_hz / 2`` (PX4 LowPassFilter2p).
    """
    if not (cutoff_hz > 0.0 and cutoff_hz < 0.5 * sample_hz):
        return (1.0, 0.0, 0.0, 0.0, 0.0)
    w = math.tan(math.pi * cutoff_hz / sample_hz)
    w2 = w * w
    c = 1.0 + math.sqrt(2.0) * w + w2
    b0 = w2 / c
    return (b0, 2.0 * b0, b0, 2.0 * (w2 - 1.0) / c, (1.0 - math.sqrt(2.0) * w + w2) / c)


def alpha_lowpass_coefficient(sample_hz: float, cutoff_hz: float) -> float:
    """``a = dt / (dt + 1/(2 pi fc))`` of ``y += a (x - y)``; 1 (pass-through) when fc <= 0 or >= fs/2."""
    if not (cutoff_hz > 0.0 and cutoff_hz < 0.5 * sample_hz):
        return 1.0
    dt = 1.0 / sample_hz
    return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))


class GyroFilterState(NamedTuple):
    """``rate``: filtered gyro (PX4 vehicle_angular_velocity.xyz); ``accel``: D-term input
    (xyz_derivative); ``w1``, ``w2``: the biquad's delay elements (direct form II) per axis."""

    rate: _F3
    accel: _F3
    w1: _F3
    w2: _F3


class GyroFilter:
    """IMU_GYRO_CUTOFF Butterworth + derivative + IMU_DGYRO_CUTOFF lowpass at a fixed ``dt_s``."""

    __slots__ = ("dt_s", "_fs", "_b0", "_b1", "_b2", "_a1", "_a2", "_alpha")

    def __init__(self, params: Px4Params, dt_s: float):
        dt = _sample_time(dt_s)
        fs = 1.0 / dt
        self.dt_s = dt
        self._fs = fs
        self._b0, self._b1, self._b2, self._a1, self._a2 = butterworth2_coefficients(fs, params.imu_gyro_cutoff)
        self._alpha = alpha_lowpass_coefficient(fs, params.imu_dgyro_cutoff)

    def initial_state(self, rate_frd_radps: Sequence[float] = (0.0, 0.0, 0.0)) -> GyroFilterState:
        """Filters settled on a constant ``rate`` (PX4 resets its filters to the current sample)."""
        r = tuple(float(x) for x in rate_frd_radps)
        # steady state of direct form II: w = x / (1 + a1 + a2), y = (b0 + b1 + b2) w = x (unit DC gain)
        den = 1.0 + self._a1 + self._a2
        w = tuple(x / den for x in r)
        return GyroFilterState(r, (0.0, 0.0, 0.0), w, w)  # type: ignore[arg-type]

    def update(self, state: GyroFilterState, gyro_frd_radps: Sequence[float]) -> GyroFilterState:
        """One sample: new filtered rate and filtered derivative."""
        b0, b1, b2, a1, a2, al = self._b0, self._b1, self._b2, self._a1, self._a2, self._alpha
        fs = self._fs
        g0, g1, g2 = gyro_frd_radps
        (r0, r1, r2), (c0, c1, c2) = state.rate, state.accel
        (p0, p1, p2), (q0, q1, q2) = state.w1, state.w2
        w0 = g0 - a1 * p0 - a2 * q0
        w1 = g1 - a1 * p1 - a2 * q1
        w2 = g2 - a1 * p2 - a2 * q2
        y0 = b0 * w0 + b1 * p0 + b2 * q0
        y1 = b0 * w1 + b1 * p1 + b2 * q1
        y2 = b0 * w2 + b1 * p2 + b2 * q2
        c0 += al * ((y0 - r0) * fs - c0)
        c1 += al * ((y1 - r1) * fs - c1)
        c2 += al * ((y2 - r2) * fs - c2)
        return GyroFilterState((y0, y1, y2), (c0, c1, c2), (w0, w1, w2), (p0, p1, p2))


class RateControlState(NamedTuple):
    """The PID's memory: the integral (normalized torque) and the yaw-torque lowpass output."""

    integral: _F3
    yaw_torque_lpf: float


class RateController:
    """PX4's rate PID at a fixed sample time ``dt_s`` (see the module docstring)."""

    __slots__ = ("dt_s", "kp", "ki", "kd", "kff", "int_lim", "_yaw_alpha")

    def __init__(self, params: Px4Params, dt_s: float):
        dt = _sample_time(dt_s)
        p = params
        k = (p.mc_rollrate_k, p.mc_pitchrate_k, p.mc_yawrate_k)
        self.dt_s = dt
        self.kp: _F3 = (k[0] * p.mc_rollrate_p, k[1] * p.mc_pitchrate_p, k[2] * p.mc_yawrate_p)
        self.ki: _F3 = (k[0] * p.mc_rollrate_i, k[1] * p.mc_pitchrate_i, k[2] * p.mc_yawrate_i)
        self.kd: _F3 = (k[0] * p.mc_rollrate_d, k[1] * p.mc_pitchrate_d, k[2] * p.mc_yawrate_d)
        self.kff: _F3 = (p.mc_rollrate_ff, p.mc_pitchrate_ff, p.mc_yawrate_ff)
        self.int_lim: _F3 = (p.mc_rr_int_lim, p.mc_pr_int_lim, p.mc_yr_int_lim)
        self._yaw_alpha = alpha_lowpass_coefficient(1.0 / dt, p.mc_yaw_tq_cutoff)

    def initial_state(self) -> RateControlState:
        return RateControlState((0.0, 0.0, 0.0), 0.0)

    def update(
        self,
        state: RateControlState,
        rate_frd_radps: Sequence[float],
        rate_accel_frd_radps2: Sequence[float],
        rate_sp_frd_radps: Sequence[float],
        saturation_positive: Sequence[bool] = _NO_SAT,
        saturation_negative: Sequence[bool] = _NO_SAT,
        *,
        landed: bool = False,
        armed: bool = True,
    ) -> tuple[RateControlState, _F3]:
        """(new state, normalized torque setpoint FRD).  ``rate`` and ``accel`` are the
        filtered gyro and its filtered derivative (:class:`GyroFilter`)."""
        return self._update(state, rate_frd_radps, rate_accel_frd_radps2, rate_sp_frd_radps, saturation_positive,
                            saturation_negative, landed, armed)

    def _update(self, state, rate_frd_radps, rate_accel_frd_radps2, rate_sp_frd_radps, saturation_positive,
                saturation_negative, landed, armed) -> tuple[RateControlState, _F3]:
        """:meth:`update` with positional arguments (the rate loop's call)."""
        integral = state.integral if armed else _ZERO3
        kp, kd, kff = self.kp, self.kd, self.kff
        r0, r1, r2 = rate_frd_radps
        d0, d1, d2 = rate_accel_frd_radps2
        s0, s1, s2 = rate_sp_frd_radps
        i0, i1, i2 = integral
        e0, e1, e2 = s0 - r0, s1 - r1, s2 - r2
        t0 = kp[0] * e0 + i0 - kd[0] * d0 + kff[0] * s0
        t1 = kp[1] * e1 + i1 - kd[1] * d1 + kff[1] * s1
        t2 = kp[2] * e2 + i2 - kd[2] * d2 + kff[2] * s2
        # PX4 publishes 0 for a non-finite torque
        t0, t1, t2 = (t0 if t0 - t0 == 0.0 else 0.0), (t1 if t1 - t1 == 0.0 else 0.0), (t2 if t2 - t2 == 0.0 else 0.0)
        if landed or not armed:
            new_int = (i0, i1, i2)
        else:
            ki, lim, dt = self.ki, self.int_lim, self.dt_s
            new_int = (_integrate(i0, e0, saturation_positive[0], saturation_negative[0], ki[0], dt, lim[0]),
                       _integrate(i1, e1, saturation_positive[1], saturation_negative[1], ki[1], dt, lim[1]),
                       _integrate(i2, e2, saturation_positive[2], saturation_negative[2], ki[2], dt, lim[2]))
        yaw = state.yaw_torque_lpf + self._yaw_alpha * (t2 - state.yaw_torque_lpf)
        return RateControlState(new_int, yaw), (t0, t1, yaw)


_ZERO3: _F3 = (0.0, 0.0, 0.0)


def _integrate(i: float, e: float, sat_pos: bool, sat_neg: bool, ki: float, dt: float, lim: float) -> float:
    """One axis of the integral: ``i + f(e) Ki e dt`` clamped to +-lim, the error cut by the saturation flags;
    a NaN result keeps ``i`` (PX4)."""
    if sat_pos and e > 0.0:
        e = 0.0
    if sat_neg and e < 0.0:
        e = 0.0
    f = e / I_FACTOR_RATE_RADPS
    f = 1.0 - f * f
    if f < 0.0:
        f = 0.0
    v = i + f * ki * e * dt
    if v == v:  # finite (NaN-safe, as PX4)
        return lim if v > lim else (-lim if v < -lim else v)
    return i


class RateLoopState(NamedTuple):
    """Gyro filters, PID memory and the last allocation (whose saturation feeds the next PID step)."""

    gyro: GyroFilterState
    pid: RateControlState
    allocation: AllocationResult


class RateLoop:
    """One PX4 inner-loop tick: gyro filter -> rate PID -> control allocation.

    ``step`` takes the raw gyro (FRD, rad/s), the body-rate setpoint and the
    collective thrust setpoint (normalized 0..1 of max thrust, PX4's
    ``thrust_body z = -thrust``) and returns the motor commands 0..1 (PX4 rotor
    order).  Disarmed: the integral is reset and the motors get 0.
    """

    __slots__ = ("gyro_filter", "controller", "allocator")

    def __init__(self, params: Px4Params, allocator: Allocator, dt_s: float):
        self.gyro_filter = GyroFilter(params, dt_s)
        self.controller = RateController(params, dt_s)
        self.allocator = allocator

    @property
    def dt_s(self) -> float:
        return self.controller.dt_s

    def initial_state(self, rate_frd_radps: Sequence[float] = (0.0, 0.0, 0.0)) -> RateLoopState:
        return RateLoopState(
            self.gyro_filter.initial_state(rate_frd_radps), self.controller.initial_state(), self.allocator.idle()
        )

    def step(
        self,
        state: RateLoopState,
        gyro_frd_radps: Sequence[float],
        rate_sp_frd_radps: Sequence[float],
        thrust: float,
        *,
        armed: bool = True,
        landed: bool = False,
    ) -> tuple[RateLoopState, tuple[float, float, float, float]]:
        """(new state, motor commands 0..1)."""
        g = self.gyro_filter.update(state.gyro, gyro_frd_radps)
        a = state.allocation
        pid, torque = self.controller._update(state.pid, g.rate, g.accel, rate_sp_frd_radps, a.saturation_positive,
                                              a.saturation_negative, landed, armed)  # fmt: skip
        if not armed:
            alloc = self.allocator.idle()
        else:
            alloc = self.allocator._allocate(float(torque[0]), float(torque[1]), float(torque[2]), float(thrust))
        return RateLoopState(g, pid, alloc), alloc.motor_cmd
