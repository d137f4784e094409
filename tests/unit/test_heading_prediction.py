"""Heading-aligned linear prediction (issue #11 item 3): the paper's yaw-0 linearization rotated into the
vehicle's heading.  Checked against independent derivations: the paper's own row evaluation at yaw 0 (bit for
bit), rotation equivariance of every predictor, first-order agreement with the nonlinear model at any heading,
and closed loops on the point-mass model integrated by DOP853 (a second integration method): a trajectory flown
at heading psi tracks exactly as the same trajectory rotated back to heading 0."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nrd.control import NRConfig, NRController, point_mass_dynamics
from nrd.control.linear_predictor import LinearPredictor
from nrd.control.nonlinear_predictor import NonlinearPredictor
from nrd.control.nr_flow import wrap_yaw
from nrd.control.profile_predictor import make_profile_predictor
from nrd.core.frames import GRAVITY_MPS2 as G
from nrd.trajectories import RefSample, make_trajectory

M, T = 1.69, 0.8


def _rotate_state(x, psi):
    c, s = math.cos(psi), math.sin(psi)
    y = list(x)
    y[0], y[1] = c * x[0] - s * x[1], s * x[0] + c * x[1]
    y[3], y[4] = c * x[3] - s * x[4], s * x[3] + c * x[4]
    y[8] = x[8] + psi
    return y


def _rotate_output(r, psi):
    c, s = math.cos(psi), math.sin(psi)
    return [c * r[0] - s * r[1], s * r[0] + c * r[1], r[2], r[3] + psi]


def _paper_rows(p, x, u):
    """The paper's yaw-0 predictor as the library evaluated it before heading alignment (same rows, same order)."""
    out = []
    for ca, cb, d in p._rows:
        s = d
        for j, v in ca:
            s += v * x[j]
        for j, v in cb:
            s += v * u[j]
        out.append(s)
    return out


def test_at_yaw_zero_the_aligned_predictor_is_the_papers_bit_for_bit():
    aligned = LinearPredictor(M, T, heading_aligned=True)
    rng = np.random.default_rng(11)
    for _ in range(200):
        x = rng.normal(size=9).tolist()
        x[8] = 0.0
        u = (rng.normal(size=4) + [M * G, 0, 0, 0]).tolist()
        r = rng.normal(size=4).tolist()
        rho = _paper_rows(aligned, x, u)
        e = [r[0] - rho[0], r[1] - rho[1], r[2] - rho[2], wrap_yaw(r[3] - rho[3])]
        step = [sum(a * b for a, b in zip(row, e)) for row in aligned._j_inv_rows]
        got = aligned.predict_and_solve(x, u, r, wrap_yaw)
        assert got[0] == rho and got[1] == e  # ==: bit for bit
        assert got[2] == [row[0] * e[0] + row[1] * e[1] + row[2] * e[2] + row[3] * e[3]
                          for row in aligned._j_inv_rows]
        np.testing.assert_allclose(got[2], step, rtol=1e-14, atol=1e-14)
    # the controller the daemon flies (make_predictor) at yaw 0: the same numbers as the bare yaw-0 model
    a, b = NRController(NRConfig()), NRController(NRConfig())
    b.predictor = LinearPredictor(M, T, heading_aligned=False)
    for k in range(50):
        x = [0.1 * math.sin(k), -0.05, -1.2, 0.2, 0.1 * math.cos(k), 0.0, 0.02, -0.03, 0.0]
        r = [0.3, 0.2 * math.sin(0.1 * k), -1.25, 0.0]
        assert a.step(x, r, 0.01) == b.step(x, r, 0.01)


