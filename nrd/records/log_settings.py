"""``log:``: what a mission does when its flight log cannot be written (YAML ``log``).

A failing log never touches the flight (nrd.records.flightlog: every write catches the OSError and the log goes
on degraded).  ``on_write_error`` says whether the mission goes on:

* ``continue`` (default): the mission flies on as planned, logging what it can.  The mission is a preflight-checked
  trajectory under a guard that does not depend on the log (pose, geofence, tracking, link, RC); landing early
  changes the flight for a failure outside it, and a landing is itself a manoeuvre flown wherever the vehicle is;
* ``land``: the mission takes its safe path at once (hold, land, disarm), for users whose rule is "no flight
  without a record".
"""

from __future__ import annotations

from dataclasses import dataclass, field

from nrd.core.config import ConfigError

__all__ = ["LogSettings", "ON_WRITE_ERROR"]

ON_WRITE_ERROR = ("continue", "land")


@dataclass(frozen=True)
class LogSettings:
    """``log``: the flight log's failure rule."""

    on_write_error: str = field(default="continue", metadata={
        "doc": "when the flight log cannot be written (disk full, I/O error, read-only): continue (the mission goes "
               "on, logging degraded) | land (hold, land, disarm now)"})

    def __post_init__(self) -> None:
        if self.on_write_error not in ON_WRITE_ERROR:
            raise ConfigError("", "on_write_error", f"{self.on_write_error!r} is not one of "
                                                   f"{', '.join(ON_WRITE_ERROR)}")
