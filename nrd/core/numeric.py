"""Small numeric predicates shared by pure modules."""

from __future__ import annotations

import math

__all__ = ["all_finite"]


def all_finite(*values) -> bool:
    """True when every value converts to a finite float (no NaN, no inf; a non-number is not finite)."""
    try:
        for v in values:
            if not math.isfinite(float(v)):
                return False
    except (TypeError, ValueError, OverflowError):
        return False
    return True
