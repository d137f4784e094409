"""Yaw handling: shortest-angle errors and unwrapping of wrapped measurements.

PX4 reports yaw in [-pi, pi]; references may be multi-turn (yaw = 2 pi t / 20
keeps growing).  The controller's yaw error is always the shortest signed angle
``wrap(r - y)`` in [-pi, pi), so a reference at 3 pi + 0.1 and a measurement at
-pi + 0.1 are 0 apart.  :class:`YawUnwrapper` turns a stream of wrapped
measurements into a continuous angle (for logs, plots and RMSE).
"""

from __future__ import annotations

import math

from nrd.core.frames import wrap_pi

__all__ = ["yaw_error", "YawUnwrapper"]

_TWO_PI = 2.0 * math.pi


def yaw_error(reference_rad: float, measured_rad: float) -> float:
    """Shortest signed angle from measured to reference, in [-pi, pi)."""
    return wrap_pi(reference_rad - measured_rad)


class YawUnwrapper:
    """Continuous yaw from wrapped samples: each step is taken as the shortest turn.

    Correct while the true yaw moves less than pi between samples (at 30 Hz,
    any yaw rate below 94 rad/s).
    """

    def __init__(self, initial_rad: float | None = None):
        self._value = initial_rad

    @property
    def value(self) -> float | None:
        return self._value

    def update(self, wrapped_rad: float) -> float:
        if not math.isfinite(wrapped_rad):
            raise ValueError(f"yaw sample {wrapped_rad!r} is not finite")
        if self._value is None:
            self._value = wrapped_rad
        else:
            self._value += wrap_pi(wrapped_rad - self._value)
        return self._value
