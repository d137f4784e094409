"""sitl_mock.physics against independent derivations.

References used here, none of them the module's own code: closed forms (free fall,
constant torque, first-order lag, damped spin), invariants (energy, world angular
momentum), a second integrator (scipy DOP853 at rtol 1e-12 on the equations written out
below with numpy, nrd.core.frames and np.cross), PX4 SIH's force/torque formulas typed in
from sih.cpp, and rotor forces computed by hand from the airframe numbers in
PX4_MAVLINK.md (project notes).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from nrd.core.frames import euler_from_quat, quat_from_euler, quat_multiply, rotmat_from_quat
from sitl_mock import physics
from sitl_mock.physics import MAX_STEP_S, PhysicsState, initial_state, rotor_wrench_frd, specific_force_frd, step
from sitl_mock.vehicle import list_vehicles, load_vehicle

G = 9.80665
K_X500 = 8.54858e-6  # N/(rad/s)^2, gz x500 motorConstant; w = 1000 u
K_IRIS = 5.84e-6  # gazebo-classic iris; w = 1000 u + 100
DT = 0.002
VEHICLES = ["iris", "sih_quadx", "x500", "x500v2_paper"]
ZERO3 = (0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def models():
    return {name: load_vehicle(name) for name in VEHICLES}


def no_drag(model):
    return dataclasses.replace(model, drag_linear_n_per_mps=ZERO3, drag_quadratic_n_per_mps2=ZERO3, angular_drag_nm_per_radps=0.0)


def in_air(model, z=-50.0, u=(0.0, 0.0, 0.0, 0.0), vel=ZERO3, quat=(1.0, 0.0, 0.0, 0.0), omega=ZERO3):
    return PhysicsState((0.0, 0.0, z), tuple(vel), tuple(quat), tuple(omega), tuple(u), False)


def run(state, cmd, model, seconds, dt=DT, wind=ZERO3):
    for _ in range(round(seconds / dt)):
        state = step(state, cmd, wind, dt, model)
    return state


def quat_distance(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return min(np.linalg.norm(a - b), np.linalg.norm(a + b))


def test_all_shipped_vehicles_are_covered():
    assert sorted(list_vehicles()) == VEHICLES


def test_constant_rate_rotation_matches_quaternion_exponential(models):
    """Spherical inertia, no torque: omega is constant and q(t) = q0 (x) exp(omega t / 2)."""
    m = dataclasses.replace(no_drag(models["x500"]), inertia_kgm2=(0.03, 0.03, 0.03))
    omega = np.array([0.7, -1.3, 2.1])
    q0 = quat_from_euler(0.3, -0.2, 1.0)
    s = run(in_air(m, z=-1e4, quat=q0, omega=omega), (0.0,) * 4, m, 2.0)
    t = 2.0
    angle = np.linalg.norm(omega) * t
    axis = omega / np.linalg.norm(omega)
    dq = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
    assert quat_distance(s.quat_wxyz, quat_multiply(q0, dq)) < 1e-10
    np.testing.assert_allclose(s.omega_frd_radps, omega, atol=1e-13)


# --- equilibrium, free fall ------------------------------------------------------------------------


@pytest.mark.parametrize("name", VEHICLES)
def test_hover_is_an_equilibrium(models, name):
    m = models[name]
    h = m.hover_throttle
    s0 = in_air(m, z=-10.0, u=(h,) * 4)
    s = run(s0, (h,) * 4, m, 2.0)
    drift = np.linalg.norm(np.subtract(s.pos_ned_m, s0.pos_ned_m))
    assert drift < 1e-3
    assert max(abs(w) for w in s.omega_frd_radps) < 1e-9
    assert quat_distance(s.quat_wxyz, (1, 0, 0, 0)) < 1e-9


def _idle_force_n(name: str) -> float:
    """Collective thrust at u = 0, from the airframe notes."""
    return 4 * K_IRIS * 100.0**2 if name == "iris" else 0.0  # iris: w = 100 rad/s at u = 0 (armed idle)


@pytest.mark.parametrize("name", VEHICLES)
def test_free_fall_is_parabolic(models, name):
    """Motors at 0, drag zeroed: z(t) = z0 + v0 t + (g - F0/m) t^2 / 2, x and y uniform."""
    m = no_drag(models[name])
    a = G - _idle_force_n(name) / m.mass_kg
    v0 = (1.5, -0.5, -3.0)
    s = in_air(m, z=-500.0, vel=v0)
    for k in range(1, 501):
        s = step(s, (0.0,) * 4, ZERO3, DT, m)
        if k % 100 == 0:
            t = k * DT
            assert s.pos_ned_m[2] == pytest.approx(-500.0 + v0[2] * t + 0.5 * a * t * t, abs=1e-9)
            assert s.vel_ned_mps[2] == pytest.approx(v0[2] + a * t, abs=1e-10)
            assert s.pos_ned_m[0] == pytest.approx(v0[0] * t, abs=1e-10)
            assert s.pos_ned_m[1] == pytest.approx(v0[1] * t, abs=1e-10)
    assert not s.on_ground


# --- torques ------------------------------------------------------------------------------------------


def test_roll_pair_torque_step_gives_analytic_roll_acceleration(models):
    """x500, right rotors (0 FR, 3 RR) at 0.8, left (1 RL, 2 FL) at 0.7.

    f = k (1000 u)^2; the right pair sits at y = +0.174 m (FRD): tau_x = -2 * 0.174 (f_r - f_l),
    so p(t) = tau_x / Ixx * t (no gyroscopic term while omega is along x).  Negative:
    the right side lifts, the vehicle rolls left.
    """
    m = models["x500"]
    f_r, f_l = K_X500 * 800.0**2, K_X500 * 700.0**2
    tau_x = -2 * 0.174 * (f_r - f_l)
    p_dot = tau_x / 0.02166666666666667
    u = (0.8, 0.7, 0.7, 0.8)
    s = run(in_air(m, u=u), u, m, 0.1)
    p, q, r = s.omega_frd_radps
    assert p == pytest.approx(p_dot * 0.1, rel=1e-12)
    assert p < 0.0
    assert abs(q) < 1e-12 and abs(r) < 1e-12
    roll, pitch, _ = euler_from_quat(s.quat_wxyz)
    assert roll == pytest.approx(0.5 * p_dot * 0.1**2, rel=1e-9)
    assert abs(pitch) < 1e-12


def test_sih_roll_step_with_angular_damping(models):
    """SIH: tau_x = L T_MAX (-u0 + u1 + u2 - u3), Ixx p' = tau_x - KDW p:
    p(t) = tau_x / KDW (1 - exp(-KDW t / Ixx))."""
    m = models["sih_quadx"]
    u = (0.45, 0.55, 0.55, 0.45)
    tau_x = 0.2 * 5.0 * (-0.45 + 0.55 + 0.55 - 0.45)
    s = run(in_air(m, u=u), u, m, 0.5)
    expected = tau_x / 0.025 * (1.0 - math.exp(-0.025 * 0.5 / 0.025))
    assert s.omega_frd_radps[0] == pytest.approx(expected, rel=1e-10)
    assert s.omega_frd_radps[0] > 0.0  # left side stronger: rolls right


@pytest.mark.parametrize("name", VEHICLES)
def test_ccw_rotors_faster_yaw_the_vehicle_right(models, name):
    """A CCW prop (seen from above) is driven CCW; its reaction torque on the body is CW
    seen from above, which is positive about the FRD z (down) axis: a right turn.

    PX4 quad-X: rotors 0 (FR) and 1 (RL) are CCW (KM > 0).  Raising them by the same amount
    as lowering 2 and 3 keeps roll and pitch balanced; r' = sum(km_i f_i) / Izz.
    """
    m = models[name]
    h = m.hover_throttle
    u = (h + 0.05, h + 0.05, h - 0.05, h - 0.05)
    f = [0.25 * m.thrust.force_from_throttle(c) for c in u]
    km = abs(m.rotor_km[0])
    r_dot = km * (f[0] + f[1] - f[2] - f[3]) / m.inertia_kgm2[2]
    assert r_dot > 0.0
    s = run(in_air(m, u=u), u, m, 0.2)
    p, q, r = s.omega_frd_radps
    damping = math.exp(-m.angular_drag_nm_per_radps * 0.2 / m.inertia_kgm2[2])
    kw = m.angular_drag_nm_per_radps
    expected_r = r_dot * 0.2 if kw == 0 else r_dot * m.inertia_kgm2[2] / kw * (1 - damping)
    assert r == pytest.approx(expected_r, rel=1e-9)
    assert r > 0.0
    assert euler_from_quat(s.quat_wxyz)[2] > 0.0  # heading turned clockwise seen from above (N -> E)
    if name != "iris":  # iris: 0.22 m front vs 0.20 m rear lateral arms, so the pairs are not balanced in roll
        assert abs(p) < 1e-9 and abs(q) < 1e-9


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4))
def test_sih_wrench_matches_sih_cpp(u):
    """sih.cpp generate_force_and_torques, quadcopter, with the SIH_* defaults typed in."""
    m = load_vehicle("sih_quadx")
    t_max, q_max, l_roll, l_pitch = 5.0, 0.1, 0.2, 0.2
    thrust, (tx, ty, tz) = rotor_wrench_frd(u, m)
    assert thrust == pytest.approx(t_max * sum(u), abs=1e-12)
    assert tx == pytest.approx(l_roll * t_max * (-u[0] + u[1] + u[2] - u[3]), abs=1e-12)
    assert ty == pytest.approx(l_pitch * t_max * (u[0] - u[1] + u[2] - u[3]), abs=1e-12)
    assert tz == pytest.approx(q_max * (u[0] + u[1] - u[2] - u[3]), abs=1e-12)


def test_x500_wrench_by_hand():
    """Rotor thrust k (1000 u)^2 at the sdf's rotor positions, cross product done with numpy."""
    m = load_vehicle("x500")
    u = (0.61, 0.72, 0.83, 0.54)
    f = [K_X500 * (1000 * c) ** 2 for c in u]
    pos = [(0.174, 0.174, 0), (-0.174, -0.174, 0), (0.174, -0.174, 0), (-0.174, 0.174, 0)]
    tau = sum(np.cross(r, (0, 0, -fi)) for r, fi in zip(pos, f)) + np.array([0, 0, 0.016 * (f[0] + f[1] - f[2] - f[3])])
    thrust, torque = rotor_wrench_frd(u, m)
    assert thrust == pytest.approx(sum(f), rel=1e-13)
    np.testing.assert_allclose(torque, tau, rtol=1e-12, atol=1e-15)


