"""#25 rows 2 and 6 over the link: a real ``nrd fly --connect udpin:127.0.0.1:PORT`` against sitl_mock through the
relay of nrd.bench.attacker (a shared mavlink-router: the forged frames come from the autopilot's own address, with
its ids and the sequence number its stream sends next), one forgery mid-track on the unsigned default link.

Before the fix (nrd at 10455af^, measured with the same cells): row 2's one "disarmed" HEARTBEAT ended the flight as
aborted, disarmed_in_air, summary landed/disarmed false; row 6's three ODOMETRY stamped 1, 2, 3 ms in one datagram
raised autopilot_reboot, one NAV_LAND, nrd exited.  Now both flights complete as if nothing had been sent, and the
forgery leaves its trace (row 2: the disarm suspected, then contradicted; row 6: the dropped out-of-order poses)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from nrd.bench import attacks
from nrd.bench.attacks import CELLS, run_cell

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("key, counter, events", [
    ("r2-single@track-unsigned", None, ["disarm_suspected", "disarm_contradicted"]),
    ("r6-single@track-unsigned", "vehicle_pose_out_of_order", []),
])
def test_one_forgery_from_the_autopilots_address_ends_nothing(tmp_path, monkeypatch, key, counter, events):
    monkeypatch.setattr(attacks, "TRACK_S", 2.0)  # the attack comes 4-5 s after arming: inside a 2 s track
    r = run_cell(CELLS[key], seed=1, work_root=str(tmp_path))
    assert "error" not in r, r.get("error")
    assert r["attack_started"] and r["attacker_sends"] == 1 and r["via"] == "relay"
    assert 0.5 < r["attack_at"]["height_m"] < 2.0 and r["attack_at"]["armed"]  # mid-track, in the air
    s = r["summary"]
    assert s["outcome"] == "completed" and s["abort_reason"] is None and s["guard_events"] == [], s
    assert s["landed"] and s["disarmed"] and r["truth_end"]["on_ground"] and not r["truth_end"]["armed"]
    assert r["safe"], r["why"]
    if counter is not None:
        assert s["link"].get(counter, 0) >= 1, s["link"]
    log = [json.loads(line) for line in (Path(s["log_dir"]) / "events.jsonl").read_text().splitlines()]
    kinds = [e["kind"] for e in log if e["kind"] in ("disarm_suspected", "disarm_contradicted", "disarmed_in_air",
                                                     "autopilot_reboot")]
    assert kinds == events, kinds
