"""The safety guard: checked every tick while nrd commands the vehicle (the streaming phases, until the first
abort), independently of the controller.  Pure.  In LAND and WAIT_LANDED PX4 lands on its own estimate and nrd
commands nothing, so nothing here is checked; the mission itself watches those phases for a PX4 restart and a
disarm in the air (nrd.flight.mission).

``Guard.check(t, vehicle, ...)`` reads a :class:`nrd.telemetry.state.VehicleState` (ages at
``t``: ``vehicle.age(name, t)``, ``vehicle.rate_hz('pose', t)``) and the loop's own
health, and latches at most one :class:`GuardEvent` per tick.  Triggers (kind -> action):

============== ================= ===============================================
kind           action            rule (strict inequality: the bound itself passes)
============== ================= ===============================================
pose_divergence px4_hold_land    a mocap pose source's health (``vehicle.pose_health``,
                                 :mod:`nrd.pose.health`): mocap and PX4's estimate
                                 disagree beyond its bound for its time.
pose_conflict  px4_hold_land     a pose source's stream cannot be trusted (its
                                 ``pose_conflict``; PX4's ODOMETRY against PX4's clock,
                                 the vehicle's own motion and PX4's other streams,
                                 :mod:`nrd.pose.crosscheck`): frames with the
                                 autopilot's ids from another sender; PX4 holds on its
                                 own estimate, then lands.
pose_stale     px4_hold_land     pose age > ``pose_timeout_s`` (no pose: age inf),
                                 pose rate < ``min_pose_rate_hz``, or a non-finite
                                 pose.  PX4's own mocap-loss failsafe takes
                                 seconds; the companion must react in ~0.1 s
                                 (PX4_MAVLINK.md "Pitfalls"), so PX4 is told to
                                 hold (AUTO.LOITER) on its own estimate, then land.
clock_stall    px4_hold_land     a stall of the autopilot's clock (``clock_stall_s``
                                 from the loop: the reference time held by the stall
                                 in progress, :mod:`nrd.flight.clock_hold`; the
                                 reference waits for the vehicle until then) longer
                                 than ``max_clock_stall_s``: PX4 or its simulator
                                 stands still, or the link holds its messages back;
                                 nrd's reference and commands no longer keep time with
                                 the vehicle, so PX4 holds on its own.
geofence       abort_land        position outside the box
                                 [``geofence_min_ned_m``, ``geofence_max_ned_m``]
                                 (closed: a face itself is inside).
tracking_error abort_land        |p - r(t)| > ``max_tracking_error_m`` (NaN or
                                 None: not applicable this tick; inf triggers).
bad_command    abort_land        raised by the loop with :meth:`Guard.trigger` when
                                 :meth:`Guard.validate_command` returns a reason.
command_gap    abort_land        the last setpoint sent is older than
                                 ``max_command_gap_s`` (loop health, below).
low_rate       abort_land        fewer setpoints sent in the last
                                 ``rate_window_s`` than ``min_rate_fraction`` of the
                                 loop rate (loop health, below).
rc_override    stop_commanding   RC present and channel ``rc_offboard_channel``
                                 below ``rc_switch_threshold_us``, held over time
                                 (:mod:`nrd.flight.rc_switch`: >= 3 RC_CHANNELS spanning
                                 ``rc_override_hold_s``, none on between): the pilot took over.
rc_lost        abort_land        ``rc_required`` and no valid RC_CHANNELS for more
                                 than ``rc_timeout_s`` (extension).
mode_lost      stop_commanding   ``expect_offboard`` and the autopilot's HEARTBEATs
                                 report a mode other than OFFBOARD while armed, held
                                 over time (:mod:`nrd.telemetry.evidence`):
                                 ``mode_lost_heartbeats`` pieces of evidence, HEARTBEATs
                                 >= 0.5 s apart spanning >= (n - 1) x 0.9 s, with no
                                 OFFBOARD one for (n - 1) x 1.1 s: a pilot or a PX4 failsafe took
                                 over (extension).  One HEARTBEAT or a burst of them
                                 (10 at 50 Hz: one piece, and counted) is not enough
                                 (PX4 ignores offboard setpoints outside OFFBOARD anyway,
                                 so streaming on for one more HEARTBEAT period is
                                 harmless); a real change is acted on 1.1-2.1 s after it.
autopilot_reboot exit_safely     the autopilot's time since boot went back (:mod:`nrd.telemetry.boot`:
                                 PX4 restarted; in the air its motors stopped): logged, the
                                 mission ends, NAV_LAND is asked for in case it flies on.
heartbeat_lost exit_safely       autopilot HEARTBEAT age > ``heartbeat_timeout_s``
                                 (PX4 sends it at 1 Hz).
battery_low    return_land       remaining < ``battery_low_pct`` (unknown, i.e.
                                 None, NaN or negative as MAVLink's -1: not checked).
operator_land  abort_land        the operator's second stop signal (:mod:`nrd.app.signals`).
kill           force_disarm      :meth:`Guard.kill` (``nrd kill`` or a signal).
separation     brake_land        a fleet's separation guard: two vehicles predicted closer than the fleet's
                                 ``guard_separation_m`` (:mod:`nrd.fleet.separation`, raised from outside the
                                 loop: :meth:`nrd.daemon.Daemon.request_guard`).
fleet_abort    brake_land        another vehicle of the fleet aborted: every one lands (:mod:`nrd.fleet`).
                                 brake_land: the reference brakes from its state to rest along its velocity
                                 (:meth:`nrd.flight.mission.MissionReference.brake_from`), then NAV_LAND.
============== ================= ===============================================

Loop health.  What PX4 needs from the loop is a fresh setpoint: it holds the last
one it received and declares offboard loss when the newest is older than
COM_OF_LOSS_T (1.0 s default; recorded: failsafe 1.1 s after the last setpoint,
PX4_MAVLINK.md).  What the NR flow needs is its rate: it integrates with the
measured (capped) tick interval, so single late ticks cost accuracy, not
stability.  So a late tick (an overrun) is counted (:attr:`Guard.overruns`,
``consecutive_overruns``, in the summary) but never aborts by itself; the guard
aborts when (a) the setpoint stream has a gap: the last setpoint sent
(:meth:`Guard.note_setpoint`) is older than ``max_command_gap_s`` (default 0.25 s,
a quarter of COM_OF_LOSS_T: nrd lands on its own terms well before PX4's failsafe
would), or (b) the achieved control rate, setpoints sent in the last
``rate_window_s`` (1 s) counting the one due now, falls below ``min_rate_fraction`` (0.5) of the loop rate.
Neither fires on scheduler noise (a 30 ms stall is one gap of 30 ms and, at
100 Hz, a rate of 97 Hz over the window); both fire within a quarter second of a
loop that has stopped or halved.

Latching: the first event wins unless a more severe one arrives, severity
force_disarm > stop_commanding > exit_safely > px4_hold_land > abort_land >
brake_land > return_land.  :meth:`Guard.check` returns an event only when the latched
event changes (the first one, or an escalation); the event in force is
:attr:`Guard.latched`, and :attr:`Guard.history` keeps the first occurrence of
every kind seen, and :attr:`Guard.events` every event that became the latched one,
in order (the summary's ``guard_events``).  The guard is the one keeper of these
and of the loop-overrun counts (:attr:`Guard.overruns` in total,
:attr:`Guard.consecutive_overruns` in a row).  In the phases of
:data:`INACTIVE_PHASES` (before the link is up, after the end) ``check`` does
nothing: the mission's own preflight (see :meth:`Guard.preflight`) applies there.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, Mapping, Optional, Sequence

from nrd.core.config import ConfigError, bounded, check_ranges
from nrd.core.numeric import all_finite
from nrd.flight.rc_switch import SwitchLowEvidence
from nrd.telemetry.evidence import HeldValue

__all__ = [
    "GuardConfig",
    "GuardEvent",
    "Guard",
    "ACTIONS",
    "SEVERITY",
    "INACTIVE_PHASES",
    "severity",
]

#: kind -> action (the issue's table, plus the two extensions rc_lost and mode_lost)
ACTIONS: dict[str, str] = {
    "pose_stale": "px4_hold_land",
    "pose_divergence": "px4_hold_land",
    "pose_conflict": "px4_hold_land",
    "clock_stall": "px4_hold_land",
    "geofence": "abort_land",
    "tracking_error": "abort_land",
    "bad_command": "abort_land",
    "command_gap": "abort_land",
    "low_rate": "abort_land",
    "rc_override": "stop_commanding",
    "rc_lost": "abort_land",
    "mode_lost": "stop_commanding",
    "heartbeat_lost": "exit_safely",
    "autopilot_reboot": "exit_safely",
    "battery_low": "return_land",
    "operator_land": "abort_land",
    "separation": "brake_land",  # a fleet's separation guard (nrd.fleet.separation): stop the pair, then land
    "fleet_abort": "brake_land",  # another vehicle of the fleet aborted: every one lands (nrd.fleet.coordinator)
    "kill": "force_disarm",
}

#: action -> severity (higher wins)
SEVERITY: dict[str, int] = {
    "return_land": 1,
    "brake_land": 2,  # brake the reference smoothly to rest, then land (a fleet's separation guard and abort)
    "abort_land": 3,
    "px4_hold_land": 4,
    "exit_safely": 5,
    "stop_commanding": 6,
    "force_disarm": 7,
}

#: mission phases in which :meth:`Guard.check` does nothing (no link / pose yet, or finished)
INACTIVE_PHASES = frozenset({"init", "wait_link", "wait_pose", "preflight", "done"})

# SET_ATTITUDE_TARGET.type_mask bits (MAVLink ATTITUDE_TARGET_TYPEMASK)
_ATT_ROLL_RATE_IGNORE = 1
_ATT_PITCH_RATE_IGNORE = 2
_ATT_YAW_RATE_IGNORE = 4
_ATT_THROTTLE_IGNORE = 64
_ATT_ATTITUDE_IGNORE = 128
# SET_POSITION_TARGET_LOCAL_NED.type_mask bits (MAVLink POSITION_TARGET_TYPEMASK)
_POS_BITS = (("x", 1), ("y", 2), ("z", 4), ("vx", 8), ("vy", 16), ("vz", 32), ("afx", 64), ("afy", 128),
             ("afz", 256), ("yaw", 1024), ("yaw_rate", 2048))
# RC_CHANNELS: UINT16_MAX marks an unused channel; 0 is what an absent channel reads
_RC_UNUSED = 65535


def severity(action: str) -> int:
    """Severity of an action (0 for an unknown one)."""
    return SEVERITY.get(action, 0)


@dataclass(frozen=True)
class GuardConfig:
    """Bounds of the safety guard (YAML section ``guard``)."""

    pose_timeout_s: float = bounded(0.1, 0.02, 1.0, unit="s",
                                    doc="pose older than this -> PX4 hold/land (PX4 delivers pose 8-16 ms apart; "
                                        "PX4's own offboard-loss timeout COM_OF_LOSS_T is 1 s)")
    min_pose_rate_hz: float = bounded(20.0, 1.0, 500.0, unit="Hz", doc="pose receive rate below this -> PX4 hold/land")
    geofence_min_ned_m: tuple[float, float, float] = bounded((-3.0, -3.0, -3.0), unit="m",
                                                             doc="box corner, NED (z min = highest point)")
    geofence_max_ned_m: tuple[float, float, float] = bounded((3.0, 3.0, 0.3), unit="m",
                                                             doc="box corner, NED (z max = lowest point)")
    max_tracking_error_m: float = bounded(1.0, 0.0, 20.0, lo_open=True, unit="m", doc="|p - r(t)| above this -> abort")
    max_clock_stall_s: float = bounded(1.0, 0.05, 10.0, unit="s",
                                       doc="a stall of the autopilot's clock longer than this -> PX4 hold/land; "
                                           "shorter ones the reference waits out (nrd.flight.clock_hold)")
    max_command_gap_s: float = bounded(0.25, 0.02, 0.9, unit="s",
                                       doc="last setpoint sent older than this -> abort (below PX4's COM_OF_LOSS_T, 1 s)")
    min_rate_fraction: float = bounded(0.5, 0.05, 1.0, hi_open=True,
                                       doc="setpoints sent in rate_window_s below this fraction of the loop rate -> abort")
    rate_window_s: float = bounded(1.0, 0.1, 10.0, unit="s", doc="window of the achieved-rate check")
    heartbeat_timeout_s: float = bounded(3.0, 1.5, 60.0, unit="s",
                                         doc="autopilot HEARTBEAT older than this -> exit safely (PX4 sends 1 Hz)")
    battery_low_pct: float = bounded(20.0, 0.0, 100.0, unit="%", doc="remaining charge below this -> return and land")
    rc_offboard_channel: int = bounded(5, 1, 18, doc="RC channel of the offboard switch, 1-based (RC_CHANNELS chan1..18)")
    rc_switch_threshold_us: float = bounded(1500.0, 800.0, 2200.0, unit="us",
                                            doc="switch channel below this = offboard off (pilot takes over)")
    rc_required: bool = False
    rc_timeout_s: float = bounded(0.5, 0.05, 10.0, unit="s", doc="RC_CHANNELS older than this = no RC")
    rc_override_hold_s: float = bounded(0.3, 0.0, 2.0, unit="s",
                                        doc="the switch must read off over this long (>= 3 RC_CHANNELS, none on) "
                                            "before nrd stops commanding (nrd.flight.rc_switch)")
    mode_lost_heartbeats: int = bounded(2, 1, 10,
                                        doc="pieces of evidence (HEARTBEATs >= 0.5 s apart, spanning >= (n - 1) x "
                                            "0.9 s, uncontradicted (n - 1) x 1.1 s: PX4's 1 Hz) of an armed non-OFFBOARD "
                                            "mode -> stop commanding")
    max_command_rate_radps: float = bounded(1.0, 0.0, 20.0, lo_open=True, unit="rad/s",
                                            doc="|body rate| of any SET_ATTITUDE_TARGET above this is never sent")
    min_command_throttle: float = bounded(0.0, 0.0, 1.0, hi_open=True,
                                          doc="SET_ATTITUDE_TARGET.thrust below this is never sent (0..1)")

    def __post_init__(self) -> None:
        check_ranges(self)
        for name in ("rc_offboard_channel", "mode_lost_heartbeats"):
            v = getattr(self, name)
            if isinstance(v, (float, bool)) or not isinstance(v, int):
                raise ConfigError("", name, f"expected a whole number, got {v!r}")
        if not isinstance(self.rc_required, bool):
            raise ConfigError("", "rc_required", f"expected true or false, got {self.rc_required!r}")
        for i, (lo, hi) in enumerate(zip(self.geofence_min_ned_m, self.geofence_max_ned_m)):
            if not lo < hi:
                raise ConfigError("", f"geofence_max_ned_m[{i}]",
                                  f"{hi!r} m must be greater than geofence_min_ned_m[{i}] ({lo!r} m)")

    def fence_violation(self, pos_ned_m: Sequence[float]) -> Optional[str]:
        """Why ``pos_ned_m`` is outside the closed geofence box (None if inside)."""
        for i, axis in enumerate("xyz"):
            p = float(pos_ned_m[i])
            lo, hi = self.geofence_min_ned_m[i], self.geofence_max_ned_m[i]
            if not math.isfinite(p):
                return f"{axis} = {p!r} is not a finite position"
            if p < lo:
                return f"{axis} = {p:.3f} m is below the geofence minimum {lo:g} m (NED)"
            if p > hi:
                return f"{axis} = {p:.3f} m is above the geofence maximum {hi:g} m (NED)"
        return None


@dataclass(frozen=True)
class GuardEvent:
    """A guard trigger: when, what, why, and the safe action it demands."""

    t: float
    kind: str
    reason: str
    action: str
    phase: str = ""

    @property
    def severity(self) -> int:
        return severity(self.action)

    def to_dict(self) -> dict:
        """JSON-able form for the flight log and the summary."""
        return {"t_s": self.t, "kind": self.kind, "reason": self.reason, "action": self.action, "phase": self.phase}


def _rc_values(rc: Any) -> Optional[Sequence[Any]]:
    """Channel values (us) of the vehicle's ``rc_channels`` record."""
    if rc is None:
        return None
    for name in ("channels_us", "channels", "values_us", "values"):
        v = getattr(rc, name, None)
        if v is not None:
            return v
    if isinstance(rc, tuple) and len(rc) == 2 and isinstance(rc[0], (tuple, list)):
        return rc[0]  # (channels, t)
    return rc if isinstance(rc, (tuple, list)) else None


