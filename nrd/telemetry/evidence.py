"""Evidence held over time: when a value reported by a periodic message is believed.  Pure (times injected).

A flag the autopilot reports in a periodic message (HEARTBEAT's armed bit and mode, EXTENDED_SYS_STATE's landed
state) is believed only once it has been reported consistently over time, never on one message or a burst of them:
on an unsigned link anybody can send one (a spoofer, a ground station with the autopilot's ids, a shared
mavlink-router), and a burst arrives faster than the autopilot ever sends.

The rule (:class:`HeldValue`), over the reports of one message stream in order of arrival:

* a **run** is the reports since the last one with a different value (that one *contradicts* the run and starts a
  new one);
* a report counts as a new **piece** of evidence only if it arrived at least :data:`SPACING_S` after the run's
  last counted piece; closer ones are part of that piece;
* a report less than half the stream's own period (``period_s``: HEARTBEAT 1 s, EXTENDED_SYS_STATE 0.2 s) after
  the one before is a **burst** (counted in :attr:`HeldValue.burst_reports` and :attr:`HeldValue.bursts`): itself
  suspicious, the autopilot never sends that fast;
* the run's value is **held** with ``n`` pieces at time ``t`` (:meth:`HeldValue.held`) when the run has at least
  ``n`` pieces, the first and the last of them at least ``(n - 1) x`` :data:`SPAN_PER_PIECE_S` apart, and the run
  has gone uncontradicted until ``t`` for at least ``(n - 1) x`` :data:`RUN_PER_PIECE_S`.

Source of the numbers: PX4 sends HEARTBEAT at 1 Hz and refuses to change its rate (PX4_MAVLINK.md "HEARTBEAT
from PX4"; the reference recording /work/shared/px4_reference, section 2: SET_MESSAGE_INTERVAL on HEARTBEAT ->
FAILED); the recorded intervals are 1.008-1.013 s (PX4 SITL, lockstep 0.99x).  So two real HEARTBEATs are a
period apart: :data:`SPACING_S` = half a period never merges two real ones; :data:`SPAN_PER_PIECE_S` = 0.9 of a
period leaves 0.1 s for the link's jitter; :data:`RUN_PER_PIECE_S` = a period and 0.1 s: the autopilot's own next
HEARTBEAT, if it says otherwise, arrives within it, so reports squeezed between two of its real ones (an injected
pair 0.9 s apart) are contradicted before they are held.  With the default ``n = 2`` a change PX4 really made is
held 1.1-2.1 s after it (the first HEARTBEAT comes 0-1 s after the change, the second 1 s later, held 1.1 s after
the first), and a single message or a burst of any size never is.  EXTENDED_SYS_STATE (5 Hz) meets the same rule
with its pieces ~0.6 s apart (held ~1.2 s after a change).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["SPACING_S", "SPAN_PER_PIECE_S", "RUN_PER_PIECE_S", "DEFAULT_PIECES", "HeldValue", "reaction_bounds_s"]

#: reports closer than this to the last counted piece are the same piece of evidence (half PX4's 1 Hz period), s
SPACING_S = 0.5
#: the span each further piece must add (PX4's HEARTBEAT period less 0.1 s of jitter), s
SPAN_PER_PIECE_S = 0.9
#: how long each further piece asks the run to go uncontradicted (PX4's HEARTBEAT period + 0.1 s of jitter), s
RUN_PER_PIECE_S = 1.1
#: pieces of evidence that make a value held, by default
DEFAULT_PIECES = 2
_MAX_PIECES = 16  # kept per run: more than any rule asks for


def reaction_bounds_s(pieces: int = DEFAULT_PIECES, period_s: float = 1.0) -> tuple[float, float]:
    """(earliest, latest) time from a real change to it being held, for a stream of period ``period_s`` in
    [:data:`SPACING_S`, :data:`RUN_PER_PIECE_S`]: the first report comes 0..period after the change, the later
    pieces a period apart, and the run must last (pieces - 1) x :data:`RUN_PER_PIECE_S`."""
    steps = max(pieces - 1, math.ceil((pieces - 1) * SPAN_PER_PIECE_S / period_s - 1e-9))
    wait = max(steps * period_s, (pieces - 1) * RUN_PER_PIECE_S)
    return wait, period_s + wait


class HeldValue:
    """A value reported by a periodic message, and how long it has been reported (module docstring).

    :meth:`observe` each report as it arrives (time of arrival, value); :meth:`held` says whether a value is
    believed at a time; :meth:`believed` is the last value held with :data:`DEFAULT_PIECES` (None before any).
    """

    def __init__(self, period_s: float = 1.0) -> None:
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be a positive number of seconds, got {period_s!r}")
        self.burst_s = 0.5 * float(period_s)  #: reports closer than this to the one before are a burst
        self.value: Any = None  #: the latest report's value (the current run's)
        self.since_t: float = -math.inf  #: arrival of the run's first report
        self.last_t: float = -math.inf  #: arrival of the latest report
        self.pieces: list[float] = []  #: arrival times of the run's counted pieces (the first ones and the last)
        self.reports = 0  #: reports in the run
        self.burst_reports = 0  #: reports of the run in bursts (closer than burst_s to the one before)
        self.contradictions = 0  #: runs ended by a different value before they were held
        self.bursts = 0  #: reports ever in bursts (all runs): suspicious
        self._believed: Any = None  # the last value held by an earlier run
        self._last_piece_t = -math.inf

    def observe(self, t: float, value: Any) -> None:
        """One report arriving at ``t`` (arrival times never decrease; an earlier one counts as arriving at the
        latest)."""
        t = float(t)
        if not math.isfinite(t):
            return
        t = max(t, self.last_t)
        if self.reports and t - self.last_t < self.burst_s:
            self.bursts += 1
            burst = True
        else:
            burst = False
        if self.reports == 0 or value != self.value:
            if self.reports:
                if self.held(self.value, DEFAULT_PIECES, t):
                    self._believed = self.value
                else:
                    self.contradictions += 1
            self.value = value
            self.since_t = t
            self.pieces = [t]
            self.reports = 1
            self.burst_reports = int(burst)
            self._last_piece_t = t
        else:
            self.reports += 1
            self.burst_reports += burst
            if t - self._last_piece_t >= SPACING_S:
                self._last_piece_t = t
                if len(self.pieces) < _MAX_PIECES:
                    self.pieces.append(t)
                else:
                    self.pieces[-1] = t
        self.last_t = t

    def held(self, value: Any, pieces: int = DEFAULT_PIECES, t: float = math.inf) -> bool:
        """Whether the current run reports ``value`` and holds it at ``t`` with ``pieces`` pieces (module
        docstring); ``t`` defaults to "by now, whatever the time", i.e. only the pieces' rule."""
        if self.reports == 0 or self.value != value:
            return False
        p = self.pieces
        n = max(1, int(pieces))
        if len(p) < n:
            return False
        if n == 1:
            return True
        return p[-1] - p[0] >= (n - 1) * SPAN_PER_PIECE_S - 1e-9 and t - self.since_t >= (n - 1) * RUN_PER_PIECE_S - 1e-9

    def suspected(self, value: Any, pieces: int = DEFAULT_PIECES, t: float = math.inf) -> bool:
        """The latest report says ``value`` but it is not held at ``t`` (evidence so far, unconfirmed)."""
        return self.reports > 0 and self.value == value and not self.held(value, pieces, t)

    def believed(self, t: float = math.inf) -> Any:
        """The value held at ``t`` with :data:`DEFAULT_PIECES` pieces, else the last one an earlier run held."""
        if self.held(self.value, DEFAULT_PIECES, t):
            return self.value
        return self._believed

    def describe(self) -> str:
        """What was seen in the current run: how many reports, over what time, how many in bursts."""
        span = self.last_t - self.since_t if self.reports else 0.0
        burst = f", {self.burst_reports} of them in bursts" if self.burst_reports else ""
        return f"{self.reports} report(s) over {span:.2f} s ({len(self.pieces)} piece(s) of evidence{burst})"
