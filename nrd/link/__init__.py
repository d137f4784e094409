"""MAVLink link layer shared by the nrd daemon and sitl_mock.

* :mod:`.connection` -- connection strings (``udpin:0.0.0.0:14540``, ``/dev/ttyAMA0:921600``, ``pty``);
* :mod:`.codec` -- MAVLink 2 encode/parse with pymavlink, link counters, signing;
* :mod:`.transport` -- asyncio UDP / serial / PTY byte transports (the imperative shell);
* :mod:`.impairment` -- seeded latency/jitter/loss/duplication/reordering/garbage model;
* :mod:`.memory` -- in-memory lockstep link for simulation on a simulated clock.

Everything except :mod:`.transport` is pure: no I/O, no clock, randomness only
from a numpy Generator passed in.
"""

from .codec import CodecCounters, MavCodec, message_class, message_names, signing_timestamp_from_unix
from .connection import DEFAULT_CONNECTION, ConnectionSpec, parse_connection
from .impairment import Impairment, ImpairmentConfig, ImpairmentCounters
from .memory import MemoryEndpoint, MemoryLink
from .transport import (
    PtyTransport,
    ReopenPolicy,
    SerialTransport,
    Transport,
    TransportCounters,
    TransportEvent,
    UdpTransport,
    make_transport,
)

__all__ = [
    "CodecCounters",
    "ConnectionSpec",
    "DEFAULT_CONNECTION",
    "Impairment",
    "ImpairmentConfig",
    "ImpairmentCounters",
    "MavCodec",
    "MemoryEndpoint",
    "MemoryLink",
    "PtyTransport",
    "ReopenPolicy",
    "SerialTransport",
    "Transport",
    "TransportCounters",
    "TransportEvent",
    "UdpTransport",
    "make_transport",
    "message_class",
    "message_names",
    "parse_connection",
    "signing_timestamp_from_unix",
]
