"""Linearised closed-loop spectrum of the NR flow at hover (issue #11).  Analysis: docs/stability.md.

Per decoupled channel at hover (small perturbations, barriers inactive):

======== ======== ==========================================  ===========
channel  input    plant chain (NED, FRD)                       output
======== ======== ==========================================  ===========
x        q        theta' = w,  v' = -g k theta - (D/m) v,  x' = v   x
y        p        phi'   = w,  v' = +g k phi   - (D/m) v,  y' = v   y
z        F        v' = -(k/m) w - (D/m) v,  z' = v                 z
yaw      r        psi' = w                                         psi
======== ======== ==========================================  ===========

with k the plant's thrust gain relative to the controller's model (thrust-curve error
x mass ratio m_c/m_p) and w the *applied* input: the command delayed by the plant's dead
time d_p plus an unmodelled delay L (latency the controller is not told about), then a
first-order lag tau_p,  w' = (c(t - d_p - L) - w) / tau_p  (tau_p = 0: w = c(t - d_p - L)).

**Controller** (:class:`nrd.control.nr_plus.NRPlusController`, linearised): at tick k
(t_k = k dt) with the pose fresh,

    rho_k = a . s_k + sum_j W_j hist_j + J u_{k-1},
    u_k   = u_{k-1} + alpha dt (z_k - rho_k) / J,
    z_{k+1} = z_k - dt ki y_k                     (the offset integral, reference at 0)

where s = (position, velocity, angle) of the channel, hist_j the controller's actuator
model's free response at the RK4 grid point s_j (its dead time d_c and lag tau_c and the
commands it sent), W_j = d rho / d u_eff(s_j), J = d rho / du = sum_j W_j G_j with G the
model's step response, a = d rho / d s (drag included).  a, W and J are taken from nrd's
own predictor at hover (:func:`predictor_linearisation`: finite differences of the
implementation, and its exact J); for the zero-lag linear case they are the paper's
J = -g T^3/6 (x), g T^3/6 (y), -T^2/(2m) (z), T (yaw), which the tests check.

**Discretisation** (exact at dt): the plant chain plus lag is integrated in closed form
(matrix exponential, Van Loan) over each tick, split at the instant the delayed command
switches: total delay D = d_p + L = n dt + delta, so on [t_k, t_k + delta) the plant sees
c_{k-n-1} and on [t_k + delta, t_{k+1}) c_{k-n}.  Commands are a shift register; the
controller's actuator model is the same construction with (d_c, tau_c) -- the sub-sample
remainder is exact, no approximation.  The closed-loop state is

    X = [plant chain, w_p, w_c, c_{k-1} .. c_{k-N}, z],   X_{k+1} = F X_k,

and the loop is (locally) stable iff the spectral radius of F is below 1.  The slowest
mode's envelope grows as rho(F)^(t/dt): ``growth_per_s = ln rho / dt``.

**Results** (docs/stability.md; ``python3 -m nrd.bench.stability_sim``): predicted and simulated
envelope growth agree in sign everywhere and to 0.15 /s near the boundary.  x/y delay margin
(unmodelled delay to rho = 1) of nr-plus on x500v2_paper: 48 ms at T 0.3 s (SIH's lag: 26 ms), 78 /
105 / 136 / 199 ms at 0.4 / 0.5 / 0.6 / 0.8 s.  The issue-#11 rule (every one-factor case of the
robustness matrix decays at >= 0.5 /s and x/y tolerate >= 120 ms) gave T = 0.6 s; on real PX4 SITL 0.3 s tracked
3-5x better and is the default since issue #24, its margin on PX4's real loops 20-28 ms (docs/stability.md
section 7), transients handed to the large-error ladder's 0.6 s and 1.15 s rungs.  Large
errors: the barrier stays inactive while the Newton fixed point u + J^-1 e fits the box, i.e. a
predicted error below |J| q_max (0.026 m at 0.3 s, 0.23 m at 0.6 s, 0.58 m at 0.8 s); beyond it
nr-plus blends in a long flow (:meth:`nrd.control.nr_plus.NRPlusController._schedule`) whose horizon
is the time the rate box needs to level the largest tilt (:func:`nrd.control.stopping.untilt_time_s`,
1.14 s -> 1.15 s), stable at every frozen blend weight (``closed_loop_matrix(..., blend=...)``).

With ``disturbance_observer_radps > 0`` X gains the observer's v_hat and d_hat on the channel's axis
(:mod:`nrd.control.disturbance`, x/y/z) and the plant an unknown constant acceleration d as an input,
X_{k+1} = F X_k + G d (:func:`disturbance_input`); the fixed point (:func:`disturbance_steady_state`) has d_hat = d
and zero position error on every horizon, with the offset integral on or frozen (docs/stability.md section 9).

Functions: :func:`closed_loop_matrix`, :func:`spectral_radius` (NRConfig fields such as alpha,
horizon_s, actuator_dead_s / actuator_tau_s -- the controller's lag -- as keyword overrides; the
plant's lag in :class:`PlantLag`), :func:`stability_margin`
(1 - rho(F) worst over a set of plants), :func:`stable_horizon_range`,
:func:`max_extra_delay`.  Pure: numbers in, numbers out.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Iterable, Optional, Sequence

import numpy as np
from scipy.linalg import expm

from nrd.control.nr_flow import NRConfig, hover_input
from nrd.core.frames import GRAVITY_MPS2

__all__ = ["CHANNELS", "PlantLag", "Linearisation", "predictor_linearisation", "hist_weights",
           "closed_loop_matrix", "spectral_radius", "growth_per_s", "stability_margin", "stable_horizon_range",
           "max_extra_delay", "nominal_plant_lag", "robustness_plants", "closed_loop_layout", "disturbance_input",
           "disturbance_steady_state"]

#: channel name -> (input index in u = [F, p, q, r], output index in y = [x, y, z, yaw])
CHANNELS = {"x": (2, 0), "y": (1, 1), "z": (0, 2), "yaw": (3, 3)}
_EPS = 1e-9


@dataclass(frozen=True)
class PlantLag:
    """The plant of one analysis (per channel [thrust, p, q, r] where 4-vectors)."""

    dead_s: tuple[float, float, float, float]
    tau_s: tuple[float, float, float, float]
    drag_n_per_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mass_kg: Optional[float] = None  #: None: the controller's
    thrust_gain: float = 1.0  #: thrust produced / thrust sent (thrust-curve error)
    rate_gain: float = 1.0  #: x/y only: the rate loop's gain (a rate loop stronger than its lag model)


def nominal_plant_lag(cfg: NRConfig, **over) -> PlantLag:
    """The plant ``cfg`` believes in (its lag, drag, mass)."""
    p = PlantLag(tuple(cfg.actuator_dead_s), tuple(cfg.actuator_tau_s), tuple(cfg.drag_n_per_mps), cfg.mass_kg)
    return dataclasses.replace(p, **over)


@dataclass(frozen=True)
class Linearisation:
    """rho_c ~ a . (pos, vel, angle) + sum_j W[j] hist_j + J u_c around hover, for one channel."""

    a: np.ndarray  #: d rho / d (pos, vel, angle) (yaw: (angle,); z: (pos, vel))
    W: np.ndarray  #: d rho / d u_eff(s_j) on the grid
    J: float
    grid: tuple[float, ...]
    gain: np.ndarray  #: G(s_j), the model's step response on the grid
    lagged: bool  #: the controller models the actuator (history response used)
    horizon_s: float
    d_gain: float = 0.0  #: d rho / d d_hat: the disturbance observer's acceleration added on the grid (T^2 / 2)


def _state_index(channel: str) -> list[int]:
    return {"x": [0, 3, 7], "y": [1, 4, 6], "z": [2, 5], "yaw": [8]}[channel]


def predictor_linearisation(cfg: NRConfig, channel: str, paper: bool = False, fd_step: float = 1e-6) -> Linearisation:
    """a, W, J of ``cfg``'s controller at hover, from nrd's own code (central differences; J exact).

    ``paper``: the paper's :class:`nrd.control.nr_flow.NRController` (held input: W = 0, J its Jacobian).
    """
    ui, yi = CHANNELS[channel]
    x0 = [0.0, 0.0, -1.25, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    u0 = list(hover_input(cfg))
    idx = _state_index(channel)
    if paper:
        from nrd.control.nr_flow import make_predictor

        pred = make_predictor(cfg)

        def rho_x(x):
            return pred.predict(x, u0)[yi]

        a = np.array([_cdiff(rho_x, x0, i, fd_step) for i in idx])
        J = float(pred.jacobian(x0, u0)[yi][ui])
        return Linearisation(a, np.zeros(0), J, (), np.zeros(0), False, cfg.horizon_s)
    from nrd.control.nr_plus import NRPlusController

    ctl = NRPlusController(cfg)
    pred, grid = ctl.predictor, ctl.grid
    n = len(grid)
    gain = [list(g) for g in ctl.gain]
    lagged = bool(cfg.lag_compensation)
    # the equilibrium's effective input: u0 everywhere (hist_j + G_j u0 with lag, base 0 + 1 u0 without)
    if lagged:
        base0 = [[u0[c] * (1.0 - gain[j][c]) for c in range(4)] for j in range(n)]
    else:
        base0 = [[0.0] * 4 for _ in range(n)]
    V0 = np.zeros((n, 3))

    def rho(x, base, u=u0):
        acc = ctl._drag(x, V0) if ctl.drag else None
        return pred.predict_with_jacobian(x, u, base, gain, acc)[0][yi]

    a = np.array([_cdiff(lambda x: rho(x, base0), x0, i, fd_step) for i in idx])
    W = np.zeros(n)
    for j in range(n):
        def f(v, j=j):
            b = [row[:] for row in base0]
            b[j][ui] = v
            return rho(x0, b)
        W[j] = (f(base0[j][ui] + fd_step) - f(base0[j][ui] - fd_step)) / (2 * fd_step)
    acc0 = ctl._drag(x0, V0) if ctl.drag else None
    J = float(pred.predict_with_jacobian(x0, u0, base0, gain, acc0)[1][yi][ui])
    d_gain = 0.0
    if yi < 3:  # d_hat on every grid point, as NRPlusController._solve adds it to the drag (or alone)
        acc_base = acc0 if acc0 is not None else [[0.0, 0.0, 0.0] for _ in range(n)]

        def rho_d(v):
            acc = [list(row) for row in acc_base]
            for row in acc:
                row[yi] += v
            return pred.predict_with_jacobian(x0, u0, base0, gain, acc)[0][yi]
        d_gain = (rho_d(fd_step) - rho_d(-fd_step)) / (2 * fd_step)
    return Linearisation(a, W, J, tuple(grid), np.array([g[ui] for g in gain]), lagged,
                         float(ctl.horizons_s[yi]), float(d_gain))


def _cdiff(f, x0, i, h):
    up, dn = list(x0), list(x0)
    up[i] += h
    dn[i] -= h
    return (f(up) - f(dn)) / (2 * h)


# ------------------------------------------------------------------ the actuator models as linear maps


def _lag_weights(w, c, span, tau):
    """Weights of w after ``span`` s of w' = (c - w)/tau (w, c weight vectors)."""
    if span <= 0.0:
        return w
    if tau <= 0.0:
        return c.copy()
    e = math.exp(-span / tau)
    return w * e + c * (1.0 - e)


