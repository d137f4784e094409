"""The control protocol's fleet requests (nrd.service.protocol): what a coordinator may send, and a clear
RequestError for anything else (a forged or broken request never crashes the service)."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.fleet.formation import PLACEMENT_KEYS, placed_trajectory
from nrd.service.protocol import FLEET_GUARD_KINDS, RequestError, parse_request


def _req(obj) -> bytes:
    return json.dumps(obj).encode()


def test_fleet_requests_parse():
    r = parse_request(_req({"cmd": "fleet_start", "placement": {"trajectory": "circle_horizontal", "phase": 0.5},
                            "duration_s": 10, "controller": "nr"}))
    assert (r.cmd, r.traj, r.duration_s, r.controller) == ("fleet_start", "circle_horizontal", 10.0, "nr")
    assert r.placement == {"trajectory": "circle_horizontal", "phase": 0.5}
    assert parse_request(_req({"cmd": "fleet_track", "t_unix": 1.8e9})).t_unix == 1.8e9
    g = parse_request(_req({"cmd": "fleet_guard", "kind": "separation", "reason": "too close"}))
    assert (g.kind, g.reason) == ("separation", "too close")
    assert parse_request(_req({"cmd": "fleet_release"})).cmd == "fleet_release"
    assert parse_request(_req({"cmd": "fleet_state"})).cmd == "fleet_state"


@pytest.mark.parametrize("obj, words", [
    ({"cmd": "fleet_start"}, "needs a placement"),
    ({"cmd": "fleet_start", "placement": {"phase": 1}}, "trajectory"),
    ({"cmd": "fleet_start", "placement": {"trajectory": "x"}, "extra": 1}, "unknown fleet_start argument"),
    ({"cmd": "fleet_track"}, "t_unix"),
    ({"cmd": "fleet_track", "t_unix": True}, "t_unix"),
    ({"cmd": "fleet_track", "t_unix": -5}, "t_unix"),
    ({"cmd": "fleet_guard", "kind": "kill", "reason": "x"}, "kind"),
    ({"cmd": "fleet_guard", "kind": "fleet_abort", "reason": ""}, "reason"),
    ({"cmd": "fleet_guard", "kind": "fleet_abort", "reason": "x" * 401}, "reason"),
    ({"cmd": "fleet_release", "gate": "arm"}, "unknown fleet_release argument"),
])
def test_bad_fleet_requests_are_refused_with_the_reason(obj, words):
    with pytest.raises(RequestError, match=words):
        parse_request(_req(obj))


_json = st.recursive(st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers() | st.text(max_size=8),
                     lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner,
                                                                                 max_size=3), max_leaves=8)


@settings(max_examples=300, deadline=None)
@given(cmd=st.sampled_from(["fleet_start", "fleet_release", "fleet_track", "fleet_guard", "fleet_state"]),
       body=st.dictionaries(st.sampled_from(["placement", "t_unix", "kind", "reason", "duration_s", "controller",
                                             "gate"]), _json, max_size=4))
def test_any_fleet_request_parses_or_is_a_request_error(cmd, body):
    try:
        r = parse_request(_req({"cmd": cmd, **body}))
    except RequestError:
        return
    assert r.cmd == cmd
    if cmd == "fleet_guard":
        assert r.kind in FLEET_GUARD_KINDS and 0 < len(r.reason) <= 400


def test_a_placement_with_an_unknown_key_is_refused_by_name():
    with pytest.raises(ValueError, match="unknown placement key"):
        placed_trajectory({"trajectory": "circle_horizontal", "nope": 1})
    assert set(PLACEMENT_KEYS) >= {"trajectory", "phase", "origin_room_ned_m"}