# --- invariants ------------------------------------------------------------------------------------------


def tumbling_model(models):
    """x500 without drag, with three distinct principal moments (a full 3-D tumble)."""
    return dataclasses.replace(no_drag(models["x500"]), inertia_kgm2=(0.02, 0.03, 0.045))


def test_energy_is_conserved_while_tumbling(models):
    m = tumbling_model(models)
    inertia = np.array(m.inertia_kgm2)
    s = in_air(m, z=-1000.0, vel=(2.0, -1.0, -5.0), quat=quat_from_euler(0.4, 0.2, -0.5), omega=(3.0, -2.0, 5.0))

    def energy(st_):
        v, w = np.array(st_.vel_ned_mps), np.array(st_.omega_frd_radps)
        return 0.5 * m.mass_kg * v @ v + 0.5 * w @ (inertia * w) - m.mass_kg * G * st_.pos_ned_m[2]

    def rot_energy(st_):
        w = np.array(st_.omega_frd_radps)
        return 0.5 * w @ (inertia * w)

    e0, r0 = energy(s), rot_energy(s)
    end = run(s, (0.0,) * 4, m, 5.0)
    assert end.pos_ned_m[2] < -800  # still well in the air
    assert abs(energy(end) - e0) / abs(e0) < 1e-6
    assert abs(rot_energy(end) - r0) / r0 < 1e-6


