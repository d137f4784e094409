"""Suite-wide: with pytest-xdist (the `test` extra; pyproject's addopts run `-n auto --dist loadgroup`), every
real-time test runs in one group, one after another on one worker, while the other workers run the lockstep and
unit tests beside it: the real-time flights share the machine with a busy neighbour, as they must pass on a busy
machine anyway (issue #14), but never with each other (their ports, their embedded mocks, their wall clock).
The service-layer tests (SERVICE) form a second such group: functional bounds, no timing figures. The tests on
real PX4 firmware (tests/px4/, PX4 SITL from NRD_PX4_SITL) form a third: one PX4 at a time, beside the others.

`-n auto` starts one worker per group where the machine has fewer cores than groups (3 on 2 cores; the cores
elsewhere): a group's flights wait on the wall clock, not the CPU, so on 2 cores two workers left one group waiting
for another (992 s of pytest on 2 cores, 3 workers 806 s; 4 workers put a CPU-bound unit worker beside three
real-time flights and 5 of them aborted on a starved loop: pose 100-115 ms stale, 45 setpoints/s)."""

from __future__ import annotations

import os

import pytest

#: test files (relative to tests/) that fly or time things in real time
REALTIME = ("e2e/", "unit/test_bench_loop_sim_sweep.py", "unit/test_operator_shell.py", "unit/test_clock.py")
#: real-time tests with functional bounds, not timing figures (nrd serve, GCS sharing, identify, doctor, the mocap,
#: signed and SIGKILLed flights): a second group beside the first (each group still one test at a time)
SERVICE = ("e2e/test_serve.py", "e2e/test_gcs_sharing.py", "e2e/test_identify_fly.py", "e2e/test_doctor.py",
           "e2e/test_mocap_fly.py", "e2e/test_signing_fly.py", "e2e/test_sigkill.py", "e2e/test_fleet_fly.py",
           "e2e/test_fleet_services.py")

#: tests that fly on real PX4 SITL (tests/px4/conftest.py marks them px4 and skips them where NRD_PX4_SITL is unset)
PX4 = ("px4/",)


#: the serial groups above (pytest_collection_modifyitems)
GROUPS = ("realtime", "service", "px4")


def usable_cpus() -> int:
    """The cores this process may run on (its affinity: a container's limit), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def auto_workers(cpus: int) -> int:
    """`-n auto`'s worker count (module docstring): one per serial group where there are fewer cores than groups,
    but never more than one above the cores; the cores otherwise."""
    return max(cpus, min(len(GROUPS), cpus + 1))


def pytest_sessionstart(session):
    """Compile nr-plus's kernels into numba's on-disk cache once, before any worker starts (nrd.control.compiled):
    on a fresh checkout every worker and every `nrd fly` it starts would otherwise compile them at once (seconds
    of CPU each), beside the real-time flights of the other groups (two of those aborted, a pose 100-245 ms late)."""
    if not hasattr(session.config, "workerinput"):
        from nrd.control import compiled

        compiled.backend()


def pytest_xdist_auto_num_workers(config):
    return auto_workers(usable_cpus())


def pytest_collection_modifyitems(config, items):
    for item in items:
        path = item.path.as_posix()
        rel = path.split("/tests/", 1)[-1]
        if rel.startswith(PX4):
            item.add_marker(pytest.mark.xdist_group("px4"))
        elif rel.startswith(SERVICE):
            item.add_marker(pytest.mark.xdist_group("service"))
        elif rel.startswith(REALTIME):
            item.add_marker(pytest.mark.xdist_group("realtime"))
