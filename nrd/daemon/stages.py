"""Where a tick's time goes: the wall time of each stage of every streaming tick, in bounded memory.  Pure.

Stages (:meth:`nrd.daemon.loop.Daemon._tick`), us:

* ``receive`` -- MAVLink bytes parsed into messages since the previous tick (the transport calls the
  session between ticks: :meth:`nrd.link.session.MavSession.on_bytes`, :meth:`take_rx_times`);
* ``state`` -- those messages applied to the state cache and the session (pose checks, TIMESYNC answers);
* ``mission`` -- the operator's requests (kill, stop, land), the mission's step, the reference at the pose's
  time and the tracking error;
* ``guard`` -- the safety guard's checks of the vehicle and of the setpoint;
* ``controller`` -- :meth:`nrd.controllers.base.Controller.track` (or ``idle``): the controller's whole call;
* ``send`` -- the setpoint encoded (MAVLink 2) and written to the transport;
* ``link`` -- then the session's due sends (HEARTBEAT, TIMESYNC, stream requests, retries) and its events
  drained: after the setpoint, so they never delay it;
* ``log`` -- the ticks.csv row built and buffered (a flush when due);
* ``viewer`` -- the live view's per-tick call (0 without one).

``compute`` (tick start to setpoint written, the loop's ``compute_us``) is mission + guard +
controller + send; ``tick`` is the whole of it, compute + link + log + viewer.  ``receive`` and ``state`` run
outside the tick, before it.
"""

from __future__ import annotations

from typing import Optional, Sequence

from nrd.core.quantiles import BoundedQuantiles

__all__ = ["STAGES", "COMPUTE_STAGES", "LOG", "VIEWER", "TickStages"]

STAGES = ("receive", "state", "link", "mission", "guard", "controller", "send", "log", "viewer")
#: the stages inside ``compute_us`` (tick start to setpoint written); ``link`` runs after the setpoint
COMPUTE_STAGES = ("mission", "guard", "controller", "send")
#: the positions the daemon fills after the row is built
LOG, VIEWER = STAGES.index("log"), STAGES.index("viewer")


class TickStages:
    """Per-stage quantiles of the ticks :meth:`add` is given (seconds in, microseconds kept)."""

    def __init__(self) -> None:
        self.samples = {name: BoundedQuantiles() for name in STAGES + ("tick",)}
        self._order = tuple(self.samples[name] for name in STAGES)

    def add(self, seconds: Sequence[float]) -> None:
        """One tick: the stages' durations in :data:`STAGES` order, seconds."""
        total = 0.0
        for q, s in zip(self._order, seconds):
            q.add(s * 1e6)
        for s in seconds[2:]:  # receive and state ran before the tick
            total += s
        self.samples["tick"].add(total * 1e6)

    @property
    def count(self) -> int:
        return self.samples["tick"].count

    def summary(self) -> Optional[dict]:
        """``{stage: {median, p99, max, n}}`` in us (None before the first tick)."""
        if self.count == 0:
            return None
        out = {}
        for name, q in self.samples.items():
            s = q.summary()
            out[name] = {"median": _r(s["median"]), "p99": _r(s["p99"]), "max": _r(q.max if q.count else None),
                         "n": q.count}
        return out


def _r(v: Optional[float]) -> Optional[float]:
    return None if v is None else round(float(v), 2)
