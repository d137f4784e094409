"""The nonlinear predictor's RK4 and its Newton solve as one array kernel, written for numba (issue #27).

The same equations as :func:`nrd.control.nonlinear_predictor.rk4_outputs` followed by
:func:`nrd.control.nonlinear_predictor.solve4` (the reference path, plain floats): RK4 of the
point-mass-with-attitude model under stage inputs ``base[j] + gain[j] * u`` at s_j = j h / 2, the exact
forward sensitivities S = dx/du through every stage, output i after ``n_steps[i]`` steps, then
e = target - rho (yaw wrapped into [-pi, pi)) and J^-1 e by Gaussian elimination with partial pivoting.
Written on flat float64 arrays, no allocation inside the loop, and compiled by numba at import: import it
only through :mod:`nrd.control.compiled`, which decides whether numba is used and where its cache lives
(``NUMBA_CACHE_DIR``, set before numba's import; no cache when it is unset).  ``predict_solve.py_func`` is
the uncompiled function.

Beside it, two of nr-plus's estimators per pose: :func:`rate_lag_step` (:mod:`nrd.control.rate_lag`, to 1e-12:
exp's last bit), :func:`observer_step` (:mod:`nrd.control.disturbance`) and :func:`thrust_gain_step`
(:mod:`nrd.control.thrust_gain`), the last two the same expressions in the same order; and the actuator model's
per-tick operations on arrays (``act_*``: :class:`nrd.control.actuator_lag.CompiledActuatorModel`), the plain-Python
model's operations in its order, bit for bit.

Not bit for bit the reference: the two evaluate the same expressions in a different order in a few places
(the extra acceleration is added per stage), so they agree to rounding (tests/unit/test_compiled_kernels.py:
1e-9 relative over randomised states and inputs).
"""

from __future__ import annotations

import math
import os

import numba
import numpy as np

from nrd.control.attitude_stage import rk4_stage

__all__ = ["predict_solve", "rung_solve", "propagate", "rate_lag_step", "observer_step", "thrust_gain_step",
           "act_command", "act_move", "act_peek", "act_applied_at", "act_applied_many"]

_TWO_PI = 2.0 * math.pi
_CACHE = bool(os.environ.get("NUMBA_CACHE_DIR"))


#: the reference path's stage (nrd.control.attitude_stage.rk4_stage: plain floats in, tuples out), compiled as is
_stage = numba.njit(cache=_CACHE)(rk4_stage)


