"""Suite-wide: with pytest-xdist (the `test` extra; pyproject's addopts run `-n auto --dist loadgroup`), the tests that
fly in real time run in two serial groups, each one test at a time on one worker, beside the lockstep and unit
tests on the others: the real-time flights share the machine with a busy neighbour, as they must pass on a busy
machine anyway (issue #14), but never more than two at once (their ports, their embedded mocks, their wall clock).

* ``realtime``: one vehicle's flights and timings on sitl_mock (REALTIME: nrd fly, identify, doctor, mocap, signing,
  kill and attack paths);
* ``service``: nrd serve and every fleet, functional bounds, no timing figures (SERVICE), and the tests on real PX4
  firmware (tests/px4/, PX4 SITL from NRD_PX4_SITL: one PX4 at a time).

`-n auto` is one worker per core (:func:`auto_workers`).  A real-time flight waits on the wall clock, so one worker
more (a unit worker beside the two groups, at nice 10: :func:`pytest_runtest_setup`) ran the suite in 734-920 s of
pytest on 2 cores (2026-12-25), but a fleet (three daemons and their mocks) beside the other group's flight and that
worker lost its 100 ms pose bound in 4 full runs of 7 (pose 100.2-108.5 ms old); three groups on three workers had
lost a flight in 1 run of 4, 4 workers 5 flights.  A worker that has finished its group runs the unit tests at
nice 10 all the same, and the flights whose phases are not their subject are short (tests/e2e/quick.py)."""

from __future__ import annotations

import os

import pytest

#: test files (relative to tests/) that fly or time things in real time
REALTIME = ("e2e/", "unit/test_bench_loop_sim_sweep.py", "unit/test_operator_shell.py", "unit/test_clock.py")
#: real-time tests of nrd serve and of the fleets (three daemons and their mocks at once, the heaviest real-time load:
#: never two fleets together; on 5d82833 a fleet of services beside a fleet of daemons, one in each group, aborted
#: both, pose 108.5 ms old), functional bounds, no timing figures: the second group, with the PX4 tests (tests/px4 has
#: the PX4 fleet); the two groups' flight times balanced (~10-11 min each on 2 cores, 2026-12-25)
SERVICE = ("e2e/test_serve.py", "e2e/test_fleet_fly.py", "e2e/test_fleet_services.py")

#: tests that fly on real PX4 SITL (tests/px4/conftest.py marks them px4 and skips them where NRD_PX4_SITL is unset)
PX4 = ("px4/",)


def pytest_sessionstart(session):
    """Compile nr-plus's kernels into numba's on-disk cache once, before any worker starts (nrd.control.compiled):
    on a fresh checkout every worker and every `nrd fly` it starts would otherwise compile them at once (seconds
    of CPU each), beside the real-time flights of the other groups (two of those aborted, a pose 100-245 ms late)."""
    if not hasattr(session.config, "workerinput"):
        from nrd.control import compiled

        compiled.backend()


def usable_cpus() -> int:
    """The cores this process may run on (its affinity: a container's limit), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def auto_workers(cpus: int) -> int:
    """`-n auto`'s worker count (module docstring): one per core.  One more (a unit worker beside the two real-time
    groups) ran the suite in 734-920 s on 2 cores but lost fleet flights in 4 full runs of 7 (2026-12-25)."""
    return cpus


def pytest_xdist_auto_num_workers(config):
    return auto_workers(usable_cpus())


def group_of(rel: str) -> str | None:
    """The serial xdist group of the test file ``rel`` (relative to tests/), None for a unit or lockstep test."""
    if rel.startswith(PX4) or rel.startswith(SERVICE):
        return "service"  # one PX4 or one service flight at a time (module docstring)
    if rel.startswith(REALTIME):
        return "realtime"
    return None


#: the niceness a worker takes once it runs a test outside the two real-time groups (:func:`pytest_runtest_setup`)
UNIT_NICE = 10
#: the serial groups whose tests fly in real time (at the worker's own priority)
REALTIME_GROUPS = ("realtime", "service")
_reniced = False


def nice_for(group: str | None) -> int:
    """How much a worker lowers its priority before a test of xdist group ``group`` (None: ungrouped)."""
    return 0 if group in REALTIME_GROUPS else UNIT_NICE


def pytest_runtest_setup(item):
    """A worker's first unit or lockstep test lowers the worker to nice :data:`UNIT_NICE` for the rest of the session
    (its subprocesses and pools inherit it): the CPU-bound tests take the cores the real-time flights leave idle and
    never delay a flight's wake-up (CFS weights nice 10 at ~1/9 of nice 0).  The scheduler hands out the two real-time
    groups first (the largest scopes), so a worker that has run a unit test runs no real-time group after it; the
    flights still share the machine with each other and with PX4, the daemon's and the mock's own work, and the
    stress test's loads (tests/e2e/test_cpu_stress.py).  Only on an xdist worker; os.nice never raises a priority."""
    global _reniced
    if _reniced or not hasattr(item.config, "workerinput"):
        return
    marker = item.get_closest_marker("xdist_group")
    group = (marker.args[0] if marker.args else marker.kwargs.get("name")) if marker is not None else None
    step = nice_for(group)
    if step:
        try:
            os.nice(step)
        except OSError:
            pass  # a sandbox that refuses it: the worker keeps its priority
        _reniced = True


def pytest_collection_modifyitems(config, items):
    for item in items:
        path = item.path.as_posix()
        group = group_of(path.split("/tests/", 1)[-1])
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
