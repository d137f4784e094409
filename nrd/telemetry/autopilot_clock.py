"""How far the autopilot's clock has fallen behind the companion's, from its stamps.  Pure.

Every stamped autopilot message (``time_boot_ms``; ODOMETRY's ``time_usec``: the stamps :mod:`nrd.telemetry.boot`
reads) gives ``o = t_recv - stamp``: the offset between the two clocks plus that message's latency.  A healthy
autopilot keeps ``o`` within its latency jitter (PX4 SITL, SIH, 127.0.0.1: ODOMETRY's ``o`` within 9.6 ms of its
lower envelope, p99 8.4 ms); a clock that stands still while the local one runs (PX4 SITL stopped by SIGSTOP, a
host stall of lockstep SIH, SIH starved to half speed) makes it grow by the time lost.

* Baseline ``b``: the lower envelope of ``o``, following a drop at once and a rise of at most :data:`DRIFT_MAX` of
  the autopilot's own time, ``b_k = min(o_k, b_{k-1} + DRIFT_MAX max(0, s_k - S))`` (``S`` the newest stamp before):
  a clock that loses less than 2 % of its time is drift, followed and never counted.  PX4 SITL's lockstep SIH runs
  at 0.990-0.992x wall time (the PX4 recording; 0.991x in nrd's flights): ``o`` rises 0.8-1 % of the stamps'
  advance, which 2 % follows with a factor 2 to spare.  A clock that stands still advances no stamp, so ``b`` does
  not move meanwhile and the whole stall stays in the excess ``e = o - b``; afterwards ``b`` absorbs it at 2 % of
  the autopilot's time less the drift (the mission clock's hold is not paid back: :mod:`nrd.flight.clock_hold`).
* The lag at ``t``: ``L(t) = e_S + max(0, t - t_S - GRACE_S)``, ``S`` the newest stamp seen (received at ``t_S``
  with excess ``e_S``): the newest evidence of the autopilot's time, presumed to run on for :data:`GRACE_S` after
  it (PX4's pose streams arrive at most 37 ms apart on PX4 SITL: receive gap p99 31 ms), then taken as standing
  still.  A stamp not newer than ``S`` (another stream's older one, a restart's: nrd.telemetry.boot) is no newer
  evidence; a stamp more than ``REBOOT_STEP_S`` ahead of the baseline (a forged ``time_usec``) moves nothing.
* A step: the excess rising :data:`STEP_S` above its lowest since the last step on :data:`CONFIRM_SAMPLES` newest
  stamps in a row.  The autopilot's clock fell behind at once, so an offset TIMESYNC measured before it is wrong
  (measured on PX4 SITL after a 0.5 s SIGSTOP: TIMESYNC kept the old offset for 0.97 s, until 5 outliers reset it);
  the state cache then restarts TIMESYNC (:meth:`nrd.link.timesync.TimeSync.restart`).  ``STEP_S`` is TIMESYNC's
  own outlier bound (0.1 s): a smaller step it takes in as ordinary samples.

A companion-side stall (nrd descheduled) delays the receive times of every message waiting for it, but the newest
of them was sent just before it was read: its excess is small, so it is not taken for the autopilot's.
"""

from __future__ import annotations

import math
from typing import Optional

from nrd.telemetry.boot import REBOOT_STEP_S

__all__ = ["DRIFT_MAX", "GRACE_S", "STEP_S", "CONFIRM_SAMPLES", "AutopilotClock"]

#: the largest rate (s per s) at which the autopilot's clock may fall behind and still count as drift
DRIFT_MAX = 0.02
#: how long after its newest stamp the autopilot's clock is presumed to run on, s
GRACE_S = 0.05
#: a jump of the excess this large (s) is a step of the autopilot's clock (TIMESYNC's outlier bound)
STEP_S = 0.1
#: newest stamps in a row that confirm a step
CONFIRM_SAMPLES = 3


class AutopilotClock:
    """The autopilot's lag behind the local clock (module docstring): :meth:`observe` each stamp, :meth:`lag_s`."""

    __slots__ = ("baseline_s", "newest_stamp_s", "newest_recv_s", "excess_s", "steps", "_level", "_over")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget everything (the autopilot restarted: its stamps start again)."""
        self.baseline_s: Optional[float] = None  #: b, s (local minus autopilot time, plus the least latency)
        self.newest_stamp_s = -math.inf  #: S, the newest autopilot time seen, s
        self.newest_recv_s = -math.inf  #: t_S, when it arrived (local), s
        self.excess_s = 0.0  #: e_S, s
        self.steps = 0  #: steps confirmed so far
        self._level = 0.0
        self._over = 0

    def observe(self, t_recv: float, stamp_s: float) -> Optional[float]:
        """One stamped message: its receive time and its autopilot stamp (s).  The excess (s) of a step this
        stamp confirms, else None.  Non-finite or non-positive stamps (a field PX4 leaves 0) are ignored."""
        if not (math.isfinite(t_recv) and math.isfinite(stamp_s)) or stamp_s <= 0.0:
            return None
        o = t_recv - stamp_s
        b = self.baseline_s
        if b is None:
            self.baseline_s = o
            self.newest_stamp_s, self.newest_recv_s, self.excess_s = stamp_s, t_recv, 0.0
            return None
        if o < b - REBOOT_STEP_S:
            return None  # far ahead of the baseline: a forged or corrupt stamp moves nothing
        advance = stamp_s - self.newest_stamp_s
        if advance <= 0.0:  # no newer evidence (another stream's older stamp, a restart's): a drop only
            if o < b:
                self.baseline_s = o
            return None
        ceiling = b + DRIFT_MAX * advance
        self.baseline_s = b = o if o < ceiling else ceiling
        e = o - b
        self.newest_stamp_s, self.newest_recv_s, self.excess_s = stamp_s, t_recv, e
        if e <= self._level:
            self._level, self._over = e, 0
        elif e > self._level + STEP_S:
            self._over += 1
            if self._over >= CONFIRM_SAMPLES:
                self._level, self._over = e, 0
                self.steps += 1
                return e
        else:
            self._over = 0
        return None

    def lag_s(self, t: float) -> float:
        """``L(t)``: how far the autopilot's clock is behind the local one beyond drift (s); 0 before any stamp."""
        if self.baseline_s is None:
            return 0.0
        silent = t - self.newest_recv_s - GRACE_S
        return self.excess_s + silent if silent > 0.0 else self.excess_s
