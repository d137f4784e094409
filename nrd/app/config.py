"""The daemon's whole configuration: one YAML file validated into frozen dataclasses.

Sections (every key optional except ``vehicle``; see ``configs/sim.yaml``)::

    vehicle:    VehicleConfig   what flies: mass, thrust model, limits of the trajectory check
    controller: NRConfig        the NR flow controller (nrd.control.nr_flow)
    nr_plus:    NRPlusConfig    what ``--controller nr-plus`` changes on top of ``controller``
    loop:       LoopConfig      tick rate and which controller streams
    guard:      GuardConfig     the safety guard's bounds (nrd.flight.guard)
    mission:    MissionConfig   phase durations of the mission
    link:       LinkSettings    connection string, stream rates, heartbeat, commands
    sim:        SimSettings     sitl_mock's vehicle / scenario for ``nrd sim`` and ``nrd fly`` without --connect
    pose:       PoseSettings    which pose source is authoritative (nrd.pose.POSE_SOURCES)
    service:    ServiceSettings ``nrd serve``: the RC-switch mission, control socket, run directories
    identify:   IdentifySettings ``nrd identify``: the identification flight's excitations and fit gates
    log:        LogSettings     what a mission does when its flight log cannot be written (nrd.records.log_settings)

Cross-checks (:class:`AppConfig`), each a :class:`nrd.core.config.ConfigError` naming the key:

* ``controller.thrust_max_n`` must not exceed the vehicle thrust model's force at
  throttle 1, nor ``controller.thrust_min_n`` lie below its force at the lowest
  throttle (the throttle would be clamped: the controller's barrier would guard a
  range PX4 cannot produce); a controller mass different from the vehicle's is
  allowed (the mass-mismatch experiments) and only listed by :meth:`AppConfig.warnings`;
* the geofence must contain the start point ``mission.start_ned_m`` and the
  take-off point ``takeoff_height_m`` above it;
* ``controller.dt_max_s`` must be at least one loop period (else every Euler step is cut);
* the requested pose stream (ODOMETRY, else LOCAL_POSITION_NED, else PX4's
  default 30 Hz onboard rate) must reach ``guard.min_pose_rate_hz``;
* ``guard.max_command_rate_radps`` must admit the controller's rate limits (else
  the guard would abort a controller working as designed);
* ``mission.transient_s`` must be shorter than ``mission.default_duration_s``.
"""

from __future__ import annotations

import math
import types
import dataclasses
from dataclasses import dataclass, field
import typing
from pathlib import Path
from typing import Any, Mapping, Optional

from nrd.core.config import ConfigError, bounded, check_ranges, load_yaml, one_of
from nrd.control.nr_flow import NRConfig
from nrd.control.nr_plus import NR_PLUS_DEFAULTS
from nrd.controllers.registry import CONTROLLER_NAMES, controller_names
from nrd.flight.guard import Guard, GuardConfig
from nrd.link.codec import message_names
from nrd.link.connection import DEFAULT_CONNECTION, parse_connection
from nrd.pose import DEFAULT_POSE_SOURCE, pose_source_names
from nrd.core.thrust_models import ThrustModel, ThrustModelConfig
from nrd.records.log_settings import LogSettings
from nrd.service.settings import ServiceSettings
from nrd.identify.settings import IdentifySettings

__all__ = [
    "AppConfig",
    "NRPlusConfig",
    "NR_PLUS_DEFAULTS",
    "VehicleConfig",
    "LoopConfig",
    "MissionConfig",
    "LinkSettings",
    "SimSettings",
    "PoseSettings",
    "ServiceSettings",
    "IdentifySettings",
    "CONFIGS_DIR",
    "DEFAULT_CONFIG",
    "DEFAULT_STREAM_RATES_HZ",
    "PX4_DEFAULT_POSE_RATE_HZ",
    "list_app_configs",
    "load_app_config",
]

