"""PX4's commander as a pure state machine: arming, modes, offboard signal, failsafe, land detector.

Every rule and timing comes from ../shared/notes/PX4_MAVLINK.md and the recording
of real PX4 SITL in tests/data/px4_reference/ (README sections quoted as "rec. §N").
Time is passed in (PX4 boot seconds); nothing here reads a clock or does I/O.
Outputs are plain events (:class:`Ack`, :class:`Text`) collected in ``outbox``;
the simulator encodes them as COMMAND_ACK / STATUSTEXT.

Rules implemented
-----------------
* Boot into AUTO.LOITER, disarmed, ON_GROUND; system_status UNINIT until
  ``boot_standby_s`` (rec. §1: STANDBY at 4.3-5.3 s), then STANDBY.
* Offboard signal: every accepted SET_ATTITUDE_TARGET / SET_POSITION_TARGET_LOCAL_NED
  (see :mod:`sitl_mock.setpoints` for which are accepted) refreshes it, in any
  mode; it is fresh while younger than COM_OF_LOSS_T (1.0 s).
* ARM (400, p1=1): TEMPORARILY_REJECTED + "Arming denied: Resolve system health
  failures first" while UNINIT (rec. §3) and in OFFBOARD without a fresh signal
  (rec. §4b); else ACCEPTED + "Armed by external command" (force 21196 still runs
  these checks from MAVLink).
* DISARM (400, p1=0): in the air TEMPORARILY_REJECTED + "Disarming denied: not
  landed" unless p2 = 21196 (rec. §8); else ACCEPTED + "Disarmed by external command".
* DO_SET_MODE (176): OFFBOARD accepted while disarmed even without a signal
  (rec. §4a); armed it needs a fresh signal (PX4_MAVLINK.md); AUTO.*, POSCTL
  accepted; manual modes need RC.
* NAV_LAND (21): ACCEPTED + "Landing at current position", AUTO.LAND (rec. §7).
* Offboard loss while armed: failsafe ``failsafe_delay_s`` after the signal is
  stale (rec. §6: "Failsafe activated" 1.10 s after the last setpoint), mode
  change ``failsafe_mode_delay_s`` later (AUTO.RTL at 1.19 s), status CRITICAL;
  valid setpoints again -> back to OFFBOARD by itself ``offboard_resume_s``
  later (rec. §7b: 0.11 s).
* Land detector: lift-off while armed -> IN_AIR + "Takeoff detected" (rec. §5);
  resting on the floor for ``land_detect_s`` -> ON_GROUND + "Landing detected"
  (rec. §7: touchdown 5.1 s, detected 7.0 s); disarm COM_DISARM_LAND after it
  (+ "Disarmed by landing"); disarmed in the air -> ON_GROUND after
  ``disarmed_on_ground_s`` (rec. §8: 0.42 s); armed but never taken off ->
  "Disarmed by auto preflight disarming" COM_DISARM_PRFLT + ``preflight_extra_s``
  after arming (rec. §3: 11.1 s).
* After a landing disarm the mode returns to the user's last selected mode (rec. §6, §7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from nrd.core.config import bounded, one_of
from nrd.link.mavlink_ids import FORCE_DISARM_MAGIC, MavCmd, MavResult
from nrd.link.px4_modes import (
    BASE_MODE_ARMED,
    BASE_MODE_AUTO,
    BASE_MODE_CUSTOM,
    BASE_MODE_GUIDED,
    BASE_MODE_MANUAL,
    BASE_MODE_STABILIZE,
    AutoSubMode,
    MainMode,
    custom_mode,
)
from sitl_mock.px4.params import Px4Params

__all__ = [
    "CommanderParams",
    "Ack",
    "Text",
    "Commander",
    "LANDED",
    "MAV_STATE",
]

#: MAV_LANDED_STATE (EXTENDED_SYS_STATE.landed_state)
LANDED = {"UNDEFINED": 0, "ON_GROUND": 1, "IN_AIR": 2, "TAKEOFF": 3, "LANDING": 4}
_ON_GROUND, _IN_AIR, _LANDING = LANDED["ON_GROUND"], LANDED["IN_AIR"], LANDED["LANDING"]
#: MAV_STATE (HEARTBEAT.system_status)
MAV_STATE = {"UNINIT": 0, "STANDBY": 3, "ACTIVE": 4, "CRITICAL": 5}

# MAV_SEVERITY
SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6

ARMING_DENIED = "Arming denied: Resolve system health failures first\t"

OFFBOARD = (int(MainMode.OFFBOARD), 0)
LOITER = (int(MainMode.AUTO), int(AutoSubMode.LOITER))
LAND = (int(MainMode.AUTO), int(AutoSubMode.LAND))
RTL = (int(MainMode.AUTO), int(AutoSubMode.RTL))
TAKEOFF = (int(MainMode.AUTO), int(AutoSubMode.TAKEOFF))
POSCTL = (int(MainMode.POSCTL), 0)
_MANUAL_MODES = {int(MainMode.MANUAL), int(MainMode.ALTCTL), int(MainMode.STABILIZED), int(MainMode.ACRO)}
_AUTO_SUBS = {int(s) for s in AutoSubMode if s not in (AutoSubMode.READY, AutoSubMode.MISSION)}

_LOSS_ACTIONS = ("rtl", "land", "hold", "position", "disarm", "terminate")


@dataclass(frozen=True)
class CommanderParams:
    """Recorded timings and the no-RC offboard-loss action (YAML section ``commander``).

    The PX4 parameters themselves (COM_OF_LOSS_T, COM_DISARM_LAND, COM_DISARM_PRFLT)
    come from the one parameter store, :class:`sitl_mock.px4.params.Px4Params`.
    """

    offboard_loss_action: str = one_of("rtl", _LOSS_ACTIONS, doc="recorded with no RC: AUTO.RTL (COM_OBL_RC_ACT)")
    boot_standby_s: float = bounded(4.5, 0.0, 60.0, unit="s", doc="rec. §1: UNINIT -> STANDBY at 4.3-5.3 s")
    failsafe_delay_s: float = bounded(0.1, 0.0, 5.0, unit="s", doc="rec. §6: text 1.10 s after last setpoint")
    failsafe_mode_delay_s: float = bounded(0.09, 0.0, 5.0, unit="s", doc="rec. §6: AUTO.RTL at 1.19 s")
    offboard_resume_s: float = bounded(0.1, 0.0, 5.0, unit="s", doc="rec. §7b: back to OFFBOARD 0.11 s after resume")
    land_detect_s: float = bounded(1.9, 0.0, 10.0, unit="s", doc="rec. §7: touchdown 5.1 s, detected 7.0 s")
    disarmed_on_ground_s: float = bounded(0.42, 0.0, 10.0, unit="s", doc="rec. §8: ON_GROUND 0.42 s after force disarm")
    preflight_extra_s: float = bounded(1.02, 0.0, 10.0, unit="s", doc="rec. §3: preflight disarm 11.02 s after arming")
    rc_present: bool = False


@dataclass(frozen=True)
class Ack:
    command: int
    result: int
    target_system: int
    target_component: int


@dataclass(frozen=True)
class Text:
    severity: int
    text: str


@dataclass
class Commander:
    """PX4 commander state.  Call the ``on_*`` handlers as messages arrive and
    :meth:`update` every tick with the vehicle's contact state."""

    params: CommanderParams = field(default_factory=CommanderParams)
    px4: Px4Params = field(default_factory=Px4Params)
    armed: bool = False
    intention: tuple[int, int] = LOITER
    override: Optional[tuple[int, int]] = None  # NAV_LAND / failsafe / takeoff: nav state above the intention
    failsafe: bool = False
    landed_state: int = LANDED["ON_GROUND"]
    last_signal_s: float = -math.inf
    outbox: list = field(default_factory=list)
    arm_time_s: float = -math.inf
    took_off: bool = False
    ground_since_s: Optional[float] = None
    landed_at_s: Optional[float] = None
    disarmed_in_air_s: Optional[float] = None
    _loss_text_s: Optional[float] = None
    _resume_at_s: Optional[float] = None
    _forced_arm_result: Optional[int] = None
    _forced_mode_result: Optional[int] = None
    now_s: float = 0.0

    # --- state read by the simulator and telemetry ---------------------------------

    @property
    def nav_state(self) -> tuple[int, int]:
        """The mode PX4 is flying (HEARTBEAT custom_mode)."""
        return self.override if self.override is not None else self.intention

    @property
    def custom_mode(self) -> int:
        return custom_mode(*self.nav_state)

    @property
    def base_mode(self) -> int:
        """HEARTBEAT.base_mode (rec. §1: 29 AUTO, 157 armed AUTO, 1 OFFBOARD, 129 armed OFFBOARD)."""
        main, _ = self.nav_state
        flags = BASE_MODE_CUSTOM
        if main == MainMode.AUTO:
            flags |= BASE_MODE_AUTO | BASE_MODE_GUIDED | BASE_MODE_STABILIZE
        elif main == MainMode.POSCTL:
            flags |= BASE_MODE_MANUAL | BASE_MODE_GUIDED | BASE_MODE_STABILIZE
        elif main in (MainMode.ALTCTL, MainMode.STABILIZED):
            flags |= BASE_MODE_MANUAL | BASE_MODE_STABILIZE
        elif main in (MainMode.MANUAL, MainMode.ACRO):
            flags |= BASE_MODE_MANUAL
        return flags | (BASE_MODE_ARMED if self.armed else 0)

    def signal_fresh(self, t_s: float) -> bool:
        return t_s - self.last_signal_s <= self.px4.com_of_loss_t

    def system_status(self, t_s: float) -> int:
        """HEARTBEAT.system_status (rec. §1, §4b, §6)."""
        if self.failsafe and self.armed:
            return MAV_STATE["CRITICAL"]
        if self.armed:
            return MAV_STATE["ACTIVE"]
        if t_s < self.params.boot_standby_s:
            return MAV_STATE["UNINIT"]
        if self.nav_state == OFFBOARD and not self.signal_fresh(t_s):
            return MAV_STATE["UNINIT"]  # rec. §4b, §6: disarmed OFFBOARD without a signal reports 0
        return MAV_STATE["STANDBY"]

    # --- inputs ---------------------------------------------------------------------

    def on_offboard_signal(self, t_s: float) -> None:
        """An accepted offboard setpoint arrived (PX4: offboard_control_mode published)."""
        self.last_signal_s = t_s
        if self.failsafe and self.intention == OFFBOARD and self._resume_at_s is None:
            self._resume_at_s = t_s + self.params.offboard_resume_s

    def force_results(self, arm: Optional[int] = None, mode: Optional[int] = None) -> None:
        """Scenario hook: answer the next arm / mode-switch commands with this MAV_RESULT."""
        self._forced_arm_result = arm
        self._forced_mode_result = mode

    def on_command(self, command: int, params: tuple, src: tuple[int, int], t_s: float) -> Optional[int]:
        """Handle a vehicle-state command; the MAV_RESULT, or None if not a commander command."""
        p = tuple(params) + (0.0,) * (7 - len(params))
        if command == MavCmd.COMPONENT_ARM_DISARM:
            result = self._arm_disarm(p, t_s)
        elif command == MavCmd.DO_SET_MODE:
            result = self._set_mode(p, t_s)
        elif command == MavCmd.NAV_LAND:
            result = self._nav_land(t_s)
        elif command == MavCmd.NAV_RETURN_TO_LAUNCH:
            result = self._enter_override(RTL, "RTL: start return\t")
        elif command == MavCmd.NAV_TAKEOFF:
            result = self._takeoff(t_s)
        else:
            return None
        self.outbox.append(Ack(command, result, src[0], src[1]))
        return result

    def _arm_disarm(self, p, t_s: float) -> int:
        arm = p[0] >= 0.5
        force = int(round(p[1])) == FORCE_DISARM_MAGIC
        if arm:
            if self._forced_arm_result is not None:
                return self._forced_arm_result
            if self.armed:
                return MavResult.ACCEPTED
            if t_s < self.params.boot_standby_s or (self.nav_state == OFFBOARD and not self.signal_fresh(t_s)):
                self.outbox.append(Text(SEV_CRITICAL, ARMING_DENIED))
                return MavResult.TEMPORARILY_REJECTED
            self.armed = True
            self.arm_time_s = t_s
            self.took_off = False
            self.ground_since_s = t_s
            self.landed_at_s = None
            self.outbox.append(Text(SEV_INFO, "Armed by external command\t"))
            return MavResult.ACCEPTED
        if not self.armed:
            return MavResult.ACCEPTED
        if self.landed_state != LANDED["ON_GROUND"] and not force:
            self.outbox.append(Text(SEV_CRITICAL, "Disarming denied: not landed\t"))
            return MavResult.TEMPORARILY_REJECTED
        self._disarm(t_s, "Disarmed by external command\t")
        return MavResult.ACCEPTED

    def _set_mode(self, p, t_s: float) -> int:
        if self._forced_mode_result is not None:
            return self._forced_mode_result
        if int(p[0]) & BASE_MODE_CUSTOM == 0:
            return MavResult.DENIED
        main, sub = int(round(p[1])), int(round(p[2]))
        if main == MainMode.AUTO:
            if sub not in _AUTO_SUBS:
                return MavResult.DENIED
            target = (main, sub)
        elif main in (MainMode.OFFBOARD, MainMode.POSCTL) or main in _MANUAL_MODES:
            target = (main, 0)
        else:
            return MavResult.DENIED
        if target == OFFBOARD and self.armed and not self.signal_fresh(t_s):
            return MavResult.TEMPORARILY_REJECTED
        if main in _MANUAL_MODES and not self.params.rc_present:
            return MavResult.TEMPORARILY_REJECTED
        self.intention = target
        self.override = None
        self.failsafe = False
        self._loss_text_s = None
        self._resume_at_s = None
        if target == TAKEOFF:
            self.override = TAKEOFF
        return MavResult.ACCEPTED

    def _nav_land(self, t_s: float) -> int:
        self.outbox.append(Text(SEV_INFO, "Landing at current position\t"))
        return self._enter_override(LAND, None)

    def _takeoff(self, t_s: float) -> int:
        return self._enter_override(TAKEOFF, None)

    def _enter_override(self, mode: tuple[int, int], text: Optional[str]) -> int:
        self.override = mode
        if text:
            self.outbox.append(Text(SEV_INFO, text))
        return MavResult.ACCEPTED

    def pilot_takeoff(self, t_s: float) -> int:
        """Scenario hook: someone else (a pilot's GCS) arms and sends MAV_CMD_NAV_TAKEOFF, as PX4 would take them
        from another system; the MAV_RESULT of the arming (no COMMAND_ACK goes to the companion)."""
        result = self._arm_disarm((1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), t_s)
        if result == MavResult.ACCEPTED:
            self._takeoff(t_s)
        return result

    def takeoff_complete(self) -> None:
        """AUTO.TAKEOFF reached its altitude: PX4 continues in AUTO.LOITER."""
        self.override = None
        self.intention = LOITER

    def switch_rc_mode(self, mode: tuple[int, int]) -> None:
        """The pilot's RC switch selected ``mode`` (e.g. offboard switch off -> POSCTL)."""
        self.intention = mode
        self.override = None
        self.failsafe = False

    # --- periodic update --------------------------------------------------------------

    def update(self, t_s: float, on_ground: bool) -> None:
        """Advance timers: offboard-loss failsafe, land detector, auto-disarm."""
        self.now_s = t_s
        self._offboard_failsafe(t_s)
        self._land_detector(t_s, on_ground)

    def _offboard_failsafe(self, t_s: float) -> None:
        p = self.params
        if self._resume_at_s is not None and t_s >= self._resume_at_s:
            self._resume_at_s = None
            if self.signal_fresh(t_s) and self.failsafe:
                self.failsafe = False
                self.override = None
                self._loss_text_s = None
                if self.landed_state == _LANDING:
                    self.landed_state = _IN_AIR
        if not (self.armed and self.intention == OFFBOARD and self.override is None) or self.failsafe:
            return
        if self.signal_fresh(t_s):
            self._loss_text_s = None
            return
        stale_since = self.last_signal_s + self.px4.com_of_loss_t
        if self._loss_text_s is None and t_s >= stale_since + p.failsafe_delay_s:
            self._loss_text_s = t_s
            self.outbox.append(Text(SEV_CRITICAL, "Failsafe activated\t"))
        if self._loss_text_s is not None and t_s >= self._loss_text_s + p.failsafe_mode_delay_s:
            self.failsafe = True
            self._apply_loss_action(t_s)

    def _apply_loss_action(self, t_s: float) -> None:
        action = self.params.offboard_loss_action
        if action in ("disarm", "terminate"):
            self._disarm(t_s, "Disarmed by external command\t" if action == "disarm" else "Flight termination active\t")
            return
        self.override = {"rtl": RTL, "land": LAND, "hold": LOITER, "position": POSCTL}[action]
        if action == "rtl":
            self.outbox.append(Text(SEV_INFO, "RTL: land at destination\t"))
        if self.override in (RTL, LAND) and self.landed_state == _IN_AIR:
            self.landed_state = _LANDING

    def _land_detector(self, t_s: float, on_ground: bool) -> None:
        p = self.params
        if not self.armed:
            if self.landed_state != _ON_GROUND and self.disarmed_in_air_s is not None:
                if t_s >= self.disarmed_in_air_s + p.disarmed_on_ground_s:
                    self.landed_state = _ON_GROUND
                    self.disarmed_in_air_s = None
            return
        if not on_ground:
            self.ground_since_s = None
            if self.landed_state == _ON_GROUND:
                self.landed_state = _IN_AIR
                self.took_off = True
                self.landed_at_s = None
                self.outbox.append(Text(SEV_INFO, "Takeoff detected\t"))
            if self.nav_state in (LAND, RTL) and self.landed_state == _IN_AIR:
                self.landed_state = _LANDING
            return
        if self.ground_since_s is None:
            self.ground_since_s = t_s
        if self.landed_state != _ON_GROUND and t_s >= self.ground_since_s + p.land_detect_s:
            self.landed_state = _ON_GROUND
            self.landed_at_s = t_s
            self.outbox.append(Text(SEV_INFO, "Landing detected\t"))
        if self.landed_at_s is not None and t_s >= self.landed_at_s + self.px4.com_disarm_land:
            self._disarm(t_s, "Disarmed by landing\t")
            return
        if not self.took_off and t_s >= self.arm_time_s + self.px4.com_disarm_prflt + p.preflight_extra_s:
            self._disarm(t_s, "Disarmed by auto preflight disarming\t")

    def _disarm(self, t_s: float, text: str) -> None:
        in_air = self.landed_state != LANDED["ON_GROUND"]
        self.armed = False
        self.outbox.append(Text(SEV_INFO, text))
        self.override = None
        self.failsafe = False
        self._loss_text_s = None
        self._resume_at_s = None
        self.landed_at_s = None
        self.disarmed_in_air_s = t_s if in_air else None

    def drain(self) -> list:
        """Take the events produced since the last call."""
        out, self.outbox = self.outbox, []
        return out
