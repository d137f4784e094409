"""Vehicle-state cache: the autopilot's telemetry, each field with its receive time.

Pure: ``update(msg, t_recv)`` takes a decoded pymavlink message and the time it
arrived (seconds of the injected clock); ``age``/``rate_hz`` compare against
``clock.now()`` (or an explicit ``t``).  No I/O; the clock is read only by ``age``
and ``rate_hz`` calls that pass no ``t``.

Rules (PX4_MAVLINK.md, MAVLink common.xml, the PX4 SITL recording):

* **Target.**  ``target_system/target_component`` come from the first HEARTBEAT
  of a PX4 autopilot (``autopilot == MAV_AUTOPILOT_PX4 (12)``, ``type`` not GCS (6)
  or ONBOARD_CONTROLLER (18)); with a pin (``link.target_system`` and optionally
  ``target_component``, the constructor's ``target_system``/``target_component``)
  only that system (and component) can become the target, whatever autopilot it
  reports, so a foreign "autopilot" on the link (another vehicle, a spoofer) is
  counted in ``foreign_heartbeats`` and never targeted.  After that only the target's own frames update the
  state (a GCS, another companion or a second vehicle on the link are ignored and
  counted); before it, nothing but HEARTBEAT and STATUSTEXT is used.
* **Pose** (the seam: :mod:`nrd.pose.source`).  Poses come from pose sources and
  enter through ONE method, :meth:`VehicleState.accept_pose`, which applies the
  accept rules of :func:`nrd.pose.source.check_pose` to every source alike (NaN/inf,
  shape, quaternion norm within 10 % of 1, plausible magnitudes; a sample not newer
  than the last of its ``(provider, source)`` stream dropped unless its
  ``reset_counter`` changed or that one is 1 s old; quaternion normalised, w >= 0);
  a rejected pose is counted, never cached.  ``pose`` (and its ``age``/``rate_hz``,
  ``counters['poses']``) comes only from the authoritative source (``pose_source``,
  the config's ``pose.source``); a valid pose of another attached source is kept in
  ``poses_by_source[name]`` (as is the authoritative one) and counted in
  ``counters['other_source_poses']``, never mixed in.  PX4's pose is built in: the
  :class:`nrd.pose.px4_odometry.Px4PoseSource` (ODOMETRY, else
  LOCAL_POSITION_NED + ATTITUDE_QUATERNION; its frame, quality and fallback rules
  are in that module) is attached at construction and the autopilot's ODOMETRY,
  LOCAL_POSITION_NED and ATTITUDE_QUATERNION are routed to it.  Another source is
  attached with :meth:`VehicleState.add_source`; :meth:`VehicleState.pose_time_s`
  maps a pose's stamp to the daemon clock through the source that made it.
* **HEARTBEAT** (PX4): ``custom_mode = main << 16 | sub << 24`` (:mod:`nrd.link.px4_modes`),
  ``armed = base_mode & 128``, ``system_status`` (3 STANDBY, 4 ACTIVE, 5 CRITICAL).
* **EXTENDED_SYS_STATE** ``landed_state`` (1 on ground, 2 in air, 3 takeoff, 4 landing).
* **Evidence over time** (:mod:`nrd.telemetry.evidence`): every HEARTBEAT of the target feeds ``armed_evidence``
  (the armed bit), every EXTENDED_SYS_STATE ``landed_evidence``
  (ON_GROUND or not); the decisions that end or confirm a flight read these (held over time), never the latest
  message alone.  A report merged into a burst is counted (``counters['heartbeat_bursts']``,
  ``counters['landed_bursts']``).  ``boot`` is told of each HEARTBEAT too (a restart needs the boot's state).
* **Battery**: SYS_STATUS (voltage_battery mV, UINT16_MAX unknown; current_battery
  cA, -1 unknown; battery_remaining %, -1 unknown) and BATTERY_STATUS id 0 (sum of
  the valid cell voltages, ``voltages_ext`` 0 = unused; a single total in cell 0 is
  the same sum); a field unknown in the latest message keeps its last known value.
* **RC_CHANNELS**: the first ``chancount`` raw channel values in us
  (UINT16_MAX = unused).
* **STATUSTEXT**: chunks of one text share ``id`` and count up in ``chunk_seq``; a
  chunk shorter than 50 bytes (a NUL in the field) is the last one; the text is
  emitted once chunks 0..last are all in (in any order; duplicates dropped).  PX4
  numbers its texts from id 0 after boot (recording), so id 0 is joined like any other.
  A text left open (lost chunk, or an exact multiple of 50 bytes) is emitted when a
  new text reuses its id, when another id arrives from the same sender, or
  ``statustext_timeout_s`` after its last chunk.
  ``text`` has PX4's trailing TAB(s) stripped for display; ``raw`` keeps them.
  Completed texts wait for :meth:`VehicleState.drain_statustexts` in a queue of at
  most ``max_undrained_statustexts``; beyond that the oldest is dropped and counted
  (``counters['statustexts_dropped']``).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Optional

from nrd.core.clock import SupportsNow
from nrd.core.frames import euler_from_quat
from nrd.link.mavlink_ids import (MAV_AUTOPILOT_INVALID, MAV_AUTOPILOT_PX4, MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_NED,
                                  MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER)
from nrd.link.px4_modes import BASE_MODE_ARMED, decode_custom_mode, mode_name
from nrd.pose import DEFAULT_POSE_SOURCE
from nrd.pose.px4_odometry import SOURCE_FALLBACK, SOURCE_ODOMETRY, Px4PoseSource
from nrd.pose.source import ACCEPTED, MessagePoseSource, Pose, PoseSource, StreamMark, check_pose, next_mark
from nrd.telemetry.autopilot_clock import AutopilotClock
from nrd.telemetry.boot import BootClock, boot_stamp_s
from nrd.telemetry.evidence import HeldValue
from nrd.telemetry.foreign import ForeignTraffic

__all__ = [
    "Battery",
    "Heartbeat",
    "LandedState",
    "Pose",
    "RcChannels",
    "StatusText",
    "VehicleState",
    "AGE_NAMES",
    "MAV_AUTOPILOT_INVALID",
    "MAV_AUTOPILOT_PX4",
    "MAV_TYPE_GCS",
    "MAV_TYPE_ONBOARD_CONTROLLER",
    "MAV_FRAME_LOCAL_NED",
    "MAV_FRAME_BODY_FRD",
    "LANDED_STATE_NAMES",
    "SOURCE_ODOMETRY",
    "SOURCE_FALLBACK",
]

# MAV_AUTOPILOT_*, MAV_TYPE_*, MAV_FRAME_* come from nrd.link.mavlink_ids (re-exported here);
# Pose from nrd.pose.source, SOURCE_ODOMETRY / SOURCE_FALLBACK from nrd.pose.px4_odometry.
UINT16_MAX = 65535
STATUSTEXT_LEN = 50

#: MAV_LANDED_STATE
LANDED_STATE_NAMES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}

#: names accepted by :meth:`VehicleState.age` and :meth:`VehicleState.rate_hz`
AGE_NAMES = ("pose", "attitude", "heartbeat", "landed", "battery", "rc", "statustext")

#: messages the cache handles itself (a pose source cannot claim them)
_OWN_MESSAGES = ("HEARTBEAT", "STATUSTEXT", "EXTENDED_SYS_STATE", "SYS_STATUS", "BATTERY_STATUS", "RC_CHANNELS",
                 "PARAM_VALUE")
#: MAV_PARAM_TYPE_INT32: PX4 sends integer parameters bytewise in PARAM_VALUE's float (PX4 parameter protocol)
_PARAM_TYPE_INT32 = 6


# --------------------------------------------------------------------------- records


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """The autopilot's HEARTBEAT, decoded (PX4 custom_mode, armed flag)."""

    t_recv: float
    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    main_mode: int
    sub_mode: int
    mode_name: str  #: 'OFFBOARD', 'AUTO.LOITER', ... (PX4 only; other autopilots: 'CUSTOM(n)')
    armed: bool  #: base_mode & MAV_MODE_FLAG_SAFETY_ARMED (128)

    @property
    def t(self) -> float:
        return self.t_recv


