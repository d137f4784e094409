"""Suite-wide: with pytest-xdist (the `test` extra; pyproject's addopts run `-n auto --dist loadgroup`), every
real-time test runs in one group, one after another on one worker, while the other workers run the lockstep and
unit tests beside it: the real-time flights share the machine with a busy neighbour, as they must pass on a busy
machine anyway (issue #14), but never with each other (their ports, their embedded mocks, their wall clock).
The service-layer tests (SERVICE) form a second such group: functional bounds, no timing figures. The tests on
real PX4 firmware (tests/px4/, PX4 SITL from NRD_PX4_SITL) form a third: one PX4 at a time, beside the others.

`-n auto` stays one worker per core: 3 workers on 2 cores (one per group, so the three groups' real-time flights
overlap) ran the suite in 747-859 s of pytest against 992 s, but on a busy stretch a real-time flight beside two others
and a unit worker aborted (the mocap fleet's tracking error 1.005 m over its 1 m guard; pose 100-245 ms late while
the host also compiled); 4 workers lost 5 flights. The suite's time target waits for cheaper flights, not for more
workers."""

from __future__ import annotations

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


def pytest_sessionstart(session):
    """Compile nr-plus's kernels into numba's on-disk cache once, before any worker starts (nrd.control.compiled):
    on a fresh checkout every worker and every `nrd fly` it starts would otherwise compile them at once (seconds
    of CPU each), beside the real-time flights of the other groups (two of those aborted, a pose 100-245 ms late)."""
    if not hasattr(session.config, "workerinput"):
        from nrd.control import compiled

        compiled.backend()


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
