"""The suite's own `-n auto` worker count (tests/conftest.py): one worker per serial group on a machine with fewer
cores than groups, never more than one worker above the cores, the cores elsewhere."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("suite_conftest", Path(__file__).resolve().parents[1] / "conftest.py")
suite = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(suite)


@pytest.mark.parametrize("cpus, workers", [(1, 2), (2, 3), (3, 3), (4, 4), (8, 8)])
def test_workers_per_core_count(cpus, workers):
    assert suite.auto_workers(cpus) == workers


def test_every_group_marked_is_counted():
    src = (Path(__file__).resolve().parents[1] / "conftest.py").read_text()
    for group in suite.GROUPS:
        assert f'xdist_group("{group}")' in src
    assert src.count("xdist_group(") == len(suite.GROUPS)


def test_usable_cpus_is_at_least_one():
    assert suite.usable_cpus() >= 1
