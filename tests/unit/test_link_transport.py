"""Transport pieces that need no socket or device: backoff policy, dispatch, termios rates, states."""

from __future__ import annotations

import termios

import pytest

from nrd.core.config import ConfigError, from_mapping
from nrd.link.connection import STANDARD_BAUDS, parse_connection
from nrd.link.transport import (
    PtyTransport,
    ReopenPolicy,
    SerialTransport,
    UdpTransport,
    make_transport,
    termios_speed,
)


def test_backoff_is_exponential_and_capped():
    p = ReopenPolicy(initial_s=0.1, factor=2.0, max_s=1.0)
    assert [p.delay(k) for k in range(1, 7)] == pytest.approx([0.1, 0.2, 0.4, 0.8, 1.0, 1.0])
    assert ReopenPolicy(initial_s=0.5, factor=1.0, max_s=5.0).delay(10) == 0.5


def test_backoff_policy_validated():
    with pytest.raises(ConfigError, match="ReopenPolicy.initial_s"):
        ReopenPolicy(initial_s=0.0)
    with pytest.raises(ConfigError, match="factor"):
        ReopenPolicy(factor=0.5)
    with pytest.raises(ConfigError, match="link.reopen.max_attempts"):
        from_mapping(ReopenPolicy, {"max_attempts": -1}, prefix="link.reopen")
    assert from_mapping(ReopenPolicy, {"initial_s": 0.2}).initial_s == 0.2


def test_every_standard_baud_maps_to_a_termios_constant():
    for baud in STANDARD_BAUDS:
        if hasattr(termios, f"B{baud}"):
            assert termios_speed(baud) == getattr(termios, f"B{baud}")
    assert termios_speed(921600) == termios.B921600
    with pytest.raises(ValueError, match="not supported"):
        termios_speed(12345)


def test_make_transport_dispatch():
    t = make_transport("udpin:0.0.0.0:14540")
    assert isinstance(t, UdpTransport) and t.kind == "udpin" and (t.host, t.port) == ("0.0.0.0", 14540)
    t = make_transport(parse_connection("udpout:127.0.0.1:14580"))
    assert isinstance(t, UdpTransport) and t.kind == "udpout"
    t = make_transport("/dev/ttyUSB0,57600")
    assert isinstance(t, SerialTransport) and (t.device, t.baud) == ("/dev/ttyUSB0", 57600)
    assert isinstance(make_transport("pty"), PtyTransport)
    with pytest.raises(ValueError, match="Valid examples"):
        make_transport("udpin:nowhere")
    with pytest.raises(ValueError, match="mode"):
        UdpTransport("udpbcast", "0.0.0.0", 1)


def test_unopened_transports_drop_and_count():
    for t in (make_transport("udpin:0.0.0.0:0", lambda d, ts: None), make_transport("/dev/null:9600", lambda d, ts: None),
              PtyTransport(lambda d, ts: None)):
        assert t.send(b"abc") is False
        assert (t.counters.tx_dropped_chunks, t.counters.tx_dropped_bytes, t.counters.tx_bytes) == (1, 3, 0)
        assert not t.is_open
        t.close()
        t.close()  # idempotent
        assert t.closed


def test_callback_mode_has_no_iterator():
    with pytest.raises(TypeError, match="on_bytes"):
        aiter(make_transport("udpin:0.0.0.0:0", lambda d, ts: None))
