"""Predictors for a time-varying input over the horizon (nrd's NR variants, issue #7).

The paper's rho holds u constant over [t, t+T] (zero-order hold).  Here the
input the plant sees over the horizon is affine in the decision u:

    u_eff(s) = base(s) + gain(s) * u        (per channel, s in [0, T])

given on the grid s_j = j h/2, j = 0..2N (the RK4 stage times, h the step).
``base`` carries what is known without u (the reference's own input profile
u_ref(t+s) - u_ref(t), the commands already sent and still in the actuator's dead
time); ``gain`` is d u_eff/du (1 for a held input, the actuator's step response
1 - exp(-(s-d)/tau) with lag, :mod:`nrd.control.actuator_lag`).  With base 0 and
gain 1 both predictors reduce to the paper's (tested to rounding).

Each output channel i may have its own horizon T_i = n_i h (rho_i = y_i(t + T_i)).

* :class:`ProfileNonlinearPredictor` -- RK4 of :mod:`nrd.control.model` with the
  stage inputs; d rho/du exact through every stage (forward sensitivities with
  f_u diag(gain)), as :mod:`nrd.control.nonlinear_predictor`.
* :class:`ProfileLinearPredictor` -- the paper's linear model, exactly:
  ``y(T) = C e^{AT} x + C d~(T) + int_0^T C e^{A(T-s)} B u_eff(s) ds``, the
  integral by Simpson's rule on the same grid (exact for a held input: the
  impulse response C e^{A tau} B is a polynomial of degree 2 in tau).  With
  ``heading_aligned`` (what :func:`make_profile_predictor`, i.e. nr-plus, uses)
  it predicts in the heading frame as :class:`nrd.control.linear_predictor.LinearPredictor`
  (horizontal position, velocity and extra acceleration rotated by -yaw of the
  state; the prediction, its Jacobian rows and rates rotated back; the identity
  at yaw 0); without it (the class default) it is the yaw-0 model at every yaw.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np
from scipy.linalg import expm

from nrd.control.linear_predictor import discretize, linear_model
from nrd.control.model import C_OUTPUT
from nrd.control.nonlinear_predictor import solve4, rk4_outputs
from nrd.core.frames import GRAVITY_MPS2

__all__ = ["ProfileNonlinearPredictor", "ProfileLinearPredictor", "horizon_steps", "make_profile_predictor"]


def horizon_steps(horizons_s: Sequence[float], step_s: float) -> tuple[float, tuple[int, int, int, int]]:
    """(h, n_i): the RK4 step and each channel's number of steps, T_i = n_i h.

    One horizon for all channels: h = T / ceil(T / step) (as the paper-mode
    nonlinear predictor).  Different horizons: h = step_s, and every T_i must be
    a whole number of steps (ValueError naming the channel otherwise).
    """
    hs = [float(v) for v in horizons_s]
    if len(hs) != 4 or not all(v > 0.0 and math.isfinite(v) for v in hs):
        raise ValueError(f"horizons must be 4 positive numbers (s), got {horizons_s}")
    if not step_s > 0.0:
        raise ValueError(f"step_s must be > 0, got {step_s}")
    if max(hs) - min(hs) < 1e-12:
        n = max(1, math.ceil(hs[0] / step_s - 1e-9))
        return hs[0] / n, (n, n, n, n)
    steps = []
    for name, t in zip(("x", "y", "z", "yaw"), hs):
        n = round(t / step_s)
        if n < 1 or abs(n * step_s - t) > 1e-9:
            raise ValueError(f"horizon of channel {name} ({t:g} s) must be a whole number of rk4_step_s ({step_s:g} s)")
        steps.append(n)
    return float(step_s), tuple(steps)


class _ProfilePredictor:
    """Shared set-up: mass, per-channel horizons (whole RK4 steps) and the input grid."""

    def __init__(self, mass_kg: float, horizons_s: Sequence[float], step_s: float = 0.05, g: float = GRAVITY_MPS2):
        if not mass_kg > 0.0:
            raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
        self.mass_kg = float(mass_kg)
        self.g = float(g)
        self.step_s, self.n_steps = horizon_steps(horizons_s, step_s)
        self.horizons_s = tuple(n * self.step_s for n in self.n_steps)
        #: the input grid s_j = j h / 2
        self.grid_s = tuple(0.5 * self.step_s * j for j in range(2 * max(self.n_steps) + 1))

    def predict_and_solve(self, x, u, base, gain, target, wrap_yaw_error, acc_extra=None, target_rate=None):
        """(rho, e, J^-1 e) with e = target - rho (yaw wrapped).

        With ``target_rate`` = r'(t+T) the step also carries the "enhanced" NR feed-forward
        J^-1 (r'(t+T) - drho/dt) / alpha-free form: returned as (rho, e, J^-1 e, J^-1 (r' - ydot)),
        where ydot = J_x f is the predicted output velocity at the horizon (exact for the held input:
        rho(x(t + dt), u) = y(T + dt; x(t), u)).
        """
        ydot = [0.0] * 4 if target_rate is not None else None
        rho, J = self.predict_with_jacobian(x, u, base, gain, acc_extra, ydot)
        e = [target[0] - rho[0], target[1] - rho[1], target[2] - rho[2], wrap_yaw_error(target[3] - rho[3])]
        if target_rate is None:
            return rho, e, solve4(J, e)
        return rho, e, solve4(J, e), solve4(J, [a - b for a, b in zip(target_rate, ydot)])


class ProfileNonlinearPredictor(_ProfilePredictor):
    """rho_i = y_i(t + T_i) of the nonlinear model under u_eff(s) = base(s) + gain(s) u; exact d rho/du.

    :meth:`predict_and_solve` runs numba's compiled kernel where :mod:`nrd.control.compiled` chose it
    (``compiled=None``, the default) or ``compiled=True`` insists (ValueError where it cannot);
    ``compiled=False`` the plain-Python reference (:func:`rk4_outputs`).  The enhanced feed-forward
    (``target_rate``) always runs the reference."""

    kind = "nonlinear"

    def __init__(self, mass_kg: float, horizons_s: Sequence[float], step_s: float = 0.05, g: float = GRAVITY_MPS2,
                 compiled: Optional[bool] = None):
        super().__init__(mass_kg, horizons_s, step_s, g)
        self._kernel = None
        self.kernels = None
        if compiled is not False:
            from nrd.control.compiled import backend, kernels

            mod = kernels()
            self._kernel = mod.predict_solve if mod is not None else None
            self.kernels = mod  #: the compiled kernels module (None on the plain-Python path)
            if compiled and self._kernel is None:
                raise ValueError(f"the compiled predictor is not available here: {backend().reason}")
        self.compiled = self._kernel is not None  #: True when predict_and_solve runs the compiled kernel
        m = len(self.grid_s)
        self._n_arr = np.array(self.n_steps, dtype=np.int64)
        self._zero_acc = np.zeros((m, 3))
        self._out = np.zeros(13)
        self._gain_key = None
        self._gain_arr = None

    def predict_and_solve(self, x, u, base, gain, target, wrap_yaw_error, acc_extra=None, target_rate=None):
        if self._kernel is None or target_rate is not None:
            return super().predict_and_solve(x, u, base, gain, target, wrap_yaw_error, acc_extra, target_rate)
        if gain is not self._gain_key:  # the controller's gain table is fixed: converted once
            self._gain_key, self._gain_arr = gain, np.asarray(gain, dtype=float)
        m = len(self.grid_s)
        acc = self._zero_acc if acc_extra is None else np.asarray(acc_extra, dtype=float)[:m, :3]
        out = self._kernel(np.asarray(x[:9], dtype=float), np.asarray(u[:4], dtype=float),
                           np.asarray(base, dtype=float)[:m], self._gain_arr[:m], self.step_s, self._n_arr,
                           1.0 / self.mass_kg, self.g, acc, np.asarray(target[:4], dtype=float), self._out)
        if out[12] != 0.0:
            raise np.linalg.LinAlgError("d rho/du is singular (no control authority at this thrust/attitude)")
        v = out.tolist()
        return v[0:4], v[4:8], v[8:12]

    def predict_with_jacobian(self, x, u, base, gain, acc_extra=None, rates=None):
        """(rho, d rho/du) with ``base[j]``, ``gain[j]`` the 4-vectors at ``grid_s[j]``;
        ``acc_extra[j]`` an optional u-independent acceleration (NED, e.g. drag) at the grid points;
        ``rates`` (a list of 4) receives the predicted output velocities at the horizons."""
        if isinstance(base, np.ndarray):  # plain floats for the reference path (numpy scalars are slow there)
            base = base.tolist()
        return rk4_outputs(x, u, base, gain, self.step_s, self.n_steps, self.mass_kg, self.g, acc_extra, rates)


class ProfileLinearPredictor(_ProfilePredictor):
    """The paper's linear model with u_eff(s) = base(s) + gain(s) u; Simpson on the RK4 grid."""

    kind = "linear"

    def __init__(self, mass_kg: float, horizons_s: Sequence[float], step_s: float = 0.05, g: float = GRAVITY_MPS2,
                 heading_aligned: bool = False):
        super().__init__(mass_kg, horizons_s, step_s, g)
        self.heading_aligned = bool(heading_aligned)
        A, B, c = linear_model(mass_kg, g)
        n_grid = len(self.grid_s)
        self._CA = np.zeros((4, 9))
        self._Cd = np.zeros(4)
        #: W[i, j, k]: weight of input channel k at grid point j in output i (Simpson x impulse response)
        self._W = np.zeros((4, n_grid, 4))
        self._Wacc = np.zeros((3, n_grid))  # weight of an extra acceleration on position i at grid j
        CV = C_OUTPUT @ A  # output velocities: (vx, vy, vz, yaw') = C A x + C B u + C c
        self._CAv, self._Cdv = np.zeros((4, 9)), np.zeros(4)
        self._Wv, self._Waccv = np.zeros((4, n_grid, 4)), np.zeros((3, n_grid))
        for i, ni in enumerate(self.n_steps):
            Ti = ni * self.step_s
            Ad, _, dd = discretize(A, B, c, Ti)
            self._CA[i] = (C_OUTPUT @ Ad)[i]
            self._Cd[i] = (C_OUTPUT @ dd)[i]
            self._CAv[i] = (CV @ Ad)[i]
            self._Cdv[i] = (CV @ dd + C_OUTPUT @ c)[i]
            for j in range(2 * ni + 1):
                w = self.step_s / 6.0 * (1.0 if j in (0, 2 * ni) else (4.0 if j % 2 else 2.0))
                E = expm(A * (Ti - self.grid_s[j]))
                self._W[i, j] = w * (C_OUTPUT @ E @ B)[i]
                self._Wv[i, j] = w * (CV @ E @ B)[i]
                if i < 3:
                    self._Wacc[i, j] = w * (Ti - self.grid_s[j])
                    self._Waccv[i, j] = w

    def predict_with_jacobian(self, x, u, base, gain, acc_extra=None, rates=None):
        xa = np.array(x[:9], dtype=float)
        c, s = (math.cos(xa[8]), math.sin(xa[8])) if self.heading_aligned else (1.0, 0.0)  # module docstring
        xa[0], xa[1] = c * xa[0] + s * xa[1], c * xa[1] - s * xa[0]
        xa[3], xa[4] = c * xa[3] + s * xa[4], c * xa[4] - s * xa[3]
        b = np.asarray(base, dtype=float)
        k = np.asarray(gain, dtype=float)
        J = np.einsum("ijk,jk->ik", self._W, k)
        rho = self._CA @ xa + self._Cd + np.einsum("ijk,jk->i", self._W, b) + J @ np.asarray(u[:4], dtype=float)
        if acc_extra is not None:
            acc_extra = np.array(acc_extra, dtype=float)[: self._Wacc.shape[1], :3]
            acc_extra[:, 0], acc_extra[:, 1] = (c * acc_extra[:, 0] + s * acc_extra[:, 1],
                                                c * acc_extra[:, 1] - s * acc_extra[:, 0])
            rho[:3] += np.einsum("ij,ji->i", self._Wacc, acc_extra)  # position gains int_0^T (T - s) a(s) ds
        if rates is not None:  # output velocities at T_i: the same integrals with C A (the velocity rows)
            ua = np.asarray(u[:4], dtype=float)
            ydot = self._CAv @ xa + self._Cdv + np.einsum("ijk,jk->i", self._Wv, b + k * ua)
            j3 = 2 * self.n_steps[3]
            ydot[3] += b[j3, 3] + k[j3, 3] * ua[3]  # C B u(T): yaw' = r
            if acc_extra is not None:
                ydot[:3] += np.einsum("ij,ji->i", self._Waccv, acc_extra[: self._Waccv.shape[1]])
            ydot[0], ydot[1] = c * ydot[0] - s * ydot[1], c * ydot[1] + s * ydot[0]
            rates[:] = ydot.tolist()
        rho[0], rho[1] = c * rho[0] - s * rho[1], c * rho[1] + s * rho[0]
        J[0], J[1] = c * J[0] - s * J[1], c * J[1] + s * J[0]
        return rho.tolist(), J.tolist()


def make_profile_predictor(kind: str, mass_kg: float, horizons_s: Sequence[float], step_s: float,
                           g: float = GRAVITY_MPS2, compiled: Optional[bool] = None):
    """The input-profile predictor of model ``kind`` ('linear' or 'nonlinear') under gravity ``g``;
    ``compiled`` as :class:`ProfileNonlinearPredictor` (the linear one is numpy already)."""
    if kind == "linear":
        return ProfileLinearPredictor(mass_kg, horizons_s, step_s, g, heading_aligned=True)
    if kind == "nonlinear":
        return ProfileNonlinearPredictor(mass_kg, horizons_s, step_s, g, compiled=compiled)
    raise ValueError(f"unknown predictor {kind!r}; choose linear or nonlinear")
