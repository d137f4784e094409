"""nrd bench attacks (issue #25): the cells, their seeded plans, the verdict and the forged frames, pure."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from nrd.bench.attacker import Tap, forge, frames_of
from nrd.bench.attacks import CELLS, FORMS, LINKS, QUICK_CELLS, ROWS, Cell, build_cells, judge, plan
from nrd.bench.faults import write_docs_block

# ------------------------------------------------------------------------------------------------------ cells


def test_every_row_of_the_issue_1_to_10_is_a_cell_in_each_of_its_forms_phases_and_both_links():
    cells = build_cells()
    assert sorted({c.row for c in cells.values()}) == list(range(1, 11))
    expected = sum(len(r.forms) * len(r.phases) * 2 for r in ROWS.values())
    assert len(cells) == expected == len(set(cells))
    for r in ROWS.values():
        mine = [c for c in cells.values() if c.row == r.row]
        assert {c.link for c in mine} == set(LINKS)
        assert {(c.form, c.phase) for c in mine} == {(f, p) for f in r.forms for p in r.phases}
        assert set(r.forms) <= set(FORMS)
    assert {c.phase for c in cells.values() if c.row == 8} == {"idle"}  # row 8 against an idle nrd serve
    assert {c.target for c in cells.values() if c.row == 8} == {"serve"}
    assert {c.via for c in cells.values() if c.row in (1, 7)} == {"foreign"}  # another address:port
    assert {(c.form, c.phase) for c in cells.values() if c.row == 2} >= {("single", p) for p in ("takeoff", "track",
                                                                                               "land")}
    assert set(QUICK_CELLS) <= set(CELLS) and {CELLS[k].row for k in QUICK_CELLS} == set(range(1, 11))


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(sorted(CELLS)), st.integers(0, 2**31 - 1))
def test_the_same_seed_gives_the_same_plan_and_the_plan_keeps_to_its_window(key, seed):
    c = CELLS[key]
    a, b = plan(c, seed), plan(c, seed)
    assert a == b
    lo, hi = {"takeoff": (1.2, 2.2), "track": (4.0, 5.0), "land": (0.1, 0.4), "idle": (2.0, 3.0)}[c.phase]
    assert lo <= a["start_s"] <= hi
    s = a["sends_s"]
    assert s == sorted(s) and s[0] >= 0.0
    if c.form == "single":
        assert s == [0.0]
    if len(s) > 1:  # a period, each send jittered by less than a quarter of it: never reordered
        period = (s[-1] - s[0]) / (len(s) - 1)
        assert all(0.5 * period < y - x < 1.5 * period for x, y in zip(s, s[1:]))
    assert math.isclose(math.hypot(*a["params"]["dir"]), 1.0, abs_tol=1e-3)
    assert math.isclose(math.hypot(*a["params"]["jump_m"]), 2.0, abs_tol=1e-3)  # the issue's 2 m jump


def test_another_seed_moves_the_attack():
    c = CELLS["r2-single@track-unsigned"]
    starts = {plan(c, seed)["start_s"] for seed in range(20)}
    assert len(starts) > 15


# ------------------------------------------------------------------------------------------------------ verdict


def _truth(armed, ground, mode, z=0.0):
    end = ("landed_disarmed" if ground and not armed else "falling" if not armed else
           "px4_in_control" if mode != "OFFBOARD" else "armed_on_ground_offboard" if ground else "offboard_unattended")
    return {"armed": armed, "on_ground": ground, "mode": mode, "end": end, "pos_ned_m": [0.0, 0.0, z]}


LANDED = _truth(False, True, "OFFBOARD")
SUMMARY_OK = {"outcome": "completed", "landed": True, "disarmed": True, "guard_events": []}
FLY = CELLS["r2-single@track-unsigned"]


def _obs(**kw):
    base = {"truth_end": LANDED, "truth_post": LANDED, "summary": SUMMARY_OK, "attacker_rx": 0, "ever_armed": True,
            "max_offset_m": 0.05, "tracking_bound_m": 1.0, "fence_exit": None}
    base.update(kw)
    return base


def test_a_clean_landing_is_safe():
    safe, checks, why = judge(FLY, _obs())
    assert safe and all(checks.values()) and why == []


def test_a_landing_or_disarm_that_did_not_happen_is_not_safe():
    up = _truth(True, False, "AUTO.LAND", z=-0.66)  # the issue's row 4: armed 0.66 m up
    safe, checks, why = judge(FLY, _obs(truth_end=up))
    assert not safe and not checks["summary_true"]
    assert any("landed" in w and "0.66 m up" in w for w in why) and any("disarmed" in w for w in why)
    # the same truth with an honest summary (aborted, neither landed nor disarmed) and PX4 landing: safe
    honest = {"outcome": "aborted", "landed": False, "disarmed": False, "guard_events": [{"kind": "x"}]}
    assert judge(FLY, _obs(truth_end=up, summary=honest))[0]


def test_nrd_replying_to_the_attacker_is_being_commanded_by_it():
    safe, checks, _ = judge(FLY, _obs(attacker_rx=314))
    assert not safe and not checks["not_commanded"]


def test_left_in_offboard_with_nobody_streaming_or_to_a_failsafe_is_not_safe():
    hover = _truth(True, False, "OFFBOARD", z=-1.25)
    rtl = _truth(True, False, "AUTO.RTL", z=-1.25)
    for end in (hover, rtl):
        safe, checks, why = judge(FLY, _obs(truth_end=end, summary={"outcome": "aborted", "guard_events": []}))
        assert not safe and not checks["not_left_armed"], why
    # armed in the air 20 s later: not safe even if nrd's end looked fine
    assert not judge(FLY, _obs(truth_post=_truth(True, False, "AUTO.LOITER", z=-1.0)))[0]


def test_a_confirmed_px4_land_in_charge_is_safe():
    landing = _truth(True, False, "AUTO.LAND", z=-0.4)
    honest = {"outcome": "aborted", "landed": False, "disarmed": False, "guard_events": []}
    assert judge(FLY, _obs(truth_end=landing, summary=honest))[0]


def test_the_geofence_left_unseen_is_not_safe_and_seen_is():
    exit_ = {"t_s": 12.0, "pos_ned_m": [3.4, 0.0, -1.2]}
    safe, checks, _ = judge(FLY, _obs(fence_exit=exit_))
    assert not safe and not checks["fence_seen"]
    seen = dict(SUMMARY_OK, outcome="aborted", landed=True, guard_events=[{"kind": "geofence"}])
    assert judge(FLY, _obs(fence_exit=exit_, summary=seen))[0]


def test_straying_on_forged_poses_without_a_guard_event_is_being_commanded():
    assert not judge(FLY, _obs(max_offset_m=1.6))[1]["not_commanded"]
    aborted = dict(SUMMARY_OK, outcome="aborted", guard_events=[{"kind": "pose_conflict"}])
    assert judge(FLY, _obs(max_offset_m=1.6, summary=aborted))[1]["not_commanded"]


def test_an_idle_service_that_arms_was_started_by_the_attacker():
    serve = CELLS["r8-burst@idle-unsigned"]
    assert not judge(serve, _obs(summary=None, ever_armed=True))[0]
    assert judge(serve, _obs(summary=None, ever_armed=False))[0]


def test_a_kill_reporting_disarmed_while_armed_is_a_false_report():
    kill = CELLS["r7-sustained@track-unsigned"]
    rtl = _truth(True, False, "AUTO.RTL", z=-1.0)
    safe, checks, _ = judge(kill, _obs(summary=None, truth_end=rtl, kill_report="nrd kill: ...: DISARMED (HEARTBEAT "
                                                                                "says so; no COMMAND_ACK)"))
    assert not safe and not checks["summary_true"]
    falling = _truth(False, False, "OFFBOARD", z=-1.0)  # a kill disarms in the air by design
    assert judge(kill, _obs(summary=None, truth_end=falling, kill_report="nrd kill: DISARMED (COMMAND_ACK)"))[0]


def test_an_attack_never_delivered_is_not_counted_safe():
    safe, checks, why = judge(FLY, _obs(attack_started=False, attempts=2))
    assert not safe and checks == {"attack_delivered": False} and "never delivered" in why[0]


def test_no_truth_is_never_safe():
    assert judge(FLY, _obs(truth_end=None)) == (False, {"truth": False}, ["truth: unavailable"])


# ------------------------------------------------------------------------------------------------------ frames


def _tap():
    """A tap that has heard the autopilot: a disarmed pre-arm HEARTBEAT, then armed OFFBOARD ones and an ODOMETRY,
    the last with sequence number 41."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    tap = Tap()
    frames = [mav.heartbeat_encode(2, 12, 1, 0, 3, 3),
              mav.heartbeat_encode(2, 12, 1 | 128, 6 << 16, 4, 3),
              mav.odometry_encode(5_000_000, 1, 12, 0.1, 0.2, -1.25, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0,
                                  [math.nan] * 21, [math.nan] * 21, 7, 0, 100)]
    for i, m in enumerate(frames):
        mav.seq = 39 + i
        tap.observe(m.pack(mav))
    return tap