@dataclass(frozen=True, slots=True)
class LandedState:
    """EXTENDED_SYS_STATE: MAV_LANDED_STATE and MAV_VTOL_STATE."""

    t_recv: float
    state: int
    vtol_state: int = 0

    @property
    def t(self) -> float:
        return self.t_recv

    @property
    def name(self) -> str:
        return LANDED_STATE_NAMES.get(self.state, f"LANDED_STATE({self.state})")

    @property
    def on_ground(self) -> bool:
        return self.state == 1

    @property
    def in_air(self) -> bool:
        return self.state in (2, 3, 4)


@dataclass(frozen=True, slots=True)
class Battery:
    """Battery: None where the autopilot never reported a value."""

    t_recv: float
    voltage_v: Optional[float]
    current_a: Optional[float]
    remaining_pct: Optional[int]
    source: str  #: 'SYS_STATUS' or 'BATTERY_STATUS'

    @property
    def t(self) -> float:
        return self.t_recv


class RcChannels(NamedTuple):
    """RC_CHANNELS: ``(channels_us, t_recv)``; ``channels_us`` holds the first ``chancount`` values."""

    channels_us: tuple[int, ...]
    t_recv: float

    @property
    def t(self) -> float:
        return self.t_recv

    def channel(self, number: int) -> Optional[int]:
        """Raw value of 1-based channel ``number`` in us, None if absent or UINT16_MAX (unused)."""
        i = int(number) - 1
        if i < 0 or i >= len(self.channels_us):
            return None
        v = self.channels_us[i]
        return None if v == UINT16_MAX else v