#: ``configs/`` of the repository (editable install), beside the package
CONFIGS_DIR = Path(__file__).resolve().parents[2] / "configs"
#: the default configuration: the paper's x500 v2 flown in sitl_mock
DEFAULT_CONFIG = CONFIGS_DIR / "sim.yaml"
#: PX4's default ODOMETRY / LOCAL_POSITION_NED rate on the onboard link (PX4_MAVLINK.md)
PX4_DEFAULT_POSE_RATE_HZ = 30.0

#: Streams requested with SET_MESSAGE_INTERVAL by default (Hz).  ODOMETRY at the
#: loop rate (PX4's estimator publishes on an 8 ms grid: 100 Hz on average);
#: the rest at PX4's onboard defaults, BATTERY_STATUS raised from 0.5 Hz.
DEFAULT_STREAM_RATES_HZ: Mapping[str, float] = types.MappingProxyType({
    "ODOMETRY": 100.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "EXTENDED_SYS_STATE": 5.0,
    "SYS_STATUS": 5.0,
    "BATTERY_STATUS": 1.0,
    "RC_CHANNELS": 20.0,
})


def _whole(obj: Any, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError("", name, f"expected a whole number, got {v!r}")


@dataclass(frozen=True)
class VehicleConfig:
    """The vehicle that flies (YAML ``vehicle``): its mass, thrust model and the limits
    the mission's trajectory feasibility check uses."""

    name: str = "x500v2_paper"
    mass_kg: float = bounded(1.69, 0.05, 50.0, unit="kg", doc="take-off mass")
    thrust_model: ThrustModelConfig = field(default_factory=lambda: ThrustModelConfig("x500v2_paper"))
    max_speed_mps: float = bounded(2.0, 0.0, 30.0, lo_open=True, unit="m/s", doc="trajectory speed limit")
    max_acc_mps2: float = bounded(9.8, 0.0, 50.0, lo_open=True, unit="m/s^2",
                                  doc="trajectory acceleration limit (g tan 45 deg)")
    max_tilt_deg: float = bounded(45.0, 0.0, 90.0, lo_open=True, hi_open=True, unit="deg",
                                  doc="trajectory tilt limit (PX4 MPC_TILTMAX_AIR)")
    max_rate_radps: float = bounded(3.84, 0.0, 20.0, lo_open=True, unit="rad/s",
                                    doc="trajectory body angular speed limit |w|")

    def __post_init__(self) -> None:
        check_ranges(self)
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError("", "name", f"expected a non-empty name, got {self.name!r}")
        if not isinstance(self.thrust_model, ThrustModelConfig):
            raise ConfigError("", "thrust_model", f"expected a ThrustModelConfig, got {type(self.thrust_model).__name__}")
        model = self.thrust_model.build()
        try:
            model.hover_throttle(self.mass_kg)
        except ValueError as exc:
            raise ConfigError("", "mass_kg", str(exc)) from None

    def build_thrust_model(self) -> ThrustModel:
        """The thrust model this vehicle flies with."""
        return self.thrust_model.build()


#: The recommended variant set: :data:`nrd.control.nr_plus.NR_PLUS_DEFAULTS` (the library's; keys are NRConfig's).


def _nr_plus_fields() -> list:
    hints = typing.get_type_hints(NRConfig)
    by_name = {f.name: f for f in dataclasses.fields(NRConfig)}
    return [(k, hints[k], field(default=v, metadata=by_name[k].metadata)) for k, v in NR_PLUS_DEFAULTS.items()]


def _nr_plus_apply(self, base: NRConfig) -> NRConfig:
    """``base`` (the ``controller`` section: mass, limits, ...) with these variant settings."""
    return dataclasses.replace(base, **{k: getattr(self, k) for k in NR_PLUS_DEFAULTS})


def _nr_plus_post_init(self) -> None:
    check_ranges(self)


#: YAML ``nr_plus``: NRConfig's prediction and variant keys, with the recommended set as defaults.
NRPlusConfig = dataclasses.make_dataclass(
    "NRPlusConfig", _nr_plus_fields(), frozen=True,
    namespace={"apply": _nr_plus_apply, "__post_init__": _nr_plus_post_init,
               "__doc__": "What ``--controller nr-plus`` flies on top of ``controller`` (YAML ``nr_plus``)."},
)
NRPlusConfig.__module__ = __name__


@dataclass(frozen=True)
class LoopConfig:
    """The control loop (YAML ``loop``)."""

    rate_hz: float = bounded(100.0, 10.0, 500.0, unit="Hz", doc="tick rate on absolute deadlines")
    #: checked in __post_init__ against the registry as it is then (a controller registered at run time counts)
    controller: str = field(default="nr", metadata={"doc": "what streams: a name of nrd.controllers.registry ("
                                                           + ", ".join(CONTROLLER_NAMES) + ")"})
    schedule: str = one_of("deadline", ("deadline", "pose"),
                           doc="deadline: fixed rate on absolute deadlines; pose: tick on each new pose "
                               "(a watchdog tick 2 periods after the last), for the lowest pose-to-command latency")

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.schedule not in ("deadline", "pose"):
            raise ConfigError("", "schedule", f"{self.schedule!r} is not allowed; choose one of deadline, pose")
        if self.controller not in controller_names():
            raise ConfigError("", "controller",
                              f"{self.controller!r} is not allowed; choose one of {', '.join(controller_names())}")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class MissionConfig:
    """Phase durations of the mission (YAML ``mission``)."""

    stream_before_offboard_s: float = bounded(1.0, 1.0, 10.0, unit="s",
                                              doc="setpoints streamed before the OFFBOARD switch (PX4: >= 1 s)")
    start_ned_m: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), unit="m",
                                                      doc="where the vehicle stands before take-off, NED")
    takeoff_height_m: float = bounded(1.0, 0.1, 10.0, unit="m",
                                      doc="height above the start the take-off must reach (checked against the fence)")
    takeoff_duration_s: float = bounded(4.0, 0.5, 60.0, unit="s", doc="climb to the trajectory's start")
    settle_s: float = bounded(2.0, 0.0, 60.0, unit="s", doc="hold at the start before tracking")
    transient_s: float = bounded(5.0, 0.0, 600.0, unit="s", doc="start of tracking cut from the RMSE")
    return_duration_s: float = bounded(4.0, 0.5, 60.0, unit="s", doc="flight back to the start")
    return_to: str = one_of("start", ("start", "path"),
                            doc="how tracking ends: start = a minimum-jerk flight back to the start point; path = "
                                "slow to rest along the trajectory over return_duration_s and land there (a "
                                "fleet's default: every vehicle slows on the same warp, the spacing holds)")
    land_timeout_s: float = bounded(30.0, 1.0, 600.0, unit="s", doc="NAV_LAND to landed and disarmed")
    autopilot_wait_s: float = bounded(15.0, 1.0, 600.0, unit="s",
                                      doc="wait for the autopilot's first HEARTBEAT before refusing (PX4 sends "
                                          "1 Hz); also how long a silent autopilot is waited for after an abort")
    pose_wait_s: float = bounded(10.0, 1.0, 600.0, unit="s",
                                 doc="wait for the first usable pose after the autopilot is heard before refusing")
    default_duration_s: float = bounded(20.0, 0.1, 3600.0, unit="s", doc="tracking time without --duration")
    takeover: bool = field(default=False, metadata={
        "doc": "fly a vehicle found already armed or in the air, starting from a hold where it is (--takeover); "
               "false: refuse it and send nothing"})

    def __post_init__(self) -> None:
        check_ranges(self)
        if not self.transient_s < self.default_duration_s:
            raise ConfigError("", "transient_s", f"{self.transient_s:g} s must be shorter than default_duration_s "
                                                 f"({self.default_duration_s:g} s), else no sample is left for the RMSE")



