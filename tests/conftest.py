"""Suite-wide: with pytest-xdist (the `test` extra; pyproject's addopts run `-n auto --dist loadgroup`), the tests that
fly in real time run in two serial groups, each one test at a time on one worker, beside the lockstep and unit
tests on the others: the real-time flights share the machine with a busy neighbour, as they must pass on a busy
machine anyway (issue #14), but never more than two at once (their ports, their embedded mocks, their wall clock).

* ``realtime``: one vehicle's flights and timings on sitl_mock (REALTIME: nrd fly, identify, doctor, mocap, signing,
  kill and attack paths);
* ``service``: nrd serve and every fleet, functional bounds, no timing figures (SERVICE), and the tests on real PX4
  firmware (tests/px4/, PX4 SITL from NRD_PX4_SITL: one PX4 at a time).

`-n auto` is one worker per core for the unit and lockstep work plus one per real-time group (:func:`auto_workers`):
a real-time flight waits on the wall clock and takes well under a core, so with one worker per core the unit tests
queued behind the flights while a core idled.  The unit work runs at the scheduler's idle class
(:func:`lower_priority`: SCHED_IDLE, which any waking flight preempts at once); nice 10, tried before, still cost a
fleet 30-60 ms of pose age beside a unit worker (2026-12-25), and lost its 100 ms bound in 4 full runs of 7.  A
worker never raises its priority back (leaving SCHED_IDLE needs a privilege), so the real-time groups must reach
their workers before any unit test: xdist's loadgroup hands out the largest scopes first, and every other test is
a scope of its own (grouping a unit module, to fly its module fixture once, made one outrank the service group).

A real-time test that fails while the hypervisor stood the VM still (:data:`STALL_S` of stolen CPU time in a quarter
second: /proc/stat's steal, sampled beside the flights) is run once more (pytest-rerunfailures, ``--only-rerun
^HostStall:``): no bound of a flight holds while its computer is not running.  Any other failure fails at once,
and every failure's report says how much the host took during it."""

from __future__ import annotations

import os
import threading
import time
import warnings

import pytest

#: test files (relative to tests/) that fly or time things in real time
REALTIME = ("e2e/", "unit/test_bench_loop_sim_sweep.py", "unit/test_operator_shell.py", "unit/test_clock.py",
            # the embedded mock's SCHED_BATCH is taken only from SCHED_OTHER (nrd.app.mock_sched: from SCHED_IDLE it
            # would be a promotion), so the test runs at a real-time group's (the worker's own) priority
            "unit/test_mock_sched.py")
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
    """`-n auto`'s worker count (module docstring): from 2 cores on, one per core for the unit and lockstep work
    (at the idle priority: it fills whatever the flights leave on every core) and one for each real-time group
    (which waits on the wall clock); one on a single core."""
    return cpus + 2 if cpus >= 2 else 1


def pytest_xdist_auto_num_workers(config):
    return auto_workers(usable_cpus())


def group_of(rel: str) -> str | None:
    """The serial xdist group of the test file ``rel`` (relative to tests/), None for a unit or lockstep test."""
    if rel.startswith(PX4) or rel.startswith(SERVICE):
        return "service"  # one PX4 or one service flight at a time (module docstring)
    if rel.startswith(REALTIME):
        return "realtime"
    return None


#: the serial groups whose tests fly in real time (at the worker's own priority)
REALTIME_GROUPS = ("realtime", "service")
#: where SCHED_IDLE is refused: the lowest CFS weight (nice 19, ~1/70 of nice 0)
FALLBACK_NICE = 19
_lowered = False


def lowers_priority(group: str | None) -> bool:
    """Whether a test of xdist group ``group`` (None: ungrouped) runs at the idle priority (not a flight's)."""
    return group not in REALTIME_GROUPS


