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

Heading alignment (beyond the paper's yaw-0 linearization; what the controllers use,
:func:`nrd.control.nr_flow.make_predictor`; the class default is off: the bare yaw-0 model).  With
the Z-Y-X angles, ``R e3 = Rz(yaw) (sin pitch cos roll, -sin roll, cos pitch cos roll)``:
roll and pitch tilt the thrust in the vehicle's HEADING frame, so the coupling
above (vx' = -g pitch, vy' = g roll) holds at any yaw for the horizontal position
and velocity expressed in that frame.  Each prediction therefore rotates p_xy and
v_xy by -yaw (the state's current yaw, x[8]), predicts there, and rotates the
predicted position back: rho_xy = Rz(yaw) rho_h,xy, d rho/du = diag(Rz(yaw), 1, 1) J
and J^-1 e = J_h^-1 diag(Rz(yaw)^T, 1, 1) e.  The heading is held over the horizon
(the yaw the vehicle turns through within T is the model's error, second order
like the small angles).  At yaw 0 (cos 1.0, sin 0.0) every product is by 1.0 or
0.0 and every sum adds 0.0: the numbers are the paper's yaw-0 predictor's bit for
bit (``==``; tested).  Without it (``heading_aligned=False``) a vehicle facing
east or south steers its tilt into the wrong axis and diverges within seconds.
"""

from __future__ import annotations

import math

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

    def __init__(self, mass_kg: float, horizon_s: float, g: float = GRAVITY_MPS2, heading_aligned: bool = False):
        if not mass_kg > 0.0:
            raise ValueError(f"mass_kg must be > 0, got {mass_kg}")
        if not horizon_s > 0.0:
            raise ValueError(f"horizon_s must be > 0, got {horizon_s}")
        self.mass_kg = float(mass_kg)
        self.horizon_s = float(horizon_s)
        self.g = float(g)
        #: predict in the vehicle's heading frame (module docstring); False: the paper's yaw-0 model at every yaw
        #: (the controllers pass True, nrd.control.nr_flow.make_predictor)
        self.heading_aligned = bool(heading_aligned)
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

    def _heading_state(self, x):
        """(cos, sin of the heading the prediction is made in, x with p_xy and v_xy rotated into it by -yaw):
        the state's yaw; (1, 0, x itself) when not aligned."""
        if not self.heading_aligned:
            return 1.0, 0.0, x
        yaw = x[8]
        c, s = math.cos(yaw), math.sin(yaw)
        x0, x1, x3, x4 = x[0], x[1], x[3], x[4]
        return c, s, (c * x0 + s * x1, c * x1 - s * x0, x[2], c * x3 + s * x4, c * x4 - s * x3, x[5], x[6], x[7], x[8])

    def _rows_at(self, x, u) -> list[float]:
        """C A~ x + C B~ u + C d~ on the non-zero entries (x in the prediction's frame)."""
        out = []
        for ca, cb, d in self._rows:
            acc = d
            for j, v in ca:
                acc += v * x[j]
            for j, v in cb:
                acc += v * u[j]
            out.append(acc)
        return out

    def predict(self, x, u) -> list[float]:
        """rho(x, u) as a list [px, py, pz, yaw] at t + T (x, u sequences of floats; NED)."""
        c, s, xh = self._heading_state(x)
        rho = self._rows_at(xh, u)
        rho[0], rho[1] = c * rho[0] - s * rho[1], c * rho[1] + s * rho[0]
        return rho

    def predict_and_solve(self, x, u, r_future, wrap_yaw_error) -> tuple[list[float], list[float], list[float]]:
        """(rho, e, J^-1 e) with e = r(t+T) - rho (NED) and the yaw component wrapped."""
        c, s, xh = self._heading_state(x)
        rho = self._rows_at(xh, u)
        rho[0], rho[1] = c * rho[0] - s * rho[1], c * rho[1] + s * rho[0]
        e = [r_future[0] - rho[0], r_future[1] - rho[1], r_future[2] - rho[2], wrap_yaw_error(r_future[3] - rho[3])]
        eh = (c * e[0] + s * e[1], c * e[1] - s * e[0], e[2], e[3])  # the error in the heading frame
        step = [row[0] * eh[0] + row[1] * eh[1] + row[2] * eh[2] + row[3] * eh[3] for row in self._j_inv_rows]
        return rho, e, step

    def jacobian(self, x=None, u=None) -> np.ndarray:
        """d rho / du: C B~ (constant) rotated into the heading of ``x`` (yaw 0 when ``x`` is None)."""
        if x is None:
            return self.J.copy()
        c, s, _ = self._heading_state(x)
        rot = np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        return rot @ self.J
