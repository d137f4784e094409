"""Collective thrust force (N) <-> normalized throttle (PX4 SET_ATTITUDE_TARGET.thrust).

The throttle ``u`` in 0..1 is PX4's collective thrust command, a fraction of MAX
thrust (not of hover).  The force ``F`` is the total over all rotors, in newtons,
positive (it acts along -body z).  Every model maps ``u`` monotonically onto
``[min_force_n, max_force_n]``; a force outside that range is clamped and the
clamp is reported in :class:`ThrustCommand` (``saturation`` -1 / 0 / +1), never
silently.  NaN or infinite inputs raise ValueError.

Models (YAML ``{name: <model>, params: {...}}``, see :class:`ThrustModelConfig`):

* ``generic_kw2``: n rotors, each ``k w^2`` with an affine speed map
  ``w = w_min + (w_max - w_min) u``: ``F = n k w^2``.
* ``gazebo_iris``: preset of ``generic_kw2`` (Gazebo-classic iris):
  n = 4, k = 5.84e-6 N/(rad/s)^2, ``w = 1000 u + 100`` rad/s.
* ``gazebo_x500``: preset of ``generic_kw2`` (Gazebo x500): n = 4,
  k = 8.54858e-6 N/(rad/s)^2, ``w = 1000 u`` rad/s.
* ``linear``: ``F = F_max u`` (PX4 SIH quadx: 4 x 5 N = 20 N).
* ``x500v2_paper``: the paper's Holybro x500 v2 measured fit
  ``u = a F + b sqrt(F) + c`` (a = 0.00705385, b = 0.0807474, c = 0.0252576),
  which DEFINES the model; ``force_from_throttle`` is its exact inverse.

Hover throttles (``hover_throttle``, g = 9.80665): iris 1.535 kg 0.7027;
x500 2.064 kg 0.7694; linear 20 N, 1.0 kg 0.4903 (PX4 SIH recording: 0.4901);
x500v2_paper 1.69 kg 0.4709.

Scalar code (``math``, no numpy): these run at 100-500 Hz.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping, NamedTuple

from nrd.core.config import ConfigError, bounded, check_ranges, from_mapping
from nrd.core.frames import GRAVITY_MPS2
from nrd.core.numeric import all_finite

__all__ = [
    "THRUST_MODEL_NAMES",
    "ThrustCommand",
    "ThrustForce",
    "ThrustModel",
    "RotorKw2Params",
    "GazeboIrisParams",
    "GazeboX500Params",
    "LinearParams",
    "X500v2PaperParams",
    "RotorKw2Thrust",
    "LinearThrust",
    "SqrtFitThrust",
    "ThrustModelConfig",
    "make_thrust_model",
]


class ThrustCommand(NamedTuple):
    """A throttle for PX4 and whether the requested force had to be clamped.

    ``saturation``: -1 force below ``min_force_n`` (throttle clamped to the
    minimum), 0 within range, +1 above ``max_force_n`` (throttle clamped to 1).
    """

    throttle: float
    saturation: int


class ThrustForce(NamedTuple):
    """The force of a throttle and whether the throttle was outside the model's range.

    ``saturation``: -1 throttle below the model's minimum (``min_throttle``, or
    below 0), 0 within range, +1 above 1.
    """

    force_n: float
    saturation: int


def _finite(value: float, what: str) -> float:
    """``float(value)``, or ValueError naming ``what`` if it is NaN or infinite."""
    x = float(value)
    if not all_finite(x):
        raise ValueError(f"{what} must be a finite number, got {x!r}; check the controller output upstream")
    return x


# --- parameters (validated by nrd.core.config) --------------------------------------------


def _required(lo: float, hi: float | None = None, *, lo_open: bool = False, unit: str = "", doc: str = "") -> Any:
    """A field like :func:`nrd.core.config.bounded` but without a default: the YAML must give it."""
    return dataclasses.field(metadata={"range": (lo, hi, lo_open, False), "unit": unit, "doc": doc})


@dataclass(frozen=True)
class RotorKw2Params:
    """``generic_kw2``: ``F = n k w^2``, ``w = w_min + (w_max - w_min) u`` (rotor speed in rad/s).

    Every key is required (no generic vehicle exists); the presets below give defaults.
    """

    n_rotors: int = _required(1, 32, doc="number of rotors")
    k_n_per_radps2: float = _required(0.0, lo_open=True, unit="N/(rad/s)^2", doc="per-rotor thrust coefficient")
    w_min_radps: float = _required(0.0, unit="rad/s", doc="rotor speed at throttle 0")
    w_max_radps: float = _required(0.0, lo_open=True, unit="rad/s", doc="rotor speed at throttle 1")

    def __post_init__(self) -> None:
        check_ranges(self)
        if isinstance(self.n_rotors, float) or not isinstance(self.n_rotors, int):
            raise ConfigError("", "n_rotors", f"expected a whole number, got {self.n_rotors!r}")
        if not self.w_max_radps > self.w_min_radps:
            raise ConfigError(
                "",
                "w_max_radps",
                f"{self.w_max_radps!r} rad/s must be greater than w_min_radps ({self.w_min_radps!r} rad/s)",
            )


@dataclass(frozen=True)
class GazeboIrisParams(RotorKw2Params):
    """``gazebo_iris`` preset of ``generic_kw2``: Gazebo-classic iris (PX4 sitl_gazebo
    motor model): 4 rotors, k = 5.84e-6 N/(rad/s)^2, ``w = 1000 u + 100`` (max 1100 rad/s)."""

    n_rotors: int = bounded(4, 1, 32, doc="number of rotors")
    k_n_per_radps2: float = bounded(5.84e-6, 0.0, lo_open=True, unit="N/(rad/s)^2", doc="per-rotor thrust coefficient")
    w_min_radps: float = bounded(100.0, 0.0, unit="rad/s", doc="rotor speed at throttle 0")
    w_max_radps: float = bounded(1100.0, 0.0, lo_open=True, unit="rad/s", doc="rotor speed at throttle 1")


@dataclass(frozen=True)
class GazeboX500Params(RotorKw2Params):
    """``gazebo_x500`` preset of ``generic_kw2``: Gazebo (gz-sim) x500: 4 rotors,
    k = 8.54858e-6 N/(rad/s)^2, ``w = 1000 u`` (max 1000 rad/s, 8.55 N a rotor).

    With this speed map the 2.064 kg x500 hovers at u = 0.769.  The notes' "hover
    ~0.60" (PX4's gz x500 MPC_THR_HOVER) is F_hover / F_max = 0.592, the value of a
    force-linear map: if PX4's output mapping linearizes thrust, use ``linear``
    with ``max_force_n`` = 34.19432 instead.
    """

    n_rotors: int = bounded(4, 1, 32, doc="number of rotors")
    k_n_per_radps2: float = bounded(8.54858e-6, 0.0, lo_open=True, unit="N/(rad/s)^2", doc="per-rotor thrust coefficient")
    w_min_radps: float = bounded(0.0, 0.0, unit="rad/s", doc="rotor speed at throttle 0")
    w_max_radps: float = bounded(1000.0, 0.0, lo_open=True, unit="rad/s", doc="rotor speed at throttle 1")


@dataclass(frozen=True)
class LinearParams:
    """``linear``: ``F = F_max u`` (PX4 SIH quadx: 4 rotors x 5 N)."""

    max_force_n: float = bounded(20.0, 0.0, lo_open=True, unit="N", doc="total thrust at throttle 1")

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True)
class X500v2PaperParams:
    """``x500v2_paper``: measured fit ``u = a F + b sqrt(F) + c`` (F in N), Holybro x500 v2
    (1.69 kg), from the paper's authors.  Defaults are their coefficients."""

    a_per_n: float = bounded(0.00705385, 0.0, 1.0, unit="1/N", doc="linear coefficient a")
    b_per_sqrt_n: float = bounded(0.0807474, 0.0, 1.0, unit="1/sqrt(N)", doc="square-root coefficient b")
    c: float = bounded(0.0252576, 0.0, 1.0, hi_open=True, doc="throttle at zero force")

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.a_per_n == 0.0 and self.b_per_sqrt_n == 0.0:
            raise ConfigError(
                "",
                "b_per_sqrt_n",
                "a_per_n and b_per_sqrt_n are both 0: throttle would not depend on force; give at least one > 0",
            )