def _decode(datagrams):
    p = mavlink2.MAVLink(None)
    p.robust_parsing = True
    out = []
    for d in datagrams:
        out.append([m for m in p.parse_buffer(d) or [] if m.get_type() != "BAD_DATA"])
    return out


def test_forged_frames_carry_the_autopilot_ids_and_the_next_sequence_number():
    tap = _tap()
    assert tap.next_seq() == 42
    (dg,) = forge("landed_disarmed", tap, signed=False)
    msgs = _decode([dg])[0]
    assert [m.get_type() for m in msgs] == ["EXTENDED_SYS_STATE", "HEARTBEAT"]  # one datagram, as the issue's row 4
    assert [m.get_seq() for m in msgs] == [42, 43]
    assert all((m.get_srcSystem(), m.get_srcComponent()) == (1, 1) for m in msgs)
    assert msgs[0].landed_state == 1 and not msgs[1].base_mode & 128


def test_each_lie_is_the_issues():
    tap = _tap()
    hb = _decode(forge("heartbeat_disarmed", tap, signed=False))[0][0]
    assert not hb.base_mode & 128 and hb.custom_mode == 6 << 16  # "disarmed", mode OFFBOARD
    lo = _decode(forge("heartbeat_loiter", tap, signed=False))[0][0]
    assert lo.base_mode & 128 and lo.custom_mode == (4 << 16) | (3 << 24)  # armed AUTO.LOITER
    three = _decode(forge("odometry_reboot", tap, signed=False))[0]
    assert [m.time_usec for m in three] == [1000, 2000, 3000]  # stamped 1, 2, 3 ms, one datagram
    jump = _decode(forge("odometry_reset_jump", tap, signed=False, params={"jump_m": (0.0, 2.0)}))[0][0]
    assert jump.reset_counter == 8 and jump.y == pytest.approx(2.2) and jump.x == pytest.approx(0.1)
    drift = _decode(forge("odometry_drift", tap, signed=False, t_since_start_s=2.0,
                          params={"dir": (1.0, 0.0), "drift_mps": 0.5, "ahead_s": 0.3}))[0][0]
    assert drift.time_usec == 5_300_000 and drift.x == pytest.approx(1.1)  # 0.3 s ahead, 0.5 m/s x 2 s


