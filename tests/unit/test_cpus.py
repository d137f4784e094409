"""The embedded mock's CPU split (nrd.app.cpus): the pure plan and the affinity restored afterwards."""

from __future__ import annotations

import os

import pytest
from hypothesis import given
from hypothesis import strategies as st

from nrd.app.cpus import CpuSplit, plan_cpus


@given(st.sets(st.integers(0, 255), min_size=2, max_size=64))
def test_the_mock_gets_the_highest_cpu_and_nrd_all_the_others(cpus):
    nrd_cpus, mock_cpus = plan_cpus(cpus)
    assert mock_cpus == {max(cpus)} and nrd_cpus | mock_cpus == cpus and not nrd_cpus & mock_cpus


@pytest.mark.parametrize("cpus", [set(), {3}])
def test_nothing_to_split_on_one_cpu(cpus):
    assert plan_cpus(cpus) is None


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2, reason="needs 2+ CPUs")
def test_apply_pins_this_thread_and_restore_gives_the_cpus_back():
    before = os.sched_getaffinity(0)
    split = CpuSplit()
    split.apply()
    try:
        assert os.sched_getaffinity(0) == set(split.plan[0]) and max(before) not in os.sched_getaffinity(0)
    finally:
        split.restore()
    assert os.sched_getaffinity(0) == before


def test_disabled_changes_nothing():
    split = CpuSplit(enabled=False)
    assert split.plan is None and split.mock_cpus is None and split.child_preexec() is None
    split.apply()
    split.restore()
