"""``nrd bench px4 --quick`` on real PX4, one cell (~40 s): a perturbed PX4 really takes its parameters (read back
from its console, of PX4's own defaults), both plants fly the mission to the end, and the JSON carries both figures.
The bound on the ratio is wide (6 s of tracking, 1 s of RMSE window); the measured fidelity is docs/px4.md's."""

from __future__ import annotations

import json

from .conftest import nrd

CELL = "circle_horizontal_3.14|nr|mass_rate"


def test_bench_px4_quick_one_perturbed_cell(tmp_path):
    r = nrd("bench", "px4", "--quick", "--cells", CELL, "--duration", "6", "--workers", "1", "--json",
            "--out", str(tmp_path / "out"), timeout=150)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout)
    assert res["complete"] and [c["key"] for c in res["cells"]] == [CELL]
    c = res["cells"][0]
    assert c["px4"]["params_reported"] == {"SIH_MASS": {"default": 1.0, "value": 1.15},
                                           "MC_ROLLRATE_K": {"default": 1.0, "value": 0.6},
                                           "MC_PITCHRATE_K": {"default": 1.0, "value": 0.6}}
    for side in ("px4", "sitl_mock"):
        run = c[side]
        assert run["outcome"] == "completed" and run["landed"] and run["disarmed"], (side, run.get("abort_reason"))
        assert run["rmse_m"] > 0.3  # nr keeps a steady height offset under 15 % unmodelled mass (0.57 m in z on both)
    assert 0.8 < c["ratio"] < 1.25, c
    assert (tmp_path / "out" / "results.json").is_file() and (tmp_path / "out" / "px4.md").is_file()
