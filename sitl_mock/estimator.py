"""Estimator stand-in: physics truth with Gaussian noise, constant bias and delay, on PX4's publication grids.

What the recording shows (tests/data/px4_reference/README.md §1-2, PX4_MAVLINK.md
"Timing"): PX4 SIH's estimator outputs (ODOMETRY, LOCAL_POSITION_NED) carry stamps
on an 8 ms grid, attitude messages (ATTITUDE, ATTITUDE_QUATERNION) on SIH's 4 ms
grid.  So each stream here publishes at integer multiples of its period
(``odometry_period_s`` 0.008 s, ``attitude_period_s`` 0.004 s; stamps in whole
microseconds as PX4's), and :meth:`Estimator.sample` returns the latest
publication with ``timestamp_s <= t``.

A publication stamped ``s`` describes the truth at ``s - delay_s`` (the latest
state recorded at or before that time: zero-order hold at the caller's update
rate), plus:

* position / velocity: ``+ bias + N(0, std^2)`` per NED axis;
* attitude: the Z-Y-X Euler angles offset by ``att_bias_rad`` (roll, pitch, yaw),
  then a body-frame rotation by ``N(0, std^2)`` per body axis
  (``q_est = q_biased * exp(delta/2)``);
* body rates: ``+ bias + N(0, std^2)`` per FRD axis;
* position / velocity drift (``drift_vel_std_mps``, off by default): what EKF2 on a GNSS-aided PX4
  (SITL's SIH with its simulated GPS) reports is not the truth plus white noise but a slowly
  wandering error.  Measured on real PX4 SITL (``vehicle_local_position`` minus SIH's
  ``vehicle_local_position_groundtruth`` in PX4's own .ulg, 25 s of tracking): position error
  2.3-2.4 cm (x, y) and 1.4 cm (z) 1-sigma with correlation times of 2-4 s, velocity error
  1.8-2.3 cm/s (x, y) and 0.7 cm/s (z) with 1-2 s.  Modelled per NED axis as a velocity error
  ``e_v``, a first-order Gauss-Markov process (stationary std ``drift_vel_std_mps``, time constant
  ``drift_vel_tau_s``), and a position error ``e_p`` that is its leaky integral,
  ``e_p' = e_v - e_p / drift_pos_tau_s``: then ``std(e_p) = std(e_v) / sqrt(b (a + b))`` with
  ``a = 1 / drift_vel_tau_s``, ``b = 1 / drift_pos_tau_s`` (the stationary variance of two first-order
  filters in cascade), the velocity the estimator reports is consistent with its position, and
  both wander on the measured time scales.  Advanced once per ODOMETRY grid step (exact for
  ``e_v``, zero-order hold of ``e_v`` into ``e_p``) from a Generator of its own (``drift_seed``),
  so switching it on leaves every other draw of the mock unchanged.

Noise comes from the numpy Generator passed in, drawn when a sample is
published (in time order, one block of 12 standard normals per publication,
none when every std is 0), so the sequence depends only on the seed and the
update times, not on how often :meth:`Estimator.sample` is called.

Vision (``vision_fusion``, off by default): :mod:`sitl_mock.vision_fusion` passes an
:class:`Aid` with each :meth:`Estimator.update`; a publication then takes position and
velocity from it on the axes EKF2_EV_CTRL / EKF2_HGT_REF let vision aid (bias and noise
added as above, the same draws) and adds its yaw offset (EKF2_EV_CTRL bit 3) to the
attitude.  Without an aid every output is exactly as described above.

Body rates: PX4 reports ATTITUDE.rollspeed etc. (and ODOMETRY's rates) from
``vehicle_angular_velocity``, the IMU_GYRO_CUTOFF-filtered gyro, not from the
estimator.  Pass that signal to :meth:`Estimator.update` as ``rates_frd_radps``
(sitl_mock.px4.rate_control.GyroFilterState.rate): a publication stamped ``s``
then reports the value recorded at ``s`` (not delayed: it is not an estimator
output) plus rate bias and noise.  Without it the rates are the truth at
``s - delay_s`` plus bias and noise.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple, Optional, Sequence

import numpy as np

from nrd.core.config import bounded, check_ranges
from nrd.core.frames import euler_from_quat, quat_from_euler, quat_multiply_tuple

from sitl_mock.physics import PhysicsState

__all__ = ["EstimatorConfig", "Estimate", "Estimator", "Aid", "STREAMS", "KEEP_PUBLICATIONS"]

_F3 = tuple[float, float, float]
_Z3 = (0.0, 0.0, 0.0)

#: stream names accepted by :meth:`Estimator.sample`
STREAMS = ("odometry", "attitude")
#: publications kept per stream for :meth:`Estimator.sample` (0.256 s of ODOMETRY)
KEEP_PUBLICATIONS = 32


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise (1-sigma), bias and delay of the reported state; publication periods (YAML ``estimator``)."""

    pos_noise_std_m: _F3 = bounded(_Z3, 0.0, 10.0, unit="m", doc="position noise, NED")
    vel_noise_std_mps: _F3 = bounded(_Z3, 0.0, 10.0, unit="m/s", doc="velocity noise, NED")
    att_noise_std_rad: _F3 = bounded(_Z3, 0.0, 1.0, unit="rad", doc="attitude noise, rotation about body x, y, z")
    rate_noise_std_radps: _F3 = bounded(_Z3, 0.0, 10.0, unit="rad/s", doc="body-rate noise, FRD")
    pos_bias_m: _F3 = bounded(_Z3, -100.0, 100.0, unit="m", doc="position bias, NED")
    vel_bias_mps: _F3 = bounded(_Z3, -10.0, 10.0, unit="m/s", doc="velocity bias, NED")
    att_bias_rad: _F3 = bounded(_Z3, -0.5, 0.5, unit="rad", doc="roll, pitch, yaw offsets")
    rate_bias_radps: _F3 = bounded(_Z3, -1.0, 1.0, unit="rad/s", doc="body-rate bias, FRD")
    delay_s: float = bounded(0.0, 0.0, 0.5, unit="s", doc="age of the state a publication describes")
    odometry_period_s: float = bounded(0.008, 0.001, 0.1, unit="s", doc="estimator grid (rec.: 8 ms)")
    attitude_period_s: float = bounded(0.004, 0.001, 0.1, unit="s", doc="attitude grid (rec.: SIH 4 ms)")
    vision_fusion: bool = False  #: fuse the companion's vision (ODOMETRY / VISION_POSITION_ESTIMATE) as EKF2 does
    accel_bias_mps2: _F3 = bounded(_Z3, -5.0, 5.0, unit="m/s^2", doc="accelerometer bias of the vision fusion's IMU, NED")
    accel_noise_std_mps2: float = bounded(0.0, 0.0, 10.0, unit="m/s^2",
                                          doc="accelerometer noise (1-sigma) of the vision fusion's IMU, per NED axis")
    drift_vel_std_mps: _F3 = bounded(_Z3, 0.0, 1.0, unit="m/s",
                                     doc="stationary 1-sigma of the wandering velocity error, NED (0 = off)")
    drift_vel_tau_s: float = bounded(1.5, 0.05, 100.0, unit="s", doc="correlation time of the velocity error")
    drift_pos_tau_s: float = bounded(2.0, 0.05, 100.0, unit="s", doc="leak time of the position error")
    drift_seed: int = bounded(0, 0, 2**31 - 1, doc="seed of the drift's own Generator")

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def noisy(self) -> bool:
        """True if any noise standard deviation is non-zero."""
        return any(any(v != 0.0 for v in t) for t in
                   (self.pos_noise_std_m, self.vel_noise_std_mps, self.att_noise_std_rad, self.rate_noise_std_radps))  # fmt: skip

    @property
    def drifting(self) -> bool:
        """True if the wandering position / velocity error is on."""
        return any(v != 0.0 for v in self.drift_vel_std_mps)

    def drift_pos_std_m(self) -> _F3:
        """Stationary 1-sigma of the position error the drift gives, per axis (module docstring)."""
        a, b = 1.0 / self.drift_vel_tau_s, 1.0 / self.drift_pos_tau_s
        k = 1.0 / math.sqrt(b * (a + b))
        return tuple(v * k for v in self.drift_vel_std_mps)  # type: ignore[return-value]


