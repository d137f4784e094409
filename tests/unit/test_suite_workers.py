"""The suite's own scheduling (tests/conftest.py): `-n auto` is a worker per core plus one per real-time group, the
real-time files fall in exactly two serial groups (the PX4 tests with the service flights), the other work runs at
the idle priority."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("suite_conftest", TESTS / "conftest.py")
suite = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(suite)


@pytest.mark.parametrize("cpus, workers", [(1, 1), (2, 4), (3, 5), (8, 10)])
def test_workers_per_core_count(cpus, workers):
    assert suite.auto_workers(cpus) == workers


def test_usable_cpus_is_at_least_one():
    assert suite.usable_cpus() >= 1


def test_every_real_time_file_is_in_one_of_two_serial_groups():
    groups = {}
    for path in sorted(TESTS.glob("*/test_*.py")):
        rel = path.relative_to(TESTS).as_posix()
        groups.setdefault(suite.group_of(rel), []).append(rel)
    # no other group: every other test is a scope of its own, so the two real-time groups are the largest scopes,
    # which xdist hands out first, before any worker lowers itself (tests/conftest.py)
    assert set(groups) == {None, "realtime", "service"}
    assert all(rel.startswith("unit/") or rel.startswith("conformance/") for rel in groups[None]), groups[None]
    assert {rel for rel in groups["service"] if rel.startswith("px4/")} == \
        {p.relative_to(TESTS).as_posix() for p in (TESTS / "px4").glob("test_*.py")}
    assert "e2e/test_serve.py" in groups["service"] and "e2e/test_fly.py" in groups["realtime"]
    assert "unit/test_mock_sched.py" in groups["realtime"]  # its child must be able to take SCHED_BATCH
    # every fleet (several daemons at once) in one group: never two fleets together
    assert {"e2e/test_fleet_fly.py", "e2e/test_fleet_services.py", "px4/test_px4_fleet.py"} <= set(groups["service"])
    assert set(groups["realtime"]) >= {f"e2e/{p.name}" for p in (TESTS / "e2e").glob("test_*.py")} - \
        set(groups["service"])


def test_only_the_tests_outside_the_real_time_groups_lower_the_workers_priority():
    assert not suite.lowers_priority("realtime") and not suite.lowers_priority("service")
    assert suite.lowers_priority(None) and suite.lowers_priority("identify")


def test_lower_priority_in_a_child_is_the_idle_class_or_nice_19():
    """Run in a child process (the policy is inherited and never raised back)."""
    import subprocess
    import sys

    code = ("import importlib.util, os; s = importlib.util.spec_from_file_location('c', %r); "
            "m = importlib.util.module_from_spec(s); s.loader.exec_module(m); how = m.lower_priority(); "
            "print(how, os.sched_getscheduler(0) == os.SCHED_IDLE, os.nice(0))" % str(TESTS / "conftest.py"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout.split()
    assert out[0] in ("SCHED_IDLE", "nice", "unchanged"), out
    if out[0] == "SCHED_IDLE":
        assert out[1] == "True"
    elif out[0] == "nice":
        assert int(out[-1]) >= suite.FALLBACK_NICE


def test_host_steal_is_read_from_proc_stat_s_eighth_column_and_summed_between_two_times(tmp_path):
    """proc(5): cpu user nice system idle iowait irq softirq steal, in clock ticks; a fake file written between
    samples: 10 ticks, then 40 more in one period, then 5: total 55 ticks, most 40 in one period."""
    stat = tmp_path / "stat"
    h = suite.HostSteal(period_s=0.25, path=str(stat))
    for t, steal in ((1.0, 100), (1.25, 110), (1.5, 150), (1.75, 155)):
        stat.write_text(f"cpu  5 0 3 90 0 0 1 {steal} 0 0\ncpu0 1 0 1 1 0 0 0 0 0 0\n")
        h.samples.append((t, h.read()))
    total, most = h.between(1.0, 1.75)
    assert total == pytest.approx(55 * h.tick_s) and most == pytest.approx(40 * h.tick_s)
    assert h.between(10.0, 11.0) is None  # no samples then
    stat.write_text("intr 1 2 3\n")
    assert h.read() is None  # not the cpu line: no steal


def test_only_failures_count_as_a_host_stall_not_skips_or_exits():
    assert suite._is_failure(AssertionError("x")) and suite._is_failure(ValueError("x"))
    assert suite._is_failure(pytest.fail.Exception("x"))
    assert not suite._is_failure(pytest.skip.Exception("x")) and not suite._is_failure(pytest.exit.Exception("x"))
    assert not suite._is_failure(KeyboardInterrupt())
