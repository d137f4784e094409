"""The daemon's YAML config: every shipped file loads and documents every key; bad keys,
values and thrust models are errors naming file, dotted key and what is allowed; the
cross-checks (thrust model force, geofence, loop period, pose rate, guard rate) hold."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest
import yaml

from nrd.app.config import (
    CONFIGS_DIR,
    DEFAULT_CONFIG,
    AppConfig,
    LinkSettings,
    VehicleConfig,
    list_app_configs,
    load_app_config,
)
from nrd.core.config import ConfigError, to_mapping
from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories import check_feasibility, make_trajectory

SHIPPED = ("sim", "x500v2", "sih")
PAPER_FIVE = ("circle_vertical", "circle_horizontal", "lemniscate_horizontal", "lemniscate_vertical_short",
              "lemniscate_vertical_tall")


def write(tmp_path: Path, data: dict, name: str = "app.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return p


def default_data() -> dict:
    return yaml.safe_load(DEFAULT_CONFIG.read_text(encoding="utf-8"))


def load_modified(tmp_path, **sections) -> AppConfig:
    data = default_data()
    for section, changes in sections.items():
        data[section].update(changes)
    return load_app_config(write(tmp_path, data))


# --- shipped files ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_config_loads(name):
    cfg = load_app_config(CONFIGS_DIR / f"{name}.yaml")
    assert cfg == load_app_config(name)  # a bare name resolves to configs/NAME.yaml
    assert cfg.warnings() == []
    assert set(SHIPPED) <= set(list_app_configs())


def test_default_is_sim_yaml_the_paper_vehicle():
    cfg = load_app_config(None)
    assert cfg == load_app_config(DEFAULT_CONFIG)
    assert (cfg.vehicle.mass_kg, cfg.vehicle.thrust_model.name, cfg.sim.vehicle) == (1.69, "x500v2_paper",
                                                                                        "x500v2_paper")
    c = cfg.controller  # the paper's controller exactly
    assert (c.predictor, c.horizon_s, c.alpha, c.rate_limit_radps) == ("linear", 0.8, (30.0,) * 4, (0.8,) * 3)
    assert cfg.loop.rate_hz == 100.0 and cfg.loop.controller == "nr"
    assert cfg.link.connect is None  # the built-in sitl_mock


def test_hardware_and_sih_configs():
    hw = load_app_config("x500v2")
    assert hw.link.connect == "/dev/ttyAMA0:921600" and hw.vehicle.mass_kg == 1.69
    assert hw.vehicle.thrust_model.name == "x500v2_paper"
    sih = load_app_config("sih")
    assert sih.vehicle.mass_kg == 1.0 and sih.controller.mass_kg == 1.0
    assert sih.vehicle.thrust_model.name == "linear" and sih.thrust_model().max_force_n == 20.0
    assert sih.link.connect == "udpin:0.0.0.0:14540" and sih.sim.vehicle == "sih_quadx"
    # thrust limits scaled with the mass from the paper's 0.5..27 N at 1.69 kg
    assert sih.controller.thrust_max_n == pytest.approx(27.0 / 1.69, abs=0.05)
    assert sih.controller.thrust_min_n == pytest.approx(0.5 / 1.69, abs=0.01)
    # PX4 SIH hover: 1.0 kg * g / 20 N (the notes' recorded 0.491)
    assert sih.thrust_model().hover_throttle(1.0) == pytest.approx(GRAVITY_MPS2 / 20.0, rel=1e-12)


def _yaml_keys(text: str) -> list[tuple[int, str]]:
    """(line index, dotted key) of every mapping key, by indentation (block and flow style)."""
    out, stack = [], []
    for i, line in enumerate(text.splitlines()):
        m = re.match(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*):", line)
        if not m:
            continue
        indent = len(m.group(1))
        stack = [(ind, k) for ind, k in stack if ind < indent]
        stack.append((indent, m.group(2)))
        out.append((i, ".".join(k for _, k in stack)))
    return out


@pytest.mark.parametrize("name", SHIPPED)
def test_every_key_is_given_and_commented(name):
    text = (CONFIGS_DIR / f"{name}.yaml").read_text(encoding="utf-8")
    lines = text.splitlines()
    keys = _yaml_keys(text)
    for i, key in keys:
        above = lines[i - 1].strip() if i > 0 else ""
        assert "#" in lines[i] or above.startswith("#"), f"{name}.yaml: {key} has no comment"
    # every field of every section appears in the file (the file documents the whole config)
    cfg = load_app_config(name)
    expected = set()
    for section, value in to_mapping(cfg).items():
        for field in value:
            expected.add(f"{section}.{field}")
    given = {k for _, k in keys if k.count(".") == 1}
    assert expected - given == set(), f"{name}.yaml lacks {sorted(expected - given)}"


@pytest.mark.parametrize("traj", PAPER_FIVE + ("hover", "helix"))
def test_the_paper_trajectories_are_feasible_for_the_default_vehicle(traj):
    report = check_feasibility(make_trajectory(traj), load_app_config(None).vehicle_limits())
    assert report.ok, report.describe()


# --- errors -------------------------------------------------------------------------------------


def test_unknown_key_names_file_key_and_allowed_keys(tmp_path):
    data = default_data()
    data["guard"]["pose_timout_s"] = 0.1
    p = write(tmp_path, data)
    with pytest.raises(ConfigError) as err:
        load_app_config(p)
    e = err.value
    assert e.source == str(p) and e.key == "guard.pose_timout_s"
    assert "unknown key" in str(e) and "pose_timeout_s" in str(e)
    data = default_data()
    data["extra_section"] = {}
    with pytest.raises(ConfigError, match="extra_section: unknown key"):
        load_app_config(write(tmp_path, data))


@pytest.mark.parametrize("section,key,value,allowed", [
    ("guard", "pose_timeout_s", 2.0, ">= 0.02 and <= 1 s"),
    ("loop", "rate_hz", 1000.0, ">= 10 and <= 500 Hz"),
    ("mission", "stream_before_offboard_s", 0.5, ">= 1 and <= 10 s"),
    ("vehicle", "max_tilt_deg", 90.0, "> 0 and < 90 deg"),
    ("sim", "physics_rate_hz", 100.0, ">= 250 and <= 1000 Hz"),
    ("controller", "horizon_s", 0.0, ">= 0.05 and <= 5 s"),
    ("link", "target_system", 300, "a whole number 1..255, or null"),
    ("link", "target_component", 0, "a whole number 1..255, or null"),
    ("guard", "max_command_gap_s", 1.5, ">= 0.02 and <= 0.9 s"),
    ("guard", "mode_lost_heartbeats", 0, ">= 1 and <= 10"),
    # issue #24's nr-plus keys
    ("nr_plus", "mid_error_on", 99.0, ">= 0 and <= 20"),
    ("nr_plus", "mid_error_horizon_s", 6.0, ">= 0 and <= 5 s"),
    ("nr_plus", "thrust_gain_limit", 1.0, "> 0 and <= 0.9"),
    ("nr_plus", "drag_adapt_radps", -1.0, ">= 0 and <= 10 rad/s"),
    ("nr_plus", "velocity_fusion_s", -1.0, ">= 0 and <= 10 s"),
    ("nr_plus", "rate_lag_adapt_s", 61.0, ">= 0 and <= 60 s"),
    ("controller", "rate_lag_adapt_s", -0.5, ">= 0 and <= 60 s"),
    # issue #25's keys
    ("guard", "rc_override_hold_s", 3.0, ">= 0 and <= 2 s"),
    # issue #27: the refusal waits
    ("mission", "autopilot_wait_s", 0.5, ">= 1 and <= 600 s"),
    ("mission", "pose_wait_s", 700.0, ">= 1 and <= 600 s"),
])
def test_out_of_range_names_file_key_and_range(tmp_path, section, key, value, allowed):
    data = default_data()
    data[section][key] = value
    p = write(tmp_path, data)
    with pytest.raises(ConfigError) as err:
        load_app_config(p)
    assert err.value.source == str(p) and err.value.key == f"{section}.{key}"
    assert f"allowed: {allowed}" in str(err.value)


def test_takeover_must_be_a_boolean(tmp_path):
    data = default_data()
    data["mission"]["takeover"] = 3
    with pytest.raises(ConfigError, match="mission.takeover: expected true or false, got int 3"):
        load_app_config(write(tmp_path, data))


def test_bad_thrust_model_name(tmp_path):
    data = default_data()
    data["vehicle"]["thrust_model"] = {"name": "quadratic"}
    p = write(tmp_path, data)
    with pytest.raises(ConfigError) as err:
        load_app_config(p)
    assert err.value.source == str(p) and err.value.key == "vehicle.thrust_model.name"
    for name in ("gazebo_iris", "gazebo_x500", "linear", "x500v2_paper", "generic_kw2"):
        assert name in str(err.value)


def test_missing_vehicle_and_missing_file(tmp_path):
    data = default_data()
    del data["vehicle"]
    with pytest.raises(ConfigError, match="vehicle: required key is missing"):
        load_app_config(write(tmp_path, data))
    with pytest.raises(ConfigError, match="file not found"):
        load_app_config(tmp_path / "nope.yaml")


def test_stream_rates_are_validated(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_modified(tmp_path, link={"stream_rates_hz": {"ODOMETRY": 100.0, "ODOMETRI": 50.0}})
    assert err.value.key == "link.stream_rates_hz.ODOMETRI"
    with pytest.raises(ConfigError, match="HEARTBEAT"):
        load_modified(tmp_path, link={"stream_rates_hz": {"HEARTBEAT": 2.0}})
    with pytest.raises(ConfigError, match=r"allowed: 0 \(stream off\) to 1000 Hz"):
        load_modified(tmp_path, link={"stream_rates_hz": {"ODOMETRY": -1.0}})
    with pytest.raises(ConfigError) as err:  # the pose stream switched off: the guard's pose-rate bound cannot hold
        load_modified(tmp_path, link={"stream_rates_hz": {"ODOMETRY": 0.0}})
    assert err.value.key == "guard.min_pose_rate_hz"
    assert load_modified(tmp_path, link={"stream_rates_hz": {"ODOMETRY": 100.0, "ATTITUDE": 0.0}}) \
        .link.stream_rates_hz["ATTITUDE"] == 0.0
    with pytest.raises(ConfigError) as err:
        load_modified(tmp_path, link={"connect": "tcp:1.2.3.4:5760"})
    assert err.value.key == "link.connect"
    assert dict(LinkSettings(stream_rates_hz={"odometry": 50}).stream_rates_hz) == {"ODOMETRY": 50.0}


def test_sim_names_are_checked_against_the_shipped_files(tmp_path):
    with pytest.raises(ConfigError, match="shipped vehicles: .*x500v2_paper"):
        load_modified(tmp_path, sim={"vehicle": "x501"})
    with pytest.raises(ConfigError, match="unknown scenario 'windy'"):
        load_modified(tmp_path, sim={"scenario": "realistic,windy"})
    assert load_modified(tmp_path, sim={"scenario": "realistic,battery_low", "seed": 3}).sim.seed == 3


# --- cross-checks -------------------------------------------------------------------------------


def paper_max_force_n(a=0.00705385, b=0.0807474, c=0.0252576) -> float:
    """Independent root of a F + b sqrt(F) + c = 1 (s = sqrt(F) > 0 of a s^2 + b s - (1 - c) = 0)."""
    s = (-b + math.sqrt(b * b + 4.0 * a * (1.0 - c))) / (2.0 * a)
    return s * s


def test_thrust_max_above_the_model_force_names_both_numbers(tmp_path):
    f_max = paper_max_force_n()
    assert f_max == pytest.approx(54.037, abs=1e-3)
    assert load_modified(tmp_path, controller={"thrust_max_n": 54.0}).controller.thrust_max_n == 54.0
    p = tmp_path / "app.yaml"
    with pytest.raises(ConfigError) as err:
        load_modified(tmp_path, controller={"thrust_max_n": 55.0})
    e = err.value
    assert e.source == str(p) and e.key == "controller.thrust_max_n"
    assert "55 N" in str(e) and f"{f_max:.4g} N" in str(e)


def test_sih_thrust_max_above_20_n(tmp_path):
    data = yaml.safe_load((CONFIGS_DIR / "sih.yaml").read_text())
    data["controller"]["thrust_max_n"] = 20.5
    with pytest.raises(ConfigError) as err:
        load_app_config(write(tmp_path, data))
    assert err.value.key == "controller.thrust_max_n" and "20.5 N" in str(err.value) and "20 N" in str(err.value)


def test_thrust_min_below_the_model_minimum(tmp_path):
    # gazebo_iris: F(u = 0) = 4 k w_min^2 = 4 * 5.84e-6 * 100^2 = 0.2336 N
    data = default_data()
    data["vehicle"].update(mass_kg=1.535, thrust_model={"name": "gazebo_iris"})
    data["controller"].update(thrust_min_n=0.2, mass_kg=1.535)
    with pytest.raises(ConfigError) as err:
        load_app_config(write(tmp_path, data))
    assert err.value.key == "controller.thrust_min_n" and "0.2336 N" in str(err.value)


def test_controller_mass_mismatch_is_allowed_but_listed(tmp_path):
    cfg = load_modified(tmp_path, controller={"mass_kg": 1.86})
    assert cfg.controller.mass_kg == 1.86 and "differs" in cfg.warnings()[0]


@pytest.mark.parametrize("changes,key", [
    ({"geofence_min_ned_m": [0.5, -3.0, -3.0]}, "guard.geofence_min_ned_m[0]"),
    ({"geofence_max_ned_m": [3.0, -0.1, 0.3]}, "guard.geofence_max_ned_m[1]"),
    ({"geofence_max_ned_m": [3.0, 3.0, -0.05]}, "guard.geofence_max_ned_m[2]"),  # the ground start
    ({"geofence_min_ned_m": [-3.0, -3.0, -0.9]}, "guard.geofence_min_ned_m[2]"),  # take-off point 1 m up
])
def test_geofence_must_contain_start_and_takeoff_point(tmp_path, changes, key):
    with pytest.raises(ConfigError) as err:
        load_modified(tmp_path, guard=changes)
    assert err.value.key == key and "does not contain" in str(err.value)


def test_geofence_contains_a_moved_start(tmp_path):
    cfg = load_modified(tmp_path, mission={"start_ned_m": [2.9, -2.9, 0.2], "takeoff_height_m": 3.2})
    assert cfg.mission.start_ned_m == (2.9, -2.9, 0.2)
    with pytest.raises(ConfigError, match="take-off point"):
        load_modified(tmp_path, mission={"start_ned_m": [2.9, -2.9, 0.2], "takeoff_height_m": 3.3})


def test_loop_period_pose_rate_and_guard_rate_cross_checks(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_modified(tmp_path, loop={"rate_hz": 15.0})  # period 0.0667 s > dt_max_s 0.05 s
    assert err.value.key == "controller.dt_max_s"
    assert load_modified(tmp_path, loop={"rate_hz": 20.0}).loop.period_s == 0.05
    with pytest.raises(ConfigError) as err:
        load_modified(tmp_path, link={"stream_rates_hz": {"ODOMETRY": 15.0}})
    assert err.value.key == "guard.min_pose_rate_hz"
    # no pose stream requested: PX4's default onboard rate, 30 Hz
    assert load_modified(tmp_path, link={"stream_rates_hz": {"SYS_STATUS": 5.0}}).link.pose_rate_hz() == 30.0
    with pytest.raises(ConfigError) as err:
        load_modified(tmp_path, controller={"rate_limit_radps": [0.8, 1.2, 0.8]})
    assert err.value.key == "guard.max_command_rate_radps" and "1.2 rad/s" in str(err.value)


def test_built_in_code_equals_the_defaults():
    cfg = AppConfig(vehicle=VehicleConfig())
    assert dataclasses.replace(load_app_config(None), link=cfg.link) == cfg
    with pytest.raises(ConfigError, match="hovering 6 kg"):
        VehicleConfig(mass_kg=6.0)


def test_make_guard_bounds_commands_by_the_controller():
    g = load_app_config(None).make_guard()
    assert g.validate_command([27.0, 0.8, -0.8, 0.0]) is None
    assert g.validate_command([math.nextafter(27.0, math.inf), 0.0, 0.0, 0.0]) is not None
    assert g.validate_command([0.49, 0.0, 0.0, 0.0]) is not None


def test_loop_schedule_choices(tmp_path):
    assert load_modified(tmp_path, loop={"schedule": "pose"}).loop.schedule == "pose"
    with pytest.raises(ConfigError, match="deadline, pose"):
        load_modified(tmp_path, loop={"schedule": "sometimes"})


def test_the_loaded_config_pickles_for_worker_processes():
    import pickle
    import types

    cfg = load_app_config(None)
    back = pickle.loads(pickle.dumps(cfg))
    assert back == cfg and isinstance(back.link.stream_rates_hz, types.MappingProxyType)


def test_mock_batch_must_be_a_boolean(tmp_path):
    data = default_data()
    data["sim"]["mock_batch"] = "maybe"
    with pytest.raises(ConfigError, match="sim.mock_batch: expected true or false, got str"):
        load_app_config(write(tmp_path, data))


@pytest.mark.parametrize("value", ["yes", 1, None])
def test_rc_start_unsigned_udp_must_be_a_boolean(tmp_path, value):
    data = default_data()
    data["service"]["rc_start_unsigned_udp"] = value
    p = write(tmp_path, data)
    with pytest.raises(ConfigError, match=r"service.rc_start_unsigned_udp.*expected true or false"):
        load_app_config(p)
