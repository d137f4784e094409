"""The fleet's coordination over its vehicles' daemons: two gates, one shared start, a separation guard, one abort.

Called once per shared clock tick (:meth:`FleetCoordinator.step`, from every daemon's ``tick_hook``; a second
call at the same time does nothing), it reads the daemons' missions and vehicle states and acts only through
their public requests:

1. **Abort for all.**  A vehicle whose mission aborted (its own guard: link, pose, geofence, RC...; a signal;
   a refusal) makes every other vehicle land by its own safe path: guard event ``fleet_abort`` (hold, then land;
   on the ground: nothing is armed).  Once aborted, the fleet never releases a gate again.
2. **Arm gate** (``Mission.hold_arm``): no vehicle leaves STREAM (OFFBOARD, arming) before every one streams
   setpoints and has done so for ``mission.stream_before_offboard_s``; then the plan is checked again with the
   measured ground positions (``plan_check``: :mod:`nrd.fleet.plan`) and refused (every vehicle aborts on the
   ground, nothing armed) if it breaks the minimum separation.
3. **Track gate** (``Mission.hold_track``): tracking starts for every vehicle at one shared time (the next tick
   after the last one settled: within ``settle_tolerance_m`` of its start point, slower than ``settle_speed_mps``,
   for at least ``mission.settle_s``).  Equal durations then return and land them together.
4. **Separation guard**: every tick with a vehicle airborne, each vehicle's room position (its pose plus its
   origin, extrapolated by the pose's age) and velocity, predicted over ``horizon_s``
   (:func:`nrd.fleet.separation.breaches`); a pair predicted closer than ``guard_m`` is held and landed (guard
   event ``separation``) and every other vehicle lands (``fleet_abort``).
Both gates time out after ``sync_timeout_s`` (a fleet abort naming who was waited for).

Records: :attr:`min_separation_m` (the closest pair while any of it was airborne, with the pair and the time),
:attr:`events` (what it did, for the fleet's events), nothing else; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import combinations
from typing import Callable, Optional, Sequence

import numpy as np

from nrd.fleet.separation import breaches
from nrd.flight.mission import Phase

__all__ = ["FleetMember", "FleetCoordinator", "GateSettings"]

#: the shared start lies this many loop periods after the tick that releases it (every daemon has it by then)
_START_LEAD_PERIODS = 2


@dataclass
class FleetMember:
    """One vehicle as the coordinator sees it: its name, its daemon, where its local origin sits in the room."""

    name: str
    daemon: object
    origin_room_ned_m: tuple


@dataclass(frozen=True)
class GateSettings:
    settle_tolerance_m: float = 0.15
    settle_speed_mps: float = 0.2
    sync_timeout_s: float = 30.0
    guard_m: float = 0.3
    horizon_s: float = 0.5
    period_s: float = 0.01
    #: the shared start lies this long after the tick that releases it (None: two loop periods; a fleet of services
    #: needs the requests to reach every computer first)
    start_lead_s: Optional[float] = None


@dataclass
class FleetCoordinator:
    members: Sequence[FleetMember]
    settings: GateSettings = field(default_factory=GateSettings)
    #: the plan with the measured ground positions {name: local NED} -> a SeparationPlan (``ok``, ``describe()``)
    plan_check: Optional[Callable[[dict], object]] = None
    state: str = "arm_gate"  #: arm_gate -> track_gate -> tracking; "aborted" once anything aborted
    aborted_by: Optional[str] = None
    abort_reason: Optional[str] = None
    refused: Optional[str] = None  #: the live plan's refusal (nothing armed)
    live_plan: Optional[object] = None
    t_start_tracking: Optional[float] = None
    min_separation_m: float = math.inf
    min_separation_pair: tuple = ("", "")
    min_separation_t: Optional[float] = None
    breach: Optional[dict] = None
    events: list = field(default_factory=list)
    _t_last: float = -math.inf
    _gate_since: Optional[float] = None

    def __post_init__(self) -> None:
        for m in self.members:
            m.daemon.mission.hold_arm = True
            m.daemon.mission.hold_track = True

    # --- the tick ------------------------------------------------------------------------------------

    def step(self, t: float) -> None:
        if t <= self._t_last:
            return
        self._t_last = t
        self._abort_fan_out(t)
        if self.state == "arm_gate":
            self._arm_gate(t)
        elif self.state == "track_gate":
            self._track_gate(t)
        self._separation(t)

    def abort_all(self, t: float, reason: str, *, by: Optional[str] = None, pair: tuple = ()) -> None:
        """Every vehicle not finished lands by its own safe path (``fleet_abort``; ``by``, the vehicle that aborted,
        is on its own already); a breaching ``pair`` gets ``separation`` instead.  The first abort is the one
        recorded and the gates stay shut; a later breach still stops its pair."""
        first = self.state != "aborted"
        if not first and not pair:
            return
        if first:
            self.state = "aborted"
            self.aborted_by, self.abort_reason = ("+".join(pair) if pair else by), reason
            self.events.append((t, "fleet_abort", {"by": self.aborted_by, "reason": reason}))
        for m in self.members:
            if m.name in pair:
                m.daemon.request_guard("separation", reason.removeprefix("separation: "))
            elif first and m.name != by and not m.daemon.mission.finished:
                m.daemon.request_guard("fleet_abort", reason if by is None else f"{by}: {reason}")

    def _abort_fan_out(self, t: float) -> None:
        if self.state == "aborted":
            return
        for m in self.members:
            mission = m.daemon.mission
            if mission.outcome == "aborted" or (mission.finished and self.state != "tracking"):
                self.abort_all(t, mission.abort_reason or "its mission ended before the fleet's", by=m.name)
                return

    # --- the gates -------------------------------------------------------------------------------------

    def _waited_too_long(self, t: float, waiting: list[str], what: str) -> bool:
        if self._gate_since is None:
            self._gate_since = t
        if t - self._gate_since > self.settings.sync_timeout_s:
            self.abort_all(t, f"fleet: {', '.join(waiting)} not {what} within {self.settings.sync_timeout_s:g} s "
                              "(sync_timeout_s)")
            return True
        return False

    def _arm_gate(self, t: float) -> None:
        waiting = []
        for m in self.members:
            mission = m.daemon.mission
            if mission.phase != Phase.STREAM or t - mission.t_phase < mission.times.stream_before_offboard_s:
                waiting.append(m.name)
        if waiting:
            self._waited_too_long(t, waiting, "streaming")
            return
        if self.plan_check is not None:
            grounds = {m.name: tuple(float(v) for v in m.daemon.vehicle.pose.pos_ned_m) for m in self.members}
            plan = self.live_plan = self.plan_check(grounds)
            if not plan.ok:
                self.refused = f"the plan from the measured ground positions: {plan.describe()}"
                self.abort_all(t, f"fleet: refused before arming: {self.refused}")
                return
        self.state, self._gate_since = "track_gate", None
        self.events.append((t, "fleet_gate", {"gate": "arm", "note": "every vehicle streams: arming"}))
        for m in self.members:
            m.daemon.mission.hold_arm = False

    def _settled(self, m: FleetMember, t: float) -> bool:
        mission, v = m.daemon.mission, m.daemon.vehicle
        pose, ref = v.pose, mission.reference
        if mission.phase != Phase.SETTLE or ref is None or pose is None:
            return False
        if t - mission.t_phase < mission.times.settle_s:
            return False
        s = self.settings
        err = float(np.linalg.norm(np.asarray(pose.pos_ned_m, dtype=float) - ref.start_ned_m))
        speed = float(np.linalg.norm(np.asarray(pose.vel_ned_mps, dtype=float)))
        return err <= s.settle_tolerance_m and speed <= s.settle_speed_mps

    def _track_gate(self, t: float) -> None:
        waiting = [m.name for m in self.members if not self._settled(m, t)]
        if waiting:
            self._waited_too_long(t, waiting, "settled at their start points")
            return
        lead = self.settings.start_lead_s
        t0 = t + (lead if lead is not None else _START_LEAD_PERIODS * self.settings.period_s)
        self.state, self.t_start_tracking = "tracking", t0
        self.events.append((t, "fleet_gate", {"gate": "track", "t_start_s": t0,
                                              "note": "every vehicle settled: tracking starts together"}))
        for m in self.members:
            m.daemon.mission.start_tracking_at(t0)

    # --- the separation guard ------------------------------------------------------------------------------

    def room_state(self, m: FleetMember, t: float):
        """(room position extrapolated to ``t`` by the pose's age (at most 1 s), velocity) or None."""
        pose = m.daemon.vehicle.pose
        if pose is None:
            return None
        age = min(max(t - pose.t_recv, 0.0), 1.0)
        v = np.asarray(pose.vel_ned_mps, dtype=float)
        p = np.asarray(pose.pos_ned_m, dtype=float) + np.asarray(m.origin_room_ned_m, dtype=float) + v * age
        return p, v

    def _separation(self, t: float) -> None:
        airborne = {m.name for m in self.members if m.daemon.mission.phase in Phase.AIRBORNE
                    or m.daemon.mission.phase in (Phase.LAND, Phase.WAIT_LANDED)}
        if not airborne or len(self.members) < 2:
            return
        states = {}
        for m in self.members:
            st = self.room_state(m, t)
            if st is not None:
                states[m.name] = st
        positions = {k: p for k, (p, _) in states.items()}
        for (a, pa), (b, pb) in combinations(sorted(positions.items()), 2):
            if a in airborne or b in airborne:
                d = float(np.linalg.norm(pb - pa))
                if d < self.min_separation_m:
                    self.min_separation_m, self.min_separation_pair, self.min_separation_t = d, (a, b), t
        if self.breach is not None:
            return
        found = [br for br in breaches(states, self.settings.guard_m, self.settings.horizon_s)
                 if br.a in airborne or br.b in airborne]
        if not found:
            return
        br = found[0]
        self.breach = {"t_s": t, "pair": [br.a, br.b], "distance_m": br.distance_m, "predicted_m": br.predicted_m,
                       "t_ahead_s": br.t_ahead_s}
        reason = (f"{br.a} and {br.b} {br.distance_m:.2f} m apart, predicted {br.predicted_m:.2f} m in "
                  f"{br.t_ahead_s:.2f} s (guard_separation_m {self.settings.guard_m:g})")
        self.events.append((t, "separation", dict(self.breach, reason=reason)))
        self.abort_all(t, f"separation: {reason}", pair=(br.a, br.b))