def _rebuild_link_settings(values: dict) -> "LinkSettings":
    return LinkSettings(**values)

@dataclass(frozen=True)
class LinkSettings:
    """The MAVLink link (YAML ``link``)."""

    connect: Optional[str] = field(default=DEFAULT_CONNECTION,
                                   metadata={"doc": "pymavlink-style connection string; null = the built-in sitl_mock"})
    stream_rates_hz: Any = field(default_factory=lambda: DEFAULT_STREAM_RATES_HZ,
                                 metadata={"doc": "MESSAGE_NAME: Hz, requested with SET_MESSAGE_INTERVAL"})
    heartbeat_hz: float = bounded(1.0, 1.0, 50.0, unit="Hz", doc="our HEARTBEAT (MAVLink: >= 1 Hz)")
    timesync_hz: float = bounded(10.0, 0.0, 100.0, unit="Hz", doc="TIMESYNC requests (0 = off)")
    command_timeout_s: float = bounded(0.5, 0.05, 10.0, unit="s", doc="COMMAND_ACK wait before a retry")
    command_retries: int = bounded(3, 0, 20, doc="re-sends of an unacknowledged command")
    target_system: Optional[int] = field(default=None, metadata={
        "doc": "pin the autopilot's MAVLink system id (PX4 MAV_SYS_ID, 1..255); null = the first PX4 HEARTBEAT"})
    signing_key_file: Optional[str] = field(default=None, metadata={
        "doc": "MAVLink 2 signing key (64 hex digits, mode 0600; `nrd keygen`); null = unsigned. When set, every "
               "frame sent is signed and unsigned or badly signed frames are refused (nrd.link.signing)"})
    target_component: Optional[int] = field(default=None, metadata={
        "doc": "pin its component id (1 = MAV_COMP_ID_AUTOPILOT1); null = that system's first autopilot component"})

    def __reduce__(self):
        """Picklable (a bench's worker processes get the loaded config): the read-only rate map as a plain dict,
        re-frozen by ``__post_init__``."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        values["stream_rates_hz"] = dict(self.stream_rates_hz)
        return (_rebuild_link_settings, (values,))

    def __post_init__(self) -> None:
        check_ranges(self)
        _whole(self, "command_retries")
        for key in ("target_system", "target_component"):
            v = getattr(self, key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 255):
                raise ConfigError("", key, f"{v!r} is not a MAVLink id; allowed: a whole number 1..255, or null")
        if self.signing_key_file is not None:
            from nrd.link.signing import SigningKeyError, load_key

            if not isinstance(self.signing_key_file, str) or not self.signing_key_file:
                raise ConfigError("", "signing_key_file", f"expected a file path or null, got {self.signing_key_file!r}")
            try:
                load_key(self.signing_key_file)  # a bad key is a start-up error, not a link that never comes up
            except SigningKeyError as exc:
                raise ConfigError("", "signing_key_file", str(exc)) from None
        if self.target_component is not None and self.target_system is None:
            raise ConfigError("", "target_component", "set link.target_system too (a component is pinned within a "
                              "system), or leave both null")
        if self.connect is not None:
            if not isinstance(self.connect, str):
                raise ConfigError("", "connect", f"expected a connection string or null, got {self.connect!r}")
            try:
                parse_connection(self.connect)
            except ValueError as exc:
                raise ConfigError("", "connect", str(exc)) from None
        rates = self.stream_rates_hz
        if rates is None:
            rates = {}
        if not isinstance(rates, Mapping):
            raise ConfigError("", "stream_rates_hz", f"expected a mapping MESSAGE_NAME: Hz, got {type(rates).__name__}")
        known = set(message_names())
        clean: dict[str, float] = {}
        for name, hz in rates.items():
            key = f"stream_rates_hz.{name}"
            if not isinstance(name, str) or name.upper() not in known:
                raise ConfigError("", key, "unknown MAVLink message name (common dialect), e.g. ODOMETRY, "
                                           "ATTITUDE_QUATERNION, LOCAL_POSITION_NED")
            if name.upper() == "HEARTBEAT":
                raise ConfigError("", key, "PX4 refuses SET_MESSAGE_INTERVAL for HEARTBEAT (always 1 Hz); remove it")
            if isinstance(hz, bool) or not isinstance(hz, (int, float)) or not math.isfinite(hz) \
                    or not 0.0 <= hz <= 1000.0:
                raise ConfigError("", key, f"{hz!r} Hz is out of range; allowed: 0 (stream off) to 1000 Hz")
            clean[name.upper()] = float(hz)
        object.__setattr__(self, "stream_rates_hz", types.MappingProxyType(clean))

    def pose_rate_hz(self) -> float:
        """Rate of the pose stream nrd will get: ODOMETRY, else LOCAL_POSITION_NED, else PX4's default."""
        r = self.stream_rates_hz
        return float(r.get("ODOMETRY", r.get("LOCAL_POSITION_NED", PX4_DEFAULT_POSE_RATE_HZ)))


