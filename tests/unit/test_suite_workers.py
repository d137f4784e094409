"""The suite's own scheduling (tests/conftest.py): `-n auto` is one worker per core, and
the real-time files fall in exactly two serial groups, the PX4 tests with the service flights."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("suite_conftest", TESTS / "conftest.py")
suite = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(suite)


@pytest.mark.parametrize("cpus, workers", [(1, 1), (2, 2), (3, 3), (8, 8)])
def test_workers_per_core_count(cpus, workers):
    assert suite.auto_workers(cpus) == workers


def test_usable_cpus_is_at_least_one():
    assert suite.usable_cpus() >= 1


def test_every_real_time_file_is_in_one_of_two_serial_groups():
    groups = {}
    for path in sorted(TESTS.glob("*/test_*.py")):
        rel = path.relative_to(TESTS).as_posix()
        groups.setdefault(suite.group_of(rel), []).append(rel)
    assert set(groups) == {None, "realtime", "service"}
    assert all(rel.startswith("unit/") or rel.startswith("conformance/") for rel in groups[None]), groups[None]
    assert {rel for rel in groups["service"] if rel.startswith("px4/")} == \
        {p.relative_to(TESTS).as_posix() for p in (TESTS / "px4").glob("test_*.py")}
    assert "e2e/test_serve.py" in groups["service"] and "e2e/test_fly.py" in groups["realtime"]
    # every fleet (several daemons at once) in one group: never two fleets together
    assert {"e2e/test_fleet_fly.py", "e2e/test_fleet_services.py", "px4/test_px4_fleet.py"} <= set(groups["service"])
    assert set(groups["realtime"]) >= {f"e2e/{p.name}" for p in (TESTS / "e2e").glob("test_*.py")} - \
        set(groups["service"])


def test_only_the_tests_outside_the_real_time_groups_lower_the_workers_priority():
    assert suite.nice_for("realtime") == 0 and suite.nice_for("service") == 0
    assert suite.nice_for(None) == suite.UNIT_NICE > 0 and suite.nice_for("identify") == suite.UNIT_NICE
