"""argparse types shared by the ``nrd bench`` commands (one error line each, exit 2 through argparse)."""

from __future__ import annotations

import argparse
import os

__all__ = ["worker_count", "default_workers", "add_matrix_arguments"]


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
    p.add_argument("--seed", type=int, default=1, help="random seed, the same for every flight (default 1)")
    p.add_argument("--cells", default=None, help="comma-separated cell keys (default: all, or the quick set)")
    p.add_argument("--config", default=None, help="YAML config (default configs/sim.yaml)")
    p.add_argument("--workers", type=worker_count, default=None,
                   help="flights in parallel processes (default: one per core)")
    p.add_argument("--log-root", default=None, help="keep the flight logs here (default: a temporary directory)")
    p.add_argument("--write-docs", nargs="?", const=doc, default=None, metavar="PATH",
                   help=f"also write PATH (default {doc}) and PATH's _results.json (full run only)")
