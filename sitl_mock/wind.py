"""Wind: a constant mean plus Dryden-like gusts, one first-order Gauss-Markov process per NED axis.

Gust ``g_k`` on axis k obeys ``dg = -g / tau_k dt + sigma_k sqrt(2 / tau_k) dW``: stationary
standard deviation ``sigma_k``, autocorrelation ``exp(-|t| / tau_k)``, i.e. the first-order
Dryden spectrum ``Phi(w) = sigma^2 2 tau / (1 + (tau w)^2)`` with ``tau = L / V`` (turbulence
length scale over the speed at which the air is swept past: Taylor's frozen turbulence).
It is advanced with the exact discretization (any dt, no integration error)::

    g[n+1] = a g[n] + sigma sqrt(1 - a^2) n[n],  a = exp(-dt / tau),  n ~ N(0, 1)

so the variance stays ``sigma^2`` step after step.  Pure: randomness only from the numpy
Generator the caller passes in.  :meth:`WindModel.mil_f_8785c` fills sigma and tau from
the MIL-F-8785C low-altitude Dryden model (its lateral and vertical components are
second-order there; here every axis is first order with the same variance and scale).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from nrd.core.config import ConfigError, bounded, check_ranges

__all__ = ["WindModel", "WindState", "initial_wind_state", "wind_step"]

_FT = 0.3048  # m per ft


@dataclass(frozen=True)
class WindModel:
    """Mean wind (NED, m/s: the velocity OF the air, e.g. (0, 5, 0) blows towards east) plus gusts.

    ``gust_sigma_mps``: stationary gust standard deviation per NED axis (0 = no gusts on it).
    ``gust_tau_s``: gust correlation time per axis, ``L / V``.
    """

    mean_ned_mps: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), -60.0, 60.0, unit="m/s", doc="mean wind, NED")
    gust_sigma_mps: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), 0.0, 20.0, unit="m/s", doc="gust std per NED axis")
    gust_tau_s: tuple[float, float, float] = bounded((1.0, 1.0, 1.0), 0.0, 1.0e4, lo_open=True, unit="s", doc="gust correlation time")

    def __post_init__(self) -> None:
        for key in ("mean_ned_mps", "gust_sigma_mps", "gust_tau_s"):
            value = getattr(self, key)
            if not isinstance(value, tuple) or len(value) != 3:
                raise ConfigError("", key, f"expected a list of 3 numbers (N, E, D), got {value!r}")
        check_ranges(self)

    @property
    def calm_gusts(self) -> bool:
        """True when every gust sigma is 0 (the wind is the constant mean)."""
        return not any(self.gust_sigma_mps)

    @classmethod
    def mil_f_8785c(
        cls,
        height_m: float,
        wind_speed_20ft_mps: float,
        mean_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0),
        airspeed_mps: float | None = None,
    ) -> "WindModel":
        """Low-altitude (h < 1000 ft) Dryden turbulence of MIL-F-8785C, h in ft internally.

        ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``; ``sigma_w = 0.1 W20``,
        ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``; valid for 10 ft <= h
        <= 1000 ft (h is clamped to that range).  (MIL-HDBK-1797 writes the same Dryden
        spectra with ``2 L_w = h`` and ``L_u = 2 L_v``; its first-order u spectrum is this one.)
        ``W20`` (wind speed at 20 ft) is 7.7 / 15.4 / 23.2 m/s for light / moderate /
        severe turbulence.  Horizontal gusts (N, E) get ``u``/``v`` values (equal here, so the
        axes need not follow the mean wind), down gets ``w``.  ``tau = L / V`` with ``V`` =
        ``airspeed_mps`` or, if None, the mean wind speed (a hovering vehicle).
        """
        h_ft = min(max(float(height_m) / _FT, 10.0), 1000.0)
        w20 = float(wind_speed_20ft_mps)
        if not (math.isfinite(w20) and w20 >= 0.0):
            raise ValueError(f"wind_speed_20ft_mps must be >= 0, got {wind_speed_20ft_mps!r}")
        speed = math.sqrt(sum(float(c) ** 2 for c in mean_ned_mps)) if airspeed_mps is None else float(airspeed_mps)
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(
                f"tau = L / V needs a speed V > 0: got {speed!r} m/s; give airspeed_mps (or a non-zero mean wind)"
            )
        d = 0.177 + 0.000823 * h_ft
        l_w = h_ft * _FT
        l_u = h_ft / d**1.2 * _FT
        sigma_w = 0.1 * w20
        sigma_u = sigma_w / d**0.4
        return cls(
            mean_ned_mps=tuple(float(c) for c in mean_ned_mps),  # type: ignore[arg-type]
            gust_sigma_mps=(sigma_u, sigma_u, sigma_w),
            gust_tau_s=(l_u / speed, l_u / speed, l_w / speed),
        )


class WindState(NamedTuple):
    """The wind model and its current gust (NED, m/s)."""

    model: WindModel
    gust_ned_mps: tuple[float, float, float]

    @property
    def velocity_ned_mps(self) -> tuple[float, float, float]:
        """Air velocity NED: mean + gust."""
        m, g = self.model.mean_ned_mps, self.gust_ned_mps
        return (m[0] + g[0], m[1] + g[1], m[2] + g[2])


def initial_wind_state(model: WindModel, rng=None) -> WindState:
    """Start of a wind run.  With ``rng`` the gust is drawn from the stationary N(0, sigma^2)
    (no start-up transient); without, it starts at 0."""
    if rng is None or model.calm_gusts:
        return WindState(model, (0.0, 0.0, 0.0))
    n = rng.standard_normal(3)
    s = model.gust_sigma_mps
    return WindState(model, (s[0] * float(n[0]), s[1] * float(n[1]), s[2] * float(n[2])))


def wind_step(wind_state: WindState, dt: float, rng) -> WindState:
    """The wind ``dt`` seconds later: exact Gauss-Markov update per axis (see the module doc).

    ``rng``: a numpy Generator (``numpy.random.default_rng(seed)``); it may be None when
    every gust sigma is 0.  ValueError for a negative or non-finite ``dt``.
    """
    h = float(dt)
    if not (h >= 0.0 and math.isfinite(h)):
        raise ValueError(f"dt must be a finite number of seconds >= 0, got {dt!r}")
    model = wind_state.model
    if model.calm_gusts or h == 0.0:
        return wind_state
    if rng is None:
        raise ValueError("wind_step: gusts need a random Generator (numpy.random.default_rng(seed)); got None")
    return _wind_step_fast(wind_state, h, rng)


_GUST_COEF: list = [None, None, None]  # (model, dt, per-axis (a, b) or None when calm) of the last fast step


def _gust_coefficients(model: WindModel, h: float):
    """Per axis ``(a, b)``, ``a = exp(-dt / tau)``, ``b = sigma sqrt(1 - a^2)``: ``g' = a g + b n``; None when calm."""
    memo = _GUST_COEF
    if memo[0] is not model or memo[1] != h:
        coef = None
        if not model.calm_gusts:
            coef = []
            for k in range(3):
                a = math.exp(-h / model.gust_tau_s[k])
                coef.append((a, model.gust_sigma_mps[k] * math.sqrt(1.0 - a * a)))
            coef = tuple(coef)
        memo[0], memo[1], memo[2] = model, h, coef
    return memo[2]


def _wind_step_fast(wind_state: WindState, h: float, rng) -> WindState:
    """:func:`wind_step` without its checks (the simulator's own ``dt > 0`` and Generator): per axis
    ``g' = a g + b n`` with the coefficients of :func:`_gust_coefficients`, one normal per axis."""
    model = wind_state.model
    coef = _gust_coefficients(model, h)
    if coef is None:
        return wind_state
    n0, n1, n2 = rng.standard_normal(3)
    (a0, b0), (a1, b1), (a2, b2) = coef
    g0, g1, g2 = wind_state.gust_ned_mps
    return WindState(model, (a0 * g0 + b0 * float(n0), a1 * g1 + b1 * float(n1), a2 * g2 + b2 * float(n2)))
