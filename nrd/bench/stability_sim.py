"""Time-domain check of :mod:`nrd.control.stability`: nrd's own controller on nrd's own point-mass model.

:func:`simulate` flies an :class:`nrd.control.nr_plus.NRPlusController` (or the paper's
:class:`nrd.control.nr_flow.NRController`) in-process against

* the point-mass-with-attitude model of :mod:`nrd.control.model` with linear drag
  ``-D v / m_p`` and a thrust gain (the thrust produced is ``k F``), RK4 at ``substeps``
  per tick, and
* an actuator: :class:`nrd.control.actuator_lag.ActuatorModel` with the *plant's* dead time
  and lag, fed each command ``cmd_delay_s`` after the controller sent it (latency the
  controller is not told about); the pose the controller sees is ``pose_delay_s`` old
  (whole ticks) but stamped as fresh.

No I/O, no processes: the issue's robustness matrix in seconds.  The result holds the
error norm per tick and the summary numbers (max error, settle time, RMSE after settling).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from nrd.control.actuator_lag import ActuatorModel, LagParams
from nrd.control.nr_flow import NRConfig, NRController
from nrd.control.nr_plus import Measurement, NRPlusController
from nrd.control.reference_inputs import ReferenceInputs
from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories import make_trajectory

__all__ = ["Plant", "SimResult", "simulate", "nominal_plant", "nr_plus_config", "issue11_config", "growth_rate_per_s",
           "px4_config", "matched_rate_plant", "px4_table", "thrust_gain_table", "thrust_gain_rows",
           "thrust_gain_bandwidth_limit", "estimator_slowest_root", "disturbance_rows", "disturbance_table",
           "disturbance_bandwidth_limit", "disturbance_steady_rows", "SIH_LAG", "PX4_SITL_RATE_RESPONSE",
           "PX4_SITL_LAG", "SIH_VEHICLE"]


@dataclass(frozen=True)
class Plant:
    """The simulated vehicle (what the controller may or may not know)."""

    dead_s: tuple[float, float, float, float]
    tau_s: tuple[float, float, float, float]
    drag_n_per_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mass_kg: float = 1.69
    thrust_gain: float = 1.0  #: thrust produced / thrust commanded (thrust-curve error)


@dataclass
class SimResult:
    t: np.ndarray
    err: np.ndarray  #: |p - r| per tick (m)
    diverged: bool
    max_err_m: float
    settle_s: float  #: first time after which |e| stays below settle_tol_m (inf: never)
    rmse_after_m: float  #: RMSE over the last ``tail_s`` seconds
    sat_frac: float  #: fraction of ticks with an active rate barrier
    peak_rate_radps: float
    extra: dict = field(default_factory=dict)


def nr_plus_config(**over) -> NRConfig:
    """nr-plus as ``--controller nr-plus`` flies it on the default vehicle (NR_PLUS_DEFAULTS on NRConfig())."""
    from nrd.app.config import NR_PLUS_DEFAULTS

    kw = dict(NR_PLUS_DEFAULTS)
    kw.update(over)
    return dataclasses.replace(NRConfig(), **kw)


#: what sections 2-7 of docs/stability.md analysed (issue #11): the T 0.6 s default, no middle rung, no thrust-gain
#: estimator, no disturbance observer (the defaults moved on in #24: T 0.3 s, the 0.6 s rung, the observer at 2 rad/s;
#: sections 8 and 9 switch their estimator on explicitly)
ISSUE11 = dict(horizon_s=0.6, mid_error_horizon_s=0.0, thrust_gain_radps=0.0, disturbance_observer_radps=0.0)


def issue11_config(**over) -> NRConfig:
    """:func:`nr_plus_config` with :data:`ISSUE11` first: the tables and tests of sections 2-7."""
    return nr_plus_config(**{**ISSUE11, **over})


def nominal_plant(cfg: NRConfig, **over) -> Plant:
    """The plant the config believes in (its lag, drag and mass)."""
    p = Plant(tuple(cfg.actuator_dead_s), tuple(cfg.actuator_tau_s), tuple(cfg.drag_n_per_mps), cfg.mass_kg)
    return dataclasses.replace(p, **over)


def _f(x, u, m, kd, kg, g=GRAVITY_MPS2, dist=(0.0, 0.0, 0.0)):
    F, p, q, r = u
    a = kg * F / m
    ph, th, psi = x[6], x[7], x[8]
    sf, cf, st, ct, sp, cp = math.sin(ph), math.cos(ph), math.sin(th), math.cos(th), math.sin(psi), math.cos(psi)
    w = q * sf + r * cf
    return (x[3], x[4], x[5],
            -a * (cp * st * cf + sp * sf) - kd[0] * x[3] + dist[0],
            -a * (sp * st * cf - cp * sf) - kd[1] * x[4] + dist[1],
            g - a * ct * cf - kd[2] * x[5] + dist[2],
            p + w * st / ct, q * cf - r * sf, w / ct)


def _rk4(x, u, h, m, kd, kg, dist=(0.0, 0.0, 0.0)):
    k1 = _f(x, u, m, kd, kg, dist=dist)
    k2 = _f([a + 0.5 * h * b for a, b in zip(x, k1)], u, m, kd, kg, dist=dist)
    k3 = _f([a + 0.5 * h * b for a, b in zip(x, k2)], u, m, kd, kg, dist=dist)
    k4 = _f([a + h * b for a, b in zip(x, k3)], u, m, kd, kg, dist=dist)
    return [a + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]


def simulate(cfg: NRConfig, plant: Optional[Plant] = None, *, traj=None, duration_s: float = 8.0, dt: float = 0.01,
             offset_m: Sequence[float] = (0.0, 0.0, 0.0), kick_mps: Sequence[float] = (0.0, 0.0, 0.0),
             yaw_offset_rad: float = 0.0, cmd_delay_s: float = 0.0, pose_delay_s: float = 0.0,
             on_reference: bool = True, paper: bool = False, substeps: int = 10, settle_tol_m: float = 0.05,
             tail_s: float = 2.0, diverge_m: float = 3.0, t0: float = 0.0,
             disturbance_mps2: Sequence[float] = (0.0, 0.0, 0.0)) -> SimResult:
    """Fly ``cfg`` against ``plant`` (module docstring).  The thrust sent is u / k_hat with the controller's
    thrust-gain estimate (``cfg.thrust_gain_radps``; :mod:`nrd.control.thrust_gain`), as ``--controller nr-plus``
    sends it; ``disturbance_mps2``: a constant acceleration (NED) on the plant that no model contains (wind, a pull);
    ``extra``: k_hat, the x and z error and the disturbance observer's d_hat (None without it) per tick, the offset
    integral at the end.

    ``traj`` (default: hover at (0, 0, -1.25)); the vehicle starts at the reference at ``t0``
    (``on_reference``: its velocity too, tilted as the hover-linear flatness says; else at rest,
    level) plus ``offset_m`` and ``kick_mps``.  The controller starts at the reference's input u_ref(t0)
    (``on_reference``) or at hover.  Stops early when |e| > ``diverge_m``.
    """
    plant = plant or nominal_plant(cfg)
    traj = traj or make_trajectory("hover")
    ctl = NRController(cfg) if paper else NRPlusController(cfg)
    ri = ReferenceInputs(traj, cfg.mass_kg, cfg.predictor, drag_n_per_mps=cfg.drag_n_per_mps)
    s0 = traj.sample(t0)
    u_ref0 = ri.at1(t0) if on_reference else list(ctl.hover_input())
    v0 = list(s0.vel_ned_mps) if on_reference else [0.0, 0.0, 0.0]
    a0 = s0.acc_ned_mps2 if on_reference else (0.0, 0.0, 0.0)
    x = [*(np.asarray(s0.pos_ned_m) + np.asarray(offset_m)), *(np.asarray(v0) + np.asarray(kick_mps)),
         float(a0[1]) / GRAVITY_MPS2, -float(a0[0]) / GRAVITY_MPS2, float(s0.yaw_rad) + yaw_offset_rad]
    if paper:
        ctl.reset(u_ref0)
    else:
        ctl.reset(u_ref0, t0)
    act = ActuatorModel(LagParams(tuple(plant.dead_s), tuple(plant.tau_s)), u_ref0)
    act.reset(u_ref0, t0)
    kd = [d / plant.mass_kg for d in plant.drag_n_per_mps]
    n_pose = int(round(pose_delay_s / dt))
    past = [list(x)] * (n_pose + 1)
    n = int(round(duration_s / dt))
    ts, es, khat, zs, xs, dh = [], [], [], [], [], []
    dist = tuple(float(v) for v in disturbance_mps2)
    sat = 0
    peak = 0.0
    diverged = False
    h = dt / substeps
    for k in range(n):
        t = t0 + k * dt
        xm = past[0]
        if paper:
            step = ctl.step(xm, traj.sample(t + cfg.horizon_s).output, dt)
        else:
            step = ctl.step(Measurement(xm, t, t), ri, dt)
        if any(e != 0.0 for e in step.eta[1:]):
            sat += 1
        peak = max(peak, max(abs(v) for v in step.u[1:]))
        k_hat = 1.0 if paper else ctl.thrust_gain  # the thrust-gain estimator's (1 without it): send u / k_hat
        act.command(t + cmd_delay_s, (step.u[0] / k_hat, *step.u[1:]))
        khat.append(k_hat)
        for j in range(substeps):
            w = act.applied(t + (j + 0.5) * h)
            x = _rk4(x, w, h, plant.mass_kg, kd, plant.thrust_gain, dist)
        past = past[1:] + [list(x)]
        r = traj.sample(t + dt).pos_ned_m
        e = math.sqrt(sum((a - b) ** 2 for a, b in zip(x[:3], r)))
        ts.append(t + dt - t0)
        es.append(e)
        zs.append(x[2] - r[2])
        xs.append(x[0] - r[0])
        if not paper and ctl.observer is not None:
            dh.append(list(ctl.observer.d_hat))
        if not math.isfinite(e) or e > diverge_m:
            diverged = True
            break
    ts, es = np.asarray(ts), np.asarray(es)
    above = np.nonzero(es > settle_tol_m)[0]
    if diverged:
        settle = math.inf
    elif len(above) == 0:
        settle = 0.0
    else:
        settle = float(ts[above[-1]]) if above[-1] + 1 < len(ts) else math.inf
    tail = es[ts > ts[-1] - tail_s] if len(ts) else es
    rmse = float(np.sqrt(np.mean(tail ** 2))) if not diverged and len(tail) else math.inf
    return SimResult(ts, es, diverged, float(es.max()) if len(es) else 0.0, settle, rmse, sat / max(1, len(es)), peak,
                     extra={"k_hat": np.asarray(khat), "z_err_m": np.asarray(zs), "x_err_m": np.asarray(xs),
                            "d_hat": np.asarray(dh) if dh else None,
                            "integral_m": None if paper else tuple(ctl.z)})


def growth_rate_per_s(res: SimResult, skip_s: float = 1.0) -> float:
    """Exponential growth (1/s) of the error envelope: slope of log(peak |e|) over consecutive windows."""
    t, e = res.t, res.err
    m = t > skip_s
    t, e = t[m], e[m]
    if len(t) < 20:
        return math.inf if res.diverged else 0.0
    nwin = 6
    edges = np.linspace(t[0], t[-1], nwin + 1)
    pk, tc = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        s = (t >= a) & (t <= b)
        if s.any():
            pk.append(max(float(e[s].max()), 1e-15))
            tc.append(0.5 * (a + b))
    return float(np.polyfit(tc, np.log(pk), 1)[0])


# ------------------------------------------------------------------ the tables of docs/stability.md

SIH_LAG = dict(actuator_dead_s=(0.0, 0.033, 0.033, 0.141), actuator_tau_s=(0.05, 0.05, 0.05, 0.25),
               drag_n_per_mps=(1.0, 1.0, 1.0))
#: PX4's real loops on SIH (PX4 SITL, sih_quadx, default MC_*RATE gains, SIH_T_TAU 0.05): dead time + first-order
#: lag [thrust, p, q, r] of SIH's true body rate (vehicle_angular_velocity_groundtruth) and true body-z specific
#: force (drag removed) to the setpoint nrd sent (vehicle_rates_setpoint, PX4's clock: no link latency), fitted by
#: nrd.identify.fits.fit_lag_pair (first order) over the tracking window of 5 nr-plus flights at T 0.3 s
#: (/tmp/nrd_work/e24/h03_nole, 2026-12-24), pooled; PX4's logged 50 Hz setpoints completed to nrd's 100 Hz
#: commands from ticks.csv (docs/stability.md section 7 has the per-flight spread and the script's recipe).
PX4_SITL_LAG = dict(actuator_dead_s=(0.0075, 0.0425, 0.0425, 0.115), actuator_tau_s=(0.044, 0.038, 0.038, 0.328),
                    drag_n_per_mps=(1.0, 1.0, 1.0))
#: the SIH vehicle of configs/sih.yaml's controller section (SIH_MASS 1 kg); the other fields as NR_PLUS_DEFAULTS
SIH_VEHICLE = dict(mass_kg=1.0, thrust_min_n=0.3, thrust_max_n=16.0)
#: PX4's rate loop measured in the frequency domain (the same 5 flights, roll and pitch averaged): (Hz, |H|, phase deg)
#: of SIH's true rate over nrd's command, Welch (8.2 s segments at 250 Hz), coherence >= 0.98.  Up to 2 Hz the real
#: loop is stronger than PX4_SITL_LAG's lag (|H| > 1 up to 1.3 Hz: MC_*RATE_I's zero) and from 1.4 Hz it lags more
#: (at 1.71 Hz: 0.975 / -51 deg against the lag's 0.93 / -48 deg), so one first-order lag cannot be right at every
#: horizon's critical frequency: :func:`matched_rate_plant`.
PX4_SITL_RATE_RESPONSE = ((0.488, 1.047, -8.5), (0.732, 1.051, -19.1), (0.977, 1.037, -28.1), (1.221, 1.026, -35.9),
                          (1.465, 0.988, -44.0), (1.709, 0.975, -51.1), (1.953, 0.941, -58.9), (2.197, 0.895, -67.4),
                          (2.441, 0.860, -74.1), (2.686, 0.830, -81.3), (2.930, 0.733, -87.8), (3.174, 0.702, -93.7),
                          (3.418, 0.638, -99.7), (3.662, 0.576, -105.7), (3.906, 0.538, -112.0))


def boundary_table() -> list[str]:
    """Predicted (ln rho / dt) vs simulated envelope growth (1/s), x channel, 2 mm hover offset."""
    from nrd.control.stability import growth_per_s, max_extra_delay

    rows = ["| lag model | T (s) | predicted boundary L* (ms) | L (ms) | predicted growth (1/s) | simulated growth (1/s) |",
            "|---|---|---|---|---|---|"]
    for name, over, T, Ls in (("x500v2_paper", {}, 0.3, (0.030, 0.045, 0.052, 0.060)),
                              ("sih_quadx", SIH_LAG, 0.3, (0.015, 0.024, 0.029, 0.035)),
                              ("x500v2_paper", {}, 0.6, (0.120, 0.130, 0.142, 0.150))):
        cfg = issue11_config(horizon_s=T, large_error_horizon_s=0.0, **over)
        Ls_star = max_extra_delay(cfg, "x")
        for L in Ls:
            pred = growth_per_s(cfg, "x", extra_delay_s=L)
            res = simulate(cfg, cmd_delay_s=L, offset_m=(0.002, 0.0, 0.0), duration_s=6.0, diverge_m=0.05)
            rows.append(f"| {name} | {T:g} | {1000 * Ls_star:.1f} | {1000 * L:.0f} | {pred:+.2f} | "
                        f"{growth_rate_per_s(res):+.2f} |")
    return rows


def horizon_table() -> list[str]:
    """Per horizon: delay margin per channel, worst decay over the robustness matrix (one factor at a time, with
    0/20/40/80 ms on the nominal plant), and lag x2 + 80 ms combined."""
    rows = ["| lag model | T (s) | delay margin x / z / yaw (ms) | worst decay rate over the matrix (1/s; > 0 decays) | worst case | "
            "decay, lag x2 + 80 ms (1/s) |", "|---|---|---|---|---|---|"]
    for name, over in (("x500v2_paper", {}), ("sih_quadx", SIH_LAG)):
        for T in (0.3, 0.4, 0.5, 0.6, 0.8):
            cfg = issue11_config(horizon_s=T, large_error_horizon_s=0.0, **over)
            rows.append(f"| {name} | {T:g} | " + " | ".join(_matrix_row(cfg)) + " |")
    return rows


def _matrix_row(cfg: NRConfig, plant_lag: Optional[dict] = None) -> list[str]:
    """[delay margin x / z / yaw (ms), worst decay over the matrix (1/s), its case, decay with lag x2 + 80 ms] of
    ``cfg`` flying a plant whose lag is ``plant_lag`` (actuator_dead_s / actuator_tau_s; None: the one cfg models),
    with cfg's drag and mass; the matrix is built around that plant."""
    from nrd.control.stability import closed_loop_matrix, max_extra_delay, predictor_linearisation, robustness_plants

    plants = robustness_plants(dataclasses.replace(cfg, **plant_lag) if plant_lag else cfg)
    nominal = plants[0][1]
    dms = [1000 * max_extra_delay(cfg, ch, plant=nominal) for ch in ("x", "z", "yaw")]
    worst, where, comb = -1e9, None, -1e9
    for ch in ("x", "z", "yaw"):
        lin = predictor_linearisation(cfg, ch)
        for pname, p in plants:
            for L in ((0.0, 0.02, 0.04, 0.08) if pname == "nominal" else (0.0,)):
                r = max(abs(np.linalg.eigvals(closed_loop_matrix(cfg, ch, p, L, lin=lin))))
                if math.log(r) / 0.01 > worst:
                    worst, where = math.log(r) / 0.01, f"{ch}, {pname}, {1000 * L:.0f} ms"
        p2 = dataclasses.replace(nominal, dead_s=tuple(2 * v for v in nominal.dead_s),
                                 tau_s=tuple(2 * v for v in nominal.tau_s))
        comb = max(comb, math.log(max(abs(np.linalg.eigvals(closed_loop_matrix(cfg, ch, p2, 0.08, lin=lin))))) / 0.01)
    dm = " / ".join(">300" if v >= 299.9 else f"{v:.0f}" for v in dms)
    return [dm, f"{-worst:.2f}", where, f"{-comb:+.2f}"]


