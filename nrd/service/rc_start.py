"""The RC offboard switch as a mission trigger: its rising edge starts a mission, never its level.  Pure.

PX4 maps the offboard switch with RC_MAP_OFFB_SW and reports the raw channel in RC_CHANNELS (us).  nrd reads the
same channel as the guard (``guard.rc_offboard_channel``, threshold ``guard.rc_switch_threshold_us``).  Rules:

* a reading is *on* at ``>= threshold + hysteresis``, *off* below ``threshold - hysteresis``; in between it keeps
  the last state;
* a state counts once the readings held it for ``debounce_s`` (a glitch of one frame is not a flip);
* **start** = a debounced off -> on transition.  The switch must have been seen off first: on at boot, on when RC
  comes back after a loss, on when the service starts — none of these is an edge, so a restart never starts a
  mission by itself;
* RC absent, stale or the channel invalid (0, 65535: MAVLink's unused) -> unknown: the next on is not an edge
  until an off has been seen again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

__all__ = ["RcSwitchEdge", "SwitchState"]


class SwitchState:
    UNKNOWN = "unknown"
    OFF = "off"
    ON = "on"


@dataclass
class RcSwitchEdge:
    """Debounced edge detector; :meth:`update` returns ``"start"`` on the rising edge, ``"off"`` on a debounced
    off after on, else None."""

    threshold_us: float = 1500.0
    hysteresis_us: float = 50.0
    debounce_s: float = 0.2
    state: str = SwitchState.UNKNOWN
    _candidate: Optional[str] = None
    _since: float = math.nan
    _seen_off: bool = False

    def _classify(self, value_us: Optional[float]) -> Optional[str]:
        if value_us is None or not math.isfinite(value_us):
            return None
        if value_us >= self.threshold_us + self.hysteresis_us:
            return SwitchState.ON
        if value_us < self.threshold_us - self.hysteresis_us:
            return SwitchState.OFF
        return self.state if self.state != SwitchState.UNKNOWN else None  # the dead band keeps the last state

    def update(self, t: float, value_us: Optional[float]) -> Optional[str]:
        """One reading at time ``t`` (s): the channel in us, or None when RC is absent / stale / invalid."""
        if value_us is None or (value_us is not None and not math.isfinite(value_us)):
            self.state, self._candidate, self._seen_off = SwitchState.UNKNOWN, None, False
            return None
        level = self._classify(value_us)
        if level is None or level == self.state:
            self._candidate = None
            return None
        if level != self._candidate:
            self._candidate, self._since = level, t
        if t - self._since < self.debounce_s:
            return None
        previous, self.state, self._candidate = self.state, level, None
        if level == SwitchState.OFF:
            self._seen_off = True
            return "off" if previous == SwitchState.ON else None
        if self._seen_off and previous == SwitchState.OFF:
            return "start"
        return None
