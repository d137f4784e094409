"""sitl_mock's unchecked per-tick paths give exactly the numbers of the public, checked functions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nrd.core.frames import (euler_from_quat, euler_from_rotmat, quat_from_rotmat, quat_from_rotmat_rows,
                             rotmat_from_quat)
from nrd.core.thrust_models import THRUST_MODEL_NAMES, make_thrust_model
from sitl_mock import battery as bt
from sitl_mock import physics as ph
from sitl_mock import wind as wd
from sitl_mock.px4.allocation import Allocator
from sitl_mock.px4.attitude_control import AttitudeController
from sitl_mock.px4.params import Px4Params
from sitl_mock.sim import SitlMock, _NormalBuffer
from sitl_mock.vehicle import list_vehicles, load_vehicle

RNG = np.random.default_rng(20261218)


def _unit_quat():
    q = RNG.standard_normal(4)
    return tuple(float(v) for v in q / np.linalg.norm(q))


def test_normal_buffer_gives_the_generators_sequence():
    plain, buffered = np.random.default_rng(7), _NormalBuffer(np.random.default_rng(7))
    assert isinstance(buffered, np.random.Generator)
    sizes = [3, 12, 12, 3, None, 1, 5000, 3, 12] * 50
    for n in sizes:
        a, b = plain.standard_normal(n), buffered.standard_normal(n)
        assert np.array_equal(np.asarray(a), np.asarray(b))
        assert isinstance(b, float) if n is None else (type(b) is list and all(type(v) is float for v in b))


@pytest.mark.parametrize("name", list_vehicles())
@pytest.mark.parametrize("dt", [0.002, 0.001, 0.004])
def test_fast_step_is_the_checked_step(name, dt):
    model = load_vehicle(name)
    h = model.hover_throttle
    for i in range(200):
        z = -5.0 if i % 4 else 0.0
        s = ph.PhysicsState((0.3, -0.2, z), tuple(float(v) for v in RNG.normal(0.0, 1.0, 3)), _unit_quat(),
                            tuple(float(v) for v in RNG.normal(0.0, 1.0, 3)),
                            tuple(float(v) for v in RNG.uniform(0.0, 1.0, 4)), z == 0.0)
        cmd = tuple(float(v) for v in np.clip(RNG.normal(h, 0.3, 4), 0.0, 1.0))
        wind = tuple(float(v) for v in RNG.normal(0.0, 2.0, 3))
        push = None if i % 3 else tuple(float(v) for v in RNG.normal(0.0, 5.0, 3))
        assert ph._step_fast(s, cmd, wind, dt, model, push) == ph.step(s, cmd, wind, dt, model, ext_force_ned_n=push)
        assert ph._specific_force_fast(s, wind, model) == ph.specific_force_frd(s, cmd, wind, model)
        assert ph.specific_force_frd(s, cmd, wind, model) == pytest.approx(_specific_force_ref(s, wind, model),
                                                                            rel=1e-12, abs=1e-12)
        assert ph._rotor_thrusts_fast(model, s.motor_u) == ph.rotor_thrusts_n(model, list(s.motor_u))


def _specific_force_ref(s, wind, model):
    """The accelerometer written out: (R^T drag(v - w) + (0, 0, -sum s_i F(u_i) / 4)) / m, or R^T (0, 0, -g) at rest."""
    R = rotmat_from_quat(s.quat_wxyz)
    thrust = sum(0.25 * si * model.thrust.force_from_throttle(u) for si, u in zip(model.rotor_thrust_scale, s.motor_u))
    g = 9.80665
    if s.on_ground:
        b = R.T @ (-np.asarray(wind))
        drag = -(np.asarray(model.drag_linear_n_per_mps) + np.asarray(model.drag_quadratic_n_per_mps2) * np.abs(b)) * b
        down = model.mass_kg * g + R[2] @ (drag - np.array([0.0, 0.0, thrust]))
        if not down < 0.0:
            return tuple(R.T @ np.array([0.0, 0.0, -g]))
    b = R.T @ (np.asarray(s.vel_ned_mps) - np.asarray(wind))
    drag = -(np.asarray(model.drag_linear_n_per_mps) + np.asarray(model.drag_quadratic_n_per_mps2) * np.abs(b)) * b
    return tuple((drag + np.array([0.0, 0.0, -thrust])) / model.mass_kg)


def test_fast_step_takes_the_checked_path_for_a_command_outside_0_1():
    model = load_vehicle("x500v2_paper")
    s = ph.initial_state(model, (0.0, 0.0, -3.0))
    cmd = (1.2, -0.1, 0.5, 0.5)
    assert ph._step_fast(s, cmd, (0.0, 0.0, 0.0), 0.002, model) == ph.step(s, cmd, (0.0, 0.0, 0.0), 0.002, model)
    with pytest.raises(ValueError, match="motor_cmd"):
        ph._step_fast(s, (math.nan, 0.5, 0.5, 0.5), (0.0, 0.0, 0.0), 0.002, model)


def test_scalar_euler_and_quaternion_match_frames():
    for i in range(2000):
        q = _unit_quat() if i % 100 else (math.sqrt(0.5), 0.0, math.sqrt(0.5) * (1 if i % 200 else -1), 0.0)
        assert euler_from_quat(q) == euler_from_rotmat(rotmat_from_quat(q))  # the scalar path, the array path
        R = rotmat_from_quat(q)
        assert quat_from_rotmat_rows(*(float(v) for v in R.ravel())) == tuple(float(v) for v in quat_from_rotmat(R))


@pytest.mark.parametrize("name", THRUST_MODEL_NAMES)
def test_force_function_is_force_from_throttle(name):
    params = {"n_rotors": 4, "k_n_per_radps2": 6e-6, "w_min_radps": 50.0, "w_max_radps": 1000.0} \
        if name == "generic_kw2" else None
    model = make_thrust_model(name, params)
    f = model._force_function()
    for u in [-0.5, 0.0, model.min_throttle, 1e-9, 0.3, 0.4709, 0.999999, 1.0, 1.5, *RNG.uniform(0.0, 1.0, 500)]:
        assert f(float(u)) == model.force_from_throttle(float(u))


@pytest.mark.parametrize("airmode", [0, 1, 2])
def test_unsaturated_allocation_shortcut_equals_px4_desaturation(airmode):
    alloc = Allocator(load_vehicle("x500v2_paper"), airmode)
    for _ in range(3000):
        tr, tp, ty = (float(v) for v in RNG.normal(0.0, 0.3, 3))
        thrust = float(RNG.uniform(-0.1, 1.1))
        full = alloc._result(alloc._desaturated(tr, tp, ty, -thrust), tr, tp, ty)
        assert alloc.allocate((tr, tp, ty), thrust) == full


def test_attitude_rate_setpoint_matches_the_matrix_form():
    ctl = AttitudeController(Px4Params())
    for _ in range(500):
        q, qd = _unit_quat(), _unit_quat()
        ys = float(RNG.normal(0.0, 1.0))
        R = rotmat_from_quat(q)
        rate = ctl.rate_setpoint(q, qd, ys)
        # the yaw feed-forward term is R^T e3 * yawspeed: with yawspeed NaN it is left out
        no_ff = ctl.rate_setpoint(q, qd, math.nan)
        for i in range(3):
            lim = ctl.rate_max[i]
            if abs(rate[i]) < lim and abs(no_ff[i]) < lim:
                assert rate[i] - no_ff[i] == pytest.approx(float(R[2, i]) * ys, abs=1e-12)


def test_fast_wind_step_is_the_gauss_markov_update():
    # g' = a g + sigma sqrt(1 - a^2) n, a = exp(-dt / tau), n ~ N(0, 1) per axis from the same Generator
    model = wd.WindModel((0.5, 0.0, 0.1), (0.3, 0.3, 0.1), (2.0, 1.0, 0.5))
    a = b = wd.initial_wind_state(model, np.random.default_rng(3))
    ra, rb, rr = np.random.default_rng(4), _NormalBuffer(np.random.default_rng(4)), np.random.default_rng(4)
    g = a.gust_ned_mps
    for _ in range(2000):
        a, b = wd.wind_step(a, 0.002, ra), wd._wind_step_fast(b, 0.002, rb)
        n = rr.standard_normal(3)
        g = tuple(math.exp(-0.002 / tau) * gk + sig * math.sqrt(1.0 - math.exp(-0.002 / tau) ** 2) * nk
                  for gk, tau, sig, nk in zip(g, model.gust_tau_s, model.gust_sigma_mps, n))
        assert a == b
        assert a.gust_ned_mps == pytest.approx(g, rel=1e-12, abs=1e-15)
    calm = wd.initial_wind_state(wd.WindModel((1.0, 2.0, 0.0)))
    assert wd._wind_step_fast(calm, 0.002, None) is calm


def _battery_ref(state, thrusts, dt, p):
    """Momentum-theory power and the high root of V^2 - ocv V + P R = 0, written out."""
    k = 1.0 / math.sqrt(2.0 * bt.AIR_DENSITY_KGPM3 * math.pi * p.rotor_radius_m ** 2)
    power = p.avionics_w + sum(max(t, 0.0) ** 1.5 * k for t in thrusts) / (p.figure_of_merit * p.drive_efficiency)
    ocv = p.cells * float(np.interp(min(max(state.soc, 0.0), 1.0), bt._SOC, bt._OCV))
    disc = ocv * ocv - 4.0 * power * p.internal_resistance_ohm
    v = 0.5 * (ocv + math.sqrt(disc)) if disc > 0 else 0.5 * ocv
    i = power / v if v > 0 else 0.0
    return max(0.0, state.soc - i * dt / (3600.0 * p.capacity_ah)), v, i


def test_battery_step_is_the_written_out_model():
    p = bt.BatteryParams(initial_soc=0.9)
    a = bt.initial_battery(p)
    for _ in range(5000):
        thrusts = tuple(float(v) for v in RNG.uniform(-1.0, 30.0, 4))
        ref = _battery_ref(a, thrusts, 0.5, p)
        a = bt.battery_step(a, thrusts, 0.5, p)
        assert (a.soc, a.voltage_v, a.current_a) == pytest.approx(ref, rel=1e-12, abs=1e-15)
    assert a.soc < 0.9
    for soc in (0.0, 0.05, 0.1, 0.2, 0.35, 0.5, 0.8, 1.0, -1.0, 2.0):
        assert bt.open_circuit_voltage_per_cell(soc) == pytest.approx(float(np.interp(min(max(soc, 0.0), 1.0),
                                                                                    bt._SOC, bt._OCV)), rel=1e-14)
    assert bt.open_circuit_voltage_per_cell(math.nan) == bt._OCV[-1]


def test_tick_uses_latest_publications_and_stays_deterministic():
    def run():
        mock = SitlMock("x500v2_paper", "realistic", seed=5)
        frames, estimates = [], []
        for k in range(1, 301):
            frames += mock.advance(k * 0.002)
            assert mock.estimate == mock.estimator.sample(mock.t_s, "odometry")
            assert mock.attitude_estimate == mock.estimator.sample(mock.t_s, "attitude")
            estimates.append(mock.estimate)
        return frames, estimates, mock.wind, mock.state

    assert run() == run()