class Guard:
    """Stateful monitor (latched event, overrun counter) over pure rules; no I/O, no clock."""

    def __init__(self, config: GuardConfig | None = None, *,
                 thrust_range_n: tuple[float, float] = (0.0, math.inf),
                 rate_limits_radps: Sequence[float] | None = None, loop_rate_hz: float = 100.0):
        """``thrust_range_n`` and ``rate_limits_radps`` bound controller inputs
        [thrust_n, p, q, r] given to :meth:`validate_command` as a sequence
        (default: thrust >= 0 N, rates within ``max_command_rate_radps``);
        ``loop_rate_hz`` is the rate the achieved-rate check compares with."""
        self.config = config or GuardConfig()
        if not (isinstance(loop_rate_hz, (int, float)) and math.isfinite(loop_rate_hz) and loop_rate_hz > 0.0):
            raise ValueError(f"loop_rate_hz must be a positive number, got {loop_rate_hz!r}")
        self.loop_rate_hz = float(loop_rate_hz)
        self._sent: deque[float] = deque(maxlen=int(math.ceil(self.loop_rate_hz * self.config.rate_window_s * 2)) + 8)
        self._first_sent_t: Optional[float] = None
        self._last_sent_t: Optional[float] = None
        self._hb_t: Optional[float] = None  # receive time of the last HEARTBEAT counted
        #: armed and not OFFBOARD, as the HEARTBEATs seen say it, held over time (nrd.telemetry.evidence)
        self.mode_lost_evidence = HeldValue()
        self.rc_low_evidence = SwitchLowEvidence()  # every RC_CHANNELS, for rc_override (nrd.flight.rc_switch)
        self._rc_seen: Optional[int] = None  # the vehicle's rc_received already observed
        self._rc_t: Optional[float] = None  # a vehicle without rc_recent: the last reading observed
        lo, hi = (float(v) for v in thrust_range_n)
        if not lo <= hi:
            raise ValueError(f"thrust_range_n must be (low, high) with low <= high, got {thrust_range_n!r}")
        self.thrust_range_n = (lo, hi)
        r = self.config.max_command_rate_radps
        self.rate_limits_radps = tuple(float(v) for v in (rate_limits_radps or (r, r, r)))
        if len(self.rate_limits_radps) != 3 or not all(v > 0.0 for v in self.rate_limits_radps):
            raise ValueError(f"rate_limits_radps must be 3 positive numbers, got {rate_limits_radps!r}")
        self.latched: Optional[GuardEvent] = None
        self.history: list[GuardEvent] = []
        self.events: list[GuardEvent] = []
        self.consecutive_overruns = 0
        self.overruns = 0

    # --- latching ----------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget the latched event, the history, the events and the overrun counts (a new flight)."""
        self.latched = None
        self.history = []
        self.events = []
        self.consecutive_overruns = 0
        self.overruns = 0
        self._sent.clear()
        self._first_sent_t = self._last_sent_t = None
        self._hb_t = None
        self.mode_lost_evidence = HeldValue()
        self.rc_low_evidence = SwitchLowEvidence()  # every RC_CHANNELS, for rc_override (nrd.flight.rc_switch)
        self._rc_seen: Optional[int] = None
        self._rc_t: Optional[float] = None

    def trigger(self, t: float, kind: str, reason: str, *, phase: str = "") -> Optional[GuardEvent]:
        """Raise ``kind``; returns the event if it became the latched one (first, or more severe).

        A kill always latches again (every request must send the force-disarm again)."""
        if kind not in ACTIONS:
            raise ValueError(f"unknown guard event kind {kind!r}; known: {', '.join(ACTIONS)}")
        ev = GuardEvent(float(t), kind, reason, ACTIONS[kind], phase)
        if not any(h.kind == kind for h in self.history):
            self.history.append(ev)
        if self.latched is None or ev.severity > self.latched.severity or kind == "kill":
            self.latched = ev
            self.events.append(ev)
            return ev
        return None

    def kill(self, t: float, reason: str = "force disarm requested", *, phase: str = "") -> GuardEvent:
        """``nrd kill`` / a signal: force-disarm (the most severe action; always latches and returns)."""
        return self.trigger(t, "kill", reason, phase=phase)

    def note_setpoint(self, t: float) -> None:
        """A setpoint left for the autopilot at ``t`` (the loop-health rules read these)."""
        t = float(t)
        if self._first_sent_t is None:
            self._first_sent_t = t
        self._last_sent_t = t
        self._sent.append(t)

    def _loop_health(self, t: float) -> list[tuple[str, str]]:
        """command_gap / low_rate findings at ``t`` (class docstring); nothing before the first setpoint."""
        if self._last_sent_t is None:
            return []
        c = self.config
        out = []
        gap = t - self._last_sent_t
        if gap > c.max_command_gap_s:
            out.append(("command_gap", (f"no setpoint sent for {gap * 1000.0:.0f} ms (bound "
                                        f"{c.max_command_gap_s * 1000.0:.0f} ms; PX4 fails over at COM_OF_LOSS_T)")))
        window = c.rate_window_s
        sent = self._sent
        while sent and sent[0] <= t - window:
            sent.popleft()
        if t - window >= self._first_sent_t:  # a full window of streaming behind us
            rate = (len(sent) + 1) / window  # the sends in (t - window, t), and the one this tick makes
            need = c.min_rate_fraction * self.loop_rate_hz
            if rate < need:
                out.append(("low_rate", (f"{rate:.0f} setpoints/s sent over the last {window:g} s, below "
                                         f"{need:.0f} ({c.min_rate_fraction:g} of the {self.loop_rate_hz:g} Hz loop)")))
        return out

    # --- the per-tick check ---------------------------------------------------------------------

    def check(self, t: float, vehicle: Any, *, phase: str, tracking_error_m: Optional[float] = None,
              overrun: bool = False, expect_offboard: bool = False,
              clock_stall_s: Optional[float] = None) -> Optional[GuardEvent]:
        """Evaluate every rule on ``vehicle`` at ``t``; the new latched event, if it changed.

        ``overrun``: whether the tick before this one overran its deadline.
        ``expect_offboard``: the mission has seen PX4 in OFFBOARD and expects it to stay.
        ``clock_stall_s``: reference time held by the autopilot's clock stall in progress (None: not applicable).
        Of several triggers in one tick the most severe is latched (all go to :attr:`history`).
        """
        if phase in INACTIVE_PHASES:
            return None
        self.consecutive_overruns = self.consecutive_overruns + 1 if overrun else 0
        self.overruns += bool(overrun)
        hb = getattr(vehicle, "heartbeat", None)
        if hb is not None and hb.t_recv != self._hb_t:  # count each HEARTBEAT once
            self._hb_t = hb.t_recv
            off = bool(getattr(hb, "armed", False)) and hb.mode_name != "OFFBOARD"
            self.mode_lost_evidence.observe(hb.t_recv, off)
        self._observe_rc(vehicle)
        found = self.findings(t, vehicle, tracking_error_m=tracking_error_m, expect_offboard=expect_offboard,
                              clock_stall_s=clock_stall_s)
        result = None
        for kind, reason in found:
            ev = self.trigger(t, kind, reason, phase=phase)
            if ev is not None:
                result = ev
        return result

    def findings(self, t: float, vehicle: Any, *, tracking_error_m: Optional[float] = None,
                 expect_offboard: bool = False, clock_stall_s: Optional[float] = None) -> list[tuple[str, str]]:
        """Every rule that fires on ``vehicle`` at ``t``, as (kind, reason), most severe first.

        Prunes the window of sent setpoints to ``t``; otherwise changes nothing.
        """
        c = self.config
        out: list[tuple[str, str]] = []
        # heartbeat
        hb_age = float(vehicle.age("heartbeat", t))
        if not hb_age <= c.heartbeat_timeout_s:
            what = "never received" if math.isinf(hb_age) else f"{hb_age:.3f} s old"
            out.append(("heartbeat_lost", f"autopilot HEARTBEAT {what} (bound {c.heartbeat_timeout_s:g} s)"))
        hb = getattr(vehicle, "heartbeat", None)
        # RC
        rc_us = self._rc_switch_us(t, vehicle)
        if (rc_us is not None and rc_us < c.rc_switch_threshold_us
                and self.rc_low_evidence.held(c.rc_override_hold_s)):
            out.append(("rc_override", (f"RC channel {c.rc_offboard_channel} at {rc_us:g} us, below the "
                                        f"{c.rc_switch_threshold_us:g} us offboard-switch threshold "
                                        f"({self.rc_low_evidence.describe()}): the pilot took over")))
        elif rc_us is None and c.rc_required:
            out.append(("rc_lost", (f"RC is required but no valid RC_CHANNELS channel {c.rc_offboard_channel} "
                                    f"within {c.rc_timeout_s:g} s")))
        # mode
        ev = self.mode_lost_evidence
        if (expect_offboard and hb is not None and bool(getattr(hb, "armed", False)) and hb.mode_name != "OFFBOARD"
                and ev.held(True, c.mode_lost_heartbeats, t)):
            out.append(("mode_lost", (f"PX4 reports mode {hb.mode_name} while armed, not OFFBOARD: {ev.reports} "
                                      f"HEARTBEATs over {ev.last_t - ev.since_t:.2f} s, none saying OFFBOARD for "
                                      f"{t - ev.since_t:.2f} s{self._burst_note(ev)}: PX4 no longer takes nrd's "
                                      "setpoints")))
        boot = getattr(vehicle, "boot", None)
        reboots = getattr(boot, "reboots", None) or ()
        if reboots:
            out.append(("autopilot_reboot", reboots[-1].detail))
        # pose
        pose_problem = self.pose_problem(t, vehicle)
        if pose_problem is not None:
            out.append(("pose_stale", pose_problem))
        else:
            fence = c.fence_violation(vehicle.pose.pos_ned_m)
            if fence is not None:
                out.append(("geofence", fence))
        health = getattr(vehicle, "pose_health", None)
        if health is not None:
            out += health.findings(t, vehicle)
        conflict = self.pose_conflict(vehicle)
        if conflict is not None:
            out.append(("pose_conflict", conflict))
        # the autopilot's clock (None / NaN: not applicable this tick)
        if clock_stall_s is not None and float(clock_stall_s) > c.max_clock_stall_s:
            out.append(("clock_stall", (f"PX4's clock has fallen {float(clock_stall_s):.2f} s behind nrd's in one stall "
                                        f"(bound {c.max_clock_stall_s:g} s): PX4 or its simulator stands still, or "
                                        "the link holds its messages back")))
        # tracking error (None / NaN: not applicable)
        if tracking_error_m is not None:
            e = float(tracking_error_m)
            if not math.isnan(e) and e > c.max_tracking_error_m:
                out.append(("tracking_error", f"tracking error {e:.3f} m exceeds {c.max_tracking_error_m:g} m"))
        # loop health: the setpoint stream PX4 sees (class docstring)
        out += self._loop_health(t)
        # battery
        batt = getattr(vehicle, "battery", None)
        pct = getattr(batt, "remaining_pct", None) if batt is not None else None
        if pct is not None and all_finite(pct) and float(pct) >= 0.0 and float(pct) < c.battery_low_pct:
            out.append(("battery_low", f"battery at {float(pct):g} %, below {c.battery_low_pct:g} %"))
        out.sort(key=lambda kr: -severity(ACTIONS[kr[0]]))  # stable: rule order among equals
        return out

    @staticmethod
    def _burst_note(ev: HeldValue) -> str:
        return f" ({ev.burst_reports} of them < {ev.burst_s:g} s after another: a burst)" if ev.burst_reports else ""

    @property
    def mode_lost_streak(self) -> int:
        """Pieces of evidence of an armed non-OFFBOARD mode so far (0 while OFFBOARD or disarmed)."""
        ev = self.mode_lost_evidence
        return len(ev.pieces) if ev.reports and ev.value else 0

    @staticmethod
    def pose_conflict(vehicle: Any) -> Optional[str]:
        """Why an attached pose source's stream cannot be trusted (its ``pose_conflict``), None if none says so."""
        sources = getattr(vehicle, "sources", None)
        for name, source in (sources.items() if isinstance(sources, dict) else ()):
            conflict = getattr(source, "pose_conflict", None)
            if isinstance(conflict, str) and conflict:
                return f"pose source {name}: {conflict}"
        return None

    def pose_problem(self, t: float, vehicle: Any) -> Optional[str]:
        """Why the pose cannot be flown on (None if it is fresh, at a sane rate and finite)."""
        c = self.config
        pose = getattr(vehicle, "pose", None)
        if pose is None:
            return "no pose received"
        age = float(vehicle.age("pose", t))
        if not age <= c.pose_timeout_s:
            return f"pose is {age * 1000.0:.1f} ms old (bound {c.pose_timeout_s * 1000.0:g} ms)"
        rate = float(vehicle.rate_hz("pose", t))
        if not rate >= c.min_pose_rate_hz:
            return f"pose arrives at {rate:.1f} Hz, below {c.min_pose_rate_hz:g} Hz"
        for name in ("pos_ned_m", "vel_ned_mps", "quat_wxyz"):
            values = getattr(pose, name, None)
            if values is not None and not all_finite(*values):
                return f"pose {name} is not finite: {list(values)}"
        return None

    def rc_switch_us(self, t: float, vehicle: Any) -> Optional[float]:
        """The offboard-switch channel (us) if RC is present and the channel valid, else None (``nrd serve``'s
        RC-switch start reads the same channel: nrd.service.rc_start)."""
        return self._rc_switch_us(t, vehicle)

    def _observe_rc(self, vehicle: Any) -> None:
        """Every RC_CHANNELS received since the last tick into :attr:`rc_low_evidence`, in order of arrival
        (``vehicle.rc_recent`` / ``rc_received``: each reading, so a forged one just after a real one hides nothing);
        a vehicle without them: its latest reading when it is new."""
        recent, received = getattr(vehicle, "rc_recent", None), getattr(vehicle, "rc_received", None)
        if recent is not None and isinstance(received, int):
            new = len(recent) if self._rc_seen is None else max(0, received - self._rc_seen)
            self._rc_seen = received
            if new == 0:  # the 100 Hz tick between two 20 Hz readings: nothing to copy
                return
            n = min(new, len(recent))
            readings = [recent[i][1] for i in range(len(recent) - n, len(recent))]
        else:
            rc = getattr(vehicle, "rc_channels", None)
            t_rc = getattr(rc, "t_recv", None)
            readings = [rc] if rc is not None and t_rc != self._rc_t else []
            self._rc_t = t_rc
        for rc in readings:
            us = self._switch_value(_rc_values(rc))
            self.rc_low_evidence.observe(float(getattr(rc, "t_recv", math.nan)),
                                         us is not None and us < self.config.rc_switch_threshold_us)

    def _switch_value(self, values: Optional[Sequence[Any]]) -> Optional[float]:
        """The offboard-switch channel's value (us) in ``values``, or None (absent, unused, invalid)."""
        i = self.config.rc_offboard_channel - 1
        if values is None or i >= len(values):
            return None
        v = values[i]
        if not all_finite(v) or float(v) <= 0.0 or float(v) >= _RC_UNUSED:
            return None
        return float(v)

    def _rc_switch_us(self, t: float, vehicle: Any) -> Optional[float]:
        """The offboard-switch channel (us) if RC is present and the channel valid, else None."""
        c = self.config
        rc = getattr(vehicle, "rc_channels", None)
        values = _rc_values(rc)
        if values is None or not float(vehicle.age("rc", t)) <= c.rc_timeout_s:
            return None
        i = c.rc_offboard_channel - 1
        if i >= len(values):
            return None
        v = values[i]
        if not all_finite(v) or float(v) <= 0.0 or float(v) >= _RC_UNUSED:
            return None
        return float(v)

    # --- preflight -----------------------------------------------------------------------------

    def preflight(self, t: float, vehicle: Any) -> list[str]:
        """Named reasons not to start flying (empty: go): heartbeat, pose, geofence, battery, RC."""
        c = self.config
        problems = []
        hb_age = float(vehicle.age("heartbeat", t))
        if not hb_age <= c.heartbeat_timeout_s:
            problems.append("link: no autopilot HEARTBEAT" if math.isinf(hb_age)
                            else f"link: autopilot HEARTBEAT {hb_age:.1f} s old")
        pose = self.pose_problem(t, vehicle)
        if pose is not None:
            problems.append(f"pose: {pose}")
        else:
            fence = c.fence_violation(vehicle.pose.pos_ned_m)
            if fence is not None:
                problems.append(f"geofence: the vehicle stands outside it: {fence}")
        conflict = self.pose_conflict(vehicle)
        if conflict is not None:
            problems.append(f"pose: {conflict}")
        batt = getattr(vehicle, "battery", None)
        pct = getattr(batt, "remaining_pct", None) if batt is not None else None
        if pct is not None and all_finite(pct) and 0.0 <= float(pct) < c.battery_low_pct:
            problems.append(f"battery: {float(pct):g} %, below {c.battery_low_pct:g} %")
        rc_us = self._rc_switch_us(t, vehicle)
        if rc_us is None and c.rc_required:
            problems.append(f"rc: required but no RC_CHANNELS (channel {c.rc_offboard_channel}) received")
        elif rc_us is not None and rc_us < c.rc_switch_threshold_us:
            problems.append(f"rc: offboard switch (channel {c.rc_offboard_channel}) is off ({rc_us:g} us)")
        return problems

    # --- commands --------------------------------------------------------------------------------

    def validate_command(self, command: Any) -> Optional[str]:
        """Why ``command`` must not be sent (None if it may).  Pure.

        Accepts the controller input [thrust_n, p, q, r] (a sequence or an object
        with ``.u``), SET_ATTITUDE_TARGET fields (a mapping with ``thrust``) or
        SET_POSITION_TARGET_LOCAL_NED fields (a mapping with ``x``/``vx``/``afx``).
        Every used number must be finite; thrust_n within ``thrust_range_n``,
        rates within ``rate_limits_radps``; normalized thrust within
        [``min_command_throttle``, 1]; |body rates| <= ``max_command_rate_radps``;
        type_mask must keep all three rates and the throttle (PX4 drops the rate
        path if a rate is ignored: PX4_MAVLINK.md); position setpoints inside the geofence.
        """
        if isinstance(command, Mapping):
            if "thrust" in command or any(str(k).startswith("body_") for k in command):
                return self._validate_attitude_target(command)
            if any(k in command for k in ("x", "vx", "afx")):
                return self._validate_position_target(command)
            return f"unknown command fields: {', '.join(sorted(map(str, command)))}"
        u = getattr(command, "u", command)
        try:
            values = [float(v) for v in u]
        except (TypeError, ValueError):
            return f"command is not a sequence of numbers: {command!r}"
        if len(values) != 4:
            return f"command must be [thrust_n, p, q, r], got {len(values)} values"
        names = ("thrust_n", "p", "q", "r")
        bad = [f"{n} = {v!r}" for n, v in zip(names, values) if not math.isfinite(v)]
        if bad:
            return "non-finite command: " + ", ".join(bad)
        lo, hi = self.thrust_range_n
        if not lo <= values[0] <= hi:
            return f"thrust {values[0]:.6g} N outside [{lo:g}, {hi:g}] N"
        for n, v, lim in zip(names[1:], values[1:], self.rate_limits_radps):
            if abs(v) > lim:
                return f"rate {n} = {v:.6g} rad/s outside +-{lim:g} rad/s"
        return None

    def _validate_attitude_target(self, f: Mapping[str, Any]) -> Optional[str]:
        c = self.config
        mask = int(f.get("type_mask", 0))
        if mask & _ATT_THROTTLE_IGNORE:
            return f"type_mask {mask} ignores the throttle: the vehicle would fall"
        for name, bit in (("body_roll_rate", _ATT_ROLL_RATE_IGNORE), ("body_pitch_rate", _ATT_PITCH_RATE_IGNORE),
                          ("body_yaw_rate", _ATT_YAW_RATE_IGNORE)):
            if mask & _ATT_ATTITUDE_IGNORE and mask & bit:
                return f"type_mask {mask} ignores {name}: PX4 then drops the whole rate setpoint (send all three)"
        thrust = f.get("thrust")
        if not all_finite(thrust):
            return f"non-finite thrust {thrust!r}"
        thrust = float(thrust)
        if not c.min_command_throttle <= thrust <= 1.0:
            return f"thrust {thrust:.6g} outside [{c.min_command_throttle:g}, 1] (normalized)"
        for name in ("body_roll_rate", "body_pitch_rate", "body_yaw_rate"):
            v = f.get(name, 0.0)
            if not all_finite(v):
                return f"non-finite {name} {v!r}"
            if abs(float(v)) > c.max_command_rate_radps:
                return f"{name} {float(v):.6g} rad/s outside +-{c.max_command_rate_radps:g} rad/s"
        for name in ("q", "thrust_body"):
            vals = f.get(name)
            if vals is not None and not all_finite(*vals):
                return f"non-finite {name} {list(vals)}"
        if not mask & _ATT_ATTITUDE_IGNORE:
            q = f.get("q")
            if q is None or len(q) != 4 or abs(math.sqrt(sum(float(v) ** 2 for v in q)) - 1.0) > 1e-3:
                return f"attitude is used (type_mask {mask}) but q {q!r} is not a unit quaternion"
        return None

    def _validate_position_target(self, f: Mapping[str, Any]) -> Optional[str]:
        mask = int(f.get("type_mask", 0))
        for name, bit in _POS_BITS:
            if mask & bit or name not in f:
                continue
            if not all_finite(f[name]):
                return f"non-finite {name} {f[name]!r} (not ignored by type_mask {mask})"
        if not mask & 7 and all(k in f for k in ("x", "y", "z")):
            fence = self.config.fence_violation((f["x"], f["y"], f["z"]))
            if fence is not None:
                return f"position setpoint outside the geofence: {fence}"
        return None

    # --- convenience -----------------------------------------------------------------------------

    @property
    def action(self) -> Optional[str]:
        """The action in force (None: fly on)."""
        return self.latched.action if self.latched is not None else None

    def summary(self) -> dict:
        """{'latched': event dict or None, 'events': [every latched event, in order],
        'first_of_each_kind': [first occurrence of every kind], 'overruns': total}."""
        return {"latched": self.latched.to_dict() if self.latched else None,
                "events": [e.to_dict() for e in self.events],
                "first_of_each_kind": [e.to_dict() for e in self.history],
                "overruns": self.overruns}