def px4_config(horizon_s: float, model: dict) -> NRConfig:
    """nr-plus on the SIH vehicle (:data:`SIH_VEHICLE`) at ``horizon_s``, the blend off, the actuator model ``model``
    (:data:`SIH_LAG`: configs/sih.yaml's, or :data:`PX4_SITL_LAG`)."""
    return issue11_config(horizon_s=horizon_s, large_error_horizon_s=0.0, **SIH_VEHICLE, **model)


def matched_rate_plant(cfg: NRConfig, plant, response=PX4_SITL_RATE_RESPONSE, iterations: int = 4):
    """(plant, w): ``plant`` (a :class:`nrd.control.stability.PlantLag`) with the p, q dead time and a rate gain that
    reproduce the measured rate-loop response |H| e^(j phi) at w, the frequency of the x loop's critical mode (the
    eigenvalue on the unit circle at the delay margin), keeping the lag tau: k / sqrt(1 + (w tau)^2) = |H|,
    -w d - atan(w tau) = phi.  The rate gain is the plant's ``rate_gain`` (x/y channels only; not a thrust gain,
    which the thrust-gain estimator would remove).  Iterated: w moves with the plant."""
    from nrd.control.stability import closed_loop_matrix, max_extra_delay

    f, mag, ph = (np.asarray(c, float) for c in zip(*response))
    p, tau, w = plant, plant.tau_s[2], math.nan
    for _ in range(iterations):
        F = closed_loop_matrix(cfg, "x", p, max_extra_delay(cfg, "x", plant=p))
        ev = np.linalg.eigvals(F)
        w = abs(float(np.angle(ev[np.argmax(np.abs(ev))]))) / 0.01
        if not f[0] <= w / (2 * math.pi) <= f[-1]:
            raise ValueError(f"critical mode at {w / (2 * math.pi):.2f} Hz is outside the measured response "
                             f"({f[0]:.2f}-{f[-1]:.2f} Hz)")
        m = float(np.interp(w / (2 * math.pi), f, mag))
        phi = math.radians(float(np.interp(w / (2 * math.pi), f, ph)))
        d = (-phi - math.atan(w * tau)) / w
        p = dataclasses.replace(plant, dead_s=(plant.dead_s[0], d, d, plant.dead_s[3]),
                                rate_gain=plant.rate_gain * m * math.sqrt(1.0 + (w * tau) ** 2))
    return p, w


