"""The embedded sitl_mock on a CPU of its own, nrd on the others (``sim.own_cpu``).

On a vehicle PX4 runs on its own processor.  The embedded stand-in shares the companion's CPUs, and
when the scheduler wakes it on the CPU nrd is running on (its socket just received our setpoint),
it preempts nrd inside ``sendto``: measured on the 2-core reference machine (``nrd fly --schedule
pose``, lemniscate), the send stage 266 us median with both on one CPU, 89 us on separate CPUs, and
the pose-to-command latency p99 2.1 ms against 1.0 ms.  :func:`plan_cpus` is the pure split;
:class:`CpuSplit` applies it (Linux ``sched_setaffinity``) and restores nrd's affinity afterwards.
"""

from __future__ import annotations

import os
from typing import Callable, Optional

__all__ = ["plan_cpus", "CpuSplit"]


def plan_cpus(available: frozenset[int] | set[int]) -> Optional[tuple[frozenset[int], frozenset[int]]]:
    """(nrd's CPUs, the mock's CPU) from the CPUs this process may use: the highest one for the mock, the
    rest for nrd; None with fewer than two (nothing to split)."""
    cpus = sorted(int(c) for c in available)
    if len(cpus) < 2:
        return None
    return frozenset(cpus[:-1]), frozenset(cpus[-1:])


class CpuSplit:
    """Pins this process (its calling thread and the threads it starts) to nrd's CPUs until :meth:`restore`;
    :meth:`child_preexec` pins a child (the mock) to its CPU.  A no-op where affinity is unsupported."""

    def __init__(self, enabled: bool = True) -> None:
        self._saved: Optional[set[int]] = None
        self.plan = None
        if enabled and hasattr(os, "sched_getaffinity"):
            try:
                self._saved = os.sched_getaffinity(0)
            except OSError:
                self._saved = None
            self.plan = plan_cpus(self._saved) if self._saved else None

    @property
    def mock_cpus(self) -> Optional[frozenset[int]]:
        return None if self.plan is None else self.plan[1]

    def apply(self) -> None:
        if self.plan is not None:
            try:
                os.sched_setaffinity(0, self.plan[0])
            except OSError:
                self.plan = None

    def restore(self) -> None:
        if self.plan is not None and self._saved is not None:
            try:
                os.sched_setaffinity(0, self._saved)
            except OSError:
                pass

    def child_preexec(self, then: Optional[Callable[[], None]] = None) -> Optional[Callable[[], None]]:
        """A preexec_fn that pins the child to the mock's CPU, then runs ``then``."""
        cpus = self.mock_cpus
        if cpus is None:
            return then

        def preexec() -> None:  # pragma: no cover - runs in the child between fork and exec
            try:
                os.sched_setaffinity(0, cpus)
            except OSError:
                pass
            if then is not None:
                then()

        return preexec
