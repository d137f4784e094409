"""nrd.bench.matrix.run_cells: results in the cells' order, serial == pooled, a failing cell raises as before."""
from __future__ import annotations

import os
import time

import pytest

from nrd.bench.matrix import replace_docs_block, run_cells


def _square_slow_first(x: int) -> int:
    time.sleep(0.3 if x == 0 else 0.0)  # the first cell finishes last in a pool
    return x * x


def _pid(_x: int) -> int:
    return os.getpid()


def _boom(x: int) -> int:
    if x == 2:
        raise ValueError(f"cell {x} failed")
    return x


def test_serial_in_order_and_here():
    seen = []
    out = run_cells([3, 1, 2], _square_slow_first, workers=1, on_done=lambda d, i, r: seen.append((d, i, r)))
    assert out == [9, 1, 4]
    assert seen == [(1, 0, 9), (2, 1, 1), (3, 2, 4)]
    assert run_cells([0, 1], _pid, workers=1) == [os.getpid()] * 2


def test_pool_keeps_cell_order_and_equals_serial():
    cells = list(range(6))
    seen = []
    pooled = run_cells(cells, _square_slow_first, workers=2, on_done=lambda d, i, r: seen.append((d, i, r)))
    assert pooled == [c * c for c in cells] == run_cells(cells, _square_slow_first, workers=1)
    assert [d for d, _, _ in seen] == list(range(1, 7))  # done counts up whatever the completion order
    assert sorted(i for _, i, _ in seen) == cells
    assert all(r == cells[i] ** 2 for _, i, r in seen)
    assert seen[0][1] != 0  # cell 0 (slow) finishes after another: completion order, not cell order


def test_in_order_calls_back_in_cell_order():
    seen = []
    out = run_cells(list(range(4)), _square_slow_first, workers=2, in_order=True,
                    on_done=lambda d, i, r: seen.append((d, i)))
    assert out == [0, 1, 4, 9]
    assert seen == [(1, 0), (2, 1), (3, 2), (4, 3)]


def test_always_pool_and_fresh_process_run_in_children():
    pids = run_cells([0, 1, 2], _pid, workers=1, always_pool=True)
    assert os.getpid() not in pids and len(set(pids)) == 1
    fresh = run_cells([0, 1, 2], _pid, workers=1, always_pool=True, fresh_process=True)
    assert os.getpid() not in fresh and len(set(fresh)) == 3  # a new process per cell


def test_threads_keep_order_in_this_process():
    import threading

    out = run_cells([0, 1, 2], lambda x: (x * x, os.getpid(), threading.current_thread() is threading.main_thread()),
                    workers=1, always_pool=True, threads=True)
    assert out == [(0, os.getpid(), False), (1, os.getpid(), False), (4, os.getpid(), False)]
    assert run_cells([0, 1, 2, 3], _square_slow_first, workers=2, threads=True) == [0, 1, 4, 9]


def test_empty_and_workers_none():
    assert run_cells([], _pid, workers=4) == []
    assert run_cells([1, 2], _square_slow_first, workers=None) == [1, 4]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_cell_raises_its_error(workers):
    with pytest.raises(ValueError, match="cell 2 failed"):
        run_cells([0, 1, 2, 3], _boom, workers=workers)


def test_replace_docs_block_keeps_the_rest_and_says_when_absent():
    doc = "# Title\n\nhand text\n<!-- b -->\nold\nrows\n<!-- e -->\nnotes after\n"
    assert replace_docs_block(doc, "<!-- b -->", "<!-- e -->", "new") == \
        "# Title\n\nhand text\n<!-- b -->\nnew\n<!-- e -->\nnotes after\n"
    assert replace_docs_block("# Title\n", "<!-- b -->", "<!-- e -->", "new") is None
    assert replace_docs_block("<!-- b --> only the start", "<!-- b -->", "<!-- e -->", "new") is None
