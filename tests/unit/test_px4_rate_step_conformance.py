"""Closed-loop conformance of sitl_mock's PX4 rate loop with real PX4 SITL (README section 11).

Setup, as recorded: PX4 SIH quadx (configs/vehicles/sih_quadx.yaml, sitl_mock.physics) hovering
at 2 m in rate mode, thrust held at the hover throttle, PX4 default gains, rate loop + control
allocation at 500 Hz (also 250 Hz, SIH's own 4 ms loop); the input is the recording's: square
pulses p = 0.5 rad/s lasting 0.4957 PX4 seconds (50 setpoints at 100 companion Hz, PX4's clock
runs at 0.9915x wall time), then p = 0, with the pulse edge at the three sub-grid phases the
recording had.  The response is measured as PX4 reports it: ATTITUDE.rollspeed =
vehicle_angular_velocity (the IMU_GYRO_CUTOFF-filtered gyro) at the attitude stamps on the
4 ms grid, here via sitl_mock.estimator (no noise).

Nothing is tuned: every gain, filter and time constant is a PX4 / SIH default.  The
metrics are defined so that, applied to the raw recording, they reproduce README section 11
(checked by ``test_metrics_reproduce_the_readme_on_the_recording``, which needs the
recording): lag = argmax of the correlation coefficient between the held command and the
response interpolated to 1 ms on [t_on - 0.3 s, t_on + 1.2 s]; t_x = first response sample
at or above x * amplitude after the edge (falling edge: at or below (1 - x) amplitude);
FOPDT = least squares of K * (first-order lag tau of the command delayed by theta) on the
same window, theta and tau on a 1 ms grid, K in closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nrd.core.frames import euler_from_quat
from sitl_mock.estimator import Estimator
from sitl_mock.physics import initial_state, step
from sitl_mock.px4.allocation import Allocator
from sitl_mock.px4.params import Px4Params
from sitl_mock.px4.rate_control import RateLoop
from sitl_mock.vehicle import load_vehicle

# README section 11 (pulses 1 / 2 / 3)
REC_LAG_MS = (81.0, 79.1, 80.4)  # cross-correlation lag, PX4 clock, ATTITUDE
REC_RISE_MS = {10: (30, 37), 50: (80, 82), 63: (93, 102), 90: (136, 145)}
REC_FALL_MS = {10: (37, 40), 50: (87, 89), 90: (143, 161)}
REC_PEAK = (0.536, 0.543)  # rad/s, at 200-250 ms
REC_FOPDT = {"theta_ms": (38, 39), "tau_ms": 51, "gain": 1.05}
PULSE_S = 0.4957  # 50 setpoints at 100 Hz companion time = 0.4957 s PX4 time (measured in the tlog)
PHASES_S = (0.00177, 0.00027, 0.00272)  # rising edges' phase in PX4's 4 ms grid, pulses 1-3 (tlog)
AMP = 0.5


# --- the measurement ------------------------------------------------------------------------------


def held(t, edges):
    """Zero-order hold of a command that takes value v at each (t_edge, v); 0 before the first."""
    out = np.zeros_like(np.asarray(t, float))
    for te, v in edges:
        out[np.asarray(t) >= te] = v
    return out


def xcorr_lag(t, y, edges, t_on, window=(-0.3, 1.2), max_lag_s=0.2):
    """(lag s, correlation coefficient) of y(t) against the held command, 0.1 ms lag steps."""
    tt = np.arange(t_on + window[0], t_on + window[1], 0.001)
    yc = np.interp(tt, t, y)
    yc = yc - yc.mean()
    best = (0.0, -2.0)
    for lag in np.arange(0.0, max_lag_s, 1e-4):
        u = held(tt - lag, edges)
        u = u - u.mean()
        den = math.sqrt(float(u @ u) * float(yc @ yc))
        c = float(u @ yc) / den if den > 0 else -2.0
        if c > best[1]:
            best = (float(lag), c)
    return best


def edge_times(t, y, t_edge, amp, rising=True, fracs=(10, 50, 63, 90), span=0.5):
    """ms after the edge of the first sample beyond each fraction of the step."""
    sel = (t >= t_edge) & (t < t_edge + span)
    tt, yy = t[sel] - t_edge, y[sel]
    out = {}
    for f in fracs:
        hit = yy >= f / 100 * amp if rising else yy <= amp * (1 - f / 100)
        out[f] = float(tt[np.argmax(hit)]) * 1e3 if hit.any() else math.nan
    return out


def peak(t, y, t_on, span=0.5):
    sel = (t >= t_on) & (t < t_on + span)
    i = int(np.argmax(y[sel]))
    return float(y[sel][i]), float(t[sel][i] - t_on) * 1e3


def fopdt_fit(t, y, edges, t_on, window=(-0.3, 1.2)):
    """{'theta_ms', 'tau_ms', 'gain', 'rms'} of y ~ K * FOPDT(command)."""
    sel = (t >= t_on + window[0]) & (t <= t_on + window[1])
    tt, yy = t[sel], y[sel]
    steps, prev = [], 0.0
    for te, v in edges:
        steps.append((te, v - prev))
        prev = v
    taus = np.arange(0.020, 0.100, 0.001)[:, None]
    best = None
    for theta in np.arange(0.020, 0.070, 0.001):
        g = np.zeros((len(taus), len(tt)))
        for te, dv in steps:
            s = np.clip(tt - te - theta, 0.0, None)[None, :]
            g += dv * (1.0 - np.exp(-s / taus))
        k = (g @ yy) / np.einsum("ij,ij->i", g, g)
        rms = np.sqrt(np.mean((yy[None, :] - k[:, None] * g) ** 2, axis=1))
        i = int(np.argmin(rms))
        if best is None or rms[i] < best["rms"]:
            best = {"theta_ms": theta * 1e3, "tau_ms": float(taus[i, 0]) * 1e3, "gain": float(k[i]), "rms": float(rms[i])}
    return best


# --- the simulation -------------------------------------------------------------------------------


def simulate(dt=0.002, phase=0.0, axis=0, amp=AMP, pulse_s=PULSE_S, after_s=1.2, lead_s=0.6, params=None):
    """Hover, one rate pulse on ``axis``; returns (t, rate at the ATTITUDE stamps, t_on, t_off, edges, final state)."""
    params = params or Px4Params()
    model = load_vehicle("sih_quadx")
    loop = RateLoop(params, Allocator(model, params.mc_airmode), dt)
    h = model.hover_throttle
    s = initial_state(model, (0.0, 0.0, -2.0), motor_u=(h,) * 4)
    ls = loop.initial_state()
    est = Estimator()
    t_on = lead_s + phase
    t_off = t_on + pulse_s
    t_att, y = [], []
    for k in range(round((t_off + after_s) / dt)):
        t = k * dt
        sp = [0.0, 0.0, 0.0]
        if t_on <= t + 1e-9 < t_off:  # the setpoint in force when this tick runs
            sp[axis] = amp
        ls, cmd = loop.step(ls, s.omega_frd_radps, sp, h)
        est.update(t, s, ls.gyro.rate)
        e = est.sample(t, "attitude")
        if e is not None and (not t_att or e.timestamp_s > t_att[-1]):
            t_att.append(e.timestamp_s)
            y.append(e.omega_frd_radps[axis])
        s = step(s, cmd, (0.0, 0.0, 0.0), dt, model)
    return np.array(t_att), np.array(y), t_on, t_off, [(t_on, amp), (t_off, 0.0)], s


# --- the measurement, checked on closed forms --------------------------------------------------------


def test_metrics_on_a_known_first_order_plus_dead_time_response():
    theta, tau, gain = 0.040, 0.050, 1.05
    t = np.arange(0.0, 2.0, 0.004)
    t_on, t_off = 0.5, 0.5 + PULSE_S
    edges = [(t_on, AMP), (t_off, 0.0)]
    y = np.zeros_like(t)
    for te, dv in ((t_on, AMP), (t_off, -AMP)):
        y += gain * dv * (1 - np.exp(-np.clip(t - te - theta, 0, None) / tau))
    f = fopdt_fit(t, y, edges, t_on)
    assert f["theta_ms"] == pytest.approx(40.0, abs=1e-6) and f["tau_ms"] == pytest.approx(50.0, abs=1e-6)
    assert f["gain"] == pytest.approx(gain, rel=1e-9) and f["rms"] < 1e-9
    # t_x of a first-order lag: theta + tau ln(1 / (1 - x / gain)), rounded up to the next 4 ms sample
    for x, got in edge_times(t, y, t_on, AMP).items():
        exact = theta + tau * math.log(1 / (1 - x / 100 / gain))
        assert exact * 1e3 <= got < exact * 1e3 + 4.0 + 1e-9
    delayed = held(t - 0.08, edges)
    lag, corr = xcorr_lag(t, delayed, edges, t_on)
    assert lag == pytest.approx(0.08, abs=1e-3) and corr > 0.99  # 4 ms samples, interpolated: not exactly 1


# --- conformance ------------------------------------------------------------------------------------


@pytest.mark.parametrize("dt", [0.002, 0.004], ids=["500Hz", "250Hz"])
def test_roll_rate_pulse_matches_px4_recording(dt):
    lags, peaks = [], []
    for phase in PHASES_S:
        t, y, t_on, t_off, edges, _ = simulate(dt, phase)
        lag, corr = xcorr_lag(t, y, edges, t_on)
        rise = edge_times(t, y, t_on, AMP)
        fall = edge_times(t, y, t_off, AMP, rising=False, fracs=(10, 50, 90))
        pk, pk_ms = peak(t, y, t_on)
        fit = fopdt_fit(t, y, edges, t_on)
        lags.append(lag)
        peaks.append(pk)
        # recording: 79.1-81.0 ms; tolerance 80 +- 6 ms
        assert 74.0 <= lag * 1e3 <= 86.0 and corr > 0.96
        # recording: t10 30-37, t50 80-82, t63 93-102, t90 136-145 ms
        assert 27.0 <= rise[10] <= 42.0 and 75.0 <= rise[50] <= 88.0
        assert 88.0 <= rise[63] <= 106.0 and 128.0 <= rise[90] <= 152.0
        # recording: falling t10 37-40, t50 87-89, t90 143-161 ms
        assert 32.0 <= fall[10] <= 45.0 and 78.0 <= fall[50] <= 95.0 and 130.0 <= fall[90] <= 166.0
        # recording: peak 0.536-0.543 rad/s (+8 %) at 200-250 ms; tolerance overshoot +3..+13 %
        assert AMP * 1.03 <= pk <= AMP * 1.13 and 180.0 <= pk_ms <= 270.0
        # recording: dead time 38-39 ms, tau 51 ms, gain 1.05, rms 0.02 rad/s (noise and non-first-order shape)
        assert 32.0 <= fit["theta_ms"] <= 46.0 and 42.0 <= fit["tau_ms"] <= 60.0
        assert 1.02 <= fit["gain"] <= 1.08 and fit["rms"] < 0.03
    # the sub-grid phase of the edge moves the lag by at most one loop period
    assert max(lags) - min(lags) <= dt + 1.5e-3


def test_pitch_responds_like_roll():
    tr, yr, t_on, _, edges, _ = simulate(phase=0.001, axis=0)
    tp, yp, _, _, _, _ = simulate(phase=0.001, axis=1)
    assert np.allclose(yr, yp, atol=1e-9)  # SIH: Ixx = Iyy, equal arms, equal gains


def test_one_rad_per_s_roll_peaks_near_1_08():
    # PX4_MAVLINK.md, timing on PX4 SITL: "a 1 rad/s roll or pitch command peaks at ~1.08 rad/s"
    t, y, t_on, _, _, _ = simulate(amp=1.0, pulse_s=0.8, after_s=0.3)
    assert peak(t, y, t_on, span=0.8)[0] == pytest.approx(1.08, abs=0.03)


def test_yaw_rate_response_matches_px4_sitl():
    # PX4_MAVLINK.md: "yaw is slower (1.5 rad/s command reaches ~1.36 rad/s, ~48 deg in 1 s, and coasts
    # ~0.5 s after the command drops)"; the MC_YAW_TQ_CUTOFF 2 Hz torque lowpass is part of it
    t, y, t_on, t_off, _, s_end = simulate(axis=2, amp=1.5, pulse_s=1.0, after_s=0.0)
    at_drop = y[np.searchsorted(t, t_off) - 1]
    assert at_drop == pytest.approx(1.36, abs=0.05)
    t, y, t_on, t_off, _, s_after = simulate(axis=2, amp=1.5, pulse_s=1.0, after_s=1.5)
    yaw_at_drop = math.degrees(euler_from_quat(s_end.quat_wxyz)[2])
    assert yaw_at_drop == pytest.approx(48.0, abs=5.0)
    coast = t[np.argmax((t > t_off) & (y < 0.1 * at_drop))] - t_off  # time to fall below 10 % of the rate
    assert 0.4 <= coast <= 0.8


# --- against the raw recording (tests/data/px4_reference, via tests/conformance/reference.py) ---------


def _recorded_pulses():
    from tests.conformance import reference as ref

    r = ref.rate_step_response()
    tc, pc = (np.asarray(v, float) for v in r["command"])
    ta, pa = (np.asarray(v, float) for v in r["attitude"])
    changes = np.flatnonzero(np.diff(pc) != 0) + 1
    out = []
    for p in r["pulses"]:
        t_on, t_off = p["t_on"], p["t_off"]
        near = changes[(tc[changes] > t_on - 0.6) & (tc[changes] < t_on + 1.3)]
        out.append((ta, pa, t_on, t_off, [(float(tc[i]), float(pc[i])) for i in near]))
    return out


@pytest.mark.slow
def test_metrics_reproduce_the_readme_on_the_recording():
    """Our definitions applied to the recorded data give README section 11's numbers.

    tests/conformance/reference.py maps command times with PX4's own TIMESYNC requests (continuous
    PX4 time); the README used the companion's TIMESYNC replies, whose tc1 is PX4's 4 ms lockstep
    clock (a floor), which puts its command times ~2 ms earlier: hence lags ~2 ms shorter here.
    """
    pulses = _recorded_pulses()
    assert len(pulses) == 3
    for (t, y, t_on, t_off, edges), lag_readme in zip(pulses, REC_LAG_MS):
        lag, corr = xcorr_lag(t, y, edges, t_on)
        assert lag * 1e3 == pytest.approx(lag_readme - 2.0, abs=2.0) and corr == pytest.approx(0.967, abs=0.002)
        rise = edge_times(t, y, t_on, AMP)
        for f, (lo, hi) in REC_RISE_MS.items():
            assert lo - 3.0 <= rise[f] <= hi + 1.0
        fit = fopdt_fit(t, y, edges, t_on)
        assert 33.0 <= fit["theta_ms"] <= 42.0 and 48.0 <= fit["tau_ms"] <= 53.0
        assert fit["gain"] == pytest.approx(REC_FOPDT["gain"], abs=0.01) and fit["rms"] == pytest.approx(0.02, abs=0.001)


@pytest.mark.slow
def test_simulated_response_traces_the_recorded_one():
    """Sim vs recorded rollspeed, edge phase and pulse length taken from each recorded pulse."""
    for t_rec, y_rec, t_on, t_off, _ in _recorded_pulses():
        t, y, t0, _, _, _ = simulate(0.002, t_on % 0.004, pulse_s=t_off - t_on)
        grid = np.arange(-0.2, 1.2, 0.004)
        d = np.interp(grid + t0, t, y) - np.interp(grid + t_on, t_rec, y_rec)
        # the recorded rollspeed has SIH's gyro noise (~0.01 rad/s after the filter): the rest is model error
        assert np.sqrt(np.mean(d * d)) < 0.012 and np.abs(d).max() < 0.045