# --- models ---------------------------------------------------------------------------


class ThrustModel(abc.ABC):
    """Monotone map between collective force ``F`` in ``[min_force_n, max_force_n]`` and
    throttle ``u`` in ``[min_throttle, 1]``; ``min_throttle`` is the throttle of ``min_force_n``."""

    __slots__ = ("_name", "_f_min", "_f_max", "_u_min")

    def __init__(self, name: str, min_force_n: float, max_force_n: float, min_throttle: float):
        self._name = name
        self._f_min = min_force_n
        self._f_max = max_force_n
        self._u_min = min_throttle

    @property
    def name(self) -> str:
        """The model's name in YAML (``THRUST_MODEL_NAMES``)."""
        return self._name

    @property
    def min_force_n(self) -> float:
        """Force at the lowest throttle, N."""
        return self._f_min

    @property
    def max_force_n(self) -> float:
        """Force at throttle 1, N."""
        return self._f_max

    @property
    def min_throttle(self) -> float:
        """Throttle of ``min_force_n`` (0 except for fits with an offset)."""
        return self._u_min

    @abc.abstractmethod
    def _throttle(self, thrust_n: float) -> float:
        """Throttle of a force strictly inside (min_force_n, max_force_n)."""

    @abc.abstractmethod
    def _force(self, throttle: float) -> float:
        """Force of a throttle strictly inside (min_throttle, 1)."""

    def throttle_from_force(self, thrust_n: float) -> ThrustCommand:
        """Throttle for collective force ``thrust_n`` (N), clamped to the model's range.

        Raises ValueError if ``thrust_n`` is NaN or infinite.
        """
        f = _finite(thrust_n, "thrust_n")
        if f <= self._f_min:
            return ThrustCommand(self._u_min, -1 if f < self._f_min else 0)
        if f >= self._f_max:
            return ThrustCommand(1.0, 1 if f > self._f_max else 0)
        u = self._throttle(f)
        # rounding only: the exact value lies inside [u_min, 1]
        return ThrustCommand(min(max(u, self._u_min), 1.0), 0)

    def force_from_throttle_with_saturation(self, throttle: float) -> ThrustForce:
        """Force (N) of ``throttle`` clamped to ``[min_throttle, 1]``, with the clamp reported."""
        u = _finite(throttle, "throttle")
        if u <= self._u_min:
            return ThrustForce(self._f_min, -1 if u < self._u_min else 0)
        if u >= 1.0:
            return ThrustForce(self._f_max, 1 if u > 1.0 else 0)
        return ThrustForce(min(max(self._force(u), self._f_min), self._f_max), 0)

    def force_from_throttle(self, throttle: float) -> float:
        """Force (N) of ``throttle`` clamped to ``[min_throttle, 1]``; see
        :meth:`force_from_throttle_with_saturation` to learn whether it was clamped.

        The physics hot path (16 calls per 2 ms step): no tuple is built.
        """
        u = float(throttle)
        if u - u != 0.0:  # NaN or +-inf
            raise ValueError(f"throttle must be a finite number, got {throttle!r}")
        if u <= self._u_min:
            return self._f_min
        if u >= 1.0:
            return self._f_max
        f = self._force(u)
        return self._f_min if f < self._f_min else (self._f_max if f > self._f_max else f)

    def _force_function(self):
        """A plain function ``u -> force_from_throttle(u)`` for throttles already known finite (simulator hot path)."""
        return self.force_from_throttle

    def hover_throttle(self, mass_kg: float, g: float = GRAVITY_MPS2) -> float:
        """Throttle giving ``F = m g``.  ValueError if the model cannot produce that force."""
        m = _finite(mass_kg, "mass_kg")
        gg = _finite(g, "g")
        if m <= 0.0 or gg <= 0.0:
            raise ValueError(f"hover_throttle needs mass_kg > 0 and g > 0, got mass_kg={m!r}, g={gg!r}")
        f = m * gg
        if not self._f_min <= f <= self._f_max:
            raise ValueError(
                f"{self._name}: hovering {m:g} kg needs {f:.4g} N, outside the model's "
                f"{self._f_min:.4g}..{self._f_max:.4g} N; check the vehicle mass or pick the model of this vehicle"
            )
        return self.throttle_from_force(f).throttle


