"""#25 rows 2, 3, 4, 6: no flight-ending or landing-confirming decision on one message or a short burst.

The mission, the guard and the boot clock are driven by a real :class:`nrd.telemetry.state.VehicleState` fed real
MAVLink frames (packed with the autopilot's ids, decoded by nrd's codec) from a scripted PX4: HEARTBEAT at 1 Hz,
EXTENDED_SYS_STATE at 5 Hz, ODOMETRY at 50 Hz, answering DO_SET_MODE / ARM / NAV_LAND as PX4 does (reference
recording /work/shared/px4_reference sections 5-8).  The attacks add frames with the autopilot's own ids, as a
shared mavlink-router or a relay would deliver them."""

from __future__ import annotations

import math
from types import SimpleNamespace

from nrd.flight.guard import Guard, GuardConfig
from nrd.flight.mission import LAND_RESEND_S, Mission, MissionTimes, Phase
from nrd.link.codec import MavCodec
from nrd.link.mavlink_ids import MavCmd, MavResult
from nrd.telemetry.evidence import reaction_bounds_s
from nrd.trajectories import make_trajectory
from nrd.telemetry.state import VehicleState

OFFBOARD = 6 << 16
AUTO_LAND = (4 << 16) | (6 << 24)
AUTO_LOITER = (4 << 16) | (3 << 24)
POSCTL = 3 << 16
DT = 0.01


class Clock:
    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t


class Handle:
    def __init__(self, result):
        self.result, self.done, self.failed_reason = result, result is not None, None


class Px4:
    """A scripted PX4 behind nrd's state cache: its periodic telemetry, its answers to commands."""

    def __init__(self):
        self.clock = Clock()
        self.state = VehicleState(self.clock)
        self.enc, self.dec = MavCodec(1, 1), MavCodec(1, 191)
        self.armed, self.custom_mode, self.landed = False, AUTO_LOITER, 1
        self.z, self.vz = 0.0, 0.0
        self.boot_t0 = -100.0  # booted 100 s before t = 0
        self.answer_land = True
        self.sent: list[tuple[float, int]] = []
        self._land_t = None

    def frames(self, t, *msgs):
        """One datagram of frames from the autopilot's address and ids, arriving at ``t``."""
        data = b"".join(self.enc.pack(name, **fields) for name, fields in msgs)
        for m in self.dec.feed(data, datagram=True):
            self.state.update(m, t)

    @staticmethod
    def heartbeat(armed, custom_mode, status=4):
        return ("HEARTBEAT", dict(type=2, autopilot=12, base_mode=(129 if armed else 1) | (28 if custom_mode >> 16 != 6
                                                                                          else 0),
                                  custom_mode=custom_mode, system_status=status, mavlink_version=3))

    @staticmethod
    def landed_state(state):
        return ("EXTENDED_SYS_STATE", dict(vtol_state=0, landed_state=state))

    def odometry(self, t, z=None, boot_us=None):
        nan = [math.nan] + [0.0] * 20
        us = int(round((t - self.boot_t0) * 1e6)) if boot_us is None else boot_us
        return ("ODOMETRY", dict(time_usec=us, frame_id=1, child_frame_id=1, x=0.0, y=0.0,
                                 z=self.z if z is None else z, q=[1.0, 0.0, 0.0, 0.0], vx=0.0, vy=0.0, vz=self.vz,
                                 rollspeed=0.0, pitchspeed=0.0, yawspeed=0.0, pose_covariance=nan,
                                 velocity_covariance=nan, reset_counter=0, estimator_type=0, quality=100))

    def send(self, t):
        """What PX4 sends by itself at ``t`` (a 10 ms tick)."""
        k = round(t / DT)
        if k % 2 == 0:
            self.frames(t, self.odometry(t))
        if k % 20 == 0:
            self.frames(t, self.landed_state(self.landed))
        if k % 100 == 0:
            self.frames(t, self.heartbeat(self.armed, self.custom_mode))

    def command(self, t, cmd, *params):
        """PX4's answer to nrd's command (reference recording sections 5, 7)."""
        self.sent.append((t, int(cmd)))
        if cmd == MavCmd.DO_SET_MODE:
            self.custom_mode = OFFBOARD
        elif cmd == MavCmd.COMPONENT_ARM_DISARM and params and params[0] == 1.0:
            self.armed, self.landed = True, 2
        elif cmd == MavCmd.NAV_LAND:
            if not self.answer_land:
                return _Unanswered(t)
            self.custom_mode, self.landed = AUTO_LAND, 4
            self._land_t = self._land_t or t
        elif cmd == MavCmd.COMPONENT_ARM_DISARM:
            if self.landed == 1:
                self.armed = False
        return Handle(MavResult.ACCEPTED)

    def physics(self, t, phase):
        """Climb to 1 m at 1 m/s in nrd's airborne phases; NAV_LAND: down at 0.5 m/s, ON_GROUND 0.5 s after touchdown, disarmed
        2 s later (COM_DISARM_LAND); motors off (disarmed): fall."""
        target = -1.0 if self.armed and self._land_t is None and phase in Phase.AIRBORNE else 0.0
        rate = 1.0 if self._land_t is None and self.armed else 0.5
        step = max(-rate * DT, min(rate * DT, target - self.z))
        self.z, self.vz = self.z + step, step / DT
        if self._land_t is not None:
            s = t - self._land_t
            if s >= 2.5:
                self.landed = 1
            if s >= 4.5:
                self.armed = False  # COM_DISARM_LAND 2 s


