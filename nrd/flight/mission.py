"""The mission: a pure state machine from link-up to disarmed, and the reference it flies.

Phases (PX4_MAVLINK.md "Entering OFFBOARD, arming, leaving"):

    WAIT_LINK    autopilot HEARTBEAT seen, target ids known
    WAIT_POSE    pose fresh and arriving at a sane rate; PX4 not UNINIT.  A vehicle that is already
                 armed or in the air (HEARTBEAT armed; EXTENDED_SYS_STATE landed_state not ON_GROUND)
                 is refused, nothing sent, unless ``takeover``: then nrd streams a hold at the pose it
                 found, switches to OFFBOARD, skips ARM, and flies from that hold
    STREAM       setpoints streamed for ``stream_before_offboard_s`` (PX4 needs a live
                 offboard signal before the switch; docs: > 2 Hz for >= 1 s)
    OFFBOARD     MAV_CMD_DO_SET_MODE (176, 1, 6, 0); wait for ACCEPTED and the mode
    ARM          MAV_CMD_COMPONENT_ARM_DISARM (400, 1); wait for ACCEPTED and armed
    TAKEOFF      minimum-jerk climb from the pose at arming to the trajectory's start
    SETTLE       hold the start
    TRACK        the trajectory (with its smooth ramp-in) for ``duration_s``
    RETURN       minimum-jerk back to the start
    DISARM       a stop or abort before take-off: MAV_CMD_COMPONENT_ARM_DISARM (400, 0), re-sent
                 like FORCE_DISARM's until a HEARTBEAT says disarmed (not confirmed: the mission fails)
    FORCE_DISARM the kill: MAV_CMD_COMPONENT_ARM_DISARM (400, 0, 21196), re-sent every
                 ``FORCE_DISARM_RESEND_S`` once refused or given up (``FORCE_DISARM_ACCEPTED_WAIT_S``
                 after an ACCEPTED: the HEARTBEAT is 1 Hz), until a HEARTBEAT received after it
                 says disarmed; DONE once that disarm is held over time (at most ``FORCE_DISARM_WAIT_S``):
                 the summary's ``disarmed`` is PX4's word, not a guess
    LAND         MAV_CMD_NAV_LAND (21); PX4 lands in place.  Left only once a HEARTBEAT confirms a
                 landing mode (AUTO.LAND; not PX4's failsafe AUTO.RTL, which climbs first) or the
                 vehicle is on the ground;
                 until then NAV_LAND is re-sent every ``LAND_RESEND_S`` once the last one is
                 answered or timed out (a link blackout loses them: nrd lands it itself once
                 the link is back)
    WAIT_LANDED  landed_state ON_GROUND, then disarm (400, 0) unless PX4 already did
    DONE

A PX4 restart (:mod:`nrd.telemetry.boot`) in LAND or WAIT_LANDED, where PX4 lands on its own and
the guard does not run, ends the mission as aborted (``autopilot_reboot``, an event), never a clean
landing (in the commanding phases the guard's ``autopilot_reboot`` does it); the landing path goes on
until PX4 confirms it (an exit never sends its safe command once: ``exit_safely`` lands through LAND,
NAV_LAND re-sent until PX4 confirms AUTO.LAND or the landing, and gives up only once the autopilot has
been silent for ``link_timeout_s``).

No flight-ending or landing-confirming decision rests on one message or a burst (issue #25): the armed bit
and the landed state count only as held over time (:mod:`nrd.telemetry.evidence`: the state cache's
``armed_evidence`` / ``landed_evidence``, PX4's 1 Hz HEARTBEAT; a test double without them is taken at its
latest word).  From TAKEOFF on, a disarm held over time (a kill switch, PX4's own failsafe, another system's
force disarm) in the commanding phases, or in LAND / WAIT_LANDED when it began before ON_GROUND was held,
is recorded (``disarmed_in_air``, an event) and ends the mission: outcome aborted, never a clean landing,
even when another abort (the tracking error of the fall) came first; nrd stops commanding (PX4_CONTROL).
A disarm reported but not yet held makes the commanding phases stream a hold where the vehicle is
(``disarm_suspected``, an event); an armed HEARTBEAT contradicts it and the mission resumes where it
paused (``disarm_contradicted``).  A landing is complete only when ON_GROUND and disarmed are both held and
the pose agrees: within :data:`LANDED_HEIGHT_TOL_M` of the height nrd armed at and slower than
:data:`LANDED_SPEED_MAX_MPS` (the height is not checked after a takeover: nrd never saw the ground).

The reference is one piecewise function of absolute time built when TAKEOFF
starts, so r(t + T) looks ahead across phase boundaries and the controller sees no
steps.  Its time is the mission clock (:mod:`nrd.flight.clock_hold`): the local clock,
held while the autopilot's clock stands still (a stalled PX4 SITL, whose physics stand
still with it), so the reference waits for the vehicle; :meth:`Mission.reference_time`
maps a local time onto it, the phases follow it, and each stall is an event
(``clock_stall``: start, end with the time held).  Safe paths (guard events, Ctrl-C / SIGTERM) end in LAND / WAIT_LANDED,
never in "stop streaming in the air", except where PX4 must take over (RC
override, lost autopilot).  Commands leave through the ``send_command`` callback;
the mission reads the vehicle state and command results, nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from nrd.flight.clock_hold import ClockHold
from nrd.link.mavlink_ids import FORCE_DISARM_MAGIC, MavCmd, MavResult, result_name
from nrd.link.px4_modes import BASE_MODE_CUSTOM, AutoSubMode, MainMode
from nrd.trajectories.base import RefSample, output_at
from nrd.trajectories.ramp import RampOut
from nrd.trajectories.transition import QuinticTransition
from nrd.trajectories.waypoints import WaypointTrajectory

__all__ = ["Phase", "MissionTimes", "MissionReference", "Mission", "already_flying", "on_ground"]

#: brake_land: the shortest stop, and the rest held after it before the landing, s
BRAKE_MIN_S = 0.5
_OFFBOARD = (float(BASE_MODE_CUSTOM), float(MainMode.OFFBOARD), 0.0)  # DO_SET_MODE params 1-3
_AUTO_LOITER = (float(BASE_MODE_CUSTOM), float(MainMode.AUTO), float(AutoSubMode.LOITER))


class Phase:
    WAIT_LINK = "wait_link"
    WAIT_POSE = "wait_pose"
    STREAM = "stream"
    OFFBOARD = "offboard"
    ARM = "arm"
    TAKEOFF = "takeoff"
    SETTLE = "settle"
    TRACK = "track"
    RETURN = "return"
    HOLD = "hold"
    LAND = "land"
    WAIT_LANDED = "wait_landed"
    PX4_CONTROL = "px4_control"
    FORCE_DISARM = "force_disarm"
    DISARM = "disarm"
    DONE = "done"

    AIRBORNE = {TAKEOFF, SETTLE, TRACK, RETURN, HOLD}
    STREAMING = {STREAM, OFFBOARD, ARM, TAKEOFF, SETTLE, TRACK, RETURN, HOLD}


@dataclass(frozen=True)
class MissionTimes:
    stream_before_offboard_s: float = 1.0
    takeoff_duration_s: float = 4.0
    settle_s: float = 2.0
    duration_s: float = 20.0
    return_duration_s: float = 4.0
    hold_before_land_s: float = 1.0
    command_timeout_s: float = 3.0
    land_timeout_s: float = 30.0
    link_timeout_s: float = 15.0
    pose_timeout_s: float = 10.0
    px4_control_exit_s: float = 5.0
    brake_decel_mps2: float = 4.0  #: brake_land's peak deceleration (MissionReference.brake_from)
    return_along_path: bool = False  #: RETURN slows along the trajectory to rest (RampOut) instead of flying to the start


class MissionReference:
    """r(t) over the whole flight: takeoff -> settle -> trajectory -> return, absolute times."""

    def __init__(self, traj, t_takeoff: float, start_pose_ned_m, start_yaw_rad: float, times: MissionTimes):
        self.traj = traj
        first = traj.sample(0.0)
        self.start_ned_m = np.array(first.pos_ned_m, dtype=float)
        self.start_yaw = float(first.yaw_rad)
        z3 = np.zeros(3)
        # SETTLE holds the start at rest: an un-ramped trajectory (ramp_s = 0) starts moving only when TRACK does
        self._settle = RefSample(self.start_ned_m.copy(), z3, z3, z3, z3, self.start_yaw, 0.0, 0.0)
        self._settle_output = _output_of(self._settle)
        self.t_takeoff = t_takeoff
        self.t_settle = t_takeoff + times.takeoff_duration_s
        self.t_track = self.t_settle + times.settle_s
        self.t_return = self.t_track + times.duration_s
        self.t_end = self.t_return + times.return_duration_s
        self._duration_s, self._return_s = times.duration_s, times.return_duration_s
        p0 = np.array(start_pose_ned_m, dtype=float)
        self.takeoff = WaypointTrajectory([0.0, times.takeoff_duration_s], np.vstack([p0, self.start_ned_m]),
                                          [start_yaw_rad, self.start_yaw], name="takeoff")
        end = traj.sample(times.duration_s)
        self.end_ned_m = np.array(end.pos_ned_m, dtype=float)
        # from the trajectory's state at the end of tracking (moving) to the start at rest: C2-continuous; or
        # (return_along_path) slowed to rest along the trajectory itself, C4 (nrd.trajectories.ramp.RampOut)
        if times.return_along_path:
            self.back = RampOut(traj, times.duration_s, times.return_duration_s, name="return")
        else:
            self.back = QuinticTransition(end, self.start_ned_m, end.yaw_rad + _shortest(self.start_yaw - end.yaw_rad),
                                          times.return_duration_s, name="return")
        self._hold: Optional[RefSample] = None
        self._hold_output = self._settle_output
        self._hold_from: float = math.inf
        #: bumped whenever the reference is changed at run time (tables of it must be rebuilt)
        self.version = 0

    def hold_from(self, t: float, pos_ned_m, yaw_rad: float) -> None:
        """From ``t`` on, the reference is a hold at ``pos_ned_m`` (safe path)."""
        z = np.zeros(3)
        self._hold = RefSample(np.array(pos_ned_m, dtype=float), z, z, z, z, float(yaw_rad), 0.0, 0.0)
        self._hold_output = _output_of(self._hold)
        self._hold_from = t
        self.version += 1

    def resume_after_hold(self, t: float) -> None:
        """End a hold set at ``_hold_from`` and go on from where it paused: every later phase moves by the time held."""
        if not math.isfinite(self._hold_from):
            return
        shift = max(0.0, t - self._hold_from)
        for name in ("t_takeoff", "t_settle", "t_track", "t_return", "t_end"):
            setattr(self, name, getattr(self, name) + shift)
        self._hold = None
        self._hold_output = self._settle_output
        self._hold_from = math.inf
        self.version += 1

    def defer_tracking(self) -> None:
        """SETTLE at the start until :meth:`start_tracking_at` says when tracking begins (a fleet's shared start:
        :mod:`nrd.fleet.coordinator`); TRACK, RETURN and the landing move out to infinity meanwhile."""
        self.t_track = self.t_return = self.t_end = math.inf
        self.version += 1

    def start_tracking_at(self, t: float) -> None:
        """Tracking begins at ``t`` (the reference's own time; not before the take-off ends), the return
        ``duration_s`` later and the landing ``return_duration_s`` after that, as the constructor lays them out."""
        self.t_track = max(float(t), self.t_settle)
        self.t_return = self.t_track + self._duration_s
        self.t_end = self.t_return + self._return_s
        self.version += 1

    def brake_from(self, t: float, decel_mps2: float) -> float:
        """From ``t`` on, slow to rest along the reference's own path (the segment flown at ``t``: take-off,
        trajectory or return) over T = max(0.5 s, 2.1875 |v0| / ``decel_mps2``) (:class:`RampOut`: its warp's
        peak deceleration along the path is 140/64 |v0| / T), covering |v0| T / 2, then hold there (a RETURN that
        ends 0.5 s after the stop, then the landing).  Returns T.  Along the path: vehicles flying one formation
        stop in step and on their own lanes (a straight stop along the velocity cuts a curve towards the
        neighbours).  Held or settling (at rest): the shortest stop, where it is."""
        seg, local = self._segment_at(t)
        v0 = float(np.linalg.norm(seg.sample(local).vel_ned_mps)) if seg is not None else 0.0
        duration = max(BRAKE_MIN_S, 140.0 / 64.0 * v0 / float(decel_mps2))
        if seg is None:
            now = self.sample(t)
            seg, local = QuinticTransition(now, now.pos_ned_m, now.yaw_rad, BRAKE_MIN_S, name="brake"), 0.0
        self.back = RampOut(seg, local, duration, name="brake")
        self._hold, self._hold_from, self._hold_output = None, math.inf, self._settle_output
        self.t_settle = min(self.t_settle, t)
        self.t_track = min(self.t_track, t)
        self.t_return = t
        self.t_end = t + duration + BRAKE_MIN_S
        self.version += 1
        return duration

    def _segment_at(self, t: float):
        """(the trajectory flown at ``t``, its own time there), or (None, 0) at rest (held, settling)."""
        if t >= self._hold_from:
            return None, 0.0
        if t < self.t_settle:
            return self.takeoff, max(0.0, t - self.t_takeoff)
        if t < self.t_track:
            return None, 0.0
        if t < self.t_return:
            return self.traj, t - self.t_track
        return self.back, t - self.t_return

    def return_from(self, t: float, duration_s: float) -> None:
        """From ``t`` on, fly back to the start (battery low) from the reference's state at t, then hold there."""
        now = self.sample(t)
        self.back = QuinticTransition(now, self.start_ned_m, now.yaw_rad + _shortest(self.start_yaw - now.yaw_rad),
                                      duration_s, name="return")
        self.t_return = t
        self.t_end = t + duration_s
        self.version += 1

    def sample(self, t: float) -> RefSample:
        if t >= self._hold_from:
            return self._hold
        if t < self.t_settle:
            return self.takeoff.sample(max(0.0, t - self.t_takeoff))
        if t < self.t_track:
            return self._settle
        if t < self.t_return:
            return self.traj.sample(t - self.t_track)
        return self.back.sample(t - self.t_return)

    def derivative_stack(self, t: float) -> np.ndarray:
        """:meth:`sample` at ``t`` as a (5, 4) stack (:meth:`RefSample.stack`'s layout): while tracking the
        trajectory's own ``derivative_stack`` where it has one (no RefSample made: nr-plus's reference table
        reads a row a tick, issue #27), else ``sample(t).stack()``; the same numbers either way."""
        if self.t_track <= t < self.t_return and t < self._hold_from:
            f = getattr(self.traj, "derivative_stack", None)
            if f is not None:
                return f(t - self.t_track)
        return self.sample(t).stack()

    def output_at(self, t: float) -> tuple[float, float, float, float]:
        """r(t) = (x, y, z, yaw): :meth:`sample`'s position and yaw without its derivative stack."""
        if t >= self._hold_from:
            return self._hold_output
        if t < self.t_settle:
            return output_at(self.takeoff, max(0.0, t - self.t_takeoff))
        if t < self.t_track:
            return self._settle_output
        if t < self.t_return:
            return output_at(self.traj, t - self.t_track)
        return output_at(self.back, t - self.t_return)

    def phase_at(self, t: float) -> str:
        if t < self.t_settle:
            return Phase.TAKEOFF
        if t < self.t_track:
            return Phase.SETTLE
        if t < self.t_return:
            return Phase.TRACK
        if t < self.t_end:
            return Phase.RETURN
        return Phase.LAND


