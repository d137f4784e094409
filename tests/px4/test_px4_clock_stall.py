"""PX4 SITL stopped for 0.5 s mid-track (SIGSTOP, :meth:`nrd.bench.px4_sitl.Px4Sitl.pause`): with lockstep SIH its
clock and its physics stand still and resume 0.5 s behind nrd's; the mission clock holds the reference meanwhile
(nrd.flight.clock_hold) and summary.json reports the stall.

Measured on real PX4 SITL (configs/sih.yaml with guard.pose_timeout_s 1 s so that the silence is not a stale pose,
nr-plus, horizontal circle, 12 s of tracking, PX4 stopped 6 s into it): before the hold the reference ran 0.5 s
ahead once TIMESYNC took the new offset (0.97 s after the resume) and the guard aborted on a 1.003 m tracking
error (RMSE so far 0.293 m); with it (two flights) it completed, 0.496 / 0.507 s held, RMSE 0.053 / 0.062 m,
largest error 0.096 / 0.159 m (the flight without a stop: RMSE 0.054 m, largest 0.081 m).  The largest error is at
the resume: the reference ran on for the 70 ms it takes to see PX4 stopped (50 ms without a stamp, 20 ms of
jitter), then waits that long for PX4 to catch up with it.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import time

from .conftest import REPO, sih_config


def test_a_half_second_stop_of_px4_mid_track_is_held_reported_and_flown_through(px4_sitl, tmp_path):
    px4 = px4_sitl()
    cfg = sih_config(tmp_path, guard={"pose_timeout_s": 1.0})
    proc = subprocess.Popen([sys.executable, "-m", "nrd.cli", "fly", "--config", cfg, "--connect", px4.connect,
                             "--traj", "circle_horizontal", "--controller", "nr-plus", "--duration", "6",
                             "--log-root", str(tmp_path / "runs")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO))
    try:
        for line in proc.stderr:  # nrd's progress lines: "[  t s] track"
            if "] track" in line:
                break
        time.sleep(3.0)
        t0 = time.monotonic()
        px4.pause()
        time.sleep(0.5)
        px4.resume()
        stopped = time.monotonic() - t0
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, f"nrd fly failed:\n{err[-3000:]}\n{out[-1500:]}\nPX4:\n{px4.console()[-1500:]}"
    run = next((tmp_path / "runs").glob("*/summary.json")).parent
    s = json.loads((run / "summary.json").read_text())
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"], s["abort_reason"]
    assert s["guard_events"] == []
    # the stop is one stall, starting once PX4's stamps are 70 ms late (nrd's clock is time.monotonic too); a busy
    # host stalls PX4 on its own as well (measured: 0.12 s at arming, when PX4's logger starts), reported alike
    c = s["clock_stalls"]
    ours = [x for x in c["stalls"] if t0 - 0.05 < x["t_start_s"] < t0 + 0.3]
    assert len(ours) == 1 and abs(ours[0]["held_s"] - stopped) < 0.1, (c, t0, stopped)
    assert c["count"] == len(c["stalls"]) and c["held_s"] >= ours[0]["held_s"]
    errs = [float(r["err_m"]) for r in csv.DictReader(open(run / "ticks.csv")) if r["phase"] == "track"]
    assert max(e for e in errs if math.isfinite(e)) < 0.3  # measured 0.096 m; the reference 0.5 s ahead: 0.8 m
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    assert [e["what"] for e in events if e["kind"] == "clock_stall"] == ["start", "end"] * c["count"]
