"""What the ``nrd`` commands' parsers share, below every command (issue #28): :class:`UserError` (one line, exit 2,
no traceback), the number types ``positive_int`` / ``nonnegative_int`` / ``positive_float``, the range-checked types
(``--seed``, ``--duration``, ``--period``, ``--workers``, ``--log-root``, seconds in a range; one error line each
naming the flag, the value and what is allowed, exit 2 through argparse; issue #25 row 15), the matrix benches' common
flags (:func:`add_matrix_arguments`), ``--pose`` and ``--schedule`` over a config (:func:`with_pose`,
:func:`with_schedule`), ``--out DIR`` (:func:`out_dir`) and the progress printer (:func:`progress`).

``nrd.cli`` and each package's own ``cli`` (``nrd.app.cli``, ``nrd.bench.cli``, ``nrd.service.cli``, ...) import it;
it imports no command.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from nrd.core.config import ConfigError

__all__ = ["UserError", "positive_int", "nonnegative_int", "positive_float", "with_pose", "with_schedule", "out_dir",
           "progress", "worker_count", "default_workers", "add_matrix_arguments", "duration_s", "period_s", "seed",
           "seconds", "log_root", "directory", "SEED_MAX"]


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


def with_schedule(cfg, schedule):
    """``cfg`` with ``loop.schedule`` replaced when the flag is given."""
    if schedule is None:
        return cfg
    import dataclasses

    return dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, schedule=schedule))


def out_dir(path: str):
    """``--out DIR`` as a Path; an existing file is one error line."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} exists and is not a directory; pass a directory")
    return out


def progress(line: str) -> None:
    """Print one progress line on stderr, flushed (stdout stays the command's result)."""
    print(line, file=sys.stderr, flush=True)


SEED_MAX = 2**32 - 1  #: numpy's SeedSequence and sitl_mock's scenario seeds take 0..2^32-1 (sim.seed's range too)


def _number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    return v


def seconds(lo: float, hi: float, what: str = ""):
    """An argparse type: seconds in ``lo..hi``; the error gives the value and the range (``what`` says whose)."""
    def parse(text: str) -> float:
        v = _number(text)
        if not (math.isfinite(v) and lo <= v <= hi):
            raise argparse.ArgumentTypeError(f"{v:g} s is out of range; allowed: {lo:g}..{hi:g} s{what}")
        return v
    return parse


def duration_s(text: str) -> float:
    """``--duration S``: the tracking time overrides ``mission.default_duration_s``, so it takes that key's range
    (read from the field: one source); a larger one used to fail deep in the sampler naming its ``dt_s``."""
    import dataclasses

    from nrd.app.config import MissionConfig

    lo, hi = next(f for f in dataclasses.fields(MissionConfig) if f.name == "default_duration_s").metadata["range"][:2]
    return seconds(lo, hi, ", the range of mission.default_duration_s")(text)


def period_s(text: str) -> float:
    """``--period S``: a trajectory's period, 0.1..3600 s.  Its ramp-in lasts one period, so a period longer than the
    longest mission (``--duration``'s 3600 s) is never flown; 1e12 used to fly a near-standing reference, 1e300 to
    fail in the sampler naming its ``dt_s``.  Too fast a period is preflight's to refuse, naming the limit."""
    return seconds(0.1, 3600.0, ", one period of the trajectory (its ramp-in is one period too)")(text)


def seed(text: str) -> int:
    """``--seed N``: a whole number 0..2^32-1 (a negative one used to fail in numpy: "expected non-negative integer",
    naming no flag)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number; give a seed 0..{SEED_MAX}") from None
    if not 0 <= n <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"{n} is out of range; allowed: a whole number 0..{SEED_MAX}")
    return n


def directory(text: str) -> str:
    """``--log-root DIR``, ``--root DIR``: a directory (created when missing); an existing file is refused before
    anything starts (it used to be "File exists" from mkdir, or "[Errno 20] Not a directory: 'FILE/service'")."""
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a directory; pass a directory (nrd creates it "
                                         "when it is missing)")
    for parent in p.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise argparse.ArgumentTypeError(f"{text}: {parent} is a file, not a directory; pass a directory")
            break
    return text


log_root = directory


def worker_count(text: str) -> int:
    """``--workers N``: a whole number 1..64 of flight processes."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= 64:
        raise argparse.ArgumentTypeError(f"{text!r} is not a worker count; give a whole number 1..64")
    return n


def default_workers(workers) -> int:
    """``--workers`` as given, or one flight process per core (at most 64)."""
    return int(workers) if workers else max(1, min(64, os.cpu_count() or 1))


def add_matrix_arguments(p: argparse.ArgumentParser, name: str, *, quick_cells: int, quick_s: float) -> None:
    """The flags every lockstep matrix bench takes (``nrd bench robustness`` / ``faults``): ``--out``, ``--quick``,
    ``--json``, ``--seed``, ``--cells``, ``--config``, ``--workers``, ``--log-root``, ``--write-docs [PATH]``."""
    doc = f"docs/{name}.md"
    p.add_argument("--out", default=f"bench_out/{name}", help=f"output directory (default bench_out/{name})")
    p.add_argument("--quick", action="store_true", help=f"{quick_cells} cells, {quick_s:g} s tracking (CI)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--seed", type=seed, default=1, help="random seed, the same for every flight (default 1)")
    p.add_argument("--cells", default=None, help="comma-separated cell keys (default: all, or the quick set)")
    p.add_argument("--config", default=None, help="YAML config (default configs/sim.yaml)")
    p.add_argument("--workers", type=worker_count, default=None,
                   help="flights in parallel processes (default: one per core)")
    p.add_argument("--log-root", type=log_root, default=None,
                   help="keep the flight logs here (default: a temporary directory)")
    p.add_argument("--write-docs", nargs="?", const=doc, default=None, metavar="PATH",
                   help=f"also write PATH (default {doc}) and PATH's _results.json (full run only)")
