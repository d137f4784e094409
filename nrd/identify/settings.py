"""``identify:``: the identification flight of ``nrd identify`` (YAML ``identify``; every amplitude bounded).

The sequence (:mod:`nrd.identify.plan`), after the mission's take-off and settle at the hover point:
hover ``hover_s``; per body axis p, q, r a rate pulse of +amp then -amp (``pulse_s`` each, ``recover_s`` of
hover control after each); two collective-throttle steps (+``thrust_step``, -``thrust_step`` of PX4's normalized
thrust, ``thrust_step_s`` each); then constant-velocity legs along x and y (``leg_speed_mps`` over
``leg_length_m`` out and back); then the mission's return and landing.  The guard checks every tick as in any
flight (geofence, rates, tracking error); the legs are checked against the geofence before take-off.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from nrd.core.config import ConfigError, bounded, check_ranges

__all__ = ["IdentifySettings"]


@dataclass(frozen=True)
class IdentifySettings:
    """The identification sequence and the fit-quality gates (module docstring)."""

    controller: str = field(default="nr", metadata={
        "doc": "the controller that holds the hover and flies the legs between excitations (nr: the paper's, "
               "needs no lag model)"})
    hover_s: float = bounded(3.0, 1.0, 30.0, unit="s", doc="steady hover first: the hover throttle")
    rate_amp_radps: tuple[float, float, float] = bounded((0.6, 0.6, 0.8), 0.05, 3.0, unit="rad/s",
                                                          doc="rate-pulse amplitude per axis [p, q, r]")
    pulse_s: float = bounded(0.25, 0.05, 1.0, unit="s", doc="length of each rate pulse")
    recover_s: float = bounded(1.5, 0.5, 10.0, unit="s", doc="hover control after each pulse or step")
    thrust_step: float = bounded(0.05, 0.01, 0.2, doc="collective-throttle step, PX4 normalized thrust")
    thrust_step_s: float = bounded(0.3, 0.1, 1.0, unit="s", doc="length of each throttle step")
    leg_speed_mps: float = bounded(1.0, 0.2, 3.0, unit="m/s", doc="cruise speed of the constant-velocity legs")
    leg_length_m: float = bounded(2.5, 0.0, 20.0, unit="m", doc="length of each leg (0: no legs, no drag fit)")
    min_r2: float = bounded(0.8, 0.0, 1.0, doc="a lag fit below this R^2 is not used: that channel keeps the base "
                                               "config's numbers (a warning)")
    max_rel_ci: float = bounded(0.5, 0.01, 10.0, doc="a number whose 95 % interval is wider than this fraction of "
                                                     "it is not used: the base config's stays (a warning)")

    def __post_init__(self) -> None:
        check_ranges(self)
        from nrd.controllers.registry import controller_names

        if self.controller not in controller_names():
            raise ConfigError("", "controller", f"unknown controller {self.controller!r}; choose one of "
                                                f"{', '.join(controller_names())}")