class _Unanswered:
    """A command PX4 never answers: the session gives up after its timeout."""

    def __init__(self, t):
        self.result, self.failed_reason = None, "no COMMAND_ACK"
        self.t = t
        self.done = False


def _fly(px4: Px4, t_end: float, *, hook=None, guard: Guard | None = None, duration_s=10.0):
    """The mission (and the guard, in the commanding phases) against the scripted PX4 until ``t_end`` or DONE."""
    m = Mission(make_trajectory("hover"), MissionTimes(duration_s=duration_s, takeoff_duration_s=1.0, settle_s=0.5,
                                                       return_duration_s=1.0, hold_before_land_s=0.5,
                                                       land_timeout_s=20.0), lambda c, *p: px4.command(px4.clock.t, c, *p))
    trace = []
    t = 0.0
    while t < t_end and not m.finished:
        px4.clock.t = t
        px4.physics(t, m.phase)
        px4.send(t)
        for h in [getattr(m, "_pending", None)]:
            if isinstance(h, _Unanswered) and t - h.t > 1.0:
                h.done = True
        if hook is not None:
            hook(t, px4, m)
        m.step(t, px4.state)
        if guard is not None and m.phase in Phase.STREAMING and m.outcome is None:
            guard.note_setpoint(t)
            ev = guard.check(t, px4.state, phase=m.phase, expect_offboard=m.phase in Phase.AIRBORNE)
            if ev is not None:
                m.guard_event(t, ev, px4.state)
        trace.append((t, m.phase, m.streaming))
        t = round(t + DT, 6)
    return m, trace


def _kinds(m):
    return [e[1] for e in m.events if e[1] != "phase"]


def test_the_scripted_px4_flies_a_clean_mission():
    px4 = Px4()
    m, _ = _fly(px4, 40.0)
    assert m.outcome == "completed" and m.finished, m.events
    assert px4.state.armed_evidence.believed(px4.clock.t) is False and px4.state.landed_evidence.believed(px4.clock.t)


# --- row 2: one HEARTBEAT "disarmed" in flight ----------------------------------------------------------------


def test_row2_one_forged_disarmed_heartbeat_holds_streaming_and_the_real_armed_one_resumes_the_mission():
    """Before: nrd stopped streaming at once (PX4_CONTROL) and ignored the real armed HEARTBEAT 1 s later; the
    summary said disarmed.  Now: a hold is streamed while unconfirmed, the armed HEARTBEAT resumes the mission."""
    px4 = Px4()
    t_attack = []

    def attack(t, p, m):
        if m.phase == Phase.TRACK and not t_attack and round(t / DT) % 100 == 50:  # between two real HEARTBEATs
            t_attack.append(t)
            p.frames(t, p.heartbeat(False, OFFBOARD))

    m, trace = _fly(px4, 40.0, hook=attack)
    assert t_attack
    after = [(t, ph, s) for t, ph, s in trace if t >= t_attack[0] and ph in Phase.AIRBORNE]
    assert after and all(s for _, _, s in after)  # streaming throughout: never PX4_CONTROL in the air
    assert Phase.PX4_CONTROL not in {ph for _, ph, _ in trace}
    assert "disarm_suspected" in _kinds(m) and "disarm_contradicted" in _kinds(m)
    (t_c,) = [e[0] for e in m.events if e[1] == "disarm_contradicted"]
    assert 0.4 <= t_c - t_attack[0] <= 0.6  # the real HEARTBEAT 0.5 s later
    assert m.disarmed_in_air_t is None and m.outcome == "completed", m.abort_reason
    # the mission went on where it paused: the track lasted its whole duration plus the hold
    track = [t for t, ph, _ in trace if ph == Phase.TRACK]
    assert track[-1] - track[0] >= 10.0 + 0.4


def test_row2_the_summary_reports_what_px4_said_consistently():
    px4 = Px4()
    m, _ = _fly(px4, 8.0)
    assert m.phase == Phase.TRACK
    t = px4.clock.t
    px4.frames(t, px4.heartbeat(False, OFFBOARD))
    assert px4.state.heartbeat.armed is False  # the latest message
    assert px4.state.armed_evidence.believed(t + 0.05) is True  # what PX4 has reported consistently