def px4_table(horizons_s=(0.3, 0.4, 0.5, 0.6)) -> list[str]:
    """Table 5 of docs/stability.md: table 2's columns with PX4's real loops (:data:`PX4_SITL_LAG`) as the plant and
    the controller's actuator model (a) configs/sih.yaml's (:data:`SIH_LAG`, fitted on sitl_mock) or (b) the PX4
    fit; and |J_x| q_max, the largest predicted error whose Newton fixed point fits the rate box (section 4)."""
    from nrd.control.stability import max_extra_delay, nominal_plant_lag, predictor_linearisation

    rows = ["| plant | controller's actuator model | T (s) | delay margin x / z / yaw (ms) | worst decay rate over the "
            "matrix (1/s) | worst case | decay, lag x2 + 80 ms (1/s) | x margin, plant matched to PX4's response at "
            "the critical frequency (ms, Hz) | abs(J_x) q_max (m) |", "|---|---|---|---|---|---|---|---|---|"]
    lag = {k: PX4_SITL_LAG[k] for k in ("actuator_dead_s", "actuator_tau_s")}
    for model_name, model in (("SIH_LAG (configs/sih.yaml)", SIH_LAG), ("PX4_SITL_LAG", PX4_SITL_LAG)):
        for T in horizons_s:
            cfg = px4_config(T, model)
            matched, w = matched_rate_plant(cfg, nominal_plant_lag(dataclasses.replace(cfg, **lag)))
            lm = 1000 * max_extra_delay(cfg, "x", plant=matched)
            jq = abs(predictor_linearisation(cfg, "x").J) * cfg.rate_limit_radps[1]
            rows.append(f"| PX4_SITL_LAG | {model_name} | {T:g} | " + " | ".join(_matrix_row(cfg, lag))
                        + f" | {lm:.0f} at {w / (2 * math.pi):.2f} | {jq:.3f} |")
    return rows


