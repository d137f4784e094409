"""Nonlinear predictor: RK4 of the point-mass-with-attitude model with exact d rho/du.

The model is :mod:`nrd.control.model` with the input u = (F, p, q, r) held
constant over the horizon T (zero-order hold, as the paper's predictor).  It is
integrated with classical RK4 in N = ceil(T / h) equal steps of h' = T / N
(h = ``step_s``, default 0.05 s, as the authors' later work).

The Jacobian d rho/du is exact for the discretized map: forward-mode
sensitivities S = dx/du are propagated through every RK4 stage
(S' = f_x S + f_u, evaluated stage by stage with the stage's own tangent), so it
is the derivative of the RK4 result itself, not of the continuous flow.

Structure used for speed (not an approximation): the acceleration depends only on
the attitude and F, the attitude only on the body rates.  RK4 on p' = v,
v' = a(angles) therefore reduces to

    p+ = p + h v + h^2/6 (a1 + a2 + a3)
    v+ = v + h/6 (a1 + 2 a2 + 2 a3 + a4)

with a_i the accelerations at the attitude's four RK4 stages; only the attitude
(3 angles + 3x3 tangents) needs stage evaluations.  Plain floats, no numpy on the
hot path.
"""

from __future__ import annotations

import math

import numpy as np

from nrd.control.attitude_stage import rk4_stage as _stage
from nrd.core.frames import GRAVITY_MPS2, wrap_pi

__all__ = ["NonlinearPredictor", "rk4_outputs", "solve4"]


class NonlinearPredictor:
    """rho(x, u) by RK4 over the horizon, with the exact 4x4 Jacobian d rho/du."""

    kind = "nonlinear"

    def __init__(self, mass_kg: float, horizon_s: float, step_s: float = 0.05, g: float = GRAVITY_MPS2,
                 compiled: bool | None = None):
        """``compiled``: as :class:`nrd.control.profile_predictor.ProfileNonlinearPredictor` (None: numba's
        kernel where :mod:`nrd.control.compiled` chose it, False: the plain floats below)."""
        if not mass_kg > 0.0:
            raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
        if not horizon_s > 0.0:
            raise ValueError(f"horizon_s must be > 0, got {horizon_s}")
        if not 0.0 < step_s <= horizon_s:
            raise ValueError(f"step_s must be in (0, horizon_s={horizon_s}], got {step_s}")
        self.mass_kg = float(mass_kg)
        self.horizon_s = float(horizon_s)
        self.g = float(g)
        self.n_steps = max(1, math.ceil(horizon_s / step_s - 1e-9))
        self.step_s = self.horizon_s / self.n_steps
        self._base = [(0.0, 0.0, 0.0, 0.0)] * (2 * self.n_steps + 1)  # a held input: u_stage = 0 + 1 * u
        self._gain = [(1.0, 1.0, 1.0, 1.0)] * (2 * self.n_steps + 1)
        self._kernel = None
        self.compiled = False  #: True when predict_and_solve runs the compiled kernel
        if compiled is not False:
            from nrd.control.compiled import backend, kernels

            mod = kernels()
            if compiled and mod is None:
                raise ValueError(f"the compiled predictor is not available here: {backend().reason}")
            if mod is not None:
                m = 2 * self.n_steps + 1
                self._kernel = mod.predict_solve
                self.compiled = True
                self._k = (np.zeros((m, 4)), np.ones((m, 4)), np.full(4, self.n_steps, dtype=np.int64),
                           np.zeros((m, 3)), np.zeros(13))

    def predict_with_jacobian(self, x, u) -> tuple[list[float], list[list[float]]]:
        """(rho(x, u) as [px, py, pz, yaw], d rho/du as 4 rows of 4)."""
        return rk4_outputs(x, u, self._base, self._gain, self.step_s, (self.n_steps,) * 4, self.mass_kg, self.g)

    def predict(self, x, u) -> list[float]:
        """rho(x, u) = [px, py, pz, yaw] at t + T."""
        return self.predict_with_jacobian(x, u)[0]

    def jacobian(self, x, u) -> np.ndarray:
        """d rho / du (4x4) at (x, u)."""
        return np.array(self.predict_with_jacobian(x, u)[1])

    def predict_and_solve(self, x, u, r_future, wrap_yaw_error) -> tuple[list[float], list[float], list[float]]:
        """(rho, e, J^-1 e) with e = r(t+T) - rho, yaw wrapped; J solved by Gaussian elimination (:func:`solve4`)."""
        if self._kernel is not None and wrap_yaw_error is wrap_pi:
            base, gain, steps, acc, out = self._k
            out = self._kernel(np.asarray(x[:9], dtype=float), np.asarray(u[:4], dtype=float), base, gain,
                               self.step_s, steps, 1.0 / self.mass_kg, self.g, acc,
                               np.asarray(r_future[:4], dtype=float), out)
            if out[12] != 0.0:
                raise np.linalg.LinAlgError("d rho/du is singular (no control authority at this thrust/attitude)")
            v = out.tolist()
            return v[0:4], v[4:8], v[8:12]
        rho, J = self.predict_with_jacobian(x, u)
        e = [r_future[0] - rho[0], r_future[1] - rho[1], r_future[2] - rho[2], wrap_yaw_error(r_future[3] - rho[3])]
        step = solve4(J, e)
        return rho, e, step