def hist_weights(grid: Sequence[float], dead_s: float, tau_s: float, dt: float, n_reg: int) -> np.ndarray:
    """H (len(grid) x (1 + n_reg)): hist(s_j) = H[j] . [w_c(t_k), c_{k-1}, .., c_{k-n_reg}].

    :meth:`nrd.control.actuator_lag.ActuatorModel.history_response` for commands sent every dt
    (command c_{k-i} acts from t_k - i dt + d): the recorded response for s <= d, then its free
    decay w(d) exp(-(s - d)/tau) (0 without lag).
    """
    m = 1 + n_reg
    basis = np.eye(m)
    i_active = max(1, math.ceil(dead_s / dt - _EPS))
    if i_active > n_reg:
        raise ValueError(f"register of {n_reg} commands too short for a dead time of {dead_s} s")
    # events in (0, d): command i (1 <= i < i_active) takes over at d - i dt
    events = sorted((dead_s - i * dt, i) for i in range(1, i_active))

    def advance(to):
        w, active, t = basis[0].copy(), basis[i_active].copy(), 0.0
        for te, i in events:
            if te >= to:
                break
            w = _lag_weights(w, active, te - t, tau_s)
            t, active = te, basis[i].copy()
        return _lag_weights(w, active, to - t, tau_s)

    H = np.zeros((len(grid), m))
    w_d = None
    for j, s in enumerate(grid):
        if s <= dead_s:
            H[j] = advance(s)
        else:
            if w_d is None:
                w_d = advance(dead_s)
            H[j] = w_d * math.exp(-(s - dead_s) / tau_s) if tau_s > 0.0 else 0.0
    return H


