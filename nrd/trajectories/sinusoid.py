"""Sum-of-sines reference: every NED axis is ``c + sum_k a_k sin(w_k t + phi_k)``.

Exact derivatives, from d/dt sin = w cos and d/dt cos = -w sin (n = 0..4):

    pos  =  a sin(th)        vel  =  a w cos(th)      acc = -a w^2 sin(th)
    jerk = -a w^3 cos(th)    snap =  a w^4 sin(th),    th = w t + phi

Optional constant-rate yaw spin (unwrapped): ``yaw = yaw0 + 2 pi t / T_yaw``,
``yaw' = 2 pi / T_yaw``, ``yaw'' = 0``.  A negative ``T_yaw`` spins the other way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from nrd.trajectories import _checks
from nrd.trajectories.base import RefSample

__all__ = ["SineTerm", "SinusoidTrajectory"]

_AXES = "xyz"


@dataclass(frozen=True)
class SineTerm:
    """One term ``amplitude_m * sin(omega_radps * t + phase_rad)`` on NED axis 0 (x), 1 (y) or 2 (z)."""

    axis: int
    amplitude_m: float
    omega_radps: float
    phase_rad: float = 0.0

    def __post_init__(self):
        if self.axis not in (0, 1, 2) or isinstance(self.axis, bool):
            raise ValueError(f"SineTerm.axis must be 0 (x North), 1 (y East) or 2 (z Down), got {self.axis!r}")
        _checks.finite(self.amplitude_m, "SineTerm.amplitude_m")
        _checks.finite(self.omega_radps, "SineTerm.omega_radps")
        _checks.finite(self.phase_rad, "SineTerm.phase_rad")


class SinusoidTrajectory:
    """Sum of sines per NED axis plus optional constant yaw rate; see the module docstring.

    ``period_s`` is the repeat period of the position (None: not declared); it is
    checked: every term must complete a whole number of cycles in it.
    ``base_period_s`` is the period the shape was sized with (registry
    parameter; e.g. the helix repeats every 3 of them); defaults to ``period_s``.
    """

    def __init__(
        self,
        name: str,
        center_ned_m: Sequence[float],
        terms: Sequence[SineTerm] = (),
        *,
        yaw0_rad: float = 0.0,
        yaw_period_s: float | None = None,
        period_s: float | None = None,
        base_period_s: float | None = None,
    ):
        self.name = str(name)
        self._center = _checks.vector3(center_ned_m, "center_ned_m")
        self.terms = tuple(terms)
        for k, term in enumerate(self.terms):
            if not isinstance(term, SineTerm):
                raise ValueError(
                    f"terms[{k}] must be a SineTerm(axis, amplitude_m, omega_radps, phase_rad), got {term!r}"
                )
        self._yaw0 = _checks.finite(yaw0_rad, "yaw0_rad")
        if yaw_period_s is None:
            self._yaw_rate = 0.0
        else:
            tp = _checks.finite(yaw_period_s, "yaw_period_s")
            if tp == 0.0:
                raise ValueError(
                    "yaw_period_s must be non-zero (s per yaw turn; negative spins the other way); "
                    "use None for no spin"
                )
            self._yaw_rate = 2.0 * math.pi / tp
        self.yaw_period_s = yaw_period_s
        self._period = None if period_s is None else _checks.positive(period_s, "period_s", "s")
        self._check_period()
        self.base_period_s = (
            self._period if base_period_s is None else _checks.positive(base_period_s, "base_period_s", "s")
        )
        self._build_tables()

    def _check_period(self) -> None:
        if self._period is None:
            return
        for k, term in enumerate(self.terms):
            cycles = abs(term.omega_radps) * self._period / (2.0 * math.pi)
            if abs(cycles - round(cycles)) > 1e-9 * max(1.0, cycles):
                raise ValueError(
                    f"terms[{k}] (axis {_AXES[term.axis]}, omega {term.omega_radps:g} rad/s) does not repeat "
                    f"with period_s={self._period:g} s ({cycles:g} cycles); fix period_s or omega"
                )

    def _build_tables(self) -> None:
        """Precompute G so that sin([th, th + pi/2]) @ G = the (5, 4) stack, flattened."""
        k_n = len(self.terms)
        w = np.array([t.omega_radps for t in self.terms], dtype=float)
        phi = np.array([t.phase_rad for t in self.terms], dtype=float)
        self._w2 = np.concatenate([w, w])
        self._phi2 = np.concatenate([phi, phi + 0.5 * math.pi])  # sin(th + pi/2) = cos(th)
        g = np.zeros((2 * k_n, 5, 4))
        for k, t in enumerate(self.terms):
            a, om, i = t.amplitude_m, t.omega_radps, t.axis
            g[k, 0, i], g[k, 2, i], g[k, 4, i] = a, -a * om**2, a * om**4
            g[k_n + k, 1, i], g[k_n + k, 3, i] = a * om, -a * om**3
        self._g = g.reshape(2 * k_n, 20)
        const = np.zeros((5, 4))
        const[0, :3] = self._center
        const[0, 3] = self._yaw0
        const[1, 3] = self._yaw_rate
        self._const = const.reshape(20)
        self._out0 = tuple(float(v) for v in const[0])
        self._terms_flat = tuple((int(t.axis), float(t.amplitude_m), float(t.omega_radps), float(t.phase_rad))
                                 for t in self.terms)

    @property
    def period_s(self) -> float | None:
        return self._period

    @property
    def duration_s(self) -> float | None:
        return None

    @property
    def center_ned_m(self) -> np.ndarray:
        return self._center.copy()

    def derivative_stack(self, t_s: float) -> np.ndarray:
        """(5, 4) array: rows = derivative order 0..4 of [x, y, z, yaw] at ``t_s``."""
        t = _checks.time_s(t_s)
        out = np.sin(self._w2 * t + self._phi2) @ self._g + self._const
        out[3] += self._yaw_rate * t
        return out.reshape(5, 4)

    def sample(self, t_s: float) -> RefSample:
        return RefSample.from_stack(self.derivative_stack(t_s))

    def output_at(self, t_s: float) -> tuple[float, float, float, float]:
        """(x, y, z, yaw) at ``t_s``: center + sum a sin(w t + phi) per axis, yaw0 + yaw rate t (row 0 of the stack)."""
        t = _checks.time_s(t_s)
        out = list(self._out0)
        sin = math.sin
        for axis, a, w, phi in self._terms_flat:
            out[axis] += a * sin(w * t + phi)
        out[3] += self._yaw_rate * t
        return (out[0], out[1], out[2], out[3])

    def __repr__(self) -> str:
        return f"SinusoidTrajectory({self.name!r}, period_s={self._period}, terms={len(self.terms)})"
