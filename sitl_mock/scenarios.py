"""Scripted scenarios: conditions and timed faults for sitl_mock, from YAML.

A scenario file (``configs/scenarios/NAME.yaml``) sets the conditions of a run
and a list of timed events, and says what a correct companion does about them
(``expects``, prose; ``outcome``, a token the end-to-end tests check).  Scenarios
compose: ``load_scenarios("noise,wind_gusts")`` merges them left to right
(later sections override earlier keys; events are concatenated).

Sections: ``vehicle`` (mass/thrust mismatch), ``estimator`` (:class:`sitl_mock.estimator.EstimatorConfig`: noise, bias, delay),
``wind`` (:class:`sitl_mock.wind.WindModel`), ``link`` (``uplink`` companion->autopilot and ``downlink``
autopilot->companion, each an :class:`nrd.link.impairment.ImpairmentConfig`),
``rc``, ``battery``, ``commander`` (recorded timings), ``px4`` (PX4 parameters, lower-case names as
:class:`sitl_mock.px4.params.Px4Params`), ``mocap`` (the motion-capture stream, below), ``events``.

Event kinds (``{t_s: 12.0, kind: ..., ...}``): ``pose_dropout`` (duration_s: the
estimator stops publishing position/odometry), ``rc_offboard_switch``
(switch_on: false -> PX4 leaves OFFBOARD for POSCTL), ``battery_soc`` (soc),
``motor_efficiency`` (motor, factor), ``reject_arm`` / ``reject_mode`` (result:
MAV_RESULT name, for the next commands), ``heartbeat_stop`` (duration_s: the
autopilot stops sending HEARTBEAT), ``link_outage`` (duration_s, direction
uplink|downlink|both), ``wind`` (mean_ned_mps), ``mass_scale`` (scale), ``push`` (a force impulse on the
TRUE body: ``impulse_ns`` N s, or ``dv_mps``, the equivalent velocity change J / m of the true mass; ``duration_s``
0 = instantaneous, else a constant force J / duration over that window), ``pose_jump`` (``offset_ned_m``: from
``t_s`` on, the reported position is shifted by the offset, like an estimator reset; the truth is untouched),
``clock_stall`` (duration_s > 0: PX4 and its simulator stand still, as a SIGSTOP or a host stall does to lockstep
SIH: nothing runs or is sent, bytes wait, and every stamp afterwards is behind by the time stood still;
:mod:`sitl_mock.sim`).

Telemetry faults (``nrd bench faults``; only what goes out on the link changes, PX4's own estimate and control do
not): ``pose_nan`` (duration_s: every ODOMETRY sent has x, y, z NaN), ``pose_future_stamp`` (duration_s: every
ODOMETRY sent has ``time_usec`` :data:`FUTURE_STAMP_US`; 0 = the next ODOMETRY only), ``spoof_heartbeat`` (once: one
extra HEARTBEAT from PX4's own system/component ids claiming armed AUTO.LOITER), ``foreign_autopilot`` (duration_s:
another PX4 autopilot, system ``system_id`` (default 42) component 1, sends a HEARTBEAT (armed AUTO.LOITER) and an
ODOMETRY beside each of PX4's own; its pose is PX4's reported pose shifted by ``offset_ned_m``).

Motion capture (``mocap``: :class:`sitl_mock.mocap.model.MocapConfig`, streamed only when the endpoint serves a mocap
protocol; the events are applied by :class:`sitl_mock.mocap.model.MocapModel`, at the capture time):
``mocap_dropout`` (duration_s: no frames at all), ``mocap_tracking_loss`` (duration_s: frames sent with the body
untracked), ``mocap_latency_spike`` (duration_s, ``latency_s``: added capture-to-send latency).

Robustness keys (``nrd bench robustness``): ``vehicle.motor_tau_scale`` (the motor time constants scaled),
``vehicle.drag_scale`` (linear and quadratic drag scaled), ``vehicle.actuator_dead_s`` / ``vehicle.actuator_lag_s``
([thrust, roll, pitch, yaw]: an added dead time / first-order lag between PX4's rate-loop setpoint -- OFFBOARD's or
its own attitude loop's -- and its rate controller, so every controller meets it).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional

import yaml

from nrd.core.config import ConfigError, bounded, from_mapping, one_of
from nrd.link.impairment import ImpairmentConfig
from sitl_mock.battery import BatteryParams
from sitl_mock.commander import CommanderParams
from sitl_mock.px4.params import Px4Params
from sitl_mock.estimator import EstimatorConfig
from sitl_mock.mocap.model import MOCAP_EVENT_KINDS, MocapConfig
from sitl_mock.wind import WindModel

__all__ = [
    "VehicleMismatch",
    "LinkConfig",
    "RcConfig",
    "Event",
    "Scenario",
    "SCENARIO_DIR",
    "list_scenarios",
    "load_scenarios",
]

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "configs" / "scenarios"
EVENT_KINDS = ("pose_dropout", "rc_offboard_switch", "battery_soc", "motor_efficiency", "reject_arm", "reject_mode",
               "heartbeat_stop", "link_outage", "wind", "mass_scale", "push", "pose_jump", "pilot_takeoff",
               "autopilot_reboot", "force_disarm", "pose_nan", "pose_future_stamp", "spoof_heartbeat",
               "foreign_autopilot", "clock_stall") + MOCAP_EVENT_KINDS
#: ``pose_future_stamp``: ODOMETRY.time_usec this far ahead (2^62 us, ~146 000 years after boot)
FUTURE_STAMP_US = 2**62
#: longest push (s): a push is a short impulse, not a steady force (that is ``wind``)
PUSH_MAX_DURATION_S = 2.0
#: longest clock_stall (s): beyond it PX4's own offboard-loss failsafe and nrd's guards have long acted
CLOCK_STALL_MAX_S = 60.0


@dataclass(frozen=True)
class VehicleMismatch:
    """The real vehicle differs from its nominal model (the companion's model stays nominal)."""

    mass_scale: float = bounded(1.0, 0.3, 3.0)
    thrust_scale: float = bounded(1.0, 0.3, 3.0, doc="rotor thrust multiplier (thrust-curve error)")
    motor_tau_scale: float = bounded(1.0, 0.1, 10.0, doc="motor time constants (up and down) multiplier")
    drag_scale: float = bounded(1.0, 0.0, 10.0, doc="linear and quadratic drag multiplier")
    actuator_dead_s: tuple[float, float, float, float] = bounded(
        (0.0, 0.0, 0.0, 0.0), 0.0, 0.5, unit="s",
        doc="added dead time [thrust, roll, pitch, yaw] before PX4's rate controller")
    actuator_lag_s: tuple[float, float, float, float] = bounded(
        (0.0, 0.0, 0.0, 0.0), 0.0, 0.5, unit="s",
        doc="added first-order lag time constant [thrust, roll, pitch, yaw] before PX4's rate controller")


@dataclass(frozen=True)
class LinkConfig:
    uplink: ImpairmentConfig = field(default_factory=ImpairmentConfig)
    downlink: ImpairmentConfig = field(default_factory=ImpairmentConfig)


@dataclass(frozen=True)
class RcConfig:
    present: bool = False
    offboard_switch_on: bool = True


@dataclass(frozen=True)
class Event:
    t_s: float = bounded(dataclasses.MISSING, 0.0, 1e6, unit="s")
    kind: str = one_of("pose_dropout", EVENT_KINDS)
    duration_s: float = bounded(0.0, 0.0, 1e6, unit="s")
    switch_on: bool = True
    soc: float = bounded(0.0, 0.0, 1.0)
    motor: int = bounded(0, 0, 7)
    factor: float = bounded(1.0, 0.0, 2.0)
    result: str = one_of("TEMPORARILY_REJECTED", ("TEMPORARILY_REJECTED", "DENIED", "FAILED", "UNSUPPORTED"))
    direction: str = one_of("both", ("uplink", "downlink", "both"))
    mean_ned_mps: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), -30.0, 30.0, unit="m/s")
    scale: float = bounded(1.0, 0.3, 3.0)
    impulse_ns: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), -20.0, 20.0, unit="N s",
                                                     doc="push: impulse on the true body, NED")
    dv_mps: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), -5.0, 5.0, unit="m/s",
                                                 doc="push: the same as a velocity change J / m (true mass), NED")
    offset_ned_m: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), -5.0, 5.0, unit="m",
                                                       doc="pose_jump: step added to the reported position, NED")
    system_id: int = bounded(42, 1, 255, doc="foreign_autopilot: the other autopilot's MAVLink system id")
    latency_s: float = bounded(0.0, 0.0, 1.0, unit="s", doc="mocap_latency_spike: capture-to-send latency added")

    def __post_init__(self):
        if self.kind == "push":
            has_j, has_dv = any(v != 0.0 for v in self.impulse_ns), any(v != 0.0 for v in self.dv_mps)
            if has_j == has_dv:
                raise ConfigError("", "impulse_ns", "a push needs exactly one of impulse_ns (N s) and dv_mps (m/s), "
                                                    "non-zero, within -20..20 N s / -5..5 m/s per axis")
            if self.duration_s > PUSH_MAX_DURATION_S:
                raise ConfigError("", "duration_s", f"{self.duration_s:g} s: a push lasts 0..{PUSH_MAX_DURATION_S:g} s "
                                                    "(0 = instantaneous; a steady force is wind)")
        elif self.kind == "pose_jump" and not any(v != 0.0 for v in self.offset_ned_m):
            raise ConfigError("", "offset_ned_m", "a pose_jump needs a non-zero offset_ned_m, within -5..5 m per axis")
        elif self.kind == "clock_stall" and not 0.0 < self.duration_s <= CLOCK_STALL_MAX_S:
            raise ConfigError("", "duration_s", f"a clock_stall needs a duration_s in (0, {CLOCK_STALL_MAX_S:g}] s "
                                                "(how long PX4 stands still)")
        elif self.kind in MOCAP_EVENT_KINDS:
            if self.duration_s <= 0.0:
                raise ConfigError("", "duration_s", f"a {self.kind} needs a duration_s > 0 s")
            if self.kind == "mocap_latency_spike" and self.latency_s <= 0.0:
                raise ConfigError("", "latency_s", "a mocap_latency_spike needs a latency_s > 0 s (at most 1 s)")


