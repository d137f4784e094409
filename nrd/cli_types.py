"""What the ``nrd`` commands' parsers share, below every command (issue #28): :class:`UserError` (one line, exit 2,
no traceback), the number types ``positive_int`` / ``nonnegative_int`` / ``positive_float``, ``--pose`` over a
config (:func:`with_pose`) and the progress printer (:func:`progress`).

``nrd.cli`` and each package's own ``cli`` (``nrd.service.cli``, ``nrd.bench.aggressive``, ...) import it; it imports
no command.  The range-checked types (``--seed``, ``--duration``, ``--workers``, ...) are in
:mod:`nrd.bench.cli_args`.
"""

from __future__ import annotations

import argparse
import sys

from nrd.core.config import ConfigError

__all__ = ["UserError", "positive_int", "nonnegative_int", "positive_float", "with_pose", "progress"]


class UserError(Exception):
    """An error caused by the user's input, reported without a traceback."""


def _whole_number(text: str, minimum: int) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < minimum:
        raise argparse.ArgumentTypeError(f"{v} must be a positive whole number" if minimum == 1 else
                                         f"{v} must be {minimum} or more")
    return v


def positive_int(text: str) -> int:
    """An argparse type: a whole number 1 or more."""
    return _whole_number(text, 1)


def nonnegative_int(text: str) -> int:
    """An argparse type: a whole number 0 or more."""
    return _whole_number(text, 0)


def positive_float(text: str) -> float:
    """An argparse type: a finite number above 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0.0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{v} must be a positive finite number")
    return v


def with_pose(cfg, spec: str):
    """``--pose SOURCE[:ADDRESS]`` over the config's ``pose`` section (validated as the YAML would be)."""
    import dataclasses

    from nrd.pose import pose_source_names

    name, _, address = str(spec).partition(":")
    if name not in pose_source_names():
        raise UserError(f"--pose {spec!r}: the source must be one of {', '.join(pose_source_names())}, optionally "
                        "with :HOST[:PORT] (e.g. --pose natnet:192.168.1.10)")
    if address and name == "px4":
        raise UserError(f"--pose {spec!r}: px4's pose comes over --connect; an address is for natnet, qtm or vicon")
    try:
        return dataclasses.replace(cfg, pose=dataclasses.replace(cfg.pose, source=name, address=address or None))
    except ConfigError as exc:
        raise UserError(f"--pose {spec!r}: {exc}") from None


def progress(line: str) -> None:
    """Print one progress line on stderr, flushed (stdout stays the command's result)."""
    print(line, file=sys.stderr, flush=True)
