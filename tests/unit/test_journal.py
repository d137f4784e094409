"""The journal native protocol: datagrams received on a real AF_UNIX socket and decoded by a parser
written here from the protocol description (text ``NAME=value\\n``; binary ``NAME\\n`` + u64 LE length +
value + ``\\n``), field names made valid, oversized entries cut not dropped, nrd events mapped to fields and
priorities, off without JOURNAL_STREAM."""

from __future__ import annotations

import math
import re
import socket
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.service.journal import (MAX_DATAGRAM_BYTES, PRIORITY, JournalWriter, encode_fields, event_fields,
                                 event_priority, field_name)

VALID_NAME = re.compile(r"[A-Z][A-Z0-9_]{0,63}")


def parse(data: bytes) -> list[tuple[str, bytes]]:
    """Decode a native-protocol datagram into (name, value) pairs, in order."""
    out, i = [], 0
    while i < len(data):
        j = data.index(b"\n", i)
        line = data[i:j]
        if b"=" in line:
            name, value = line.split(b"=", 1)
            i = j + 1
        else:
            name = line
            size = int.from_bytes(data[j + 1:j + 9], "little")
            value = data[j + 9:j + 9 + size]
            assert len(value) == size and data[j + 9 + size:j + 10 + size] == b"\n", "bad binary field"
            i = j + 10 + size
        out.append((name.decode("ascii"), value))
    return out


def parse_dict(data: bytes) -> dict[str, str]:
    pairs = parse(data)
    assert len({k for k, _ in pairs}) == len(pairs), "duplicate field"
    return {k: v.decode("utf-8") for k, v in pairs}


@pytest.fixture
def journal_socket(tmp_path):
    base = tmp_path if len(str(tmp_path)) < 80 else Path(tempfile.mkdtemp(prefix="nrd-j-"))
    path = base / "journal.sock"
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(str(path))
    rx.settimeout(2.0)
    yield str(path), rx
    rx.close()
    path.unlink(missing_ok=True)


def test_an_entry_arrives_with_its_fields(journal_socket):
    path, rx = journal_socket
    w = JournalWriter(path, identifier="nrd-test", env={"JOURNAL_STREAM": "8:1234"})
    assert w.enabled
    assert w.send("armed\nand flying", priority=PRIORITY["warning"], traj="lemniscate", rmse_m=0.1 + 0.2,
                  count=3, note="two\nlines") is True
    data = rx.recv(1 << 20)
    fields = parse_dict(data)
    assert fields == {"MESSAGE": "armed\nand flying", "PRIORITY": "4", "SYSLOG_IDENTIFIER": "nrd-test",
                      "TRAJ": "lemniscate", "RMSE_M": "0.30000000000000004", "COUNT": "3", "NOTE": "two\nlines"}
    # the multi-line values went in the binary form, the others as text
    assert b"MESSAGE\n" + (16).to_bytes(8, "little") + b"armed\nand flying\n" in data
    assert b"TRAJ=lemniscate\n" in data
    assert w.sent == 1 and w.errors == 0
    w.close()
    w.close()


def test_numpy_float_is_sent_by_its_value():
    assert parse_dict(encode_fields({"x": np.float64(1.25), "y": float("nan")})) == {"X": "1.25", "Y": "nan"}


def test_field_names_are_made_valid():
    assert field_name("traj") == "TRAJ"
    assert field_name("rmse-m.x") == "RMSE_M_X"
    assert field_name("2d") == "NRD_2D"
    assert field_name("_PID") == "NRD__PID"  # never a trusted field
    assert field_name("") == "NRD_"
    assert field_name("höhe") == "H_HE"
    assert field_name("a" * 100) == "A" * 64
    assert field_name("MESSAGE") == "MESSAGE"
    assert [k for k, _ in parse(encode_fields({"_source_realtime": "1", "9x": "2", "ok": "3"}))] \
        == ["NRD__SOURCE_REALTIME", "NRD_9X", "OK"]


@settings(max_examples=300)
@given(st.text(max_size=200))
def test_any_name_becomes_a_valid_untrusted_one(name):
    assert VALID_NAME.fullmatch(field_name(name))


@settings(max_examples=300)
@given(st.dictionaries(st.from_regex(VALID_NAME, fullmatch=True),
                       st.text(alphabet=st.characters(blacklist_categories=("Cs",)) | st.sampled_from("\n=\0"),
                               max_size=300),
                       max_size=12))
def test_any_text_fields_round_trip(fields):
    assert parse_dict(encode_fields(fields)) == fields