def _shipped(directory: Path) -> list[str]:
    return sorted(p.stem for p in directory.glob("*.yaml")) if directory.is_dir() else []


def _looks_like_path(text: str) -> bool:
    return text.endswith((".yaml", ".yml")) or "/" in text or "\\" in text


@dataclass(frozen=True)
class SimSettings:
    """sitl_mock for ``nrd sim`` and ``nrd fly`` without --connect (YAML ``sim``)."""

    vehicle: str = "x500v2_paper"
    scenario: Optional[str] = None
    physics_rate_hz: float = bounded(500.0, 250.0, 1000.0, unit="Hz", doc="sitl_mock physics / PX4 rate loop")
    seed: Optional[int] = None
    mock_batch: bool = field(default=True, metadata={
        "doc": "the embedded sitl_mock as a SCHED_BATCH process: it never preempts nrd on wake-up, as PX4 on its "
               "own processor cannot (nrd.app.mock_sched)"})

    def __post_init__(self) -> None:
        check_ranges(self)
        vehicles = _shipped(CONFIGS_DIR / "vehicles")
        if not isinstance(self.vehicle, str) or not self.vehicle:
            raise ConfigError("", "vehicle", f"expected a vehicle name or YAML path, got {self.vehicle!r}")
        if not _looks_like_path(self.vehicle) and vehicles and self.vehicle not in vehicles:
            raise ConfigError("", "vehicle", f"unknown vehicle {self.vehicle!r}; shipped vehicles: "
                                             f"{', '.join(vehicles)} (or the path of a vehicle YAML)")
        if self.scenario is not None:
            if not isinstance(self.scenario, str):
                raise ConfigError("", "scenario", f"expected scenario names or null, got {self.scenario!r}")
            scenarios = _shipped(CONFIGS_DIR / "scenarios")
            for part in (s.strip() for s in self.scenario.split(",")):
                if part and not _looks_like_path(part) and scenarios and part not in scenarios:
                    raise ConfigError("", "scenario", f"unknown scenario {part!r}; shipped scenarios: "
                                                      f"{', '.join(scenarios)} (comma-separated, or YAML paths)")
        if self.seed is not None:
            if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**32:
                raise ConfigError("", "seed", f"{self.seed!r} is out of range; allowed: a whole number 0..4294967295 "
                                              "or null (the scenario's seed)")