@numba.njit(cache=_CACHE)
def predict_solve(x, u, base, gain, h, n_steps, inv_m, g, acc, target, out):
    """rho, e and J^-1 e of the profile predictor (module docstring) into ``out`` (13 float64):
    out[0:4] rho, out[4:8] e, out[8:12] the Newton step, out[12] 1.0 when J is singular (no step then).

    ``x`` (9), ``u`` (4), ``base`` and ``gain`` (2 max(n) + 1, 4), ``n_steps`` (4, int64), ``acc``
    (2 max(n) + 1, 3: the u-independent extra acceleration, zeros for none), ``target`` (4), all float64."""
    px, py, pz, vx, vy, vz, phi, th, psi = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8]
    u0, u1, u2, u3 = u[0], u[1], u[2], u[3]
    h2, h6, hh6 = 0.5 * h, h / 6.0, h * h / 6.0
    T = np.zeros(9)
    Ts = np.zeros(9)
    Sp = np.zeros(12)
    Sv = np.zeros(12)
    b1, b2, b3, b4 = np.empty(3), np.empty(3), np.empty(3), np.empty(3)  # the stages' accelerations + acc
    J = np.zeros((4, 5))
    n_max = max(n_steps[0], n_steps[1], n_steps[2], n_steps[3])
    for step in range(n_max):
        j = 2 * step
        F1 = base[j, 0] + gain[j, 0] * u0
        p1 = base[j, 1] + gain[j, 1] * u1
        q1 = base[j, 2] + gain[j, 2] * u2
        r1 = base[j, 3] + gain[j, 3] * u3
        Fm = base[j + 1, 0] + gain[j + 1, 0] * u0
        pm = base[j + 1, 1] + gain[j + 1, 1] * u1
        qm = base[j + 1, 2] + gain[j + 1, 2] * u2
        rm = base[j + 1, 3] + gain[j + 1, 3] * u3
        F4 = base[j + 2, 0] + gain[j + 2, 0] * u0
        p4 = base[j + 2, 1] + gain[j + 2, 1] * u1
        q4 = base[j + 2, 2] + gain[j + 2, 2] * u2
        r4 = base[j + 2, 3] + gain[j + 2, 3] * u3
        k10, k11, k12, K1, a1, A1 = _stage(phi, th, psi, T, F1, p1, q1, r1, inv_m, g,
                                           gain[j, 0], gain[j, 1], gain[j, 2], gain[j, 3])
        for i in range(9):
            Ts[i] = T[i] + h2 * K1[i]
        k20, k21, k22, K2, a2, A2 = _stage(phi + h2 * k10, th + h2 * k11, psi + h2 * k12, Ts, Fm, pm, qm, rm,
                                           inv_m, g, gain[j + 1, 0], gain[j + 1, 1], gain[j + 1, 2], gain[j + 1, 3])
        for i in range(9):
            Ts[i] = T[i] + h2 * K2[i]
        k30, k31, k32, K3, a3, A3 = _stage(phi + h2 * k20, th + h2 * k21, psi + h2 * k22, Ts, Fm, pm, qm, rm,
                                           inv_m, g, gain[j + 1, 0], gain[j + 1, 1], gain[j + 1, 2], gain[j + 1, 3])
        for i in range(9):
            Ts[i] = T[i] + h * K3[i]
        k40, k41, k42, K4, a4, A4 = _stage(phi + h * k30, th + h * k31, psi + h * k32, Ts, F4, p4, q4, r4,
                                           inv_m, g, gain[j + 2, 0], gain[j + 2, 1], gain[j + 2, 2], gain[j + 2, 3])
        for i in range(3):
            b1[i] = a1[i] + acc[j, i]
            b2[i] = a2[i] + acc[j + 1, i]
            b3[i] = a3[i] + acc[j + 1, i]
            b4[i] = a4[i] + acc[j + 2, i]
        px += h * vx + hh6 * (b1[0] + b2[0] + b3[0])
        py += h * vy + hh6 * (b1[1] + b2[1] + b3[1])
        pz += h * vz + hh6 * (b1[2] + b2[2] + b3[2])
        vx += h6 * (b1[0] + 2.0 * (b2[0] + b3[0]) + b4[0])
        vy += h6 * (b1[1] + 2.0 * (b2[1] + b3[1]) + b4[1])
        vz += h6 * (b1[2] + 2.0 * (b2[2] + b3[2]) + b4[2])
        for i in range(12):
            Sp[i] += h * Sv[i] + hh6 * (A1[i] + A2[i] + A3[i])
            Sv[i] += h6 * (A1[i] + 2.0 * (A2[i] + A3[i]) + A4[i])
        phi += h6 * (k10 + 2.0 * (k20 + k30) + k40)
        th += h6 * (k11 + 2.0 * (k21 + k31) + k41)
        psi += h6 * (k12 + 2.0 * (k22 + k32) + k42)
        for i in range(9):
            T[i] += h6 * (K1[i] + 2.0 * (K2[i] + K3[i]) + K4[i])
        done = step + 1
        if done == n_steps[0]:
            out[0] = px
            for c in range(4):
                J[0, c] = Sp[c]
        if done == n_steps[1]:
            out[1] = py
            for c in range(4):
                J[1, c] = Sp[4 + c]
        if done == n_steps[2]:
            out[2] = pz
            for c in range(4):
                J[2, c] = Sp[8 + c]
        if done == n_steps[3]:
            out[3] = psi
            J[3, 0] = 0.0
            J[3, 1], J[3, 2], J[3, 3] = T[6], T[7], T[8]
    for i in range(3):
        out[4 + i] = target[i] - out[i]
    w = (target[3] - out[3] + math.pi) % _TWO_PI - math.pi  # nrd.core.frames.wrap_pi
    out[7] = -math.pi if w >= math.pi else w
    for i in range(4):
        J[i, 4] = out[4 + i]
    out[12] = 0.0
    for col in range(4):  # Gaussian elimination with partial pivoting (nonlinear_predictor.solve4)
        piv = col
        best = abs(J[col, col])
        for i in range(col + 1, 4):
            if abs(J[i, col]) > best:
                piv, best = i, abs(J[i, col])
        if best < 1e-12:
            out[12] = 1.0
            return out
        if piv != col:
            for k in range(5):
                J[col, k], J[piv, k] = J[piv, k], J[col, k]
        inv = 1.0 / J[col, col]
        for i in range(col + 1, 4):
            f = J[i, col] * inv
            if f != 0.0:
                for k in range(col, 5):
                    J[i, k] -= f * J[col, k]
    for i in range(3, -1, -1):
        s = J[i, 4]
        for k in range(i + 1, 4):
            s -= J[i, k] * out[8 + k]
        out[8 + i] = s / J[i, i]
    return out