@pytest.mark.parametrize("psi", [math.pi / 2, math.pi, -2.0])
def test_every_predictor_is_rotation_equivariant(psi):
    """rho(Rz(psi) x, u) = Rz(psi) rho(x, u), d rho/du rotated alike: the nonlinear model is (it integrates the full
    attitude); the heading-aligned linear one is by construction; the bare yaw-0 model is not."""
    rng = np.random.default_rng(5)
    x = (rng.normal(size=9) * [1, 1, 1, 0.5, 0.5, 0.5, 0.1, 0.1, 0.3]).tolist()
    u = [M * G * 1.05, 0.2, -0.3, 0.1]
    rot = np.eye(4)
    rot[:2, :2] = [[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]]
    xr = _rotate_state(x, psi)
    for p in (LinearPredictor(M, T, heading_aligned=True), NonlinearPredictor(M, T, 0.05)):
        np.testing.assert_allclose(p.predict(xr, u), _rotate_output(p.predict(x, u), psi), atol=1e-12)
        np.testing.assert_allclose(p.jacobian(xr, u), rot @ p.jacobian(x, u), atol=1e-12)
    bare = LinearPredictor(M, T)
    assert np.max(np.abs(np.subtract(bare.predict(xr, u), _rotate_output(bare.predict(x, u), psi)))) > 1e-3
    for kind in ("linear", "nonlinear"):  # nr-plus's profile predictors, with a non-trivial input profile
        q = make_profile_predictor(kind, M, [0.6] * 4, 0.05)
        n = len(q.grid_s)
        base = [(0.3 * math.sin(j), 0.05 * j / n, -0.1, 0.02) for j in range(n)]
        gain = [(1.0, 0.9, 0.8, 1.0)] * n
        acc = [(0.1, -0.2, 0.05)] * n
        acc_r = [tuple(rot[:3, :3] @ a) for a in acc]
        rates, rates_r = [0.0] * 4, [0.0] * 4
        rho, J = q.predict_with_jacobian(x, u, base, gain, acc, rates)
        rho_r, J_r = q.predict_with_jacobian(xr, u, base, gain, acc_r, rates_r)
        np.testing.assert_allclose(rho_r, _rotate_output(rho, psi), atol=1e-11)
        np.testing.assert_allclose(J_r, rot @ np.array(J), atol=1e-11)
        np.testing.assert_allclose(rates_r, rot @ np.array(rates), atol=1e-11)


@pytest.mark.parametrize("psi", [0.0, math.pi / 2, math.pi, 2.5])
def test_aligned_linear_agrees_with_the_nonlinear_model_to_first_order_at_any_heading(psi):
    """rho_nonlinear - rho_linear = O(eps^2) about hover at heading psi (the paper's test, at yaw 0 only)."""
    lin, bare = LinearPredictor(M, T, heading_aligned=True), LinearPredictor(M, T)
    nl = NonlinearPredictor(M, T, step_s=0.01)
    x0 = np.array([0.5, -0.3, -1.25, 0, 0, 0, 0, 0, psi])
    u0 = np.array([M * G, 0, 0, 0])
    rng = np.random.default_rng(3)
    dx, du = rng.normal(size=9), rng.normal(size=4)
    dx[:3] = 0.0
    gaps, bare_gaps = [], []
    for eps in (1e-2, 5e-3, 2.5e-3):
        x, u = x0 + eps * dx, u0 + eps * du * np.array([M * G, 1, 1, 1])
        gaps.append(np.max(np.abs(np.array(nl.predict(x, u)) - np.array(lin.predict(x, u)))))
        bare_gaps.append(np.max(np.abs(np.array(nl.predict(x, u)) - np.array(bare.predict(x, u)))))
    assert 3.5 < gaps[0] / gaps[1] < 4.5 and 3.5 < gaps[1] / gaps[2] < 4.5, gaps
    if abs(math.sin(psi / 2)) > 0.5:  # far from yaw 0 the bare yaw-0 model is wrong to first order
        assert 1.8 < bare_gaps[0] / bare_gaps[1] < 2.2 and bare_gaps[2] > 10 * gaps[2], bare_gaps


