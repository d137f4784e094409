"""A fleet file (``configs/fleets/*.yaml``): several vehicles, one room frame, one formation, one separation.

Top level (every key but ``vehicles`` optional)::

    name:                 the fleet's name (the run directory's)
    trajectory:           the formation's trajectory (nrd.trajectories registry name), in the ROOM frame
    period_s, scale:      its period (none: the paper's) and amplitude scale
    center_room_ned_m:    where its centre sits in the room (added to the registry's centre)
    duration_s:           tracking time (none: each config's mission.default_duration_s, which must agree)
    controller:           nr | nr-plus | px4-ff (every vehicle; a vehicle's own ``controller`` wins)
    min_separation_m:     the plan must keep every pair at least this far apart over the whole mission
                          (take-off, settle, tracking, return, landing); a plan that does not is refused
                          before anything arms (nrd.fleet.plan)
    guard_separation_m:   in flight, two vehicles predicted (over ``guard_horizon_s``) closer than this are held
                          apart and landed, and so is every other vehicle (nrd.fleet.separation); at most
                          min_separation_m: the gap between the two is the tracking error the plan allows
    guard_horizon_s:      how far ahead the guard predicts (none: the largest controller horizon of the fleet)
    settle_tolerance_m, settle_speed_mps: a vehicle counts as settled at its start point within these
    sync_timeout_s:       the longest a gate (all streaming; all settled) may wait for the slowest vehicle
    vehicles:             the list below

Per vehicle::

    name:               unique, [A-Za-z0-9_-]
    config:             a daemon config (a shipped name: sim, sih, x500v2; or a path, relative to the fleet file)
    overrides:          any of that config's keys, merged over it (e.g. ``{guard: {geofence_max_ned_m: ...}}``)
    connect:            its link (pymavlink connection string); none: its own built-in sitl_mock
    service:            instead of a link: the control socket of the ``nrd serve`` flying it on its own computer
                        (an SSH-forwarded Unix socket, relative to the fleet file; nrd.fleet.remote); every vehicle
                        of a fleet has one or none has; ``config`` is then the one that service runs (the plan uses
                        its mission times)
    target_system:      its autopilot's MAVLink system id (PX4 SITL instance N: N + 1)
    signing_key_file:   its MAVLink 2 signing key (none: the config's)
    origin_room_ned_m:  where its local NED origin (PX4's EKF origin, where it powered up) sits in the room;
                        flying on motion capture PX4 fuses the room frame itself: leave it at [0, 0, 0]
    ground_room_ned_m:  where it stands before take-off (none: its origin); a mocap fleet's vehicles set it
    offset_room_ned_m, phase, time_shift_s, rotation_deg: its place in the formation (nrd.trajectories.placed)
    trajectory:         its own trajectory instead of the formation's (same room frame, placed the same way)
    vehicle, scenario:  its built-in sitl_mock's vehicle model and scenario (faults on one vehicle)

The room frame is NED-aligned (x North, y East, z down): every local frame is PX4's NED (North from the
magnetometer), so a vehicle's room position is its local one plus ``origin_room_ned_m``; nothing rotates.
Errors are :class:`nrd.core.config.ConfigError` naming the fleet file and the key.
"""

from __future__ import annotations

import copy
import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import yaml

from nrd.app.config import CONFIGS_DIR, AppConfig
from nrd.core.config import ConfigError, bounded, check_ranges, from_mapping, load_yaml

__all__ = ["FleetVehicle", "FleetSpec", "LoadedVehicle", "Fleet", "load_fleet", "FLEETS_DIR", "list_fleets"]

FLEETS_DIR = CONFIGS_DIR / "fleets"
_NAME = re.compile(r"^[A-Za-z0-9_-]{1,32}$")


@dataclass(frozen=True)
class FleetVehicle:
    """One vehicle of a fleet file (module docstring)."""

    name: str
    config: str = "sim"
    overrides: Any = field(default_factory=dict, metadata={"doc": "config keys merged over ``config``"})
    connect: Optional[str] = None
    service: Optional[str] = None
    target_system: int = bounded(1, 1, 255, doc="the autopilot's MAVLink system id")
    signing_key_file: Optional[str] = None
    origin_room_ned_m: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), -100.0, 100.0, unit="m")
    ground_room_ned_m: Optional[tuple[float, float, float]] = bounded(None, -100.0, 100.0, unit="m",
                                                                      doc="where it stands before take-off; none: "
                                                                          "its origin (PX4 powered up there)")
    offset_room_ned_m: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), -100.0, 100.0, unit="m")
    phase: float = bounded(0.0, -1.0, 1.0, doc="fraction of the formation's period added to its time")
    time_shift_s: float = bounded(0.0, -3600.0, 3600.0, unit="s")
    rotation_deg: float = bounded(0.0, -360.0, 360.0, unit="deg", doc="the trajectory turned about its centre")
    trajectory: Optional[str] = None
    controller: Optional[str] = None
    vehicle: Optional[str] = None
    scenario: Optional[str] = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ConfigError("", "name", f"{self.name!r}: 1-32 letters, digits, '_' or '-'")
        check_ranges(self)
        if self.service is not None and self.connect is not None:
            raise ConfigError("", "service", "a vehicle flown by its own nrd serve has no connect here (its "
                                             "service has the link): give one of connect, service")
        if not isinstance(self.overrides, dict):
            raise ConfigError("", "overrides", f"expected a mapping of config sections, got "
                                               f"{type(self.overrides).__name__}")


