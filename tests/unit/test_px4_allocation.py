"""sitl_mock.px4.allocation against hand computations from the vehicles' rotor geometry.

sih_quadx (configs/vehicles/sih_quadx.yaml, PX4 SIH): rotors at px = (0.2, -0.2, 0.2, -0.2),
py = (0.2, -0.2, -0.2, 0.2) m, km = (0.02, 0.02, -0.02, -0.02), 5 N per rotor at u = 1.
Torques are recomputed here with PX4's formula tau = sum(-py f, px f, km f), f = 5 u.
The normalization facts (roll/pitch entries 1/sqrt2, yaw 1, thrust 1 for a symmetric
quad-X) follow from pinv(B) by hand: roll column entries +-1/(4 a ct), squared norm
1/(4 a^2 ct^2), scale sqrt(norm^2 / (4/2)) = 1/(2 sqrt2 a ct).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_mock.px4.allocation import Allocator
from sitl_mock.vehicle import list_vehicles, load_vehicle

R2 = 1.0 / math.sqrt(2.0)
PX = (0.2, -0.2, 0.2, -0.2)
PY = (0.2, -0.2, -0.2, 0.2)
KM = (0.02, 0.02, -0.02, -0.02)


@pytest.fixture(scope="module")
def sih():
    return Allocator(load_vehicle("sih_quadx"), airmode=0)


def sih_wrench(u):
    f = [5.0 * v for v in u]
    return (
        sum(-PY[i] * f[i] for i in range(4)),
        sum(PX[i] * f[i] for i in range(4)),
        sum(KM[i] * f[i] for i in range(4)),
        sum(f),
    )


def test_pure_roll_is_equal_and_opposite_on_right_and_left(sih):
    r = sih.allocate((0.1, 0.0, 0.0), 0.5)
    u = r.motor_cmd
    d = 0.1 * R2
    # right rotors (py > 0: 0 front-right, 3 rear-right) slow down, left ones (1, 2) speed up
    assert u == pytest.approx((0.5 - d, 0.5 + d, 0.5 + d, 0.5 - d), abs=1e-12)
    roll, pitch, yaw, thrust = sih_wrench(u)
    assert roll == pytest.approx(4 * 0.2 * 5.0 * d) and roll > 0  # +roll = right side down (FRD x)
    assert pitch == pytest.approx(0.0, abs=1e-12) and yaw == pytest.approx(0.0, abs=1e-12)
    assert thrust == pytest.approx(10.0)
    assert r.torque_achieved and not any(r.saturation_positive + r.saturation_negative)


def test_pure_pitch_and_pure_yaw(sih):
    u = sih.allocate((0.0, 0.1, 0.0), 0.5).motor_cmd
    assert sih_wrench(u)[:3] == pytest.approx((0.0, 4 * 0.2 * 5.0 * 0.1 * R2, 0.0), abs=1e-12)
    assert u[0] > 0.5 and u[2] > 0.5  # front rotors push the nose up
    u = sih.allocate((0.0, 0.0, 0.1), 0.5).motor_cmd
    assert u == pytest.approx((0.6, 0.6, 0.4, 0.4), abs=1e-12)  # yaw entries +-1
    assert sih_wrench(u) == pytest.approx((0.0, 0.0, 4 * 0.02 * 5.0 * 0.1, 10.0), abs=1e-12)


@given(st.floats(0.0, 1.0))
@settings(max_examples=30, deadline=None)
def test_collective_only_gives_equal_motors(thrust):
    r = Allocator(load_vehicle("sih_quadx")).allocate((0.0, 0.0, 0.0), thrust)
    assert r.motor_cmd == pytest.approx((thrust,) * 4, abs=1e-12)
    assert r.achieved == pytest.approx((0.0, 0.0, 0.0, thrust), abs=1e-12)


@pytest.mark.parametrize("name", list_vehicles())
def test_normalization_for_every_vehicle(name):
    model = load_vehicle(name)
    a = Allocator(model)
    ct = model.max_thrust_n / 4
    B = np.array([[-ct * y for y in model.rotor_py_m], [ct * x for x in model.rotor_px_m],
                  [ct * k for k in model.rotor_km], [-ct] * 4])  # fmt: skip
    # unsaturated: the mix makes B u proportional, axis by axis, to the request
    for axis in range(3):
        tq = [0.0, 0.0, 0.0]
        tq[axis] = 0.05
        u = np.array(a.allocate(tq, 0.5).motor_cmd) - 0.5
        w = B @ u
        others = [w[j] for j in range(4) if j != axis]
        assert np.allclose(others, 0.0, atol=1e-9 * abs(w[axis]))
        assert w[axis] > 0
    # normalized columns (PX4 ControlAllocationPseudoInverse): roll and pitch share one scale that
    # brings the larger of their squared norms to n/2 = 2; yaw's largest entry is 1; thrust entries
    # average 1 in magnitude (and are negative: thrust_z = -T)
    mix = a.mix
    assert max(mix[:, 0] @ mix[:, 0], mix[:, 1] @ mix[:, 1]) == pytest.approx(2.0)
    assert mix[:, 2].max() == pytest.approx(1.0) and np.mean(np.abs(mix[:, 3])) == pytest.approx(1.0)
    assert np.all(mix[:, 3] < 0)
    if len({abs(v) for v in model.rotor_px_m + model.rotor_py_m}) == 1:  # square quad-X: the hand values
        assert np.allclose(np.abs(mix[:, :2]), R2) and np.allclose(np.abs(mix[:, 2:]), 1.0)


def test_roll_saturation_reduces_roll_and_flags_it(sih):
    r = sih.allocate((1.0, 0.0, 0.0), 0.5)
    # at collective 0.5 the most roll is reached with motors at 0 and 1: 0.5 / (1/sqrt2)
    assert r.achieved[0] == pytest.approx(0.5 * math.sqrt(2.0), abs=1e-9)
    assert r.achieved[1:] == pytest.approx((0.0, 0.0, 0.5), abs=1e-9)
    assert sorted(r.motor_cmd) == pytest.approx([0.0, 0.0, 1.0, 1.0], abs=1e-9)
    assert r.saturation_positive == (True, False, False) and r.saturation_negative == (False, False, False)
    assert r.unallocated_torque[0] == pytest.approx(1.0 - 0.5 * math.sqrt(2.0), abs=1e-9)
    r = sih.allocate((-1.0, 0.0, 0.0), 0.5)
    assert r.saturation_negative == (True, False, False) and r.achieved[0] == pytest.approx(-0.5 * math.sqrt(2.0))


def test_roll_is_desaturated_before_pitch(sih):
    # PX4's sequential desaturation scales roll first, then pitch: it does NOT keep their ratio.
    # motors before: 0.5 +- 0.7071 +- 0.3536; roll gain from u2 = 1.5607: (1 - 1.5607) / 0.7071 = -0.7929
    r = sih.allocate((1.0, 0.5, 0.0), 0.5)
    assert r.achieved[0] == pytest.approx(1.0 - 0.5607 / 0.7071, abs=2e-4)
    assert r.achieved[1] == pytest.approx(0.5, abs=1e-9)
    assert r.saturation_positive[:2] == (True, False)


def test_yaw_is_sacrificed_first(sih):
    # roll fits; yaw 0.5 would push u3 to -0.354: yaw is reduced by that, to 0.5 - 0.5/sqrt2
    r = sih.allocate((0.5, 0.0, 0.5), 0.5)
    assert r.achieved[0] == pytest.approx(0.5, abs=1e-9)
    assert r.achieved[2] == pytest.approx(0.5 - 0.5 * R2, abs=1e-9)
    assert r.achieved[3] == pytest.approx(0.5, abs=1e-9)
    assert r.saturation_positive == (False, False, True)


def test_airmode_0_never_raises_the_collective():
    model = load_vehicle("sih_quadx")
    r0 = Allocator(model, airmode=0).allocate((0.5, 0.0, 0.0), 0.1)
    assert r0.achieved[3] == pytest.approx(0.1, abs=1e-9)  # thrust kept, roll cut to 0.1 sqrt2
    assert r0.achieved[0] == pytest.approx(0.1 * math.sqrt(2.0), abs=1e-9)
    r1 = Allocator(model, airmode=1).allocate((0.5, 0.0, 0.0), 0.1)
    assert r1.achieved[0] == pytest.approx(0.5, abs=1e-9)  # airmode 1: collective raised to 0.5/sqrt2
    assert r1.achieved[3] == pytest.approx(0.5 * R2, abs=1e-9)


def test_thrust_is_reduced_at_full_throttle_to_keep_roll(sih):
    r = sih.allocate((0.2, 0.0, 0.0), 0.95)
    assert r.achieved[0] == pytest.approx(0.2, abs=1e-9)
    assert r.achieved[3] == pytest.approx(1.0 - 0.2 * R2, abs=1e-9)
    assert max(r.motor_cmd) == pytest.approx(1.0, abs=1e-12)


def test_commands_always_within_limits():
    rng = np.random.default_rng(7)
    a = Allocator(load_vehicle("x500"))
    for _ in range(300):
        r = a.allocate(tuple(rng.uniform(-3, 3, 3)), float(rng.uniform(0, 1)))
        assert all(0.0 <= v <= 1.0 for v in r.motor_cmd)


def test_bad_airmode():
    with pytest.raises(ValueError, match="MC_AIRMODE"):
        Allocator(load_vehicle("sih_quadx"), airmode=3)
