"""Every ``--controller`` name, in one table: name -> (module, factory, one-line help).

Adding a controller is one line in :data:`REGISTRY` plus its module: a factory
``make(app_cfg) -> Controller`` (:class:`nrd.controllers.base.Controller`;
``app_cfg`` is :class:`nrd.app.config.AppConfig`).  Config validation
(``loop.controller``), the CLI's ``--controller`` choices and help, the bench
plots' colours and the benches' controller lists all read this table.

Modules are imported only by :func:`make_controller` (importlib), so reading
names and help (``nrd --help``, loading a config) imports no numerics.
"""

from __future__ import annotations

import importlib
from typing import NamedTuple

__all__ = ["ControllerEntry", "REGISTRY", "CONTROLLER_NAMES", "controller_names", "controller_help",
           "make_controller"]


class ControllerEntry(NamedTuple):
    module: str  #: dotted module path
    factory: str  #: its function ``make(app_cfg) -> Controller``
    help: str  #: one line for ``--help``


#: name -> entry, in the order shown to users
REGISTRY: dict[str, ControllerEntry] = {
    "nr": ControllerEntry("nrd.controllers.nr", "make", "the paper's NR flow exactly (the `controller` section)"),
    "nr-plus": ControllerEntry("nrd.controllers.nr_plus", "make",
                               "NR flow with the variants beyond the paper (the `nr_plus` section on `controller`)"),
    "nr-variants": ControllerEntry("nrd.controllers.nr_plus", "make_variants",
                                   "NR flow with exactly the variants switched on in the `controller` section"),
    "px4": ControllerEntry("nrd.controllers.px4", "make_px4", "PX4 position setpoints (the paper's baseline)"),
    "px4-ff": ControllerEntry("nrd.controllers.px4", "make_px4_ff",
                              "PX4 position setpoints + velocity and acceleration feed-forward"),
}

#: the registered names, registry order (as at import; :func:`controller_names` reads the table now)
CONTROLLER_NAMES: tuple[str, ...] = tuple(REGISTRY)


def controller_names() -> tuple[str, ...]:
    """The names registered now (:data:`REGISTRY` may be extended at run time, e.g. by tests)."""
    return tuple(REGISTRY)


def _entry(name: str) -> ControllerEntry:
    entry = REGISTRY.get(name)
    if entry is None:
        from nrd.core.config import ConfigError

        raise ConfigError("", "controller", f"{name!r} is not a registered controller; choose one of "
                          f"{', '.join(REGISTRY)}")
    return entry


def controller_help(name: str) -> str:
    """The one-line help of ``name`` (ConfigError naming the choices if unknown)."""
    return _entry(name).help


def make_controller(name: str, app_cfg):
    """The controller registered as ``name``, built from ``app_cfg`` (:class:`nrd.app.config.AppConfig`).

    Raises :class:`nrd.core.config.ConfigError` (a ValueError) for an unknown name, naming the
    choices, or for a configuration the controller refuses (``nr`` with a variant switched on).
    """
    entry = _entry(name)
    factory = getattr(importlib.import_module(entry.module), entry.factory)
    controller = factory(app_cfg)
    from nrd.controllers.base import Controller

    if not isinstance(controller, Controller):
        raise TypeError(f"{entry.module}.{entry.factory} returned {type(controller).__name__}, which does not "
                        "implement nrd.controllers.base.Controller")
    return controller