#: motion-capture pose sources (the others: PX4's own estimate)
MOCAP_SOURCES = ("natnet", "qtm", "vicon")


@dataclass(frozen=True)
class PoseSettings:
    """Where the vehicle's pose comes from (YAML ``pose``; ``--pose SOURCE[:ADDRESS]``).

    ``source`` px4 flies on PX4's estimate (ODOMETRY).  A motion-capture source (natnet,
    qtm, vicon: :mod:`nrd.pose.mocap`) is read through its client library, relayed to PX4
    as vision (``relay``) and, with ``control: mocap``, flown on directly (lowest latency);
    ``control: px4`` flies on PX4's estimate after it fused the relayed vision.
    """

    source: str = one_of(DEFAULT_POSE_SOURCE, pose_source_names(),
                         doc="pose source, a name of nrd.pose.POSE_SOURCES (px4: PX4's ODOMETRY; natnet: OptiTrack "
                             "Motive; qtm: Qualisys; vicon: Vicon DataStream)")
    address: Optional[str] = field(default=None, metadata={
        "doc": "the mocap server, HOST[:PORT] (natnet 1510, qtm 22223, vicon 801); none with nrd fly and no "
               "--connect: the embedded sitl_mock's stream"})
    body: str = field(default="nrd_quad", metadata={"doc": "rigid-body (subject) name; natnet also takes its id"})
    frame: Optional[str] = one_of(None, (None, "y-up", "z-up"),
                                  doc="the mocap's world frame; none: the protocol's default (natnet y-up, qtm and "
                                      "vicon z-up)")
    control: str = one_of("mocap", ("mocap", "px4"), doc="which pose the controller flies on: the mocap's (lowest "
                                                         "latency) or PX4's fused estimate")
    velocity: str = one_of("px4", ("filter", "px4"),
                           doc="mocap velocity: PX4's EKF velocity (it fuses the relayed vision with its IMU: "
                               "nr-plus 0.011 m vs 0.024 m with the filter, docs/mocap.md) or a least-squares line "
                               "over velocity_window_s")
    velocity_window_s: float = bounded(0.05, 0.005, 1.0, unit="s", doc="velocity filter window (lag ~ half of it)")
    relay: bool = field(default=True, metadata={"doc": "send the mocap pose to PX4 as vision (EKF2)"})
    relay_message: str = one_of("odometry", ("odometry", "vision_position_estimate"), doc="MAVLink message relayed")
    relay_rate_hz: float = bounded(50.0, 1.0, 500.0, unit="Hz", doc="most vision messages per second to PX4")
    relay_pos_std_m: float = bounded(0.01, 0.0001, 10.0, unit="m", doc="position standard deviation relayed")
    relay_att_std_rad: float = bounded(0.02, 0.0001, 3.0, unit="rad", doc="attitude standard deviation relayed")
    min_rate_hz: float = bounded(50.0, 1.0, 2000.0, unit="Hz", doc="mocap frame-rate band, low end (preflight refuses "
                                                                   "below, warns in flight)")
    max_rate_hz: float = bounded(1000.0, 1.0, 10000.0, unit="Hz", doc="mocap frame-rate band, high end")
    max_divergence_m: float = bounded(0.3, 0.01, 100.0, unit="m", doc="mocap vs PX4 estimate, before it lands")
    divergence_time_s: float = bounded(0.5, 0.0, 60.0, unit="s", doc="how long the divergence may last")
    self_test: bool = field(default=True, metadata={"doc": "frame self-test (mocap vs PX4 attitude) before arming"})
    tilt_tol_deg: float = bounded(10.0, 0.5, 90.0, unit="deg", doc="self-test: roll/pitch agreement")
    yaw_tol_deg: float = bounded(15.0, 0.5, 180.0, unit="deg", doc="self-test: heading agreement (when PX4 keeps "
                                                                   "its own heading)")
    processing_latency_s: float = bounded(0.0, 0.0, 1.0, unit="s",
                                          doc="capture-to-transmit latency of a source without a latency report "
                                              "(QTM, Vicon: read it off QTM's status bar / Vicon Tracker)")
    connect_timeout_s: float = bounded(3.0, 0.1, 60.0, unit="s", doc="wait for the mocap server to answer")
    first_frame_timeout_s: float = bounded(3.0, 0.1, 60.0, unit="s", doc="wait for the body's first frame")
    local_address: str = field(default="127.0.0.1", metadata={"doc": "natnet: our interface's address"})
    multicast: bool = field(default=False, metadata={"doc": "natnet: multicast (Motive's default) instead of "
                                                            "unicast"})

    def __post_init__(self) -> None:
        if not isinstance(self.source, str) or self.source not in pose_source_names():
            raise ConfigError("", "source", f"{self.source!r} is not allowed; choose one of "
                                            f"{', '.join(pose_source_names())}")
        check_ranges(self)
        if self.source not in MOCAP_SOURCES and self.address is not None:
            raise ConfigError("", "address", "is for a motion-capture source (natnet, qtm, vicon); pose.source is "
                                             f"{self.source!r}")
        if self.min_rate_hz > self.max_rate_hz:
            raise ConfigError("", "min_rate_hz", f"{self.min_rate_hz:g} Hz is above max_rate_hz {self.max_rate_hz:g} "
                                                 "Hz; allowed: <= max_rate_hz")
        if self.address is not None:
            from nrd.pose.natnet_source import parse_address
            from nrd.pose.mocap import PoseSourceError

            try:
                parse_address(self.address, 1, "pose")
            except PoseSourceError as exc:
                raise ConfigError("", "address", str(exc)) from None
        if not isinstance(self.body, str) or not self.body.strip():
            raise ConfigError("", "body", f"{self.body!r}: give the rigid body's name as the mocap software shows it")

    @property
    def mocap(self) -> bool:
        """Whether the source is a motion-capture system."""
        return self.source in MOCAP_SOURCES

    @property
    def controller_source(self) -> str:
        """The authoritative pose source: the one the controller and the guard fly on."""
        return self.source if self.mocap and self.control == "mocap" else "px4"