THRUST_GAIN_BANDWIDTHS = (0.0, 0.5, 1.0, 2.0, 4.0)


def _rate(F) -> float:
    """-ln rho(F) / dt at dt 10 ms: the slowest mode's decay rate (1/s; > 0 decays)."""
    return -math.log(float(np.max(np.abs(np.linalg.eigvals(F))))) / 0.01


def thrust_gain_rows(w_radps: float, horizon_s: float = 0.3, model: dict = PX4_SITL_LAG) -> dict:
    """The z channel of nr-plus on the SIH vehicle with the thrust-gain estimator at ``w_radps`` (0 = off), plant =
    controller's model = ``model`` (PX4's real loop): decay rate (1/s) per mass / thrust case, the worst over the
    whole matrix (with 0/20/40/80 ms on the nominal plant), the z delay margin (ms) nominal / mass x0.8 / x1.2, and
    the x channel's worst over the mass / thrust cases."""
    from nrd.control.stability import closed_loop_matrix, max_extra_delay, predictor_linearisation, robustness_plants

    cfg = dataclasses.replace(px4_config(horizon_s, model), thrust_gain_radps=float(w_radps))
    plants = dict(robustness_plants(cfg))
    cases = ("nominal", "mass x0.8", "mass x1.2", "thrust x0.85", "thrust x1.15")
    lz, lx = predictor_linearisation(cfg, "z"), predictor_linearisation(cfg, "x")
    rates = {c: _rate(closed_loop_matrix(cfg, "z", plants[c], lin=lz)) for c in cases}
    worst, where = math.inf, None
    for name, p in plants.items():
        for L in ((0.0, 0.02, 0.04, 0.08) if name == "nominal" else (0.0,)):
            r = _rate(closed_loop_matrix(cfg, "z", p, L, lin=lz))
            if r < worst:
                worst, where = r, f"{name}, {1000 * L:.0f} ms"
    margins = [1000 * max_extra_delay(cfg, "z", plant=plants[c], hi_s=0.5) for c in ("nominal", "mass x0.8", "mass x1.2")]
    x_worst = min(_rate(closed_loop_matrix(cfg, "x", plants[c], lin=lx)) for c in cases)
    return dict(rates=rates, worst=worst, where=where, margins_ms=margins, x_worst=x_worst)