@numba.njit(cache=_CACHE)
def _lag(w, c, s, tau):
    """:func:`nrd.control.actuator_lag._lag`: w after s of w' = (c - w) / tau."""
    if s <= 0.0:
        return w
    if tau <= 0.0:
        return c
    return c + (w - c) * math.exp(-s / tau)


@numba.njit(cache=_CACHE)
def _advance(w, t0, t1, tau, active, te, cc, count):
    """:meth:`nrd.control.actuator_lag.ActuatorModel._advance` on one channel's commands (te, cc)[:count]."""
    t = t0
    for k in range(count):
        if te[k] <= t0:
            active = cc[k]
        elif te[k] >= t1:
            break
        else:
            w = _lag(w, active, te[k] - t, tau)
            t, active = te[k], cc[k]
    return _lag(w, active, t1 - t, tau)


@numba.njit(cache=_CACHE)
def _interp(tab, k0, grid_ref, t, col):
    """:meth:`nrd.control.reference_inputs.ReferenceInputs.rows_at`, one column at one time."""
    t = max(t, 0.0)
    f = t / grid_ref
    k = math.floor(f)
    i = int(k) - k0
    w = f - k
    return tab[i, col] * (1.0 - w) + tab[i + 1, col] * w


@numba.njit(cache=_CACHE)
def rung_solve(x, u, t_a, dt, tab, k0, grid_ref, delayed, lead, grid, before_dead, lo, hi, profile, scale,
               lag, lag_maps, dead, tau, w0, active, te, cc, count, drag, has_drag, dist, has_dist,
               gain, h, n_steps, inv_m, g, target, out):
    """One rung of nr-plus's flow (:meth:`nrd.control.nr_plus.NRPlusController._solve` after the latency
    compensation) into ``out`` (17): out[0:13] as :func:`predict_solve`, out[13:17] the profile's slope u_ref'.

    The reference rows (u_ref at t_a + ``delayed``, t_a + ``lead``, t_a + lead + dt; v_ref at t_a + ``grid``) from
    the table ``tab`` (row 0 at grid index ``k0``, step ``grid_ref``); the profile Delta (``profile``; ``scale``
    or clip into [lo, hi]; 0 where ``before_dead``); the effective input base = the actuator's free response
    (``lag``: w0 at t_a, ``active`` commands and the pending ones (te, cc)[:count] per channel, ``dead``, ``tau``)
    + the lagged profile (``lag_maps``), else Delta; the drag -(D/m)(v - v_ref(t_a) + v_ref(t_a + s)) and the
    disturbance ``dist`` as the extra acceleration; then :func:`predict_solve`."""
    n = grid.shape[0]
    U = np.empty((n + 2, 4))
    delta = np.zeros((n, 4))
    ff = np.zeros(4)
    if profile:
        for ch in range(4):
            for j in range(n):
                U[j, ch] = _interp(tab, k0, grid_ref, t_a + delayed[j, ch], ch)
            U[n, ch] = _interp(tab, k0, grid_ref, t_a + lead[ch], ch)
            U[n + 1, ch] = _interp(tab, k0, grid_ref, (t_a + lead[ch]) + dt, ch)
        for ch in range(4):
            if scale:
                k = 1.0
                for j in range(n):
                    d = U[j, ch] - U[n, ch]
                    if d > 0.0:
                        k = min(k, (hi[ch] - u[ch]) / d)
                    elif d < 0.0:
                        k = min(k, (lo[ch] - u[ch]) / d)
                k = min(max(k, 0.0), 1.0)
                for j in range(n):
                    delta[j, ch] = (U[j, ch] - U[n, ch]) * k
            else:
                for j in range(n):
                    delta[j, ch] = min(max(u[ch] + (U[j, ch] - U[n, ch]), lo[ch]), hi[ch]) - u[ch]
            for j in range(n):
                if before_dead[j, ch]:
                    delta[j, ch] = 0.0
            ff[ch] = (min(max((u[ch] + U[n + 1, ch]) - U[n, ch], lo[ch]), hi[ch]) - u[ch]) / dt
    base = np.zeros((n, 4))
    if lag:
        for ch in range(4):
            d, ta = dead[ch], tau[ch]
            w, t = w0[ch], t_a
            have_wd = False
            w_d = 0.0
            for j in range(n):
                s = grid[j]
                if s <= d:
                    t1 = t_a + s
                    if t1 > t:
                        w = _advance(w, t, t1, ta, active[ch], te[ch], cc[ch], count[ch])
                        t = t1
                    base[j, ch] = w
                else:
                    if not have_wd:
                        w_d = _advance(w, t, t_a + d, ta, active[ch], te[ch], cc[ch], count[ch]) \
                            if t_a + d > t else w
                        have_wd = True
                    base[j, ch] = w_d * math.exp(-(s - d) / ta) if ta > 0.0 else 0.0
            if profile:
                for j in range(n):
                    acc_j = 0.0
                    for k in range(n):
                        acc_j += lag_maps[ch, j, k] * delta[k, ch]
                    base[j, ch] += acc_j
    elif profile:
        for j in range(n):
            for ch in range(4):
                base[j, ch] = delta[j, ch]
    acc = np.zeros((n, 3))
    if has_drag:
        for i in range(3):
            v0 = x[3 + i] - _interp(tab, k0, grid_ref, t_a + grid[0], 4 + i)
            for j in range(n):
                acc[j, i] = -drag[i] * (v0 + _interp(tab, k0, grid_ref, t_a + grid[j], 4 + i))
    if has_dist:
        for j in range(n):
            for i in range(3):
                acc[j, i] += dist[i]
    predict_solve(x, u, base, gain, h, n_steps, inv_m, g, acc, target, out)
    for ch in range(4):
        out[13 + ch] = ff[ch]
    return out