def test_torque_free_rotation_conserves_world_angular_momentum(models):
    """L_world = R(q) I omega is constant; spin near the intermediate axis (it flips)."""
    m = tumbling_model(models)
    inertia = np.array(m.inertia_kgm2)
    s = in_air(m, z=-1000.0, omega=(0.05, 4.0, 0.05))

    def momentum(st_):
        return rotmat_from_quat(st_.quat_wxyz) @ (inertia * np.array(st_.omega_frd_radps))

    l0 = momentum(s)
    q_min = s.omega_frd_radps[1]
    for _ in range(10):
        s = run(s, (0.0,) * 4, m, 0.5)
        q_min = min(q_min, s.omega_frd_radps[1])
        assert np.linalg.norm(momentum(s) - l0) / np.linalg.norm(l0) < 1e-6
    assert q_min < 0.0  # the Dzhanibekov flip happened: a real tumble, not a steady spin


# --- a second integrator on the equations written out independently -----------------------------------


def reference_ode(m, cmd, wind, per_rotor_force):
    """The rigid body + motor lag ODE with numpy, nrd.core.frames and np.cross (state: p, v, q, w, u)."""
    inertia = np.array(m.inertia_kgm2)
    pos = [np.array([m.rotor_px_m[i], m.rotor_py_m[i], 0.0]) for i in range(4)]
    c1, c2 = np.array(m.drag_linear_n_per_mps), np.array(m.drag_quadratic_n_per_mps2)
    cmd = np.asarray(cmd, dtype=float)

    def f(_t, x):
        v, q, w, u = x[3:6], x[6:10], x[10:13], x[13:17]
        R = rotmat_from_quat(q / np.linalg.norm(q))
        fr = np.array([per_rotor_force(c) for c in u])
        air = R.T @ (v - np.asarray(wind))
        force_body = -(c1 + c2 * np.abs(air)) * air + np.array([0.0, 0.0, -fr.sum()])
        torque = sum(np.cross(pos[i], [0.0, 0.0, -fr[i]]) for i in range(4)) + np.array([0.0, 0.0, np.dot(m.rotor_km, fr)])
        w_dot = (torque - np.cross(w, inertia * w) - m.angular_drag_nm_per_radps * w) / inertia
        tau = np.where(cmd > u, m.motor_tau_up_s, m.motor_tau_down_s)
        return np.concatenate([v, R @ force_body / m.mass_kg + [0.0, 0.0, G], 0.5 * quat_multiply(q, np.r_[0.0, w]), w_dot, (cmd - u) / tau])

    return f


