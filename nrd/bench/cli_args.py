"""argparse types shared by the ``nrd bench`` commands (one error line each, exit 2 through argparse)."""

from __future__ import annotations

import argparse

__all__ = ["worker_count"]


def worker_count(text: str) -> int:
    """``--workers N``: a whole number 1..64 of flight processes."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= 64:
        raise argparse.ArgumentTypeError(f"{text!r} is not a worker count; give a whole number 1..64")
    return n
