"""Argument checks shared by the trajectory modules: clear ValueErrors, no tracebacks-as-messages."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["finite", "positive", "non_negative", "vector3", "time_s"]


def finite(value, what: str) -> float:
    """``value`` as a float; ValueError if it is not a finite number."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    return x


def positive(value, what: str, unit: str = "") -> float:
    """A finite number > 0."""
    x = finite(value, what)
    if x <= 0.0:
        u = f" {unit}" if unit else ""
        raise ValueError(f"{what} must be > 0{u}, got {x!r}{u}")
    return x


def non_negative(value, what: str, unit: str = "") -> float:
    """A finite number >= 0."""
    x = finite(value, what)
    if x < 0.0:
        u = f" {unit}" if unit else ""
        raise ValueError(f"{what} must be >= 0{u} (0 disables it), got {x!r}{u}")
    return x


def vector3(value, what: str) -> np.ndarray:
    """A finite length-3 float vector (a fresh array)."""
    try:
        v = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be 3 numbers (x, y, z), got {value!r}") from None
    if v.shape != (3,):
        raise ValueError(f"{what} must be 3 numbers (x, y, z), got shape {v.shape}: {value!r}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{what} must be finite, got {v.tolist()}")
    return v


def time_s(t_s) -> float:
    """Sample time: a finite float >= 0 (trajectories start at t = 0)."""
    try:
        t = float(t_s)
    except (TypeError, ValueError):
        t = math.nan
    if not t >= 0.0 or t == math.inf:
        raise ValueError(f"sample time t_s must be a finite number >= 0 s (time since tracking started), got {t_s!r}")
    return t