def _output_of(s: RefSample) -> tuple[float, float, float, float]:
    p = s.pos_ned_m
    return (float(p[0]), float(p[1]), float(p[2]), float(s.yaw_rad))


def _shortest(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass
class Mission:
    """The phase machine.  ``step(t, vehicle)`` every tick; read ``phase``, ``reference``,
    ``streaming``, ``outcome``, ``abort_reason``."""

    traj: object
    times: MissionTimes
    send_command: Callable[..., object]  # (command_id, *params) -> handle with .result / .done / .failed_reason
    phase: str = Phase.WAIT_LINK
    reference: Optional[MissionReference] = None
    outcome: Optional[str] = None  # "completed" | "aborted"
    abort_reason: Optional[str] = None
    abort_action: Optional[str] = None
    events: list = field(default_factory=list)
    t_phase: float = 0.0
    _pending: object = None
    _started: Optional[float] = None
    _disarm_sent: bool = False
    _exit_requested: bool = False
    takeover: bool = False  # fly a vehicle found armed / in the air (from a hold where it is); False: refuse it
    _held: Optional[tuple] = None  # takeover: (pos, yaw) of the hold streamed before OFFBOARD
    disarmed_in_air_t: Optional[float] = None  # when PX4 was seen disarmed in the air (module docstring)
    _land_sent_t: float = -math.inf
    _reboots_at_arm: Optional[int] = None  # PX4 restarts already counted when the airborne phases began
    _disarm_sent_t: float = -math.inf
    _force_disarm: bool = False
    _land_resends: int = 0
    refused: Optional[str] = None  # a preflight refusal of the pose source's health (a configuration to fix)
    _ground_ned_m: Optional[tuple] = None  # the pose at arming: the ground a landing must come back to
    _suspect_since: Optional[float] = None  # a disarm reported, not yet held: the hold streamed since then
    _exit_safely: bool = False  # an exit_safely abort lands through LAND, giving up only once the link is gone
    clock: ClockHold = field(default_factory=ClockHold)  #: the mission clock the reference runs on
    #: a fleet's gates (nrd.fleet.coordinator; both False flying alone): ``hold_arm`` keeps the mission streaming
    #: on the ground (no OFFBOARD, no arming) until released; ``hold_track`` keeps it settling at the start after
    #: the take-off until :meth:`start_tracking_at` gives the shared start
    hold_arm: bool = False
    hold_track: bool = False

    # --- helpers -----------------------------------------------------------------------

    @property
    def streaming(self) -> bool:
        """Whether the companion streams setpoints this tick."""
        return self.phase in Phase.STREAMING

    @property
    def flying(self) -> bool:
        """Whether the setpoints this tick track the reference (airborne phases, and a takeover's hold while it
        switches to OFFBOARD), rather than idling on the ground."""
        return self.reference is not None and (self.phase in Phase.AIRBORNE or (
            self._held is not None and self.phase in (Phase.STREAM, Phase.OFFBOARD)))

    @property
    def finished(self) -> bool:
        return self.phase == Phase.DONE

    def reference_time(self, t: float) -> float:
        """The reference's time (the mission clock) at local time ``t``: ``t`` less the time held so far while the
        autopilot's clock stood still (:mod:`nrd.flight.clock_hold`); ``t`` itself while nothing was held."""
        return self.clock.reference_time(t)

    def _clock_step(self, t: float, vehicle) -> None:
        """The mission clock's tick: stepped in the airborne phases, with the autopilot's lag from the state cache
        (``vehicle.autopilot_clock``: its stamps; none, no lag) and its clock's rate (``vehicle.autopilot_rate()``:
        TIMESYNC's skew; none, 1); its stalls go to :attr:`events`."""
        clock = self.clock
        if self.phase in Phase.AIRBORNE:
            ac = getattr(vehicle, "autopilot_clock", None)
            rate = getattr(vehicle, "autopilot_rate", None)
            clock.step(t, ac.lag_s(t) if ac is not None else 0.0, rate() if callable(rate) else 1.0)
        else:
            clock.finish()
        if clock.events:
            for t_ev, what, fields in clock.events:
                note = ("PX4's clock stands still or runs slow: the reference waits for it" if what == "start" else
                        f"reference held {fields['held_s']:.3f} s (PX4's clock at most {fields['max_lag_s']:.3f} s "
                        "behind nrd's)")
                self.events.append((t_ev, "clock_stall", {"what": what, **fields}, note))
            clock.events.clear()

    def _go(self, t: float, phase: str, note: str = "") -> None:
        self.events.append((t, "phase", phase, note))
        self.phase = phase
        self.t_phase = t
        self._pending = None

    def _fail(self, t: float, reason: str, action: str = "abort_land") -> None:
        """Abort with ``reason``; the safe path depends on where we are."""
        if self.outcome is None:
            self.outcome = "aborted"
            self.abort_reason = reason
            self.abort_action = action
            self.events.append((t, "abort", action, reason))

    def _command_done(self, t: float, what: str) -> Optional[bool]:
        """True accepted, False refused/failed (abort recorded), None still waiting."""
        h = self._pending
        if h is None:
            return None
        result = getattr(h, "result", None)
        if result is not None and result != MavResult.IN_PROGRESS:
            if result == MavResult.ACCEPTED:
                return True
            self._fail(t, f"PX4 refused {what}: {result_name(result)}", "exit")
            return False
        if getattr(h, "done", False) or t - self.t_phase > self.times.command_timeout_s:
            reason = getattr(h, "failed_reason", None) or f"no COMMAND_ACK within {self.times.command_timeout_s:g} s"
            self._fail(t, f"{what}: {reason}", "exit")
            return False
        return None

    # --- external requests ----------------------------------------------------------------

    def start_tracking_at(self, t: float) -> None:
        """Release ``hold_track``: tracking starts at local time ``t`` (on the mission clock: ``reference_time(t)``)."""
        self.hold_track = False
        if self.reference is not None:
            self.reference.start_tracking_at(self.reference_time(t))
            self.events.append((t, "fleet", "start_tracking", f"tracking starts at {t:.3f} s"))

    def request_stop(self, t: float, reason: str) -> None:
        """Ctrl-C / SIGTERM: the safe path (hold, land, disarm); on the ground just finish."""
        self._fail(t, reason, "hold_land")
        self._abort_now(t, None)

    def guard_event(self, t: float, event, vehicle) -> None:
        """Apply a GuardEvent (kind, reason, action) from nrd.flight.guard."""
        self._fail(t, f"{event.kind}: {event.reason}", event.action)
        self._abort_now(t, vehicle, event.action)

    def _abort_now(self, t: float, vehicle, action: Optional[str] = None) -> None:
        action = action or self.abort_action
        airborne = self.phase in Phase.AIRBORNE or self.flying  # a takeover is in the air before it is in OFFBOARD
        if action == "force_disarm":
            if self.phase != Phase.FORCE_DISARM:
                self._go(t, Phase.FORCE_DISARM, "force disarm sent")
            self._force_disarm = True
            self._send_disarm(t)
            return
        if action == "stop_commanding":
            self._go(t, Phase.PX4_CONTROL, f"{(self.abort_reason or 'stop commanding').split(':')[0]}: PX4 in control")
            return
        if action == "exit_safely":
            if airborne:  # NAV_LAND re-sent until PX4 confirms it, as every landing (module docstring)
                self._exit_safely = True
                self._land(t)
                return
            self._go(t, Phase.DONE, "autopilot lost")
            return
        if not airborne:
            if self.phase in (Phase.LAND, Phase.WAIT_LANDED, Phase.PX4_CONTROL, Phase.DISARM, Phase.FORCE_DISARM):
                return
            if self.phase in (Phase.OFFBOARD, Phase.ARM):  # may be armed on the ground: disarm, confirmed
                self._go(t, Phase.DISARM, "not airborne: disarming on the ground")
                self._force_disarm = False
                self._send_disarm(t)
                return
            self._go(t, Phase.DONE, "not airborne: nothing to land")
            return
        pose = vehicle.pose if vehicle is not None else None
        tau = self.reference_time(t)  # the reference's own clock (held while the autopilot's stalled)
        if action == "return_land" and self.reference is not None and pose is not None:
            self.reference.return_from(tau, self.times.return_duration_s)
            self._go(t, Phase.RETURN, "battery low: returning")
            return
        if action == "px4_hold_land":
            self._pending = self.send_command(MavCmd.DO_SET_MODE, *_AUTO_LOITER)  # AUTO.LOITER: PX4 holds on its own estimate
            self._go(t, Phase.HOLD, "PX4 holds on its own estimate")
            return
        if action == "brake_land" and self.reference is not None and pose is not None:
            took = self.reference.brake_from(tau, self.times.brake_decel_mps2)
            self._go(t, Phase.RETURN, f"braking to a stop in {took:.2f} s, then landing")
            return
        if action in ("abort_land", "brake_land"):
            self._land(t)
            return
        # hold_land (signals): hold where we are briefly, then land
        if self.reference is not None and pose is not None:
            self.reference.hold_from(tau, pose.pos_ned_m, _yaw(pose))
        self._go(t, Phase.HOLD, "holding before landing")

    def _send_disarm(self, t: float) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM(0, 21196 if forced else 0): PX4 takes the forced one in the air too."""
        self._disarm_sent_t = t
        self._pending = self.send_command(MavCmd.COMPONENT_ARM_DISARM, 0.0,
                                          float(FORCE_DISARM_MAGIC) if self._force_disarm else 0.0)

    def _land(self, t: float) -> None:
        self._go(t, Phase.LAND)
        self._send_land(t)

    def _send_land(self, t: float) -> None:
        self._land_sent_t = t
        self._pending = self.send_command(MavCmd.NAV_LAND, 0.0, 0.0, 0.0, float("nan"), float("nan"), float("nan"), float("nan"))

    # --- the tick ----------------------------------------------------------------------------

    def step(self, t: float, vehicle) -> None:
        ph = self.phase
        tm = self.times
        if ph in _AFTER_ARMING:
            reboots = _reboots(vehicle)
            if self._reboots_at_arm is None:
                self._reboots_at_arm = reboots
            elif reboots > self._reboots_at_arm and (ph in (Phase.LAND, Phase.WAIT_LANDED) or self.outcome is not None):
                self._on_reboot(t, vehicle)  # earlier phases: the guard's autopilot_reboot (it runs until an abort)
                ph = self.phase
        if self.disarmed_in_air_t is None and ph in _AFTER_ARMING:
            if _disarm_held(vehicle, t) and (ph in _COMMANDING or _in_air_at_disarm(vehicle)):
                self._on_disarmed_in_air(t, vehicle)
                ph = self.phase
            elif ph in _COMMANDING and ph != Phase.HOLD:  # HOLD holds already (and lands): nothing to pause
                self._suspect_disarm(t, vehicle)
        if self.clock.started:
            self._clock_step(t, vehicle)
        if ph == Phase.WAIT_LINK:
            if self._started is None:
                self._started = t
            if getattr(vehicle, "target_system", None) is not None and vehicle.age("heartbeat") < 3.0:
                self._go(t, Phase.WAIT_POSE)
            elif t - self._started > tm.link_timeout_s:
                self._fail(t, f"no autopilot HEARTBEAT within {tm.link_timeout_s:g} s: check --connect", "exit")
                self._go(t, Phase.DONE)
        elif ph == Phase.WAIT_POSE:
            hb = vehicle.heartbeat
            # PX4 reports UNINIT until its preflight checks pass (and in OFFBOARD without a signal)
            ready = hb is not None and (hb.system_status != 0 or hb.mode_name == "OFFBOARD")
            health = getattr(vehicle, "pose_health", None)
            if vehicle.pose is not None and vehicle.age("pose") < 0.1 and vehicle.rate_hz("pose") >= 20.0 and ready \
                    and (health is None or health.ready(t, vehicle)):
                found = already_flying(vehicle)
                problems = health.preflight(t, vehicle) if health is not None else []
                if problems:  # the mocap's rate band, frame self-test or a PX4 that does not fuse it: nothing sent
                    self.refused = "; ".join(problems)
                    self._fail(t, f"preflight: {self.refused}", "exit")
                    self._go(t, Phase.DONE)
                elif found is None:
                    self._go(t, Phase.STREAM)
                elif self._refuse_or_take_over(t, vehicle, found):
                    self._go(t, Phase.STREAM, f"takeover: the vehicle is {found}; holding where it is")
            elif t - self.t_phase > tm.pose_timeout_s:
                why = "no pose" if vehicle.pose is None else (
                    f"pose at {vehicle.rate_hz('pose'):.0f} Hz, {vehicle.age('pose') * 1000:.0f} ms old" if ready else
                    "PX4 not ready (system_status UNINIT)")
                self._fail(t, f"preflight: {why} after {tm.pose_timeout_s:g} s", "exit")
                self._go(t, Phase.DONE)
        elif ph == Phase.STREAM:
            found = already_flying(vehicle) if self._held is None else None
            if found is not None and not self._refuse_or_take_over(t, vehicle, found):
                pass  # armed or launched by someone else while nrd streamed: refused, nothing was commanded
            elif t - self.t_phase >= tm.stream_before_offboard_s and not self.hold_arm:
                self._go(t, Phase.OFFBOARD)
                self._pending = self.send_command(MavCmd.DO_SET_MODE, *_OFFBOARD)
        elif ph == Phase.OFFBOARD:
            ok = self._command_done(t, "the switch to OFFBOARD")
            if ok is False:
                self._go(t, Phase.DONE)
            elif ok and vehicle.heartbeat is not None and vehicle.heartbeat.mode_name == "OFFBOARD":
                if self._held is not None and vehicle.heartbeat.armed:  # takeover: fly on from the hold
                    self.reference = MissionReference(self.traj, t, self._held[0], self._held[1], tm)
                    if self.hold_track:
                        self.reference.defer_tracking()
                    self.clock.start(t)
                    self._go(t, Phase.TAKEOFF, "takeover: already armed, flying from the hold")
                else:
                    self._held = None
                    self.reference = None
                    self._go(t, Phase.ARM)
                    self._pending = self.send_command(MavCmd.COMPONENT_ARM_DISARM, 1.0, 0.0)
        elif ph == Phase.ARM:
            ok = self._command_done(t, "arming")
            if ok is False:
                self._go(t, Phase.DONE)
            elif ok and vehicle.heartbeat is not None and vehicle.heartbeat.armed:
                pose = vehicle.pose
                self._ground_ned_m = tuple(float(v) for v in pose.pos_ned_m)
                self.reference = MissionReference(self.traj, t, pose.pos_ned_m, _yaw(pose), tm)
                if self.hold_track:
                    self.reference.defer_tracking()
                self.clock.start(t)
                self._go(t, Phase.TAKEOFF)
        elif ph in (Phase.TAKEOFF, Phase.SETTLE, Phase.TRACK, Phase.RETURN):
            want = self.reference.phase_at(self.clock.tau)
            if self._suspect_since is not None:
                pass  # holding while a disarm is unconfirmed: no phase moves on
            elif want == Phase.LAND:
                self._land(t)
            elif want != ph:
                self._go(t, want)
        elif ph == Phase.HOLD:
            if t - self.t_phase >= tm.hold_before_land_s:
                self._land(t)
        elif ph == Phase.LAND:
            hb = vehicle.heartbeat
            if self._exit_safely and self._autopilot_gone(t, vehicle):
                return
            if (hb is not None and hb.mode_name in _LANDING_MODES) or self._landed(t, vehicle):
                self._go(t, Phase.WAIT_LANDED, f"PX4 in {hb.mode_name if hb is not None else '?'}")
            elif t - self.t_phase > tm.land_timeout_s:
                self._fail(t, f"PX4 never confirmed a landing mode within {tm.land_timeout_s:g} s", "exit")
                self._go(t, Phase.WAIT_LANDED, "no landing mode confirmed: waiting for PX4")
            elif _answered(self._pending) and t - self._land_sent_t >= LAND_RESEND_S:
                self._land_resends += 1
                mode = hb.mode_name if hb is not None else "no HEARTBEAT"
                self.events.append((t, "resend", "NAV_LAND", f"attempt {self._land_resends + 1}: PX4 in {mode}"))
                self._send_land(t)
        elif ph == Phase.WAIT_LANDED:
            if self._exit_safely and self._autopilot_gone(t, vehicle):
                return
            landed = self._landed(t, vehicle)
            if landed and _disarm_held(vehicle, t):
                if self.outcome is None:
                    self.outcome = "completed"
                self._go(t, Phase.DONE, "landed and disarmed")
            elif landed and vehicle.heartbeat is not None and vehicle.heartbeat.armed and \
                    _answered(self._pending if self._disarm_sent else None) and \
                    t - self._disarm_sent_t >= LAND_RESEND_S:  # on the ground and still armed: (re-)send the disarm
                if self._disarm_sent:
                    self.events.append((t, "resend", "DISARM", "on the ground, still armed"))
                self._disarm_sent = True
                self._disarm_sent_t = t
                self._pending = self.send_command(MavCmd.COMPONENT_ARM_DISARM, 0.0, 0.0)
            elif t - self.t_phase > tm.land_timeout_s:
                self._fail(t, f"not landed within {tm.land_timeout_s:g} s", "exit")
                self._go(t, Phase.DONE)
        elif ph in (Phase.FORCE_DISARM, Phase.DISARM):
            hb = vehicle.heartbeat
            what = "force disarm" if ph == Phase.FORCE_DISARM else "disarm on the ground"
            seen = hb is not None and not hb.armed and getattr(hb, "t_recv", t) > self.t_phase
            if seen and _disarm_held(vehicle, t):  # a disarmed HEARTBEAT since the command, and the disarm held
                self._go(t, Phase.DONE, f"{what} confirmed by a HEARTBEAT")
            elif t - self.t_phase > FORCE_DISARM_WAIT_S:
                if ph == Phase.DISARM:
                    self._fail(t, f"the disarm on the ground was not confirmed within {FORCE_DISARM_WAIT_S:g} s",
                               "exit")
                self._go(t, Phase.DONE, f"{what} not confirmed by a HEARTBEAT within {FORCE_DISARM_WAIT_S:g} s"
                                        + (" (reported, not held over time)" if seen else ""))
            elif not seen and _answered(self._pending) and t - self._disarm_sent_t >= (
                    FORCE_DISARM_ACCEPTED_WAIT_S if getattr(self._pending, "result", None) == MavResult.ACCEPTED
                    else FORCE_DISARM_RESEND_S):
                self.events.append((t, "resend", "FORCE_DISARM" if self._force_disarm else "DISARM",
                                    "no disarmed HEARTBEAT yet"))
                self._send_disarm(t)
        elif ph == Phase.PX4_CONTROL:
            if _disarm_held(vehicle, t) and _landed_held(vehicle, t):
                self._go(t, Phase.DONE, "PX4 landed and disarmed")
            elif t - self.t_phase > tm.px4_control_exit_s:
                self._go(t, Phase.DONE, "left PX4 in control")


    def _suspect_disarm(self, t: float, vehicle) -> None:
        """A disarm reported but not held (module docstring): hold where the vehicle is until it is held or an
        armed HEARTBEAT contradicts it; then resume the mission where it paused."""
        suspected = _disarm_suspected(vehicle, t)
        if suspected and self._suspect_since is None:
            self._suspect_since = t
            pose = vehicle.pose
            if self.reference is not None and pose is not None:
                self.reference.hold_from(self.reference_time(t), pose.pos_ned_m, _yaw(pose))
            ev = getattr(vehicle, "armed_evidence", None)
            seen = ev.describe() if ev is not None else "one HEARTBEAT"
            self.events.append((t, "disarm_suspected", seen, "a HEARTBEAT says disarmed, not yet held over time: "
                                                            "holding where the vehicle is"))
        elif not suspected and self._suspect_since is not None:
            held_s = t - self._suspect_since
            self._suspect_since = None
            if self.reference is not None:
                self.reference.resume_after_hold(self.reference_time(t))
            self.events.append((t, "disarm_contradicted", f"{held_s:.2f} s",
                                "an armed HEARTBEAT contradicts the disarm: the mission resumes"))

    def _landed(self, t: float, vehicle) -> bool:
        """ON_GROUND held over time and the pose agrees: near the ground nrd armed at, at rest (module docstring)."""
        if not _landed_held(vehicle, t):
            return False
        pose = vehicle.pose
        if pose is None or getattr(vehicle, "age", None) is None or not vehicle.age("pose") <= LANDED_POSE_MAX_AGE_S:
            return False
        v = pose.vel_ned_mps if getattr(pose, "vel_ned_mps", None) is not None else (0.0, 0.0, 0.0)
        if math.sqrt(sum(float(x) ** 2 for x in v)) > LANDED_SPEED_MAX_MPS:
            return False
        return self._ground_ned_m is None or abs(float(pose.pos_ned_m[2]) - self._ground_ned_m[2]) <= LANDED_HEIGHT_TOL_M

    def _autopilot_gone(self, t: float, vehicle) -> bool:
        """After an exit_safely abort: the autopilot silent for ``link_timeout_s`` ends the landing path (DONE)."""
        age = float(vehicle.age("heartbeat"))
        if age <= self.times.link_timeout_s:
            return False
        self._go(t, Phase.DONE, f"autopilot silent for {age:.1f} s: NAV_LAND sent {self._land_resends + 1} times, "
                                "never confirmed")
        return True

    def _on_reboot(self, t: float, vehicle) -> None:
        """PX4 restarted after nrd armed (the guard covers the commanding phases; this, LAND and WAIT_LANDED too,
        where PX4 lands on its own and the guard does not run): recorded, and never a clean landing."""
        r = vehicle.boot.reboots[-1]
        self._reboots_at_arm = _reboots(vehicle)
        why = f"autopilot_reboot: {r.detail}"
        self.events.append((t, "autopilot_reboot", r.detail, f"in {self.phase}"))
        if self.outcome is None:
            self._fail(t, why, "exit_safely")
        else:
            self.abort_reason = f"{self.abort_reason}; then {why}"
        self._exit_safely = True  # LAND / WAIT_LANDED go on until PX4 confirms the landing (module docstring)

    def _on_disarmed_in_air(self, t: float, vehicle) -> None:
        self.disarmed_in_air_t = t
        self._suspect_since = None
        mode = vehicle.heartbeat.mode_name
        why = f"PX4 disarmed in the air (mode {mode}): a kill switch, a PX4 failsafe or another system's disarm"
        self.events.append((t, "disarmed_in_air", mode, why))
        if self.outcome is None:
            self._fail(t, why, "stop_commanding")
        else:  # another abort came first (the fall's tracking error): the record says both
            self.abort_reason = f"{self.abort_reason}; then {why}"
        if self.phase != Phase.PX4_CONTROL:
            self._go(t, Phase.PX4_CONTROL, "disarmed in the air: nothing left to command")

    def _refuse_or_take_over(self, t: float, vehicle, found: str) -> bool:
        """A vehicle found armed / in the air: False after refusing it (mission over, nothing sent); True after
        setting up the takeover hold at the pose found (the reference holds it until OFFBOARD is confirmed)."""
        mode = vehicle.heartbeat.mode_name if vehicle.heartbeat is not None else "unknown"
        if not self.takeover:
            self._fail(t, f"preflight: the vehicle is already {found} (mode {mode}); nrd flies only a vehicle it "
                          "arms itself: land and disarm it first, or pass --takeover (mission.takeover: true) to "
                          "start by holding where it is", "exit")
            self._go(t, Phase.DONE, "refused: vehicle already flying")
            return False
        pose = vehicle.pose
        self._held = (np.array(pose.pos_ned_m, dtype=float), _yaw(pose))
        # a hold for as long as the switch takes: the take-off part starts only when it is re-built at OFFBOARD
        self.reference = MissionReference(self.traj, t + _HOLD_UNTIL_OFFBOARD_S, self._held[0], self._held[1],
                                          self.times)
        self.events.append((t, "takeover", found, f"mode {mode}"))
        return True


#: the takeover hold's reference is built with its take-off this far ahead (replaced when OFFBOARD is confirmed)
_HOLD_UNTIL_OFFBOARD_S = 3600.0


#: the HEARTBEAT mode that confirms NAV_LAND.  Not AUTO.RTL (PX4's offboard-loss failsafe): it climbs to
#: RTL_RETURN_ALT (30 m by default) before it lands, which indoors is the ceiling: nrd lands in place itself.
_LANDING_MODES = frozenset({"AUTO.LAND"})
#: a force disarm is re-sent this often (s) until a HEARTBEAT says disarmed, for at most FORCE_DISARM_WAIT_S
FORCE_DISARM_RESEND_S = 0.2
FORCE_DISARM_WAIT_S = 3.0
#: after an ACCEPTED answer the HEARTBEAT (1 Hz) gets this long to say disarmed before the next send, s
FORCE_DISARM_ACCEPTED_WAIT_S = 1.5
#: NAV_LAND re-sent this often (s) while no landing mode is confirmed and the last one is answered or timed out
LAND_RESEND_S = 1.0


def _answered(handle) -> bool:
    """A command handle that is finished: acknowledged (any final result), refused, or given up by the session."""
    if handle is None:
        return True
    result = getattr(handle, "result", None)
    return bool(getattr(handle, "done", False)) or (result is not None and result != MavResult.IN_PROGRESS)


#: phases after nrd armed (or took over): a disarm in the air there is not nrd's doing
_AFTER_ARMING = frozenset({Phase.TAKEOFF, Phase.SETTLE, Phase.TRACK, Phase.RETURN, Phase.HOLD, Phase.LAND,
                           Phase.WAIT_LANDED})


def _reboots(vehicle) -> int:
    """PX4 restarts the state cache has seen (nrd.telemetry.boot); 0 without a boot clock."""
    boot = getattr(vehicle, "boot", None)
    return len(getattr(boot, "reboots", ()) or ())


#: the phases nrd commands in after arming (a disarm there is never nrd's doing; a suspected one holds)
_COMMANDING = frozenset({Phase.TAKEOFF, Phase.SETTLE, Phase.TRACK, Phase.RETURN, Phase.HOLD})
#: a landing's pose: this close to the height nrd armed at (m), slower than this (m/s), no older than this (s).
#: PX4's land detector reports ON_GROUND at rest on the ground (reference recording, sections 6-7)
LANDED_HEIGHT_TOL_M = 0.3
LANDED_SPEED_MAX_MPS = 0.3
LANDED_POSE_MAX_AGE_S = 0.5


def _disarm_held(vehicle, t: float) -> bool:
    """Disarmed, held over time (``vehicle.armed_evidence``); a vehicle without evidence: its latest HEARTBEAT."""
    ev = getattr(vehicle, "armed_evidence", None)
    if ev is None:
        hb = vehicle.heartbeat
        return hb is not None and not hb.armed
    return ev.held(False, t=t)


def _disarm_suspected(vehicle, t: float) -> bool:
    """The latest HEARTBEAT says disarmed but that is not held yet (never without evidence)."""
    ev = getattr(vehicle, "armed_evidence", None)
    return ev is not None and ev.suspected(False, t=t)


def _landed_held(vehicle, t: float) -> bool:
    """ON_GROUND, held over time (``vehicle.landed_evidence``); a vehicle without evidence: its latest landed state."""
    ev = getattr(vehicle, "landed_evidence", None)
    return on_ground(vehicle) if ev is None else ev.held(True, t=t)


def _in_air_at_disarm(vehicle) -> bool:
    """The disarm began before a landing was held: PX4 disarms by itself only after ON_GROUND (COM_DISARM_LAND 2 s),
    while a force disarm in the air turns landed_state ON_GROUND 0.42 s after it, before the impact (reference
    recording section 8).  A vehicle without evidence: landed_state says IN_AIR."""
    armed, landed = getattr(vehicle, "armed_evidence", None), getattr(vehicle, "landed_evidence", None)
    if armed is None or landed is None:
        ls = vehicle.landed_state
        return ls is not None and getattr(ls, "name", None) == "IN_AIR"
    return not landed.held(True, t=armed.since_t)


def already_flying(vehicle) -> Optional[str]:
    """Why the vehicle counts as flying already (HEARTBEAT armed, or landed_state IN_AIR / TAKEOFF / LANDING), or
    None: on the ground and disarmed (or landed_state unknown and disarmed)."""
    hb = vehicle.heartbeat
    ls = vehicle.landed_state
    in_air = ls is not None and getattr(ls, "name", None) in ("IN_AIR", "TAKEOFF", "LANDING")
    if hb is not None and hb.armed:
        return "armed" + (f" and {ls.name.lower().replace('_', ' ')}" if in_air else "")
    if in_air:
        return f"{ls.name.lower().replace('_', ' ')} (disarmed)"
    return None


def on_ground(vehicle) -> bool:
    """Whether the vehicle says it is on the ground: EXTENDED_SYS_STATE.landed_state == MAV_LANDED_STATE_ON_GROUND (1)."""
    ls = vehicle.landed_state
    return ls is not None and bool(ls.on_ground)


def _yaw(pose) -> float:
    from nrd.core.frames import euler_from_quat

    return euler_from_quat(pose.quat_wxyz)[2]