def rk4_outputs(x, u, base, gain, h, n_steps, mass_kg, g=GRAVITY_MPS2, acc_extra=None, rates=None):
    """RK4 of the model with stage inputs ``base[j] + gain[j] * u`` at s_j = j h / 2 (module docstring).

    Output i is taken after ``n_steps[i]`` steps; returns (rho, d rho/du as 4 rows).  ``rates``, a list
    of 4, receives the outputs' time derivatives there (vx, vy, vz, yaw rate with the stage's input).
    ``acc_extra[j]``: an optional u-independent acceleration (NED) added at s_j.
    """
    px, py, pz, vx, vy, vz, phi, th, psi = (float(c) for c in x[:9])
    u0, u1, u2, u3 = (float(c) for c in u[:4])
    inv_m = 1.0 / mass_kg
    h2, h6, hh6 = 0.5 * h, h / 6.0, h * h / 6.0
    T = [0.0] * 9
    Sp = [0.0] * 12  # d position_i / d u_c at 4 i + c
    Sv = [0.0] * 12
    n = n_steps
    rho = [0.0] * 4
    J = [None] * 4
    ins = [(b[0] + k[0] * u0, b[1] + k[1] * u1, b[2] + k[2] * u2, b[3] + k[3] * u3) for b, k in zip(base, gain)]
    for step in range(max(n)):
        j = 2 * step
        (F1, p1, q1, r1), g1 = ins[j], gain[j]
        (Fm, pm, qm, rm), gmid = ins[j + 1], gain[j + 1]
        (F4, p4, q4, r4), g4 = ins[j + 2], gain[j + 2]
        k10, k11, k12, K1, a1, A1 = _stage(phi, th, psi, T, F1, p1, q1, r1, inv_m, g, *g1)
        T2 = [t + h2 * k for t, k in zip(T, K1)]
        k20, k21, k22, K2, a2, A2 = _stage(phi + h2 * k10, th + h2 * k11, psi + h2 * k12, T2,
                                           Fm, pm, qm, rm, inv_m, g, *gmid)
        T3 = [t + h2 * k for t, k in zip(T, K2)]
        k30, k31, k32, K3, a3, A3 = _stage(phi + h2 * k20, th + h2 * k21, psi + h2 * k22, T3,
                                           Fm, pm, qm, rm, inv_m, g, *gmid)
        T4 = [t + h * k for t, k in zip(T, K3)]
        k40, k41, k42, K4, a4, A4 = _stage(phi + h * k30, th + h * k31, psi + h * k32, T4,
                                           F4, p4, q4, r4, inv_m, g, *g4)
        if acc_extra is not None:
            e1, em, e4 = acc_extra[j], acc_extra[j + 1], acc_extra[j + 2]
            a1 = (a1[0] + e1[0], a1[1] + e1[1], a1[2] + e1[2])
            a2 = (a2[0] + em[0], a2[1] + em[1], a2[2] + em[2])
            a3 = (a3[0] + em[0], a3[1] + em[1], a3[2] + em[2])
            a4 = (a4[0] + e4[0], a4[1] + e4[1], a4[2] + e4[2])
        px += h * vx + hh6 * (a1[0] + a2[0] + a3[0])
        py += h * vy + hh6 * (a1[1] + a2[1] + a3[1])
        pz += h * vz + hh6 * (a1[2] + a2[2] + a3[2])
        vx += h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0])
        vy += h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1])
        vz += h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2])
        Sp = [s + h * sv + hh6 * (b1 + b2 + b3) for s, sv, b1, b2, b3 in zip(Sp, Sv, A1, A2, A3)]
        Sv = [sv + h6 * (b1 + 2.0 * (b2 + b3) + b4) for sv, b1, b2, b3, b4 in zip(Sv, A1, A2, A3, A4)]
        phi += h6 * (k10 + 2.0 * (k20 + k30) + k40)
        th += h6 * (k11 + 2.0 * (k21 + k31) + k41)
        psi += h6 * (k12 + 2.0 * (k22 + k32) + k42)
        T = [t + h6 * (c1 + 2.0 * (c2 + c3) + c4) for t, c1, c2, c3, c4 in zip(T, K1, K2, K3, K4)]
        done = step + 1
        if done == n[0]:
            rho[0], J[0] = px, Sp[0:4]
        if done == n[1]:
            rho[1], J[1] = py, Sp[4:8]
        if done == n[2]:
            rho[2], J[2] = pz, Sp[8:12]
        if done == n[3]:
            rho[3], J[3] = psi, [0.0, T[6], T[7], T[8]]
        if rates is not None:
            for i in range(4):
                if done == n[i]:
                    rates[i] = (vx, vy, vz, (q4 * math.sin(phi) + r4 * math.cos(phi)) / math.cos(th))[i]
    return rho, J


def solve4(J, e) -> list[float]:
    """Solve the 4x4 system J s = e by Gaussian elimination with partial pivoting.

    Raises ``np.linalg.LinAlgError`` when J is singular (e.g. zero thrust: no
    horizontal authority), so the caller can refuse the step.
    """
    M = [list(J[i]) + [e[i]] for i in range(4)]
    for col in range(4):
        piv = max(range(col, 4), key=lambda i: abs(M[i][col]))
        if abs(M[piv][col]) < 1e-12:
            raise np.linalg.LinAlgError("d rho/du is singular (no control authority at this thrust/attitude)")
        if piv != col:
            M[col], M[piv] = M[piv], M[col]
        inv = 1.0 / M[col][col]
        for i in range(col + 1, 4):
            f = M[i][col] * inv
            if f != 0.0:
                Mi, Mc = M[i], M[col]
                for k in range(col, 5):
                    Mi[k] -= f * Mc[k]
    s = [0.0] * 4
    for i in range(3, -1, -1):
        acc = M[i][4]
        for k in range(i + 1, 4):
            acc -= M[i][k] * s[k]
        s[i] = acc / M[i][i]
    return s