def estimator_slowest_root(w_radps: float, k: float) -> float:
    """Decay rate (1/s) of the estimator's slower pole with a matched lag model: s^2 + 2 w s + w^2 / k^2 = 0 (the
    error e = v - v_hat and k_hat linearised at k_hat = k; docs/stability.md section 8)."""
    return w_radps * (1.0 - math.sqrt(1.0 - 1.0 / (k * k))) if k > 1.0 else w_radps


def thrust_gain_bandwidth_limit(delay_s: float = 0.08, plant_mass_factor: float = 1.0, lo: float = 0.5,
                                hi: float = 20.0, tol: float = 0.01) -> float:
    """The estimator bandwidth (rad/s) at which the z loop (T 0.3 s, PX4_SITL_LAG) with ``delay_s`` of unmodelled
    delay reaches rho = 1 (bisection in [lo, hi]; inf if stable at hi, lo if unstable at lo)."""
    return _bandwidth_limit("thrust_gain_radps", "z", delay_s, plant_mass_factor, lo, hi, tol)


def _bandwidth_limit(field: str, channel: str, delay_s: float, plant_mass_factor: float, lo: float, hi: float,
                     tol: float) -> float:
    """The bandwidth ``field`` (rad/s) of an estimator at which ``channel``'s loop (T 0.3 s, PX4_SITL_LAG, SIH vehicle)
    with ``delay_s`` of unmodelled delay reaches rho = 1 (bisection in [lo, hi]; inf if stable at hi, lo if
    unstable at lo)."""
    from nrd.control.stability import closed_loop_matrix, nominal_plant_lag, predictor_linearisation

    cfg0 = px4_config(0.3, PX4_SITL_LAG)
    lin = predictor_linearisation(cfg0, channel)
    plant = dataclasses.replace(nominal_plant_lag(cfg0), mass_kg=plant_mass_factor * cfg0.mass_kg)

    def stable(w):
        return _rate(closed_loop_matrix(dataclasses.replace(cfg0, **{field: w}), channel, plant, delay_s,
                                        lin=lin)) > 0.0

    if stable(hi):
        return math.inf
    if not stable(lo):
        return lo
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return 0.5 * (lo + hi)


