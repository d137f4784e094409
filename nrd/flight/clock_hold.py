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
           and a stall, once its lag rose more than JITTER_S, holds the JITTER_S it began with too
    give   H -= Lambda - L                      whenever L < Lambda - ABSORB dt - JITTER_S
           (Lambda: the lag the hold accounts for, following L down no faster than ABSORB)
    tau    = max(tau_prev, t_r - H)

``t_r`` is the local clock run at the autopilot clock's rate ``k`` (``t_r += k dt``; the link's TIMESYNC skew,
:attr:`nrd.link.timesync.TimeSync.skew`, ``k = 1`` without one): the vehicle's physics run on the autopilot's
clock, so the reference does too.  PX4 SITL's lockstep SIH runs at 0.987-0.992x wall time; on the local clock the
reference ran ~1 % faster than the vehicle, 2 % more acceleration than the input profile predicts (sitl_mock,
scenario px4_sitl, nr-plus at T 0.3 s, horizontal circle: 0.0113 m at clock 0.991 against 0.0063 m at 1.0).  A real
autopilot's crystal is within 100 ppm of the companion's: ``k`` is 1 there to 1e-4.  ``k`` is kept within
+-:data:`nrd.telemetry.autopilot_clock.DRIFT_MAX`.

So the hold grows by what the autopilot's lag gains beyond :data:`JITTER_S` (its stamps' jitter; PX4 SITL: 9.6 ms
at most), and only then; while PX4 stands still it grows with the local clock; a stall beyond doubt is held for
its whole lag (leaving its first 20 ms out kept the reference 20 ms ahead after a 0.5 s stall: sitl_mock, nr-plus,
RMSE 0.0305 m against 0.0276 m with it held).  A lag that falls faster than the lag estimate can absorb it
(:data:`ABSORB`, 2 %/s) was the autopilot's time coming back, not standing still: its stamps were late (a link that
delayed them, the real-time sitl_mock catching up after it starved: 0.116 s on a busy host, a tick that ran
between the datagrams of one burst), so the hold gives it back at once.  What PX4 SITL
loses it never gets back (it does not catch up), and that hold is never paid back: paying it back at the 2 % the
lag estimate absorbs it with ran the reference 2 % faster than the vehicle for 25 s after a 0.5 s stall, doubling
nr-plus's error meanwhile (sitl_mock, 0.027 -> 0.055 m).  The mission clock ``tau`` never runs ahead of the local
clock run at its rate nor backwards.  With no lag and rate 1 ``tau`` is ``t`` exactly, bit for bit.

The reference, the mission's phases, the tracking error and the controller all run on ``tau``
(:meth:`ClockHold.reference_time` maps a recent local time, a pose's, onto it), so during a stall the reference
waits for the vehicle and the controller's input stands still (its ``dt`` is the mission time's: 0 while held), as
PX4 and its simulator do; while it runs, ``dt`` is the autopilot's: :attr:`ClockHold.rate` times the local one).  A stall is an episode of the hold changing; it counts (an event, the summary) once the
mission clock has held more than ``JITTER_S`` in it, less what it gave back (21 ms of lag on a busy host held 1 ms:
no stall), and ends once the hold has not changed for :data:`END_S` (PX4 running in bursts is one stall).  Each
is an event (start, end); :meth:`ClockHold.summary` gives their count, the longest, the reference time held and the
largest lag.  A stall longer than the guard's
``max_clock_stall_s`` is the guard's (``clock_stall``: PX4 holds, then lands).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Optional

from nrd.telemetry.autopilot_clock import DRIFT_MAX

__all__ = ["JITTER_S", "END_S", "ABSORB", "ClockStall", "ClockHold"]

#: lag (s) gained that is not held: the autopilot's stamps' jitter (PX4 SITL, ODOMETRY: p99 8.4 ms, max 9.6 ms)
JITTER_S = 0.02
#: a stall ends once the hold has not changed for this long, s
END_S = 0.25
#: the fastest the lag estimate's baseline takes a stall back (s per s, nrd.telemetry.autopilot_clock): a lag that
#: falls faster is the autopilot's time coming back (a link that delayed it, a clock that caught up)
ABSORB = DRIFT_MAX
#: steps kept for :meth:`ClockHold.reference_time` (2.56 s at 100 Hz)
_HISTORY = 256
#: a step's "held" below this (s) is the rounding of t_r, not a hold
_ROUNDING_S = 1e-9


