"""The control socket's protocol (nrd.service.protocol): every malformed request is an answer, never a crash."""

import json

import pytest
from hypothesis import given, settings, strategies as st

from nrd.service.protocol import MAX_REQUEST_BYTES, Request, RequestError, encode, parse_request


def test_the_three_commands():
    assert parse_request(b'{"cmd": "status"}') == Request("status")
    assert parse_request(b'{"cmd": "abort"}') == Request("abort")
    r = parse_request(b'{"cmd": "start", "traj": "circle_horizontal", "period_s": 6, "duration_s": 10.5}')
    assert (r.traj, r.period_s, r.duration_s, r.controller) == ("circle_horizontal", 6.0, 10.5, None)


@pytest.mark.parametrize("line, words", [
    (b"status", "not a JSON request"),
    (b"[1, 2]", "a request is a JSON object"),
    (b'{"cmd": "arm"}', "unknown cmd 'arm'"),
    (b'{"cmd": "status", "x": 1}', "takes no arguments"),
    (b'{"cmd": "start", "speed": 3}', "unknown start argument(s) speed"),
    (b'{"cmd": "start", "duration_s": 0}', "duration_s 0 is out of range"),
    (b'{"cmd": "start", "period_s": true}', "period_s True is out of range"),
    (b'{"cmd": "start", "traj": 7}', "give a trajectory name"),
    (b"\xff\xfe", "not a JSON request"),
    (b"x" * (MAX_REQUEST_BYTES + 1), "longer than"),
])
def test_malformed_requests_are_named(line, words):
    with pytest.raises(RequestError, match=None) as exc:
        parse_request(line)
    assert words in str(exc.value)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600) | st.text(max_size=300).map(str.encode)
       | st.dictionaries(st.text(max_size=12), st.one_of(st.none(), st.floats(), st.integers(), st.text(max_size=8)),
                         max_size=5).map(lambda d: json.dumps(d).encode()))
def test_fuzz_parse_is_a_request_or_a_request_error(line):
    try:
        r = parse_request(line)
    except RequestError as exc:
        assert str(exc)
    else:
        assert r.cmd in ("status", "start", "abort")


def test_answers_are_strict_json_one_line():
    out = encode({"ok": True, "x": float("nan"), "y": [float("inf"), 1.5], "z": {"a": float("-inf")}})
    assert out.endswith(b"\n") and out.count(b"\n") == 1
    assert json.loads(out) == {"ok": True, "x": None, "y": [None, 1.5], "z": {"a": None}}