def lower_priority() -> str:
    """This process (its later subprocesses and pools inherit it) to SCHED_IDLE: it runs only on a core nothing
    else wants, and a waking flight preempts it at once (Linux sched(7)); where that is refused, nice
    :data:`FALLBACK_NICE`.  Lowering never needs a privilege.  Returns what was done."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        return "SCHED_IDLE"
    except (AttributeError, OSError):
        try:
            os.nice(FALLBACK_NICE)
            return f"nice {FALLBACK_NICE}"
        except OSError:
            return "unchanged"  # a sandbox that refuses both: the worker keeps its priority


def _group(item) -> str | None:
    """The xdist group of a collected test (``pytest_collection_modifyitems`` or the module's own mark); None
    ungrouped."""
    marker = item.get_closest_marker("xdist_group")
    return (marker.args[0] if marker.args else marker.kwargs.get("name")) if marker is not None else None


def pytest_runtest_setup(item):
    """A worker's first unit or lockstep test lowers the worker (:func:`lower_priority`) for the rest of the
    session: the CPU-bound tests take the cores the real-time flights leave idle and never delay a flight's
    wake-up.  The scheduler hands out the two real-time groups first (the largest scopes), so a worker that has run
    a unit test runs no real-time group after it; the flights still share the machine with each other and with
    PX4, the daemon's and the mock's own work, and the stress test's loads (tests/e2e/test_cpu_stress.py).  Only on
    an xdist worker."""
    global _lowered
    if not hasattr(item.config, "workerinput"):
        return
    group = _group(item)
    if _lowered:
        if not lowers_priority(group):  # the ordering of the module docstring broke: say so, the flight goes on
            warnings.warn(f"{item.nodeid} flies in real time on a worker already at the idle priority "
                          "(tests/conftest.py: the real-time groups must be the largest xdist scopes)")
        return
    if lowers_priority(group):
        lower_priority()
        _lowered = True


def pytest_collection_modifyitems(config, items):
    for item in items:
        path = item.path.as_posix()
        group = group_of(path.split("/tests/", 1)[-1])
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))


class HostSteal:
    """The CPU time the hypervisor took from this guest (/proc/stat's ``steal``, proc(5)), sampled every
    ``period_s`` in a daemon thread of a real-time worker: the report of a real-time test that fails says how much
    was taken during it and the most in one period, so a flight aborted on a stale pose names what the host did."""

    def __init__(self, period_s: float = 0.25, path: str = "/proc/stat"):
        self.period_s, self.path = period_s, path
        self.tick_s = 1.0 / os.sysconf("SC_CLK_TCK")
        self.samples: list[tuple[float, float]] = []  # (monotonic s, steal s summed over the CPUs)
        self._lock = threading.Lock()

    def read(self):
        """Steal so far, s (summed over the CPUs); None where /proc/stat has no steal column."""
        try:
            with open(self.path) as f:
                fields = f.readline().split()
            return int(fields[8]) * self.tick_s if fields[0] == "cpu" and len(fields) > 8 else None
        except (OSError, ValueError):
            return None

    def start(self) -> "HostSteal":
        if self.read() is not None:
            threading.Thread(target=self._run, name="host-steal", daemon=True).start()
        return self

    def _run(self) -> None:
        while True:
            v = self.read()
            if v is not None:
                with self._lock:
                    self.samples.append((time.monotonic(), v))
                    del self.samples[:-20000]
            time.sleep(self.period_s)

    def between(self, t0: float, t1: float):
        """(steal total s, the most in one period s) between monotonic t0 and t1; None without two samples."""
        with self._lock:
            pts = [p for p in self.samples if t0 - self.period_s <= p[0] <= t1 + self.period_s]
        if len(pts) < 2:
            return None
        return pts[-1][1] - pts[0][1], max(b[1] - a[1] for a, b in zip(pts, pts[1:]))


_steal = None

#: a real-time test that fails while the hypervisor took at least this much CPU time in one sampling period
#: (all CPUs) is a HostStall, which pyproject's ``--reruns 1 --only-rerun ^HostStall:`` runs once more: the
#: product's own bounds (a pose 100 ms old ends the flight: the guard) cannot hold while the VM itself stands
#: still (full runs, 2026-12-25: 100 and 130 ms stolen in the quarter second of a 108-112 ms stale pose)
STALL_S = 0.05


class HostStall(Exception):
    """A real-time test failed while the host stood the VM still (:data:`STALL_S`); its cause is chained."""


def _is_failure(exc: BaseException) -> bool:
    """An assertion, an error or ``pytest.fail``: not a skip, an xfail or an exit."""
    if isinstance(exc, pytest.exit.Exception):  # an Exception subclass
        return False
    return isinstance(exc, Exception) or isinstance(exc, pytest.fail.Exception)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    """A real-time test's failure says what the host took meanwhile (:class:`HostSteal`); one while it took
    :data:`STALL_S` or more in one period becomes a :class:`HostStall` (the cause chained), which is run again."""
    __tracebackhide__ = True
    global _steal
    if lowers_priority(_group(item)) or not hasattr(item.config, "workerinput") or not os.path.exists("/proc/stat"):
        return (yield)
    if _steal is None:
        _steal = HostSteal().start()
    t0 = time.monotonic()
    try:
        return (yield)
    except BaseException as exc:
        got = _steal.between(t0, time.monotonic()) if _is_failure(exc) else None
        if got is None:
            raise
        said = (f"the hypervisor took {got[0] * 1000:.0f} ms of CPU time (steal, all CPUs) during this test, at "
                f"most {got[1] * 1000:.0f} ms in one {_steal.period_s:g} s")
        item.add_report_section("call", "host", said)
        if got[1] >= STALL_S:
            raise HostStall(f"{said} (>= {STALL_S * 1000:.0f} ms: the VM stood still; a real-time bound cannot "
                            f"hold): {type(exc).__name__}: {str(exc)[:300]}") from exc
        raise