@dataclass(frozen=True)
class AppConfig:
    """The daemon's configuration.  ``vehicle`` is required in YAML: a config must say what flies."""

    vehicle: VehicleConfig
    controller: NRConfig = field(default_factory=NRConfig)
    nr_plus: NRPlusConfig = field(default_factory=NRPlusConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    guard: GuardConfig = field(default_factory=GuardConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    link: LinkSettings = field(default_factory=LinkSettings)
    sim: SimSettings = field(default_factory=SimSettings)
    pose: PoseSettings = field(default_factory=PoseSettings)
    service: ServiceSettings = field(default_factory=ServiceSettings)
    identify: IdentifySettings = field(default_factory=IdentifySettings)
    log: LogSettings = field(default_factory=LogSettings)

    def __post_init__(self) -> None:
        for name, cls in (("vehicle", VehicleConfig), ("controller", NRConfig), ("nr_plus", NRPlusConfig),
                          ("loop", LoopConfig),
                          ("guard", GuardConfig), ("mission", MissionConfig), ("link", LinkSettings),
                          ("sim", SimSettings), ("pose", PoseSettings), ("service", ServiceSettings),
                          ("identify", IdentifySettings), ("log", LogSettings)):
            if not isinstance(getattr(self, name), cls):
                raise ConfigError("", name, f"expected {cls.__name__}, got {type(getattr(self, name)).__name__}")
        ctl, veh, guard, mission = self.controller, self.vehicle, self.guard, self.mission
        try:
            self.nr_plus.apply(ctl)
        except ValueError as exc:
            raise ConfigError("", "nr_plus", f"{exc} (nr_plus applied to controller)") from None
        model = veh.build_thrust_model()
        tm = f"vehicle.thrust_model {model.name!r}"
        if ctl.thrust_max_n > model.max_force_n:
            raise ConfigError("", "controller.thrust_max_n",
                              f"{ctl.thrust_max_n:g} N exceeds the maximum force of {tm}, {model.max_force_n:.4g} N "
                              f"at throttle 1; allowed: <= {model.max_force_n:.4g} N")
        if ctl.thrust_min_n < model.min_force_n:
            raise ConfigError("", "controller.thrust_min_n",
                              f"{ctl.thrust_min_n:g} N is below the minimum force of {tm}, {model.min_force_n:.4g} N "
                              f"at its lowest throttle; allowed: >= {model.min_force_n:.4g} N")
        start = tuple(float(v) for v in mission.start_ned_m)
        takeoff = (start[0], start[1], start[2] - mission.takeoff_height_m)
        for label, point in (("the start point mission.start_ned_m", start),
                             (f"the take-off point ({mission.takeoff_height_m:g} m above the start)", takeoff)):
            for i, axis in enumerate("xyz"):
                lo, hi = guard.geofence_min_ned_m[i], guard.geofence_max_ned_m[i]
                if not lo <= point[i] <= hi:
                    below = point[i] < lo
                    key = f"guard.geofence_{'min' if below else 'max'}_ned_m[{i}]"
                    where = ", ".join(f"{v:g}" for v in point)
                    raise ConfigError("", key, f"the geofence [{lo:g}, {hi:g}] m on {axis} does not contain {label} "
                                               f"at ({where}) m NED; allowed: {'<=' if below else '>='} {point[i]:g} m")
        period = self.loop.period_s
        if ctl.dt_max_s < period:
            raise ConfigError("", "controller.dt_max_s",
                              f"{ctl.dt_max_s:g} s is shorter than the loop period 1/loop.rate_hz = {period:g} s; "
                              f"allowed: >= {period:g} s")
        pose_hz = self.link.pose_rate_hz()
        if pose_hz < guard.min_pose_rate_hz:
            raise ConfigError("", "guard.min_pose_rate_hz",
                              f"{guard.min_pose_rate_hz:g} Hz is above the requested pose stream rate "
                              f"(link.stream_rates_hz: {pose_hz:g} Hz); the guard would always trip")
        worst_rate = max(ctl.rate_limit_radps)
        if guard.max_command_rate_radps < worst_rate:
            raise ConfigError("", "guard.max_command_rate_radps",
                              f"{guard.max_command_rate_radps:g} rad/s is below the controller's rate limit "
                              f"{worst_rate:g} rad/s (controller.rate_limit_radps); allowed: >= {worst_rate:g} rad/s")
        try:
            throttle_lo = model.throttle_from_force(ctl.thrust_min_n).throttle
        except ValueError:  # pragma: no cover - finite by construction
            throttle_lo = 0.0
        if guard.min_command_throttle > throttle_lo:
            raise ConfigError("", "guard.min_command_throttle",
                              f"{guard.min_command_throttle:g} is above the throttle of controller.thrust_min_n "
                              f"({ctl.thrust_min_n:g} N -> {throttle_lo:.4g}); allowed: <= {throttle_lo:.4g}")

    # --- helpers for the runner --------------------------------------------------------------

    def thrust_model(self) -> ThrustModel:
        return self.vehicle.build_thrust_model()

    def make_guard(self) -> Guard:
        """The guard, bounding controller inputs [thrust_n, p, q, r] by the controller's limits."""
        return Guard(self.guard, thrust_range_n=(self.controller.thrust_min_n, self.controller.thrust_max_n),
                     rate_limits_radps=self.controller.rate_limit_radps, loop_rate_hz=self.loop.rate_hz)

    def vehicle_limits(self):
        """:class:`nrd.trajectories.VehicleLimits` for the mission's feasibility check: the vehicle's
        physical limits (thrust from its thrust model); the controller's limits are checked apart."""
        from nrd.trajectories import VehicleLimits

        v = self.vehicle
        thrust = self.thrust_model()
        return VehicleLimits(mass_kg=v.mass_kg, max_speed_mps=v.max_speed_mps, max_acc_mps2=v.max_acc_mps2,
                             max_tilt_deg=v.max_tilt_deg, thrust_min_n=thrust.min_force_n,
                             thrust_max_n=thrust.max_force_n, max_rate_radps=v.max_rate_radps)

    def warnings(self) -> list[str]:
        """Allowed but notable settings, for the user to see."""
        out = []
        m_c, m_v = self.controller.mass_kg, self.vehicle.mass_kg
        if abs(m_c - m_v) > 0.01 * m_v:
            out.append(f"controller.mass_kg {m_c:g} kg differs from vehicle.mass_kg {m_v:g} kg "
                       f"({100.0 * (m_c - m_v) / m_v:+.1f} %): the NR predictor's model is off (expect a hover offset)")
        return out  # a trajectory beyond the controller's own limits is reported per mission (nrd.flight.preflight)


def list_app_configs() -> list[str]:
    """Names of the shipped daemon configs (``configs/NAME.yaml`` with a top-level ``vehicle`` section)."""
    return [n for n in _shipped(CONFIGS_DIR)
            if "\nvehicle:" in "\n" + (CONFIGS_DIR / f"{n}.yaml").read_text(encoding="utf-8")]


def load_app_config(path: str | Path | None = None) -> AppConfig:
    """The configuration in ``path``; None -> ``configs/sim.yaml``.  A bare name of a shipped
    config (``sih``, ``x500v2``) resolves to ``configs/NAME.yaml``.  Errors are ConfigError
    naming the file, the dotted key and what is allowed."""
    if path is None:
        p = DEFAULT_CONFIG
    else:
        p = Path(path)
        text = str(path)
        if not p.exists() and not _looks_like_path(text) and (CONFIGS_DIR / f"{text}.yaml").is_file():
            p = CONFIGS_DIR / f"{text}.yaml"
    return load_yaml(p, AppConfig)