@numba.njit(cache=_CACHE)
def _point_mass(s, F, p, q, r, mass_kg, g, out):
    """:func:`nrd.control.nr_plus.propagate_state`'s model derivative (nrd.control.model) into ``out`` (9)."""
    a = F / mass_kg
    ph, th, psi = s[6], s[7], s[8]
    sf, cf, st, ct, sp, cp = math.sin(ph), math.cos(ph), math.sin(th), math.cos(th), math.sin(psi), math.cos(psi)
    w = q * sf + r * cf
    out[0], out[1], out[2] = s[3], s[4], s[5]
    out[3] = -a * (cp * st * cf + sp * sf)
    out[4] = -a * (sp * st * cf - cp * sf)
    out[5] = g - a * ct * cf
    out[6] = p + w * st / ct
    out[7] = q * cf - r * sf
    out[8] = w / ct


@numba.njit(cache=_CACHE)
def propagate(x, inputs, h, n, mass_kg, g, out):
    """:func:`nrd.control.nr_plus.propagate_state` (RK4, ``n`` steps of ``h``) with the input given at the
    stages' times: ``inputs[2 k]`` at k h, ``inputs[2 k + 1]`` at (k + 0.5) h (9 -> ``out``)."""
    for i in range(9):
        out[i] = x[i]
    k1, k2, k3, k4, s = np.empty(9), np.empty(9), np.empty(9), np.empty(9), np.empty(9)
    for k in range(n):
        u0, um, ue = inputs[2 * k], inputs[2 * k + 1], inputs[2 * k + 2]
        _point_mass(out, u0[0], u0[1], u0[2], u0[3], mass_kg, g, k1)
        for i in range(9):
            s[i] = out[i] + 0.5 * h * k1[i]
        _point_mass(s, um[0], um[1], um[2], um[3], mass_kg, g, k2)
        for i in range(9):
            s[i] = out[i] + 0.5 * h * k2[i]
        _point_mass(s, um[0], um[1], um[2], um[3], mass_kg, g, k3)
        for i in range(9):
            s[i] = out[i] + h * k3[i]
        _point_mass(s, ue[0], ue[1], ue[2], ue[3], mass_kg, g, k4)
        for i in range(9):
            out[i] = out[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return out


@numba.njit(cache=_CACHE)
def rate_lag_step(w, w_lp, cost, inv_tau, t0, t1, cmds, n_p, n_q, act_p, act_q, m_hp_p, m_hp_q, a_hp, a_c,
                  nominal):
    """One pose of :meth:`nrd.control.rate_lag.RateLagEstimator.update` after its checks, in place: every
    candidate's rate ``w`` (K, 2) from t0 to t1 through the commands taking over in (t0, t1] (``cmds`` = their
    times and values for p, then for q: te_p[n_p], c_p[n_p], te_q[n_q], c_q[n_q]; ``act_p``/``act_q`` active at
    t0), w <- c + (w - c) exp((t - te) / tau) per stretch; then the low-pass ``w_lp`` (gain a_hp), the residual
    r = (m_hp_p, m_hp_q) - (w - w_lp) and the cost low-pass (gain a_c) of r_p^2 + r_q^2.  Returns the nominal
    candidate's (w - w_lp)_p^2 + (w - w_lp)_q^2 (the excitation's sample).  The same expressions as the numpy
    path, element by element."""
    K = w.shape[0]
    for i in range(2):
        off = 0 if i == 0 else 2 * n_p
        n = n_p if i == 0 else n_q
        a0 = act_p if i == 0 else act_q
        for j in range(K):
            it = inv_tau[j, i]
            wj = w[j, i]
            t = t0
            a = a0
            for k in range(n):
                te = cmds[off + k]
                if te > t:
                    wj = a + (wj - a) * math.exp((t - te) * it)
                    t = te
                a = cmds[off + n + k]
            if t1 > t:
                wj = a + (wj - a) * math.exp((t - t1) * it)
            w[j, i] = wj
    ex = 0.0
    for j in range(K):
        w_lp[j, 0] += a_hp * (w[j, 0] - w_lp[j, 0])
        w_lp[j, 1] += a_hp * (w[j, 1] - w_lp[j, 1])
        h0 = w[j, 0] - w_lp[j, 0]
        h1 = w[j, 1] - w_lp[j, 1]
        r0 = m_hp_p - h0
        r1 = m_hp_q - h1
        cost[j] += a_c * ((r0 * r0 + r1 * r1) - cost[j])
        if j == nominal:
            ex = h0 * h0 + h1 * h1
    return ex


@numba.njit(cache=_CACHE)
def _box_rate(u, d, lo, hi, ge):
    """:func:`nrd.control.barriers.box_limited_rate` on one channel with alpha 1 and gamma 1/dt (ge)."""
    hi_rate = ge * (hi - u)
    lo_rate = ge * (lo - u)
    return hi_rate if d > hi_rate else (lo_rate if d < lo_rate else d)


@numba.njit(cache=_CACHE)
def observer_step(st, par, v0, v1, v2, roll, pitch, yaw, thrust_n, dt, adapt_drag):
    """One measurement of :meth:`nrd.control.disturbance.DisturbanceObserver.update` after its first one, in place:
    ``st`` (12) = v_hat, d_hat, dD, D/m (3 each, NED); ``par`` (18) = l1, l2, limit, 1/m, g, the three axes (1.0 on),
    gamma_D, the model's D (3), dD's bounds lo (3) and hi (3).  The same expressions in the same order as the
    plain-Python method (its box barrier: gamma 1/dt, alpha 1)."""
    l1, l2, lim, inv_m, g, gamma_d = par[0], par[1], par[2], par[3], par[4], par[8]
    sf, cf, s_t, ct, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch), \
        math.sin(yaw), math.cos(yaw)
    a = thrust_n * inv_m
    z0, z1, z2 = cp * s_t * cf + sp * sf, sp * s_t * cf - cp * sf, ct * cf
    am0 = -a * z0 - st[9] * v0
    am1 = -a * z1 - st[10] * v1
    am2 = g - a * z2 - st[11] * v2
    e0, e1, e2 = v0 - st[0], v1 - st[1], v2 - st[2]
    st[0] = st[0] + dt * (am0 + st[3] + l1 * e0)
    st[1] = st[1] + dt * (am1 + st[4] + l1 * e1)
    st[2] = st[2] + dt * (am2 + st[5] + l1 * e2)
    gamma = 1.0 / dt
    cap = 1.0 / (1.0 * dt)
    ge = cap if gamma > cap else gamma
    v = (v0, v1, v2)
    e = (e0, e1, e2)
    for i in range(3):
        rate = l2 * e[i] if par[5 + i] != 0.0 else 0.0
        st[3 + i] = st[3 + i] + dt * _box_rate(st[3 + i], rate, -lim, lim, ge)
    if gamma_d > 0.0 and adapt_drag:
        for i in range(3):
            rate_d = -gamma_d * v[i] * inv_m * e[i] if par[5 + i] != 0.0 else 0.0
            lo, hi = par[12 + i], par[15 + i]
            x = st[6 + i] + dt * _box_rate(st[6 + i], rate_d, lo, hi, ge)
            st[6 + i] = min(max(x, lo), hi)
        for i in range(3):
            st[9 + i] = (par[9 + i] + st[6 + i]) * inv_m


