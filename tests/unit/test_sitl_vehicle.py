"""sitl_mock.vehicle: shipped YAMLs, numbers against the airframe sources, validation errors.

Expected numbers are typed in from PX4_MAVLINK.md (project notes), the Gazebo model
files and PX4 SIH's parameters (cited in each YAML), not read from the module.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from nrd.core.config import ConfigError
from nrd.core.thrust_models import ThrustModelConfig
from sitl_mock.vehicle import VEHICLES_DIR, VehicleModel, list_vehicles, load_vehicle

G = 9.80665
SHIPPED = ["iris", "sih_quadx", "x500", "x500v2_paper"]


def test_every_shipped_vehicle_loads_and_is_named_after_its_file():
    assert list_vehicles() == SHIPPED
    for name in SHIPPED:
        v = load_vehicle(name)
        assert v.name == name
        assert load_vehicle(VEHICLES_DIR / f"{name}.yaml") == v  # by path too
        assert load_vehicle(str(VEHICLES_DIR / f"{name}.yaml")) == v


def test_vehicles_dir_is_the_repo_configs():
    assert VEHICLES_DIR == Path(__file__).resolve().parents[2] / "configs" / "vehicles"


@pytest.mark.parametrize("name", SHIPPED)
def test_px4_quad_x_rotor_order_and_spin(name):
    """0 front-right, 1 rear-left, 2 front-left, 3 rear-right (FRD); 0 and 1 CCW (KM > 0)."""
    v = load_vehicle(name)
    signs = [(1, 1), (-1, -1), (1, -1), (-1, 1)]
    for i, (sx, sy) in enumerate(signs):
        assert math.copysign(1, v.rotor_px_m[i]) == sx and math.copysign(1, v.rotor_py_m[i]) == sy
    assert v.rotor_km[0] > 0 and v.rotor_km[1] > 0 and v.rotor_km[2] < 0 and v.rotor_km[3] < 0


def test_x500_numbers():
    v = load_vehicle("x500")
    assert v.mass_kg == pytest.approx(2.0 + 4 * 0.016)
    assert v.inertia_kgm2 == pytest.approx((0.02167, 0.02167, 0.04), abs=1e-5)
    assert {abs(c) for c in v.rotor_px_m + v.rotor_py_m} == {0.174}
    assert {abs(c) for c in v.rotor_km} == {0.016}
    assert (v.motor_tau_up_s, v.motor_tau_down_s) == (0.0125, 0.025)
    k = 8.54858e-6
    assert v.max_thrust_n == pytest.approx(4 * k * 1000.0**2, rel=1e-12)
    assert v.hover_throttle == pytest.approx(math.sqrt(v.mass_kg * G / (4 * k)) / 1000.0, rel=1e-12)
    # rotor drag linearized at hover: 4 * w_hover * 8.06428e-5
    assert v.drag_linear_n_per_mps[0] == pytest.approx(4 * 1000 * v.hover_throttle * 8.06428e-5, rel=2e-3)


def test_iris_numbers():
    v = load_vehicle("iris")
    assert v.mass_kg == 1.535
    assert v.inertia_kgm2 == (0.029125, 0.029125, 0.055225)
    assert v.rotor_px_m == (0.13, -0.13, 0.13, -0.13)
    assert v.rotor_py_m == (0.22, -0.20, -0.22, 0.20)
    k = 5.84e-6
    assert v.hover_throttle == pytest.approx((math.sqrt(1.535 * G / (4 * k)) - 100.0) / 1000.0, rel=1e-12)
    assert v.hover_throttle == pytest.approx(0.70, abs=0.005)  # notes: hover u ~0.70
    assert v.drag_linear_n_per_mps[0] == pytest.approx(4 * (1000 * v.hover_throttle + 100) * 1.75e-4, rel=2e-3)


def test_sih_numbers_and_recorded_hover():
    v = load_vehicle("sih_quadx")
    assert (v.mass_kg, v.inertia_kgm2) == (1.0, (0.025, 0.025, 0.03))
    assert v.max_thrust_n == 20.0
    assert v.hover_throttle == pytest.approx(0.4901, abs=5e-4)  # PX4 SIH recording: 0.4901
    # SIH_Q_MAX / SIH_T_MAX: 0.1 N m per 5 N rotor
    assert v.rotor_km == pytest.approx((0.02, 0.02, -0.02, -0.02))
    assert v.drag_linear_n_per_mps == (1.0, 1.0, 1.0) and v.angular_drag_nm_per_radps == 0.025
    assert (v.motor_tau_up_s, v.motor_tau_down_s) == (0.05, 0.05)


def test_x500v2_paper_numbers():
    v = load_vehicle("x500v2_paper")
    assert v.mass_kg == 1.69
    arm = math.hypot(v.rotor_px_m[0], v.rotor_py_m[0])
    assert 2 * arm == pytest.approx(0.5, abs=1e-4)  # 0.5 m diagonal
    a, b, c = 0.00705385, 0.0807474, 0.0252576
    f = 1.69 * G
    assert v.hover_throttle == pytest.approx(a * f + b * math.sqrt(f) + c, rel=1e-12)
    ixx, iyy, izz = v.inertia_kgm2
    assert ixx == pytest.approx(0.0216667 * 1.69 / 2.064, rel=1e-3) and izz == pytest.approx(0.04 * 1.69 / 2.064, rel=1e-3)


def test_weight_and_derived_properties():
    v = load_vehicle("x500")
    assert v.weight_n == pytest.approx(2.064 * G)
    assert v.thrust.force_from_throttle(v.hover_throttle) == pytest.approx(v.weight_n, rel=1e-12)


# --- errors ---------------------------------------------------------------------------------------------


def test_unknown_name_lists_the_vehicles():
    with pytest.raises(ValueError) as exc:
        load_vehicle("x5000")
    assert "x5000" in str(exc.value)
    for name in SHIPPED:
        assert name in str(exc.value)


def write(tmp_path, text, name="bad.yaml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def base_yaml(**changes) -> str:
    text = (VEHICLES_DIR / "sih_quadx.yaml").read_text(encoding="utf-8")
    lines = [ln for ln in text.splitlines() if not ln.lstrip().startswith("#") and ln.strip()]
    out = []
    for ln in lines:
        key = ln.split(":", 1)[0]
        if key in changes:
            if changes[key] is not None:
                out.append(f"{key}: {changes.pop(key)}")
            else:
                changes.pop(key)
        else:
            out.append(ln)
    out += [f"{k}: {val}" for k, val in changes.items()]
    return "\n".join(out) + "\n"


def test_base_yaml_helper_round_trips(tmp_path):
    assert load_vehicle(write(tmp_path, base_yaml())) == load_vehicle("sih_quadx")


@pytest.mark.parametrize(
    "changes, key, words",
    [
        ({"rotor_count": 4}, "rotor_count", "unknown key"),
        ({"mass_kg": -1.0}, "mass_kg", "out of range"),
        ({"mass_kg": 0.0}, "mass_kg", "> 0"),
        ({"inertia_kgm2": "[0.025, 0.025]"}, "inertia_kgm2", "list of 3"),
        ({"rotor_km": "[0.02, 0.02, -0.02]"}, "rotor_km", "list of 4"),
        ({"rotor_px_m": "[0.2, -0.2, 0.2, fifty]"}, "rotor_px_m[3]", "number"),
        ({"motor_tau_up_s": 0.0}, "motor_tau_up_s", "out of range"),
        ({"drag_linear_n_per_mps": "[1.0, -1.0, 1.0]"}, "drag_linear_n_per_mps[1]", "out of range"),
        ({"mass_kg": None}, "mass_kg", "required"),
        ({"thrust_model": "{name: linear, params: {max_force_n: 20.0, n: 4}}"}, "thrust_model.params.n", "unknown key"),
        ({"thrust_model": "{name: rocket}"}, "thrust_model.name", "choose one of"),
        ({"inertia_kgm2": "[0.01, 0.01, 0.05]"}, "inertia_kgm2", "Ixx + Iyy >= Izz"),
        ({"mass_kg": 3.0}, "mass_kg", "cannot hover"),  # 20 N of thrust for 29.4 N of weight
        (
            {"thrust_model": "{name: generic_kw2, params: {n_rotors: 6, k_n_per_radps2: 1.0e-5, w_min_radps: 0.0, w_max_radps: 1000.0}}"},
            "thrust_model.params.n_rotors",
            "quadrotors",
        ),
    ],
)
def test_bad_yaml_names_file_and_key(tmp_path, changes, key, words):
    p = write(tmp_path, base_yaml(**changes))
    with pytest.raises(ConfigError) as exc:
        load_vehicle(p)
    assert exc.value.source == str(p)
    assert exc.value.key == key
    assert words in str(exc.value)
    assert str(p) in str(exc.value)


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_vehicle(tmp_path / "nope.yaml")


def test_direct_construction_is_validated():
    v = load_vehicle("sih_quadx")
    with pytest.raises(ConfigError, match="mass_kg"):
        dataclasses.replace(v, mass_kg=-1.0)
    with pytest.raises(ConfigError, match="rotor_py_m"):
        dataclasses.replace(v, rotor_py_m=(0.2, -0.2, -0.2))
    with pytest.raises(ConfigError, match="name"):
        dataclasses.replace(v, name="")
    with pytest.raises(ConfigError, match="thrust_model"):
        dataclasses.replace(v, thrust_model={"name": "linear"})
    heavier = dataclasses.replace(v, mass_kg=1.5, thrust_model=ThrustModelConfig("linear", {"max_force_n": 30.0}))
    assert heavier.hover_throttle == pytest.approx(1.5 * G / 30.0, rel=1e-12)
    assert isinstance(heavier, VehicleModel)
