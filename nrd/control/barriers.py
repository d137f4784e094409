"""Integral control barrier functions (I-CBFs) on the Newton-Raphson flow.

Paper Sec. III-C (eqs. 14-20) and Algorithm 1, with the corrections of the
authors' later work (../shared/notes/NR_FLOW.md, "Integral CBF").

**Where alpha sits.** nrd's update is

    u(t + dt) = u + alpha * dt * (udot_nr + eta),   udot_nr = J^-1 (r(t+T) - rho),

i.e. the barrier acts on the *unscaled* NR direction and alpha multiplies the
corrected rate, as in the authors' code.  The effective barrier gain on the real
input rate is therefore ``alpha * gamma``.

**Box form** (thrust and each body rate, both bounds on every channel, for
either sign of u):

    eta = clip(udot_nr, gamma_e (lo - u), gamma_e (hi - u)) - udot_nr,
    gamma_e = min(gamma, 1 / (alpha dt)).

Invariance: with k = alpha dt gamma_e in (0, 1], the next input is
``u + k * clip(...)/gamma_e`` which lies in [(1-k) u + k lo, (1-k) u + k hi];
starting in [lo, hi] this stays in [lo, hi] (a convex combination).  With the
paper's numbers (alpha 30, gamma 1, dt 0.01) k = 0.3, gamma_e = gamma: the
paper's law exactly; capping gamma_e only engages when alpha gamma dt > 1 (a late
tick), where the uncapped law would overshoot.  When no bound is active
``clip`` returns ``udot_nr`` itself and eta is exactly 0.  (Algorithm 1 as
printed checks only the bound on u's side of 0, never enforces the lower thrust
bound, and can overshoot in one step; this form does neither.)

**General form** (paper eqs. 16-20) for a user barrier b(x, u) >= 0, acting on
the real input rate ``Psi = alpha * udot_nr``:

    lambda = -(b_x f(x, u) + b_u Psi + gamma_b b),  xi = b_u^T
    eta_real = lambda xi / |xi|^2 if lambda > 0 else 0,

which enforces ``b' + gamma_b b >= 0`` with ``gamma(b) = gamma_b b``.  For a box
bound ``b = hi - u_s`` it reduces to the box form with gamma_b = alpha gamma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

import numpy as np

__all__ = ["box_barrier", "box_limited_rate", "Barrier", "icbf_correction", "TiltBarrier", "barrier_box_report"]


def barrier_box_report(config, traj, duration_s: float | None = None):
    """A trajectory against a controller's barrier box: its flat thrust within [thrust_min_n, thrust_max_n]
    and its flat body angular speed |w| within the smallest rate limit, under the config's mass and gravity.

    ``config``: an :class:`nrd.control.nr_flow.NRConfig` (or anything with mass_kg, thrust_min_n,
    thrust_max_n, rate_limit_radps and optionally gravity_mps2); ``traj``: an ``nrd.trajectories``
    trajectory.  Returns a :class:`nrd.trajectories.FeasibilityReport` (``.ok``, ``.describe()``);
    speed, acceleration and tilt are not the barriers' business (left unlimited here).
    """
    from nrd.core.frames import GRAVITY_MPS2
    from nrd.trajectories import VehicleLimits, check_feasibility

    c = config
    limits = VehicleLimits(mass_kg=c.mass_kg, max_speed_mps=1e3, max_acc_mps2=1e3, max_tilt_deg=89.0,
                           thrust_min_n=c.thrust_min_n, thrust_max_n=c.thrust_max_n,
                           max_rate_radps=min(c.rate_limit_radps))
    return check_feasibility(traj, limits, t_end_s=duration_s,
                             gravity_mps2=float(getattr(c, "gravity_mps2", GRAVITY_MPS2)))


def box_limited_rate(u: Sequence[float], udot_nr: Sequence[float], lo: Sequence[float], hi: Sequence[float],
                     gamma: float, alpha: Sequence[float], dt: float) -> list[float]:
    """udot_nr + eta per channel: ``clip(udot_nr, gamma_e (lo - u), gamma_e (hi - u))`` (module docstring).

    Returned directly (rather than eta) so the update ``u + alpha dt (udot_nr + eta)``
    carries no cancellation error.  ``lo[i] < hi[i]``, ``gamma > 0``, ``alpha[i] > 0``
    and ``dt > 0`` are the caller's contract (checked once at configuration).
    """
    out = []
    for ui, di, li, hi_, ai in zip(u, udot_nr, lo, hi, alpha):
        ge = gamma
        cap = 1.0 / (ai * dt)
        if ge > cap:
            ge = cap
        hi_rate = ge * (hi_ - ui)
        lo_rate = ge * (li - ui)
        out.append(hi_rate if di > hi_rate else (lo_rate if di < lo_rate else di))
    return out


def box_barrier(u: Sequence[float], udot_nr: Sequence[float], lo: Sequence[float], hi: Sequence[float],
                gamma: float, alpha: Sequence[float], dt: float) -> list[float]:
    """eta per channel for the box I-CBF; exactly 0.0 on every channel whose bounds are inactive."""
    limited = box_limited_rate(u, udot_nr, lo, hi, gamma, alpha, dt)
    return [v - d if v is not d else 0.0 for v, d in zip(limited, udot_nr)]


class Barrier(Protocol):
    """A barrier b(x, u) >= 0 on allowed state-input pairs, with its gradients."""

    name: str

    def value(self, x: np.ndarray, u: np.ndarray) -> float: ...

    def grad_x(self, x: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def grad_u(self, x: np.ndarray, u: np.ndarray) -> np.ndarray: ...


def icbf_correction(barrier: Barrier, x: np.ndarray, u: np.ndarray, xdot: np.ndarray, udot: np.ndarray,
                    gamma_b: float | Callable[[float], float]) -> np.ndarray:
    """eta (on the real input rate) of the general I-CBF, paper eqs. 17-20.

    ``xdot`` = f(x, u) from the prediction model, ``udot`` the nominal real input
    rate (alpha-scaled NR flow plus any earlier corrections).  ``gamma_b`` is a
    positive gain or an increasing Lipschitz function with gamma(0) = 0.
    """
    b = float(barrier.value(x, u))
    bx = np.asarray(barrier.grad_x(x, u), dtype=float)
    bu = np.asarray(barrier.grad_u(x, u), dtype=float)
    gb = gamma_b(b) if callable(gamma_b) else gamma_b * b
    lam = -(float(bx @ xdot) + float(bu @ udot) + gb)
    nrm2 = float(bu @ bu)
    if lam <= 0.0 or nrm2 < 1e-18:
        return np.zeros_like(np.asarray(u, dtype=float))
    return (lam / nrm2) * bu


@dataclass(frozen=True)
class TiltBarrier:
    """Tilt limit as an I-CBF: b = k (c^2 - roll^2 - pitch^2) - 2 (roll p + pitch q).

    With h = c^2 - roll^2 - pitch^2 >= 0 the small-angle tilt cone
    (c = max tilt, rad) and roll' ~ p, pitch' ~ q, b >= 0 is ``h' + k h >= 0``: the
    classical CBF condition on h lifted to the input, so keeping b >= 0 keeps the
    tilt inside the cone.
    """

    max_tilt_rad: float
    k: float = 2.0
    name: str = "tilt"

    def __post_init__(self):
        if not 0.0 < self.max_tilt_rad < math.pi / 2:
            raise ValueError(f"max_tilt_rad must be in (0, pi/2), got {self.max_tilt_rad}")
        if not self.k > 0.0:
            raise ValueError(f"k must be > 0, got {self.k}")

    def value(self, x, u) -> float:
        phi, th = float(x[6]), float(x[7])
        return self.k * (self.max_tilt_rad ** 2 - phi * phi - th * th) - 2.0 * (phi * float(u[1]) + th * float(u[2]))

    def grad_x(self, x, u) -> np.ndarray:
        g = np.zeros(9)
        g[6] = -2.0 * self.k * float(x[6]) - 2.0 * float(u[1])
        g[7] = -2.0 * self.k * float(x[7]) - 2.0 * float(u[2])
        return g

    def grad_u(self, x, u) -> np.ndarray:
        return np.array([0.0, -2.0 * float(x[6]), -2.0 * float(x[7]), 0.0])
