"""Fleets flown in lockstep (``nrd fleet sim``): three sitl_mocks, three daemons on one SharedSimClock.

Independent checks: the planned separation of the circle formation is its chord 0.8 sqrt(3) (closed form); the
first vehicle's RMSE is the single-vehicle ``nrd sim`` figure of the same trajectory (same seed, same plant: its
placement only translates it); a fault on one vehicle lands all three; a plan that breaks the separation is refused
before anything runs; a predicted breach holds and lands the pair and the rest.
"""

from __future__ import annotations

import json
import math

import pytest

from nrd.cli import main
from nrd.fleet.config import load_fleet
from nrd.fleet.runner import run_fleet_sim
from tests.unit.fleet_files import fleet_file, push_scenario

pytestmark = pytest.mark.slow

CHORD_M = 0.8 * math.sqrt(3.0)


def _all_landed(summary: dict) -> None:
    for name, v in summary["vehicles"].items():
        assert v["landed"] is True and v["disarmed"] is True, (name, v)


def test_circle_formation_completes_together(tmp_path):
    s = run_fleet_sim(load_fleet("circle3"), duration_s=6.0, run_root=tmp_path)
    assert s["outcome"] == "completed", s["abort_reason"]
    _all_landed(s)
    assert s["planned_separation_m"] == pytest.approx(CHORD_M, abs=2e-3)
    # reached: the chord less the tracking errors (nr lags ~0.2 m on this circle), never below the limit
    assert 0.5 <= s["min_separation_m"] <= CHORD_M + 0.05
    assert s["breach"] is None and s["aborted_by"] is None
    gates = [e for e in s["events"] if e["kind"] == "fleet_gate"]
    assert [g["gate"] for g in gates] == ["arm", "track"]
    runs = {name: json.loads((tmp_path.glob(f"*/{name}/summary.json").__next__()).read_text())
            for name in s["vehicles"]}
    starts = set()
    for name, r in runs.items():
        track = [e for e in _events(r["log_dir"]) if e.get("kind") == "phase" and e.get("phase") == "track"]
        starts.add(round(track[0]["t"], 2))
    assert len(starts) == 1, f"tracking started at different times: {starts}"


def _events(log_dir: str) -> list[dict]:
    from pathlib import Path

    return [json.loads(line) for line in (Path(log_dir) / "events.jsonl").read_text().splitlines() if line.strip()]


def test_first_vehicle_flies_as_a_single_vehicle_would(tmp_path):
    """Vehicle alpha (phase 0, seed as nrd sim) flies the circle translated: the same RMSE as nrd sim alone."""
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    fleet = load_fleet("circle3")
    s = run_fleet_sim(fleet, duration_s=6.0, run_root=tmp_path / "fleet")
    single = run_sim(load_app_config("sim"), make_trajectory("circle_horizontal"), "nr", duration_s=6.0,
                     run_root=tmp_path / "single")
    assert s["vehicles"]["alpha"]["rmse_m"] == pytest.approx(single["rmse_m"], abs=2e-3)
    for name in ("bravo", "charlie"):  # other seeds, same plant: the same figure within the noise
        assert s["vehicles"][name]["rmse_m"] == pytest.approx(single["rmse_m"], abs=0.02)


@pytest.mark.parametrize("fault,scenario,overrides,kind", [
    ("pose loss", "pose_dropout", None, "pose_stale"),
    ("link loss", "link_blackout", None, None),
    ("geofence", "PUSH_UP", {"guard": {"geofence_min_ned_m": [-3.0, -3.0, -1.45]}}, "geofence"),
])
def test_a_fault_on_one_vehicle_lands_all_three(tmp_path, fault, scenario, overrides, kind):
    scenario = push_scenario(tmp_path, (0.0, 0.0, -3.0)) if scenario == "PUSH_UP" else scenario
    bravo = {"scenario": scenario, **({"overrides": overrides} if overrides else {})}
    path = fleet_file(tmp_path, name="faulty", vehicles={"bravo": bravo})
    s = run_fleet_sim(load_fleet(path), duration_s=8.0, run_root=tmp_path)
    assert s["outcome"] == "aborted" and s["aborted_by"] == "bravo", (fault, s["abort_reason"])
    _all_landed(s)
    v = s["vehicles"]
    if kind is not None:
        assert v["bravo"]["abort_reason"].startswith(kind), v["bravo"]["abort_reason"]
    for name in ("alpha", "charlie"):
        assert v[name]["outcome"] == "aborted"
        assert v[name]["abort_reason"].startswith("fleet_abort: bravo: "), v[name]["abort_reason"]
    assert s["min_separation_m"] > s["guard_separation_m"]


def test_a_plan_that_breaks_the_separation_is_refused_before_anything_runs(tmp_path, capsys):
    # bravo's ground point 0.3 m from alpha's: the take-offs start closer than 0.5 m
    path = fleet_file(tmp_path, name="too_close", vehicles={"bravo": {"origin_room_ned_m": [1.8, 0.3, 0.0]}})
    runs = tmp_path / "runs"
    code = main(["fleet", "sim", "--fleet", str(path), "--log-root", str(runs), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert "refused before anything arms" in err and "alpha and bravo" in err and "min_separation_m" in err
    assert "Traceback" not in err and not runs.exists()
    assert main(["fleet", "plan", "--fleet", str(path)]) == 2


def test_a_predicted_breach_holds_and_lands_the_pair_and_the_fleet(tmp_path):
    """crossing3's plan keeps 0.80 m; with the guard at 0.78 m the vehicles' own tracking errors breach it."""
    path = fleet_file(tmp_path, "crossing3", name="tight", min_separation_m=0.78, guard_separation_m=0.78)
    s = run_fleet_sim(load_fleet(path), duration_s=8.0, run_root=tmp_path)
    assert s["breach"] is not None and s["outcome"] == "aborted"
    _all_landed(s)
    a, b = s["breach"]["pair"]
    assert s["breach"]["predicted_m"] < 0.78
    for name, v in s["vehicles"].items():
        want = "separation: " if name in (a, b) else "fleet_abort: separation: "
        assert v["abort_reason"].startswith(want), (name, v["abort_reason"])


def test_one_rerun_recording_holds_every_vehicle(tmp_path):
    """``nrd fleet sim --rerun save F.rrd``: one recording, each vehicle under world/NAME (placed at its origin),
    plots/NAME and events/NAME, read back with rerun's own reader."""
    from tests.unit.test_rerun_view import _rows_per_entity

    out = tmp_path / "fleet.rrd"
    code = main(["fleet", "sim", "--fleet", "circle3", "--duration", "2", "--log-root", str(tmp_path / "runs"),
                 "--quiet", "--rerun", "save", str(out)])
    assert code == 0
    rows = _rows_per_entity(out)
    for name in ("alpha", "bravo", "charlie"):
        assert rows.get(f"/world/{name}/vehicle", 0) > 100, sorted(rows)
        assert rows.get(f"/plots/{name}/error", 0) > 10
        assert f"/events/{name}" in rows