class Drift:
    """The wandering estimator error of :class:`EstimatorConfig` (module docstring): ``step(dt)`` -> (e_p, e_v)."""

    def __init__(self, config: EstimatorConfig) -> None:
        self.std = tuple(map(float, config.drift_vel_std_mps))
        self.tau_v, self.tau_p = float(config.drift_vel_tau_s), float(config.drift_pos_tau_s)
        self._rng = np.random.default_rng(int(config.drift_seed))
        self.e_v = [s * float(n) for s, n in zip(self.std, self._rng.standard_normal(3))]  # stationary start
        p_std = config.drift_pos_std_m()
        self.e_p = [s * float(n) for s, n in zip(p_std, self._rng.standard_normal(3))]
        self._dt = None

    def step(self, dt_s: float) -> tuple[list, list]:
        if dt_s != self._dt:
            self._dt = dt_s
            self._phi_v = math.exp(-dt_s / self.tau_v)
            self._phi_p = math.exp(-dt_s / self.tau_p)
            self._q_v = math.sqrt(1.0 - self._phi_v * self._phi_v)
            self._g_p = self.tau_p * (1.0 - self._phi_p)  # ZOH of e_v into the leaky integral
        n = self._rng.standard_normal(3)
        for i in range(3):
            self.e_p[i] = self._phi_p * self.e_p[i] + self._g_p * self.e_v[i]
            self.e_v[i] = self._phi_v * self.e_v[i] + self.std[i] * self._q_v * float(n[i])
        return self.e_p, self.e_v


