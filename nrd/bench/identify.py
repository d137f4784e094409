"""``nrd bench identify``: the actuator numbers of ``nr_plus`` (dead time + first-order lag) for a sitl_mock vehicle.

What nr-plus's lag model needs is how PX4 turns a command into the body rate
and the thrust the vehicle really has.  Here PX4's inner loop as sitl_mock runs
it (gyro filter, rate PID, allocation at 500 Hz, PX4 default gains, nothing
tuned) flies the vehicle's physics from hover:

* rates -- a pulse of ``amp`` rad/s for ``pulse_s`` on one body axis (roll, pitch,
  yaw in turn), the true body rate recorded;
* thrust -- a step of the collective thrust setpoint by +5 % of full throttle,
  the sum of the rotor thrusts recorded (N) against the commanded force.

Each response is fitted with K * FOPDT(command): y = K c(t - theta) filtered by
1 / (tau s + 1), theta and tau on a 1 ms grid (0-150 ms and 2-250 ms), K in
closed form, least squares over the record.  The same fit applied to the PX4 SIH
recording gives 38-39 ms / 51 ms (tests/unit/test_px4_rate_step_conformance.py).
"""

from __future__ import annotations

import numpy as np

__all__ = ["fit_fopdt", "identify_vehicle"]


def fit_fopdt(t, y, edges, thetas=np.arange(0.0, 0.1505, 0.001), taus=np.arange(0.002, 0.2505, 0.001)) -> dict:
    """Best {'dead_s', 'tau_s', 'gain', 'rms'} of y ~ K * FOPDT of the held command ``edges`` [(t_i, value_i)]."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    steps, prev = [], 0.0
    for te, v in edges:
        steps.append((te, v - prev))
        prev = v
    tau_col = taus[:, None]
    best = None
    for theta in thetas:
        g = np.zeros((len(taus), len(t)))
        for te, dv in steps:
            s = np.clip(t - te - theta, 0.0, None)[None, :]
            g += dv * (1.0 - np.exp(-s / tau_col))
        den = np.einsum("ij,ij->i", g, g)
        k = np.where(den > 0, (g @ y) / np.where(den > 0, den, 1.0), 0.0)
        rms = np.sqrt(np.mean((y[None, :] - k[:, None] * g) ** 2, axis=1))
        i = int(np.argmin(rms))
        if best is None or rms[i] < best["rms"]:
            best = {"dead_s": round(float(theta), 4), "tau_s": round(float(taus[i]), 4), "gain": round(float(k[i]), 4),
                    "rms": float(rms[i])}
    return best


def _hover(vehicle: str, dt: float):
    from sitl_mock.physics import initial_state
    from sitl_mock.px4.allocation import Allocator
    from sitl_mock.px4.params import Px4Params
    from sitl_mock.px4.rate_control import RateLoop
    from sitl_mock.vehicle import load_vehicle

    model = load_vehicle(vehicle)
    params = Px4Params()
    loop = RateLoop(params, Allocator(model, params.mc_airmode), dt)
    h = model.hover_throttle
    return model, loop, h, initial_state(model, (0.0, 0.0, -10.0), motor_u=(h,) * 4), loop.initial_state()


def _rate_pulse(vehicle: str, axis: int, amp: float, pulse_s: float, dt: float) -> dict:
    from sitl_mock.physics import step

    model, loop, h, s, ls = _hover(vehicle, dt)
    t_on, t_off, t_end = 0.2, 0.2 + pulse_s, 0.2 + pulse_s + 0.8
    ts, ys = [], []
    for k in range(round(t_end / dt)):
        t = k * dt
        sp = [0.0, 0.0, 0.0]
        if t_on <= t + 1e-9 < t_off:
            sp[axis] = amp
        ls, cmd = loop.step(ls, s.omega_frd_radps, sp, h)
        s = step(s, cmd, (0.0, 0.0, 0.0), dt, model)
        ts.append(t + dt)
        ys.append(s.omega_frd_radps[axis])
    return fit_fopdt(ts, ys, [(t_on, amp), (t_off, 0.0)])


def _thrust_step(vehicle: str, dt: float, delta: float = 0.05) -> dict:
    from sitl_mock.physics import rotor_thrusts_n, step

    model, loop, h, s, ls = _hover(vehicle, dt)
    f0 = sum(rotor_thrusts_n(model, s.motor_u))
    f1 = model.thrust.force_from_throttle(h + delta)
    t_on, t_end = 0.2, 0.7
    ts, ys = [], []
    for k in range(round(t_end / dt)):
        t = k * dt
        thr = h + delta if t + 1e-9 >= t_on else h
        ls, cmd = loop.step(ls, s.omega_frd_radps, (0.0, 0.0, 0.0), thr)
        s = step(s, cmd, (0.0, 0.0, 0.0), dt, model)
        ts.append(t + dt)
        ys.append(sum(rotor_thrusts_n(model, s.motor_u)) - f0)
    return fit_fopdt(ts, ys, [(t_on, f1 - f0)])


def identify_vehicle(vehicle: str, amp_radps: float = 0.3, pulse_s: float = 0.5, dt_s: float = 0.002) -> dict:
    """{'vehicle', 'channels': {thrust, p, q, r: fit}, 'actuator_dead_s', 'actuator_tau_s'} (module docstring)."""
    fits = {"thrust": _thrust_step(vehicle, dt_s)}
    for axis, name in enumerate(("p", "q", "r")):
        fits[name] = _rate_pulse(vehicle, axis, amp_radps, pulse_s, dt_s)
    order = ("thrust", "p", "q", "r")
    return {"vehicle": vehicle, "amp_radps": amp_radps, "pulse_s": pulse_s, "dt_s": dt_s, "channels": fits,
            "actuator_dead_s": [fits[c]["dead_s"] for c in order],
            "actuator_tau_s": [fits[c]["tau_s"] for c in order]}
