"""Tests of nrd.core.config: keys, ranges, types, nesting, YAML loading, round trips."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Optional

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from nrd.core.config import ConfigError, bounded, check_ranges, from_mapping, load_yaml, one_of, to_mapping

# Dataclasses at module level: typing.get_type_hints resolves names from module globals.


@dataclass(frozen=True)
class Gains:
    kp: float = bounded(1.0, 0.0, 10.0)
    ki: float = bounded(0.0, 0.0, lo_open=False)


@dataclass(frozen=True)
class Controller:
    alpha: tuple[float, float, float, float] = bounded((30.0, 30.0, 30.0, 30.0), 0.0, 100.0, lo_open=True)
    horizon_s: float = bounded(0.8, 0.0, 5.0, lo_open=True, unit="s")
    rate_hz: int = bounded(100, 1, 1000, unit="Hz")
    predictor: str = one_of("linear", ["linear", "nonlinear"])
    mode: Literal["rates", "attitude"] = "rates"
    level: Literal[1, 2] = 1
    enabled: bool = True
    gains: Gains = field(default_factory=Gains)
    extra_gains: Optional[Gains] = None
    limits: tuple[float, ...] = bounded((0.8,), 0.0, 5.0)
    label: Optional[str] = None


@dataclass(frozen=True)
class App:
    controller: Controller = field(default_factory=Controller)
    name: str = "nrd"


@dataclass(frozen=True)
class NeedsMass:
    mass_kg: float = field(metadata={"range": (0.0, None, True, False), "unit": "kg"})
    g: float = 9.81


@dataclass(frozen=True)
class Band:
    lo: float = 0.0
    hi: float = 1.0

    def __post_init__(self):
        if self.hi <= self.lo:
            raise ValueError(f"hi ({self.hi}) must exceed lo ({self.lo})")


@dataclass(frozen=True)
class BandKeyed:
    lo: float = 0.0
    hi: float = 1.0

    def __post_init__(self):
        if self.hi <= self.lo:
            raise ConfigError("", "hi", f"{self.hi} must exceed lo ({self.lo}); raise hi or lower lo")


@dataclass(frozen=True)
class HoldsBand:
    band: BandKeyed = field(default_factory=BandKeyed)


@dataclass(frozen=True)
class IntOrText:
    value: int | str = 0


def err(cls, data, **kw) -> ConfigError:
    with pytest.raises(ConfigError) as exc:
        from_mapping(cls, data, **kw)
    return exc.value


def write(tmp_path, text, name="cfg.yaml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# --- keys --------------------------------------------------------------------------------------


def test_unknown_key_names_file_key_and_allowed_keys(tmp_path):
    p = write(tmp_path, "controller:\n  horizon: 0.8\n")
    with pytest.raises(ConfigError) as exc:
        load_yaml(p, App)
    e = exc.value
    assert isinstance(e, ValueError)
    assert e.source == str(p) and e.key == "controller.horizon"
    msg = str(e)
    assert msg.startswith(f"{p}: controller.horizon: unknown key")
    assert "allowed keys here: alpha, enabled, extra_gains, gains, horizon_s, label, level, limits, mode, predictor, rate_hz" in msg


def test_unknown_nested_key_is_dotted():
    e = err(App, {"controller": {"gains": {"kd": 1.0}}}, source="x.yaml")
    assert e.key == "controller.gains.kd"
    assert "allowed keys here: ki, kp" in str(e)


def test_required_key_missing():
    e = err(NeedsMass, {"g": 9.8}, source="m.yaml")
    assert (e.key, e.problem) == ("mass_kg", "required key is missing")
    assert from_mapping(NeedsMass, {"mass_kg": 1.5}) == NeedsMass(1.5, 9.81)


def test_empty_or_none_mapping_gives_defaults():
    assert from_mapping(App, None) == App()
    assert from_mapping(App, {}) == App()


def test_non_mapping_is_an_error():
    e = err(App, [1, 2], source="x.yaml")
    assert "expected a mapping, got list" in str(e)
    e = err(App, {"controller": 3})
    assert e.key == "controller" and "expected a mapping of Controller fields, got int" in e.problem


# --- ranges --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "data, key, text",
    [
        ({"horizon_s": 0.0}, "controller.horizon_s", "0.0 s is out of range; allowed: > 0 and <= 5 s"),
        ({"horizon_s": 5.5}, "controller.horizon_s", "5.5 s is out of range; allowed: > 0 and <= 5 s"),
        ({"rate_hz": 0}, "controller.rate_hz", "0 Hz is out of range; allowed: >= 1 and <= 1000 Hz"),
        ({"alpha": [30, 30, 0, 30]}, "controller.alpha[2]", "0.0 is out of range; allowed: > 0 and <= 100"),
        ({"gains": {"kp": 11}}, "controller.gains.kp", "11.0 is out of range; allowed: >= 0 and <= 10"),
        ({"gains": {"ki": -1}}, "controller.gains.ki", "allowed: >= 0"),
        ({"horizon_s": math.nan}, "controller.horizon_s", "nan s is out of range"),
        ({"limits": [1.0, 6.0]}, "controller.limits[1]", "allowed: >= 0 and <= 5"),
    ],
)
def test_out_of_range_gives_allowed_range(data, key, text):
    e = err(App, {"controller": data}, source="c.yaml")
    assert e.key == key
    assert text in str(e)


def test_range_boundaries():
    assert from_mapping(Controller, {"horizon_s": 5.0}).horizon_s == 5.0  # closed upper
    assert from_mapping(Controller, {"rate_hz": 1}).rate_hz == 1  # closed lower
    assert from_mapping(Controller, {"horizon_s": 1e-9}).horizon_s == 1e-9  # just inside open lower


def test_unbounded_float_must_be_finite():
    e = err(NeedsMass, {"mass_kg": 1.0, "g": math.inf})
    assert e.key == "g" and "is not a finite number" in e.problem


# --- types ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "data, key, text",
    [
        ({"horizon_s": "0.8"}, "controller.horizon_s", "expected a number, got str '0.8'; remove the quotes"),
        ({"horizon_s": "1e-3"}, "controller.horizon_s", "YAML 1.1 reads 1e-3 as text: write 1.0e-3"),
        ({"horizon_s": "fast"}, "controller.horizon_s", "expected a number, got str 'fast'"),
        ({"horizon_s": True}, "controller.horizon_s", "expected a number, got bool True"),
        ({"horizon_s": None}, "controller.horizon_s", "expected a number, got null"),
        ({"rate_hz": 100.5}, "controller.rate_hz", "expected a whole number, got 100.5"),
        ({"rate_hz": False}, "controller.rate_hz", "expected a number, got bool"),
        ({"enabled": "yes"}, "controller.enabled", "expected true or false, got str 'yes'"),
        ({"enabled": 1}, "controller.enabled", "expected true or false, got int 1"),
        ({"alpha": [30, 30, 30]}, "controller.alpha", "expected a list of 4 values, got 3"),
        ({"alpha": [30, 30, 30, 30, 30]}, "controller.alpha", "expected a list of 4 values, got 5"),
        ({"alpha": 30}, "controller.alpha", "expected a list, got int 30"),
        ({"alpha": [30, "x", 30, 30]}, "controller.alpha[1]", "expected a number, got str 'x'"),
        ({"predictor": 3}, "controller.predictor", "expected a string, got int 3"),
        ({"label": 5}, "controller.label", "expected a string, got int 5"),
    ],
)
def test_wrong_types(data, key, text):
    e = err(App, {"controller": data}, source="c.yaml")
    assert e.key == key
    assert text in e.problem


def test_numbers_are_converted_to_the_declared_type():
    c = from_mapping(Controller, {"horizon_s": 1, "rate_hz": 50.0, "alpha": [1, 2, 3, 4]})
    assert type(c.horizon_s) is float and c.horizon_s == 1.0
    assert type(c.rate_hz) is int and c.rate_hz == 50
    assert c.alpha == (1.0, 2.0, 3.0, 4.0) and all(type(a) is float for a in c.alpha)


def test_variable_tuple_accepts_any_length_and_a_scalar():
    assert from_mapping(Controller, {"limits": [0.5, 1.0, 2.0]}).limits == (0.5, 1.0, 2.0)
    assert from_mapping(Controller, {"limits": []}).limits == ()
    assert from_mapping(Controller, {"limits": 0.5}).limits == (0.5,)


# --- choices ---------------------------------------------------------------------------------------


def test_one_of_lists_choices():
    e = err(App, {"controller": {"predictor": "neural"}})
    assert e.key == "controller.predictor"
    assert e.problem == "'neural' is not allowed; choose one of linear, nonlinear"
    assert from_mapping(Controller, {"predictor": "nonlinear"}).predictor == "nonlinear"


def test_literal_choices():
    assert from_mapping(Controller, {"mode": "attitude"}).mode == "attitude"
    e = err(Controller, {"mode": "position"})
    assert e.problem == "'position' is not allowed; choose one of 'rates', 'attitude'"
    assert from_mapping(Controller, {"level": 2}).level == 2
    # True == 1 in Python, but a YAML boolean is not the number 1
    e = err(Controller, {"level": True})
    assert e.key == "level" and "True is not allowed; choose one of 1, 2" in e.problem


@dataclass(frozen=True)
class CheckedInCode:
    """Built in code (not from YAML): check_ranges runs from __post_init__."""

    gain: float = bounded(1.0, 0.0, 10.0)
    predictor: str = one_of("linear", ("linear", "nonlinear"))

    def __post_init__(self):
        check_ranges(self)


def test_check_ranges_checks_one_of_fields():
    assert CheckedInCode(predictor="nonlinear").predictor == "nonlinear"
    with pytest.raises(ConfigError) as exc:
        CheckedInCode(predictor="neural")
    assert exc.value.key == "CheckedInCode.predictor"
    assert exc.value.problem == "'neural' is not allowed; choose one of linear, nonlinear"
    with pytest.raises(ConfigError) as exc:  # the same style as the bounded check next to it
        CheckedInCode(gain=11.0)
    assert exc.value.key == "CheckedInCode.gain" and "out of range" in exc.value.problem


@given(st.text().filter(lambda v: v not in ("linear", "nonlinear")))
def test_check_ranges_rejects_any_string_outside_the_choices(value):
    with pytest.raises(ConfigError) as exc:
        CheckedInCode(predictor=value)
    assert exc.value.key == "CheckedInCode.predictor"
    assert exc.value.problem == f"{value!r} is not allowed; choose one of linear, nonlinear"


# --- Optional, unions, nesting --------------------------------------------------------------------


def test_optional_nested_dataclass():
    assert from_mapping(Controller, {"extra_gains": None}).extra_gains is None
    assert from_mapping(Controller, {"extra_gains": {"kp": 2.0}}).extra_gains == Gains(kp=2.0)
    e = err(App, {"controller": {"extra_gains": {"kp": 20.0}}}, source="c.yaml")
    assert e.key == "controller.extra_gains.kp"  # the nested key survives the Optional
    assert "allowed: >= 0 and <= 10" in e.problem
    e = err(App, {"controller": {"extra_gains": {"kq": 1.0}}})
    assert e.key == "controller.extra_gains.kq" and "unknown key" in e.problem


def test_union_reports_every_alternative():
    assert from_mapping(IntOrText, {"value": "x"}).value == "x"
    assert from_mapping(IntOrText, {"value": 3}).value == 3
    e = err(IntOrText, {"value": [1]})
    assert e.key == "value"
    assert "as int: expected a number, got list [1]" in e.problem
    assert "as str: expected a string, got list [1]" in e.problem
    e = err(IntOrText, {"value": None})
    assert "a value is required (got null)" in e.problem


def test_post_init_value_error_becomes_config_error_with_prefix():
    assert from_mapping(Band, {"lo": 1.0, "hi": 2.0}) == Band(1.0, 2.0)
    e = err(Band, {"lo": 2.0, "hi": 1.0}, source="b.yaml", prefix="band")
    assert e.source == "b.yaml" and e.key == "band"
    assert "hi (1.0) must exceed lo (2.0)" in str(e)


def test_post_init_config_error_gets_file_and_dotted_key(tmp_path):
    p = write(tmp_path, "vehicle:\n  band: {lo: 3.0, hi: 1.0}\n")
    with pytest.raises(ConfigError) as exc:
        load_yaml(p, HoldsBand, section="vehicle")
    assert exc.value.source == str(p)
    assert exc.value.key == "vehicle.band.hi"
    assert str(exc.value) == f"{p}: vehicle.band.hi: 1.0 must exceed lo (3.0); raise hi or lower lo"


# --- load_yaml -------------------------------------------------------------------------------------


def test_load_yaml_reads_nested_values_and_sections(tmp_path):
    p = write(
        tmp_path,
        "app:\n  name: test\n  controller:\n    alpha: [20, 30, 30, 30]\n    gains: {kp: 2.5}\nother: {}\n",
    )
    cfg = load_yaml(p, App, section="app")
    assert cfg.name == "test"
    assert cfg.controller.alpha == (20.0, 30.0, 30.0, 30.0)
    assert cfg.controller.gains == Gains(kp=2.5)
    assert cfg.controller.horizon_s == 0.8


def test_load_yaml_missing_file(tmp_path):
    with pytest.raises(ConfigError) as exc:
        load_yaml(tmp_path / "nope.yaml", App)
    assert str(tmp_path / "nope.yaml") in str(exc.value)
    assert "file not found; pass the path of an existing YAML file" in str(exc.value)


def test_load_yaml_invalid_yaml_gives_line(tmp_path):
    p = write(tmp_path, "controller:\n  horizon_s: 0.8\n  alpha: [1, 2\n  rate_hz: 100\n")
    with pytest.raises(ConfigError) as exc:
        load_yaml(p, App)
    msg = str(exc.value)
    assert msg.startswith(f"{p}: <top level>: not valid YAML at line ")
    line = int(msg.split("at line ")[1].split(",")[0])
    assert 3 <= line <= 4  # the unclosed list opened on line 3, detected on line 4


def test_load_yaml_tab_indentation_gives_line(tmp_path):
    p = write(tmp_path, "controller:\n\thorizon_s: 0.8\n")
    with pytest.raises(ConfigError, match=r"not valid YAML at line 2"):
        load_yaml(p, App)


def test_load_yaml_duplicate_key_is_an_error(tmp_path):
    p = write(tmp_path, "controller:\n  horizon_s: 0.8\n  rate_hz: 100\n  horizon_s: 1.2\n")
    with pytest.raises(ConfigError) as exc:
        load_yaml(p, App)
    msg = str(exc.value)
    assert "at line 4" in msg and "'horizon_s' is given twice (first at line 2)" in msg


def test_load_yaml_merge_keys_are_not_duplicates(tmp_path):
    p = write(tmp_path, "base: &b {kp: 1.0, ki: 0.5}\ngains:\n  <<: *b\n  kp: 2.0\n")
    assert load_yaml(p, Gains, section="gains") == Gains(kp=2.0, ki=0.5)


def test_load_yaml_missing_section_lists_sections(tmp_path):
    p = write(tmp_path, "vehicle: {}\nlogging: {}\n")
    with pytest.raises(ConfigError) as exc:
        load_yaml(p, App, section="controller")
    assert exc.value.key == "controller"
    assert "section is missing; top-level sections in the file: vehicle, logging" in str(exc.value)
    empty = write(tmp_path, "", name="empty.yaml")
    with pytest.raises(ConfigError, match="section is missing; top-level sections in the file: none"):
        load_yaml(empty, App, section="controller")


def test_load_yaml_empty_section_gives_defaults(tmp_path):
    p = write(tmp_path, "controller:\n")
    assert load_yaml(p, Controller, section="controller") == Controller()


def test_load_yaml_section_errors_are_prefixed(tmp_path):
    p = write(tmp_path, "controller:\n  alpha: [1, 2, 300, 4]\n")
    with pytest.raises(ConfigError) as exc:
        load_yaml(p, Controller, section="controller")
    assert exc.value.key == "controller.alpha[2]"
    assert str(exc.value).startswith(f"{p}: controller.alpha[2]: 300.0 is out of range")


def test_load_yaml_yaml11_exponent_without_dot(tmp_path):
    p = write(tmp_path, "horizon_s: 5e-1\n")
    with pytest.raises(ConfigError, match=r"YAML 1.1 reads 5e-1 as text: write 5.0e-1"):
        load_yaml(p, Controller)
    assert load_yaml(write(tmp_path, "horizon_s: 5.0e-1\n", "ok.yaml"), Controller).horizon_s == 0.5


def test_load_yaml_binary_file(tmp_path):
    p = tmp_path / "bin.yaml"
    p.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(ConfigError, match="not a text file"):
        load_yaml(p, App)


# --- to_mapping --------------------------------------------------------------------------------------


def test_to_mapping_is_plain_yaml():
    data = to_mapping(App())
    assert data["controller"]["alpha"] == [30.0, 30.0, 30.0, 30.0]
    assert data["controller"]["gains"] == {"kp": 1.0, "ki": 0.0}
    assert data["controller"]["extra_gains"] is None
    yaml.safe_dump(data)  # no Python-specific tags needed


def test_to_mapping_round_trip_through_a_file(tmp_path):
    cfg = App(
        controller=Controller(alpha=(20.0, 30.0, 40.0, 50.0), extra_gains=Gains(kp=3.0), limits=(0.1, 0.2), label="x"),
        name="run",
    )
    p = write(tmp_path, yaml.safe_dump(to_mapping(cfg)))
    assert load_yaml(p, App) == cfg


positive = st.floats(1e-6, 100.0)


@given(
    st.tuples(positive, positive, positive, positive),
    st.floats(1e-3, 5.0),
    st.integers(1, 1000),
    st.sampled_from(["linear", "nonlinear"]),
    st.sampled_from(["rates", "attitude"]),
    st.booleans(),
    st.lists(st.floats(0.0, 5.0), max_size=5),
    st.one_of(st.none(), st.floats(0.0, 10.0).map(lambda kp: Gains(kp=kp))),
)
def test_to_mapping_from_mapping_round_trip(alpha, horizon, rate, predictor, mode, enabled, limits, extra):
    cfg = Controller(
        alpha=alpha,
        horizon_s=horizon,
        rate_hz=rate,
        predictor=predictor,
        mode=mode,
        enabled=enabled,
        limits=tuple(limits),
        extra_gains=extra,
    )
    assert from_mapping(Controller, to_mapping(cfg)) == cfg


# --- programming errors ----------------------------------------------------------------------------


def test_bounded_rejects_mutable_defaults():
    with pytest.raises(TypeError, match="tuple default"):
        bounded([1.0, 2.0])


def test_unsupported_field_type_is_a_type_error():
    @dataclass(frozen=True)
    class Bad:
        xs: list = field(default_factory=list)

    with pytest.raises(TypeError, match="unsupported config field type"):
        from_mapping(Bad, {"xs": [1]})


def test_yaml_boolean_key_gets_a_hint(tmp_path):
    import dataclasses as _dc

    @_dc.dataclass(frozen=True)
    class _Ev:
        switch_on: bool = True

    p = tmp_path / "ev.yaml"
    p.write_text("on: false\n")
    with pytest.raises(ConfigError, match="quote the key"):
        load_yaml(p, _Ev)