class Aid(NamedTuple):
    """What :mod:`sitl_mock.vision_fusion` contributes to one estimator record: per NED axis the fused
    position / velocity (None: that axis stays truth-based), and the yaw correction (rad) added to
    the attitude (rotation about NED down)."""

    pos_ned_m: tuple
    vel_ned_mps: tuple
    yaw_offset_rad: float = 0.0


class Estimate(NamedTuple):
    """A published estimate: ``timestamp_s`` its stamp (on the stream's grid), ``valid_at_s``
    the time of the truth it describes (``timestamp_s - delay_s``)."""

    timestamp_s: float
    valid_at_s: float
    pos_ned_m: _F3
    vel_ned_mps: _F3
    quat_wxyz: tuple[float, float, float, float]
    omega_frd_radps: _F3


class Estimator:
    """Truth + noise + bias + delay, published on each stream's grid (see the module docstring).

    Call :meth:`update` with every physics state (times increasing); read with
    :meth:`sample`.  ``rng`` is required when the configuration has noise.
    """

    def __init__(self, config: EstimatorConfig | None = None, rng: np.random.Generator | None = None, *, t0_s: float = 0.0):
        self.config = config or EstimatorConfig()
        if self.config.noisy and rng is None:
            raise ValueError("the estimator configuration has noise: pass a seeded numpy Generator (np.random.default_rng(seed))")
        self._rng = rng
        self._delay_us = round(self.config.delay_s * 1e6)
        self._period_us = {
            "odometry": round(self.config.odometry_period_s * 1e6),
            "attitude": round(self.config.attitude_period_s * 1e6),
        }
        t0_us = round(float(t0_s) * 1e6)
        self._next_us = {k: -(-t0_us // p) * p for k, p in self._period_us.items()}  # first stamp >= t0
        self._history: deque[tuple[int, PhysicsState, Optional[tuple]]] = deque()
        self._published: dict[str, deque[Estimate]] = {k: deque(maxlen=KEEP_PUBLICATIONS) for k in STREAMS}
        self._last_us: Optional[int] = None
        c = self.config
        self._has_att_bias = any(v != 0.0 for v in c.att_bias_rad)
        self._derived = (None, False, False)  # (config, noisy, attitude noise) of the config last published with
        self._drift = Drift(c) if c.drifting else None
        self._schedule()

    def _schedule(self) -> None:
        """The earliest next stamp over the streams and the history horizon it implies."""
        self._next_min_us = min(self._next_us.values())
        self._horizon_us = self._next_min_us - self._delay_us

    def update(self, t_s: float, truth: PhysicsState, rates_frd_radps: Sequence[float] | None = None,
               aid: Optional[Aid] = None) -> None:
        """Record the true state at ``t_s`` (and, optionally, the filtered gyro PX4 reports as
        body rates, and the vision fusion's :class:`Aid`) and publish every grid stamp up to ``t_s``.

        With an ``aid`` a publication reports, on the axes it fuses, its position / velocity instead
        of the truth (bias and noise are still added on top, the noise draws unchanged), and its yaw
        offset on the attitude."""
        t_us = round(float(t_s) * 1e6)
        if self._last_us is not None and t_us < self._last_us:
            raise ValueError(f"update times must not decrease: {t_s} s after {self._last_us * 1e-6} s")
        self._last_us = t_us
        hist = self._history
        rates = None if rates_frd_radps is None else tuple(map(float, rates_frd_radps))
        hist.append((t_us, truth, rates) if aid is None else (t_us, truth, rates, aid))
        if t_us >= self._next_min_us:
            for stream, period in self._period_us.items():
                while self._next_us[stream] <= t_us:
                    stamp = self._next_us[stream]
                    est = self._publish(stamp)
                    if stream == "odometry" and self._drift is not None:
                        est = self._drifted(est, period)
                    self._published[stream].append(est)
                    self._next_us[stream] = stamp + period
            self._schedule()
        # keep the last record at or before the oldest time a future publication needs
        horizon = self._horizon_us
        while len(hist) > 1 and hist[1][0] <= horizon:
            hist.popleft()

    def sample(self, t_s: float, stream: str = "odometry") -> Estimate | None:
        """The latest ``stream`` publication stamped at or before ``t_s`` (None before the first).

        Only the last :data:`KEEP_PUBLICATIONS` publications are kept: asking about a time
        older than those is a ValueError.
        """
        pubs = self._published.get(stream)
        if pubs is None:
            raise ValueError(f"unknown estimator stream {stream!r}; streams: {', '.join(STREAMS)}")
        t_us = round(float(t_s) * 1e6)
        for est in reversed(pubs):
            if round(est.timestamp_s * 1e6) <= t_us:
                return est
        if len(pubs) == pubs.maxlen:
            raise ValueError(
                f"{stream} sample at {t_s} s is older than the kept history (from {pubs[0].timestamp_s} s); sample as time advances"
            )
        return None

    def _latest(self, stream: str) -> Estimate | None:
        """:meth:`sample` at the time of the last :meth:`update` (every stamp up to it is published): the newest."""
        pubs = self._published[stream]
        return pubs[-1] if pubs else None

    # --- internals ----------------------------------------------------------------------------

    def _record_at(self, t_us: int) -> tuple:
        """The latest record at or before ``t_us`` (the oldest if none is that old)."""
        hist = self._history
        for i in range(len(hist) - 1, 0, -1):
            rec = hist[i]
            if rec[0] <= t_us:
                return rec
        return hist[0]

    def _drifted(self, est: Estimate, period_us: int) -> Estimate:
        """``est`` with the drift's next step added to its position and velocity (one step per ODOMETRY stamp;
        the attitude stream, which reports no position, carries none)."""
        ep, ev = self._drift.step(period_us * 1e-6)  # type: ignore[union-attr]
        p, v = est.pos_ned_m, est.vel_ned_mps
        return est._replace(pos_ned_m=(p[0] + ep[0], p[1] + ep[1], p[2] + ep[2]),
                            vel_ned_mps=(v[0] + ev[0], v[1] + ev[1], v[2] + ev[2]))

    def _noise_flags(self) -> tuple[bool, bool]:
        """(any noise, attitude noise) of the current config (it may be replaced, e.g. by ``pose_jump``)."""
        c = self.config
        if self._derived[0] is not c:
            self._derived = (c, c.noisy, any(v != 0.0 for v in c.att_noise_std_rad))
        return self._derived[1], self._derived[2]

    def _publish(self, stamp_us: int) -> Estimate:
        c = self.config
        derived = self._derived
        noisy, att_noisy = derived[1:] if derived[0] is c else self._noise_flags()
        valid_us = stamp_us - self._delay_us
        rec = self._record_at(valid_us)
        s = rec[1]
        gyro = self._record_at(stamp_us)[2]
        aid = rec[3] if len(rec) > 3 else None
        p_src, v_src = s.pos_ned_m, s.vel_ned_mps
        if aid is not None:
            p_src = tuple(t if a is None else a for t, a in zip(p_src, aid.pos_ned_m))
            v_src = tuple(t if a is None else a for t, a in zip(v_src, aid.vel_ned_mps))
        n = None
        if noisy:
            n = self._rng.standard_normal(12)  # type: ignore[union-attr]
            if type(n) is not list:  # plain floats, as float(n[k]) gave
                n = n.tolist() if isinstance(n, np.ndarray) else [float(v) for v in n]
        pos = _perturb(p_src, c.pos_bias_m, c.pos_noise_std_m, n, 0)
        vel = _perturb(v_src, c.vel_bias_mps, c.vel_noise_std_mps, n, 3)
        rates = _perturb(s.omega_frd_radps if gyro is None else gyro, c.rate_bias_radps, c.rate_noise_std_radps, n, 9)
        q = tuple(map(float, s.quat_wxyz))
        if self._has_att_bias:
            r, p, y = euler_from_quat(q)
            br, bp, by = c.att_bias_rad
            q = tuple(float(v) for v in quat_from_euler(r + br, p + bp, y + by))
        if aid is not None and aid.yaw_offset_rad != 0.0:  # EKF2_EV_CTRL bit 3: yaw pulled to the vision yaw
            h = 0.5 * aid.yaw_offset_rad
            qy = quat_multiply_tuple((math.cos(h), 0.0, 0.0, math.sin(h)), q)  # NED-frame rotation about down
            q = _canonical(qy)
        if att_noisy and n is not None:
            q = _rotate_by_noise(q, n, c.att_noise_std_rad)
        return Estimate(stamp_us / 1e6, valid_us / 1e6, pos, vel, q, rates)  # type: ignore[arg-type]


def _canonical(q) -> tuple[float, float, float, float]:
    """``q`` or ``-q``, whichever has ``w >= 0``."""
    return (-q[0], -q[1], -q[2], -q[3]) if q[0] < 0.0 else q


def _rotate_by_noise(q, n, std) -> tuple[float, float, float, float]:
    """``q * exp(delta / 2)``, ``delta_i = std_i n_{6+i}`` (a body-frame rotation; canonical w >= 0)."""
    d0, d1, d2 = n[6] * std[0], n[7] * std[1], n[8] * std[2]
    ang = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if not ang > 0.0:
        return q
    k = math.sin(0.5 * ang) / ang
    return _canonical(quat_multiply_tuple(q, (math.cos(0.5 * ang), d0 * k, d1 * k, d2 * k)))


def _perturb(v, bias, std, n, k: int) -> _F3:
    """``v + bias + std n[k:k+3]`` per axis (``n`` a list of floats; None: no noise)."""
    v0, v1, v2 = v
    b0, b1, b2 = bias
    if n is None:
        return (v0 + b0, v1 + b1, v2 + b2)
    s0, s1, s2 = std
    return (v0 + b0 + s0 * n[k], v1 + b1 + s1 * n[k + 1], v2 + b2 + s2 * n[k + 2])
