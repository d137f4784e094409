"""Issue 17's bench helpers: the docs blocks kept across regeneration, the stress load, the reference workload."""

from __future__ import annotations

import os
import time

from nrd.bench.variants import BEGIN, END, SPEED_BEGIN, SPEED_END, keep_blocks


def test_regenerating_the_paper_doc_keeps_the_variants_and_the_speed_blocks():
    old = f"# old\n\n{BEGIN}\nvariants tables\n{END}\n\n{SPEED_BEGIN}\nspeed figures\n{SPEED_END}\n"
    new = "# Benchmarks: regenerated\n\nthe paper's table\n"
    out = keep_blocks(new, old)
    assert out.startswith("# Benchmarks: regenerated") and "the paper's table" in out
    assert f"{BEGIN}\nvariants tables\n{END}" in out and f"{SPEED_BEGIN}\nspeed figures\n{SPEED_END}" in out
    assert keep_blocks(new, None) == new and keep_blocks(new, "# no blocks\n") == new


def test_the_stress_load_runs_during_the_body_and_is_gone_after():
    from nrd.bench.stress import cpu_and_fsync_load

    before = set(_children())  # children this worker already has (a process pool's resource tracker, ...)
    with cpu_and_fsync_load(n_cpu=1, n_fsync=1, limit_s=30.0) as info:
        assert info == {"cpu_processes": 1, "fsync_writers": 1, "threads": 1}
        mine = set(_children()) - before
        assert len(mine) >= 2  # the matmul process and the writer's shell
    time.sleep(0.2)
    assert not (set(mine) & set(_children()))


def _children() -> list[int]:
    me = os.getpid()
    out = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                with open(f"/proc/{pid}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == me and fields[0] != "Z":
                out.append(int(pid))
    return out


def test_the_reference_workload_is_deterministic_and_timed():
    from nrd.bench.reference_workload import reference_workload, time_reference

    assert reference_workload(200) == reference_workload(200)
    assert time_reference(repeat=1) > 0.0