@dataclass(frozen=True, slots=True)
class StatusText:
    """A whole STATUSTEXT (chunks joined)."""

    t_recv: float  #: receive time of its last chunk
    severity: int  #: MAV_SEVERITY (0 emergency .. 7 debug)
    text: str  #: for display: trailing TABs stripped
    raw: str  #: exactly as joined
    id: int
    source: tuple[int, int]  #: (sysid, compid)
    complete: bool = True  #: chunks 0..n all received (False: a gap, or the NUL-terminated chunk was not the last)

    @property
    def t(self) -> float:
        return self.t_recv


@dataclass
class _TextAssembly:
    severity: int
    chunks: dict = field(default_factory=dict)  # chunk_seq -> text
    t_last: float = 0.0
    last_seq: Optional[int] = None  # chunk_seq of the NUL-terminated chunk, once seen


# --------------------------------------------------------------------------- the cache


class VehicleState:
    """Cache of the autopilot's state; see the module docstring for the rules.

    ``pose_source`` names the authoritative pose source (:data:`nrd.pose.POSE_SOURCES`);
    ``odometry_preferred_s`` and ``fallback_max_skew_s`` configure the built-in PX4 source.
    """

    def __init__(
        self,
        clock: SupportsNow,
        *,
        pose_source: str = DEFAULT_POSE_SOURCE,
        odometry_preferred_s: float = 0.5,
        fallback_max_skew_s: float = 0.1,
        statustext_timeout_s: float = 1.0,
        target_system: Optional[int] = None,
        target_component: Optional[int] = None,
        max_statustexts: int = 200,
        max_undrained_statustexts: int = 1000,
        rate_window_s: float = 1.0,
    ) -> None:
        if not isinstance(pose_source, str) or not pose_source:
            raise ValueError(f"pose_source must name a pose source, got {pose_source!r}")
        if int(max_undrained_statustexts) < 1:
            raise ValueError(f"max_undrained_statustexts must be >= 1, got {max_undrained_statustexts}")
        self.clock = clock
        self.pose_source = pose_source  #: name of the authoritative pose source
        self.statustext_timeout_s = float(statustext_timeout_s)
        self.rate_window_s = float(rate_window_s)
        for name, v in (("target_system", target_system), ("target_component", target_component)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or not 0 < v < 256):
                raise ValueError(f"{name} must be a MAVLink id 1..255 or None, got {v!r}")
        #: the pin (link.target_system / target_component): None = the first PX4 autopilot heartbeat
        self.pinned_target = (target_system, target_component)
        self.target_system: Optional[int] = None
        self.target_component: Optional[int] = None
        self.pose: Optional[Pose] = None  #: the latest pose of the authoritative source
        #: the latest accepted pose of every attached source (the authoritative one too), by source name
        self.poses_by_source: dict[str, Pose] = {}
        #: per source: accepted poses and each rejection reason (nrd.pose.source.REJECT_REASONS), counted
        self.counters_by_source: dict[str, dict[str, int]] = {}
        self.sources: dict[str, PoseSource] = {}  #: attached pose sources, by name
        self.heartbeat: Optional[Heartbeat] = None
        self.landed_state: Optional[LandedState] = None
        #: the armed bit and ON_GROUND or not, each held over time (nrd.telemetry.evidence)
        self.armed_evidence = HeldValue(period_s=1.0)  # PX4's HEARTBEAT: 1 Hz
        self.landed_evidence = HeldValue(period_s=0.2)  # EXTENDED_SYS_STATE: 5 Hz (reference recording, section 1)
        self.battery: Optional[Battery] = None
        self.rc_channels: Optional[RcChannels] = None
        #: every recent RC_CHANNELS as (its time_boot_ms, the RcChannels), and how many were received: a reader
        #: polling slower than the stream takes the last (rc_received - seen) (nrd.service.rc_start checks them)
        self.rc_recent: deque = deque(maxlen=64)
        self.rc_received = 0
        #: PX4 parameters read so far (PARAM_VALUE): name -> int (INT32, decoded bytewise) or float
        self.params: dict[str, float | int] = {}
        #: a mocap source's health rules (nrd.pose.health.MocapHealth), read by the guard and the preflight; None: none
        self.pose_health: Any = None
        #: the latest ``max_statustexts`` texts, oldest first
        self.statustexts: deque[StatusText] = deque(maxlen=int(max_statustexts))
        self._new_texts: deque[StatusText] = deque(maxlen=int(max_undrained_statustexts))
        self._texts_open: dict[tuple[int, int, int], _TextAssembly] = {}
        self._closed: dict[tuple[int, int, int], tuple[float, dict]] = {}  # recently closed: (t_last, chunks)
        self._last_sample: dict[tuple[str, str], StreamMark] = {}  # (provider, stream) -> last accepted
        self._t: dict[str, float] = {name: -math.inf for name in AGE_NAMES}
        self._times: dict[str, deque] = {name: deque() for name in AGE_NAMES}
        self._unordered: set[str] = set()  # fields whose receive times ever went backwards
        self.boot = BootClock()  #: the autopilot's boot clock, from its stamps: ``boot.reboots``
        #: how far the autopilot's clock is behind ours, from the same stamps (nrd.telemetry.autopilot_clock)
        self.autopilot_clock = AutopilotClock()
        self._link_timesync: Any = None  # restarted when the autopilot's clock steps (set_link_timesync)
        self.foreign = ForeignTraffic()  #: what other systems sent (counted, never used): nrd.telemetry.foreign
        self.counters: dict[str, int] = {
            "messages": 0,
            "used": 0,
            "ignored_source": 0,
            "ignored_no_target": 0,
            "foreign_heartbeats": 0,
            "autopilot_reboots": 0,  # its time since boot went back (nrd.telemetry.boot); the guard ends the mission
            "heartbeat_bursts": 0,  # HEARTBEATs < 0.5 s after the last: faster than PX4's 1 Hz (nrd.telemetry.evidence)
            "landed_bursts": 0,  # EXTENDED_SYS_STATEs < 0.1 s after the last: faster than PX4's 5 Hz
            "autopilot_clock_steps": 0,  # its clock fell behind ours at once (nrd.telemetry.autopilot_clock)
            "malformed": 0,
            "poses": 0,  # accepted poses of the authoritative source (the pose_* counters below: its rejections)
            "pose_rejected_nonfinite": 0,
            "pose_rejected_shape": 0,
            "pose_rejected_quat": 0,
            "pose_rejected_range": 0,
            "pose_rejected_frame": 0,
            "pose_rejected_failed": 0,
            "pose_rejected_unknown_source": 0,  # a pose whose provider is not attached (any source)
            "pose_out_of_order": 0,
            "pose_rejected_stamp": 0,  # a stamp far ahead of the receive clock (nrd.pose.source.MAX_STAMP_LEAD_S)
            "attitude_rejected": 0,
            "other_source_poses": 0,  # accepted poses of the other sources (poses_by_source)
            "other_source_poses_rejected": 0,  # their rejections (reasons in counters_by_source)
            "statustexts": 0,
            "statustext_chunks": 0,
            "statustexts_dropped": 0,  # completed texts lost because nobody drained them
        }
        self._handlers = {
            "EXTENDED_SYS_STATE": self._on_extended_sys_state,
            "SYS_STATUS": self._on_sys_status,
            "BATTERY_STATUS": self._on_battery_status,
            "RC_CHANNELS": self._on_rc_channels,
            "PARAM_VALUE": self._on_param_value,
        }
        self.add_source(Px4PoseSource(self, clock, counters=self.counters, odometry_preferred_s=odometry_preferred_s,
                                      fallback_max_skew_s=fallback_max_skew_s))

    # ------------------------------------------------------------------ pose sources

    def add_source(self, source: PoseSource) -> None:
        """Attach a pose source: its poses are accepted from now on (``pose`` only if it is
        ``pose_source``); a message-fed source (``message_types``) gets those messages from the autopilot."""
        name = getattr(source, "name", None)
        if not isinstance(name, str) or not name:
            raise ValueError(f"a pose source needs a name, got {name!r}")
        if name in self.sources:
            raise ValueError(f"a pose source named {name!r} is already attached")
        kinds = tuple(getattr(source, "message_types", ()) or ())
        if kinds:
            if not isinstance(source, MessagePoseSource):
                raise ValueError(f"pose source {name!r} lists message_types but has no on_message")
            for kind in kinds:
                if kind in _OWN_MESSAGES or kind in self._handlers:
                    raise ValueError(f"pose source {name!r} claims {kind}, which is already handled")
        self.sources[name] = source
        self.counters_by_source[name] = {ACCEPTED: 0}
        for kind in kinds:
            self._handlers[kind] = source.on_message

    def set_link_timesync(self, timesync: Any) -> None:
        """The autopilot link's TIMESYNC estimator, for the message-fed sources' clock mapping (the session
        calls this); the state cache restarts it when the autopilot's stamps show its clock stepping back."""
        self._link_timesync = timesync
        for source in self.sources.values():
            if getattr(source, "message_types", ()) and hasattr(source, "timesync"):
                source.timesync = timesync

    def accept_pose(self, pose: Pose) -> bool:
        """THE way a pose enters the cache, from any source (module docstring, :func:`nrd.pose.source.check_pose`).

        True if it was kept: as ``pose`` when ``pose.provider`` is the authoritative source, else only in
        ``poses_by_source``.  False if rejected (counted).
        """
        c = self.counters
        provider = getattr(pose, "provider", "")
        if provider not in self.sources:
            c["pose_rejected_unknown_source"] += 1
            return False
        key = (provider, pose.source)
        cleaned, verdict = check_pose(pose, self._last_sample.get(key))
        per = self.counters_by_source[provider]
        per[verdict] = per.get(verdict, 0) + 1
        authoritative = provider == self.pose_source
        if cleaned is None:
            c[verdict if authoritative else "other_source_poses_rejected"] += 1
            return False
        self._last_sample[key] = next_mark(cleaned, self._last_sample.get(key))
        self.poses_by_source[provider] = cleaned
        if authoritative:
            self.pose = cleaned
            c["poses"] += 1
            self._stamp("pose", cleaned.t_recv)
            self._stamp("attitude", cleaned.t_recv)
        else:
            c["other_source_poses"] += 1
        return True

    def note_attitude(self, provider: str, t_recv: float) -> None:
        """An attitude-only sample of ``provider`` (PX4's ATTITUDE_QUATERNION while the fallback is its pose):
        refreshes ``age('attitude')`` if ``provider`` is the authoritative source."""
        if provider == self.pose_source:
            self._stamp("attitude", float(t_recv))

    def autopilot_rate(self) -> float:
        """The autopilot clock's rate against the local one: 1 + the link's TIMESYNC skew
        (:attr:`nrd.link.timesync.TimeSync.skew`; PX4 SITL's lockstep SIH ~0.991), 1.0 until that has converged."""
        ts = self._link_timesync
        if ts is None or not getattr(ts, "converged", False):
            return 1.0
        return 1.0 + float(getattr(ts, "skew", 0.0))

    def pose_time_s(self, pose: Optional[Pose] = None, default_latency_s: float = 0.0) -> float:
        """The daemon-clock time ``pose`` (default: ``self.pose``) describes, mapped by the source that made it
        (PX4: TIMESYNC, :func:`nrd.link.timesync.pose_time_s`); never later than its receive time."""
        pose = self.pose if pose is None else pose
        if pose is None:
            raise RuntimeError("no pose received yet (check vehicle.pose / age('pose') first)")
        source = self.sources.get(pose.provider)
        if source is None:
            raise ValueError(f"pose from {pose.provider!r}, which is not an attached pose source "
                             f"({', '.join(self.sources)})")
        return min(float(source.pose_time_s(pose, default_latency_s)), pose.t_recv)

    # ------------------------------------------------------------------ input

    def update(self, msg: Any, t_recv: float) -> bool:
        """Use one decoded message received at ``t_recv``; True if it changed the state."""
        t_recv = float(t_recv)
        if not math.isfinite(t_recv):
            raise ValueError(f"t_recv must be finite, got {t_recv!r}")
        c = self.counters
        c["messages"] += 1
        try:
            kind = msg.get_type()
            src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        except (AttributeError, TypeError, ValueError):
            c["malformed"] += 1
            return False
        if self._texts_open:
            self._expire_texts(t_recv)
        try:
            if kind == "HEARTBEAT":
                used = self._on_heartbeat(msg, src, t_recv)
            elif kind == "STATUSTEXT":
                used = self._on_statustext(msg, src, t_recv)
            else:
                handler = self._handlers.get(kind)
                if self.target_system is not None and src != (self.target_system, self.target_component):
                    self.foreign.count(src[0], src[1], kind)  # every kind, used or not: evidence of who is there
                if handler is None:
                    return False
                if self.target_system is None:
                    c["ignored_no_target"] += 1
                    return False
                if src != (self.target_system, self.target_component):
                    c["ignored_source"] += 1
                    return False
                stamp = boot_stamp_s(msg, kind)
                if stamp is not None:
                    self._observe_stamp(t_recv, stamp)
                used = handler(msg, t_recv)
        except (AttributeError, TypeError, ValueError, OverflowError, IndexError):
            c["malformed"] += 1  # safety net: a field of an unexpected type
            return False
        if used:
            c["used"] += 1
        return used

    def _observe_stamp(self, t_recv: float, stamp: float) -> None:
        """An autopilot stamp for its boot clock (a restart: counted, the lag estimate starts again) and its lag
        (a step: counted, and the link's TIMESYNC restarted, its samples measured the old offset)."""
        c = self.counters
        if self.boot.observe(t_recv, stamp) is not None:
            self._on_reboot()
        if self.autopilot_clock.observe(t_recv, stamp) is not None:
            c["autopilot_clock_steps"] += 1
            restart = getattr(self._link_timesync, "restart", None)
            if restart is not None:
                restart()

    def _on_reboot(self) -> None:
        """A restart the boot clock confirmed: counted; the lag estimate starts again."""
        self.counters["autopilot_reboots"] += 1
        self.autopilot_clock.reset()

    def _stamp(self, name: str, t_recv: float) -> None:
        self._t[name] = t_recv
        times = self._times[name]
        if times and t_recv < times[-1]:
            self._unordered.add(name)  # rate_hz then counts by scanning, not by bisection
        times.append(t_recv)
        horizon = t_recv - 2.0 * self.rate_window_s
        while times and times[0] < horizon:
            times.popleft()

    # --- HEARTBEAT -------------------------------------------------------

    def _on_heartbeat(self, msg, src: tuple[int, int], t_recv: float) -> bool:
        autopilot, vtype = int(msg.autopilot), int(msg.type)
        if self.target_system is None:
            if autopilot == MAV_AUTOPILOT_INVALID or vtype in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER):
                return False
            pin_sys, pin_comp = self.pinned_target
            if pin_sys is None and autopilot != MAV_AUTOPILOT_PX4:  # unpinned: only a PX4 autopilot becomes it
                self.counters["foreign_heartbeats"] += 1
                return False
            if (pin_sys is not None and src[0] != pin_sys) or (pin_comp is not None and src[1] != pin_comp):
                self.counters["foreign_heartbeats"] += 1  # not the pinned autopilot
                return False
            self.target_system, self.target_component = src
        elif src != (self.target_system, self.target_component):
            if autopilot != MAV_AUTOPILOT_INVALID and vtype not in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER):
                self.counters["foreign_heartbeats"] += 1
            self.foreign.count(src[0], src[1], "HEARTBEAT")
            return False
        base, custom = int(msg.base_mode), int(msg.custom_mode)
        main, sub = decode_custom_mode(custom)
        name = mode_name(main, sub) if autopilot == MAV_AUTOPILOT_PX4 else f"CUSTOM({custom})"
        hb = self.heartbeat = Heartbeat(t_recv, vtype, autopilot, base, custom, int(msg.system_status), main, sub,
                                        name, bool(base & BASE_MODE_ARMED))
        bursts = self.armed_evidence.bursts
        self.armed_evidence.observe(t_recv, hb.armed)
        self.counters["heartbeat_bursts"] += self.armed_evidence.bursts - bursts
        if self.boot.observe_heartbeat(t_recv, hb.armed) is not None:
            self._on_reboot()
        self._stamp("heartbeat", t_recv)
        return True

    # --- status ------------------------------------------------------------

    def _on_extended_sys_state(self, msg, t_recv: float) -> bool:
        ls = self.landed_state = LandedState(t_recv, int(msg.landed_state), int(msg.vtol_state))
        bursts = self.landed_evidence.bursts
        self.landed_evidence.observe(t_recv, ls.on_ground)
        self.counters["landed_bursts"] += self.landed_evidence.bursts - bursts
        self._stamp("landed", t_recv)
        return True

    def _set_battery(self, t_recv: float, volt: Optional[float], amp: Optional[float], pct: Optional[int],
                     source: str) -> bool:
        old = self.battery
        if old is not None:
            volt = old.voltage_v if volt is None else volt
            amp = old.current_a if amp is None else amp
            pct = old.remaining_pct if pct is None else pct
        self.battery = Battery(t_recv, volt, amp, pct, source)
        self._stamp("battery", t_recv)
        return True

    def _on_sys_status(self, msg, t_recv: float) -> bool:
        mv, ca, pct = int(msg.voltage_battery), int(msg.current_battery), int(msg.battery_remaining)
        return self._set_battery(t_recv, None if mv == UINT16_MAX else mv * 1e-3, None if ca == -1 else ca * 1e-2,
                                 None if pct < 0 or pct > 100 else pct, "SYS_STATUS")

    def _on_battery_status(self, msg, t_recv: float) -> bool:
        if int(msg.id) != 0:
            return False
        cells = [int(x) for x in msg.voltages if int(x) != UINT16_MAX]
        cells += [int(x) for x in getattr(msg, "voltages_ext", ()) or () if int(x) != 0]
        ca, pct = int(msg.current_battery), int(msg.battery_remaining)
        return self._set_battery(t_recv, sum(cells) * 1e-3 if cells else None, None if ca == -1 else ca * 1e-2,
                                 None if pct < 0 or pct > 100 else pct, "BATTERY_STATUS")

    def _on_param_value(self, msg, t_recv: float) -> bool:
        """PARAM_VALUE: ``params[name]``; an INT32 parameter's float carries its bytes (PX4 parameter protocol)."""
        raw = msg.param_id
        name = (raw.decode("ascii", "replace") if isinstance(raw, (bytes, bytearray)) else str(raw)).rstrip("\x00")
        value = float(msg.param_value)
        if int(msg.param_type) == _PARAM_TYPE_INT32:
            import struct

            value = struct.unpack("<i", struct.pack("<f", value))[0]
        self.params[name] = value
        return True

    def _on_rc_channels(self, msg, t_recv: float) -> bool:
        n = max(0, min(int(msg.chancount), 18))
        self.rc_channels = RcChannels(tuple(int(getattr(msg, f"chan{i + 1}_raw")) for i in range(n)), t_recv)
        self.rc_recent.append((int(msg.time_boot_ms), self.rc_channels))
        self.rc_received += 1
        self._stamp("rc", t_recv)
        return True

    # --- STATUSTEXT --------------------------------------------------------

    def _on_statustext(self, msg, src: tuple[int, int], t_recv: float) -> bool:
        text = msg.text
        if isinstance(text, (bytes, bytearray)):
            text = bytes(text).split(b"\0", 1)[0].decode("utf-8", errors="replace")
        text = str(text).split("\0", 1)[0]
        text_id, seq, sev = int(getattr(msg, "id", 0)), int(getattr(msg, "chunk_seq", 0)), int(msg.severity)
        self.counters["statustext_chunks"] += 1
        key = (src[0], src[1], text_id)
        closed = self._closed.get(key)
        if (text_id != 0 and closed is not None and closed[1].get(seq) == text
                and t_recv - closed[0] <= self.statustext_timeout_s):
            return False  # a duplicate of a chunk of the text just completed (id 0 may be reused at once)
        # a different text from the same sender closes the open ones
        for other in [k for k in self._texts_open if k[:2] == src and k != key]:
            self._close_text(other)
        asm = self._texts_open.get(key)
        if asm is not None and seq in asm.chunks:
            if asm.chunks[seq] == text:
                return False  # duplicated chunk
            self._close_text(key)  # the id was reused for a new text
            asm = None
        if asm is None:
            asm = self._texts_open[key] = _TextAssembly(sev)
        asm.chunks[seq] = text
        asm.t_last = t_recv
        if len(text.encode("utf-8")) < STATUSTEXT_LEN:  # NUL-terminated: the last chunk
            asm.last_seq = seq
        if asm.last_seq is not None and len(asm.chunks) == asm.last_seq + 1:
            self._close_text(key)  # chunks 0..last all here (maybe reordered)
        return True

    def _close_text(self, key: tuple[int, int, int]) -> None:
        asm = self._texts_open.pop(key)
        self._closed[key] = (asm.t_last, asm.chunks)
        if len(self._closed) > 64:
            del self._closed[next(iter(self._closed))]
        seqs = sorted(asm.chunks)
        raw = "".join(asm.chunks[s] for s in seqs)
        whole = seqs == list(range(len(seqs))) and (asm.last_seq is None or asm.last_seq == seqs[-1])
        st = StatusText(asm.t_last, asm.severity, raw.rstrip("\t"), raw, key[2], (key[0], key[1]), whole)
        self.statustexts.append(st)
        if len(self._new_texts) == self._new_texts.maxlen:
            self.counters["statustexts_dropped"] += 1  # the oldest undrained text goes
        self._new_texts.append(st)
        self.counters["statustexts"] += 1
        self._stamp("statustext", asm.t_last)

    def _expire_texts(self, t: float) -> None:
        for key in [k for k, a in self._texts_open.items() if t - a.t_last > self.statustext_timeout_s]:
            self._close_text(key)

    def drain_statustexts(self, t: Optional[float] = None) -> list[StatusText]:
        """Texts completed since the last call, oldest first (for the flight log); closes timed-out ones at ``t``.

        At most ``max_undrained_statustexts`` wait; older ones were dropped (``counters['statustexts_dropped']``).
        """
        if t is not None and self._texts_open:
            self._expire_texts(float(t))
        out = list(self._new_texts)
        self._new_texts.clear()
        return out

    # ------------------------------------------------------------------ queries

    def _now(self, t: Optional[float]) -> float:
        return float(self.clock.now() if t is None else t)

    def age(self, name: str, t: Optional[float] = None) -> float:
        """Seconds since ``name`` was last received (inf if never): one of :data:`AGE_NAMES`."""
        try:
            last = self._t[name]
        except KeyError:
            raise ValueError(f"unknown state field {name!r}; known: {', '.join(AGE_NAMES)}") from None
        return self._now(t) - last

    def rate_hz(self, name: str = "pose", t: Optional[float] = None) -> float:
        """Receive rate of ``name``: updates with receive time in ``(t - window, t]`` divided by the window (1 s)."""
        try:
            times = self._times[name]
        except KeyError:
            raise ValueError(f"unknown state field {name!r}; known: {', '.join(AGE_NAMES)}") from None
        now = self._now(t)
        lo = now - self.rate_window_s
        if name in self._unordered:
            return sum(1 for x in times if lo < x <= now) / self.rate_window_s
        return (bisect_right(times, now) - bisect_right(times, lo)) / self.rate_window_s  # times ascending

    @property
    def target(self) -> Optional[tuple[int, int]]:
        """(target_system, target_component) once learned."""
        return None if self.target_system is None else (self.target_system, self.target_component)

    @property
    def armed(self) -> Optional[bool]:
        return None if self.heartbeat is None else self.heartbeat.armed

    @property
    def mode_name(self) -> Optional[str]:
        return None if self.heartbeat is None else self.heartbeat.mode_name

    def state_vector(self) -> list[float]:
        """[x, y, z, vx, vy, vz (NED), roll, pitch, yaw (Z-Y-X, nrd.core.frames)] of the cached pose, for NRController."""
        pose = self.pose
        if pose is None:
            raise RuntimeError("no pose received yet (check vehicle.pose / age('pose') first)")
        roll, pitch, yaw = euler_from_quat(pose.quat_wxyz)
        return [*pose.pos_ned_m, *pose.vel_ned_mps, roll, pitch, yaw]