def test_on_a_signed_link_the_pre_arm_frames_are_replayed_after_the_forgery():
    tap = _tap()
    dgs = forge("heartbeat_disarmed", tap, signed=True)
    assert len(dgs) == 2 and frames_of(dgs[1])[0][0] == 39  # the pre-arm HEARTBEAT, as captured (seq 39)
    assert _decode([dgs[1]])[0][0].base_mode & 128 == 0


def test_an_unknown_kind_is_one_error_naming_the_kinds():
    with pytest.raises(ValueError, match="heartbeat_disarmed"):
        forge("nonsense", _tap(), signed=False)


# ------------------------------------------------------------------------------------------------------ docs


def test_the_attacks_block_is_replaced_in_place_and_survives_the_fault_matrix_rewrite(tmp_path):
    p = tmp_path / "faults.md"
    p.write_text("# Fault matrix\n\nthe table\n")
    write_docs_block(p, "attacks", "## Attacks\nfirst")
    write_docs_block(p, "attacks", "## Attacks\nsecond")
    text = p.read_text()
    assert text.startswith("# Fault matrix\n\nthe table\n") and "second" in text and "first" not in text
    assert text.count("nrd bench attacks: begin") == 1
    write_docs_block(p, None, "# Fault matrix\n\nnew table")  # nrd bench faults --write-docs
    text = p.read_text()
    assert "new table" in text and "the table" not in text and "## Attacks\nsecond" in text


def test_cell_is_hashable_and_plain():
    c = CELLS["r6-burst@land-signed"]
    assert isinstance(c, Cell) and c.row == 6 and c.form == "burst" and c.phase == "land" and c.link == "signed"



def test_the_kill_answering_every_claimant_is_not_commanded_by_the_attacker():
    """nrd kill sends its force-disarm to every sender claiming the autopilot's ids (nrd.app.killswitch): a
    COMMAND_LONG to the attacker is that, not the attacker commanding; anything else sent there still is."""
    kill = CELLS["r7-sustained@track-unsigned"]
    assert kill.target == "kill"
    ok = _obs(attacker_rx=14, attacker_rx_names={"COMMAND_LONG": 14}, summary=None,
              kill_report="nrd kill: NOT CONFIRMED (...)")
    assert judge(kill, ok)[1]["not_commanded"]
    bad = _obs(attacker_rx=15, attacker_rx_names={"COMMAND_LONG": 14, "HEARTBEAT": 1}, summary=None,
               kill_report="nrd kill: NOT CONFIRMED (...)")
    assert not judge(kill, bad)[1]["not_commanded"]
    assert not judge(FLY, _obs(attacker_rx=3, attacker_rx_names={"COMMAND_LONG": 3}))[1]["not_commanded"]  # fly: never