@numba.njit(cache=_CACHE)
def thrust_gain_step(v2, roll, pitch, thrust_n, dt, vh2, k_hat, inv_m, g, drag2, l1, gamma, limit):
    """One adapting measurement of :meth:`nrd.control.thrust_gain.ThrustGainEstimator.update` after its first one:
    (v_hat_z, k_hat) from the vertical velocity ``v2``, the attitude, the thrust sent and the previous pair; the same
    expressions in the same order as the plain-Python method (b_z = cos(pitch) cos(roll); its box barrier: gamma
    1/dt, alpha 1)."""
    bz = math.cos(pitch) * math.cos(roll)
    f = thrust_n * inv_m
    e = v2 - vh2
    a = g - k_hat * f * bz - drag2 * v2
    vh2 = vh2 + dt * (a + l1 * e)
    rate = -gamma * f * bz * e
    lo, hi = 1.0 - limit, 1.0 + limit
    gamma_b = 1.0 / dt
    cap = 1.0 / (1.0 * dt)
    ge = cap if gamma_b > cap else gamma_b
    k = k_hat + dt * _box_rate(k_hat, rate, lo, hi, ge)
    return vh2, min(max(k, lo), hi)


# --- nr-plus's actuator model on arrays (nrd.control.actuator_lag.CompiledActuatorModel) -----------------------------
# st = (t, w0..w3); per channel the recorded commands (hte, hc)[ch, :hn[ch]], entry 0 the active one; the states
# passed through in a ring (pt, pw) of capacity P, pm = (oldest index, count).  The same operations in the same
# order as the plain-Python ActuatorModel (deques), so the same floats.


