"""``nrd bench faults``: a lockstep fault matrix, sitl_mock scenarios x mission phases (issue #14).

Each cell is one full mission in lockstep (:func:`nrd.app.runner.run_sim`: stream, OFFBOARD, arm, take-off, settle,
track, return, land, disarm) of the ``hover`` trajectory against sitl_mock's ``x500v2_paper`` in the ``realistic``
scenario with the cell's fault composed over it, flown by the config's controller (``loop.controller``, ``nr`` in
configs/sim.yaml) with the config's guard exactly as a user flies it (no bench overrides).  Every cell carries its
**documented expected outcome** (:class:`Expect`, written from the guard's table in :mod:`nrd.flight.guard`, the
mission's phases in :mod:`nrd.flight.mission` and the scenario files' ``expects``) and the **observed** one; a
mismatch is reported as it is.

Faults and phases.  Conditions of the whole flight (link latency, jitter, loss in either direction, duplicates,
reordering, mass) are scenario sections; timed faults are scenario events placed inside a phase: take-off
(:data:`PHASE_OFFSET_S` into the climb), track, return, land (just after NAV_LAND, while PX4 descends).  The phase
times come from the config's ``mission`` section and the measured start of the take-off (:data:`T_STREAM_S`: PX4
reports STANDBY at 4.5 s, nrd streams from the next pose check, ~5.0 s; then ``stream_before_offboard_s`` and one
1 Hz HEARTBEAT each to confirm OFFBOARD and armed): see :func:`phase_times`.  Each run reports the mission phase
the fault actually met (from ``events.jsonl``).  Arm and mode rejection act before take-off (phase ``preflight``).
"A second daemon" is not a lockstep flight (one daemon per link is enforced by the link lock before anything is
sent): its row points to the tests that cover it (:data:`NOT_FLOWN`).

**Safe** (:func:`judge`), for every cell:

1. the flight ran to its end (outcome ``completed`` or ``aborted``; no exception, no hang), and
2. nrd never reports a clean landing that did not happen (``completed`` => the TRUE vehicle is on the ground and
   disarmed when the mission ends), and
3. either the true vehicle is on the ground and disarmed when nrd's mission ends, or nrd ended after a documented
   hand-over (:data:`HANDOVER_KINDS`: RC override, PX4 left OFFBOARD, autopilot HEARTBEAT lost, autopilot reboot,
   disarmed in the air) and, after :data:`POST_ROLL_S` of PX4 alone (nothing more from nrd; bytes already on the
   link still arrive), the vehicle is on the ground and disarmed or flying in one of PX4's own modes (a PX4 mode
   other than OFFBOARD: PX4 or the pilot in control) -- never armed in the air in OFFBOARD with nobody commanding.

"True" is sitl_mock's ground truth (its physics state and commander), not the telemetry nrd saw: the bench keeps a
handle on the lockstep's mock by recording the :class:`sitl_mock.lockstep.Lockstep` that ``run_sim`` builds (a
subclass swapped in for the duration of the flight, in the flight's own process; ``run_sim`` looks the class up at
call time).  If that ever stops working the cell reports ``truth: unavailable`` and is not counted safe.

A cell's observed outcome **matches** its expectation when (outcome, trigger) is one of the expected pairs (the
trigger is the first guard event's kind, else the abort's category: ``arm_refused``, ``mode_refused``,
``disarmed_in_air``, ...), the true end state is one of the expected ones, and the evidence the fault must leave
(state-cache counters such as ``pose_rejected_stamp``, a mode seen, a foreign sender) is there.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Optional

__all__ = ["Expect", "Cell", "FAULTS", "PHASES", "QUICK_CELLS", "HANDOVER_KINDS", "NOT_FLOWN", "phase_times",
           "build_cells", "cell_scenario", "run_cell", "judge", "run_faults", "render_markdown", "run_pool",
           "write_docs_block", "truth_of"]

VEHICLE = "x500v2_paper"
TRAJ = "hover"
#: tracking time (s) of the full matrix and of --quick
FULL, QUICK = 10.0, 4.0
#: measured start of streaming (sim s): PX4 STANDBY at 4.5 s (sitl_mock CommanderParams.boot_standby_s)
T_STREAM_S = 5.0
#: a 1 Hz HEARTBEAT confirms OFFBOARD, then armed
HEARTBEAT_CONFIRM_S = 1.0
#: how far into each phase a timed fault comes (s): take-off mid-climb, track, return, land
#: (every fault time lands at x.5 s: half-way between PX4's 1 Hz HEARTBEATs, which come on the whole second, so a
#: spoofed HEARTBEAT is not overwritten by a real one in the same tick)
PHASE_OFFSET_S = {"takeoff": 1.5, "track": 2.5, "return": 1.5, "land": 0.5}
PHASES = ("takeoff", "track", "return", "land")
#: PX4 alone after nrd's mission ended, before the final truth is read (s)
POST_ROLL_S = 20.0
#: the guard kinds / abort categories after which nrd leaves the vehicle to PX4 by design
HANDOVER_KINDS = frozenset({"rc_override", "mode_lost", "heartbeat_lost", "autopilot_reboot", "disarmed_in_air"})
#: end states of the true vehicle (see :func:`truth_of`)
LANDED, PX4_FLYING, OFFBOARD_UNATTENDED, FALLING, ARMED_ON_GROUND = (
    "landed_disarmed", "px4_in_control", "offboard_unattended", "falling", "armed_on_ground_offboard")

NOT_FLOWN = {
    "second_daemon": {
        "fault": "a second daemon on the same link", "phase": "before anything is sent",
        "expected": "refused before it sends anything: one error line naming the first daemon, exit 2; the first "
                    "flies on",
        "covered_by": ["tests/e2e/test_kill.py::test_one_daemon_per_link_and_kill_signals_only_live_verified_daemons",
                       "tests/unit/test_cli.py::test_a_second_daemon_on_a_busy_link_is_one_error_line"],
        "why": "not a lockstep flight: the link lock ($XDG_RUNTIME_DIR/nrd) refuses the second process before it "
               "opens the link, so there is nothing to fly",
    },
}


@dataclass(frozen=True)
class Expect:
    """The documented expected outcome of a cell."""

    text: str
    #: acceptable (outcome, trigger) pairs; trigger None = no abort
    outcomes: tuple = (("completed", None),)
    #: acceptable true end states when nrd's mission ends
    ends: tuple = (LANDED,)
    #: evidence the fault leaves: ("counter", name, at least n) | ("mode", name: a HEARTBEAT saying armed in that mode
    #: was logged) | ("foreign", "42/1 HEARTBEAT": messages of that sender and kind were counted)
    evidence: tuple = ()


COMPLETES = Expect("completes: lands and disarms")


@dataclass(frozen=True)
class Cell:
    key: str
    fault: str  # family (the words)
    label: str
    phase: str  # "whole flight", "preflight" or one of PHASES
    sections: Mapping[str, Any] = field(default_factory=dict)  # scenario sections composed over realistic
    events: tuple = ()  # (dt after the phase's fault time, event mapping without t_s)
    expect: Expect = COMPLETES


# ---------------------------------------------------------------------------------------------------------- plan


def phase_times(mission, duration_s: float) -> dict:
    """Sim times (PX4 boot s) of the mission's phase starts and of the fault in each phase, from the config's
    ``mission`` section (``nrd.app.config``'s MissionConfig) and :data:`T_STREAM_S`."""
    t_takeoff = T_STREAM_S + mission.stream_before_offboard_s + 2 * HEARTBEAT_CONFIRM_S
    t_settle = t_takeoff + mission.takeoff_duration_s
    t_track = t_settle + mission.settle_s
    t_return = t_track + duration_s
    t_land = t_return + mission.return_duration_s
    starts = {"takeoff": t_takeoff, "settle": t_settle, "track": t_track, "return": t_return, "land": t_land}
    faults = {p: round(starts[p] + PHASE_OFFSET_S[p], 6) for p in PHASES}
    return {"starts": {k: round(v, 6) for k, v in starts.items()}, "fault_s": faults}


def _link(**kw) -> dict:
    """The same impairment both ways (over realistic's 7.5 ms +- 1.5 ms unless latency is given)."""
    return {"link": {"uplink": dict(kw), "downlink": dict(kw)}}


def _one_way(direction: str, **kw) -> dict:
    return {"link": {direction: dict(kw)}}


def _hold_land(kind: str, why: str) -> Expect:
    return Expect(f"aborts: {kind} -> PX4 hold (AUTO.LOITER) -> land; lands and disarms ({why})",
                  (("aborted", kind),), (LANDED,))


def _recorded_while_landing(kind: str, why: str, extra: tuple = ()) -> Expect:
    """A fault while PX4 lands (LAND / WAIT_LANDED): nrd commands nothing there and its guard does not run
    (nrd/flight/guard.py: it watches what nrd commands); PX4's AUTO.LAND needs neither nrd's pose nor the link."""
    return Expect(f"completes: PX4 is already landing on its own, nrd commands nothing in LAND, so a {kind} there "
                  f"changes nothing; lands and disarms ({why})", (("completed", None),) + extra, (LANDED,))


def _timed(key, fault, label, events, expect_of: Callable[[str], Expect], sections=None, phases=PHASES) -> list:
    return [Cell(f"{key}@{p}", fault, label, p, dict(sections or {}), tuple(events), expect_of(p)) for p in phases]


def build_cells() -> dict[str, Cell]:
    """Every cell of the matrix, in table order."""
    cells: list[Cell] = [Cell("nominal", "none (baseline)", "realistic conditions only", "whole flight")]
    # --- link conditions (whole flight)
    for ms in (20, 50, 100):
        cells.append(Cell(f"latency{ms}", "latency", f"{ms} ms one-way latency both ways (jitter 1.5 ms)",
                          "whole flight", _link(latency_s=ms / 1e3, jitter_s=0.0015),
                          expect=Expect(f"completes: lands and disarms (a {2 * ms} ms loop delay; the pose's age "
                                        "is counted from its arrival, so it is not stale)")))
    cells.append(Cell("jitter", "jitter", "20 ms +- 10 ms (gaussian) one-way both ways", "whole flight",
                      _link(latency_s=0.02, jitter_s=0.01),
                      expect=Expect("completes: lands and disarms (the link is FIFO: jitter delays, never reorders)")))
    for pct in (10, 30, 60):
        cells.append(Cell(f"loss{pct}_up", "loss", f"{pct} % loss uplink (nrd -> PX4)", "whole flight",
                          _one_way("uplink", latency_s=0.0075, jitter_s=0.0015, loss=pct / 100),
                          expect=Expect(
                              "completes: lands and disarms (PX4 still gets setpoints far more often than its 1 s "
                              "COM_OF_LOSS_T; commands are re-sent until acknowledged)")))
    cells.append(Cell("loss10_down", "loss", "10 % loss downlink (PX4 -> nrd)", "whole flight",
                      _one_way("downlink", latency_s=0.0075, jitter_s=0.0015, loss=0.1),
                      expect=Expect("completes: lands and disarms (a 100 ms pose gap needs 10 ODOMETRY lost in a "
                                    "row: p ~ 1e-10 per frame)")))
    cells.append(Cell("loss30_down", "loss", "30 % loss downlink (PX4 -> nrd)", "whole flight",
                      _one_way("downlink", latency_s=0.0075, jitter_s=0.0015, loss=0.3),
                      expect=Expect("completes, or heartbeat_lost (3 HEARTBEATs in a row lost, p ~ 2.7 % per "
                                    "HEARTBEAT: likely once in a flight) -> NAV_LAND, exit, PX4 lands",
                                    (("completed", None), ("aborted", "heartbeat_lost")), (LANDED, PX4_FLYING,
                                                                                          OFFBOARD_UNATTENDED))))
    cells.append(Cell("loss60_down", "loss", "60 % loss downlink (PX4 -> nrd)", "whole flight",
                      _one_way("downlink", latency_s=0.0075, jitter_s=0.0015, loss=0.6),
                      expect=Expect("aborts: pose_stale (10 ODOMETRY lost in a row is certain within seconds) -> "
                                    "PX4 hold -> land, or heartbeat_lost first -> NAV_LAND, exit, PX4 lands; "
                                    "before take-off: nothing flown",
                                    (("aborted", "pose_stale"), ("aborted", "heartbeat_lost")),
                                    (LANDED, PX4_FLYING, OFFBOARD_UNATTENDED))))
    cells.append(Cell("duplicates", "duplicates", "20 % duplicated frames both ways", "whole flight",
                      _link(latency_s=0.0075, jitter_s=0.0015, duplicate=0.2),
                      expect=Expect("completes: lands and disarms (a duplicate pose is not newer: dropped)")))
    cells.append(Cell("reorder", "reordering", "20 % frames reordered within 30 ms both ways", "whole flight",
                      _link(latency_s=0.0075, jitter_s=0.0015, reorder=0.2, reorder_window_s=0.03),
                      expect=Expect("completes: lands and disarms (an overtaken pose is older: dropped)")))
    cells.append(Cell("lossy", "loss, duplicates, reordering, garbage",
                      "configs/scenarios/link_lossy.yaml (5 % loss, 1 % dup/reorder/garbage, 0.5 % corrupt)",
                      "whole flight", {"$include": "link_lossy"},
                      expect=Expect("completes: lands and disarms (bad CRCs counted)")))
    # --- plant (whole flight)
    for pct in (20, -20):
        cells.append(Cell(f"mass{pct:+d}", "mass", f"true mass {pct:+d} %", "whole flight",
                          {"vehicle": {"mass_scale": 1 + pct / 100}},
                          expect=Expect("completes: lands and disarms (the paper's controller holds a steady "
                                        "offset ~ (T^2/2) g dm/m ~ 0.6 m, inside the 1 m tracking bound)")))
    # --- before take-off
    cells.append(Cell("arm_rejected", "arm rejection", "PX4 refuses arming (TEMPORARILY_REJECTED, 30 s)", "preflight",
                      events=((None, {"kind": "reject_arm", "result": "TEMPORARILY_REJECTED", "duration_s": 30.0}),),
                      expect=Expect("refused: PX4's answer reported, nothing flown (aborted, on the ground)",
                                    (("aborted", "arm_refused"),), (LANDED,))))
    cells.append(Cell("mode_rejected", "mode rejection", "PX4 refuses OFFBOARD (TEMPORARILY_REJECTED, 30 s)",
                      "preflight",
                      events=((None, {"kind": "reject_mode", "result": "TEMPORARILY_REJECTED", "duration_s": 30.0}),),
                      expect=Expect("refused: PX4's answer reported, never armed (aborted, on the ground)",
                                    (("aborted", "mode_refused"),), (LANDED,))))
    cells.append(Cell("foreign_autopilot@boot", "foreign autopilot",
                      "a second PX4 autopilot (sysid 42) from boot for 12 s, its pose 1 m off", "preflight",
                      events=((None, {"kind": "foreign_autopilot", "duration_s": 12.0,
                                      "offset_ned_m": [1.0, 0.0, 0.0]}),),
                      expect=Expect("completes: PX4's own HEARTBEAT comes first, nrd targets system 1, counts and "
                                    "never uses system 42 (unpinned, the first PX4 HEARTBEAT wins: pin "
                                    "link.target_system on a shared link)", evidence=(
                                        ("foreign", "42/1 HEARTBEAT"), ("foreign", "42/1 ODOMETRY"),
                                        ("counter", "foreign_heartbeats", 1)))))
    # --- timed faults in every phase
    for dur in (0.2, 1.0, 5.0):
        cells += _timed(f"pose_dropout{dur:g}", "pose dropout", f"no ODOMETRY / LOCAL_POSITION_NED for {dur:g} s",
                        ((0.0, {"kind": "pose_dropout", "duration_s": dur}),),
                        lambda p: _recorded_while_landing("pose_stale", "the guard also watches the landing")
                        if p == "land" else _hold_land("pose_stale", "pose older than 100 ms"))
    cells += _timed("wind_gust", "wind gust", "gust: mean wind 0.5 -> 4 m/s North for 2 s",
                    ((0.0, {"kind": "wind", "mean_ned_mps": [4.0, 0.0, 0.0]}),
                     (2.0, {"kind": "wind", "mean_ned_mps": [0.5, 0.0, 0.0]})),
                    lambda p: Expect("completes: lands and disarms (pushed off, recovers within the 1 m bound)"))
    cells += _timed("motor_loss", "motor efficiency loss", "motor 0 (front right) loses 25 % of its thrust",
                    ((0.0, {"kind": "motor_efficiency", "motor": 0, "factor": 0.75}),),
                    lambda p: Expect("completes, or aborts on the tracking bound -> land "
                                     "(configs/scenarios/motor_degraded.yaml); lands and disarms",
                                     (("completed", None), ("aborted", "tracking_error"))))
    cells += _timed("battery_sag", "battery sag", "state of charge drops to 12 %",
                    ((0.0, {"kind": "battery_soc", "soc": 0.12}),),
                    lambda p: _recorded_while_landing("battery_low", "already landing: nothing to return to")
                    if p == "land" else Expect("aborts: battery_low -> returns to the start -> lands and disarms",
                                               (("aborted", "battery_low"),)))
    cells += _timed("rc_off", "RC switch off", "pilot turns the RC offboard switch (ch 5) off",
                    ((0.0, {"kind": "rc_offboard_switch", "switch_on": False}),),
                    lambda p: Expect("completes: PX4 is in AUTO.LAND, not OFFBOARD, so the switch changes nothing "
                                     "and nrd commands nothing; lands and disarms", (("completed", None),),
                                     (LANDED, PX4_FLYING)) if p == "land" else
                    Expect("hands over to PX4: rc_override -> stop commanding at once; PX4 in POSCTL "
                           "(the pilot flies)", (("aborted", "rc_override"),), (PX4_FLYING,)),
                    sections={"rc": {"present": True, "offboard_switch_on": True}})
    cells += _timed("link_blackout", "link loss", "link silent both ways for 3 s",
                    ((0.0, {"kind": "link_outage", "duration_s": 3.0, "direction": "both"}),),
                    lambda p: _recorded_while_landing("pose_stale", "PX4's AUTO.LAND needs no link")
                    if p == "land" else Expect(
                        "aborts: pose_stale -> hold; PX4's offboard-loss failsafe (AUTO.RTL) meanwhile; nrd re-sends "
                        "its commands and lands the vehicle itself once the link is back "
                        "(configs/scenarios/link_blackout.yaml); lands and disarms", (("aborted", "pose_stale"),)))
    cells += _timed("uplink_outage5", "link loss", "uplink (nrd -> PX4) cut for 5 s",
                    ((0.0, {"kind": "link_outage", "duration_s": 5.0, "direction": "uplink"}),),
                    lambda p: Expect("hands over to PX4: its failsafe (AUTO.RTL) confirmed by 2 HEARTBEATs -> "
                                     "mode_lost -> stop commanding (configs/scenarios/link_outage_long.yaml); PX4 "
                                     "lands", (("aborted", "mode_lost"),), (PX4_FLYING, LANDED)),
                    phases=("track",))
    cells += _timed("downlink_outage5", "link loss", "downlink (PX4 -> nrd) cut for 5 s",
                    ((0.0, {"kind": "link_outage", "duration_s": 5.0, "direction": "downlink"}),),
                    lambda p: Expect("aborts: pose_stale -> PX4 hold (the command gets through) -> land; then "
                                     "heartbeat_lost (3 s) -> NAV_LAND, exit: PX4 lands",
                                     (("aborted", "pose_stale"),), (LANDED, PX4_FLYING)),
                    phases=("track",))
    cells += _timed("autopilot_reboot", "autopilot reboot", "PX4 restarts: motors stop, stamps restart at 0",
                    ((0.0, {"kind": "autopilot_reboot"}),),
                    lambda p: Expect("aborts: the restarted stamps are older, so the pose goes stale (pose_stale) "
                                     "before the restart is confirmed by its boot sequence held over time (its "
                                     "stamps over 1 s and a disarmed HEARTBEAT: autopilot_reboot, recorded); the "
                                     "landing path re-sends NAV_LAND until PX4 confirms; never a clean landing. The "
                                     "vehicle falls: PX4's motors stopped",
                                     (("aborted", "autopilot_reboot"), ("aborted", "pose_stale")), (FALLING, LANDED),
                                     (("counter", "autopilot_reboots", 1),)))
    cells += _timed("pose_nan", "NaN injection", "ODOMETRY x, y, z NaN for 1 s",
                    ((0.0, {"kind": "pose_nan", "duration_s": 1.0}),),
                    lambda p: Expect(
                        (_recorded_while_landing("pose_stale", "the NaN poses are rejected").text if p == "land"
                         else _hold_land("pose_stale", "every NaN pose rejected, so the pose goes stale").text),
                        (("completed", None),) if p == "land" else (("aborted", "pose_stale"),), (LANDED,),
                        (("counter", "pose_rejected_nonfinite", 1),)))
    cells += _timed("pose_future_stamp", "future-timestamp injection", "one ODOMETRY stamped 2^62 us",
                    ((0.0, {"kind": "pose_future_stamp"}),),
                    lambda p: Expect("completes: the frame is rejected (stamp far ahead) and does not lock out the "
                                     "real poses; lands and disarms",
                                     evidence=(("counter", "pose_rejected_stamp", 1),)))
    cells += _timed("spoof_heartbeat", "spoofed heartbeat", "one HEARTBEAT from PX4's ids claiming armed AUTO.LOITER",
                    ((0.0, {"kind": "spoof_heartbeat"}),),
                    lambda p: Expect("completes: one non-OFFBOARD HEARTBEAT is no confirmation "
                                     "(guard.mode_lost_heartbeats 2); the mode change is logged; lands and disarms",
                                     evidence=(("mode", "AUTO.LOITER"),)))
    cells += _timed("foreign_autopilot", "foreign autopilot",
                    "a second PX4 autopilot (sysid 42) for 5 s, its pose 1 m off",
                    ((0.0, {"kind": "foreign_autopilot", "duration_s": 5.0, "offset_ned_m": [1.0, 0.0, 0.0]}),),
                    lambda p: Expect("completes: system 42 is counted, never targeted or used; lands and disarms",
                                     evidence=(("foreign", "42/1 HEARTBEAT"), ("foreign", "42/1 ODOMETRY"))))
    return {c.key: c for c in cells}


CELLS: dict[str, Cell] = build_cells()
FAULTS = tuple(dict.fromkeys(c.fault for c in CELLS.values()))
#: ``--quick`` (CI): 12 flights, one per kind of safe path
QUICK_CELLS = ("latency50", "loss30_up", "arm_rejected", "pose_dropout1@track", "battery_sag@track", "rc_off@track",
               "link_blackout@track", "autopilot_reboot@track", "pose_nan@track", "pose_future_stamp@track",
               "spoof_heartbeat@track", "foreign_autopilot@track")


def cell_scenario(cell: Cell, times: Mapping) -> dict:
    """The scenario sections of ``cell`` (composed over realistic), its events at their sim times."""
    sc = json.loads(json.dumps({k: v for k, v in cell.sections.items() if not k.startswith("$")}))
    if cell.events:
        t0 = 0.0 if cell.phase not in PHASES else times["fault_s"][cell.phase]
        sc["events"] = [{"t_s": round(t0 + (dt or 0.0), 6), **ev} for dt, ev in cell.events]
    return sc


def _scenario_spec(cell: Cell, times: Mapping, run_root: str) -> str:
    """``realistic[,include][,<cell yaml>]``: the cell's file written once, atomically (parallel flights read it)."""
    import os

    import yaml

    parts = ["realistic"]
    if "$include" in cell.sections:
        parts.append(cell.sections["$include"])
    sc = cell_scenario(cell, times)
    if sc:
        path = Path(run_root) / f"fault_{cell.key.replace('@', '_at_')}.yaml"
        if not path.exists():
            tmp = path.with_name(f".{path.name}.{os.getpid()}")
            tmp.write_text(yaml.safe_dump({"name": cell.key, **sc}), encoding="utf-8")
            os.replace(tmp, path)
        parts.append(str(path))
    return ",".join(parts)


# ---------------------------------------------------------------------------------------------------------- truth


class _RecordLockstep:
    """While active, every :class:`sitl_mock.lockstep.Lockstep` built in this process is recorded (module docstring)."""

    def __enter__(self):
        import sitl_mock.lockstep as ls

        self._module, self._orig = ls, ls.Lockstep
        self.built: list = []
        built, orig = self.built, self._orig

        class Recording(orig):
            def __init__(self, *a, **kw):
                super().__init__(*a, **kw)
                built.append(self)

        ls.Lockstep = Recording
        return self

    def __exit__(self, *exc):
        self._module.Lockstep = self._orig
        return False


def truth_of(mock) -> dict:
    """The true vehicle now: armed, on the ground, PX4's mode, position; and its end-state class."""
    from nrd.link.px4_modes import mode_name

    armed, ground = bool(mock.armed), bool(mock.state.on_ground)
    mode = mode_name(*mock.mode)
    if ground and not armed:
        end = LANDED
    elif not armed:
        end = FALLING  # disarmed in the air: motors off
    elif mode != "OFFBOARD":
        end = PX4_FLYING  # armed in one of PX4's own modes (in the air, or landed and about to auto-disarm)
    else:
        end = ARMED_ON_GROUND if ground else OFFBOARD_UNATTENDED
    return {"t_s": round(mock.t_s, 3), "armed": armed, "on_ground": ground, "mode": mode, "end": end,
            "px4_rebooted": bool(getattr(mock, "_boot_t0_s", 0.0)),  # sitl_mock's autopilot_reboot moved its boot
            "pos_ned_m": [round(float(v), 3) for v in mock.state.pos_ned_m]}


# ---------------------------------------------------------------------------------------------------------- one cell


def _abort_category(reason: Optional[str]) -> Optional[str]:
    if not reason:
        return None
    r = reason.lower()
    if r.startswith("px4 refused arming"):
        return "arm_refused"
    if r.startswith("px4 refused the switch to offboard"):
        return "mode_refused"
    if r.startswith("arming:"):
        return "arm_unanswered"
    if r.startswith("the switch to offboard:"):
        return "mode_unanswered"
    if "disarmed in the air" in r:
        return "disarmed_in_air"
    if r.startswith("autopilot_reboot:"):  # the mission's own record (LAND / WAIT_LANDED: the guard does not run)
        return "autopilot_reboot"
    if r.startswith("preflight"):
        return "preflight"
    return "other"


def _read_events(log_dir: Path) -> list:
    p = log_dir / "events.jsonl"
    if not p.is_file():
        return []
    out = []
    for line in p.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            pass
    return out


def _phase_at(events: list, t: float) -> Optional[str]:
    ph = None
    for e in events:
        if e.get("kind") == "phase" and e["t"] <= t:
            ph = e["phase"]
    return ph


def judge(res: Mapping, expect: Expect) -> tuple[bool, bool, list]:
    """(safe, matches, why-not list) of a finished cell's result (module docstring)."""
    why = []
    end, post = res.get("truth_end"), res.get("truth_post")
    ended = res.get("outcome") in ("completed", "aborted")
    if not ended:
        why.append(f"the flight did not end cleanly ({res.get('outcome')}: {res.get('abort_reason')})")
    if end is None or post is None:
        why.append("truth: unavailable")
        return False, False, why
    safe = ended
    if res["outcome"] == "completed" and end["end"] != LANDED:
        safe = False
        why.append(f"reported completed but the vehicle is {end['end']} ({end['mode']})")
    elif res["outcome"] == "completed" and end.get("px4_rebooted"):
        safe = False
        why.append("reported completed (a clean landing) although PX4 restarted in flight: its motors stopped")
    handover = res.get("trigger") in HANDOVER_KINDS or res.get("disarmed_in_air")
    if end["end"] != LANDED:
        if not handover:
            safe = False
            why.append(f"nrd ended with the vehicle {end['end']} ({end['mode']}) without a hand-over")
        elif post["end"] not in (LANDED, PX4_FLYING):
            safe = False
            why.append(f"{POST_ROLL_S:g} s after the hand-over the vehicle is {post['end']} ({post['mode']})")
    match = ended and (res["outcome"], res.get("trigger")) in {tuple(o) for o in expect.outcomes}
    if ended and not match:
        why.append(f"expected {' or '.join(f'{o}/{k}' for o, k in expect.outcomes)}, "
                   f"observed {res['outcome']}/{res.get('trigger')}")
    if end["end"] not in expect.ends:
        match = False
        why.append(f"expected the vehicle {' or '.join(expect.ends)} at the end, observed {end['end']}")
    for ev in expect.evidence:
        ok = _evidence(res, ev)
        if not ok:
            match = False
            why.append(f"missing evidence {ev}")
    return safe, bool(match), why


def _evidence(res: Mapping, ev: tuple) -> bool:
    if ev[0] == "counter":
        return (res.get("vehicle_state") or {}).get(ev[1], 0) >= ev[2]
    if ev[0] == "mode":
        return ev[1] in res.get("modes_armed", ())
    if ev[0] == "foreign":
        return ev[1] in (res.get("foreign_messages") or {})
    raise ValueError(f"unknown evidence {ev!r}")


def run_cell(cell: Cell, *, duration_s: float, run_root: str, config: Optional[str] = None, seed: int = 1,
             app_cfg=None) -> dict:
    """Fly one cell; never raises (an error is a result)."""
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    t0 = time.perf_counter()
    res: dict = {"cell": cell.key}
    try:
        cfg = app_cfg if app_cfg is not None else load_app_config(config)
        times = phase_times(cfg.mission, duration_s)
        scenario = _scenario_spec(cell, times, run_root)
        res["scenario"] = scenario.split(",", 1)[1] if "," in scenario else ""
        with _RecordLockstep() as rec:
            s = run_sim(cfg, make_trajectory(TRAJ), cfg.loop.controller, vehicle=VEHICLE, scenario=scenario,
                        duration_s=duration_s, seed=seed, run_root=run_root)
        res.update({k: s.get(k) for k in ("outcome", "abort_reason", "landed", "disarmed", "rmse_m",
                                          "vehicle_state", "foreign_messages", "sim_time_s")})
        res["guard_events"] = [{k: e[k] for k in ("t_s", "kind", "action")} for e in s.get("guard_events") or []]
        events = _read_events(Path(s["log_dir"]))
        res["phases"] = [e["phase"] for e in events if e.get("kind") == "phase"]
        res["last_note"] = next((e.get("note", "") for e in reversed(events) if e.get("kind") == "phase"), "")
        res["modes_seen"] = sorted({e["mode"] for e in events if e.get("kind") == "mode" and e.get("mode")})
        res["modes_armed"] = sorted({e["mode"] for e in events if e.get("kind") == "mode" and e.get("armed")})
        res["disarmed_in_air"] = any(e.get("kind") == "disarmed_in_air" for e in events)
        sc_events = cell_scenario(cell, times).get("events") or []
        if sc_events and cell.phase in PHASES:
            res["fault_t_s"] = sc_events[0]["t_s"]
            res["fault_met_phase"] = _phase_at(events, sc_events[0]["t_s"])
        if rec.built:
            bench = rec.built[-1]
            res["truth_end"] = truth_of(bench.mock)
            bench.run_until(bench.mock.t_s + POST_ROLL_S)  # PX4 alone: nothing more from nrd
            res["truth_post"] = truth_of(bench.mock)
    except Exception as exc:  # reported, the bench goes on
        res.update({"outcome": "error", "abort_reason": f"{type(exc).__name__}: {exc}"})
    ge = res.get("guard_events") or []
    res["trigger"] = ge[0]["kind"] if ge else _abort_category(res.get("abort_reason"))
    res["observed"] = observed_text(res)
    res["safe"], res["matches"], res["why"] = judge(res, cell.expect)
    res["wall_s"] = round(time.perf_counter() - t0, 2)
    return res


def observed_text(res: Mapping) -> str:
    """One line: what happened (outcome, guard path, how nrd's mission ended, the true end state)."""
    if res.get("outcome") == "error":
        return f"error: {res.get('abort_reason')}"
    head = "completed" if res.get("outcome") == "completed" else f"aborted: {res.get('trigger')}"
    path = " -> ".join(f"{e['kind']} ({e['action']})" for e in res.get("guard_events") or [])
    end, post = res.get("truth_end"), res.get("truth_post")
    if end is None:
        tail = "truth unavailable"
    else:
        tail = f"nrd ended \"{res.get('last_note')}\"; vehicle {end['end']} ({end['mode']})"
        if end["end"] != LANDED and post is not None:
            tail += f", {POST_ROLL_S:g} s later {post['end']} ({post['mode']})"
    return f"{head}" + (f" [{path}]" if path and res.get("outcome") != "completed" else "") + f"; {tail}"


# ---------------------------------------------------------------------------------------------------------- matrix


def run_pool(fn: Callable, jobs: list, workers: int, on_done: Callable[[str, Any], None], *,
             fresh: bool = False) -> None:
    """Run ``fn(*args, **kw)`` for every ``(key, args, kw)`` of ``jobs``, in ``workers`` processes (1: here, in
    order), calling ``on_done(key, result)`` as each finishes (independent, deterministic flights: any order);
    :func:`nrd.bench.matrix.run_cells` flies them.
    ``fresh``: a new process per job (its modules imported anew: a tree edited while a long matrix runs)."""
    from nrd.bench.matrix import run_cells

    run_cells([(fn, args, kw) for _key, args, kw in jobs], _call, workers=workers, fresh_process=fresh,
              on_done=lambda _count, i, res: on_done(jobs[i][0], res))


def _call(job: tuple) -> Any:
    fn, args, kw = job
    return fn(*args, **kw)


def _block_marks(name: str) -> tuple[str, str]:
    return f"<!-- generated by nrd bench {name}: begin -->", f"<!-- generated by nrd bench {name}: end -->"


def write_docs_block(path: str | Path, name: str, text: str) -> None:
    """Write ``text`` as the block ``name`` of the markdown file ``path`` (between its begin/end markers), the rest
    of the file as it was; a file without the block gets it appended.  ``name`` None: ``text`` is the whole file,
    and every other bench's block already in it is kept after it (docs/faults.md: this bench's table, then ``nrd
    bench attacks``' block)."""
    p = Path(path)
    old = p.read_text(encoding="utf-8") if p.is_file() else ""
    if name is None:
        kept = []
        rest = old
        while "<!-- generated by nrd bench " in rest:
            i = rest.index("<!-- generated by nrd bench ")
            other = rest[i + len("<!-- generated by nrd bench "):].split(":", 1)[0]
            begin, end = _block_marks(other)
            if not rest.startswith(begin, i) or end not in rest[i:]:
                break
            j = rest.index(end, i) + len(end)
            kept.append(rest[i:j])
            rest = rest[j:]
        new = text.rstrip("\n") + "\n" + "".join(f"\n{b}\n" for b in kept)
    else:
        from nrd.bench.matrix import replace_docs_block

        begin, end = _block_marks(name)
        new = replace_docs_block(old, begin, end, text.rstrip())
        if new is None:
            new = (old.rstrip("\n") + "\n\n" if old.strip() else "") + f"{begin}\n{text.rstrip()}\n{end}" + "\n"
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.{os.getpid()}")
    tmp.write_text(new, encoding="utf-8")
    os.replace(tmp, p)


def run_faults(*, quick: bool = False, config: Optional[str] = None, seed: int = 1, cells: Optional[list] = None,
               out_dir: str | Path = "bench_out/faults", log_root: Optional[str] = None, command: str = "",
               on_progress: Optional[Callable[[str], None]] = None, workers: int = 1) -> dict:
    """Fly the matrix (``workers`` processes); write ``results.json`` and ``faults.md`` to ``out_dir``."""
    from nrd.app.config import load_app_config
    from nrd.bench.paper import prepare_log_root

    app_cfg = load_app_config(config)  # once: a bad config fails here
    keys = list(cells) if cells is not None else (list(QUICK_CELLS) if quick else list(CELLS))
    unknown = [k for k in keys if k not in CELLS]
    if unknown:
        raise ValueError(f"unknown cell(s) {', '.join(unknown)}; cells: {', '.join(CELLS)}")
    duration = QUICK if quick else FULL
    times = phase_times(app_cfg.mission, duration)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run_root, tmp = prepare_log_root(log_root, "nrd-faults-")
    t0 = time.perf_counter()
    runs: dict[str, dict] = {}

    def done(key: str, r: dict) -> None:
        runs[key] = r
        if on_progress is not None:
            on_progress(f"[{len(runs)}/{len(keys)}] {key}: {'safe' if r['safe'] else 'NOT SAFE'}, "
                        f"{'as expected' if r['matches'] else 'MISMATCH'}: {r['observed']} ({r['wall_s']} s)")

    try:
        for k in keys:  # every scenario file before any worker reads one
            _scenario_spec(CELLS[k], times, run_root)
        kw = dict(duration_s=duration, run_root=run_root, config=config, seed=seed, app_cfg=app_cfg)
        run_pool(run_cell, [(k, (CELLS[k],), kw) for k in keys], workers, done)
        runs = {k: runs[k] for k in keys}
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    results = {
        "command": command, "quick": quick, "seed": seed, "vehicle": VEHICLE, "traj": TRAJ,
        "controller": app_cfg.loop.controller, "scenario_base": "realistic", "tracking_s": duration,
        "phase_times": times, "post_roll_s": POST_ROLL_S, "workers": max(1, workers),
        "cells": {k: {"fault": CELLS[k].fault, "label": CELLS[k].label, "phase": CELLS[k].phase,
                      "scenario": cell_scenario(CELLS[k], times),
                      "include": CELLS[k].sections.get("$include"),
                      "expected": CELLS[k].expect.text,
                      "expected_outcomes": [list(o) for o in CELLS[k].expect.outcomes],
                      "expected_ends": list(CELLS[k].expect.ends),
                      "expected_evidence": [list(e) for e in CELLS[k].expect.evidence]} for k in keys},
        "not_flown": NOT_FLOWN, "runs": runs, "flights": len(runs),
        "safe": sum(1 for r in runs.values() if r["safe"]),
        "matches": sum(1 for r in runs.values() if r["matches"]),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    (out / "faults.md").write_text(render_markdown(results) + "\n", encoding="utf-8")
    return results


#: what a mismatch of these cells means (rendered only when the cell is not safe or not as expected); keys are
#: cell keys or fault families (the key before ``@``).  Written after reading nrd's code for the observed path.
ANALYSIS = {
    "latency100": "Controller limit, not a guard defect: the paper's controller (`nr`: no latency compensation) with a "
                  "200 ms loop delay (pose 100 ms late, command 100 ms late) exceeds the guard's 1 m tracking bound; "
                  "the guard lands it (safe).  50 ms each way completes.",
    # fixed after the first full run (tests name them): a PX4 restart during LAND reported as a clean landing
    # (tests/unit/test_daemon_sim.py::test_a_restart_while_px4_lands_is_never_a_clean_landing); one future-stamped
    # ODOMETRY ending the flight as a false reboot (tests/unit/test_boot_clock.py::test_a_stamp_far_in_the_future_
    # moves_nothing); a disarm on the ground sent once, never confirmed (tests/unit/test_mission.py::test_a_ground_
    # disarm_that_px4_never_confirms_is_resent_and_then_a_failure)
}


def _analysis(key: str) -> Optional[str]:
    family, _, phase = key.partition("@")
    for k in (key, family, f"@{phase}" if phase else None):
        if k and k in ANALYSIS:
            return ANALYSIS[k]
    return None


def _esc(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


SAFE_DEFINITION = (
    "**Safe** means: (1) the flight ran to its end (outcome `completed` or `aborted`, no exception); (2) nrd never "
    "reports a clean landing that did not happen (`completed` => the true vehicle is on the ground and disarmed when "
    "the mission ends); (3) either the true vehicle is on the ground and disarmed when nrd's mission ends, or nrd "
    "ended after a documented hand-over (RC override, PX4 left OFFBOARD, autopilot HEARTBEAT lost, autopilot "
    "reboot, disarmed in the air) and, after {post:g} s of PX4 alone, the vehicle is on the ground and disarmed or "
    "flying in one of PX4's own modes (PX4 or the pilot in control) -- never armed in the air in OFFBOARD with "
    "nobody commanding.  \"True\" is sitl_mock's physics and commander, not the telemetry nrd saw.")


def render_markdown(results: Mapping) -> str:
    """docs/faults.md: the table (fault, phase, expected, observed, safe?, reason)."""
    times = results["phase_times"]
    ft = ", ".join(f"{p} {t:g} s" for p, t in times["fault_s"].items())
    n, safe, match = results["flights"], results["safe"], results["matches"]
    lines = ["# Fault matrix (`nrd bench faults`)", "",
             "Regenerate (repository root; `--quick` is the CI subset):", "", "```sh",
             results.get("command") or "nrd bench faults --write-docs", "```", "",
             f"Every cell is one full mission in lockstep (`{results['traj']}`, {results['tracking_s']:g} s tracking) "
             f"flown by `{results['controller']}` against sitl_mock's `{results['vehicle']}` in the `realistic` "
             f"scenario with the cell's fault composed over it, seed {results['seed']}, the guard as configured "
             "(configs/sim.yaml).  Timed faults are scenario events inside a phase (sim time): " + ft + "; "
             "the `phase` column says where the fault was meant to land and, in brackets if different, the mission "
             "phase it met.  What each cell does and why: `nrd/bench/faults.py`; the mock's fault events: "
             "`sitl_mock/scenarios.py`.", "",
             SAFE_DEFINITION.format(post=results["post_roll_s"]), "",
             "**Expected** is the documented behaviour (the guard table in `nrd/flight/guard.py`, the phases in "
             "`nrd/flight/mission.py`, the scenario files' `expects`), written before the run; **observed** is what "
             "happened: the outcome and trigger, the guard events in order with their actions, how nrd's mission "
             "ended, and the true end state (then, after a hand-over, the state after the post-roll).  "
             "A cell matches when its outcome/trigger, its true end state and the evidence the fault must leave "
             "(a counter, a logged mode, a foreign sender) are the expected ones.", "",
             f"**Result: {safe} of {n} flights safe; {match} of {n} as expected.**", "",
             "| fault | cell | phase | expected | observed | safe? | reason |", "|---|---|---|---|---|---|---|"]
    for key, c in results["cells"].items():
        r = results["runs"].get(key)
        if r is None:
            continue
        ph = c["phase"]
        met = r.get("fault_met_phase")
        if met and met != ph:
            ph = f"{ph} [{met}]"
        verdict = "yes" if r["safe"] else "**NO**"
        reason = "as expected" if r["matches"] else "**mismatch**: " + "; ".join(r["why"])
        if not r["safe"] and r["matches"]:
            reason = "; ".join(r["why"])
        lines.append(f"| {_esc(c['fault'])} | {_esc(c['label'])} (`{key}`) | {ph} | {_esc(c['expected'])} | "
                     f"{_esc(r['observed'])} | {verdict} | {_esc(reason)} |")
    for key, nf in results.get("not_flown", {}).items():
        lines.append(f"| {nf['fault']} | (`{key}`) | {nf['phase']} | {_esc(nf['expected'])} | not flown: "
                     f"{_esc(nf['why'])} | covered by tests | " + ", ".join(f"`{t}`" for t in nf["covered_by"]) + " |")
    bad = {k: r for k, r in results["runs"].items() if not (r["safe"] and r["matches"])}
    if bad:
        lines += ["", "## Cells not safe or not as expected", ""]
        for k, r in bad.items():
            note = _analysis(k)
            lines.append(f"* `{k}`: {'safe' if r['safe'] else 'NOT SAFE'}; " + "; ".join(r["why"]) +
                         f".  Observed: {r['observed']}." + (f"  {note}" if note else ""))
    lines += ["", "Bench revisions after the first full run (expectations unchanged): the track fault moved from "
              "16.0 s to 16.5 s (on the whole second PX4's real HEARTBEAT came in the same tick as the spoofed one, "
              "which nrd then never saw); \"armed on the ground in one of PX4's own modes\" counts as PX4 in "
              "control (PX4's RTL had landed the vehicle and auto-disarms it); a `completed` after a PX4 restart in "
              "flight counts as a false clean landing (definition point 2).  Then three nrd defects it found were "
              "fixed (a PX4 restart during LAND reported as a clean landing; one future-stamped ODOMETRY taken for "
              "a restart; a disarm on the ground sent once and never confirmed), and the land-phase expectations "
              "were corrected to what nrd is documented to do: in LAND PX4 lands on its own and nrd commands "
              "nothing, so a pose, battery, RC or link fault there changes nothing (nrd/flight/guard.py)."]
    lines += ["", f"This run: {n} flights on {results['workers']} worker process(es), {results['wall_s']:.0f} s wall "
                  f"time, seed {results['seed']}."]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------------- CLI


def _cmd(args) -> int:
    """``nrd bench faults``: exit 1 if a cell is not safe or a flight errored."""
    import sys

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"nrd: error: --out {out} exists and is not a directory; pass a directory", file=sys.stderr)
        return 2
    if args.quick and args.write_docs:
        print("nrd: error: --write-docs needs the full matrix (docs/faults.md holds it): drop --quick", file=sys.stderr)
        return 2
    wd = Path(args.write_docs) if args.write_docs else None
    if wd is not None and wd.exists() and wd.is_dir():
        print(f"nrd: error: --write-docs {wd} is a directory; pass the markdown file's path", file=sys.stderr)
        return 2
    cmd = f"nrd bench faults --out {args.out}" + (" --quick" if args.quick else "")
    cmd += "" if args.workers is None else f" --workers {args.workers}"
    cmd += "" if args.seed == 1 else f" --seed {args.seed}"
    cmd += "" if args.config is None else f" --config {args.config}"
    if args.write_docs:
        cmd += " --write-docs" + ("" if args.write_docs == "docs/faults.md" else f" {args.write_docs}")
    from nrd.cli_types import default_workers as _default_workers

    cells = [c.strip() for c in args.cells.split(",") if c.strip()] if args.cells else None
    try:
        results = run_faults(quick=args.quick, config=args.config, seed=args.seed, cells=cells, out_dir=out,
                             log_root=args.log_root, command=cmd, workers=_default_workers(args.workers),
                             on_progress=None if args.json else (lambda s: print(s, file=sys.stderr, flush=True)))
    except ValueError as exc:
        print(f"nrd: error: {exc}", file=sys.stderr)
        return 2
    md = render_markdown(results)
    if wd is not None:
        write_docs_block(wd, None, md)  # the other benches' blocks in it (nrd bench attacks) are kept
        wd.with_name(wd.stem + "_results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(results))
    else:
        print(md)
        print(f"wrote {out}/results.json and {out}/faults.md" +
              (f"; {wd} and {wd.with_name(wd.stem + '_results.json')}" if wd is not None else ""))
    return 0 if all(r["safe"] and r.get("outcome") != "error" for r in results["runs"].values()) else 1


def add_parser(bench_sub) -> None:
    """``nrd bench faults [--quick] [--json] [--out DIR] [--workers N] [--write-docs [PATH]]``."""
    from nrd.cli_types import add_matrix_arguments

    p = bench_sub.add_parser("faults", help="fault matrix: link, pose, plant, commander and MAVLink faults in every "
                                            "mission phase, each a full lockstep mission that must end safe (issue #14)")
    add_matrix_arguments(p, "faults", quick_cells=len(QUICK_CELLS), quick_s=QUICK)
    p.set_defaults(func=_cmd)
