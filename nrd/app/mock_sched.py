"""The embedded sitl_mock as a SCHED_BATCH process: it never preempts nrd when it wakes (``sim.mock_batch``).

On a vehicle PX4 runs on its own processor.  The embedded stand-in shares the companion's CPUs, and
every setpoint nrd sends wakes it; as a normal (SCHED_OTHER) task the scheduler lets it preempt nrd
on the spot, inside ``sendto``.  SCHED_BATCH tasks do not preempt on wake-up (sched(7); the fair
class's wake-up check skips non-normal policies): the mock then runs on the other CPU or when nrd
sleeps, and keeps its place in the CPU share otherwise (no pinning: under load it still migrates).
Measured on the 2-core reference machine, ``nrd fly --schedule pose``, lemniscate, 8 s, two runs
each: send stage 99-101 us median as SCHED_BATCH against 257-286 us as SCHED_OTHER, compute median
334-352 against 528-552 us, pose-to-command latency p99 1.26-1.81 against 1.93-2.86 ms.  (Pinning the
mock to a CPU of its own gave the same gain on an idle machine, but under load the pinned mock
starved: 225 ms pose-to-command latency and an aborted flight.)
"""

from __future__ import annotations

import os
from typing import Callable, Optional

__all__ = ["batch_preexec"]


def batch_preexec() -> Optional[Callable[[], None]]:
    """A preexec_fn that makes the child SCHED_BATCH (unprivileged); None where the platform has no such policy.

    Only from SCHED_OTHER: it never raises a lowered nrd's child.  SCHED_BATCH has SCHED_OTHER's weight, so from
    SCHED_IDLE (a test suite's CPU-bound workers, a user's ``chrt --idle nrd fly``) it would be a promotion, which
    sched(7) grants root and, within RLIMIT_NICE, anyone: the mock would then take a full share of a contended
    core beside the flights its parent was lowered for.  A real-time (FIFO, RR) or deadline parent's child keeps
    that policy too."""
    policy = getattr(os, "SCHED_BATCH", None)
    other = getattr(os, "SCHED_OTHER", None)
    if policy is None or other is None or not hasattr(os, "sched_setscheduler"):
        return None

    def preexec() -> None:  # pragma: no cover - runs in the child between fork and exec
        try:
            if os.sched_getscheduler(0) == other:
                os.sched_setscheduler(0, policy, os.sched_param(0))
        except OSError:
            pass

    return preexec