def thrust_gain_table(bandwidths=THRUST_GAIN_BANDWIDTHS) -> list[str]:
    """Table 6 of docs/stability.md (:func:`thrust_gain_rows` per bandwidth)."""
    rows = ["| w (rad/s) | z decay: nominal / mass x0.8 / x1.2 / thrust x0.85 / x1.15 (1/s) | estimator's slower root, "
            "mass x0.8 (closed form, 1/s) | worst over the whole matrix (1/s) | worst case | z delay margin nominal / "
            "mass x0.8 / x1.2 (ms) | x worst over mass / thrust (1/s) |", "|---|---|---|---|---|---|---|"]
    for w in bandwidths:
        r = thrust_gain_rows(w)
        root = f"{estimator_slowest_root(w, 1.25):.2f}" if w > 0 else "-"
        rows.append(f"| {w:g} | " + " / ".join(f"{v:.2f}" for v in r["rates"].values()) + f" | {root} | "
                    f"{r['worst']:.2f} | {r['where']} | " + " / ".join(f"{v:.0f}" for v in r["margins_ms"])
                    + f" | {r['x_worst']:.2f} |")
    return rows


DISTURBANCE_BANDWIDTHS = (0.0, 1.0, 2.0, 4.0)
#: the ladder's rungs (configs/sih.yaml nr_plus: horizon_s, mid_error_horizon_s, large_error_horizon_s)
RUNG_HORIZONS_S = (0.3, 0.6, 1.15)


def _dob_cfg(w_radps: float, horizon_s: float = 0.3, **over) -> NRConfig:
    """nr-plus on the SIH vehicle, PX4_SITL_LAG model, ladder off, with the disturbance observer at ``w_radps``."""
    return dataclasses.replace(px4_config(horizon_s, PX4_SITL_LAG), disturbance_observer_radps=float(w_radps), **over)


def disturbance_rows(w_radps: float, horizon_s: float = 0.3) -> dict:
    """x and z of nr-plus (SIH vehicle, plant = controller's model = PX4_SITL_LAG, ki 0.5) with the disturbance
    observer at ``w_radps`` (0 = off): decay rate (1/s) nominal, the worst over the one-factor matrix (0 ms; the
    cases unstable without the observer apart, ``<ch>_unstable_off``) and its case, the worst with 0 / 20 ms (x) or 0-80 ms (z) on the nominal plant added, and the delay margin (ms)."""
    from nrd.control.stability import closed_loop_matrix, max_extra_delay, predictor_linearisation, robustness_plants

    cfg = _dob_cfg(w_radps, horizon_s)
    plants = robustness_plants(cfg)
    out = {}
    for ch, delays in (("x", (0.0, 0.02)), ("z", (0.0, 0.02, 0.04, 0.08))):
        lin = predictor_linearisation(cfg, ch)
        lin0 = predictor_linearisation(_dob_cfg(0.0, horizon_s), ch)
        rates = {name: _rate(closed_loop_matrix(cfg, ch, p, lin=lin)) for name, p in plants}
        # cases that diverge without the observer already (x at T 0.3 s: dead time x2, lag x2; section 7) apart
        off = {name for name, p in plants if _rate(closed_loop_matrix(_dob_cfg(0.0, horizon_s), ch, p, lin=lin0)) < 0}
        out[ch + "_unstable_off"] = {name: rates[name] for name in sorted(off)}
        rates = {name: r for name, r in rates.items() if name not in off}
        where = min(rates, key=rates.get)
        with_delay = min(rates[where], *(_rate(closed_loop_matrix(cfg, ch, plants[0][1], L, lin=lin)) for L in delays))
        out[ch] = dict(nominal=rates["nominal"], worst=rates[where], where=where, with_delay=with_delay,
                       margin_ms=1000 * max_extra_delay(cfg, ch, plant=plants[0][1], hi_s=0.5))
    return out


def disturbance_bandwidth_limit(channel: str, delay_s: float = 0.0, plant_mass_factor: float = 1.0,
                                lo: float = 0.05, hi: float = 100.0, tol: float = 0.01) -> float:
    """The observer bandwidth (rad/s) at which ``channel``'s loop (T 0.3 s, PX4_SITL_LAG, SIH vehicle, ki 0.5) with
    ``delay_s`` of unmodelled delay reaches rho = 1 (inf: stable at ``hi``; ``lo``: unstable already at ``lo``)."""
    return _bandwidth_limit("disturbance_observer_radps", channel, delay_s, plant_mass_factor, lo, hi, tol)


def disturbance_steady_rows(d_mps2: float = 3.0, w_radps: float = 2.0) -> list[dict]:
    """The linear loop's fixed point under a constant ``d_mps2`` (x and z) per rung horizon, the offset integral on
    (ki 0.5) and frozen (ki 0: the ladder's long flow), observer off and at ``w_radps``:
    :func:`nrd.control.stability.disturbance_steady_state`."""
    from nrd.control.stability import disturbance_steady_state

    rows = []
    for T in RUNG_HORIZONS_S:
        for ki in (0.5, 0.0):
            for w in (0.0, w_radps):
                cfg = _dob_cfg(w, T, offset_ki_per_s=(ki, ki, ki, 0.0))
                for ch in ("x", "z"):
                    rows.append(dict(T=T, ki=ki, w=w, channel=ch, **disturbance_steady_state(cfg, ch, d_mps2)))
    return rows


