"""``nrd bench soak``: one long lockstep flight, its memory, file descriptors and loop timing over time (issue #14).

The flight is ``nrd sim --traj lemniscate --duration D --scenario tethered`` (the daemon and sitl_mock in one
process, lockstep; the battery from a tether, configs/scenarios/tethered.yaml) in a
child process; every :data:`SAMPLE_S` of wall time this process reads the child's ``/proc/<pid>/status`` (VmRSS)
and counts ``/proc/<pid>/fd``.  Reported: RSS at the start of tracking and at the end, the RSS slope over the
second half of the samples (a least-squares line, kB per simulated minute), the fd count's range, and the flight's
own timing (compute per tick, median and p99, from summary.json).  Flat means: the slope is within the noise of
the allocator, not growing with the flight's length.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Optional

__all__ = ["SAMPLE_S", "run_soak", "render_markdown"]

SAMPLE_S = 1.0


def _rss_kb(pid: int) -> Optional[int]:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def _fds(pid: int) -> Optional[int]:
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None


def _slope_kb_per_min(t_s: list, rss: list) -> Optional[float]:
    """Least-squares slope of RSS against time, kB per minute (None with fewer than 3 points)."""
    n = len(t_s)
    if n < 3:
        return None
    mt, mr = sum(t_s) / n, sum(rss) / n
    den = sum((t - mt) ** 2 for t in t_s)
    if den == 0.0:
        return None
    return 60.0 * sum((t - mt) * (r - mr) for t, r in zip(t_s, rss)) / den


def run_soak(duration_s: float, *, traj: str = "lemniscate", sample_s: float = SAMPLE_S) -> dict:
    """Fly, sample, summarise (module docstring)."""
    with tempfile.TemporaryDirectory(prefix="nrd-soak-") as tmp:
        # tethered: an hour of flight needs more than one battery (a 5 Ah pack ends in battery_low at ~18 min)
        cmd = [sys.executable, "-m", "nrd.cli", "sim", "--traj", traj, "--duration", f"{duration_s:g}",
               "--scenario", "tethered", "--json", "--log-root", tmp]
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        samples = []
        while proc.poll() is None:
            rss, fds = _rss_kb(proc.pid), _fds(proc.pid)
            if rss is not None:
                samples.append((round(time.monotonic() - t0, 2), rss, fds))
            time.sleep(sample_s)
        out, err = proc.communicate()
        wall = time.monotonic() - t0
    if proc.returncode not in (0, 1) or not out.strip():
        raise RuntimeError(f"the soak flight failed (exit {proc.returncode}): {err.strip()[-500:]}")
    summary = json.loads(out)
    sim_per_wall = summary["sim_time_s"] / wall if wall > 0 else None
    half = samples[len(samples) // 2:]
    slope_wall = _slope_kb_per_min([s[0] for s in half], [s[1] for s in half])
    fds = [s[2] for s in samples if s[2] is not None]
    return {
        "command": " ".join(["nrd", *cmd[3:-2]]),
        "traj": traj, "duration_s": duration_s, "wall_s": round(wall, 1), "sim_time_s": summary["sim_time_s"],
        "outcome": summary["outcome"], "abort_reason": summary.get("abort_reason"), "samples": len(samples),
        # after start-up (imports, the first tables): the first sample 5 s of wall time in
        "rss_kb_first": next((s[1] for s in samples if s[0] >= 5.0), samples[-1][1] if samples else None),
        "rss_kb_max": max((s[1] for s in samples), default=None),
        "rss_kb_last": samples[-1][1] if samples else None,
        # per simulated minute: the flight's own clock, whatever the machine's speed
        "rss_slope_kb_per_sim_min": (round(slope_wall / sim_per_wall, 2)
                                     if slope_wall is not None and sim_per_wall else None),
        "fds_min": min(fds, default=None), "fds_max": max(fds, default=None),
        "compute_us": summary.get("compute_us"), "loop_jitter_ms": summary.get("loop_jitter_ms"),
        "rmse_m": summary.get("rmse_m"), "trace": samples[:: max(1, len(samples) // 60)],
    }


def render_markdown(r: dict) -> str:
    lines = ["# Soak (`nrd bench soak`)", "", "Regenerate (repository root):", "", "```sh",
             f"nrd bench soak --duration {r['duration_s']:g} --write-docs", "```", "",
             f"One lockstep flight, `{r['command']}`, {r['sim_time_s']:.0f} s of simulated time in {r['wall_s']:.0f} s "
             f"of wall time; outcome **{r['outcome']}**" + (f" ({r['abort_reason']})" if r.get("abort_reason") else "") + ".  The child's RSS and open fds sampled every "
             f"{SAMPLE_S:g} s of wall time ({r['samples']} samples).", "",
             "| quantity | value |", "|---|---|",
             f"| RSS after start-up (5 s) / max / last | {r['rss_kb_first']} / {r['rss_kb_max']} / {r['rss_kb_last']} kB |",
             f"| RSS slope over the second half | {r['rss_slope_kb_per_sim_min']} kB per simulated minute |",
             f"| open fds (min..max) | {r['fds_min']}..{r['fds_max']} |",
             f"| compute per tick (median / p99) | {_fmt(r['compute_us'], 'us')} |",
             f"| tracking RMSE | {r['rmse_m']} m |", "",
             "RSS trace (wall s, kB, fds): " + ", ".join(f"{t:g} s {kb} kB {fd}" for t, kb, fd in r["trace"])]
    return "\n".join(lines)


def _fmt(d, unit):
    if not d or d.get("median") is None:
        return "-"
    return f"{d['median']:.0f} / {d['p99']:.0f} {unit}"


def _cmd(args) -> int:
    if not args.duration > 0:
        print("nrd: error: --duration must be > 0 s", file=sys.stderr)
        return 2
    r = run_soak(args.duration)
    if args.write_docs:
        Path(args.write_docs).write_text(render_markdown(r) + "\n", encoding="utf-8")
    print(json.dumps(r) if args.json else render_markdown(r))
    return 0 if r["outcome"] == "completed" else 1


def add_parser(bench_sub) -> None:
    """``nrd bench soak [--duration S] [--json] [--write-docs [PATH]]``."""
    from nrd.cli_types import duration_s

    p = bench_sub.add_parser("soak", help="one long lockstep flight: RSS, fds and loop timing over time (issue #14)")
    p.add_argument("--duration", type=duration_s, default=3600.0, help="tracking time, simulated s (default 3600)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--write-docs", nargs="?", const="docs/soak.md", default=None, metavar="PATH",
                   help="also write PATH (default docs/soak.md)")
    p.set_defaults(func=_cmd)
