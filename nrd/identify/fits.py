"""Model fits with 95 % confidence intervals, numbers in and numbers out (numpy / scipy, no I/O).

Least squares throughout.  Linear models: the t intervals of ordinary least squares
(Seber & Lee 2003, ch. 5; Draper & Smith 1998, ch. 1-3).  The lag models of
:func:`fit_lag` are nonlinear in their time constants: they are fitted by an exhaustive
grid over the nonlinear parameters with the linear ones (gain, offset) in closed form,
and each interval is the projection of the F-test joint confidence region

    SSE(beta) <= SSE_min (1 + p / (n - p) F(p, n - p, 0.95))

(Bates & Watts 1988, sec. 2.3 and 6.1; Seber & Wild 1989, sec. 5.2).  Being the shadow
of a p-dimensional region, these intervals are simultaneous, so each one alone covers
its parameter with at least 95 % (conservative).  Model choice is by BIC,
n ln(SSE / n) + p ln n (Schwarz 1978).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, stats

__all__ = [
    "DEAD_GRID_S",
    "TAU_GRID_S",
    "WN_GRID_RADPS",
    "ZETA_GRID",
    "SOPDT_DEAD_MARGIN_S",
    "Estimate",
    "Fit",
    "check_quality",
    "effective_mass",
    "fit_drag",
    "fit_gain_through_origin",
    "fit_lag",
    "fit_lag_pair",
    "fit_linear",
    "fit_mean",
    "hover_thrust_scale",
]

_NAN = float("nan")
#: location parameters: their relative CI is not a quality measure (check_quality skips them)
_LOCATION = ("offset", "intercept", "bias_mps2")


@dataclass(frozen=True)
class Estimate:
    """A fitted number with its 95 % confidence interval [lo, hi]."""

    value: float
    lo: float
    hi: float
    unit: str = ""

    def to_dict(self) -> dict:
        """{'value', 'lo', 'hi', 'unit'}."""
        return {"value": self.value, "lo": self.lo, "hi": self.hi, "unit": self.unit}


@dataclass(frozen=True)
class Fit:
    """A fitted model: its parameters, r2 = 1 - SSE/SST, nrmse = rms residual / (max - min)
    of the response, n samples, BIC, and ``problem`` (why it is not usable) or None."""

    model: str
    params: dict[str, Estimate] = field(default_factory=dict)
    r2: float = _NAN
    nrmse: float = _NAN
    n: int = 0
    bic: float = _NAN
    problem: str | None = None

    def to_dict(self) -> dict:
        """{'model', 'params': {name: Estimate.to_dict()}, 'r2', 'nrmse', 'n', 'bic', 'problem'}."""
        return {"model": self.model, "params": {k: e.to_dict() for k, e in self.params.items()},
                "r2": self.r2, "nrmse": self.nrmse, "n": self.n, "bic": self.bic, "problem": self.problem}


def _bic(sse: float, n: int, p: int) -> float:
    if n <= 0:
        return _NAN
    return float(n * math.log(max(sse, 1e-300) / n) + p * math.log(n))


def _stats(y: np.ndarray, sse: float) -> tuple[float, float]:
    """(r2, nrmse) of residual sum of squares ``sse`` against response ``y``."""
    sst = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - sse / sst if sst > 0 else (1.0 if sse <= 0 else _NAN)
    span = float(y.max() - y.min())
    nrmse = math.sqrt(max(sse, 0.0) / y.size) / span if span > 0 else (0.0 if sse <= 0 else _NAN)
    return float(r2), float(nrmse)


def _failed(model: str, n: int, problem: str, names: tuple[str, ...] = (), units: tuple[str, ...] = ()) -> Fit:
    units = units or ("",) * len(names)
    return Fit(model, {k: Estimate(_NAN, _NAN, _NAN, u) for k, u in zip(names, units)}, _NAN, _NAN, n, _NAN, problem)


# --- linear least squares ---------------------------------------------------------------------------


def fit_gain_through_origin(x, y, *, unit: str = "") -> Fit:
    """y = k x.  k = sum(x y) / sum(x^2); CI k +- t(0.975, n-1) s / sqrt(sum x^2), s^2 = SSE / (n - 1)
    (regression through the origin, Draper & Smith 1998, sec. 3.5).  params: 'gain'."""
    x = np.asarray(x, float).ravel()
    y = np.asarray(y, float).ravel()
    n = x.size
    if n < 2:
        return _failed("gain", n, f"too few samples ({n}, need 2)", ("gain",), (unit,))
    sxx = float(x @ x)
    if sxx == 0.0:
        return _failed("gain", n, "not excited: x is all zero", ("gain",), (unit,))
    k = float(x @ y) / sxx
    r = y - k * x
    sse = float(r @ r)
    half = stats.t.ppf(0.975, n - 1) * math.sqrt(sse / (n - 1) / sxx)
    r2, nrmse = _stats(y, sse)
    return Fit("gain", {"gain": Estimate(k, k - half, k + half, unit)}, r2, nrmse, n, _bic(sse, n, 1))


def _ols_line(x: np.ndarray, y: np.ndarray):
    """(a, b, half_a, half_b, sse) of y = a + b x, t(0.975, n-2) half-widths."""
    n = x.size
    xm, ym = x.mean(), y.mean()
    sxx = float(np.sum((x - xm) ** 2))
    b = float(np.sum((x - xm) * (y - ym))) / sxx
    a = float(ym - b * xm)
    r = y - a - b * x
    sse = float(r @ r)
    s2 = sse / (n - 2)
    q = stats.t.ppf(0.975, n - 2)
    return a, b, q * math.sqrt(s2 * (1.0 / n + xm * xm / sxx)), q * math.sqrt(s2 / sxx), sse


def fit_linear(x, y) -> Fit:
    """y = a + b x by OLS; CIs a, b +- t(0.975, n-2) se with se^2 = s^2 (X'X)^-1_ii, s^2 = SSE / (n - 2)
    (Seber & Lee 2003, sec. 5.1).  params: 'intercept', 'slope'."""
    x = np.asarray(x, float).ravel()
    y = np.asarray(y, float).ravel()
    n = x.size
    names = ("intercept", "slope")
    if n < 3:
        return _failed("linear", n, f"too few samples ({n}, need 3)", names)
    if float(np.ptp(x)) == 0.0:
        return _failed("linear", n, "not excited: x is constant", names)
    a, b, ha, hb, sse = _ols_line(x, y)
    r2, nrmse = _stats(y, sse)
    return Fit("linear", {"intercept": Estimate(a, a - ha, a + ha), "slope": Estimate(b, b - hb, b + hb)},
               r2, nrmse, n, _bic(sse, n, 2))


def fit_mean(y, *, block: int = 10, unit: str = "") -> Fit:
    """A level y = mu.  mu = mean of the means of consecutive blocks of ``block`` samples (the
    incomplete last block dropped); CI mu +- t(0.975, B-1) sd(block means) / sqrt(B): the batch-means
    interval, valid under autocorrelation shorter than a block (Law & Kelton 2000, sec. 9.5.3).
    r2 and bic use the residuals about mu (r2 ~ 0: a level explains no variation).  params: 'mean'."""
    y = np.asarray(y, float).ravel()
    n = y.size
    if block < 1:
        raise ValueError(f"block must be >= 1, got {block!r}")
    nb = n // block
    if nb < 2:
        return _failed("mean", n, f"too few samples ({n}: {nb} block(s) of {block}, need 2)", ("mean",), (unit,))
    means = y[: nb * block].reshape(nb, block).mean(axis=1)
    mu = float(means.mean())
    half = stats.t.ppf(0.975, nb - 1) * float(means.std(ddof=1)) / math.sqrt(nb)
    sse = float(np.sum((y - mu) ** 2))
    _, nrmse = _stats(y, sse)
    r2 = 1.0 - sse / float(np.sum((y - y.mean()) ** 2)) if np.ptp(y) > 0 else 1.0
    return Fit("mean", {"mean": Estimate(mu, mu - half, mu + half, unit)}, float(r2), nrmse, n, _bic(sse, n, 1))


def fit_drag(v_body_mps, a_body_mps2, *, min_speed_mps: float = 0.3) -> dict[str, Fit]:
    """Per body axis x, y, z: a = c - d v by OLS (:func:`fit_linear`), d in 1/s, c the bias (m/s^2).

    ``v_body_mps`` and ``a_body_mps2`` are (n, 3).  An axis whose |v| never exceeds
    ``min_speed_mps`` gets problem "not excited".  params: 'd_per_s', 'bias_mps2'.
    """
    v = np.asarray(v_body_mps, float).reshape(-1, 3)
    a = np.asarray(a_body_mps2, float).reshape(-1, 3)
    if v.shape != a.shape:
        raise ValueError(f"v_body_mps {v.shape} and a_body_mps2 {a.shape} differ in shape")
    names, units = ("d_per_s", "bias_mps2"), ("1/s", "m/s^2")
    out = {}
    for i, ax in enumerate("xyz"):
        vi, ai = v[:, i], a[:, i]
        if vi.size == 0 or not float(np.max(np.abs(vi))) > min_speed_mps:
            out[ax] = _failed("drag", vi.size, f"not excited: |v_{ax}| never above {min_speed_mps:g} m/s", names, units)
            continue
        f = fit_linear(vi, ai)
        if f.problem:
            out[ax] = _failed("drag", f.n, f.problem, names, units)
            continue
        s, c = f.params["slope"], f.params["intercept"]
        out[ax] = Fit("drag", {"d_per_s": Estimate(-s.value, -s.hi, -s.lo, "1/s"),
                               "bias_mps2": Estimate(c.value, c.lo, c.hi, "m/s^2")}, f.r2, f.nrmse, f.n, f.bic)
    return out


# --- thrust scale and mass from the hover throttle ---------------------------------------------------


def hover_thrust_scale(model, mass_kg: float, hover_throttle: Estimate, g: float = 9.80665) -> Estimate:
    """s with s F(u_h) = m g: s = m g / F(u_h), F = ``model.force_from_throttle``.  F is increasing,
    so the CI is [m g / F(u_hi), m g / F(u_lo)] (an interval mapped through a monotone function)."""
    mg = float(mass_kg) * float(g)

    def s(u: float) -> float:
        f = model.force_from_throttle(u)
        return mg / f if f > 0 else math.inf

    return Estimate(s(hover_throttle.value), s(hover_throttle.hi), s(hover_throttle.lo))


def effective_mass(model, hover_throttle: Estimate, g: float = 9.80665) -> Estimate:
    """m = F(u_h) / g, F = ``model.force_from_throttle`` (increasing): CI [F(u_lo) / g, F(u_hi) / g]."""
    f = model.force_from_throttle
    return Estimate(f(hover_throttle.value) / g, f(hover_throttle.lo) / g, f(hover_throttle.hi) / g, "kg")


def check_quality(fit: Fit, *, min_r2: float, max_rel_ci: float) -> str | None:
    """None if ``fit`` is usable, else one sentence: its own problem, r2 below ``min_r2``, or the
    parameter with the widest relative CI half-width (hi - lo) / (2 |value|) above ``max_rel_ci``
    (location parameters offset / intercept / bias are not judged)."""
    if fit.problem:
        return fit.problem
    if not fit.r2 >= min_r2:
        return f"{fit.model} fit: r2 {fit.r2:.3g} is below {min_r2:g}."
    worst, rel = None, -1.0
    for k, e in fit.params.items():
        if k in _LOCATION:
            continue
        r = (e.hi - e.lo) / (2.0 * abs(e.value)) if e.value != 0 else math.inf
        if not r <= rel:  # NaN counts as worst
            worst, rel = k, r
    if worst is not None and not rel <= max_rel_ci:
        return f"{fit.model} fit: {worst} has a relative 95 % CI of +-{rel:.3g}, above {max_rel_ci:g}."
    return None


# --- lag models ----------------------------------------------------------------------------------------


def _steps(t_cmd, u_cmd):
    """(u0, step times, step sizes) of the held command: the nonzero changes only."""
    t = np.asarray(t_cmd, float).ravel()
    u = np.asarray(u_cmd, float).ravel()
    if t.shape != u.shape or t.size == 0:
        raise ValueError(f"t_cmd and u_cmd need the same nonzero length, got {t.size} and {u.size}")
    o = np.argsort(t, kind="stable")
    t, u = t[o], u[o]
    last = np.r_[t[1:] != t[:-1], True]  # the last value sent at a given time holds
    t, u = t[last], u[last]
    du = np.diff(u)
    nz = du != 0
    return float(u[0]), t[1:][nz], du[nz]


def _grid_sums(t_y, y, te, du, lam, c, thetas, chunk=256):
    """Sum g, sum g^2, sum g y over the samples, shape (M, T), for every mode m and dead time theta, of

        g(t) = sum_i du_i f_m(t - te_i - theta),  f_m(d) = (1 - Re[c_m exp(lam_m d)]) H(d)

    (the unit step response of a stable mode).  Exact and grid-fast: between the delayed edges
    g = D_k - Re[c exp(-lam theta) A_k exp(lam (t - te_k))] with D_k, A_k the running sums of the
    steps (exponents taken relative to the smallest theta, so that only the grid's span scales them;
    A_k = A_{k-1} exp(lam (te_k - te_{k-1})) + du_k), so each theta needs only differences of
    suffix sums of exp(lam (t_j - te_k)) over that edge's window, computed once per edge.
    """
    n, T, K = t_y.size, thetas.size, te.size
    cy = np.r_[0.0, np.cumsum(y)]
    out = [np.zeros((lam.size, T)) for _ in range(3)]
    for m0 in range(0, lam.size, chunk):
        lm = lam[m0:m0 + chunk]
        M = lm.size
        sg, sgg, sgy = (np.zeros((M, T)) for _ in range(3))
        shift = c[m0:m0 + chunk, None] * np.exp(-lm[:, None] * (thetas - thetas[0])[None, :])  # (M, T), |.| >= 1
        A = np.zeros(M, complex)
        D = 0.0
        for k in range(K):
            A = (A * np.exp(lm * (te[k] - te[k - 1])) if k else A) + du[k]
            D += du[k]
            t_next = te[k + 1] if k + 1 < K else math.inf
            a = np.searchsorted(t_y, te[k] + thetas, "right")
            b = np.searchsorted(t_y, t_next + thetas, "right")
            lo, hi = int(a[0]), int(b[-1])
            if hi <= lo:
                continue
            d = t_y[lo:hi] - te[k] - thetas[0]  # > 0 in the window
            e = np.exp(lm[:, None] * d[None, :])  # |e| <= 1
            xs = (e, e * y[lo:hi][None, :], e * e, np.exp((2.0 * lm.real)[:, None] * d[None, :]))
            ia, ib = a - lo, b - lo
            h, m = int(ia[-1]), int(ib[0])  # the heads (where the delayed edge k falls) and tails (edge k + 1)
            if h <= m:  # sum over [ia, ib) = head suffix [ia, h) + middle [h, m) + tail prefix [m, ib)
                sums = []
                for x in xs:
                    head = np.zeros((M, h + 1), x.dtype)
                    head[:, :-1] = np.cumsum(x[:, h - 1::-1] if h else x[:, :0], axis=1)[:, ::-1]
                    tail = np.zeros((M, ib[-1] - m + 1), x.dtype)
                    tail[:, 1:] = np.cumsum(x[:, m:ib[-1]], axis=1)
                    sums.append(head[:, ia] + x[:, h:m].sum(axis=1)[:, None] + tail[:, ib - m])
            else:  # a short window: suffix sums over all of it
                sums = []
                for x in xs:
                    s = np.zeros((M, x.shape[1] + 1), x.dtype)
                    s[:, :-1] = np.cumsum(x[:, ::-1], axis=1)[:, ::-1]
                    sums.append(s[:, ia] - s[:, ib])
            de, dey, de2, dea = sums
            w = shift * A[:, None]
            st = np.real(w * de)
            sty = np.real(w * dey)
            stt = 0.5 * (np.abs(w) ** 2 * dea.real + np.real(w * w * de2))
            cnt = (b - a)[None, :]
            sg += D * cnt - st
            sgg += D * D * cnt - 2.0 * D * st + stt
            sgy += D * (cy[b] - cy[a])[None, :] - sty
        for o, s in zip(out, (sg, sgg, sgy)):
            o[m0:m0 + chunk] = s
    return out


def _grid_interval(grid, inside_along, allow_low_edge=False):
    """(lo, hi, at_edge): the region's extent along one grid axis, widened to the nearest grid values
    outside it (the continuous region ends between those and the last ones inside)."""
    idx = np.flatnonzero(inside_along)
    i0, i1 = int(idx[0]), int(idx[-1])
    edge = (i0 == 0 and not allow_low_edge) or i1 == grid.size - 1
    return float(grid[max(i0 - 1, 0)]), float(grid[min(i1 + 1, grid.size - 1)]), edge


def _x63(zeta: np.ndarray) -> np.ndarray:
    """wn * (time to 1 - 1/e) of the unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), zeta < 1."""
    target = 1.0 - math.exp(-1.0)
    out = np.empty(zeta.size)
    for i, z in enumerate(zeta):
        bt = math.sqrt(1.0 - z * z)

        def f(x, z=z, bt=bt):
            return 1.0 - math.exp(-z * x) * (math.cos(bt * x) + z / bt * math.sin(bt * x)) - target

        out[i] = optimize.brentq(f, 0.0, math.pi / bt, xtol=1e-14)  # f rises monotonically up to the first peak
    return out


def _lag_fit(model, t_y, y, te, du, lam, c, thetas, axes, min_r2, joint_ci):
    """Grid fit of y = offset + gain * g(theta, mode) (see _grid_sums); axes: [(name, grid values,
    mode -> index map, unit)] of the mode parameters.  Returns (Fit, (best mode, region mask (M, T)))."""
    n = y.size
    p = len(axes) + 3  # mode parameters + dead time + gain + offset
    sg, sgg, sgy = _grid_sums(t_y, y, te, du, lam, c, thetas)
    sy, syy_c = float(y.sum()), float(np.sum((y - y.mean()) ** 2))
    sgg_c = sgg - sg * sg / n
    sgy_c = sgy - sg * sy / n
    ok = sgg_c > 1e-12 * np.max(sgg_c, initial=0.0) + 1e-300
    k = np.where(ok, sgy_c / np.where(ok, sgg_c, 1.0), 0.0)
    sse = np.where(ok, np.maximum(syy_c - k * sgy_c, 0.0), syy_c)
    im, it = np.unravel_index(int(np.argmin(sse)), sse.shape)
    sse_min = float(sse[im, it])
    q = p if joint_ci else 1  # the joint region, or the profile (one parameter at a time) one
    thr = sse_min * (1.0 + q / (n - p) * stats.f.ppf(0.95, q, n - p))
    inside = sse <= thr * (1.0 + 1e-12) + 1e-300
    problems = []
    params = {}
    lo, hi, edge = _grid_interval(thetas, inside.any(axis=0), allow_low_edge=thetas[0] <= 0.0)
    params["dead_s"] = Estimate(float(thetas[it]), lo, hi, "s")
    if edge:
        problems.append("dead_s")
    for name, grid, index, unit in axes:
        mask = np.zeros(grid.size, bool)
        mask[np.unique(index[inside.any(axis=1)])] = True
        lo, hi, edge = _grid_interval(grid, mask)
        params[name] = Estimate(float(grid[index[im]]), lo, hi, unit)
        if edge:
            problems.append(name)
    # gain and offset: the linear parameters' ellipse at each grid point inside, projected (Bates & Watts 1988)
    r = np.where(inside & ok, thr - sse, 0.0)
    kk = k[inside & ok]
    hk = np.sqrt(r[inside & ok] / sgg_c[inside & ok])
    off = (sy - k * sg) / n
    ho = np.sqrt(r[inside & ok] * sgg[inside & ok] / (n * sgg_c[inside & ok]))
    oo = off[inside & ok]
    params["gain"] = Estimate(float(k[im, it]), float(np.min(kk - hk)), float(np.max(kk + hk)))
    params["offset"] = Estimate(float(off[im, it]), float(np.min(oo - ho)), float(np.max(oo + ho)))
    r2, nrmse = _stats(y, sse_min)
    if problems:
        problems = [f"95 % CI of {', '.join(problems)} reaches the edge of the search grid"]
    if not r2 >= min_r2:
        problems.insert(0, f"r2 {r2:.3g} is below {min_r2:g}")
    fit = Fit(model, params, r2, nrmse, n, _bic(sse_min, n, p), "; ".join(problems) or None)
    return fit, (im, inside)


#: the lag models' search grids, wide enough for PX4's real loops.  Measured on PX4 SITL (SIH quadx, PX4 main
#: 2026-08): yaw's first-order fit 117 ms dead + 286-323 ms lag at MC_YAWRATE_K 1 (the old 0.3 s grid's edge),
#: roll/pitch 25-33 ms + 54-92 ms (MC_ROLLRATE_K 1 and 0.6), the thrust 0 ms + 26-30 ms.  Dead time 0-300 ms in
#: 2.5 ms steps; lag 4-300 ms in 2 ms steps, then 1.5 % steps to 1.5 s (a yaw loop several times slower than
#: SIH's); wn 1-250 rad/s in geometric steps of (250 / 4)^(1/55), 7.8 % (4-250 rad/s as before, 18 steps below).
DEAD_GRID_S = np.arange(0.0, 0.3005, 0.0025)
TAU_GRID_S = np.r_[np.arange(0.004, 0.3005, 0.002), 0.3 * 1.015 ** np.arange(1, 109)]
_WN = np.geomspace(4.0, 250.0, 56)
WN_GRID_RADPS = np.r_[_WN[0] * (_WN[1] / _WN[0]) ** -np.arange(18, 0, -1), _WN]
ZETA_GRID = np.arange(0.1, 0.9501, 0.025)
#: the second order's dead time is searched up to the first order's upper 95 % bound plus this much: its response
#: starts with zero slope, so it needs no more delay than the first order's (which starts at full slope) to fit
#: the same rise; the margin keeps the region's edge clear of it.  It spares the search over dead times no second
#: order can take (the sum's cost is linear in the dead-time grid).
SOPDT_DEAD_MARGIN_S = 0.05


def fit_lag(t_cmd, u_cmd, t_y, y, **options) -> Fit:
    """Dead time and lag from a held command ``u`` (value u_cmd[i] from t_cmd[i] until the next, u_cmd[0]
    before) and its response ``y`` sampled at ``t_y`` (any times, the same clock).

    FOPDT  y = offset + gain * L[1 / (tau s + 1)] u(t - dead)                       (p = 4)
    SOPDT  y = offset + gain * L[wn^2 / (s^2 + 2 zeta wn s + wn^2)] u(t - dead)     (p = 5), zeta < 1

    The second order is the underdamped one because a PX4 rate loop overshoots (~8 % on SIH): two
    equal real poles cannot.  ``offset`` (the level of y before the first change, in y's units) is
    fitted with the gain in closed form at each grid point.  dead, tau / (wn, zeta) are searched on
    their grids (defaults: :data:`DEAD_GRID_S`, :data:`TAU_GRID_S`, :data:`WN_GRID_RADPS`,
    :data:`ZETA_GRID`; the second order's dead time only up to the first order's upper bound +
    ``sopdt_dead_margin_s``, None: the whole grid); the model with the lower BIC n ln(SSE/n) + p ln n is
    returned. CIs: projections of the F-test joint region SSE <= SSE_min (1 + p/(n-p) F(p, n-p, 0.95)) (Bates &
    Watts 1988): along a grid axis widened to the nearest grid values outside the region, for gain and offset
    the union of the exact linear projections at the grid points inside. A CI reaching a grid end (other than
    dead = 0) is reported in ``problem``. Projected from the p-dimensional region the intervals are simultaneous
    and conservative (each covers ~99 %); ``joint_ci=False`` uses the profile region SSE <= SSE_min (1 + F(1,
    n-p, 0.95) / (n-p)) instead, one parameter at a time (~95 % each,
    Bates & Watts 1988 sec. 6.1).

    ``options``, the keywords of :func:`fit_lag_pair`: dead_grid_s, tau_grid_s, second_order (True),
    wn_grid_radps, zeta_grid, min_r2 (0.8), joint_ci (True), sopdt_dead_margin_s.

    params: fopdt {dead_s, tau_s, gain, offset}; sopdt {dead_s, wn_radps, zeta, gain, offset, tau_eq_s}
    where tau_eq_s is the 63 % rise time minus the dead time of the fitted step response (its CI: the
    range over the region's grid modes and their grid neighbours), for consumers of a first-order lag.
    """
    return fit_lag_pair(t_cmd, u_cmd, t_y, y, **options)[1]


def _pair(fit: Fit) -> tuple[Fit, Fit]:
    return fit, fit


def fit_lag_pair(t_cmd, u_cmd, t_y, y, *,
            dead_grid_s=DEAD_GRID_S,
            tau_grid_s=TAU_GRID_S,
            second_order: bool = True,
            wn_grid_radps=WN_GRID_RADPS,
            zeta_grid=ZETA_GRID,
            min_r2: float = 0.8,
            joint_ci: bool = True,
            sopdt_dead_margin_s: float | None = SOPDT_DEAD_MARGIN_S) -> tuple[Fit, Fit]:
    """(the first-order fit, the fit BIC prefers) of :func:`fit_lag` (the same arguments): the first order
    is the fit nr-plus's lag model takes, and is computed on the way to the choice anyway."""
    t_y = np.asarray(t_y, float).ravel()
    y = np.asarray(y, float).ravel()
    if t_y.shape != y.shape:
        raise ValueError(f"t_y and y differ in length: {t_y.size} and {y.size}")
    o = np.argsort(t_y, kind="stable")
    t_y, y = t_y[o], y[o]
    fin = np.isfinite(t_y) & np.isfinite(y)
    t_y, y = t_y[fin], y[fin]
    thetas = np.unique(np.asarray(dead_grid_s, float))
    taus = np.unique(np.asarray(tau_grid_s, float))
    _, te, du = _steps(t_cmd, u_cmd)
    names = ("dead_s", "tau_s", "gain", "offset")
    units = ("s", "s", "", "")
    n = y.size
    if te.size == 0:
        return _pair(_failed("fopdt", n, "not excited: the command never changes", names, units))
    after = int(np.sum(t_y > te[0] + thetas[0]))
    if n < 10 or after < 5:
        return _pair(_failed("fopdt", n, f"too few samples ({n}, {after} after the first command change; need 10 "
                                         "and 5)", names, units))
    if float(np.ptp(y)) == 0.0:
        return _pair(_failed("fopdt", n, "no response: y is constant", names, units))
    for name, rate in (("tau_grid_s", 1.0 / taus.min()),
                       ("wn_grid_radps", float(np.max(wn_grid_radps)) if second_order else 0.0)):
        if rate * (thetas.max() - thetas.min()) > 300.0:
            raise ValueError(f"{name}: the fastest mode decays over e^300 across the dead-time grid; narrow it")
    lam1 = (-1.0 / taus).astype(complex)
    fit1, _ = _lag_fit("fopdt", t_y, y, te, du, lam1, np.ones(taus.size, complex), thetas,
                       [("tau_s", taus, np.arange(taus.size), "s")], min_r2, joint_ci)
    if not second_order:
        return fit1, fit1
    wn = np.unique(np.asarray(wn_grid_radps, float))
    zeta = np.unique(np.asarray(zeta_grid, float))
    if not (zeta.min() > 0.0 and zeta.max() < 1.0):
        raise ValueError("zeta_grid must lie in (0, 1): the second order is the underdamped form")
    d_hi = fit1.params["dead_s"].hi
    thetas2 = thetas
    if sopdt_dead_margin_s is not None and math.isfinite(d_hi):
        near1 = thetas <= d_hi + float(sopdt_dead_margin_s) + 1e-12
        thetas2 = thetas[near1] if near1.sum() >= 2 else thetas
    W, Z = np.meshgrid(wn, zeta, indexing="ij")
    W, Z = W.ravel(), Z.ravel()
    bt = np.sqrt(1.0 - Z * Z)
    lam2 = -Z * W + 1j * W * bt
    c2 = 1.0 - 1j * Z / bt
    iw, iz = np.unravel_index(np.arange(W.size), (wn.size, zeta.size))
    fit2, (im, inside) = _lag_fit("sopdt", t_y, y, te, du, lam2, c2, thetas2,
                                  [("wn_radps", wn, iw, "rad/s"), ("zeta", zeta, iz, "")], min_r2, joint_ci)
    tau_eq = _x63(zeta)[iz] / W
    grid = np.pad(inside.any(axis=1).reshape(wn.size, zeta.size), 1)
    near = np.zeros((wn.size, zeta.size), bool)  # the region's modes and their grid neighbours (as the axes)
    for di in (0, 1, 2):
        for dj in (0, 1, 2):
            near |= grid[di:di + wn.size, dj:dj + zeta.size]
    sel = tau_eq[near.ravel()]
    params = dict(fit2.params)
    params["tau_eq_s"] = Estimate(float(tau_eq[im]), float(sel.min()), float(sel.max()), "s")
    fit2 = Fit(fit2.model, params, fit2.r2, fit2.nrmse, fit2.n, fit2.bic, fit2.problem)
    return fit1, (fit2 if fit2.bic < fit1.bic else fit1)
