"""Quadrotor vehicle models for sitl_mock's physics: YAML in ``configs/vehicles/``.

A :class:`VehicleModel` holds the rigid body (mass, principal inertia in body FRD),
the rotor geometry in PX4's control-allocation terms (``CA_ROTORi_PX/PY/KM``,
quad-X order 0 front-right, 1 rear-left, 2 front-left, 3 rear-right), the
COLLECTIVE thrust model of :mod:`nrd.core.thrust_models` (rotor ``i`` at actuator
state ``u_i`` gives ``F(u_i) / 4``, ``F`` the force with all rotors at ``u_i``),
first-order motor time constants and body-axis drag.

Sign conventions (PX4 ``ActuatorEffectivenessRotors`` with the rotor axis along
-body z): rotor ``i`` with thrust ``f_i`` at ``(px_i, py_i, 0)`` produces
``tau = (-py_i f_i, px_i f_i, km_i f_i)`` in FRD.  ``km_i > 0`` is a CCW rotor
(seen from above): its reaction torque on the body is CW seen from above, i.e.
positive about FRD z (down), so it yaws the vehicle to the right.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import sitl_mock
from nrd.core.config import ConfigError, bounded, check_ranges, load_yaml
from nrd.core.frames import GRAVITY_MPS2
from nrd.core.thrust_models import ThrustModel, ThrustModelConfig

__all__ = ["VehicleModel", "VEHICLES_DIR", "load_vehicle", "list_vehicles"]

#: Directory of the shipped vehicle YAMLs (``configs/vehicles/NAME.yaml`` in the repo).
VEHICLES_DIR = Path(sitl_mock.__file__).resolve().parents[1] / "configs" / "vehicles"

_MISSING = dataclasses.MISSING
_TUPLE_LENGTHS = {
    "inertia_kgm2": 3,
    "rotor_px_m": 4,
    "rotor_py_m": 4,
    "rotor_km": 4,
    "drag_linear_n_per_mps": 3,
    "drag_quadratic_n_per_mps2": 3,
    "rotor_thrust_scale": 4,
}


@dataclass(frozen=True)
class VehicleModel:
    """A quad-X rotorcraft: rigid body, rotors, thrust model, motor lag, drag.

    Derived (not fields): ``thrust`` (the built :class:`nrd.core.thrust_models.ThrustModel`),
    ``hover_throttle`` (``F(u) = m g``), ``max_thrust_n`` (``F(1)``), ``weight_n`` (``m g``).
    """

    name: str = dataclasses.field(metadata={"doc": "vehicle name"})
    mass_kg: float = bounded(_MISSING, 0.0, 100.0, lo_open=True, unit="kg", doc="total mass")
    inertia_kgm2: tuple[float, float, float] = bounded(
        _MISSING, 0.0, 100.0, lo_open=True, unit="kg m^2", doc="principal inertia Ixx, Iyy, Izz (body FRD)"
    )
    rotor_px_m: tuple[float, float, float, float] = bounded(
        _MISSING, -5.0, 5.0, unit="m", doc="rotor x positions, FRD (PX4 CA_ROTORi_PX)"
    )
    rotor_py_m: tuple[float, float, float, float] = bounded(
        _MISSING, -5.0, 5.0, unit="m", doc="rotor y positions, FRD (PX4 CA_ROTORi_PY)"
    )
    rotor_km: tuple[float, float, float, float] = bounded(
        _MISSING, -1.0, 1.0, unit="N m/N", doc="reaction torque per newton of rotor thrust, + = CCW rotor (PX4 CA_ROTORi_KM)"
    )
    thrust_model: ThrustModelConfig = dataclasses.field(metadata={"doc": "collective thrust model (nrd.core.thrust_models)"})
    motor_tau_up_s: float = bounded(_MISSING, 0.0, 1.0, lo_open=True, unit="s", doc="motor time constant, spinning up")
    motor_tau_down_s: float = bounded(_MISSING, 0.0, 1.0, lo_open=True, unit="s", doc="motor time constant, spinning down")
    drag_linear_n_per_mps: tuple[float, float, float] = bounded(
        (0.0, 0.0, 0.0), 0.0, 100.0, unit="N/(m/s)", doc="linear drag per body axis, on air-relative velocity"
    )
    drag_quadratic_n_per_mps2: tuple[float, float, float] = bounded(
        (0.0, 0.0, 0.0), 0.0, 100.0, unit="N/(m/s)^2", doc="quadratic drag per body axis, on air-relative velocity"
    )
    angular_drag_nm_per_radps: float = bounded(0.0, 0.0, 10.0, unit="N m/(rad/s)", doc="angular damping, all axes")
    rotor_thrust_scale: tuple[float, float, float, float] = bounded(
        (1.0, 1.0, 1.0, 1.0), 0.0, 3.0, doc="per-rotor efficiency: actual thrust / thrust model (faults, thrust-curve error)"
    )

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError("", "name", f"expected a non-empty string, got {self.name!r}")
        for key, n in _TUPLE_LENGTHS.items():
            value = getattr(self, key)
            if not isinstance(value, tuple) or len(value) != n:
                raise ConfigError("", key, f"expected a list of {n} numbers, got {value!r}")
        check_ranges(self)
        if not isinstance(self.thrust_model, ThrustModelConfig):
            raise ConfigError(
                "", "thrust_model", f"expected a ThrustModelConfig (YAML {{name: ..., params: ...}}), got {type(self.thrust_model).__name__}"
            )
        n_rotors = getattr(self.thrust_model.params, "n_rotors", 4)
        if n_rotors != 4:
            raise ConfigError(
                "", "thrust_model.params.n_rotors", f"{n_rotors}: sitl_mock vehicles are quadrotors, the collective model must be for 4 rotors"
            )
        ixx, iyy, izz = self.inertia_kgm2
        # principal moments of a rigid body obey the triangle inequalities
        for a, b, c, label in ((ixx, iyy, izz, "Ixx + Iyy >= Izz"), (iyy, izz, ixx, "Iyy + Izz >= Ixx"), (izz, ixx, iyy, "Izz + Ixx >= Iyy")):
            if a + b < c * (1.0 - 1e-9):
                raise ConfigError("", "inertia_kgm2", f"{self.inertia_kgm2!r} is not a rigid body's inertia: needs {label}")
        thrust = self.thrust_model.build()
        try:
            hover = thrust.hover_throttle(self.mass_kg, GRAVITY_MPS2)
        except ValueError as exc:
            raise ConfigError("", "mass_kg", f"the thrust model cannot hover this vehicle: {exc}") from None
        object.__setattr__(self, "_thrust", thrust)
        object.__setattr__(self, "_hover_throttle", hover)

    @property
    def thrust(self) -> ThrustModel:
        """The collective thrust model (force of all 4 rotors at one throttle)."""
        return self._thrust  # type: ignore[attr-defined]

    @property
    def hover_throttle(self) -> float:
        """Actuator state with ``F(u) = m g`` (all rotors equal, level)."""
        return self._hover_throttle  # type: ignore[attr-defined]

    @property
    def max_thrust_n(self) -> float:
        """Collective thrust at u = 1, N."""
        return self.thrust.max_force_n

    @property
    def weight_n(self) -> float:
        """``m g``, N (g = nrd.core.frames.GRAVITY_MPS2)."""
        return self.mass_kg * GRAVITY_MPS2


def list_vehicles() -> list[str]:
    """Names of the shipped vehicles (``configs/vehicles/*.yaml``), sorted."""
    if not VEHICLES_DIR.is_dir():
        return []
    return sorted(p.stem for p in VEHICLES_DIR.glob("*.yaml"))


def load_vehicle(name_or_path: str | Path) -> VehicleModel:
    """A shipped vehicle by name (``x500``) or any vehicle YAML by path.

    A name resolves to ``configs/vehicles/NAME.yaml``; an unknown name raises
    ValueError listing the available ones.  YAML errors are ConfigError naming
    the file and the key.
    """
    text = str(name_or_path)
    p = Path(text)
    looks_like_path = isinstance(name_or_path, Path) or p.suffix in (".yaml", ".yml") or "/" in text or "\\" in text
    if not looks_like_path:
        candidate = VEHICLES_DIR / f"{text}.yaml"
        if not candidate.is_file():
            raise ValueError(f"unknown vehicle {text!r}; available vehicles: {', '.join(list_vehicles()) or 'none'} (or pass a YAML path)")
        p = candidate
    return load_yaml(p, VehicleModel)

