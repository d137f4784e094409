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

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]


def _fleet_fly(tmp_path, fleet: str, duration: float) -> dict:
    r = subprocess.run([sys.executable, "-m", "nrd.cli", "fleet", "fly", "--fleet", fleet, "--duration",
                        str(duration), "--json", "--log-root", str(tmp_path / "runs")], capture_output=True, text=True,
                       timeout=150, cwd=str(REPO))
    assert r.stdout.strip(), r.stderr[-3000:]
    return json.loads(r.stdout)


def test_mocap_fleet_completes_on_one_mock_streaming_every_body(tmp_path):
    s = _fleet_fly(tmp_path, "circle3_mocap", 6.0)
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
    path = fleet_file(tmp_path, name="blackout", vehicles={"bravo": {"scenario": "link_blackout"}})
    s = _fleet_fly(tmp_path, str(path), 8.0)
    assert s["outcome"] == "aborted" and s["aborted_by"] == "bravo", s["abort_reason"]
    for name, v in s["vehicles"].items():
        assert v["landed"] is True and v["disarmed"] is True, (name, v)
    for name in ("alpha", "charlie"):
        assert s["vehicles"][name]["abort_reason"].startswith("fleet_abort: bravo: ")