class RotorKw2Thrust(ThrustModel):
    """``F = n k w^2`` with ``w = w_min + (w_max - w_min) u``; inverse
    ``u = (sqrt(F / (n k)) - w_min) / (w_max - w_min)`` (rotor momentum theory's
    ``T ~ w^2`` as in the Gazebo motor models)."""

    __slots__ = ("_params", "_nk", "_w_min", "_w_span")

    def __init__(self, params: RotorKw2Params, name: str = "generic_kw2"):
        if not isinstance(params, RotorKw2Params):
            raise TypeError(f"RotorKw2Thrust needs RotorKw2Params, got {type(params).__name__}")
        self._params = params
        self._nk = params.n_rotors * params.k_n_per_radps2
        self._w_min = float(params.w_min_radps)
        self._w_span = float(params.w_max_radps) - self._w_min
        w_max = float(params.w_max_radps)
        super().__init__(name, self._nk * self._w_min**2, self._nk * w_max * w_max, 0.0)

    @property
    def params(self) -> RotorKw2Params:
        return self._params

    def _throttle(self, thrust_n: float) -> float:
        return (math.sqrt(thrust_n / self._nk) - self._w_min) / self._w_span

    def _force(self, throttle: float) -> float:
        w = self._w_min + self._w_span * throttle
        return self._nk * w * w

    def __repr__(self) -> str:
        p = self._params
        return (
            f"RotorKw2Thrust({self._name}: F = {p.n_rotors} x {p.k_n_per_radps2:g} w^2, "
            f"w = {p.w_min_radps:g} + {self._w_span:g} u rad/s)"
        )