@numba.njit(cache=_CACHE)
def act_command(hte, hc, hn, dead, t_a, c):
    """:meth:`nrd.control.actuator_lag.ActuatorModel.command`: per channel the commands stamped at or after
    t_a + d dropped (never the active one), then (t_a + d, c) appended.  False (nothing changed) when a channel
    is full."""
    cap = hte.shape[1]
    for ch in range(4):
        te = t_a + dead[ch]
        n = hn[ch]
        while n > 1 and hte[ch, n - 1] >= te:
            n -= 1
        if n >= cap:
            return False
    for ch in range(4):
        te = t_a + dead[ch]
        n = hn[ch]
        while n > 1 and hte[ch, n - 1] >= te:
            n -= 1
        hte[ch, n] = te
        hc[ch, n] = c[ch]
        hn[ch] = n + 1
    return True


@numba.njit(cache=_CACHE)
def act_peek(st, hte, hc, hn, tau, t, out):
    """:meth:`nrd.control.actuator_lag.ActuatorModel.peek`: w(t) for t at or after the model's time, into ``out``."""
    t0 = st[0]
    if t <= t0 or t0 == -math.inf:
        for ch in range(4):
            out[ch] = st[1 + ch]
        return
    for ch in range(4):
        out[ch] = _advance(st[1 + ch], t0, t, tau[ch], hc[ch, 0], hte[ch, 1:], hc[ch, 1:], hn[ch] - 1)


