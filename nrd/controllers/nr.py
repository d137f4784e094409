"""``--controller nr``: the paper's Newton-Raphson flow controller, as the daemon sees it.

Body rates and collective thrust from :class:`nrd.control.nr_flow.NRController`,
sent as SET_ATTITUDE_TARGET (82) with type_mask 128 (attitude ignored; all three
rates valid, as PX4 requires); thrust converted from newtons to PX4's
normalized throttle only here (:mod:`nrd.core.thrust_models`).  Before take-off
(streaming so PX4 accepts OFFBOARD) it sends zero rates and a low idle thrust.

``nr`` is always exactly the paper's controller: :func:`make` refuses a
``controller`` section with any variant beyond the paper switched on, naming
the keys (fly those with ``--controller nr-variants``, :mod:`nrd.controllers.nr_plus`).

Diagnostics per tick (:data:`nrd.controllers.base.DIAGNOSTIC_COLUMNS`): the
prediction rho(x, u) of [x, y, z, yaw] at t + T and the barrier terms eta per
input channel; ``barrier_active`` when any eta is non-zero.
"""

from __future__ import annotations

from typing import Any, Optional

from nrd.control.compiled import predictor_path
from nrd.control.nr_flow import NRConfig, NRStep
from nrd.control.nr_flow import NRController as NRFlow
from nrd.controllers.base import Setpoint
from nrd.core.config import ConfigError
from nrd.core.frames import GRAVITY_MPS2
from nrd.trajectories.base import output_at

__all__ = ["NRController", "make", "variant_keys", "refuse_variants", "TYPE_MASK_RATES", "IDLE_THRUST_FRACTION"]

TYPE_MASK_RATES = 128  # attitude ignored, roll/pitch/yaw rates and thrust used
IDLE_THRUST_FRACTION = 0.3  # of the hover thrust, before take-off

_RHO_KEYS = ("rho_x", "rho_y", "rho_z", "rho_yaw")
_ETA_KEYS = ("eta_thrust", "eta_p", "eta_q", "eta_r")

#: NRConfig.variants name -> the ``controller`` key(s) that switch it on
_VARIANT_KEYS = {
    "input_profile": ("input_profile",),
    "lag_compensation": ("lag_compensation",),
    "enhanced_feedforward": ("enhanced_feedforward",),
    "offset_rejection": ("offset_ki_per_s",),
    "latency_compensation": ("latency_compensation",),
    "channel_horizons": ("horizons_s",),
    "drag": ("drag_n_per_mps",),
    "disturbance_observer": ("disturbance_observer_radps",),
}


def variant_keys(config: NRConfig) -> list[str]:
    """The ``controller.*`` keys of the variants switched on in ``config`` (empty: the paper's controller)."""
    return [f"controller.{k}" for v in config.variants for k in _VARIANT_KEYS.get(v, (v,))]


def refuse_variants(config: NRConfig) -> None:
    """Raise :class:`ConfigError` if ``config`` switches on a variant beyond the paper (``nr`` is the paper's)."""
    keys = variant_keys(config)
    if keys:
        raise ConfigError("", ", ".join(keys),
                          "switched on, but `nr` is the paper's controller: fly the variants with "
                          "--controller nr-variants, or switch them off")


def step_diagnostics(step: NRStep) -> tuple[dict, bool]:
    """(diagnostics, barrier_active) of one NR step: rho -> rho_*, eta -> eta_*; active when any eta != 0."""
    d = {k: float(v) for k, v in zip(_RHO_KEYS, step.rho)}
    d.update({k: float(v) for k, v in zip(_ETA_KEYS, step.eta)})
    return d, any(e != 0.0 for e in step.eta)


class NRController:
    """The paper's NR flow (:class:`nrd.control.nr_flow.NRController`) behind :class:`nrd.controllers.base.Controller`."""

    def __init__(self, config: NRConfig, thrust_model, name: str = "nr"):
        self.name = name
        self.config = config
        self.thrust_model = thrust_model
        self.controller = NRFlow(config)
        self.horizon_s = config.horizon_s
        self.notes: list[str] = []  # what the controller decided on its own (all so far)
        self._drained = 0
        self._engaged = False

    # --- the contract ---------------------------------------------------------------------------

    def bind_timesync(self, timesync: Any) -> None:
        """The paper's controller takes the pose as now: it has no use for the time sync."""

    def idle(self, t: float, vehicle) -> Setpoint:
        f = IDLE_THRUST_FRACTION * self.config.mass_kg * self.config.gravity_mps2
        cmd = self.thrust_model.throttle_from_force(max(f, self.thrust_model.min_force_n))
        self._engaged = False
        return self._rates(t, (f, 0.0, 0.0, 0.0), cmd, None)

    def track(self, t: float, dt: float, vehicle, reference) -> Setpoint:
        if not self._engaged:
            self.controller.reset()  # hover input: the integrator starts at m g
            self._engaged = True
        x = vehicle.state_vector()
        r_future = output_at(reference, t + self.horizon_s)  # r(t+T): the position and yaw, no derivatives
        step = self.controller.step(x, r_future, dt)
        cmd = self.thrust_model.throttle_from_force(step.u[0])
        sp = self._rates(t, step.u, cmd, step)
        sp.r_future = r_future
        return sp

    def reset(self) -> None:
        """The next :meth:`track` starts afresh (the flow's input back to hover)."""
        self._engaged = False

    def drain_notes(self) -> list[str]:
        new = self.notes[self._drained:]
        self._drained = len(self.notes)
        return list(new)

    def describe(self) -> dict:
        c = self.config
        return {
            "controller_variants": list(c.variants),
            "controller_horizon_s": self.horizon_s,
            "controller_notes": list(self.notes),
            "predictor": c.predictor,
            # which code the predictor runs: numba's kernels or the plain-Python reference (nrd.control.compiled)
            "controller_backend": predictor_path(self.controller.predictor),
            "alpha": list(c.alpha),
            "rate_limit_radps": list(c.rate_limit_radps),
            "thrust_limits_n": [c.thrust_min_n, c.thrust_max_n],
        }

    # --- the message ----------------------------------------------------------------------------

    def _rates(self, t, u, cmd, step: Optional[NRStep]) -> Setpoint:
        fields = dict(time_boot_ms=int(t * 1000) & 0xFFFFFFFF, type_mask=TYPE_MASK_RATES, q=[1.0, 0.0, 0.0, 0.0],
                      body_roll_rate=u[1], body_pitch_rate=u[2], body_yaw_rate=u[3], thrust=cmd.throttle)
        diagnostics, active = step_diagnostics(step) if step is not None else ({}, False)
        return Setpoint("SET_ATTITUDE_TARGET", fields, tuple(u), cmd.throttle, cmd.saturation,
                        diagnostics=diagnostics, barrier_active=active)


def make(app_cfg) -> NRController:
    """``nr``: the ``controller`` section exactly as the paper's controller (variants refused)."""
    refuse_variants(app_cfg.controller)
    return NRController(app_cfg.controller, app_cfg.vehicle.thrust_model.build())
