"""A busy machine for the timing benchmarks: CPU-bound and fsync-bound load processes beside a flight.

The load of the CPU-stress work (``tests/e2e/test_cpu_stress.py``): ``n_cpu`` processes of repeated
700 x 700 numpy matrix products (``threads`` BLAS threads each) and ``n_fsync`` ``dd ... conv=fsync``
writers of 32 MB, each its own process, started before the flight and killed after it.  The embedded
sitl_mock shares the cores with them (PX4 on a vehicle has its own processor), so a heavy load starves
the stand-in autopilot as much as nrd.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Iterator

__all__ = ["DEFAULT_CPU_PROCESSES", "cpu_and_fsync_load"]

#: one CPU-bound process per core beside the flight (the suite's neighbour load on the 2-core machine)
DEFAULT_CPU_PROCESSES = 1

_MATMUL = ("import numpy as np, time\n"
           "a = np.random.default_rng(0).random((700, 700))\n"
           "t = time.monotonic()\n"
           "while time.monotonic() - t < {limit_s}: a = (a @ a) / 700.0\n")


@contextlib.contextmanager
def cpu_and_fsync_load(n_cpu: int = DEFAULT_CPU_PROCESSES, n_fsync: int = 2, *, threads: int = 1,
                       limit_s: float = 600.0) -> Iterator[dict]:
    """Run the load while the ``with`` body runs; yields ``{"cpu_processes", "fsync_writers", "threads"}``.

    Every load process ends by itself after ``limit_s`` even if this process is killed."""
    if n_cpu < 0 or n_fsync < 0 or threads < 1:
        raise ValueError(f"need n_cpu >= 0, n_fsync >= 0, threads >= 1; got {n_cpu}, {n_fsync}, {threads}")
    tmp = tempfile.mkdtemp(prefix="nrd-stress-")
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "OPENBLAS_NUM_THREADS": str(threads)}
    procs: list[subprocess.Popen] = []
    try:
        for _ in range(n_cpu):
            procs.append(subprocess.Popen([sys.executable, "-c", _MATMUL.format(limit_s=float(limit_s))], env=env,
                                          start_new_session=True))
        for i in range(n_fsync):
            path = os.path.join(tmp, f"dd{i}.bin")
            procs.append(subprocess.Popen(["timeout", str(int(limit_s)), "sh", "-c",
                                           f"while true; do dd if=/dev/zero of={path} bs=1M count=32 conv=fsync "
                                           "2>/dev/null; done"], start_new_session=True))
        time.sleep(1.0)  # the load is running before the flight starts
        yield {"cpu_processes": n_cpu, "fsync_writers": n_fsync, "threads": threads}
    finally:
        for p in procs:  # each is its own process group: the shell's dd goes too
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
        for p in procs:
            p.wait()
        shutil.rmtree(tmp, ignore_errors=True)