def _chain(channel: str, g: float, k: float, mass: float, drag_per_kg: float, tau: float):
    """(A, B, out, names) of the plant chain with the lag state last (when tau > 0); B is the command's column."""
    if channel in ("x", "y"):
        sgn = -1.0 if channel == "x" else 1.0
        A = np.zeros((3, 3))  # pos, vel, angle
        A[0, 1] = 1.0
        A[1, 1] = -drag_per_kg
        A[1, 2] = sgn * g * k
        b_in = np.array([0.0, 0.0, 1.0])
    elif channel == "z":
        A = np.zeros((2, 2))
        A[0, 1] = 1.0
        A[1, 1] = -drag_per_kg
        b_in = np.array([0.0, -k / mass])
    else:
        A = np.zeros((1, 1))
        b_in = np.array([1.0])
    n = A.shape[0]
    if tau > 0.0:
        Af = np.zeros((n + 1, n + 1))
        Af[:n, :n] = A
        Af[:n, n] = b_in
        Af[n, n] = -1.0 / tau
        Bf = np.zeros(n + 1)
        Bf[n] = 1.0 / tau
        return Af, Bf, n
    return A, b_in, n


def _zoh(A, B, h):
    """(e^{A h}, int_0^h e^{A s} ds B) by one Van Loan exponential."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A * h
    M[:n, n] = B * h
    E = expm(M)
    return E[:n, :n], E[:n, n]


def _delayed_step(A, B, dt, delay):
    """(Phi, {register index: column}) of one tick with the command delayed by ``delay``: exact, the
    command switching inside the tick at delta = delay - n dt (register index 0 = this tick's command)."""
    n = int(math.floor(delay / dt + _EPS))
    delta = delay - n * dt
    if delta < _EPS * dt:
        delta = 0.0
    Phi, G_full = _zoh(A, B, dt)
    if delta == 0.0:
        return Phi, {n: G_full}
    E1, G1 = _zoh(A, B, delta)
    E2, G2 = _zoh(A, B, dt - delta)
    return Phi, {n + 1: E2 @ G1, n: G2}


def closed_loop_matrix(cfg: NRConfig, channel: str, plant: Optional[PlantLag] = None, extra_delay_s: float = 0.0,
                       dt: float = 0.01, paper: bool = False, lin: Optional[Linearisation] = None,
                       blend: Optional[tuple[Linearisation, float]] = None) -> np.ndarray:
    """F with X_{k+1} = F X_k for ``channel`` (module docstring).  ``plant`` default: what cfg believes.

    ``blend = (lin_long, lam)``: the large-error schedule frozen at weight lam, the flow's direction
    (1 - lam) e/J + lam e_long/J_long (both flows share u, the actuator model and z)."""
    ui, yi = CHANNELS[channel]
    g = float(getattr(cfg, "gravity_mps2", GRAVITY_MPS2))
    plant = plant or nominal_plant_lag(cfg)
    lin = lin or predictor_linearisation(cfg, channel, paper=paper)
    alpha = float(cfg.alpha[ui])
    ki = float(cfg.offset_ki_per_s[yi]) if not paper else 0.0
    w_est = float(getattr(cfg, "thrust_gain_radps", 0.0)) if not paper else 0.0
    w_obs = _observer_bandwidth(cfg, channel, paper)
    m_c = cfg.mass_kg
    A, B, n_chain, k_total = _plant_chain(cfg, channel, plant, g, w_est)
    n_plant = A.shape[0]
    D_p = plant.dead_s[ui] + extra_delay_s
    d_c, tau_c = (cfg.actuator_dead_s[ui], cfg.actuator_tau_s[ui]) if lin.lagged else (0.0, 0.0)
    n_reg = max(int(math.floor(D_p / dt + _EPS)) + 2, math.ceil(d_c / dt - _EPS) + 2, 2)
    estimator = w_est > 0.0 and channel == "z"
    lay = _layout(n_plant, n_reg, ki > 0.0, estimator, w_obs > 0.0)
    ip, iw, ir, iz, N = slice(0, n_plant), lay["w_c"], lay["register"], lay.get("integral"), lay["size"]
    if estimator:
        i_sent, i_vh, i_kh = lay["sent"], lay["v_hat"], lay["k_hat"]
    F = np.zeros((N, N))
    if w_obs > 0.0:  # (v_hat, d_hat)_{k+1}: updated before the prediction, which uses the new d_hat
        i_ov, i_od = lay["obs_v_hat"], lay["d_hat"]
        F[i_ov: i_od + 1] = _observer_rows(cfg, channel, N, iw if lin.lagged else ir, i_ov, i_od, w_obs, g, dt)
    # --- the controller's command u_k as a row over X_k
    urow = np.zeros(N)
    urow[ir] = 1.0
    flows = [(lin, 1.0)] if blend is None else [(lin, 1.0 - blend[1]), (blend[0], blend[1])]
    for ln, weight in flows:
        rho = np.zeros(N)
        if w_obs > 0.0:  # every rung predicts with the one d_hat (NRPlusController._d_shared)
            rho += ln.d_gain * F[i_od]
        rho[: n_chain] = ln.a  # plant chain states are (pos, vel, angle) in the linearisation's order
        if ln.lagged:
            H = hist_weights(ln.grid, d_c, tau_c, dt, n_reg)
            wh = ln.W @ H  # over [w_c, c_{k-1}, ..]
            rho[iw] += wh[0]
            rho[ir: ir + n_reg] += wh[1:]
        rho[ir] += ln.J  # J u_{k-1}
        e = -rho
        if iz is not None:
            e[iz] += 1.0
        urow += weight * alpha * dt * e / ln.J
    # --- next state
    # register after this tick: [u_k, c_{k-1}, .., c_{k-n_reg+1}] as rows over X_k
    reg_new = np.zeros((n_reg, N))
    reg_new[0] = urow
    for i in range(1, n_reg):
        reg_new[i, ir + i - 1] = 1.0
    F[ir: ir + n_reg] = reg_new
    plant_reg = reg_new
    if estimator:
        F[i_vh: i_kh + 1] = _thrust_gain_rows(cfg, N, iw if lin.lagged else ir, i_vh, i_kh, k_total, w_est, g, dt)
        # F_k = u_k / k_hat_{k+1}, linearised at (u0, k_total): du / k - (m_c g / k^2) dk_hat
        plant_reg = np.zeros((n_reg, N))
        plant_reg[0] = urow / k_total - (m_c * g / k_total ** 2) * F[i_kh]
        for i in range(1, n_reg):
            plant_reg[i, i_sent + i - 1] = 1.0
        F[i_sent: i_sent + n_reg] = plant_reg
    Phi, cols = _delayed_step(A, B, dt, D_p)
    F[ip, ip] = Phi
    for idx, col in cols.items():
        F[ip] += np.outer(col, plant_reg[idx])
    # controller's actuator model over the tick (its commands act d_c after they are sent)
    if lin.lagged:
        if tau_c > 0.0:
            a_c = np.array([[-1.0 / tau_c]])
            b_c = np.array([1.0 / tau_c])
            ph, cc = _delayed_step(a_c, b_c, dt, d_c)
            F[iw, iw] = ph[0, 0]
            for idx, col in cc.items():
                F[iw] += col[0] * reg_new[idx]
        else:  # w_c(t_{k+1}) = the command active then
            i_active = max(0, math.ceil(d_c / dt - _EPS) - 1)
            F[iw] = reg_new[i_active]
    if iz is not None:
        F[iz, iz] = 1.0
        F[iz, 0] = -dt * ki  # measured position error (reference 0)
    return F


def _plant_chain(cfg: NRConfig, channel: str, plant: PlantLag, g: float, w_est: float):
    """(A, B, n_chain, k_total) of ``plant``'s chain for ``channel`` (:func:`_chain`), k_total the plant's thrust
    gain relative to the model's (thrust curve x m_c / m_p)."""
    ui, yi = CHANNELS[channel]
    m_p = plant.mass_kg or cfg.mass_kg
    k_total = plant.thrust_gain * cfg.mass_kg / m_p  # the estimator's k: plant acceleration per model newton / model's
    if channel in ("x", "y"):
        # tilt gain g k_total / (controller's g); with the estimator at its equilibrium k_hat = k_total the thrust
        # sent balances the plant's weight and the controller's u is m_c g: the ratio is 1 (module docstring)
        k_gain = plant.rate_gain * (1.0 if w_est > 0.0 else k_total)
    else:
        k_gain = plant.thrust_gain
    drag = plant.drag_n_per_mps[min(yi, 2)] / m_p if channel != "yaw" else 0.0
    return (*_chain(channel, g, k_gain, m_p, drag, plant.tau_s[ui]), k_total)


def _observer_bandwidth(cfg: NRConfig, channel: str, paper: bool = False) -> float:
    """The disturbance observer's w (rad/s) in ``channel``'s loop (0: none; yaw has none)."""
    if paper or channel == "yaw":
        return 0.0
    return float(getattr(cfg, "disturbance_observer_radps", 0.0))


def _layout(n_plant: int, n_reg: int, integral: bool, estimator: bool, observer: bool = False) -> dict:
    """Indices of X: plant chain [0, n_plant), w_c, the command register (first index), the integral, with the
    thrust-gain estimator the register of the thrust sent, v_hat_z and k_hat, and with the disturbance observer its
    v_hat and d_hat on the channel's axis (deviations from the equilibrium)."""
    lay = {"w_c": n_plant, "register": n_plant + 1}
    n = n_plant + 1 + n_reg
    if integral:
        lay["integral"], n = n, n + 1
    if estimator:
        lay["sent"], lay["v_hat"], lay["k_hat"], n = n, n + n_reg, n + n_reg + 1, n + n_reg + 2
    if observer:
        lay["obs_v_hat"], lay["d_hat"], n = n, n + 1, n + 2
    lay["size"] = n
    return lay


def _observer_rows(cfg: NRConfig, channel: str, N: int, iw: int, i_vh: int, i_dh: int, w: float, g: float,
                   dt: float) -> np.ndarray:
    """Rows of (v_hat, d_hat)_{k+1} over X_k: :class:`nrd.control.disturbance.DisturbanceObserver` on ``channel``'s
    axis linearised at hover (forward Euler, as the code; its box on d_hat inactive), with the measured velocity v,
    attitude and the thrust the controller's actuator model applies at the pose time (index ``iw``):

        v_hat' = v_hat + dt (a_m + d_hat + l1 (v - v_hat)),   d_hat' = d_hat + dt l2 (v - v_hat),   l1 = 2 w, l2 = w^2
        a_m = -g theta - (D_c/m_c) v  (x; +g phi in y: F/m_c = g at hover),   a_m = -w_c / m_c - (D_c/m_c) v  (z)
    """
    rows = np.zeros((2, N))
    _, yi = CHANNELS[channel]
    iv = 1  # chain (pos, vel[, angle][, w_p]): the measured velocity
    l1, l2 = 2.0 * w, w * w
    d_c = cfg.drag_n_per_mps[yi] / cfg.mass_kg
    rows[0, i_vh] = 1.0 - dt * l1
    rows[0, i_dh] = dt
    rows[0, iv] += dt * (l1 - d_c)
    if channel == "z":
        rows[0, iw] -= dt / cfg.mass_kg
    else:
        rows[0, 2] += dt * (-g if channel == "x" else g)
    rows[1, i_dh] = 1.0
    rows[1, iv] += dt * l2
    rows[1, i_vh] -= dt * l2
    return rows


def disturbance_input(cfg: NRConfig, channel: str, plant: Optional[PlantLag] = None, extra_delay_s: float = 0.0,
                      dt: float = 0.01) -> np.ndarray:
    """G with X_{k+1} = F X_k + G d for a constant acceleration d (m/s^2, NED, on ``channel``'s axis) the plant has
    and no model contains (wind, a pull): the velocity's column of the chain, int_0^dt e^{A s} ds e_v, zero elsewhere
    (:func:`closed_loop_matrix`'s X)."""
    if channel == "yaw":
        raise ValueError("the disturbance observer has no yaw channel (an acceleration in x, y or z)")
    g = float(getattr(cfg, "gravity_mps2", GRAVITY_MPS2))
    plant = plant or nominal_plant_lag(cfg)
    A, _, _, _ = _plant_chain(cfg, channel, plant, g, float(getattr(cfg, "thrust_gain_radps", 0.0)))
    e_v = np.zeros(A.shape[0])
    e_v[1] = 1.0
    G = np.zeros(closed_loop_layout(cfg, channel, plant, extra_delay_s, dt)["size"])
    G[: A.shape[0]] = _zoh(A, e_v, dt)[1]
    return G


def disturbance_steady_state(cfg: NRConfig, channel: str, d_mps2: float, plant: Optional[PlantLag] = None,
                             extra_delay_s: float = 0.0, dt: float = 0.01,
                             lin: Optional[Linearisation] = None) -> dict:
    """The fixed point X* = (I - F)^-1 G d of the linear loop under a constant disturbance ``d_mps2``: position error
    (m, X*[0]; the reference is 0), d_hat (None without the observer), the offset integral (None without it) and
    rho(F) (the fixed point attracts iff < 1).  Closed form: docs/stability.md section 9."""
    plant = plant or nominal_plant_lag(cfg)
    F = closed_loop_matrix(cfg, channel, plant, extra_delay_s, dt, lin=lin)
    G = disturbance_input(cfg, channel, plant, extra_delay_s, dt)
    X = np.linalg.solve(np.eye(len(G)) - F, G * d_mps2)
    lay = closed_loop_layout(cfg, channel, plant, extra_delay_s, dt)
    return {"position_m": float(X[0]), "d_hat": float(X[lay["d_hat"]]) if "d_hat" in lay else None,
            "integral_m": float(X[lay["integral"]]) if "integral" in lay else None,
            "rho": float(np.max(np.abs(np.linalg.eigvals(F))))}


def closed_loop_layout(cfg: NRConfig, channel: str, plant: Optional[PlantLag] = None, extra_delay_s: float = 0.0,
                       dt: float = 0.01) -> dict:
    """Where each state sits in :func:`closed_loop_matrix`'s X (keys: w_c, register, integral, sent, v_hat, k_hat,
    obs_v_hat, d_hat, size, n_reg; the plant chain (pos, vel[, angle], lag state) first)."""
    plant = plant or nominal_plant_lag(cfg)
    ui, yi = CHANNELS[channel]
    D_p = plant.dead_s[ui] + extra_delay_s
    d_c = cfg.actuator_dead_s[ui] if cfg.lag_compensation else 0.0
    n_reg = max(int(math.floor(D_p / dt + _EPS)) + 2, math.ceil(d_c / dt - _EPS) + 2, 2)
    n_plant = {"x": 3, "y": 3, "z": 2, "yaw": 1}[channel] + (1 if plant.tau_s[ui] > 0.0 else 0)
    est = channel == "z" and getattr(cfg, "thrust_gain_radps", 0.0) > 0.0
    obs = _observer_bandwidth(cfg, channel) > 0.0
    return {**_layout(n_plant, n_reg, cfg.offset_ki_per_s[yi] > 0.0, est, obs), "n_reg": n_reg}


def _thrust_gain_rows(cfg: NRConfig, N: int, iw: int, i_vh: int, i_kh: int, k: float, w: float,
                      g: float, dt: float) -> np.ndarray:
    """Rows of (v_hat_z, k_hat)_{k+1} over X_k: :class:`nrd.control.thrust_gain.ThrustGainEstimator` linearised at
    hover, b = e3, k_hat = k.  The thrust it is given is the controller's actuator model's u (index ``iw``: w_c, or
    the last command without the lag model) over k_hat, so
    k_hat F / m = w_c / m_c exactly and F / m = g / k at the equilibrium (forward Euler, as the code):

        v_hat' = v_hat + dt (-w_c / m_c - (D_c / m_c) v + l1 (v - v_hat)),   k_hat' = k_hat - dt gamma (g / k) (v - v_hat)
    """
    rows = np.zeros((2, N))
    iv = 1  # chain (pos, vel[, w_p]): the measured velocity
    l1, gamma = 2.0 * w, w * w / (g * g)
    d_c = cfg.drag_n_per_mps[2] / cfg.mass_kg
    rows[0, i_vh] = 1.0 - dt * l1
    rows[0, iv] += dt * (l1 - d_c)
    rows[0, iw] -= dt / cfg.mass_kg
    rows[1, i_kh] = 1.0
    rows[1, iv] -= dt * gamma * g / k
    rows[1, i_vh] += dt * gamma * g / k
    return rows


def spectral_radius(cfg: NRConfig, channel: str, plant: Optional[PlantLag] = None, extra_delay_s: float = 0.0,
                    dt: float = 0.01, paper: bool = False, **over) -> float:
    """rho(F) of :func:`closed_loop_matrix`; ``over``: NRConfig fields to replace first (e.g. horizon_s=0.5).

    The offset integral (ki > 0) adds an eigenvalue near 1 - ki dt on the position channels; it is
    part of the spectrum (the loop must also be stable with it)."""
    if over:
        cfg = dataclasses.replace(cfg, **over)
    F = closed_loop_matrix(cfg, channel, plant, extra_delay_s, dt, paper)
    return float(np.max(np.abs(np.linalg.eigvals(F))))


def growth_per_s(cfg: NRConfig, channel: str, plant: Optional[PlantLag] = None, extra_delay_s: float = 0.0,
                 dt: float = 0.01, paper: bool = False, **over) -> float:
    """ln rho(F) / dt: the slowest mode's envelope rate (1/s; > 0 diverges)."""
    return math.log(spectral_radius(cfg, channel, plant, extra_delay_s, dt, paper, **over)) / dt


def robustness_plants(cfg: NRConfig, lag_factors=(0.5, 1.0, 2.0), drag_factors=(0.0, 1.0, 3.0),
                      mass_factors=(0.8, 1.0, 1.2), thrust_factors=(0.85, 1.0, 1.15)) -> list[tuple[str, PlantLag]]:
    """The issue's matrix as one-factor-at-a-time plants: dead time and lag each x0.5 / x2 (all channels
    together), drag x0 / x3, mass +-20 %, thrust curve +-15 %."""
    base = nominal_plant_lag(cfg)
    out = [("nominal", base)]
    for f in lag_factors:
        if f != 1.0:
            out.append((f"dead x{f:g}", dataclasses.replace(base, dead_s=tuple(f * v for v in base.dead_s))))
            out.append((f"tau x{f:g}", dataclasses.replace(base, tau_s=tuple(f * v for v in base.tau_s))))
            out.append((f"lag x{f:g}", dataclasses.replace(base, dead_s=tuple(f * v for v in base.dead_s),
                                                          tau_s=tuple(f * v for v in base.tau_s))))
    for f in drag_factors:
        if f != 1.0:
            out.append((f"drag x{f:g}", dataclasses.replace(base, drag_n_per_mps=tuple(f * v for v in base.drag_n_per_mps))))
    for f in mass_factors:
        if f != 1.0:
            out.append((f"mass x{f:g}", dataclasses.replace(base, mass_kg=f * cfg.mass_kg)))
    for f in thrust_factors:
        if f != 1.0:
            out.append((f"thrust x{f:g}", dataclasses.replace(base, thrust_gain=f)))
    return out


def stability_margin(cfg: NRConfig, channels: Iterable[str] = ("x", "y", "z", "yaw"),
                     plants: Optional[Sequence[tuple[str, PlantLag]]] = None,
                     extra_delays_s: Sequence[float] = (0.0,), dt: float = 0.01, paper: bool = False):
    """(1 - max rho(F), the worst (channel, plant, delay)) over the set; > 0: every case is stable."""
    plants = plants if plants is not None else [("nominal", nominal_plant_lag(cfg))]
    worst, where = -math.inf, None
    for ch in channels:
        lin = predictor_linearisation(cfg, ch, paper=paper)
        for name, p in plants:
            for L in extra_delays_s:
                F = closed_loop_matrix(cfg, ch, p, L, dt, paper, lin=lin)
                r = float(np.max(np.abs(np.linalg.eigvals(F))))
                if r > worst:
                    worst, where = r, (ch, name, L)
    return 1.0 - worst, where


def stable_horizon_range(cfg: NRConfig, channel: str, horizons_s: Sequence[float], plant: Optional[PlantLag] = None,
                         extra_delay_s: float = 0.0, dt: float = 0.01, paper: bool = False):
    """[(T, rho)] and the stable horizons (rho < 1) among ``horizons_s``."""
    rows = []
    for T in horizons_s:
        c = dataclasses.replace(cfg, horizon_s=float(T))
        rows.append((float(T), spectral_radius(c, channel, plant, extra_delay_s, dt, paper)))
    return rows, [T for T, r in rows if r < 1.0]


def max_extra_delay(cfg: NRConfig, channel: str, plant: Optional[PlantLag] = None, dt: float = 0.01,
                    hi_s: float = 0.3, tol_s: float = 5e-4, paper: bool = False) -> float:
    """The smallest unmodelled delay (s) at which rho(F) reaches 1 (bisection; hi_s if none below it)."""
    lin = predictor_linearisation(cfg, channel, paper=paper)

    def rad(L):
        return float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(cfg, channel, plant, L, dt, paper, lin=lin)))))

    if rad(0.0) >= 1.0:
        return 0.0
    lo, hi = 0.0, hi_s
    if rad(hi) < 1.0:
        return hi_s
    while hi - lo > tol_s:
        mid = 0.5 * (lo + hi)
        if rad(mid) < 1.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
