"""``service:``: what ``nrd serve`` does between missions and how it starts one (YAML ``service``).

Validated at start-up like every section (:mod:`nrd.core.config`); the RC offboard switch's channel and threshold
are the guard's (``guard.rc_offboard_channel``, ``guard.rc_switch_threshold_us``): one switch, one meaning.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from nrd.core.config import ConfigError, bounded, check_ranges

__all__ = ["ServiceSettings"]


@dataclass(frozen=True)
class ServiceSettings:
    """``nrd serve``: the RC-switch mission, the control socket, the idle loop, the run directories."""

    rc_start: bool = field(default=True, metadata={
        "doc": "start a mission on the RC offboard switch's rising edge (guard.rc_offboard_channel), never on its "
               "level at boot"})
    rc_start_unsigned_udp: bool = field(default=False, metadata={
        "doc": "allow rc_start over an unsigned UDP link (any program on the network can send RC_CHANNELS with the "
               "autopilot's ids there); false: refused at start-up, said in nrd ctl status; serial links and signed "
               "links (link.signing_key_file) need nothing"})
    rc_debounce_s: float = bounded(0.2, 0.0, 5.0, unit="s", doc="the switch must read on (or off) this long")
    rc_hysteresis_us: float = bounded(50.0, 0.0, 400.0, unit="us",
                                      doc="on: >= threshold + this; off: < threshold - this")
    traj: str = field(default="lemniscate", metadata={"doc": "the RC-switch mission's trajectory"})
    controller: Optional[str] = field(default=None, metadata={
        "doc": "the RC-switch mission's controller (null: loop.controller)"})
    duration_s: Optional[float] = field(default=None, metadata={
        "doc": "the RC-switch mission's tracking time, s, 0.1..3600 (null: mission.default_duration_s)"})
    period_s: Optional[float] = field(default=None, metadata={
        "doc": "the RC-switch mission's trajectory period, s, 0.1..3600 (null: the trajectory's own)"})
    control_socket: Optional[str] = field(default=None, metadata={
        "doc": "the control socket's path (null: $RUNTIME_DIRECTORY/ctl.sock under systemd, else the runtime "
               "directory of nrd.app.runtime); mode 0660; there is no network listener"})
    idle_rate_hz: float = bounded(20.0, 5.0, 500.0, unit="Hz",
                                  doc="the service loop's rate between missions (link, RC switch, watchdog)")
    keep_runs: int = bounded(200, 1, 100000, doc="run directories kept under the log root (oldest deleted first)")
    max_log_mb: float = bounded(4000.0, 1.0, 1e7, unit="MB", doc="total size of the run directories kept")
    min_free_mb: float = bounded(200.0, 0.0, 1e7, unit="MB",
                                 doc="a mission is refused when the log root's file system has less free space")

    def __post_init__(self) -> None:
        for name in ("rc_start", "rc_start_unsigned_udp"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError("", name, f"expected true or false, got {getattr(self, name)!r}")
        if isinstance(self.keep_runs, bool) or not isinstance(self.keep_runs, int):
            raise ConfigError("", "keep_runs", f"expected a whole number 1..100000, got {self.keep_runs!r}")
        check_ranges(self)
        for name in ("duration_s", "period_s"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.1 <= v <= 3600.0):
                raise ConfigError("", name, f"{v!r} is out of range; allowed: 0.1..3600 s or null")
        from nrd.trajectories import list_trajectories, trajectory_aliases

        names = list_trajectories() + sorted(trajectory_aliases())
        if self.traj not in names:
            raise ConfigError("", "traj", f"unknown trajectory {self.traj!r}; choose one of {', '.join(names)}")
        if self.controller is not None:
            from nrd.controllers.registry import controller_names

            if self.controller not in controller_names():
                raise ConfigError("", "controller", f"unknown controller {self.controller!r}; choose one of "
                                                    f"{', '.join(controller_names())} or null")
        if self.control_socket is not None and (not isinstance(self.control_socket, str) or not self.control_socket):
            raise ConfigError("", "control_socket", f"expected a file path or null, got {self.control_socket!r}")