def test_row2_a_real_disarm_in_the_air_is_acted_on_within_the_stated_time():
    px4 = Px4()
    t_disarm = []

    def kill_switch(t, p, m):
        if m.phase == Phase.TRACK and not t_disarm and t > 6.3:
            t_disarm.append(t)
            p.armed = False  # PX4 itself: every HEARTBEAT from now on says disarmed

    m, _ = _fly(px4, 40.0, hook=kill_switch)
    assert m.disarmed_in_air_t is not None and m.outcome == "aborted" and "disarmed in the air" in m.abort_reason
    lo, hi = reaction_bounds_s()
    assert lo <= m.disarmed_in_air_t - t_disarm[0] <= hi + DT  # 1.1-2.1 s after PX4 disarmed
    assert "disarm_suspected" in _kinds(m)


# --- row 3: 10 HEARTBEATs "AUTO.LOITER" at 50 Hz ----------------------------------------------------------------


def test_row3_a_burst_of_loiter_heartbeats_is_one_piece_of_evidence_and_counted():
    """Before: mode_lost 24 ms after the burst began (two frames 20 ms apart counted as two)."""
    px4 = Px4()
    guard = Guard(GuardConfig())
    t0 = []

    def burst(t, p, m):
        k = round(t / DT)
        if m.phase == Phase.TRACK and k % 100 in (30, 32, 34, 36, 38, 40, 42, 44, 46, 48) and len(t0) < 10:
            t0.append(t)
            p.frames(t, p.heartbeat(True, AUTO_LOITER))

    m, _ = _fly(px4, 40.0, hook=burst, guard=guard)
    assert len(t0) == 10
    assert guard.latched is None and m.outcome == "completed", (guard.latched, m.abort_reason)
    # all ten within 0.5 s of a HEARTBEAT (the real one 0.3 s before the first); the 5 Hz EXTENDED_SYS_STATE: none
    assert px4.state.counters["heartbeat_bursts"] == 10 and px4.state.counters["landed_bursts"] == 0


def test_row3_a_real_switch_out_of_offboard_is_acted_on_within_the_stated_time_and_named():
    px4 = Px4()
    guard = Guard(GuardConfig())
    t_switch = []

    def rc_switch(t, p, m):
        if m.phase == Phase.TRACK and not t_switch and t > 6.3:
            t_switch.append(t)
            p.custom_mode = POSCTL

    m, _ = _fly(px4, 12.0, hook=rc_switch, guard=guard)
    ev = guard.latched
    assert ev is not None and ev.kind == "mode_lost" and m.phase == Phase.PX4_CONTROL
    lo, hi = reaction_bounds_s()
    assert lo <= ev.t - t_switch[0] <= hi + DT
    assert "POSCTL" in ev.reason and "HEARTBEATs over" in ev.reason and "RC" not in ev.reason
    assert "RC override" not in [e[3] for e in m.events if e[1] == "phase"][-1]


# --- row 4: one datagram EXTENDED_SYS_STATE on-ground + HEARTBEAT disarmed during LAND ---------------------------


def test_row4_a_forged_landing_in_one_datagram_is_not_a_landing():
    """Before: summary completed, landed, disarmed while the vehicle was armed 0.66 m up."""
    px4 = Px4()
    seen = []

    def forge(t, p, m):
        if m.phase == Phase.WAIT_LANDED and not seen and -0.7 < p.z <= -0.6:
            seen.append((t, p.z))
            p.frames(t, p.landed_state(1), p.heartbeat(False, AUTO_LAND))

    m, trace = _fly(px4, 40.0, hook=forge)
    assert seen and -0.7 < seen[0][1] <= -0.6
    done = [t for t, ph, _ in trace if ph == Phase.DONE] or [px4.clock.t]
    assert m.outcome == "completed" and done[0] >= px4._land_t + 4.5  # only after PX4's real landing and disarm
    assert not any(ph == Phase.DONE for t, ph, _ in trace if t < seen[0][0] + 1.0)


def test_row4_a_landing_held_over_time_must_agree_with_the_height_and_speed():
    """ON_GROUND and disarmed reported consistently (all the telemetry forged) while the pose says 0.66 m up or
    descending: no landing until the pose agrees."""
    px4 = Px4()

    def liar(t, p, m):
        if m.phase == Phase.WAIT_LANDED:
            p.landed = 1  # every message says landed, and 2 s later disarmed, as PX4 does (COM_DISARM_LAND)
            p.armed = p.armed and t - p._land_t < 2.5
            if t - p._land_t < 6.0:
                p.z, p.vz = -0.66, 0.0  # ... but the vehicle is 0.66 m up
            elif t - p._land_t < 8.0:
                p.z, p.vz = 0.0, 0.6  # on the floor but still moving: not at rest
            else:
                p.z, p.vz = 0.0, 0.0

    px4_physics = px4.physics
    px4.physics = lambda t, phase: px4_physics(t, phase) if phase != Phase.WAIT_LANDED else None
    m, trace = _fly(px4, 40.0, hook=liar)
    done = [t for t, ph, _ in trace if ph == Phase.DONE] or [px4.clock.t]
    assert m.outcome == "completed" and done[0] >= px4._land_t + 8.0


