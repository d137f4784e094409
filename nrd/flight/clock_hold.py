"""The mission clock: the reference's time, held while the autopilot's clock stands still.  Pure.

The mission's reference is a function of time (:class:`nrd.flight.mission.MissionReference`).  On the local
clock alone it runs away from a vehicle whose autopilot stalls: PX4 SITL with SIH runs in lockstep, so a SIGSTOP of
PX4 or a host stall freezes its clock and its physics together.  Measured on real PX4 SITL (configs/sih.yaml,
nr-plus, horizontal circle, PX4 stopped for 0.5 s mid-track): PX4's stamps resumed exactly where they stopped, its
clock 0.5 s behind nrd's from then on (it never catches up); once TIMESYNC took the new offset 0.97 s later the
reference was 0.5 s ahead of the vehicle, 0.88 m at 1.6 m/s, and the guard aborted on a 1.003 m tracking error.

The rule, each tick of the airborne phases, on ``L``, the autopilot's lag behind the local clock beyond drift
(:meth:`nrd.telemetry.autopilot_clock.AutopilotClock.lag_s`, from its stamps: a clock slower by less than 2 % is
drift, followed, never held):

    floor  F = min(F, L)                         (from L at the start: a lag from before take-off is not held)
    hold   H += L - F - JITTER_S, F = L - JITTER_S    whenever L - F > JITTER_S
           and a stall, once it holds more than JITTER_S, holds the JITTER_S it began with too
    tau    = max(tau_prev, t - H)

So the hold grows by what the autopilot's lag gains beyond :data:`JITTER_S` (its stamps' jitter; PX4 SITL: 9.6 ms
at most), and only then; while PX4 stands still it grows with the local clock; a stall beyond doubt is held for
its whole lag (leaving its first 20 ms out kept the reference 20 ms ahead after a 0.5 s stall: sitl_mock, nr-plus,
RMSE 0.0305 m against 0.0276 m with it held).  The mission clock ``tau`` never runs ahead of the local clock nor
backwards, and a hold is never paid back: PX4 SITL does not catch up after a stall, and paying back at the 2 % the
lag estimate follows drift with ran the reference 2 % faster than the vehicle for 25 s after a 0.5 s stall,
doubling nr-plus's error meanwhile (sitl_mock, 0.027 -> 0.055 m).  With no lag ``tau`` is ``t`` exactly, bit for
bit.

The reference, the mission's phases, the tracking error and the controller all run on ``tau``
(:meth:`ClockHold.reference_time` maps a recent local time, a pose's, onto it), so during a stall the reference
waits for the vehicle and the controller's input stands still (its ``dt`` is the mission time's: 0 while held), as
PX4 and its simulator do.  A stall is an episode of the hold growing by more than ``JITTER_S``
(a hold of less stays but is no stall: 21 ms of lag on a busy host held 1 ms); it ends once the hold has not grown
for :data:`END_S` (PX4 running in bursts is one stall).  Each is an event (start, end); :meth:`ClockHold.summary`
gives their count, the longest, the total held and the largest lag.  A stall longer than the guard's
``max_clock_stall_s`` is the guard's (``clock_stall``: PX4 holds, then lands).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Optional

__all__ = ["JITTER_S", "END_S", "ClockStall", "ClockHold"]

#: lag (s) gained that is not held: the autopilot's stamps' jitter (PX4 SITL, ODOMETRY: p99 8.4 ms, max 9.6 ms)
JITTER_S = 0.02
#: a stall ends once the hold has not grown for this long, s
END_S = 0.25
#: steps kept for :meth:`ClockHold.reference_time` (2.56 s at 100 Hz)
_HISTORY = 256


@dataclass
class ClockStall:
    """One stall: the hold growing from ``t_start`` to ``t_end`` (local s) by ``held_s``; the largest lag in it."""

    t_start: float
    t_end: float
    held_s: float
    max_lag_s: float
    unheld: float = 0.0  #: the dead zone it began with, held too once it holds more than JITTER_S
    confirmed: bool = False  #: it held more than JITTER_S: a stall (smaller holds are the stamps' jitter)

    def to_dict(self) -> dict:
        return {"t_start_s": round(self.t_start, 3), "t_end_s": round(self.t_end, 3),
                "held_s": round(self.held_s, 4), "max_lag_s": round(self.max_lag_s, 4)}


class ClockHold:
    """The mission clock (module docstring): :meth:`start`, then :meth:`step` every tick; :meth:`reference_time`."""

    def __init__(self, jitter_s: float = JITTER_S) -> None:
        if not jitter_s >= 0.0:
            raise ValueError(f"jitter_s must be >= 0 s (inf: never hold), got {jitter_s!r}")
        self.jitter_s = float(jitter_s)
        self.started = False
        self.t = 0.0  #: the local time of the last step
        self.tau = 0.0  #: the mission time at it
        self.hold_s = 0.0  #: H: reference time held so far (all stalls), s
        self.lag_s = 0.0  #: the autopilot's lag beyond its lowest since start, at the last step, s
        self.max_lag_s = 0.0
        self.held_last_s = 0.0  #: reference time held in the last step, s
        self.stalls: list[ClockStall] = []
        self.events: list[tuple[float, str, dict]] = []  #: (t, "start" | "end", fields), for events.jsonl
        self._top: Optional[float] = None  # the floor F plus JITTER_S (module docstring)
        self._low = math.inf  # the lowest lag since the last rise
        self._lag0 = math.inf
        self._open: Optional[ClockStall] = None
        self._t_grew = -math.inf
        # (t, tau) of the steps since the first hold (none before it: the mapping is the identity)
        self._hist: deque = deque(maxlen=_HISTORY)

    # ------------------------------------------------------------------ the rule

    def start(self, t: float) -> None:
        """The mission clock starts at local time ``t`` (the reference is built): tau = t, nothing held."""
        self.started = True
        self.t = self.tau = float(t)
        self._top, self._low = None, math.inf

    def step(self, t: float, lag_s: float) -> float:
        """The mission time at local time ``t`` given the autopilot's lag ``lag_s`` (s) (module docstring)."""
        if not self.started:
            return t
        dt = t - self.t
        if not dt > 0.0:
            self.held_last_s = 0.0
            return self.tau
        lag = lag_s if lag_s > 0.0 else 0.0
        top = lag + self.jitter_s  # F + JITTER_S kept as one number: a lag that stays put never "rises"
        if self._top is None or top < self._top:
            self._top = top
        if lag < self._low:
            self._low = lag
        if lag < self._lag0:
            self._lag0 = lag
        self.lag_s = lag - self._lag0
        if self.lag_s > self.max_lag_s:
            self.max_lag_s = self.lag_s
        if lag > self._top:
            rise, unheld = lag - self._top, self._top - self._low  # unheld: the dead zone this rise passed over
            self._top = self._low = lag
            self.hold_s += rise
            self._grow(t, rise, unheld)
        elif self._open is not None:
            if self.lag_s > self._open.max_lag_s:
                self._open.max_lag_s = self.lag_s
            if t - self._t_grew > END_S:
                self._close()
        tau_prev = self.tau
        tau = t - self.hold_s
        if tau < tau_prev:
            tau = tau_prev
        if not self._hist and tau < t:
            self._hist.append((self.t, tau_prev))  # the last step with nothing held: the mapping's anchor
        self.t, self.tau, self.held_last_s = t, tau, dt - (tau - tau_prev)
        if self._hist:
            self._hist.append((t, tau))
        return tau

    def _grow(self, t: float, rise: float, unheld: float) -> None:
        s = self._open
        if s is None:
            s = self._open = ClockStall(self.t, t, 0.0, self.lag_s)
            s.unheld = unheld
        s.held_s += rise
        if not s.confirmed and s.held_s > self.jitter_s:  # a stall beyond doubt: the dead zone it began with, too
            s.confirmed = True
            s.held_s += s.unheld
            self.hold_s += s.unheld
            self.events.append((t, "start", {"t_start_s": round(s.t_start, 3), "lag_s": round(self.lag_s, 4)}))
        s.t_end = t
        if self.lag_s > s.max_lag_s:
            s.max_lag_s = self.lag_s
        self._t_grew = t

    def _close(self) -> None:
        s, self._open = self._open, None
        if s.confirmed:  # a hold of JITTER_S or less stays in force but is no stall (nothing reported)
            self.stalls.append(s)
            self.events.append((s.t_end, "end", s.to_dict()))

    def finish(self) -> None:
        """The airborne phases are over: a stall still open ends here."""
        if self._open is not None:
            self._close()

    # ------------------------------------------------------------------ reading it

    @property
    def stall_s(self) -> float:
        """Reference time held by the stall in progress (0 between stalls), s: what the guard bounds."""
        return self._open.held_s if self._open is not None else 0.0

    def reference_time(self, t_local: float) -> float:
        """The mission time at a local time: exact at the steps' times, linear between them; before the ones kept,
        the oldest offset; after the last, the last offset.  The identity while nothing was ever held."""
        hist = self._hist
        if not hist:
            return t_local
        t_last, tau_last = hist[-1]
        if t_local >= t_last:
            return t_local - (t_last - tau_last)
        later = hist[-1]
        for k in range(len(hist) - 2, -1, -1):
            tk, tauk = hist[k]
            if tk <= t_local:
                t1, tau1 = later
                return tauk + (tau1 - tauk) * (t_local - tk) / (t1 - tk)
            later = (tk, tauk)
        t0, tau0 = hist[0]
        return t_local - (t0 - tau0)

    def summary(self) -> dict:
        """summary.json's ``clock_stalls``: count, the longest, the total reference time held (with the holds of
        JITTER_S or less that count as no stall), the largest lag of the autopilot's clock behind the local one, and
        the stalls (at most 20)."""
        stalls = self.stalls + ([self._open] if self._open is not None and self._open.confirmed else [])
        return {"count": len(stalls), "longest_s": round(max((s.held_s for s in stalls), default=0.0), 4),
                "held_s": round(self.hold_s, 4), "max_lag_s": round(self.max_lag_s, 4),
                "stalls": [s.to_dict() for s in stalls[:20]]}
