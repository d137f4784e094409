"""The RC offboard switch, believed off only when held over time (issue #25).  Pure (arrival times injected).

The guard's ``rc_override`` stops commanding: a flight-ending decision, so one RC_CHANNELS frame (anybody on an
unsigned link can send one with the autopilot's ids) must not make it.  The rule, over every RC_CHANNELS in order of
arrival (each one, not the latest per tick: a forged "off" sent just after each real "on" would otherwise be all the
guard sees):

* a reading with the switch channel valid and below the threshold is **low**; any other reading (on, invalid,
  unused) ends the run of lows;
* the switch is **held low** once the run has at least :data:`MIN_READINGS` readings and its first and last arrived at
  least ``hold_s`` apart (``guard.rc_override_hold_s``, default 0.3 s).

Why it holds: PX4 streams RC_CHANNELS at the rate nrd asks (the configs ask 20 Hz, PX4's default for the companion
link; PX4_MAVLINK.md), so while the pilot's switch is on, a real "on" arrives every 50 ms and ends any run of forged
lows long before 0.3 s (any RC rate above 1 / 0.3 s = 3.3 Hz does).  A real flip is held 0.3 s plus at most one
period later; PX4 itself leaves OFFBOARD on the switch at once (its commander), so the delay costs nothing: nrd's
setpoints are ignored by then, and the guard's ``mode_lost`` sees the mode.
"""

from __future__ import annotations

import math

__all__ = ["MIN_READINGS", "SwitchLowEvidence"]

#: readings a run of lows needs, whatever its span (a reading alone or a pair is never enough)
MIN_READINGS = 3


class SwitchLowEvidence:
    """The current run of "switch low" RC readings (module docstring): :meth:`observe` each, :meth:`held` asks."""

    def __init__(self) -> None:
        self.first_low_t = -math.inf  #: arrival of the run's first low reading (-inf: no run)
        self.last_low_t = -math.inf  #: arrival of the run's latest low reading
        self.lows = 0  #: readings in the run
        self.runs_broken = 0  #: runs of lows ended by another reading before they were held (forgeries, or a blip)
        self._held = False

    def observe(self, t_recv: float, low: bool) -> None:
        """One RC_CHANNELS reading, arrived at ``t_recv`` (s); ``low``: its switch channel valid and below threshold."""
        if low:
            if self.lows == 0:
                self.first_low_t = float(t_recv)
            self.lows += 1
            self.last_low_t = float(t_recv)
            return
        if self.lows and not self._held:
            self.runs_broken += 1
        self.lows, self._held = 0, False
        self.first_low_t = self.last_low_t = -math.inf

    def held(self, hold_s: float) -> bool:
        """The switch held low: >= :data:`MIN_READINGS` lows spanning >= ``hold_s`` (s) of arrival time."""
        ok = self.lows >= MIN_READINGS and self.last_low_t - self.first_low_t >= hold_s
        self._held = self._held or ok
        return ok

    def describe(self) -> str:
        """For the guard's note: how many readings over what time."""
        return f"{self.lows} RC_CHANNELS over {max(0.0, self.last_low_t - self.first_low_t):.2f} s"