@dataclass(frozen=True)
class FleetSpec:
    """A fleet file's content (module docstring)."""

    vehicles: tuple[FleetVehicle, ...]
    name: str = "fleet"
    trajectory: str = "circle_horizontal"
    period_s: Optional[float] = bounded(None, 0.5, 600.0, unit="s")
    scale: float = bounded(1.0, 0.01, 10.0, lo_open=False)
    center_room_ned_m: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), -100.0, 100.0, unit="m")
    duration_s: Optional[float] = bounded(None, 1.0, 3600.0, unit="s")
    controller: str = "nr"
    min_separation_m: float = bounded(0.5, 0.05, 50.0, unit="m")
    guard_separation_m: Optional[float] = bounded(None, 0.01, 50.0, unit="m")
    guard_horizon_s: Optional[float] = bounded(None, 0.0, 5.0, unit="s")
    settle_tolerance_m: float = bounded(0.15, 0.01, 2.0, unit="m")
    settle_speed_mps: float = bounded(0.2, 0.01, 2.0, unit="m/s")
    sync_timeout_s: float = bounded(30.0, 1.0, 600.0, unit="s")

    def __post_init__(self) -> None:
        check_ranges(self)
        if not _NAME.match(str(self.name)):
            raise ConfigError("", "name", f"{self.name!r}: 1-32 letters, digits, '_' or '-'")
        if not self.vehicles:
            raise ConfigError("", "vehicles", "the fleet has no vehicle; list at least one")
        seen: dict = {}
        for i, v in enumerate(self.vehicles):
            for what, value in (("name", v.name), ("target_system on one link", (v.connect, v.target_system)),
                                ("connect", v.connect), ("service", v.service)):
                if what in ("connect", "service") and value is None:
                    continue
                if what.startswith("target") and v.service is not None:
                    continue  # each service has its own link
                if (what, value) in seen:
                    j = seen[(what, value)]
                    shown = (f"target_system {v.target_system} on {v.connect or 'the built-in sitl_mock'}"
                             if what.startswith("target") else repr(value))
                    raise ConfigError("", f"vehicles[{i}].{what.split()[0]}",
                                      f"{shown} is vehicles[{j}]'s too: every vehicle needs its own")
                seen[(what, value)] = i
        services = [v.service is not None for v in self.vehicles]
        if any(services) and not all(services):
            raise ConfigError("", "vehicles", "some vehicles have a service and some do not: a fleet is flown either "
                                              "from this computer (connect) or by each vehicle's nrd serve (service)")
        g = self.guard_separation
        if g > self.min_separation_m:
            raise ConfigError("", "guard_separation_m", f"{g:g} m is above min_separation_m "
                                                        f"{self.min_separation_m:g} m; allowed: <= min_separation_m")

    @property
    def guard_separation(self) -> float:
        """The guard's distance (default 0.6 x min_separation_m: 0.3 m for the usual 0.5 m)."""
        return self.guard_separation_m if self.guard_separation_m is not None else 0.6 * self.min_separation_m


@dataclass(frozen=True)
class LoadedVehicle:
    """A fleet vehicle with its daemon config resolved (overrides, link and controller applied)."""

    spec: FleetVehicle
    cfg: AppConfig
    controller: str

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def ground_room_ned_m(self) -> tuple:
        """Where it stands before take-off, room frame (its origin unless the file says)."""
        g = self.spec.ground_room_ned_m
        return tuple(g) if g is not None else tuple(self.spec.origin_room_ned_m)

    @property
    def ground_local_ned_m(self) -> tuple:
        return tuple(g - o for g, o in zip(self.ground_room_ned_m, self.spec.origin_room_ned_m))


@dataclass(frozen=True)
class Fleet:
    """A loaded fleet file: the spec, every vehicle's config, where the file is."""

    spec: FleetSpec
    vehicles: tuple[LoadedVehicle, ...]
    path: Path


def _deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _config_path(name: str, fleet_path: Path) -> Path:
    p = Path(name)
    if not p.is_absolute() and (fleet_path.parent / p).is_file():
        return fleet_path.parent / p
    if p.is_file():
        return p
    if (CONFIGS_DIR / f"{name}.yaml").is_file():
        return CONFIGS_DIR / f"{name}.yaml"
    return fleet_path.parent / p  # the error names this one


