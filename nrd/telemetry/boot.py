"""Autopilot reboot detection from its time-since-boot stamps.  Pure.

PX4 stamps its telemetry with the time since it booted (``time_boot_ms`` of ATTITUDE, ATTITUDE_QUATERNION,
LOCAL_POSITION_NED, SYSTEM_TIME, ...; ``time_usec`` of ODOMETRY: hrt_absolute_time).  The offset
``t_recv - t_boot`` between the companion's receive clock and that stamp is constant up to the link's latency and
jitter and the two clocks' drift.  A reboot restarts the stamps near 0, so the offset jumps forward by the uptime
before the reboot: a jump of more than :data:`REBOOT_STEP_S` is a reboot.  Stamps that jump forward never count,
and one far ahead of the receive clock (more than REBOOT_STEP_S: a forged ``time_usec = 2**62``) does not move the
offset either, so the real stamps after it are not mistaken for a restart.

The offset follows the lowest-latency samples at once and drifts up slowly (1 % per sample), so clock drift
(100 ppm: 0.36 s per hour) and latency changes never add up to a false reboot.  A reboot is confirmed by
:data:`CONFIRM_SAMPLES` consecutive stamps on the new offset (within :data:`CONFIRM_TOL_S` of each other), so one
corrupt or spoofed message cannot end a flight; a stamp of exactly 0 (a field PX4 leaves unset) never counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

__all__ = ["REBOOT_STEP_S", "CONFIRM_SAMPLES", "CONFIRM_TOL_S", "Reboot", "BootClock", "boot_stamp_s"]

#: how far the autopilot's time since boot must go back (beyond the receive clock) to count as a reboot, s
REBOOT_STEP_S = 2.0
#: consecutive stamps on the new offset that confirm a reboot, and how close they must agree, s
CONFIRM_SAMPLES = 3
CONFIRM_TOL_S = 0.5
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
class BootClock:
    offset_s: Optional[float] = None
    reboots: list = field(default_factory=list)
    _candidate: Optional[tuple] = None  # (first Reboot, offset, count) of an unconfirmed jump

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
            if c is not None and abs(off - c[1]) <= CONFIRM_TOL_S:
                c = (c[0], min(c[1], off), c[2] + 1)
            else:
                c = (Reboot(t_recv, t_recv - self.offset_s, t_boot_s), off, 1)
            self._candidate = c
            if c[2] < CONFIRM_SAMPLES:
                return None
            self._candidate = None
            if len(self.reboots) < 100:  # bounded: a flapping link cannot grow it
                self.reboots.append(c[0])
            self.offset_s = c[1]
            return c[0]
        self._candidate = None
        if off < self.offset_s - REBOOT_STEP_S:
            return None  # a stamp far ahead of the receive clock (a forged or corrupt one): it moves nothing
        self.offset_s = off if off < self.offset_s else self.offset_s + _FOLLOW * (off - self.offset_s)
        return None


def boot_stamp_s(msg, kind: str) -> Optional[float]:
    """The time-since-boot stamp of a PX4 message in s (``time_boot_ms``; ODOMETRY's ``time_usec``), or None."""
    ms = getattr(msg, "time_boot_ms", None)
    if ms is not None:
        return float(ms) * 1e-3
    if kind == "ODOMETRY":
        us = getattr(msg, "time_usec", None)
        return float(us) * 1e-6 if us is not None else None
    return None
