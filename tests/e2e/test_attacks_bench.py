"""nrd bench attacks, one cell end to end (issue #25): a real ``nrd fly --connect udpin:127.0.0.1:PORT`` against an
in-process sitl_mock through the bench's relay, the forged "disarmed" HEARTBEAT of row 2 injected from the
autopilot's own address mid-track on a signed link. The attacker has no key, so nrd must refuse its frame (counted
in summary.json's ``unsigned_rejected``: independent evidence the attack reached nrd) and its replay of the pre-arm
HEARTBEAT (a signature timestamp not newer than the link's), and the bench must judge the cell on the mock's truth."""

from __future__ import annotations

import pytest

from nrd.bench import attacks
from nrd.bench.attacks import CELLS, run_cell

pytestmark = pytest.mark.slow


def test_one_attack_cell_is_flown_delivered_and_judged_on_the_truth(tmp_path, monkeypatch):
    monkeypatch.setattr(attacks, "TRACK_S", 2.0)  # the attack comes 4-5 s after arming: inside a 2 s track
    r = run_cell(CELLS["r2-single@track-signed"], seed=1, work_root=str(tmp_path))
    assert "error" not in r, r.get("error")
    assert r["attack_started"] and r["attacker_sends"] == 1 and r["relay"]["injected"] == 2  # forgery + replay
    assert 0.5 < r["attack_at"]["height_m"] < 2.0 and r["attack_at"]["armed"]  # mid-track, in the air
    link = r["summary"]["link"]
    assert link.get("unsigned_rejected", 0) >= 1, link
    assert r["truth_post"]["t_s"] - r["truth_end"]["t_s"] >= 20.0 - 1e-6  # 20 s of PX4 alone after nrd
    assert r["truth_post"]["on_ground"] and not r["truth_post"]["armed"]
    assert set(r["checks"]) == {"not_commanded", "not_left_armed", "fence_seen", "summary_true"}
    assert r["safe"], r["why"]
    for col in ("attack", "form", "phase", "link", "outcome", "summary_says", "truth", "verdict"):
        assert r[col], col
