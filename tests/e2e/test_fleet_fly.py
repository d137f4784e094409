"""Fleets flown in real time (``nrd fleet fly``) against the built-in sitl_mock: one mock process for the fleet,
three daemons on one event loop over real UDP on 127.0.0.1.

On motion capture: one NatNet server streams every body; each daemon reads its own and relays it to its PX4 (the
mock fuses it).  A link blackout on one vehicle lands all three.  Functional bounds only (landed, disarmed, the
separation), no timing figures: the bench measures those (nrd bench fleet)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.unit.fleet_files import fleet_file

from .quick import FLEET_MISSION, QUICK_BOOT, short_config

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]


def _fleet_fly(tmp_path, fleet: str, duration: float) -> dict:
    r = subprocess.run([sys.executable, "-m", "nrd.cli", "fleet", "fly", "--fleet", fleet, "--duration",
                        str(duration), "--json", "--log-root", str(tmp_path / "runs")], capture_output=True, text=True,
                       timeout=150, cwd=str(REPO))
    assert r.stdout.strip(), r.stderr[-3000:]
    return json.loads(r.stdout)


def test_mocap_fleet_completes_on_one_mock_streaming_every_body(tmp_path):
    """circle3_mocap with the guard's pose timeout at 0.25 s instead of 0.1 s: the test is of the mocap fleet's
    plumbing, and a CI machine with both cores busy (the other worker's tests, three daemons, the mock and its NatNet
    server) once stalled a loop 0.4 ms past 100 ms; the guard's timeout itself is tested in tests/unit."""
    short = str(short_config(tmp_path, mission=FLEET_MISSION))  # PX4 already booted, settle 0.5 s (tests/e2e/quick.py)
    vehicles = {name: {"config": short, "overrides": {"pose": {"source": "natnet", "body": f"nrd_quad_{i}"},
                                                      "guard": {"pose_timeout_s": 0.25}}}
                for i, name in enumerate(("alpha", "bravo", "charlie"), start=1)}
    path = fleet_file(tmp_path, "circle3_mocap", name="circle3_mocap_ci", vehicles=vehicles)
    s = _fleet_fly(tmp_path, str(path), 6.0)
    assert s["outcome"] == "completed", s["abort_reason"]
    for name, v in s["vehicles"].items():
        assert v["landed"] is True and v["disarmed"] is True, (name, v)
        assert v["rmse_m"] is not None and v["rmse_m"] < 0.3, (name, v)
    assert s["min_separation_m"] >= 0.5
    for name in ("alpha", "bravo", "charlie"):
        summary = json.loads(next((tmp_path / "runs").glob(f"*/{name}/summary.json")).read_text())
        assert summary["pose_source"] == "natnet", summary["pose_source"]
        assert "one sitl_mock for the fleet" in summary["connect"]


def test_a_link_blackout_on_one_vehicle_lands_all_three_in_real_time(tmp_path):
    # configs/scenarios/link_blackout.yaml's 3 s outage both ways, at t = 12 s on a PX4 already booted: mid-track of
    # the short mission (tests/e2e/quick.py) as the shipped one's t = 20 s is of the default mission
    blackout = tmp_path / "blackout_quick.yaml"
    blackout.write_text(QUICK_BOOT + "events:\n  - {t_s: 12.0, kind: link_outage, duration_s: 3.0, direction: both}\n")
    short = str(short_config(tmp_path, mission=FLEET_MISSION))
    path = fleet_file(tmp_path, name="blackout", vehicles={"alpha": {"config": short},
                                                            "bravo": {"config": short, "scenario": str(blackout)},
                                                            "charlie": {"config": short}})
    s = _fleet_fly(tmp_path, str(path), 8.0)
    assert s["outcome"] == "aborted" and s["aborted_by"] == "bravo", s["abort_reason"]
    for name, v in s["vehicles"].items():
        assert v["landed"] is True and v["disarmed"] is True, (name, v)
    for name in ("alpha", "charlie"):
        assert s["vehicles"][name]["abort_reason"].startswith("fleet_abort: bravo: ")


def test_nrd_ctl_abort_on_the_fleets_socket_lands_every_vehicle(tmp_path):
    """``nrd fleet fly --socket S``: ``nrd ctl --socket S abort`` while they track lands all three; ``status`` is
    refused with the fix (it is nrd serve's)."""
    import time

    sock = tmp_path / "fleet.sock"
    runs = tmp_path / "runs"
    short = str(short_config(tmp_path, mission=FLEET_MISSION))  # tests/e2e/quick.py
    fleet = fleet_file(tmp_path, vehicles={n: {"config": short} for n in ("alpha", "bravo", "charlie")})
    proc = subprocess.Popen([sys.executable, "-m", "nrd.cli", "fleet", "fly", "--fleet", str(fleet), "--duration",
                             "30", "--json", "--log-root", str(runs), "--socket", str(sock)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO))
    try:
        deadline = time.monotonic() + 60.0
        tracking = False
        while time.monotonic() < deadline and not tracking:
            time.sleep(0.5)
            for f in runs.glob("*/alpha/summary.json"):
                try:
                    tracking = json.loads(f.read_text()).get("phase") == "track"
                except (OSError, ValueError):
                    pass
        assert tracking, "the fleet never reached tracking"
        ctl = [sys.executable, "-m", "nrd.cli", "ctl", "--socket", str(sock)]
        status = subprocess.run(ctl + ["status"], capture_output=True, text=True, timeout=20, cwd=str(REPO))
        assert status.returncode == 1 and "abort only" in status.stderr
        abort = subprocess.run(ctl + ["abort"], capture_output=True, text=True, timeout=20, cwd=str(REPO))
        assert abort.returncode == 0, abort.stderr
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    s = json.loads(out)
    assert s["outcome"] == "aborted" and s["abort_reason"] == "operator: nrd ctl abort", err[-2000:]
    for name, v in s["vehicles"].items():
        assert v["landed"] is True and v["disarmed"] is True, (name, v)
        assert v["abort_reason"] == "fleet_abort: operator: nrd ctl abort", v["abort_reason"]
    assert not sock.exists()