@dataclass(frozen=True)
class Scenario:
    name: str = "default"
    description: str = ""
    expects: str = "nothing unusual: a correct companion flies its mission"
    outcome: str = "mission_complete"
    seed: int = bounded(0, 0, 2**31 - 1)
    vehicle: VehicleMismatch = field(default_factory=VehicleMismatch)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    wind: WindModel = field(default_factory=WindModel)
    link: LinkConfig = field(default_factory=LinkConfig)
    rc: RcConfig = field(default_factory=RcConfig)
    battery: BatteryParams = field(default_factory=BatteryParams)
    commander: CommanderParams = field(default_factory=CommanderParams)
    px4: Px4Params = field(default_factory=Px4Params)
    mocap: MocapConfig = field(default_factory=MocapConfig)
    events: tuple[Event, ...] = ()
    #: autopilot seconds per companion second: PX4 SITL's SIH runs in lockstep with its own scheduler and its time
    #: advances at 0.987-0.992x wall time (the PX4 recording: 0.990-0.992; nrd's flights on this machine: 0.987),
    #: so its stamps, its physics and its TIMESYNC drift against the companion's clock; 1.0 = a flight controller
    clock_rate: float = bounded(1.0, 0.5, 1.5)

    def __post_init__(self):
        times = [e.t_s for e in self.events]
        if times != sorted(times):
            object.__setattr__(self, "events", tuple(sorted(self.events, key=lambda e: e.t_s)))


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def _read(name_or_path: str) -> tuple[str, Mapping[str, Any]]:
    p = Path(name_or_path)
    if p.suffix not in (".yaml", ".yml"):
        p = SCENARIO_DIR / f"{name_or_path}.yaml"
    if not p.is_file():
        raise ConfigError(str(p), "", f"scenario not found; shipped scenarios: {', '.join(list_scenarios())} "
                                      "(or pass the path of a YAML file)")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(str(p), "", f"not valid YAML: {exc}") from None
    if not isinstance(data, Mapping):
        raise ConfigError(str(p), "", "a scenario file must be a mapping of sections")
    return str(p), data


def _merge(base: dict, extra: Mapping) -> dict:
    out = dict(base)
    for k, v in extra.items():
        if k == "events":
            out["events"] = list(out.get("events", [])) + list(v or [])
        elif isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(dict(out[k]), v)
        else:
            out[k] = v
    return out


def load_scenarios(spec: Optional[str]) -> Scenario:
    """Scenario from a comma-separated list of names or paths (None/'' = the default)."""
    if not spec:
        return Scenario()
    merged: dict = {}
    sources = []
    for part in [s.strip() for s in spec.split(",") if s.strip()]:
        src, data = _read(part)
        sources.append(src)
        merged = _merge(merged, data)
    if len(sources) > 1:
        merged["name"] = "+".join(Path(s).stem for s in sources)
    return from_mapping(Scenario, merged, source=",".join(sources))
