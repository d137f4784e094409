"""The prediction model shared by nrd's predictors and barrier functions.

State, input and output layout (paper Sec. III, in nrd's frames):

* state  ``x = [px, py, pz, vx, vy, vz, roll, pitch, yaw]`` -- position and
  velocity in NED (m, m/s), Z-Y-X Euler angles of body FRD in NED (rad);
* input  ``u = [thrust_n, p, q, r]`` -- collective thrust, a positive magnitude in
  newtons acting along -body z, and body rates FRD (rad/s);
* output ``y = C x = [px, py, pz, yaw]``.

Point-mass-with-attitude dynamics (NED, z down, gravity +g along z):

    p' = v
    v' = g e3 - (F / m) R(roll, pitch, yaw) e3          (thrust along -body z)
    (roll', pitch', yaw')^T = W(roll, pitch) (p, q, r)^T (Z-Y-X kinematics)

with ``R e3`` and ``W`` from :mod:`nrd.core.frames`.
"""

from __future__ import annotations

import math

import numpy as np

from nrd.core.frames import GRAVITY_MPS2, body_z_ned_from_euler, euler_rates_from_body_rates_matrix

__all__ = ["N_STATE", "N_INPUT", "N_OUTPUT", "C_OUTPUT", "point_mass_dynamics", "point_mass_jacobians"]

N_STATE = 9
N_INPUT = 4
N_OUTPUT = 4

#: y = C x selects (px, py, pz, yaw) (paper appendix, matrix C).
C_OUTPUT = np.zeros((N_OUTPUT, N_STATE))
C_OUTPUT[0, 0] = C_OUTPUT[1, 1] = C_OUTPUT[2, 2] = C_OUTPUT[3, 8] = 1.0


def point_mass_dynamics(x, u, mass_kg: float, g: float = GRAVITY_MPS2) -> np.ndarray:
    """x' = f(x, u) of the point-mass-with-attitude model (module docstring)."""
    x = np.asarray(x, dtype=float)
    thrust_n, p, q, r = (float(c) for c in u)
    roll, pitch, yaw = float(x[6]), float(x[7]), float(x[8])
    acc = np.array([0.0, 0.0, g]) - (thrust_n / mass_kg) * body_z_ned_from_euler(roll, pitch, yaw)
    euler_rates = euler_rates_from_body_rates_matrix(roll, pitch) @ np.array([p, q, r])
    return np.concatenate([x[3:6], acc, euler_rates])


def point_mass_jacobians(x, u, mass_kg: float, g: float = GRAVITY_MPS2) -> tuple[np.ndarray, np.ndarray]:
    """(df/dx (9x9), df/du (9x4)) of :func:`point_mass_dynamics`, in closed form."""
    thrust_n, p, q, r = (float(c) for c in u)
    phi, th, psi = float(x[6]), float(x[7]), float(x[8])
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(th), math.sin(th)
    cp, sp = math.cos(psi), math.sin(psi)
    z = body_z_ned_from_euler(phi, th, psi)
    dz = np.array(
        [
            [-cp * st * sf + sp * cf, cp * ct * cf, -sp * st * cf + cp * sf],
            [-sp * st * sf - cp * cf, sp * ct * cf, cp * st * cf + sp * sf],
            [-ct * sf, -st * cf, 0.0],
        ]
    )
    a1 = q * sf + r * cf
    a2 = q * cf - r * sf
    fx = np.zeros((N_STATE, N_STATE))
    fx[0:3, 3:6] = np.eye(3)
    fx[3:6, 6:9] = -(thrust_n / mass_kg) * dz
    fx[6, 6] = a2 * st / ct
    fx[6, 7] = a1 / (ct * ct)
    fx[7, 6] = -a1
    fx[8, 6] = a2 / ct
    fx[8, 7] = a1 * st / (ct * ct)
    fu = np.zeros((N_STATE, N_INPUT))
    fu[3:6, 0] = -z / mass_kg
    fu[6:9, 1:4] = euler_rates_from_body_rates_matrix(phi, th)
    return fx, fu
