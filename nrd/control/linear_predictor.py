"""The paper's closed-form linear predictor rho(x, u) = C (A~ x + B~ u + d~).

Derivation of the signs (paper Sec. III-B, eqs. 11-13, re-derived in NED/FRD):
nrd's model (:mod:`nrd.control.model`) is ``v' = g e3 - (F/m) R e3``.  With the
Z-Y-X Euler angles small and yaw 0, ``R e3 ~ (pitch, -roll, 1)``, so

    vx' = -(F/m) pitch ~ -g pitch      (nose down, pitch < 0, accelerates north)
    vy' =  (F/m) roll  ~  g roll       (right wing down, roll > 0, accelerates east)
    vz' =  g - F/m                     (z is down; thrust F > 0 pushes up)
    (roll', pitch', yaw') = (p, q, r)

(first order about hover F = m g).  This is ``x' = A x + B u + c`` with
``c = g e3`` on vz.  The paper writes the same structure in its own axes; the
signs above are nrd's and are tested against the nonlinear model.

The input is held constant over the horizon (zero-order hold), so

    x(t+T) = e^{AT} x + (int_0^T e^{As} ds) (B u + c) = A~ x + B~ u + d~.

A~, B~ and d~ come from ONE matrix exponential (Van Loan's method):

    expm([[A, B, c], [0, 0, 0]] T) = [[A~, B~, d~], [0, I, 0], [0, 0, 1]].

J = d rho / du = C B~ is constant; in closed form

    J = [[0,          0,          -g T^3/6, 0],
         [0,          g T^3/6,    0,        0],
         [-T^2/(2m),  0,          0,        0],
         [0,          0,          0,        T]]

and is inverted once.  At hover (F = m g) the gravity term cancels: the
prediction of a hovering vehicle is its current position.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from nrd.control.model import C_OUTPUT, N_INPUT, N_STATE
from nrd.core.frames import GRAVITY_MPS2

__all__ = ["linear_model", "discretize", "LinearPredictor"]


def linear_model(mass_kg: float, g: float = GRAVITY_MPS2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, c) of the hover linearization in NED/FRD (module docstring)."""
    A = np.zeros((N_STATE, N_STATE))
    A[0, 3] = A[1, 4] = A[2, 5] = 1.0
    A[3, 7] = -g
    A[4, 6] = g
    B = np.zeros((N_STATE, N_INPUT))
    B[5, 0] = -1.0 / mass_kg
    B[6, 1] = B[7, 2] = B[8, 3] = 1.0
    c = np.zeros(N_STATE)
    c[5] = g
    return A, B, c


def discretize(A: np.ndarray, B: np.ndarray, c: np.ndarray, horizon_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A~, B~, d~) for a zero-order-hold input over ``horizon_s`` via one expm (Van Loan)."""
    n, m = B.shape
    M = np.zeros((n + m + 1, n + m + 1))
    M[:n, :n] = A
    M[:n, n : n + m] = B
    M[:n, n + m] = c
    E = expm(M * horizon_s)
    return E[:n, :n], E[:n, n : n + m], E[:n, n + m]


class LinearPredictor:
    """rho(x, u) = C A~ x + C B~ u + C d~ with constant Jacobian J = C B~.

    Evaluation uses only the non-zero entries of C A~ and C B~ (found from the
    matrices themselves, not hand-coded), on plain floats: the 100 Hz hot path.
    """

    kind = "linear"

    def __init__(self, mass_kg: float, horizon_s: float, g: float = GRAVITY_MPS2):
        if not mass_kg > 0.0:
            raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
        if not horizon_s > 0.0:
            raise ValueError(f"horizon_s must be > 0, got {horizon_s}")
        self.mass_kg = float(mass_kg)
        self.horizon_s = float(horizon_s)
        self.g = float(g)
        self.A, self.B, self.c = linear_model(mass_kg, g)
        self.A_tilde, self.B_tilde, self.d_tilde = discretize(self.A, self.B, self.c, horizon_s)
        self.CA = C_OUTPUT @ self.A_tilde
        self.J = C_OUTPUT @ self.B_tilde
        self.Cd = C_OUTPUT @ self.d_tilde
        self.J_inv = np.linalg.inv(self.J)
        self._rows = [
            (
                [(j, float(v)) for j, v in enumerate(self.CA[i]) if v != 0.0],
                [(j, float(v)) for j, v in enumerate(self.J[i]) if v != 0.0],
                float(self.Cd[i]),
            )
            for i in range(4)
        ]
        self._j_inv_rows = [[float(v) for v in row] for row in self.J_inv]

    def predict(self, x, u) -> list[float]:
        """rho(x, u) as a list [px, py, pz, yaw] at t + T (x, u sequences of floats)."""
        out = []
        for ca, cb, d in self._rows:
            s = d
            for j, v in ca:
                s += v * x[j]
            for j, v in cb:
                s += v * u[j]
            out.append(s)
        return out

    def predict_and_solve(self, x, u, r_future, wrap_yaw_error) -> tuple[list[float], list[float], list[float]]:
        """(rho, e, J^-1 e) with e = r(t+T) - rho and the yaw component wrapped."""
        rho = self.predict(x, u)
        e = [r_future[0] - rho[0], r_future[1] - rho[1], r_future[2] - rho[2], wrap_yaw_error(r_future[3] - rho[3])]
        step = [row[0] * e[0] + row[1] * e[1] + row[2] * e[2] + row[3] * e[3] for row in self._j_inv_rows]
        return rho, e, step

    def jacobian(self, x=None, u=None) -> np.ndarray:
        """d rho / du = C B~ (constant)."""
        return self.J.copy()