def disturbance_table(bandwidths=DISTURBANCE_BANDWIDTHS) -> list[str]:
    """Table 7 of docs/stability.md: :func:`disturbance_rows` per bandwidth, :func:`disturbance_steady_rows`, and the
    bandwidth at rho = 1 (:func:`disturbance_bandwidth_limit`)."""
    rows = ["| w (rad/s) | x decay nominal / worst over the matrix (1/s) | x worst case (unstable at w = 0 too) | "
            "x worst with 20 ms (1/s) | "
            "x delay margin (ms) | z decay nominal / worst over the matrix (1/s) | z worst case | z worst with 0-80 ms "
            "(1/s) | z delay margin (ms) |", "|---|---|---|---|---|---|---|---|---|"]
    for w in bandwidths:
        r = disturbance_rows(w)
        x, z = r["x"], r["z"]
        bad = ", ".join(f"{k} {v:.2f}" for k, v in r["x_unstable_off"].items())
        rows.append(f"| {w:g} | {x['nominal']:.2f} / {x['worst']:.2f} | {x['where']} ({bad}) | {x['with_delay']:.2f} | "
                    f"{x['margin_ms']:.0f} | {z['nominal']:.2f} / {z['worst']:.2f} | {z['where']} | "
                    f"{z['with_delay']:.2f} | {z['margin_ms']:.0f} |")
    rows += ["", "| T (s) | ki | w (rad/s) | x error / d_hat / integral (m, m/s^2, m) | z error / d_hat / integral | "
             "rho(F) x / z |", "|---|---|---|---|---|---|"]
    st = disturbance_steady_rows()

    def f(v):
        return "-" if v is None else f"{v:+.3f}"

    for a, b in zip(st[0::2], st[1::2]):
        rows.append(f"| {a['T']:g} | {a['ki']:g} | {a['w']:g} | {f(a['position_m'])} / {f(a['d_hat'])} / "
                    f"{f(a['integral_m'])} | {f(b['position_m'])} / {f(b['d_hat'])} / {f(b['integral_m'])} | "
                    f"{a['rho']:.4f} / {b['rho']:.4f} |")
    rows += ["", "| channel | unmodelled delay (ms) | w at rho = 1 (rad/s; z: nominal / mass x0.8 / x1.2) |", "|---|---|---|"]
    for ch, delays in (("x", (0.0, 0.02, 0.04, 0.08)), ("z", (0.0, 0.04, 0.08))):
        for L in delays:
            txt = []
            for mf in ((1.0,) if ch == "x" else (1.0, 0.8, 1.2)):
                wl = disturbance_bandwidth_limit(ch, L, plant_mass_factor=mf)
                txt.append(">100" if math.isinf(wl) else ("unstable at w = 0 already" if wl <= 0.05 else f"{wl:.2f}"))
            rows.append(f"| {ch} | {1000 * L:.0f} | {' / '.join(txt)} |")
    return rows


def perturbation_table() -> list[str]:
    """Before (T 0.3 s, no schedule) / after (the defaults) on the point-mass sim: max error, settle time (5 cm),
    RMSE over the last 2 s."""
    nom_cfg = issue11_config()
    nom = nominal_plant(nom_cfg)

    def lagf(f):
        return dataclasses.replace(nom, dead_s=tuple(f * v for v in nom.dead_s), tau_s=tuple(f * v for v in nom.tau_s))

    circle = make_trajectory("circle_horizontal", period_s=3.14, ramp_s=0.0)
    cases = [("step 0.2 m (x)", None, dict(offset_m=(0.2, 0, 0))),
             ("step 1.0 m (x)", None, dict(offset_m=(1.0, 0, 0))),
             ("step 0.5 m (z)", None, dict(offset_m=(0, 0, 0.5))),
             ("kick 2 m/s (x)", None, dict(kick_mps=(2.0, 0, 0))),
             ("un-ramped circle, at rest on its start", None, dict(traj=circle, on_reference=False, duration_s=10.0)),
             ("un-ramped circle, 0.5 m off", None, dict(traj=circle, on_reference=False, offset_m=(0.5, 0, 0),
                                                         duration_s=10.0)),
             ("lag x2, step 0.5 m", lagf(2.0), dict(offset_m=(0.5, 0, 0))),
             ("lag x0.5, step 0.5 m", lagf(0.5), dict(offset_m=(0.5, 0, 0))),
             ("80 ms command delay, step 0.05 m", None, dict(offset_m=(0.05, 0, 0), cmd_delay_s=0.08)),
             ("80 ms pose age, step 0.5 m", None, dict(offset_m=(0.5, 0, 0), pose_delay_s=0.08)),
             ("drag x0, kick 1 m/s", dataclasses.replace(nom, drag_n_per_mps=(0.0, 0.0, 0.0)), dict(kick_mps=(1.0, 0, 0))),
             ("drag x3, kick 1 m/s", dataclasses.replace(nom, drag_n_per_mps=tuple(3 * v for v in nom.drag_n_per_mps)),
              dict(kick_mps=(1.0, 0, 0))),
             ("mass +20 %, step 0.5 m (x, z)", dataclasses.replace(nom, mass_kg=1.2 * nom.mass_kg),
              dict(offset_m=(0.5, 0, 0.5))),
             ("thrust -15 %, step 0.5 m (x, z)", dataclasses.replace(nom, thrust_gain=0.85), dict(offset_m=(0.5, 0, 0.5)))]
    rows = ["| case | before: max / settle / RMSE | after: max / settle / RMSE |", "|---|---|---|"]
    before = issue11_config(horizon_s=0.3, large_error_horizon_s=0.0)

    def fmt(r):
        if r.diverged:
            return "diverges"
        st = "never" if math.isinf(r.settle_s) else f"{r.settle_s:.2f} s"
        return f"{r.max_err_m:.3f} m / {st} / {1000 * r.rmse_after_m:.1f} mm"

    for name, plant, kw in cases:
        kw = dict(kw)
        kw.setdefault("duration_s", 8.0)
        pb = plant if plant is not None else nominal_plant(before)
        pa = plant if plant is not None else nom
        rows.append(f"| {name} | {fmt(simulate(before, pb, **kw))} | {fmt(simulate(nom_cfg, pa, **kw))} |")
    return rows


