"""The controller contract: what the daemon calls, and what a controller hands back.

The daemon (:mod:`nrd.daemon.loop`) knows controllers only through
:class:`Controller`; :mod:`nrd.controllers.registry` maps each ``--controller``
name to the module that builds one.  A controller is pure apart from the time
sync it is bound to: numbers in (time, the vehicle-state cache, the reference),
one MAVLink setpoint out.

Calls, in the order the daemon makes them:

* ``bind_timesync(timesync)`` once, before the first tick: the link's
  :class:`nrd.link.timesync.TimeSync` (latency-aware controllers read pose ages
  and the round trip from it; the others ignore it);
* ``prepare(traj)`` once, before the first tick, where the controller has it (optional): work on the whole
  trajectory that must not run inside a tick (nr-plus's feasibility check against its barrier box);
* ``idle(t, vehicle)`` each tick while streaming on the ground or before the
  track (PX4 needs a setpoint stream to enter and hold OFFBOARD);
* ``track(t, dt, vehicle, reference)`` each tick while airborne, with ``dt`` the
  measured tick interval (s) and ``reference`` a trajectory-like object with
  ``sample(t) -> RefSample``;
* ``reset()`` when the mission re-engages (the next ``track`` starts afresh);
* ``drain_notes()`` after each tick: decisions the controller took on its own
  (for events.jsonl), each returned once;
* ``describe()`` at the end: the controller's fields for summary.json.

A :class:`Setpoint` is the message to send plus generic diagnostics: the
commanded input ``u = [thrust_n, p, q, r]`` (NaN for position setpoints), the
throttle and its saturation flag, the reference the controller aimed at
(``r_future``, r(t + T)), and named values from :data:`DIAGNOSTIC_COLUMNS`
(prediction, barrier terms) that go to ticks.csv.  Nothing in the daemon
depends on how a controller computes them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Protocol, runtime_checkable

__all__ = ["Controller", "Setpoint", "DIAGNOSTIC_COLUMNS", "NAN4"]

NAN4 = (math.nan,) * 4

#: the named per-tick diagnostics a controller may report (ticks.csv columns; NaN when absent):
#: rho_* the controller's prediction of [x, y, z, yaw] at t + T; eta_* the barrier terms per input channel
DIAGNOSTIC_COLUMNS = ("rho_x", "rho_y", "rho_z", "rho_yaw", "eta_thrust", "eta_p", "eta_q", "eta_r")


@dataclass
class Setpoint:
    """One MAVLink setpoint to send (``name``, ``fields``) and what produced it (for the log)."""

    name: str
    fields: dict
    u: tuple = NAN4  #: commanded [thrust_n, p, q, r] (NaN where not a rate + thrust setpoint)
    throttle: float = math.nan  #: PX4's normalized thrust actually sent
    saturation: int = 0  #: the thrust model's saturation flag (-1 low, 0, +1 high)
    r_future: Optional[tuple] = None  #: r(t + T) [x, y, z, yaw] the controller aimed at
    diagnostics: Mapping[str, float] = field(default_factory=dict)  #: keys from DIAGNOSTIC_COLUMNS
    barrier_active: bool = False  #: an input barrier modified the command this tick


@runtime_checkable
class Controller(Protocol):
    """What the daemon calls (module docstring)."""

    name: str
    horizon_s: float  #: prediction horizon T (0 for controllers that aim at r(t))

    def bind_timesync(self, timesync: Any) -> None: ...

    def idle(self, t: float, vehicle: Any) -> Setpoint: ...

    def track(self, t: float, dt: float, vehicle: Any, reference: Any) -> Setpoint: ...

    def reset(self) -> None: ...

    def drain_notes(self) -> list[str]: ...

    def describe(self) -> dict: ...
