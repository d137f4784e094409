"""Tests of nrd.core.thrust_models against closed forms written out here.

Constants are typed in from the airframe notes (PX4_MAVLINK.md) and the paper's
fit, not read from the module, so a wrong constant in the code fails a test.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.core.config import ConfigError, from_mapping, load_yaml, to_mapping
from nrd.core.thrust_models import (
    THRUST_MODEL_NAMES,
    GazeboIrisParams,
    RotorKw2Params,
    RotorKw2Thrust,
    ThrustCommand,
    ThrustModelConfig,
    X500v2PaperParams,
    make_thrust_model,
)

G = 9.80665
K_IRIS = 5.84e-6
K_X500 = 8.54858e-6
A, B, C = 0.00705385, 0.0807474, 0.0252576  # paper: u = A F + B sqrt(F) + C


def paper_throttle(force_n: float) -> float:
    return A * force_n + B * math.sqrt(force_n) + C


def paper_second_fit(u: float) -> float:
    return 19.2463 * u * u + 41.8467 * u - 7.19353


def paper_max_force() -> float:
    # A s^2 + B s + (C - 1) = 0, s = sqrt(F) >= 0, textbook root
    s = (-B + math.sqrt(B * B - 4 * A * (C - 1))) / (2 * A)
    return s * s


ALL = list(THRUST_MODEL_NAMES)
GENERIC = {"n_rotors": 6, "k_n_per_radps2": 1.2e-5, "w_min_radps": 50.0, "w_max_radps": 900.0}


def model(name):
    return make_thrust_model(name, GENERIC if name == "generic_kw2" else None)


# --- closed-form values ---------------------------------------------------------------------


def test_iris_end_points_and_hover():
    m = model("gazebo_iris")
    assert m.min_force_n == pytest.approx(4 * K_IRIS * 100**2, rel=1e-15)  # 0.2336 N
    assert m.max_force_n == pytest.approx(4 * K_IRIS * 1100**2, rel=1e-15)  # 28.2656 N
    assert m.force_from_throttle(0.0) == pytest.approx(0.2336, rel=1e-12)
    assert m.force_from_throttle(1.0) == pytest.approx(28.2656, rel=1e-12)
    assert m.force_from_throttle(0.5) == pytest.approx(4 * K_IRIS * 600**2, rel=1e-12)
    u = (math.sqrt(1.535 * G / (4 * K_IRIS)) - 100.0) / 1000.0
    assert m.hover_throttle(1.535) == pytest.approx(u, rel=1e-12)
    assert m.hover_throttle(1.535) == pytest.approx(0.70, abs=0.005)  # the notes' "hover u ~0.70"


def test_x500_end_points_and_hover():
    m = model("gazebo_x500")
    assert m.min_force_n == 0.0
    assert m.max_force_n == pytest.approx(4 * K_X500 * 1000**2, rel=1e-15)  # 34.19 N
    assert m.force_from_throttle(0.5) == pytest.approx(4 * K_X500 * 500**2, rel=1e-12)
    mass = 2.0 + 4 * 0.016
    assert m.hover_throttle(mass) == pytest.approx(math.sqrt(mass * G / (4 * K_X500)) / 1000.0, rel=1e-12)


def test_linear_hover_matches_px4_sih_recording():
    m = model("linear")
    assert (m.min_force_n, m.max_force_n) == (0.0, 20.0)
    assert m.hover_throttle(1.0) == pytest.approx(G / 20.0, rel=1e-15)
    assert m.hover_throttle(1.0) == pytest.approx(0.4903, abs=5e-5)
    assert m.hover_throttle(1.0) == pytest.approx(0.4901, abs=5e-4)  # measured on PX4 SIH
    assert make_thrust_model("linear", {"max_force_n": 34.0}).force_from_throttle(0.25) == pytest.approx(8.5)


def test_x500v2_paper_fit_is_the_definition():
    m = model("x500v2_paper")
    for f in (0.0, 0.5, 1.0, 10.0, 16.5, 27.0, 50.0):
        assert m.throttle_from_force(f).throttle == pytest.approx(paper_throttle(f), rel=1e-14)
    assert m.min_force_n == 0.0
    assert m.min_throttle == pytest.approx(C, rel=1e-15)
    assert m.max_force_n == pytest.approx(paper_max_force(), rel=1e-12)  # 54.04 N
    assert paper_throttle(m.max_force_n) == pytest.approx(1.0, rel=1e-12)
    assert m.hover_throttle(1.69) == pytest.approx(paper_throttle(1.69 * G), rel=1e-14)
    assert m.hover_throttle(1.69) == pytest.approx(0.4709, abs=5e-5)


def test_x500v2_paper_second_fit_is_not_the_inverse_by_the_documented_amount():
    # documented: over 15..27 N, F2(u(F)) - F in +0.159..+0.233 N; over 0.5..27 N, -3.96..+0.233 N
    def spread(lo, hi, n=2001):
        d = [paper_second_fit(paper_throttle(f)) - f for f in (lo + (hi - lo) * i / (n - 1) for i in range(n))]
        return min(d), max(d)

    lo, hi = spread(15.0, 27.0)
    assert 0.158 < lo < 0.160 and 0.232 < hi < 0.234
    lo, hi = spread(0.5, 27.0)
    assert -3.96 < lo < -3.95 and 0.232 < hi < 0.234
    assert paper_second_fit(C) == pytest.approx(-6.124, abs=1e-3)
    # and the model's own inverse differs from F2 by exactly that, throttle for throttle
    m = model("x500v2_paper")
    for f in (15.0, 16.5732, 19.87, 27.0):
        u = paper_throttle(f)
        assert paper_second_fit(u) - m.force_from_throttle(u) == pytest.approx(paper_second_fit(u) - f, abs=1e-10)


def test_presets_are_instances_of_generic_kw2():
    iris = model("gazebo_iris")
    same = make_thrust_model(
        "generic_kw2", {"n_rotors": 4, "k_n_per_radps2": K_IRIS, "w_min_radps": 100.0, "w_max_radps": 1100.0}
    )
    assert type(iris) is type(same) is RotorKw2Thrust
    assert type(model("gazebo_x500")) is RotorKw2Thrust
    for u in (0.0, 0.1, 0.37, 0.9, 1.0):
        assert iris.force_from_throttle(u) == same.force_from_throttle(u)
    assert iris.name == "gazebo_iris" and same.name == "generic_kw2"


def test_generic_kw2_closed_form():
    m = model("generic_kw2")
    n, k, w0, w1 = 6, 1.2e-5, 50.0, 900.0
    for u in (0.0, 0.25, 0.5, 1.0):
        assert m.force_from_throttle(u) == pytest.approx(n * k * (w0 + (w1 - w0) * u) ** 2, rel=1e-13)


def test_preset_parameters_can_be_overridden():
    m = make_thrust_model("gazebo_iris", {"k_n_per_radps2": 2 * K_IRIS})
    assert m.max_force_n == pytest.approx(2 * 28.2656, rel=1e-12)


# --- round trips, monotonicity, saturation -----------------------------------------------------


@st.composite
def model_and_fraction(draw):
    return model(draw(st.sampled_from(ALL))), draw(st.floats(0.0, 1.0))


@settings(max_examples=300)
@given(model_and_fraction())
def test_force_throttle_force_round_trip(mf):
    m, x = mf
    f = m.min_force_n + x * (m.max_force_n - m.min_force_n)
    cmd = m.throttle_from_force(f)
    assert cmd.saturation == 0
    assert m.min_throttle <= cmd.throttle <= 1.0
    back = m.force_from_throttle_with_saturation(cmd.throttle)
    assert back.saturation == 0
    # the sqrt fit's offset c costs absolute, not relative, precision as F -> 0
    assert back.force_n == pytest.approx(f, rel=1e-12, abs=1e-12)


@settings(max_examples=300)
@given(model_and_fraction())
def test_throttle_force_throttle_round_trip(mf):
    m, x = mf
    u = m.min_throttle + x * (1.0 - m.min_throttle)
    f = m.force_from_throttle(u)
    assert m.min_force_n <= f <= m.max_force_n
    assert m.throttle_from_force(f).throttle == pytest.approx(u, rel=1e-12, abs=1e-14)


@given(st.sampled_from(ALL), st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_monotonic(name, x1, x2):
    m = model(name)
    f1, f2 = sorted(m.min_force_n + x * (m.max_force_n - m.min_force_n) for x in (x1, x2))
    u1, u2 = m.throttle_from_force(f1).throttle, m.throttle_from_force(f2).throttle
    assert u1 <= u2
    if f2 - f1 > 1e-9 * m.max_force_n:
        assert u1 < u2
    lo, hi = sorted((x1, x2))
    assert m.force_from_throttle(lo) <= m.force_from_throttle(hi)


@pytest.mark.parametrize("name", ALL)
def test_saturation_reported_at_both_ends(name):
    m = model(name)
    assert m.throttle_from_force(m.min_force_n - 1.0) == ThrustCommand(m.min_throttle, -1)
    assert m.throttle_from_force(-5.0) == (m.min_throttle, -1)
    assert m.throttle_from_force(m.max_force_n + 1e-9) == (1.0, 1)
    assert m.throttle_from_force(1e6) == (1.0, 1)
    assert m.throttle_from_force(m.min_force_n) == (m.min_throttle, 0)
    assert m.throttle_from_force(m.max_force_n) == (1.0, 0)
    assert m.force_from_throttle_with_saturation(-0.1) == (m.min_force_n, -1)
    assert m.force_from_throttle_with_saturation(1.1) == (m.max_force_n, 1)
    assert m.force_from_throttle(1.1) == m.max_force_n
    assert m.force_from_throttle(1.0) == pytest.approx(m.max_force_n, rel=1e-15)


def test_paper_throttle_below_its_offset_is_saturated_low():
    m = model("x500v2_paper")
    assert m.force_from_throttle_with_saturation(0.01) == (0.0, -1)
    assert m.force_from_throttle_with_saturation(C) == (0.0, 0)


def test_command_unpacks_and_is_plain_float():
    throttle, sat = model("linear").throttle_from_force(10.0)
    assert (throttle, sat) == (0.5, 0)
    assert type(throttle) is float


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_raise(name, bad):
    m = model(name)
    with pytest.raises(ValueError, match="thrust_n must be a finite number"):
        m.throttle_from_force(bad)
    with pytest.raises(ValueError, match="throttle must be a finite number"):
        m.force_from_throttle(bad)
    with pytest.raises(ValueError, match="mass_kg must be a finite number"):
        m.hover_throttle(bad)


def test_hover_impossible_or_nonsense_mass_raises():
    m = model("linear")
    with pytest.raises(ValueError, match=r"3 kg needs 29.42 N, outside the model's 0..20 N"):
        m.hover_throttle(3.0)
    with pytest.raises(ValueError, match="mass_kg > 0"):
        m.hover_throttle(0.0)
    with pytest.raises(ValueError, match="outside"):
        model("gazebo_iris").hover_throttle(0.01)  # 0.098 N < the 0.2336 N idle thrust


# --- configuration ---------------------------------------------------------------------------


def test_unknown_model_name_lists_known_names():
    with pytest.raises(ConfigError) as exc:
        make_thrust_model("iris", {}, source="vehicle.yaml")
    msg = str(exc.value)
    assert "vehicle.yaml" in msg and "name" in msg and "'iris'" in msg
    for name in ("gazebo_iris", "gazebo_x500", "linear", "x500v2_paper", "generic_kw2"):
        assert name in msg


def test_unknown_param_key_names_key_and_lists_allowed():
    with pytest.raises(ConfigError) as exc:
        make_thrust_model("linear", {"max_thrust": 20.0}, source="v.yaml", prefix="thrust_model")
    assert exc.value.key == "thrust_model.params.max_thrust"
    assert "allowed keys here: max_force_n" in str(exc.value)


@pytest.mark.parametrize(
    "name, params, key, allowed",
    [
        ("linear", {"max_force_n": 0.0}, "params.max_force_n", "> 0 N"),
        ("x500v2_paper", {"a_per_n": -0.1}, "params.a_per_n", ">= 0 and <= 1 1/N"),
        ("x500v2_paper", {"c": 1.0}, "params.c", ">= 0 and < 1"),
        ("gazebo_iris", {"n_rotors": 0}, "params.n_rotors", ">= 1 and <= 32"),
        ("gazebo_x500", {"k_n_per_radps2": -1.0e-6}, "params.k_n_per_radps2", "> 0 N/(rad/s)^2"),
        ("gazebo_x500", {"w_min_radps": -1.0}, "params.w_min_radps", ">= 0 rad/s"),
    ],
)
def test_out_of_range_param_names_key_and_range(name, params, key, allowed):
    with pytest.raises(ConfigError) as exc:
        make_thrust_model(name, params, source="v.yaml")
    assert exc.value.key == key
    assert f"allowed: {allowed}" in str(exc.value)
    assert str(exc.value).startswith("v.yaml: ")


def test_cross_field_errors_name_both_keys():
    with pytest.raises(ConfigError) as exc:
        make_thrust_model("generic_kw2", {**GENERIC, "w_min_radps": 1000.0}, source="v.yaml")
    assert exc.value.key == "params.w_max_radps"
    assert "w_min_radps" in str(exc.value)
    with pytest.raises(ConfigError, match="a_per_n and b_per_sqrt_n are both 0"):
        make_thrust_model("x500v2_paper", {"a_per_n": 0.0, "b_per_sqrt_n": 0.0})


def test_generic_kw2_requires_every_key():
    with pytest.raises(ConfigError) as exc:
        make_thrust_model("generic_kw2", {"n_rotors": 4})
    assert exc.value.key == "params.k_n_per_radps2"
    assert "required key is missing" in str(exc.value)


@pytest.mark.parametrize(
    "params, text",
    [
        ({"n_rotors": 2.5}, "expected a whole number"),
        ({"k_n_per_radps2": "5.84e-6"}, "expected a number, got str"),
        ({"w_max_radps": True}, "expected a number, got bool"),
    ],
)
def test_wrong_types(params, text):
    with pytest.raises(ConfigError, match=text):
        make_thrust_model("gazebo_iris", params)


def test_directly_built_params_are_checked_too():
    with pytest.raises(ValueError, match=r"k_n_per_radps2: -1.0 N/\(rad/s\)\^2 is out of range"):
        RotorKw2Params(n_rotors=4, k_n_per_radps2=-1.0, w_min_radps=0.0, w_max_radps=1.0)
    with pytest.raises(ValueError, match="n_rotors: expected a whole number"):
        RotorKw2Params(n_rotors=4.0, k_n_per_radps2=1.0, w_min_radps=0.0, w_max_radps=1.0)
    with pytest.raises(ValueError, match="c: nan is out of range"):
        X500v2PaperParams(c=math.nan)
    with pytest.raises(ConfigError, match="model 'linear' takes LinearParams"):
        ThrustModelConfig("linear", GazeboIrisParams())
    with pytest.raises(ConfigError, match="unknown thrust model 'nope'; known models: gazebo_iris"):
        ThrustModelConfig("nope")


def test_yaml_section_with_file_and_dotted_key(tmp_path):
    p = tmp_path / "vehicle.yaml"
    p.write_text("thrust_model:\n  name: x500v2_paper\n  params:\n    b_per_sqrt_n: 2.0\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        load_yaml(p, ThrustModelConfig, section="thrust_model")
    assert str(exc.value).startswith(f"{p}: thrust_model.params.b_per_sqrt_n: 2.0")
    p.write_text("thrust_model:\n  name: gazebo_x500\n  params: {w_max_radps: 950.0}\n", encoding="utf-8")
    cfg = load_yaml(p, ThrustModelConfig, section="thrust_model")
    assert cfg.build().max_force_n == pytest.approx(4 * K_X500 * 950.0**2, rel=1e-15)


@pytest.mark.parametrize("name", ALL)
def test_config_to_mapping_round_trip(name):
    cfg = from_mapping(ThrustModelConfig, {"name": name, "params": GENERIC if name == "generic_kw2" else {}})
    data = to_mapping(cfg)
    assert set(data) == {"name", "params"} and data["name"] == name
    assert from_mapping(ThrustModelConfig, data) == cfg
