"""Autopilot reboot detection from its time-since-boot stamps.  Pure.

PX4 stamps its telemetry with the time since it booted (``time_boot_ms`` of ATTITUDE, ATTITUDE_QUATERNION,
LOCAL_POSITION_NED, SYSTEM_TIME, ...; ``time_usec`` of ODOMETRY: hrt_absolute_time).  The offset
``t_recv - t_boot`` between the companion's receive clock and that stamp is constant up to the link's latency and
jitter and the two clocks' drift.  A reboot restarts the stamps near 0, so the offset jumps forward by the uptime
before the reboot: a jump of more than :data:`REBOOT_STEP_S` is a reboot.  Stamps that jump forward never count,
and one far ahead of the receive clock (more than REBOOT_STEP_S: a forged ``time_usec = 2**62``) does not move the
offset either, so the real stamps after it are not mistaken for a restart.

The offset follows the lowest-latency samples at once and drifts up slowly (1 % per sample), so clock drift
(100 ppm: 0.36 s per hour) and latency changes never add up to a false reboot.

A reboot is confirmed only by the boot sequence PX4 really shows, held over time (issue #25 row 6: three ODOMETRY
stamped 1, 2, 3 ms in one datagram ended a flight in 70 ms):

* consecutive stamps on the new offset (any stamp on the old one, the autopilot still talking, drops the candidate)
  spanning at least :data:`CONFIRM_SPAN_S` of receive time, at least :data:`CONFIRM_SAMPLES` of them;
* growing at the autopilot's rate: the stamps advance by the receive time they span within
  :data:`CONFIRM_RATE_TOL` (+ :data:`CONFIRM_TOL_S` for each stamp's offset: latency and jitter);
* and a HEARTBEAT after the first new stamp, the latest one, says disarmed: PX4 boots disarmed (its first
  HEARTBEAT base_mode 29, AUTO.LOITER, 1.0 s after its first frame: /work/shared/px4_reference README section 1).

A real restart is confirmed ~1-2 s after its first stamp (its first HEARTBEAT comes ~1 s after its first frames);
a single message, a burst in one datagram or stamps that do not keep the autopilot's time never; a stamp of
exactly 0 (a field PX4 leaves unset) never counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

__all__ = ["REBOOT_STEP_S", "CONFIRM_SAMPLES", "CONFIRM_TOL_S", "CONFIRM_SPAN_S", "CONFIRM_RATE_TOL", "Reboot", "BootClock",
           "boot_stamp_s"]

#: how far the autopilot's time since boot must go back (beyond the receive clock) to count as a reboot, s
REBOOT_STEP_S = 2.0
#: consecutive stamps on the new offset that confirm a reboot, and how close they must agree, s
CONFIRM_SAMPLES = 3
CONFIRM_TOL_S = 0.5
#: receive time the confirming stamps must span (PX4's HEARTBEAT period: its first one after boot falls inside), s
CONFIRM_SPAN_S = 1.0
#: the stamps' advance may differ from the receive time they span by this fraction (PX4 SITL runs at 0.99x)
CONFIRM_RATE_TOL = 0.1
_FOLLOW = 0.01


@dataclass(frozen=True)
class Reboot:
    t_recv: float
    uptime_before_s: float  # the autopilot's time since boot just before (as the offset says)
    uptime_after_s: float  # the first stamp after

    @property
    def detail(self) -> str:
        return (f"the autopilot's time since boot went back from {self.uptime_before_s:.1f} s to "
                f"{self.uptime_after_s:.1f} s: it restarted")


@dataclass
class _Candidate:
    """An unconfirmed jump: the first stamp's Reboot, the new offset, and what has confirmed it so far."""

    first: Reboot
    offset_s: float
    count: int
    t_first: float
    stamp_first: float
    t_last: float
    stamp_last: float
    disarmed_hb: bool = False  # the latest HEARTBEAT since t_first said disarmed


@dataclass
class BootClock:
    offset_s: Optional[float] = None
    reboots: list = field(default_factory=list)
    _candidate: Optional[_Candidate] = None

    def observe(self, t_recv: float, t_boot_s: float) -> Optional[Reboot]:
        """One stamped message from the autopilot; the :class:`Reboot` it confirms, if any."""
        if not (math.isfinite(t_recv) and math.isfinite(t_boot_s)) or t_boot_s <= 0.0:
            return None
        off = t_recv - t_boot_s
        if self.offset_s is None:
            self.offset_s = off
            return None
        if off - self.offset_s > REBOOT_STEP_S:
            c = self._candidate
            if c is not None and abs(off - c.offset_s) <= CONFIRM_TOL_S:
                c.offset_s = min(c.offset_s, off)
                c.count += 1
                c.t_last, c.stamp_last = t_recv, max(c.stamp_last, t_boot_s)  # kinds' stamps interleave
            else:
                self._candidate = _Candidate(Reboot(t_recv, t_recv - self.offset_s, t_boot_s), off, 1, t_recv,
                                             t_boot_s, t_recv, t_boot_s)
            return self._confirm()
        self._candidate = None
        if off < self.offset_s - REBOOT_STEP_S:
            return None  # a stamp far ahead of the receive clock (a forged or corrupt one): it moves nothing
        self.offset_s = off if off < self.offset_s else self.offset_s + _FOLLOW * (off - self.offset_s)
        return None

    def observe_heartbeat(self, t_recv: float, armed: bool) -> Optional[Reboot]:
        """A HEARTBEAT of the autopilot (its armed bit); the :class:`Reboot` it confirms, if any."""
        c = self._candidate
        if c is None or not t_recv >= c.t_first:
            return None
        c.disarmed_hb = not armed
        return self._confirm()

    def _confirm(self) -> Optional[Reboot]:
        c = self._candidate
        if c is None or c.count < CONFIRM_SAMPLES or not c.disarmed_hb:
            return None
        span = c.t_last - c.t_first
        if span < CONFIRM_SPAN_S or abs((c.stamp_last - c.stamp_first) - span) > CONFIRM_RATE_TOL * span + CONFIRM_TOL_S:
            return None
        self._candidate = None
        if len(self.reboots) < 100:  # bounded: a flapping link cannot grow it
            self.reboots.append(c.first)
        self.offset_s = c.offset_s
        return c.first


def boot_stamp_s(msg, kind: str) -> Optional[float]:
    """The time-since-boot stamp of a PX4 message in s (``time_boot_ms``; ODOMETRY's ``time_usec``), or None."""
    ms = getattr(msg, "time_boot_ms", None)
    if ms is not None:
        return float(ms) * 1e-3
    if kind == "ODOMETRY":
        us = getattr(msg, "time_usec", None)
        return float(us) * 1e-6 if us is not None else None
    return None