def pack(s):
    return np.concatenate([s.pos_ned_m, s.vel_ned_mps, s.quat_wxyz, s.omega_frd_radps, s.motor_u])


CASES = {
    # name: (vehicle, per-rotor force by hand, start u, command, wind, extra drag)
    "x500": ("x500", lambda u: K_X500 * (1000 * u) ** 2, (0.70, 0.80, 0.75, 0.78), (0.90, 0.60, 0.85, 0.65), (3.0, -2.0, 0.5), None),
    "sih": ("sih_quadx", lambda u: 5.0 * u, (0.50, 0.45, 0.55, 0.48), (0.30, 0.70, 0.60, 0.40), (-2.0, 1.0, -0.3), None),
    "iris_quadratic_drag": (
        "iris",
        lambda u: K_IRIS * (1000 * u + 100) ** 2,
        (0.70, 0.72, 0.69, 0.71),
        (0.95, 0.50, 0.90, 0.55),
        (4.0, 3.0, 0.0),
        (0.05, 0.08, 0.12),
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_matches_an_independent_high_accuracy_integration(models, case):
    name, rotor_force, u0, cmd, wind, quad = CASES[case]
    m = models[name]
    if quad is not None:
        m = dataclasses.replace(m, drag_quadratic_n_per_mps2=quad)
    s0 = in_air(m, z=-100.0, u=u0, vel=(1.0, -2.0, 0.5), quat=quat_from_euler(0.2, -0.3, 0.8), omega=(1.0, -0.5, 2.0))
    t_end = 0.6
    ref = solve_ivp(reference_ode(m, cmd, wind, rotor_force), (0.0, t_end), pack(s0), method="DOP853", rtol=1e-12, atol=1e-12)
    x_ref = ref.y[:, -1]
    s = run(s0, cmd, m, t_end, wind=wind)
    x = pack(s)
    np.testing.assert_allclose(x[0:3], x_ref[0:3], atol=1e-7)  # position, m
    np.testing.assert_allclose(x[3:6], x_ref[3:6], atol=1e-7)  # velocity, m/s
    assert quat_distance(x[6:10], x_ref[6:10] / np.linalg.norm(x_ref[6:10])) < 1e-7
    np.testing.assert_allclose(x[10:13], x_ref[10:13], atol=1e-6)  # rates, rad/s
    np.testing.assert_allclose(x[13:17], x_ref[13:17], atol=1e-10)  # motor states (exact lag)


def test_rk4_is_fourth_order(models):
    """Halving the step divides the error against the reference by ~16."""
    name, rotor_force, u0, cmd, wind, _ = CASES["x500"]
    m = models[name]
    s0 = in_air(m, z=-100.0, u=u0, quat=quat_from_euler(0.2, -0.3, 0.8), omega=(6.0, -4.0, 8.0))
    t_end = 0.4
    ref = solve_ivp(reference_ode(m, cmd, wind, rotor_force), (0.0, t_end), pack(s0), method="DOP853", rtol=1e-13, atol=1e-13)
    x_ref = ref.y[:, -1]
    errors = []
    for h in (MAX_STEP_S, MAX_STEP_S / 2):
        x = pack(run(s0, cmd, m, t_end, dt=h, wind=wind))
        errors.append(np.linalg.norm(x[3:13] - x_ref[3:13]))
    assert errors[0] > 1e-10  # well above round-off, so the ratio means something
    assert 12.0 < errors[0] / errors[1] < 20.0


def test_long_dt_is_split_into_equal_substeps(models):
    m = models["x500"]
    s0 = in_air(m, u=(0.7,) * 4, omega=(1.0, 2.0, 3.0))
    cmd = (0.8, 0.6, 0.75, 0.7)
    one = step(s0, cmd, (1.0, 0.0, 0.0), 0.01, m)
    five = s0
    for _ in range(5):
        five = step(five, cmd, (1.0, 0.0, 0.0), 0.002, m)
    for a, b in zip(pack(one), pack(five)):
        assert a == pytest.approx(b, rel=1e-14, abs=1e-15)


# --- motors ------------------------------------------------------------------------------------------------


def crossing_time(model, u_start, cmd, level, dt=0.0005):
    """First time the lagged actuator state of rotor 0 crosses ``level`` (linear interpolation)."""
    s = in_air(model, z=-1e3, u=(u_start,) * 4)
    t, prev = 0.0, u_start
    while t < 1.0:
        s = step(s, (cmd,) * 4, ZERO3, dt, model)
        t += dt
        cur = s.motor_u[0]
        if (cur - level) * (prev - level) <= 0.0:
            return t - dt + dt * (level - prev) / (cur - prev)
        prev = cur
    raise AssertionError("no crossing")


@pytest.mark.parametrize("name, tau_up, tau_down", [("x500", 0.0125, 0.025), ("iris", 0.0125, 0.025), ("sih_quadx", 0.05, 0.05)])
def test_motor_time_constants(models, name, tau_up, tau_down):
    """First-order step response: 1 - e^-1 = 63.2 % of the step at t = tau, up and down."""
    m = models[name]
    level = 1.0 - math.exp(-1.0)
    assert crossing_time(m, 0.0, 1.0, level) == pytest.approx(tau_up, rel=0.02)
    assert crossing_time(m, 1.0, 0.0, 1.0 - level) == pytest.approx(tau_down, rel=0.02)


def test_thrust_follows_the_lagged_actuator(models):
    """x500 from hover, command 1.0: at t = tau_up the rotor speed is 63 % of the way
    (w = 1000 u), and the accelerometer reads the thrust of that speed."""
    m = models["x500"]
    h = m.hover_throttle
    s = run(in_air(m, u=(h,) * 4), (1.0,) * 4, m, 0.0125, dt=0.0125 / 10)
    u = h + (1.0 - h) * (1.0 - math.exp(-1.0))
    assert s.motor_u[0] == pytest.approx(u, rel=1e-12)
    thrust = 4 * K_X500 * (1000 * u) ** 2
    sf = specific_force_frd(s, (1.0,) * 4, ZERO3, m)
    assert sf[2] == pytest.approx(-thrust / m.mass_kg, rel=1e-9)


# --- ground contact ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", VEHICLES)
def test_drop_from_one_metre_comes_to_rest_on_the_floor(models, name):
    m = models[name]
    s = initial_state(m, (0.0, 0.0, -1.0))
    assert not s.on_ground
    touchdown = None
    for k in range(1, 1001):
        s = step(s, (0.0,) * 4, ZERO3, DT, m)
        assert s.pos_ned_m[2] <= 0.0
        if touchdown is None and s.on_ground:
            touchdown = k * DT
    assert s.on_ground
    assert s.pos_ned_m[2] == 0.0
    assert s.vel_ned_mps == ZERO3 and s.omega_frd_radps == ZERO3
    if name in ("x500", "x500v2_paper"):  # no vertical drag, no idle thrust: free fall to the floor
        assert touchdown == pytest.approx(math.sqrt(2 * 1.0 / G), abs=DT)


def test_tilted_spinning_touchdown_is_levelled_keeping_heading(models):
    m = models["x500"]
    s = in_air(m, z=-0.3, vel=(2.0, 1.0, 1.0), quat=quat_from_euler(0.3, -0.2, 1.2), omega=(1.0, 2.0, 0.5))
    for _ in range(500):
        s = step(s, (0.0,) * 4, ZERO3, DT, m)
        assert s.pos_ned_m[2] <= 0.0
    assert s.on_ground
    roll, pitch, yaw = euler_from_quat(s.quat_wxyz)
    assert abs(roll) < 1e-12 and abs(pitch) < 1e-12
    assert s.vel_ned_mps == ZERO3 and s.omega_frd_radps == ZERO3
    assert -math.pi < yaw <= math.pi


@pytest.mark.parametrize("name", VEHICLES)
def test_ground_holds_below_weight_and_releases_above(models, name):
    m = models[name]
    h = m.hover_throttle
    s = initial_state(m, yaw_rad=0.5)
    below = run(s, (0.95 * h,) * 4, m, 1.0, wind=(3.0, -2.0, 0.0))
    assert below.on_ground and below.pos_ned_m == (0.0, 0.0, 0.0) and below.vel_ned_mps == ZERO3
    assert euler_from_quat(below.quat_wxyz)[2] == pytest.approx(0.5, abs=1e-12)
    up = run(s, (min(1.0, 1.2 * h),) * 4, m, 1.0)
    assert not up.on_ground and up.pos_ned_m[2] < -0.05


def test_floor_height_is_configurable(models):
    m = models["sih_quadx"]
    s = initial_state(m, (0.0, 0.0, -5.0), ground_z_ned_m=-2.0)  # start 3 m above a floor at 2 m height
    for _ in range(1000):
        s = step(s, (0.0,) * 4, ZERO3, DT, m, ground_z_ned_m=-2.0)
        assert s.pos_ned_m[2] <= -2.0
    assert s.on_ground and s.pos_ned_m[2] == -2.0
    assert initial_state(m, (1.0, 2.0, 0.0), ground_z_ned_m=-2.0).pos_ned_m == (1.0, 2.0, -2.0)


# --- accelerometer, drag, wind -----------------------------------------------------------------------------


def test_specific_force_hover_ground_and_free_fall(models):
    m = models["x500"]
    h = m.hover_throttle
    np.testing.assert_allclose(specific_force_frd(in_air(m, u=(h,) * 4), (h,) * 4, ZERO3, m), (0, 0, -G), atol=1e-12)
    np.testing.assert_allclose(specific_force_frd(initial_state(m, motor_u=(0.5 * h,) * 4), (0,) * 4, ZERO3, m), (0, 0, -G), atol=1e-12)
    np.testing.assert_allclose(specific_force_frd(in_air(m), (0,) * 4, ZERO3, m), (0, 0, 0), atol=1e-15)


def test_specific_force_is_acceleration_minus_gravity_in_body_axes(models):
    """Finite difference of the integrated velocity: a = R f + g e_z."""
    m = dataclasses.replace(models["iris"], drag_quadratic_n_per_mps2=(0.05, 0.05, 0.1))
    u = (0.75, 0.70, 0.72, 0.74)
    wind = (3.0, -4.0, 0.5)
    s = in_air(m, u=u, vel=(2.0, 1.0, -1.0), quat=quat_from_euler(0.3, 0.1, -2.0), omega=ZERO3)
    f = np.array(specific_force_frd(s, u, wind, m))
    dt = 1e-5
    s1 = step(s, u, wind, dt, m)
    a = (np.array(s1.vel_ned_mps) - np.array(s.vel_ned_mps)) / dt
    np.testing.assert_allclose(a, rotmat_from_quat(s.quat_wxyz) @ f + [0, 0, G], atol=1e-3)


def test_drag_acts_on_air_relative_velocity(models):
    """SIH: F = -KDV (v - wind), isotropic 1.0 N/(m/s), mass 1 kg."""
    m = models["sih_quadx"]
    h = m.hover_throttle
    at_rest = in_air(m, u=(h,) * 4)
    np.testing.assert_allclose(specific_force_frd(at_rest, (h,) * 4, (4.0, -2.0, 0.0), m), (4.0, -2.0, -G), atol=1e-12)
    drifting = in_air(m, u=(h,) * 4, vel=(4.0, -2.0, 0.0))
    np.testing.assert_allclose(specific_force_frd(drifting, (h,) * 4, (4.0, -2.0, 0.0), m), (0.0, 0.0, -G), atol=1e-12)
    # a step in the wind: v_x(t) = 4 (1 - exp(-t KDV / m)) while hovering level
    s = run(at_rest, (h,) * 4, m, 1.0, wind=(4.0, 0.0, 0.0))
    assert s.vel_ned_mps[0] == pytest.approx(4.0 * (1 - math.exp(-1.0)), rel=1e-9)


# --- interface ---------------------------------------------------------------------------------------------------


def test_step_is_pure_and_validates_inputs(models):
    m = models["x500"]
    s = in_air(m, u=(0.7,) * 4)
    assert step(s, (0.8,) * 4, (1, 2, 3), DT, m) == step(s, (0.8,) * 4, (1, 2, 3), DT, m)
    assert step(s, (1.5, -1.0, 0.7, 0.7), ZERO3, DT, m) == step(s, (1.0, 0.0, 0.7, 0.7), ZERO3, DT, m)  # clamped
    for dt in (0.0, -0.001, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="dt_s"):
            step(s, (0.7,) * 4, ZERO3, dt, m)
    with pytest.raises(ValueError, match="motor_cmd"):
        step(s, (0.7, 0.7, 0.7), ZERO3, DT, m)
    with pytest.raises(ValueError, match="motor_cmd"):
        step(s, (0.7, float("nan"), 0.7, 0.7), ZERO3, DT, m)
    with pytest.raises(ValueError, match="wind_ned_mps"):
        step(s, (0.7,) * 4, (1.0, 2.0), DT, m)


def test_initial_state_rests_level_on_the_floor(models):
    m = models["iris"]
    s = initial_state(m, (1.0, 2.0, 0.0), yaw_rad=1.0)
    assert s.on_ground and s.pos_ned_m == (1.0, 2.0, 0.0) and s.motor_u == (0.0,) * 4
    assert euler_from_quat(s.quat_wxyz) == pytest.approx((0.0, 0.0, 1.0), abs=1e-15)
    assert initial_state(m, (0.0, 0.0, 0.5)).pos_ned_m == (0.0, 0.0, 0.0)  # below the floor: put on it


def test_rotor_thrust_scale_reduces_that_rotor_only():
    """A 25 % weaker rotor 0 (front right): collective drops by a quarter of one rotor; roll torque appears."""
    import dataclasses

    from sitl_mock.physics import rotor_wrench_frd
    from sitl_mock.vehicle import load_vehicle

    m = load_vehicle("sih_quadx")
    weak = dataclasses.replace(m, rotor_thrust_scale=(0.75, 1.0, 1.0, 1.0))
    u = (0.5, 0.5, 0.5, 0.5)
    f_nom, tau_nom = rotor_wrench_frd(u, m)
    f_weak, tau_weak = rotor_wrench_frd(u, weak)
    per_rotor = f_nom / 4
    assert f_weak == pytest.approx(f_nom - 0.25 * per_rotor)
    assert tau_weak[0] == pytest.approx(tau_nom[0] + m.rotor_py_m[0] * 0.25 * per_rotor)  # tau_x = -sum py f
