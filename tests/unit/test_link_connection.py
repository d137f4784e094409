"""Connection strings: accepted forms, canonical round trip, errors are ValueError with examples."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.link.connection import DEFAULT_CONNECTION, EXAMPLES, STANDARD_BAUDS, ConnectionSpec, parse_connection


@pytest.mark.parametrize(
    "text, expected",
    [
        ("udpin:0.0.0.0:14540", ConnectionSpec("udpin", host="0.0.0.0", port=14540)),
        ("udp:127.0.0.1:14540", ConnectionSpec("udpin", host="127.0.0.1", port=14540)),
        ("UDP:localhost:0", ConnectionSpec("udpin", host="localhost", port=0)),
        ("udpout:127.0.0.1:14580", ConnectionSpec("udpout", host="127.0.0.1", port=14580)),
        ("udpout:px4-sitl.local:14580", ConnectionSpec("udpout", host="px4-sitl.local", port=14580)),
        ("/dev/ttyAMA0:921600", ConnectionSpec("serial", device="/dev/ttyAMA0", baud=921600)),
        ("/dev/ttyUSB0,57600", ConnectionSpec("serial", device="/dev/ttyUSB0", baud=57600)),
        (
            "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0-port0:115200",
            ConnectionSpec("serial", device="/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0-port0", baud=115200),
        ),
        ("pty", ConnectionSpec("pty")),
        ("  PTY \n", ConnectionSpec("pty")),
    ],
)
def test_accepted_forms(text, expected):
    assert parse_connection(text) == expected


def test_default_is_px4_sitl_offboard_port():
    spec = parse_connection(DEFAULT_CONNECTION)
    assert (spec.kind, spec.host, spec.port) == ("udpin", "0.0.0.0", 14540)


def test_examples_in_error_messages_are_valid():
    for text in EXAMPLES:
        parse_connection(text)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("", "empty"),
        ("udpin:0.0.0.0", "HOST:PORT"),
        ("udpin:0.0.0.0:", "not a decimal"),
        ("udpin:0.0.0.0:-1", "not a decimal"),
        ("udpin:0.0.0.0:65536", "out of range"),
        ("udpout:127.0.0.1:0", "out of range 1..65535"),
        ("udpin::14540", "host is empty"),
        ("udpin:256.0.0.1:14540", "IPv4"),
        ("udpin:1.2.3:14540", "IPv4"),
        ("udpin:[::1]:14540", "IPv6 is not supported"),
        ("udpin:bad_host:14540", "host name"),
        ("udpin:0.0.0.0:1４540", "not a decimal"),  # non-ASCII digit
        ("/dev/ttyUSB0", "needs a baud"),
        ("/dev/ttyUSB0:12345", "not a standard rate"),
        ("/dev/ttyUSB0:fast", "not a decimal"),
        ("/:57600", "empty"),
        ("/dev/tty USB0:57600", "whitespace"),
        ("ttyUSB0:57600", "expected"),
        ("tcp:127.0.0.1:5760", "not supported"),
        ("serial", "expected"),
    ],
)
def test_errors_name_the_problem_and_show_examples(text, fragment):
    with pytest.raises(ValueError) as info:
        parse_connection(text)
    msg = str(info.value)
    assert fragment in msg
    assert "udpin:0.0.0.0:14540" in msg and "/dev/ttyUSB0,57600" in msg


def test_non_string_is_value_error():
    with pytest.raises(ValueError):
        parse_connection(14540)  # type: ignore[arg-type]


def test_direct_construction_is_validated():
    with pytest.raises(ValueError, match="port"):
        ConnectionSpec("udpin", host="0.0.0.0", port=70000)
    with pytest.raises(ValueError, match="baud"):
        ConnectionSpec("serial", device="/dev/ttyS0", baud=1234)
    with pytest.raises(ValueError, match="no host"):
        ConnectionSpec("pty", host="x")
    with pytest.raises(ValueError, match="unknown kind"):
        ConnectionSpec("tcp")  # type: ignore[arg-type]


# ------------------------------------------------------------------ properties
_label = st.from_regex(r"[a-z0-9]([a-z0-9-]{0,10}[a-z0-9])?", fullmatch=True)
_hostname = st.lists(_label, min_size=1, max_size=4).map(".".join).filter(lambda h: not h.replace(".", "").isdigit())
_ipv4 = st.tuples(*[st.integers(0, 255)] * 4).map(lambda t: ".".join(map(str, t)))
_device = st.from_regex(r"/[A-Za-z0-9_./:+@-]{1,40}", fullmatch=True)

_specs = st.one_of(
    st.builds(lambda h, p: ConnectionSpec("udpin", host=h, port=p), st.one_of(_ipv4, _hostname), st.integers(0, 65535)),
    st.builds(lambda h, p: ConnectionSpec("udpout", host=h, port=p), st.one_of(_ipv4, _hostname), st.integers(1, 65535)),
    st.builds(lambda d, b: ConnectionSpec("serial", device=d, baud=b), _device, st.sampled_from(STANDARD_BAUDS)),
    st.just(ConnectionSpec("pty")),
)


@settings(max_examples=300, deadline=None)
@given(_specs)
def test_format_parse_round_trip(spec):
    assert parse_connection(spec.format()) == spec
    assert str(spec) == spec.format()


@settings(max_examples=200, deadline=None)
@given(_specs, st.sampled_from([",", ":"]))
def test_serial_separator_alias(spec, sep):
    if spec.kind != "serial":
        return
    assert parse_connection(f"{spec.device}{sep}{spec.baud}") == spec


_fragments = st.sampled_from(["udpin:", "udpout:", "udp:", "/dev/tty", ":", ",", "0", "14540", "921600", "pty", ".", "[", "]", " "])


@settings(max_examples=500, deadline=None)
@given(st.one_of(st.text(max_size=60), st.lists(st.one_of(_fragments, st.text(max_size=4)), max_size=8).map("".join)))
def test_garbage_only_raises_value_error(text):
    try:
        spec = parse_connection(text)
    except ValueError:
        return
    # anything accepted is a valid spec that round-trips
    assert parse_connection(spec.format()) == spec
