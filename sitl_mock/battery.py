"""A LiPo battery whose voltage sags with load (pure).

* Open-circuit voltage per cell from a piecewise-linear LiPo discharge curve
  (3.3 V empty ... 3.7 V at 20 % ... 4.2 V full, typical manufacturer curves).
* Terminal voltage ``V = cells * OCV(soc) - I * R_internal``.
* Electrical power from momentum theory: each rotor's ideal induced power
  ``T^(3/2) / sqrt(2 rho A)``, divided by the rotor figure of merit and the
  motor/ESC efficiency; current ``I = P / V``.
* Charge ``soc' = -I / (3600 * capacity_Ah)``.

For a 1.69 kg x500-class vehicle (10-inch props) this gives ~200 W at hover,
~13 A on 4S, the order of magnitude flight logs of such airframes show.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from nrd.core.config import bounded

__all__ = ["BatteryParams", "BatteryState", "battery_step", "initial_battery", "open_circuit_voltage_per_cell"]

_SOC = (0.0, 0.05, 0.10, 0.20, 0.50, 0.80, 1.00)
_OCV = (3.30, 3.50, 3.60, 3.70, 3.80, 4.00, 4.20)
AIR_DENSITY_KGPM3 = 1.225


@dataclass(frozen=True)
class BatteryParams:
    cells: int = bounded(4, 1, 14)
    capacity_ah: float = bounded(5.0, 0.1, 100.0, unit="Ah")
    internal_resistance_ohm: float = bounded(0.02, 0.0, 1.0, unit="ohm")
    rotor_radius_m: float = bounded(0.127, 0.02, 1.0, unit="m")
    figure_of_merit: float = bounded(0.6, 0.1, 1.0)
    drive_efficiency: float = bounded(0.8, 0.1, 1.0)
    avionics_w: float = bounded(5.0, 0.0, 200.0, unit="W")
    initial_soc: float = bounded(1.0, 0.0, 1.0)


@dataclass(frozen=True)
class BatteryState:
    soc: float
    voltage_v: float
    current_a: float


def open_circuit_voltage_per_cell(soc: float) -> float:
    """Piecewise-linear LiPo OCV curve."""
    return _ocv_per_cell(soc)


#: per segment i: (SoC_{i-1}, SoC_i, SoC_i - SoC_{i-1}, OCV_{i-1}, OCV_i - OCV_{i-1})
_SEGMENTS = tuple((_SOC[i - 1], _SOC[i], _SOC[i] - _SOC[i - 1], _OCV[i - 1], _OCV[i] - _OCV[i - 1])
                  for i in range(1, len(_SOC)))
_LAST_SEGMENT: list = [_SEGMENTS[-1]]  # the segment last used: the SoC moves slowly


def _ocv_per_cell(soc: float) -> float:
    """Linear interpolation on the first segment whose upper breakpoint is at or above the clamped SoC
    (NaN: the full-charge voltage, as the curve's scan gives)."""
    s = 0.0 if soc < 0.0 else (1.0 if soc > 1.0 else soc)
    lo, hi, span, v_lo, dv = seg = _LAST_SEGMENT[0]
    if not lo < s <= hi:  # outside the remembered segment (or on its lower breakpoint): look it up
        if s != s:
            return _OCV[-1]
        lo, hi, span, v_lo, dv = seg = _SEGMENTS[max(1, bisect.bisect_left(_SOC, s)) - 1]
        _LAST_SEGMENT[0] = seg
    return v_lo + (s - lo) / span * dv


def battery_step(state: BatteryState, rotor_thrusts_n, dt_s: float, p: BatteryParams) -> BatteryState:
    """Advance the battery by dt with the given rotor thrusts (N each).

    Electrical power ``P = P_avionics + sum max(T, 0)^1.5 k / (FM eta)`` (momentum theory, ``k = 1 / sqrt(2 rho
    A)``); terminal voltage from ``V = ocv - I R`` and ``I = P / V``: ``V^2 - ocv V + P R = 0``, the high root."""
    k, fm_eta, r_int, cells, charge_as = _constants(p)
    induced = 0.0
    for t in rotor_thrusts_n:
        induced += (0.0 if t < 0.0 else t) ** 1.5 * k  # max(t, 0), NaN kept
    power = p.avionics_w + induced / fm_eta
    ocv = cells * _ocv_per_cell(state.soc)
    disc = ocv * ocv - 4.0 * power * r_int
    voltage = 0.5 * (ocv + math.sqrt(disc)) if disc > 0 else 0.5 * ocv
    current = power / voltage if voltage > 0 else 0.0
    soc = state.soc - current * dt_s / charge_as
    return BatteryState(soc if soc > 0.0 else 0.0, voltage, current)  # max(0, soc)


_CONSTS: list = [None, None]  # (params, (k, fm * eta, R, cells, 3600 C)) of the last step


def _constants(p: BatteryParams) -> tuple:
    """``(k = 1 / sqrt(2 rho A), FM eta, R, cells, 3600 C)``, formed once per parameter set."""
    if _CONSTS[0] is not p:
        area = math.pi * p.rotor_radius_m ** 2
        _CONSTS[0] = p
        _CONSTS[1] = (1.0 / math.sqrt(2.0 * AIR_DENSITY_KGPM3 * area), p.figure_of_merit * p.drive_efficiency,
                      p.internal_resistance_ohm, p.cells, 3600.0 * p.capacity_ah)
    return _CONSTS[1]


def initial_battery(p: BatteryParams) -> BatteryState:
    v = p.cells * open_circuit_voltage_per_cell(p.initial_soc)
    return BatteryState(p.initial_soc, v, 0.0)
