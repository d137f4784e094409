"""Fleet files (nrd.fleet.config): the shipped ones load; every bad input is a ConfigError naming the file and the
key; overrides, the link and the sim settings land in each vehicle's daemon config; the CLI prints one error line."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from nrd.app.config import CONFIGS_DIR
from nrd.core.config import ConfigError
from nrd.fleet.config import FLEETS_DIR, FleetSpec, FleetVehicle, list_fleets, load_fleet

ROOT = Path(__file__).resolve().parents[2]

BASE = {
    "name": "t2",
    "trajectory": "circle_horizontal",
    "min_separation_m": 0.5,
    "vehicles": [
        {"name": "a", "config": "sim", "target_system": 1, "origin_room_ned_m": [1.8, 0.0, 0.0]},
        {"name": "b", "config": "sim", "target_system": 2, "origin_room_ned_m": [-1.8, 0.0, 0.0], "phase": 0.5},
    ],
}


def _write(tmp_path, data, name="fleet.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data), encoding="utf-8")
    return p


def _with(mutate):
    d = copy.deepcopy(BASE)
    mutate(d)
    return d


def _error(tmp_path, mutate) -> tuple[ConfigError, Path]:
    p = _write(tmp_path, _with(mutate))
    with pytest.raises(ConfigError) as info:
        load_fleet(p)
    return info.value, p


# --- the shipped fleets -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["circle3", "crossing3"])
def test_shipped_fleets_load_by_name_and_by_path(name):
    by_name = load_fleet(name)
    by_path = load_fleet(FLEETS_DIR / f"{name}.yaml")
    assert by_name.spec == by_path.spec and by_name.path.resolve() == (FLEETS_DIR / f"{name}.yaml").resolve()
    spec = by_name.spec
    assert spec.name == name and [v.name for v in spec.vehicles] == ["alpha", "bravo", "charlie"]
    assert [lv.cfg.link.target_system for lv in by_name.vehicles] == [1, 2, 3]
    assert [v.phase for v in spec.vehicles] == pytest.approx([0.0, 1 / 3, 2 / 3])
    assert spec.min_separation_m == 0.5 and spec.guard_separation == 0.3
    assert all(lv.controller == "nr" for lv in by_name.vehicles)
    assert name in list_fleets()


def test_circle3_origins_sit_one_metre_outside_the_circle_on_their_radii():
    """Radius 0.8 m (the file's comment): each origin is 1.8 m from the centre at 0, 120, 240 deg."""
    spec = load_fleet("circle3").spec
    for v, ang in zip(spec.vehicles, (0.0, 120.0, 240.0)):
        x, y, z = v.origin_room_ned_m
        assert math.hypot(x, y) == pytest.approx(1.8, abs=1e-4) and z == 0.0
        assert math.degrees(math.atan2(y, x)) % 360.0 == pytest.approx(ang, abs=1e-3)


def test_guard_separation_defaults_to_six_tenths_of_the_minimum():
    spec = FleetSpec(vehicles=(FleetVehicle("a"),), min_separation_m=1.0)
    assert spec.guard_separation == pytest.approx(0.6)


# --- errors: the file and the key ------------------------------------------------------------------------------


def _names(exc: ConfigError, path: Path, key: str) -> None:
    msg = str(exc)
    assert str(path) in exc.source and str(path) in msg, msg
    assert key in exc.key and key in msg, msg


def test_unknown_top_level_key(tmp_path):
    exc, p = _error(tmp_path, lambda d: d.update(formation="x"))
    _names(exc, p, "formation")
    assert "unknown key" in str(exc) and "min_separation_m" in str(exc)  # the allowed keys are listed


def test_unknown_vehicle_key(tmp_path):
    exc, p = _error(tmp_path, lambda d: d["vehicles"][1].update(colour="red"))
    _names(exc, p, "vehicles[1].colour")
    assert "unknown key" in str(exc) and "origin_room_ned_m" in str(exc)


def test_duplicate_vehicle_names(tmp_path):
    exc, p = _error(tmp_path, lambda d: d["vehicles"][1].update(name="a"))
    _names(exc, p, "vehicles[1].name")
    assert "vehicles[0]" in str(exc)


def test_two_vehicles_on_one_connect_string(tmp_path):
    def same_link(d):
        for v in d["vehicles"]:
            v["connect"] = "udpin:127.0.0.1:14550"
    exc, p = _error(tmp_path, same_link)
    _names(exc, p, "vehicles[1].connect")
    assert "udpin:127.0.0.1:14550" in str(exc)


def test_different_connect_strings_load(tmp_path):
    def two_links(d):
        d["vehicles"][0]["connect"] = "udpin:127.0.0.1:14550"
        d["vehicles"][1]["connect"] = "udpin:127.0.0.1:14551"
    fleet = load_fleet(_write(tmp_path, _with(two_links)))
    assert [lv.cfg.link.connect for lv in fleet.vehicles] == ["udpin:127.0.0.1:14550", "udpin:127.0.0.1:14551"]


def test_guard_separation_above_the_minimum(tmp_path):
    exc, p = _error(tmp_path, lambda d: d.update(guard_separation_m=0.6))
    _names(exc, p, "guard_separation_m")
    assert "min_separation_m" in exc.problem


def test_guard_separation_equal_to_the_minimum_loads(tmp_path):
    assert load_fleet(_write(tmp_path, _with(lambda d: d.update(guard_separation_m=0.5)))).spec.guard_separation == 0.5


@pytest.mark.parametrize("section, key, bad, listed", [
    ("top", "trajectory", "spiral_of_doom", "circle_horizontal"),
    ("vehicle", "trajectory", "spiral_of_doom", "circle_horizontal"),
    ("top", "controller", "pid9000", "nr-plus"),
    ("vehicle", "controller", "pid9000", "nr-plus"),
])
def test_unknown_trajectory_or_controller(tmp_path, section, key, bad, listed):
    if section == "top":
        exc, p = _error(tmp_path, lambda d: d.update({key: bad}))
    else:
        exc, p = _error(tmp_path, lambda d: d["vehicles"][1].update({key: bad}))
        key = f"vehicles[1].{key}"
    _names(exc, p, key)
    assert bad in str(exc) and listed in str(exc)  # the choices are listed


@pytest.mark.parametrize("phase", [1.5, -1.01])
def test_phase_out_of_range(tmp_path, phase):
    exc, p = _error(tmp_path, lambda d: d["vehicles"][1].update(phase=phase))
    _names(exc, p, "vehicles[1].phase")
    assert "out of range" in str(exc)


def test_vehicle_config_that_does_not_exist(tmp_path):
    exc, p = _error(tmp_path, lambda d: d["vehicles"][1].update(config="no_such_config.yaml"))
    assert "no_such_config" in str(exc)
    _names(exc, p, "vehicles[1].config")


def test_vehicle_config_that_does_not_exist_is_a_config_error(tmp_path):
    exc, _ = _error(tmp_path, lambda d: d["vehicles"][1].update(config="no_such_config.yaml"))
    assert "no_such_config.yaml" in str(exc) and "not found" in str(exc)


def test_bad_override_key_names_the_fleet_file_the_vehicle_and_the_key(tmp_path):
    exc, p = _error(tmp_path, lambda d: d["vehicles"][1].update(overrides={"guard": {"nope": 1}}))
    _names(exc, p, "guard.nope")
    assert "(b)" in str(exc) and "vehicles[1]" in str(exc)


def test_overrides_must_be_a_mapping(tmp_path):
    exc, p = _error(tmp_path, lambda d: d["vehicles"][0].update(overrides=[1, 2]))
    _names(exc, p, "vehicles[0].overrides")


def test_no_vehicles(tmp_path):
    exc, p = _error(tmp_path, lambda d: d.update(vehicles=[]))
    _names(exc, p, "vehicles")


# --- what lands in each vehicle's config ----------------------------------------------------------------------


def test_overrides_change_only_their_vehicle(tmp_path):
    fence = [2.0, 2.5, 0.25]
    fleet = load_fleet(_write(tmp_path, _with(
        lambda d: d["vehicles"][1].update(overrides={"guard": {"geofence_max_ned_m": fence}}))))
    plain = yaml.safe_load((CONFIGS_DIR / "sim.yaml").read_text(encoding="utf-8"))
    a, b = fleet.vehicles
    assert tuple(b.cfg.guard.geofence_max_ned_m) == tuple(fence)
    assert tuple(a.cfg.guard.geofence_max_ned_m) != tuple(fence)
    assert tuple(a.cfg.guard.geofence_max_ned_m) == tuple(plain["guard"]["geofence_max_ned_m"])
    # the rest of the section is the file's (a deep merge, not a replacement)
    assert b.cfg.guard.geofence_min_ned_m == a.cfg.guard.geofence_min_ned_m


def test_target_system_connect_and_scenario_land_in_link_and_sim(tmp_path):
    def set_them(d):
        d["vehicles"][0].update(target_system=7, connect="udpin:127.0.0.1:14600")
        d["vehicles"][1].update(target_system=9, scenario="battery_low", vehicle="x500v2_paper")
    fleet = load_fleet(_write(tmp_path, _with(set_them)))
    a, b = fleet.vehicles
    assert a.cfg.link.target_system == 7 and a.cfg.link.connect == "udpin:127.0.0.1:14600"
    assert b.cfg.link.target_system == 9 and b.cfg.link.connect is None
    assert b.cfg.sim.scenario == "battery_low" and b.cfg.sim.vehicle == "x500v2_paper"
    assert a.cfg.sim.scenario is None


def test_a_vehicle_controller_wins_over_the_fleets(tmp_path):
    fleet = load_fleet(_write(tmp_path, _with(lambda d: d["vehicles"][1].update(controller="px4-ff"))))
    assert [lv.controller for lv in fleet.vehicles] == ["nr", "px4-ff"]


def test_a_relative_config_path_resolves_against_the_fleet_files_folder(tmp_path, monkeypatch):
    sub = tmp_path / "fleetdir"
    sub.mkdir()
    own = yaml.safe_load((CONFIGS_DIR / "sim.yaml").read_text(encoding="utf-8"))
    own.setdefault("guard", {})["geofence_max_ned_m"] = [1.25, 1.5, 0.125]
    (sub / "mine.yaml").write_text(yaml.safe_dump(own), encoding="utf-8")
    p = _write(sub, _with(lambda d: d["vehicles"][0].update(config="mine.yaml")))
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # not the fleet file's folder
    fleet = load_fleet(p)
    assert tuple(fleet.vehicles[0].cfg.guard.geofence_max_ned_m) == (1.25, 1.5, 0.125)
    assert tuple(fleet.vehicles[1].cfg.guard.geofence_max_ned_m) != (1.25, 1.5, 0.125)


# --- the CLI: one line, exit 2, no traceback ------------------------------------------------------------------------


def test_cli_fleet_plan_bad_file_is_one_error_line_in_process(tmp_path, capsys):
    from nrd.cli import main

    p = _write(tmp_path, _with(lambda d: d.update(guard_separation_m=0.9)))
    assert main(["fleet", "plan", "--fleet", str(p)]) == 2
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("nrd: error: ")
    assert str(p) in lines[0] and "guard_separation_m" in lines[0] and "Traceback" not in err


def test_cli_fleet_plan_bad_file_subprocess(tmp_path):
    p = _write(tmp_path, _with(lambda d: d["vehicles"][1].update(colour="red")))
    r = subprocess.run([sys.executable, "-m", "nrd.cli", "fleet", "plan", "--fleet", str(p)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and lines[0].startswith("nrd: error: ") and "vehicles[1].colour" in lines[0]
    assert "Traceback" not in r.stderr


def test_two_vehicles_with_one_target_system_on_one_link(tmp_path):
    exc, p = _error(tmp_path, lambda d: d["vehicles"][1].update(target_system=1))
    _names(exc, p, "vehicles[1].target_system")