def _vehicle_config(v: FleetVehicle, i: int, fleet_path: Path, controller: str) -> AppConfig:
    """The vehicle's daemon config: its file, its overrides, its link's target system and key."""
    where = f"{fleet_path}: vehicles[{i}] ({v.name})"
    path = _config_path(v.config, fleet_path)
    try:
        load_yaml(path, AppConfig)  # the file on its own first: its errors name it
    except ConfigError as exc:
        if exc.key:  # a key of that config: its own file and key say it
            raise
        raise ConfigError(str(fleet_path), f"vehicles[{i}].config", f"{v.config!r} ({path}): {exc.problem}; give a "
                                                                    "shipped config name (sim, sih, x500v2) or a "
                                                                    "path relative to the fleet file") from None
    data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    # a fleet returns along the path (the spacing holds down to rest) unless the vehicle's overrides say otherwise
    data = _deep_merge(_deep_merge(data, {"mission": {"return_to": "path"}}), v.overrides)
    link = dict(data.get("link") or {})
    link["target_system"] = v.target_system
    if v.connect is not None:
        link["connect"] = v.connect
    if v.signing_key_file is not None:
        key = Path(v.signing_key_file)
        link["signing_key_file"] = str(key if key.is_absolute() else fleet_path.parent / key)
    data["link"] = link
    if v.vehicle is not None or v.scenario is not None:
        sim = dict(data.get("sim") or {})
        if v.vehicle is not None:
            sim["vehicle"] = v.vehicle
        if v.scenario is not None:
            sim["scenario"] = v.scenario
        data["sim"] = sim
    try:
        cfg = from_mapping(AppConfig, data, source=f"{where} config {path}")
    except ConfigError as exc:
        raise ConfigError(f"{where} (config {path.name} with its overrides)", exc.key, exc.problem) from None
    return cfg


def _check_controller(name: str, key: str, source: str) -> str:
    from nrd.controllers.registry import controller_names

    names = controller_names()
    if name not in names:
        raise ConfigError(source, key, f"{name!r} is not a controller; choose one of {', '.join(names)}")
    return name


def load_fleet(path, *, links: Optional[dict] = None) -> Fleet:
    """The fleet file ``path`` (a path, or the name of a shipped one in configs/fleets) validated, every vehicle's
    config loaded with its overrides; :class:`ConfigError` naming the file and the key otherwise.  ``links``
    {vehicle name: (connect, target_system)} replaces those vehicles' links (a bench's PX4 SITL instances)."""
    p = Path(path)
    if not p.exists() and (FLEETS_DIR / f"{path}.yaml").is_file():
        p = FLEETS_DIR / f"{path}.yaml"
    spec = load_yaml(p, FleetSpec)
    if links:
        unknown = sorted(set(links) - {v.name for v in spec.vehicles})
        if unknown:
            raise ConfigError(str(p), "vehicles", f"no vehicle named {', '.join(unknown)}")
        spec = dataclasses.replace(spec, vehicles=tuple(
            dataclasses.replace(v, connect=links[v.name][0], target_system=int(links[v.name][1]))
            if v.name in links else v for v in spec.vehicles))
    source = str(p)
    _check_controller(spec.controller, "controller", source)
    loaded = []
    for i, v in enumerate(spec.vehicles):
        ctl = _check_controller(v.controller, f"vehicles[{i}].controller", source) if v.controller else spec.controller
        cfg = _vehicle_config(v, i, p, ctl)
        if spec.duration_s is None and loaded and \
                cfg.mission.default_duration_s != loaded[0].cfg.mission.default_duration_s:
            raise ConfigError(source, f"vehicles[{i}].config",
                              f"mission.default_duration_s {cfg.mission.default_duration_s:g} s differs from "
                              f"vehicles[0]'s {loaded[0].cfg.mission.default_duration_s:g} s: the fleet tracks on one "
                              "shared time; set duration_s in the fleet file")
        loaded.append(LoadedVehicle(v, cfg, ctl))
    _check_trajectory(spec, source)
    return Fleet(spec, tuple(loaded), p)


def _check_trajectory(spec: FleetSpec, source: str) -> None:
    from nrd.trajectories import list_trajectories, trajectory_aliases

    known = set(list_trajectories()) | set(trajectory_aliases())
    for key, name in [("trajectory", spec.trajectory)] + [
            (f"vehicles[{i}].trajectory", v.trajectory) for i, v in enumerate(spec.vehicles) if v.trajectory]:
        if str(name).strip().lower().replace("-", "_") not in known:
            raise ConfigError(source, key, f"{name!r} is not a trajectory; choose one of "
                                           f"{', '.join(list_trajectories())}")


def list_fleets() -> list[str]:
    """The shipped fleet files (names of configs/fleets/*.yaml)."""
    return sorted(q.stem for q in FLEETS_DIR.glob("*.yaml")) if FLEETS_DIR.is_dir() else []