def test_an_oversized_entry_is_cut_in_message_not_dropped(journal_socket):
    path, rx = journal_socket
    w = JournalWriter(path, env={"JOURNAL_STREAM": "1:2"})
    message = "ü" * 150_000 + "\nend"  # 300 kB
    assert w.send(message, phase="track") is True
    data = rx.recv(1 << 20)
    assert len(data) <= MAX_DATAGRAM_BYTES
    fields = parse_dict(data)  # strict UTF-8: no half character
    assert fields["PHASE"] == "track" and fields["PRIORITY"] == "6" and fields["SYSLOG_IDENTIFIER"] == "nrd"
    assert message.startswith(fields["MESSAGE"]) and len(fields["MESSAGE"]) > 90_000
    assert int(fields["NRD_TRUNCATED"]) > MAX_DATAGRAM_BYTES


def test_oversized_other_fields_are_cut_too():
    from nrd.service.journal import _fit

    data = _fit({"MESSAGE": b"short", "BLOB": b"x" * 500_000})
    fields = parse_dict(data)
    assert len(data) <= MAX_DATAGRAM_BYTES and fields["MESSAGE"] == "" and set(fields["BLOB"]) == {"x"}


@pytest.mark.parametrize("env, exists, expected", [({}, True, False), ({"JOURNAL_STREAM": ""}, True, False),
                                                    ({"JOURNAL_STREAM": "8:99"}, False, False),
                                                    ({"JOURNAL_STREAM": "8:99"}, True, True)])
def test_enabled_only_under_systemd_with_a_journal_socket(journal_socket, tmp_path, env, exists, expected):
    path, rx = journal_socket
    w = JournalWriter(path if exists else str(tmp_path / "no-such.sock"), env=env)
    assert w.enabled is expected
    if not expected:
        assert w.send("hello") is False and w.sent == 0 and w.errors == 0


def test_explicit_enabled_wins_and_failures_are_counted(tmp_path):
    w = JournalWriter(str(tmp_path / "gone.sock"), env={}, enabled=True)
    assert w.send("nobody listens") is False
    assert w.send("still nobody", priority=99, x=object()) is False
    assert (w.sent, w.errors) == (0, 2)
    assert JournalWriter(str(tmp_path / "x"), env={"JOURNAL_STREAM": "1:1"}, enabled=False).send("m") is False


def test_priority_is_clamped_or_named(journal_socket):
    path, rx = journal_socket
    w = JournalWriter(path, env={"JOURNAL_STREAM": "1:1"})
    got = []
    for p in (99, -3, "crit", "nonsense", 3):
        assert w.send("m", priority=p)
        got.append(parse_dict(rx.recv(65536))["PRIORITY"])
    assert got == ["7", "0", "2", "6", "3"]


def test_event_fields_and_priority():
    f = event_fields("guard", {"t": 12.5, "kind": "geofence", "reason": "x > 10 m", "action": "force_disarm",
                               "limits": {"x": [-10, 10]}, "tags": ["a", "b"], "ok": True, "none": None,
                               "n": np.int64(4), "event": "shadowed"})
    assert f == {"NRD_EVENT": "guard", "NRD_T": "12.5", "NRD_KIND": "geofence", "NRD_REASON": "x > 10 m",
                 "NRD_ACTION": "force_disarm", "NRD_LIMITS": '{"x":[-10,10]}', "NRD_TAGS": '["a","b"]',
                 "NRD_OK": "true", "NRD_NONE": "null", "NRD_N": "4"}
    assert event_fields("phase", {"bad name!": math.inf}) == {"NRD_EVENT": "phase", "NRD_BAD_NAME_": "inf"}
    assert event_priority("guard", {"action": "force_disarm"}) == 2
    assert event_priority("guard", {"action": "hold"}) == 4
    assert event_priority("refused", {}) == 4 and event_priority("error", {}) == 4
    assert event_priority("phase", {"action": "force_disarm"}) == 6
    assert PRIORITY == {"emerg": 0, "alert": 1, "crit": 2, "err": 3, "warning": 4, "notice": 5, "info": 6,
                        "debug": 7}


def test_an_event_goes_out_as_journal_fields(journal_socket):
    path, rx = journal_socket
    w = JournalWriter(path, env={"JOURNAL_STREAM": "1:1"})
    fields = {"kind": "rc", "reason": "switch off", "action": "hold"}
    assert w.send("guard: switch off", priority=event_priority("guard", fields), **event_fields("guard", fields))
    got = parse_dict(rx.recv(65536))
    assert got["NRD_EVENT"] == "guard" and got["NRD_KIND"] == "rc" and got["PRIORITY"] == "4"