class LinearThrust(ThrustModel):
    """``F = F_max u``; ``u = F / F_max`` (PX4 SIH: thrust proportional to the motor command)."""

    __slots__ = ("_params",)

    def __init__(self, params: LinearParams, name: str = "linear"):
        if not isinstance(params, LinearParams):
            raise TypeError(f"LinearThrust needs LinearParams, got {type(params).__name__}")
        self._params = params
        super().__init__(name, 0.0, float(params.max_force_n), 0.0)

    @property
    def params(self) -> LinearParams:
        return self._params

    def _throttle(self, thrust_n: float) -> float:
        return thrust_n / self._f_max

    def _force(self, throttle: float) -> float:
        return self._f_max * throttle

    def __repr__(self) -> str:
        return f"LinearThrust({self._name}: F = {self._f_max:g} u N)"


class SqrtFitThrust(ThrustModel):
    """``u = a F + b sqrt(F) + c`` defines the model (force -> throttle, F >= 0).

    Throttle -> force is its exact inverse, the root of ``a s^2 + b s - (u - c) = 0``
    with ``s = sqrt(F) >= 0``, taken in the cancellation-free form
    ``s = 2 (u - c) / (b + sqrt(b^2 + 4 a (u - c)))``, ``F = s^2``; valid for
    ``u`` in ``[c, 1]`` (force 0 .. ``max_force_n``).

    With the paper's coefficients (``x500v2_paper``): ``max_force_n`` = 54.04 N,
    hover of 1.69 kg at u = 0.4709.  The paper's second fit
    ``F2(u) = 19.2463 u^2 + 41.8467 u - 7.19353`` is NOT this inverse: evaluated at
    ``u(F)``, ``F2 - F`` lies in +0.159..+0.233 N over 15..27 N (the 2026 PX4
    package's thrust limits; +0.206 N, 1.2 %, at the 16.57 N hover) and in
    -3.96..+0.233 N over 0.5..27 N (the ACC code's limits; worst at 0.5 N);
    ``F2(c)`` = -6.12 N.  In throttle terms the two differ by 0.0024..0.0038 over
    15..27 N.  Do not mix them: a controller that commands with one and reads
    back with the other sees a phantom thrust offset.
    """

    __slots__ = ("_params", "_a", "_b", "_c", "_bb", "_a4")

    def __init__(self, params: X500v2PaperParams, name: str = "x500v2_paper"):
        if not isinstance(params, X500v2PaperParams):
            raise TypeError(f"SqrtFitThrust needs X500v2PaperParams, got {type(params).__name__}")
        self._params = params
        self._a = float(params.a_per_n)
        self._b = float(params.b_per_sqrt_n)
        self._c = float(params.c)
        self._bb = self._b * self._b  # b^2 and 4 a: the same floats _sqrt_force forms on every call
        self._a4 = 4.0 * self._a
        s_max = self._sqrt_force(1.0)
        super().__init__(name, 0.0, s_max * s_max, self._c)

    @property
    def params(self) -> X500v2PaperParams:
        return self._params

    def _sqrt_force(self, throttle: float) -> float:
        d = throttle - self._c
        return 2.0 * d / (self._b + math.sqrt(self._bb + self._a4 * d))

    def _throttle(self, thrust_n: float) -> float:
        return self._a * thrust_n + self._b * math.sqrt(thrust_n) + self._c

    def _force(self, throttle: float) -> float:
        s = self._sqrt_force(throttle)
        return s * s

    def _force_function(self):
        """:meth:`force_from_throttle` for finite throttles, its constants bound once (the same arithmetic)."""
        c, b, bb, a4, u_min, f_min, f_max, sqrt = self._c, self._b, self._bb, self._a4, self._u_min, self._f_min, \
            self._f_max, math.sqrt

        def force(u: float) -> float:
            if u <= u_min:
                return f_min
            if u >= 1.0:
                return f_max
            d = u - c
            s = 2.0 * d / (b + sqrt(bb + a4 * d))
            f = s * s
            return f_min if f < f_min else (f_max if f > f_max else f)

        return force

    def __repr__(self) -> str:
        return f"SqrtFitThrust({self._name}: u = {self._a:g} F + {self._b:g} sqrt(F) + {self._c:g})"


