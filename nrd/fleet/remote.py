"""A fleet of vehicles that each run ``nrd serve`` on their own computer, coordinated from the ground.

The channel is each service's own control socket (nrd.service.control: a Unix socket, mode 0660, the protocol of
nrd.service.protocol), reached from the ground computer through OpenSSH's socket forwarding::

    ssh -N -L /tmp/alpha.sock:/run/nrd/alpha/ctl.sock pi@alpha      # one per vehicle; the fleet file's service:

so the authentication and encryption are SSH's (keys, known hosts), nothing home-made, and no new listener opens
on a vehicle.  Each vehicle's service flies its own mission (its own link, guard, failsafes: it never depends on
the ground to be safe); the ground starts them held (``fleet_start``), releases the arm gate (``fleet_release``),
gives the shared start on the wall clock (``fleet_track``: the computers' clocks synchronized, e.g. chrony), polls
``fleet_state`` every ``POLL_S`` for the separation guard, and lands them all (``fleet_guard``).  A vehicle whose
service stops answering for ``LOST_AFTER_S`` counts as aborted: every other vehicle lands (its own service goes on
by its own guard).

:class:`RemoteDaemon` is what :class:`nrd.fleet.coordinator.FleetCoordinator` reads of a local daemon (mission
phase and gates, the pose, ``request_guard``), kept from the polls, with the ground clock's times.
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

__all__ = ["RemoteDaemon", "request", "POLL_S", "LOST_AFTER_S"]

#: how often the ground reads every vehicle's state, s
POLL_S = 0.05
#: a service silent this long counts as lost (its vehicle aborted, for the fleet), s
LOST_AFTER_S = 1.5
_TIMEOUT_S = 1.0


async def request(path: Path, req: dict, timeout_s: float = _TIMEOUT_S) -> dict:
    """One request line to a control socket, its answer (OSError / asyncio.TimeoutError when it does not answer)."""
    reader, writer = await asyncio.wait_for(asyncio.open_unix_connection(str(path)), timeout_s)
    try:
        writer.write((json.dumps(req) + "\n").encode("utf-8"))
        await asyncio.wait_for(writer.drain(), timeout_s)
        line = await asyncio.wait_for(reader.readline(), timeout_s)
    finally:
        writer.close()
    if not line:
        raise OSError(f"{path}: the service closed the connection without an answer")
    return json.loads(line)


@dataclass
class _Times:
    stream_before_offboard_s: float = 1.0
    settle_s: float = 2.0


@dataclass
class _Reference:
    start_ned_m: np.ndarray


@dataclass
class _Pose:
    pos_ned_m: tuple
    vel_ned_mps: tuple
    t_recv: float


class _Vehicle:
    pose: Optional[_Pose] = None


class _RemoteMission:
    """The mission as the coordinator reads it; setting ``hold_arm`` False and :meth:`start_tracking_at` send."""

    def __init__(self, owner: "RemoteDaemon") -> None:
        self._owner = owner
        self.phase = "wait_link"
        self.t_phase = 0.0
        self.outcome: Optional[str] = None
        self.abort_reason: Optional[str] = None
        self.finished = False
        self.reference: Optional[_Reference] = None
        self.times = _Times()
        self._hold_arm = True
        self.hold_track = True

    @property
    def hold_arm(self) -> bool:
        return self._hold_arm

    @hold_arm.setter
    def hold_arm(self, value: bool) -> None:
        if self._hold_arm and not value:
            self._owner.send({"cmd": "fleet_release"})
        self._hold_arm = bool(value)

    def start_tracking_at(self, t: float) -> None:
        """Tracking starts at ground time ``t``: sent as wall-clock time (the vehicles' clocks are synchronized)."""
        self.hold_track = False
        self._owner.send({"cmd": "fleet_track", "t_unix": time.time() + (t - self._owner.clock.now())})


class RemoteDaemon:
    """One vehicle's ``nrd serve``, seen through its control socket (module docstring)."""

    def __init__(self, name: str, path: Path, clock) -> None:
        self.name, self.path, self.clock = name, Path(path), clock
        self.mission = _RemoteMission(self)
        self.vehicle = _Vehicle()
        self.summary: Optional[dict] = None
        self.errors: list[str] = []
        self._queue: asyncio.Queue = asyncio.Queue()
        self._missions_at_start: Optional[int] = None
        self._t_heard = clock.now()

    # --- commands ---------------------------------------------------------------------------------

    def send(self, req: dict) -> None:
        """Queue a request; :meth:`sender` sends them in order."""
        self._queue.put_nowait(req)

    def request_guard(self, kind: str, reason: str) -> None:
        self.send({"cmd": "fleet_guard", "kind": kind, "reason": reason[:400]})

    async def sender(self) -> None:
        """Until cancelled: each queued request in order (an unanswered one is retried for LOST_AFTER_S)."""
        while True:
            req = await self._queue.get()
            deadline = self.clock.now() + LOST_AFTER_S
            while True:
                try:
                    answer = await request(self.path, req)
                    if not answer.get("ok"):
                        self.errors.append(f"{req['cmd']}: {answer.get('error')}")
                    break
                except (OSError, asyncio.TimeoutError, ValueError) as exc:
                    if self.clock.now() > deadline:
                        self.errors.append(f"{req['cmd']}: no answer ({exc})")
                        break
                    await asyncio.sleep(POLL_S)

    async def start(self, placement: dict, duration_s: float, controller: Optional[str],
                    link_wait_s: float = 30.0) -> Optional[str]:
        """``fleet_start``; None, or why the service refused it.  A service that has not heard its autopilot yet
        (just started beside the fleet) is asked again for up to ``link_wait_s``."""
        t_end = self.clock.now() + link_wait_s
        while True:
            try:
                state = await request(self.path, {"cmd": "fleet_state"})
                self._missions_at_start = int(state.get("missions", 0))
                answer = await request(self.path, {"cmd": "fleet_start", "placement": placement,
                                                   "duration_s": duration_s, "controller": controller})
            except (OSError, asyncio.TimeoutError, ValueError) as exc:
                return f"its service does not answer on {self.path} ({exc}): is nrd serve running there, and the " \
                       "SSH forward up (ssh -N -L LOCAL.sock:/run/nrd/NAME/ctl.sock HOST)?"
            if answer.get("ok"):
                self._t_heard = self.clock.now()
                return None
            error = str(answer.get("error"))
            if not error.startswith("no autopilot HEARTBEAT yet") or self.clock.now() > t_end:
                return f"its service refused the mission: {error}"
            await asyncio.sleep(0.5)

    # --- state -------------------------------------------------------------------------------------

    async def poll(self) -> None:
        """One ``fleet_state``: the mission's phase (its start on the ground clock), the pose, the end."""
        now = self.clock.now()
        try:
            s = await request(self.path, {"cmd": "fleet_state"})
        except (OSError, asyncio.TimeoutError, ValueError) as exc:
            if now - self._t_heard > LOST_AFTER_S and not self.mission.finished:
                self._lost(f"its service stopped answering ({exc}) for {now - self._t_heard:.1f} s")
            return
        self._t_heard = now
        m, pose = s.get("mission"), s.get("pose")
        if pose is not None:
            self.vehicle.pose = _Pose(tuple(pose["pos_ned_m"]), tuple(pose["vel_ned_mps"]), now - pose["age_s"])
        mission = self.mission
        if m is not None:
            if m["phase"] != mission.phase:
                mission.t_phase = now - m["phase_age_s"]
            mission.phase = m["phase"]
            mission.outcome, mission.abort_reason = m["outcome"], m["abort_reason"]
            mission.times = _Times(m["stream_before_offboard_s"], m["settle_s"])
            if m["start_ned_m"] is not None:
                mission.reference = _Reference(np.asarray(m["start_ned_m"], dtype=float))
        elif not s.get("pending") and self._missions_at_start is not None \
                and int(s.get("missions", 0)) > self._missions_at_start and not mission.finished:
            self.summary = dict(s.get("last_summary") or {})
            mission.outcome = self.summary.get("outcome") or "aborted"
            mission.abort_reason = mission.abort_reason or self.summary.get("abort_reason")
            mission.phase, mission.finished = "done", True

    def _lost(self, why: str) -> None:
        m = self.mission
        m.outcome, m.abort_reason, m.phase, m.finished = "aborted", why, "done", True
        self.summary = {"outcome": "lost", "abort_reason": why, "landed": None, "disarmed": None}