# --- row 6: three ODOMETRY stamped 1, 2, 3 ms in one datagram -----------------------------------------------------


def test_row6_three_small_stamps_in_one_datagram_are_no_restart():
    """Before: autopilot_reboot, one NAV_LAND never re-sent nor confirmed, nrd exited in 70 ms."""
    px4 = Px4()
    guard = Guard(GuardConfig())
    fired = []

    def forge(t, p, m):
        if m.phase == Phase.TRACK and not fired:
            fired.append(t)
            p.frames(t, *(p.odometry(t, boot_us=us) for us in (1000, 2000, 3000)))

    m, _ = _fly(px4, 40.0, hook=forge, guard=guard)
    assert fired and px4.state.boot.reboots == [] and px4.state.counters["autopilot_reboots"] == 0
    assert guard.latched is None and m.outcome == "completed", (guard.latched, m.abort_reason)


def test_row6_a_real_restart_shows_the_boot_sequence_and_is_confirmed_within_about_a_second():
    """PX4 really restarting: stamps from 0.3 s growing at its rate, then its first HEARTBEAT disarmed (UNINIT)."""
    px4 = Px4()
    t_boot = []

    def reboot(t, p, m):
        if m.phase == Phase.TRACK and not t_boot:
            t_boot.append(t)
            p.boot_t0, p.armed, p.custom_mode, p.landed = t - 0.3, False, AUTO_LOITER, 1  # motors stop

    guard = Guard(GuardConfig())
    m, _ = _fly(px4, 12.0, hook=reboot, guard=guard)
    assert px4.state.counters["autopilot_reboots"] == 1
    r = px4.state.boot.reboots[0]
    # found by the guard (commanding phases) or the mission (LAND: the stale pose of the old clock came first)
    (t_found,) = [e.t for e in guard.history if e.kind == "autopilot_reboot"] + [
        e[0] for e in m.events if e[1] == "autopilot_reboot"]
    assert 1.0 <= t_found - t_boot[0] <= 1.0 + 1.0 + 2 * DT  # stamps over 1 s, and the next (disarmed) HEARTBEAT
    assert r.uptime_after_s < 0.5 and m.outcome == "aborted" and "autopilot_reboot" in m.abort_reason
    assert m.finished and m.events[-1][3].endswith("landed and disarmed")  # the landing path, to its end


def _exit_safely_in_track(px4, t_end, then):
    """A heartbeat_lost (exit_safely) in TRACK with PX4 not answering NAV_LAND; ``then(t, px4, t_lost)`` each tick
    after it.  The mission, and the NAV_LAND send times."""
    px4.answer_land = False
    lost_at = []

    def hook(t, p, m):
        if m.phase == Phase.TRACK and not lost_at:
            lost_at.append(t)
            m.guard_event(t, SimpleNamespace(kind="heartbeat_lost", reason="autopilot HEARTBEAT 3.1 s old",
                                             action="exit_safely"), p.state)
        if lost_at:
            then(t, p, lost_at[0])

    m, _ = _fly(px4, t_end, hook=hook)
    return m, [t for t, c in px4.sent if c == int(MavCmd.NAV_LAND)]


def test_row6_an_exit_path_resends_nav_land_until_px4_confirms_it():
    """exit_safely (a restart, a lost HEARTBEAT) used to send NAV_LAND once and exit; now it lands through LAND:
    NAV_LAND re-sent every LAND_RESEND_S until PX4 confirms AUTO.LAND or the landing."""
    def answer_late(t, p, t_lost):
        p.answer_land = t >= t_lost + 4.0  # PX4 answers at last

    m, lands = _exit_safely_in_track(Px4(), 40.0, answer_late)
    assert len(lands) >= 3 and all(b - a >= LAND_RESEND_S - 1e-6 for a, b in zip(lands, lands[1:]))
    assert m.outcome == "aborted" and "heartbeat_lost" in m.abort_reason
    assert m.finished and m.events[-1][3] == "landed and disarmed"  # it waited for PX4's confirmed landing


def test_row6_an_exit_path_gives_up_once_the_autopilot_is_silent():
    def silent(t, p, t_lost):
        p.send = lambda t: None  # the autopilot falls silent

    m, lands = _exit_safely_in_track(Px4(), 60.0, silent)
    assert m.finished and "autopilot silent" in m.events[-1][3] and len(lands) >= 5