# --- selection by name -------------------------------------------------------------------

_PARAMS: dict[str, type] = {
    "gazebo_iris": GazeboIrisParams,
    "gazebo_x500": GazeboX500Params,
    "linear": LinearParams,
    "x500v2_paper": X500v2PaperParams,
    "generic_kw2": RotorKw2Params,
}
_BUILDERS: dict[str, type[ThrustModel]] = {
    "gazebo_iris": RotorKw2Thrust,
    "gazebo_x500": RotorKw2Thrust,
    "linear": LinearThrust,
    "x500v2_paper": SqrtFitThrust,
    "generic_kw2": RotorKw2Thrust,
}
#: Names accepted by :func:`make_thrust_model` and ``ThrustModelConfig.name``.
THRUST_MODEL_NAMES: tuple[str, ...] = tuple(_PARAMS)


@dataclass(frozen=True)
class ThrustModelConfig:
    """YAML ``{name: <one of THRUST_MODEL_NAMES>, params: {<that model's keys>}}``.

    ``params`` is validated against the named model's dataclass (keys, types,
    ranges; omitted keys take the model's defaults, except for ``generic_kw2``,
    whose keys are all required) and stored as that dataclass.
    """

    name: str = dataclasses.field(metadata={"choices": THRUST_MODEL_NAMES, "doc": "thrust model"})
    params: Any = None

    def __post_init__(self) -> None:
        cls = _PARAMS.get(self.name) if isinstance(self.name, str) else None
        if cls is None:
            raise ConfigError("", "name", f"unknown thrust model {self.name!r}; known models: {', '.join(THRUST_MODEL_NAMES)}")
        p = self.params
        if p is None or isinstance(p, Mapping):
            p = from_mapping(cls, p, prefix="params")
        elif type(p) is not cls:
            raise ConfigError(
                "", "params", f"model {self.name!r} takes {cls.__name__} (or a mapping of its keys), got {type(p).__name__}"
            )
        object.__setattr__(self, "params", p)

    def build(self) -> ThrustModel:
        """The thrust model this configuration names."""
        return _BUILDERS[self.name](self.params, self.name)


def make_thrust_model(name: str, params: Mapping[str, Any] | None = None, source: str = "", *, prefix: str = "") -> ThrustModel:
    """Thrust model ``name`` with ``params`` from YAML (None or {} for the defaults).

    Raises ConfigError naming ``source``, the key and what is allowed (an unknown
    name lists ``THRUST_MODEL_NAMES``).
    """
    cfg = from_mapping(ThrustModelConfig, {"name": name, "params": params}, source=source, prefix=prefix)
    return cfg.build()
