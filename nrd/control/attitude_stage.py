"""One RK4 stage of the point-mass-with-attitude model with its input tangents (plain floats, no I/O).

The model is :mod:`nrd.control.model`: Euler angles (Z-Y-X) driven by the body rates through W(phi, theta),
acceleration -F/m times the body z axis plus gravity.  Shared by the plain-Python predictor
(:func:`nrd.control.nonlinear_predictor.rk4_outputs`) and, compiled by numba as is, by its kernel
(:func:`nrd.control.kernels.predict_solve`): the same stage on both paths.
"""

from __future__ import annotations

import math

__all__ = ["rk4_stage"]


def rk4_stage(phi, th, psi, T, F, p, q, r, inv_m, g, gF=1.0, gp=1.0, gq=1.0, gr=1.0):
    """Attitude rate k, its tangent K, acceleration a and its tangent A at one RK4 stage.

    T[3 i + j] = d angle_i / d rate_j.  Returns (k0, k1, k2, K(9), a(3), A(12)) with
    A[4 i + c] = d a_i / d u_c, c over (F, p, q, r).  (gF, gp, gq, gr) = d u_stage / d u
    per channel (1 for a held input; the input-profile predictor passes its lag gains).
    """
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(th), math.cos(th)
    sp, cp = math.sin(psi), math.cos(psi)
    sec = 1.0 / ct
    tt = st * sec
    a1 = q * sf + r * cf
    a2 = q * cf - r * sf
    # Euler rates W(phi, theta) (p, q, r) and their partials wrt (phi, theta)
    k0 = p + a1 * tt
    k1 = a2
    k2 = a1 * sec
    g00, g01 = a2 * tt, a1 * sec * sec
    g10 = -a1
    g20, g21 = a2 * sec, a1 * tt * sec
    w01, w02 = sf * tt, cf * tt
    w21, w22 = sf * sec, cf * sec
    T0, T1, T2, T3, T4, T5 = T[0], T[1], T[2], T[3], T[4], T[5]
    K = (
        g00 * T0 + g01 * T3 + gp,
        g00 * T1 + g01 * T4 + w01 * gq,
        g00 * T2 + g01 * T5 + w02 * gr,
        g10 * T0,
        g10 * T1 + cf * gq,
        g10 * T2 - sf * gr,
        g20 * T0 + g21 * T3,
        g20 * T1 + g21 * T4 + w21 * gq,
        g20 * T2 + g21 * T5 + w22 * gr,
    )
    # body z axis in NED and its partials wrt (phi, theta, psi)
    stcf = st * cf
    z0 = cp * stcf + sp * sf
    z1 = sp * stcf - cp * sf
    z2 = ct * cf
    dz0f, dz1f, dz2f = -cp * st * sf + sp * cf, -sp * st * sf - cp * cf, -ct * sf
    dz0t, dz1t, dz2t = cp * ct * cf, sp * ct * cf, -stcf
    dz0p, dz1p = -z1, z0
    Fm = F * inv_m
    a = (-Fm * z0, -Fm * z1, g - Fm * z2)
    gm = gF * inv_m
    T6, T7, T8 = T[6], T[7], T[8]
    A = (
        -z0 * gm,
        -Fm * (dz0f * T0 + dz0t * T3 + dz0p * T6),
        -Fm * (dz0f * T1 + dz0t * T4 + dz0p * T7),
        -Fm * (dz0f * T2 + dz0t * T5 + dz0p * T8),
        -z1 * gm,
        -Fm * (dz1f * T0 + dz1t * T3 + dz1p * T6),
        -Fm * (dz1f * T1 + dz1t * T4 + dz1p * T7),
        -Fm * (dz1f * T2 + dz1t * T5 + dz1p * T8),
        -z2 * gm,
        -Fm * (dz2f * T0 + dz2t * T3),
        -Fm * (dz2f * T1 + dz2t * T4),
        -Fm * (dz2f * T2 + dz2t * T5),
    )
    return k0, k1, k2, K, a, A
