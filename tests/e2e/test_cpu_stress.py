"""A flight on a busy 2-core machine (issue #14: "6 consecutive loop overruns" aborted hover and lemniscate flights,
3 times in about 30, under the test suite's own load).

Beside ``nrd fly --traj lemniscate`` (real time, the embedded sitl_mock over UDP on 127.0.0.1): three processes of
multi-threaded 700 x 700 numpy matmuls (one when pytest-xdist's other worker, with its own pools, is the rest) and two
``dd ... conv=fsync`` writers, the load the issue measured 314-340 overruns under.  The embedded mock stands in for
PX4 and shares the 2 cores too (on a vehicle PX4 has its own processor): a load beyond this starves the stand-in
autopilot's pose stream, and the guard then lands on a stale pose (safe, but not this test's question).  The flight must complete; the overruns it met are reported, not asserted (they are the load's).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from .quick import short_config

pytestmark = pytest.mark.slow

_MATMUL = ("import numpy as np, time\n"
           "a = np.random.default_rng(0).random((700, 700))\n"
           "t = time.monotonic()\n"
           "while time.monotonic() - t < 120: a = (a @ a) / 700.0\n")


def _dd(path) -> list[str]:
    return ["sh", "-c", f"while true; do dd if=/dev/zero of={path} bs=1M count=32 conv=fsync 2>/dev/null; done"]


def test_a_lemniscate_completes_beside_cpu_and_fsync_load(tmp_path):
    # the load: three CPU-bound processes and two fsync writers.  Under pytest-xdist the other worker is
    # already CPU-bound (the lockstep tests beside this group, some with a 2-process pool of their own), so it
    # counts as two of the three
    # Measured 2026-12-18 on the 2-core machine: beside the busy xdist neighbour, one more 2-thread matmul starved the
    # flight (pose 158 ms stale, a 380 ms command gap), one single-threaded matmul too (158.7 ms); run serially the
    # issue's full load (three 2-thread matmuls) did, 102-190 ms, on this tree and on 7f02934 alike, also with the
    # stand-in autopilot apart at nice -10 (the daemon itself goes unscheduled); the fsync writers alone: completed,
    # 7 overruns.  The guard landed safely every time.  So under xdist the neighbour worker (lockstep flights, some
    # with a 2-process pool of their own) is the CPU load and no matmul is added; serially (-n0) the full issue load
    # runs, and fails on this machine today: reported in #13's closing note, left for #15's scheduling options.
    # Since 2026-12-25 the unit workers beside the two real-time groups run at SCHED_IDLE (tests/conftest.py), so
    # under xdist this flight's load is the fsync writers and the other group's flight (a fleet, nrd serve or PX4
    # SITL); the full CPU load is the serial run's (-n 0, or NRD_TEST_MATMUL=3)
    xdist = bool(os.environ.get("PYTEST_XDIST_WORKER"))
    n_matmul, threads = (0, "1") if xdist else (3, "2")
    n_matmul = int(os.environ.get("NRD_TEST_MATMUL", n_matmul))
    load = [subprocess.Popen([sys.executable, "-c", _MATMUL], env={**os.environ, "OMP_NUM_THREADS": threads,
                                                                   "OPENBLAS_NUM_THREADS": threads})
            for _ in range(n_matmul)]
    load += [subprocess.Popen(_dd(tmp_path / f"dd{i}.bin")) for i in range(2)]
    try:
        time.sleep(1.0)  # the load is running before the flight starts
        # a short mission (tests/e2e/quick.py): the 10 s of tracking under load are the question, not the phases
        out = subprocess.run([sys.executable, "-m", "nrd.cli", "fly", "--config", str(short_config(tmp_path)),
                              "--traj", "lemniscate", "--duration", "10", "--json", "--log-root", str(tmp_path / "runs")],
                             capture_output=True, text=True, timeout=240)
    finally:
        for p in load:
            p.kill()
        for p in load:
            p.wait()
    assert out.stdout.strip(), out.stderr[-2000:]
    s = json.loads(out.stdout)
    print(f"under load: outcome {s['outcome']}, overruns {s['overruns']}, rmse {s['rmse_m']}, "
          f"loop jitter {s.get('loop_jitter_ms')}")
    assert s["landed"] and s["disarmed"], (s["abort_reason"], s["guard_events"])
    # nrd's own loop must hold: no setpoint gap, no halved rate (issue #14: overruns alone never abort)
    assert not [e for e in s["guard_events"] if e["kind"] in ("command_gap", "low_rate")], s["guard_events"]
    if xdist and s["outcome"] != "completed":
        # beside the busy neighbour worker the stand-in autopilot (sharing the 2 cores, as PX4 on its own processor
        # would not) may starve its own pose stream: then the guard must have landed on the stale pose, safely
        # (measured 2026-12-18: 141.7 ms with only the fsync writers added; #13's closing note)
        assert [e["kind"] for e in s["guard_events"]] == ["pose_stale"], s["guard_events"]
        assert s["guard_events"][0]["action"] == "px4_hold_land"
    else:
        assert s["outcome"] == "completed", (s["abort_reason"], s["guard_events"])
