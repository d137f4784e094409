"""Real PX4 SITL instances side by side (SIH, system ids N + 1) flown as one fleet (circle3_px4's first two
vehicles): every vehicle completes, lands and disarms, and the reached separation stays above the fleet's limit.

Two instances here, three in ``nrd bench fleet``: beside the rest of the suite on a 2-core machine, three PX4s
and three daemons once left one ODOMETRY 100.2 ms old (guard.pose_timeout_s 0.1: pose_stale, every vehicle
landed); the guard's bound is kept, the load made lighter."""

from __future__ import annotations

import yaml

from nrd.bench.px4_sitl import px4_instances
from nrd.fleet.config import FLEETS_DIR, load_fleet
from nrd.fleet.runner import run_fleet_fly


def test_px4_instances_fly_the_circle_formation(tmp_path):
    data = yaml.safe_load((FLEETS_DIR / "circle3_px4.yaml").read_text())
    data["name"], data["vehicles"] = "circle2_px4", data["vehicles"][:2]
    path = tmp_path / "circle2_px4.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with px4_instances(2, tmp_path) as px4s:
        links = {v: (p.connect, p.system_id) for v, p in zip(("alpha", "bravo"), px4s)}
        s = run_fleet_fly(load_fleet(path, links=links), duration_s=6.0, run_root=tmp_path / "runs")
        consoles = [p.console()[-800:] for p in px4s]
    assert s["outcome"] == "completed", (s["abort_reason"], consoles)
    for name, v in s["vehicles"].items():
        assert v["landed"] is True and v["disarmed"] is True, (name, v)
        assert v["target_system"] == links[name][1]
    assert s["min_separation_m"] >= 0.5
