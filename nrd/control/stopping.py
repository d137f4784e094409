"""The shortest level stop inside a barrier box: how far a multirotor moving at ``speed_mps`` must travel before it
is at rest again, when its body rate is bounded by ``rate_limit_radps`` and its collective thrust by
``thrust_max_n`` (the NR barrier box of the paper, Sec. IV; or PX4's MC_*RATE_MAX).

Model (point mass with attitude, height held): the horizontal deceleration is a = g tan(theta) for a tilt theta,
|theta'| <= w (the rate limit), and theta <= theta_max = acos(m g / T_max) (thrust must still carry the weight).
The vehicle starts level at speed v0 and must end level at rest.  Tilting as fast as allowed is optimal (it only
brings deceleration earlier), so the optimal profile is the bang-(hold)-bang tilt: up at w to a peak theta_1, hold,
down at w, ending exactly when v = 0; the peak is the one free parameter, found by a bounded 1-D search.

Closed form, small tilts (tan theta ~ theta, no hold): the profile is the triangle of a jerk-limited stop, with
jerk limit j = g w: v0 = j tau^2 and the distance is x = v0 tau = v0^(3/2) / sqrt(g w).  Large speeds: at least
v0^2 / (2 g tan theta_max) (the constant-deceleration bound) plus the tilt-up and tilt-down transients.

No dead time or lag is included: a real stop is longer by at least v0 times the loop's reaction time.
"""

from __future__ import annotations

import math

__all__ = ["max_tilt_rad", "untilt_time_s", "stop_distance_for_peak_m", "min_stop_distance_m"]

_STANDARD_GRAVITY = 9.80665


def max_tilt_rad(mass_kg: float, thrust_max_n: float, gravity_mps2: float = _STANDARD_GRAVITY) -> float:
    """theta_max = acos(m g / T_max): the largest tilt at which T_max still holds the height."""
    ratio = mass_kg * gravity_mps2 / thrust_max_n
    if not 0.0 < ratio < 1.0:
        raise ValueError(f"thrust_max_n {thrust_max_n} N cannot hold {mass_kg} kg at {gravity_mps2} m/s^2 level")
    return math.acos(ratio)


def untilt_time_s(mass_kg: float, thrust_max_n: float, rate_limit_radps: float,
                  gravity_mps2: float = _STANDARD_GRAVITY) -> float:
    """theta_max / w: the time the rate box needs to take the largest tilt the thrust box allows back to level.

    The look-ahead a flow needs while it stops at the box's edge (nr-plus ``large_error_horizon_s``,
    docs/stability.md section 4): its tilt must start coming back that long before the stop point, and a flow
    cannot act on an overshoot it predicts later than its horizon.  x500v2 in the paper's box (1.69 kg, 27 N,
    0.8 rad/s): 52.1 deg / 0.8 rad/s = 1.14 s; SIH (1.0 kg, 16 N): 1.14 s.
    """
    return max_tilt_rad(mass_kg, thrust_max_n, gravity_mps2) / rate_limit_radps


def _ramp(theta_1: float, rate: float, g: float, n: int = 400) -> tuple[float, float]:
    """(speed lost, integral of the speed lost over time) while tilting from 0 to theta_1 at ``rate``.

    dv = (g / w) ln(1 / cos theta_1); the inner integral by Simpson's rule on n intervals.
    """
    tau = theta_1 / rate
    dv = g / rate * math.log(1.0 / math.cos(theta_1))
    # lost(t) = (g / w) ln(1 / cos(w t)); integral over [0, tau]
    h = tau / n
    s = 0.0
    for i in range(n + 1):
        t = i * h
        f = g / rate * math.log(1.0 / math.cos(rate * t))
        s += f * (1 if i in (0, n) else (4 if i % 2 else 2))
    return dv, s * h / 3.0


def stop_distance_for_peak_m(speed_mps: float, theta_1: float, rate_limit_radps: float,
                             gravity_mps2: float = _STANDARD_GRAVITY) -> float | None:
    """Distance of the bang-hold-bang stop that peaks at ``theta_1`` (None if that profile cannot stop in time:
    its two ramps alone lose more speed than ``speed_mps``)."""
    g, w, v0 = gravity_mps2, rate_limit_radps, speed_mps
    dv_ramp, lost_int = _ramp(theta_1, w, g)
    if 2.0 * dv_ramp > v0 + 1e-12:
        return None
    tau = theta_1 / w
    a1 = g * math.tan(theta_1)
    hold = (v0 - 2.0 * dv_ramp) / a1
    # up-ramp: v(t) = v0 - lost(t); hold: constant a1; down-ramp mirrors the up-ramp in time and ends at rest, so
    # its speed s before the end is lost(s) and its distance is the integral of lost
    v1 = v0 - dv_ramp
    x_up = v0 * tau - lost_int
    x_hold = v1 * hold - 0.5 * a1 * hold * hold
    x_down = lost_int
    return x_up + x_hold + x_down


def min_stop_distance_m(speed_mps: float, rate_limit_radps: float, mass_kg: float, thrust_max_n: float,
                        gravity_mps2: float = _STANDARD_GRAVITY, n_peaks: int = 200) -> float:
    """The shortest level stop from ``speed_mps`` inside the box (module docstring); 0 at rest."""
    v0 = abs(float(speed_mps))
    if not (math.isfinite(v0) and rate_limit_radps > 0.0):
        raise ValueError(f"speed {speed_mps!r} m/s and rate limit {rate_limit_radps!r} rad/s must be finite, rate > 0")
    if v0 == 0.0:
        return 0.0
    g, w = gravity_mps2, rate_limit_radps
    th_max = max_tilt_rad(mass_kg, thrust_max_n, g)
    # the largest peak reachable by two ramps alone: (2 g / w) ln(1 / cos theta) = v0
    th_tri = math.acos(math.exp(-v0 * w / (2.0 * g)))
    top = min(th_max, th_tri)
    best = math.inf
    for i in range(1, n_peaks + 1):
        d = stop_distance_for_peak_m(v0, top * i / n_peaks, w, g)
        if d is not None:
            best = min(best, d)
    return best
