"""Operator signals, escalating (the shell's half of the safe path; the daemon acts on the next tick).

=====================  =================================================================
signal                 what the daemon does
=====================  =================================================================
1st SIGINT / SIGTERM   the safe path: hold where it is briefly, land, disarm
                       (:meth:`nrd.daemon.loop.Daemon.request_stop`)
2nd                    land now (:meth:`~nrd.daemon.loop.Daemon.request_land`: the guard's
                       ``operator_land``, MAV_CMD_NAV_LAND at once, no hold)
3rd and later          force-disarm (:meth:`~nrd.daemon.loop.Daemon.request_kill`;
                       MAV_CMD_COMPONENT_ARM_DISARM with 21196: the motors stop in the air)
SIGUSR1 (``nrd kill``) force-disarm at once
=====================  =================================================================

A repeated signal never restarts the hold (it used to, delaying the landing by
the hold time per signal).  The same object serves real signals (``nrd fly``,
installed with ``loop.add_signal_handler``) and scripted ones in lockstep
(:func:`nrd.app.runner.run_sim` ``signals=``), so both paths are one code path.
"""

from __future__ import annotations

__all__ = ["SignalEscalation", "STOP_SIGNALS"]

#: the signals that escalate (SIGUSR1 is the kill switch: always force-disarm)
STOP_SIGNALS = ("SIGINT", "SIGTERM")


class SignalEscalation:
    """Counts stop signals and forwards each to the daemon as its escalation step (module docstring)."""

    def __init__(self, daemon) -> None:
        self.daemon = daemon
        self.count = 0

    def __call__(self, name: str) -> str:
        """Handle signal ``name`` ('SIGINT', 'SIGTERM', 'SIGUSR1'); returns the step taken."""
        if name == "SIGUSR1":
            self.daemon.request_kill()
            return "force_disarm"
        if name not in STOP_SIGNALS:
            raise ValueError(f"unknown signal {name!r}; expected one of {', '.join(STOP_SIGNALS)} or SIGUSR1")
        self.count += 1
        if self.count == 1:
            self.daemon.request_stop(f"{name} received")
            return "stop"
        if self.count == 2:
            self.daemon.request_land(f"{name} received again: landing now")
            return "land"
        self.daemon.request_kill()
        return "force_disarm"
