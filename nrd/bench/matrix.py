"""The matrix runner every matrix bench flies its cells with (issue #28).

A matrix bench is a list of cells (picklable: a dict, a tuple, a dataclass) and one module-level function that flies
one cell and returns its result.  :func:`run_cells` flies them here, in order (``workers`` <= 1), or in a process
pool, and returns the results in the cells' order whatever order they finished in; ``on_done`` is called in this
process as each cell finishes (a bench's progress line), with how many are done so far, the cell's index and its
result.  A cell that raises raises out of :func:`run_cells` (the pool's other cells run to their end first, as a
``with ProcessPoolExecutor`` block does), as each bench's own loop did.

Lockstep flights are independent and deterministic, so the results are the same for any ``workers``.
"""
from __future__ import annotations

import os
from typing import Any, Callable, Optional, Sequence

__all__ = ["run_cells", "replace_docs_block"]


def run_cells(cells: Sequence[Any], fly_one: Callable[[Any], Any], *, workers: Optional[int],
              on_done: Optional[Callable[[int, int, Any], None]] = None, fresh_process: bool = False,
              in_order: bool = False, always_pool: bool = False, threads: bool = False) -> list:
    """``[fly_one(cell) for cell in cells]``, flown in ``workers`` processes (None: one per CPU; 0 is <= 1).

    ``workers`` <= 1 flies them here, one after another, unless ``always_pool`` (one child process, as a bench whose
    flights never ran in the caller's process did).  ``on_done(done, index, result)``: as each cell finishes
    (``done`` counts from 1); ``in_order``: in the cells' order (as ``pool.map`` yields) rather than as they
    complete.  ``fresh_process``: a new process per cell (its modules imported anew: a tree edited while a long
    matrix runs).  ``threads``: a thread pool instead (flights that wait on something outside, real PX4: each its
    own simulator, nothing to share across processes)."""
    cells = list(cells)
    n_workers = int(os.cpu_count() or 1) if workers is None else int(workers)
    results: list[Any] = [None] * len(cells)
    count = 0

    def done(i: int, res: Any) -> None:
        nonlocal count
        results[i] = res
        count += 1
        if on_done is not None:
            on_done(count, i, res)

    if not cells:
        return results
    if n_workers <= 1 and not always_pool:
        for i, cell in enumerate(cells):
            done(i, fly_one(cell))
        return results
    import concurrent.futures as cf

    size = max(1, min(n_workers, len(cells)))
    if threads:
        pool_cm: cf.Executor = cf.ThreadPoolExecutor(max_workers=size)
    else:
        pool_cm = cf.ProcessPoolExecutor(max_workers=size, max_tasks_per_child=1 if fresh_process else None)
    with pool_cm as pool:
        if in_order:
            for i, res in enumerate(pool.map(fly_one, cells)):
                done(i, res)
        else:
            futs = {pool.submit(fly_one, cell): i for i, cell in enumerate(cells)}
            for fut in cf.as_completed(futs):
                done(futs[fut], fut.result())
    return results


def replace_docs_block(text: str, begin: str, end: str, block: str) -> Optional[str]:
    """``text`` with its generated block (from the ``begin`` marker to the ``end`` marker, both included) replaced by
    ``begin``, ``block``, ``end`` on their own lines, the rest as it was; None when ``text`` has not both markers
    (each bench appends a new block its own way)."""
    if begin in text and end in text:
        return text[:text.index(begin)] + f"{begin}\n{block}\n{end}" + text[text.index(end) + len(end):]
    return None