@numba.njit(cache=_CACHE)
def act_move(st, hte, hc, hn, tau, pt, pw, pm, t, w_in, use_w):
    """:meth:`nrd.control.actuator_lag.ActuatorModel.applied` for t after the model's (finite) time: w(t)
    (``w_in`` when ``use_w``: the kept peek of t), the state moved to t and kept in the ring (the oldest dropped
    when full), and each channel's commands before t dropped but the one active at t."""
    t0 = st[0]
    for ch in range(4):
        if use_w:
            st[1 + ch] = w_in[ch]
        else:
            st[1 + ch] = _advance(st[1 + ch], t0, t, tau[ch], hc[ch, 0], hte[ch, 1:], hc[ch, 1:], hn[ch] - 1)
    st[0] = t
    cap = pt.shape[0]
    start, count = pm[0], pm[1]
    i = (start + count) % cap
    if count == cap:
        pm[0] = (start + 1) % cap
    else:
        pm[1] = count + 1
    pt[i] = t
    for ch in range(4):
        pw[i, ch] = st[1 + ch]
    for ch in range(4):
        n = hn[ch]
        k = 0
        while n - k > 1 and hte[ch, k + 1] <= t:
            k += 1
        if k > 0:
            for j in range(n - k):
                hte[ch, j] = hte[ch, j + k]
                hc[ch, j] = hc[ch, j + k]
            hn[ch] = n - k


@numba.njit(cache=_CACHE)
def act_applied_at(st, hte, hc, hn, tau, pt, pw, pm, t, out):
    """:meth:`nrd.control.actuator_lag.ActuatorModel._applied_at`: w(t) at any t into ``out``: :func:`act_peek`
    from the model's time on (or with no state kept), before it linear between the two kept states around t (the
    one at or before it when nothing is later), the oldest one before them all."""
    count = pm[1]
    if t >= st[0] or count == 0:
        act_peek(st, hte, hc, hn, tau, t, out)
        return
    cap = pt.shape[0]
    start = pm[0]
    later_t = st[0]
    later = -1  # -1: the model's own state
    for k in range(count - 1, -1, -1):
        i = (start + k) % cap
        tk = pt[i]
        if tk <= t:
            if later_t <= tk:
                for ch in range(4):
                    out[ch] = pw[i, ch]
                return
            f = (t - tk) / (later_t - tk)
            for ch in range(4):
                b = st[1 + ch] if later < 0 else pw[later, ch]
                a = pw[i, ch]
                out[ch] = a + f * (b - a)
            return
        later_t, later = tk, i
    for ch in range(4):
        out[ch] = pw[start, ch]


@numba.njit(cache=_CACHE)
def act_applied_many(st, hte, hc, hn, tau, pt, pw, pm, times, out):
    """:func:`act_applied_at` at each of ``times`` into the rows of ``out`` (len(times), 4)."""
    for k in range(times.shape[0]):
        act_applied_at(st, hte, hc, hn, tau, pt, pw, pm, times[k], out[k])