def blend_table(long_horizons_s=(1.15, 0.8)) -> list[str]:
    """Table 3 of docs/stability.md: the worst decay rate (1/s) over the robustness plants and 0 / 20 / 40 / 80 ms
    of unmodelled delay, with the large-error blend frozen at lam, per channel and long horizon."""
    from nrd.control.stability import closed_loop_matrix, predictor_linearisation, robustness_plants

    lams = (0.0, 0.25, 0.5, 0.75, 1.0)
    rows = ["| channel, T_long | " + " | ".join(f"lam {v:g}" if i == 0 else f"{v:g}" for i, v in enumerate(lams))
            + " |", "|---|" + "---|" * len(lams)]
    for t_long in long_horizons_s:
        cfg = issue11_config(large_error_horizon_s=float(t_long))
        long = dataclasses.replace(cfg, horizon_s=cfg.large_error_horizon_s)
        plants = robustness_plants(cfg)
        for ch in ("x", "z", "yaw"):
            lin, ll = predictor_linearisation(cfg, ch), predictor_linearisation(long, ch)
            rates = []
            for lam in lams:
                worst = max(float(np.max(np.abs(np.linalg.eigvals(
                    closed_loop_matrix(cfg, ch, p, L, lin=lin, blend=(ll, lam) if lam > 0 else None)))))
                    for _, p in plants for L in (0.0, 0.02, 0.04, 0.08))
                rates.append(-math.log(worst) / 0.01)
            rows.append(f"| {ch}, {t_long:g} s | " + " | ".join(f"{r:.2f}" for r in rates) + " |")
    return rows


#: the p, q time constants of table 8 (s): PX4 SITL's default loop (38 ms), MC_ROLL/PITCHRATE_K 0.6 (90 ms, nrd identify
#: on that PX4), and either side
RATE_TAUS_S = (0.025, 0.038, 0.060, 0.090, 0.120)


def _with_rate_tau(lag: dict, tau_s: float) -> dict:
    t = lag["actuator_tau_s"]
    return dict(lag, actuator_tau_s=(t[0], tau_s, tau_s, t[3]))


def rate_lag_rows(plant_tau_s: float, model_factors=(None, 0.8, 1.0, 1.25), horizon_s: float = 0.3) -> list[dict]:
    """x delay margin (ms) and decay rate (1/s) of nr-plus on a plant whose p, q tau is ``plant_tau_s``
    (PX4_SITL_LAG otherwise), the controller's model tau = configs/sih.yaml's (None) or factor x the plant's
    (1.0: the rate-lag estimator's fixed point, 0.8 / 1.25: its error either side)."""
    from nrd.control.stability import PlantLag, growth_per_s, max_extra_delay

    pl = _with_rate_tau(PX4_SITL_LAG, plant_tau_s)
    plant = PlantLag(pl["actuator_dead_s"], pl["actuator_tau_s"], pl["drag_n_per_mps"], SIH_VEHICLE["mass_kg"])
    out = []
    for f in model_factors:
        tau = PX4_SITL_LAG["actuator_tau_s"][1] if f is None else f * plant_tau_s
        cfg = px4_config(horizon_s, _with_rate_tau(PX4_SITL_LAG, tau))
        out.append({"model_tau_ms": 1e3 * tau, "factor": f, "margin_ms": 1e3 * max_extra_delay(cfg, "x", plant),
                    "decay_per_s": -growth_per_s(cfg, "x", plant)})
    return out


def rate_lag_table(taus_s=RATE_TAUS_S) -> list[str]:
    """Table 8 of docs/stability.md (:func:`rate_lag_rows` per plant tau)."""
    rows = ["| plant p, q tau (ms) | model = config's 38 ms: x margin (ms) / decay (1/s) | model 0.8 x plant | "
            "model = plant (the estimate's fixed point) | model 1.25 x plant |", "|---|---|---|---|---|"]
    for tau in taus_s:
        r = rate_lag_rows(tau)
        rows.append(f"| {1e3 * tau:.0f} | " + " | ".join(
            f"{x['margin_ms']:.0f} / {x['decay_per_s']:+.2f}" for x in r) + " |")
    return rows


if __name__ == "__main__":  # python3 -m nrd.bench.stability_sim [boundary|...|disturbance|rate_lag]
    import sys

    tables = {"boundary": boundary_table, "horizon": horizon_table, "blend": blend_table,
              "perturbation": perturbation_table, "px4": px4_table, "thrust_gain": thrust_gain_table,
              "disturbance": disturbance_table, "rate_lag": rate_lag_table}
    for w in sys.argv[1:] or list(tables):
        print("\n".join(tables[w]()))
        print()
