"""Three real PX4 SITL instances side by side (SIH, system ids N + 1) flown as one fleet (circle3_px4): every
vehicle completes, lands and disarms, and the reached separation stays above the fleet's limit."""

from __future__ import annotations

from nrd.bench.px4_sitl import px4_instances
from nrd.fleet.config import load_fleet
from nrd.fleet.runner import run_fleet_fly


def test_three_px4_instances_fly_the_circle_formation(tmp_path):
    with px4_instances(3, tmp_path) as px4s:
        links = {v: (p.connect, p.system_id) for v, p in zip(("alpha", "bravo", "charlie"), px4s)}
        s = run_fleet_fly(load_fleet("circle3_px4", links=links), duration_s=6.0, run_root=tmp_path / "runs")
        consoles = [p.console()[-800:] for p in px4s]
    assert s["outcome"] == "completed", (s["abort_reason"], consoles)
    for name, v in s["vehicles"].items():
        assert v["landed"] is True and v["disarmed"] is True, (name, v)
        assert v["target_system"] == links[name][1]
    assert s["min_separation_m"] >= 0.5
