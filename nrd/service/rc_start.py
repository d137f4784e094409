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

Whose readings (#25 row 8: 1 s of forged RC_CHANNELS "off" then the real "on" armed an idle ``nrd serve``).  The
readings come only from the pinned autopilot (its system/component ids: nrd.telemetry.state; its UDP address:
nrd.link.transport) and each one must be consistent with that autopilot's own stream (:class:`RcStreamCheck`):

* its ``time_boot_ms`` (ms since the autopilot booted, MAVLink common.xml RC_CHANNELS) strictly increases;
* consecutive stamps are at least half a period of the stream's rate apart (PX4 sends RC_CHANNELS at the rate
  nrd requested, 20 Hz by default; a burst faster than twice that is not PX4's stream);
* the stamps advance with the receive clock: ``t_recv - time_boot`` (the transport's delay plus a fixed offset)
  never falls below its running floor by more than ``jump_tol_s`` (a stamp ahead of the elapsed time: a
  ``time_boot_ms`` jump) and never rises above it by more than ``late_tol_s`` (a stamp behind: a replay, a clock
  that went back); the floor follows a clock drifting up to ``drift`` (2 %, PX4 SIH's 0.99x is 1 %).

A reading that breaks one is *inconsistent*: the switch goes back to unknown (as an RC loss), so an edge needs the
off and then the on each held ``debounce_s`` on the autopilot's own clock by readings that are all consistent.
Debouncing on ``time_boot_ms`` instead of the receive time: a burst delivered at once cannot make a debounce.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

__all__ = ["RcSwitchEdge", "RcStreamCheck", "SwitchState", "switch_value", "RC_UNUSED"]

#: RC_CHANNELS: UINT16_MAX marks an unused channel; 0 is what an absent channel reads
RC_UNUSED = 65535


def switch_value(channels_us, channel: int) -> Optional[float]:
    """Raw value (us) of 1-based ``channel`` in one RC_CHANNELS reading, None if absent or invalid (0, 65535)."""
    if channels_us is None or not 1 <= channel <= len(channels_us):
        return None
    v = channels_us[channel - 1]
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) and 0.0 < v < RC_UNUSED else None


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

    def reset(self) -> None:
        """Unknown again, the off forgotten (RC lost, or a reading that is not the autopilot's stream)."""
        self.state, self._candidate, self._seen_off = SwitchState.UNKNOWN, None, False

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


@dataclass
class RcStreamCheck:
    """Is each RC_CHANNELS reading consistent with the autopilot's own stream?  :meth:`check` returns None or the
    reason it is not (module docstring).  ``rate_hz``: the RC_CHANNELS rate nrd requested."""

    rate_hz: float = 20.0
    jump_tol_s: float = 0.05
    late_tol_s: float = 0.5
    drift: float = 0.02
    _boot_s: float = math.nan
    _floor_s: float = math.nan

    def reset(self) -> None:
        self._boot_s = self._floor_s = math.nan

    def check(self, t_recv: float, time_boot_ms: Optional[int]) -> Optional[str]:
        """One reading, received at ``t_recv`` (s, the local clock) stamped ``time_boot_ms``."""
        if time_boot_ms is None or not math.isfinite(float(time_boot_ms)) or not math.isfinite(t_recv):
            self.reset()
            return "no time_boot_ms"
        boot = float(time_boot_ms) / 1000.0
        lag = t_recv - boot
        if not math.isfinite(self._boot_s):
            self._boot_s, self._floor_s = boot, lag
            return None
        d_boot = boot - self._boot_s
        problem = None
        if d_boot <= 0.0:
            problem = f"time_boot_ms went from {self._boot_s * 1e3:.0f} to {time_boot_ms} ms (not increasing)"
        elif d_boot < 0.5 / self.rate_hz:
            problem = (f"RC_CHANNELS {d_boot * 1e3:.1f} ms apart on the autopilot's clock: faster than twice the "
                       f"{self.rate_hz:g} Hz stream (a burst)")
        else:
            floor = self._floor_s + self.drift * d_boot  # the floor may rise with a slow clock, never jump
            if lag < floor - self.drift * d_boot - self.jump_tol_s:
                problem = (f"time_boot_ms jumped {(floor - lag) * 1e3:.0f} ms ahead of the time that passed "
                           "between the readings")
            elif lag > floor + self.late_tol_s:
                problem = f"time_boot_ms {(lag - floor) * 1e3:.0f} ms behind the autopilot's stream (a replay?)"
            else:
                self._floor_s = min(lag, floor)
        if problem is not None:
            self._boot_s, self._floor_s = boot, lag  # the next reading is judged against this one
            return problem
        self._boot_s = boot
        return None