@dataclass
class ClockStall:
    """One stall: the mission clock held from ``t_start`` to ``t_end`` (local s), ``held_s`` in all (what it held
    less what it gave back); the largest lag in it."""

    t_start: float
    t_end: float
    held_s: float
    max_lag_s: float
    unheld: float = 0.0  #: the dead zone it began with, held too once its lag rose more than JITTER_S
    risen: float = 0.0  #: how much its lag rose beyond the dead zone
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
        self.hold_s = 0.0  #: H: the hold target (the lag the autopilot lost), s; the clock follows it
        self.lag_s = 0.0  #: the autopilot's lag beyond its lowest since start, at the last step, s
        self.max_lag_s = 0.0
        self.held_last_s = 0.0  #: reference time held in the last step (negative: given back), s
        self.rate = 1.0  #: the autopilot clock's rate used in the last step (t_r advanced rate x dt)
        self._slow = 0.0  # t - t_r: what the local clock ran ahead of the autopilot's rate so far, s
        self.stalls: list[ClockStall] = []
        self.events: list[tuple[float, str, dict]] = []  #: (t, "start" | "end", fields), for events.jsonl
        self._top: Optional[float] = None  # the floor F plus JITTER_S (module docstring)
        self._low = math.inf  # the lowest lag since the last rise
        self._level = 0.0  # the lag the hold accounts for, decaying no faster than the baseline absorbs it
        self._lag0 = math.inf
        self._open: Optional[ClockStall] = None
        self._t_changed = -math.inf
        # (t, tau) of the steps since the first hold (none before it: the mapping is the identity)
        self._hist: deque = deque(maxlen=_HISTORY)

    # ------------------------------------------------------------------ the rule

    def start(self, t: float) -> None:
        """The mission clock starts at local time ``t`` (the reference is built): tau = t, nothing held."""
        self.started = True
        self.t = self.tau = float(t)
        self._slow = 0.0
        self._top, self._low = None, math.inf

    def step(self, t: float, lag_s: float, rate: float = 1.0) -> float:
        """The mission time at local time ``t`` given the autopilot's lag ``lag_s`` (s) and its clock's rate
        ``rate`` against the local one (module docstring)."""
        if not self.started:
            return t
        dt = t - self.t
        if not dt > 0.0:
            self.held_last_s = 0.0
            return self.tau
        rate = min(max(float(rate), 1.0 - DRIFT_MAX), 1.0 + DRIFT_MAX) if math.isfinite(rate) else 1.0
        self.rate = rate
        if rate != 1.0:
            self._slow += (1.0 - rate) * dt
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
        absorbed = self._level - ABSORB * dt  # the most the lag estimate's baseline takes back in dt
        changed = False
        if lag > self._top:
            rise, unheld = lag - self._top, self._top - self._low  # unheld: the dead zone this rise passed over
            self._top = self._low = self._level = lag
            self.hold_s += rise
            self._rise(t, rise, unheld)
            changed = True
        elif self.hold_s > 0.0 and lag < absorbed - self.jitter_s:  # the autopilot's time came back: give it back
            self.hold_s -= min(self.hold_s, self._level - lag)
            self._level = lag
            changed = True
        else:
            self._level = min(self._level, max(lag, absorbed))
        tau_prev = self.tau
        t_r = t - self._slow
        tau = t_r - self.hold_s
        if tau < tau_prev:
            tau = tau_prev
        if not self._hist and tau != t:
            self._hist.append((self.t, tau_prev))  # the last step with nothing held: the mapping's anchor
        held = (dt - (1.0 - rate) * dt) - (tau - tau_prev) if rate != 1.0 else dt - (tau - tau_prev)
        if rate != 1.0 and abs(held) < _ROUNDING_S:
            held = 0.0  # the rate's own rounding, nothing held
        self.t, self.tau, self.held_last_s = t, tau, held
        if self._hist:
            self._hist.append((t, tau))
        self._account(t, held, changed)
        return tau

    def _rise(self, t: float, rise: float, unheld: float) -> None:
        s = self._open
        if s is None:
            s = self._open = ClockStall(self.t, t, 0.0, self.lag_s)
            s.unheld = unheld
        s.risen += rise
        if s.unheld > 0.0 and s.risen > self.jitter_s:  # a stall beyond doubt: the dead zone it began with too
            self.hold_s += s.unheld
            s.unheld = 0.0

    def _account(self, t: float, held: float, changed: bool) -> None:
        """The stall in progress: what the mission clock held in it (less what it gave back); reported (an event,
        the summary) once that passes JITTER_S; ended END_S after the hold last changed."""
        s = self._open
        if s is None:
            return
        s.held_s += held
        if self.lag_s > s.max_lag_s:
            s.max_lag_s = self.lag_s
        if changed or held != 0.0:
            self._t_changed = t
            s.t_end = t
        if not s.confirmed and s.held_s > self.jitter_s:
            s.confirmed = True
            self.events.append((t, "start", {"t_start_s": round(s.t_start, 3), "lag_s": round(self.lag_s, 4)}))
        if t - self._t_changed > END_S:
            self._close()

    def _close(self) -> None:
        s, self._open = self._open, None
        if s.confirmed:  # a hold of JITTER_S or less, or one given back, is no stall (nothing reported)
            self.stalls.append(s)
            self.events.append((s.t_end, "end", s.to_dict()))

    def finish(self) -> None:
        """The airborne phases are over: a stall still open ends here."""
        if self._open is not None:
            self._close()

    # ------------------------------------------------------------------ reading it

    @property
    def held_s(self) -> float:
        """Reference time held now: the local clock at the autopilot's rate minus mission time, s."""
        return self.t - self._slow - self.tau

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
                "held_s": round(self.held_s, 4), "max_lag_s": round(self.max_lag_s, 4),
                "stalls": [s.to_dict() for s in stalls[:20]]}
