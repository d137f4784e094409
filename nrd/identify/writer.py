"""The identified vehicle's config: the base YAML with ``vehicle``, ``controller`` and ``nr_plus`` filled in, every
identified number commented with where it came from and when.  Pure (text in, text out).

Thrust: with the mass given, the base thrust curve is scaled by s (s F(u) is the vehicle's thrust), in the
model's own parameters (:func:`scaled_thrust_model`): ``linear`` F_max * s; ``generic_kw2`` and its presets
k * s; ``x500v2_paper`` (u = a F + b sqrt(F) + c) a / s and b / sqrt(s).  With the thrust curve given, the mass is
the effective one, F(u_h) / g.  A number the flight did not identify (``Result.fallbacks``: not excited, a poor
fit, an interval at the search grid's edge) keeps the base config's value, and its comment says why.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any, Mapping

import yaml

__all__ = ["scaled_thrust_model", "identified_sections", "render_config"]

_KW2 = ("generic_kw2", "gazebo_iris", "gazebo_x500")


def scaled_thrust_model(tm_cfg, scale: float) -> dict:
    """``{name, params}`` of the thrust model ``tm_cfg`` (a ThrustModelConfig) with its force scaled by ``scale``."""
    params = dataclasses.asdict(tm_cfg.params) if tm_cfg.params is not None else {}
    name = tm_cfg.name
    if name == "linear":
        params["max_force_n"] = params["max_force_n"] * scale
    elif name in _KW2:
        params["k_n_per_radps2"] = params["k_n_per_radps2"] * scale
    elif name == "x500v2_paper":
        params["a_per_n"] = params["a_per_n"] / scale
        params["b_per_sqrt_n"] = params["b_per_sqrt_n"] / scale ** 0.5
    else:  # pragma: no cover - every shipped model is handled; a new one must say how it scales
        raise ValueError(f"thrust model {name!r}: no rule to scale its force; add one in nrd.identify.writer")
    return {"name": name, "params": {k: float(f"{v:.6g}") for k, v in params.items()}}


def identified_sections(base: Mapping[str, Any], result, cfg, *, mass_kg: float, thrust_known: bool) -> tuple:
    """(the new YAML mapping, {dotted key: comment}) from the base mapping and an :class:`~nrd.identify.analyze.Result`."""
    data = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in base.items()}
    for sec in ("vehicle", "controller", "nr_plus"):
        data.setdefault(sec, {})
    notes = {}
    r = result
    ci = lambda e, unit="", k=1.0, fmt=".4g": f"{e.value * k:{fmt}}{unit} [{e.lo * k:{fmt}}, {e.hi * k:{fmt}}]"  # noqa
    kept = lambda key: f"base (not identified: {r.fallbacks[key]})" if key in r.fallbacks else "base"  # noqa: E731
    if (r.mass_kg if thrust_known else r.thrust_scale) is None:  # no hover recorded: the base curve and mass stay
        data["vehicle"]["mass_kg"] = data["controller"]["mass_kg"] = round(mass_kg, 4)
        notes["vehicle.mass_kg"] = "given (not identified)"
        notes["vehicle.thrust_model"] = kept("hover")
    elif thrust_known:
        m = r.mass_kg.value
        data["vehicle"]["mass_kg"] = data["controller"]["mass_kg"] = round(m, 4)
        notes["vehicle.mass_kg"] = notes["controller.mass_kg"] = (
            f"effective mass F(u_h)/g, 95 % {ci(r.mass_kg, ' kg')}, hover throttle {ci(r.hover_throttle)}")
    else:
        s = r.thrust_scale.value
        data["vehicle"]["mass_kg"] = data["controller"]["mass_kg"] = round(mass_kg, 4)
        notes["vehicle.mass_kg"] = "given (not identified)"
        tm = scaled_thrust_model(cfg.vehicle.thrust_model, s)
        data["vehicle"]["thrust_model"] = tm
        notes["vehicle.thrust_model"] = (f"the base curve scaled by s = {ci(r.thrust_scale)} (s F(u_h) = m g at the "
                                         f"hover throttle {ci(r.hover_throttle)})")
        model = _build_thrust(tm)
        ctl = data["controller"]
        hi = float(ctl.get("thrust_max_n", cfg.controller.thrust_max_n))
        if hi > model.max_force_n:
            ctl["thrust_max_n"] = round(0.98 * model.max_force_n, 3)
            notes["controller.thrust_max_n"] = "lowered under the scaled curve's maximum force"
        lo = float(ctl.get("thrust_min_n", cfg.controller.thrust_min_n))
        if lo < model.min_force_n:
            ctl["thrust_min_n"] = round(model.min_force_n * 1.02 + 1e-3, 3)
            notes["controller.thrust_min_n"] = "raised over the scaled curve's minimum force"
    order = ("thrust", "p", "q", "r")
    base_dead = list(cfg.nr_plus.actuator_dead_s)
    base_tau = list(cfg.nr_plus.actuator_tau_s)
    dead = [round(r.dead_s[c].value, 4) if c in r.dead_s else base_dead[i] for i, c in enumerate(order)]
    tau = [round(r.tau_s[c].value, 4) if c in r.tau_s else base_tau[i] for i, c in enumerate(order)]
    data["nr_plus"]["actuator_dead_s"] = dead
    data["nr_plus"]["actuator_tau_s"] = tau
    notes["nr_plus.actuator_dead_s"] = "[thrust, p, q, r] " + "; ".join(
        f"{c} {ci(r.dead_s[c], ' ms', 1e3, '.1f')}" if c in r.dead_s else f"{c} {kept(c)}" for c in order) + (
        f"; link round trip {r.link_rtt_s * 1e3:.1f} ms taken out")
    notes["nr_plus.actuator_tau_s"] = "[thrust, p, q, r] " + "; ".join(
        f"{c} {ci(r.tau_s[c], ' ms', 1e3, '.1f')} (first order; BIC prefers {r.models.get(c)})" if c in r.tau_s
        else f"{c} {kept(c)}"
        for c in order)
    m_drag = data["controller"]["mass_kg"]
    drag = list(cfg.nr_plus.drag_n_per_mps)
    for i, axis in enumerate(("x", "y")):
        if axis in r.drag_per_s:
            drag[i] = round(r.drag_per_s[axis].value * m_drag, 4)
    data["nr_plus"]["drag_n_per_mps"] = drag
    notes["nr_plus.drag_n_per_mps"] = "[x, y, z] N/(m/s) = d m; " + "; ".join(
        f"{a} d = {ci(r.drag_per_s[a], ' 1/s')}" if a in r.drag_per_s else f"{a} {kept('drag_' + a)}"
        for a in ("x", "y")) + "; z base (not excited)"
    return data, notes


def _build_thrust(tm: dict):
    from nrd.core.thrust_models import ThrustModelConfig
    from nrd.core.config import from_mapping

    return from_mapping(ThrustModelConfig, tm).build()


def render_config(data: Mapping[str, Any], notes: Mapping[str, str], header: str) -> str:
    """YAML text: ``header`` as comments, then each section; a note as a comment above its key."""
    out = ["# " + ln if ln else "#" for ln in header.splitlines()]
    for section, body in data.items():
        out.append("")
        text = yaml.safe_dump({section: body}, sort_keys=False, default_flow_style=None, width=120).rstrip()
        for line in text.splitlines():
            m = re.match(r"^  ([A-Za-z_][A-Za-z0-9_]*):", line)
            key = f"{section}.{m.group(1)}" if m else None
            if key in notes:
                out.append(f"  # identified: {notes[key]}")
            out.append(line)
    return "\n".join(out) + "\n"