class _Rotated:
    """``traj`` rotated by ``psi`` about the vertical axis through the origin, its heading turned by psi too."""

    def __init__(self, traj, psi):
        self.traj, self.psi = traj, psi
        self.R = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1.0]])

    def sample(self, t):
        s = self.traj.sample(t)
        R = self.R
        return RefSample(R @ s.pos_ned_m, R @ s.vel_ned_mps, R @ s.acc_ned_mps2, R @ s.jerk_ned_mps3,
                         R @ s.snap_ned_mps4, s.yaw_rad + self.psi, s.yaw_rate_radps, s.yaw_acc_radps2)


def _fly(ref, duration_s, aligned=True, x0_offset=(0.0, 0.0, 0.0), dt=0.01):
    """The paper's controller (linear predictor) on the point-mass model, rates applied exactly, DOP853 plant.
    Returns the position error per tick (m), or None once it exceeds 2 m (diverged)."""
    cfg = NRConfig()
    ctl = NRController(cfg)
    if not aligned:
        ctl.predictor = LinearPredictor(M, cfg.horizon_s)
    s0 = ref.sample(0.0)
    x = np.array([*(s0.pos_ned_m + np.asarray(x0_offset)), 0, 0, 0, 0, 0, s0.yaw_rad], dtype=float)
    errs = []
    for k in range(int(round(duration_s / dt))):
        t = k * dt
        u = np.array(ctl.step(x.tolist(), ref.sample(t + cfg.horizon_s).output, dt).u)
        x = solve_ivp(lambda _t, s: point_mass_dynamics(s, u, M), (0, dt), x, method="DOP853",
                      rtol=1e-10, atol=1e-12).y[:, -1]
        errs.append(float(np.linalg.norm(x[:3] - ref.sample(t + dt).pos_ned_m)))
        if errs[-1] > 2.0:
            return None
    return np.array(errs)


@pytest.mark.parametrize("psi", [math.pi / 2, math.pi])
def test_hover_facing_east_or_south_holds_as_facing_north_and_the_unaligned_model_diverges(psi):
    north = _fly(make_trajectory("hover"), 6.0, x0_offset=(0.3, -0.2, 0.1))
    turned = _fly(make_trajectory("hover", yaw0_rad=psi), 6.0, x0_offset=tuple(_Rotated(None, psi).R @ [0.3, -0.2, 0.1]))
    np.testing.assert_allclose(turned, north, atol=1e-6)
    assert north[-1] < 0.01
    assert _fly(make_trajectory("hover", yaw0_rad=psi), 6.0, aligned=False, x0_offset=(0.3, -0.2, 0.1)) is None


@pytest.mark.parametrize("psi", [math.pi / 2, math.pi])
def test_a_circle_flown_at_a_constant_heading_tracks_as_the_rotated_circle_at_heading_zero(psi):
    circle = make_trajectory("circle_horizontal", period_s=6.28)
    north = _fly(circle, 8.0)
    turned = _fly(_Rotated(circle, psi), 8.0)
    assert north is not None and turned is not None
    np.testing.assert_allclose(turned, north, atol=1e-6)  # the same flight, rotated
    assert np.sqrt(np.mean(north[500:] ** 2)) < 0.1
    # the registry's constant-heading option flies the same circle as well as at heading 0
    facing = _fly(make_trajectory("circle_horizontal", period_s=6.28, yaw0_rad=psi), 8.0)
    assert facing is not None and abs(np.sqrt(np.mean(facing[500:] ** 2)) - np.sqrt(np.mean(north[500:] ** 2))) < 0.01
    assert _fly(_Rotated(circle, psi), 8.0, aligned=False) is None  # before: diverged within seconds


def test_a_yaw_spin_no_longer_diverges():
    """Hover while spinning a turn every 10 s (0.63 rad/s, inside the 0.8 rad/s rate limit)."""
    spin = make_trajectory("hover", yaw_period_s=10.0, ramp_s=2.0)
    errs = _fly(spin, 12.0, x0_offset=(0.1, 0.1, 0.0))
    assert errs is not None and np.max(errs[600:]) < 0.05, None if errs is None else np.max(errs[600:])
    assert _fly(spin, 12.0, aligned=False, x0_offset=(0.1, 0.1, 0.0)) is None
