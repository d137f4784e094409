"""Structured log entries for the systemd journal over its native protocol.

The rules implemented (systemd.io/JOURNAL_NATIVE_PROTOCOL, systemd.journal-fields(7)):

* one entry is one datagram on the AF_UNIX socket ``/run/systemd/journal/socket``;
* each field is ``NAME=value\\n``; a value holding a newline is sent in the binary form
  ``NAME\\n`` + its length as a 64-bit little-endian integer + the value + ``\\n``;
* a field name is 1..64 characters of ``A-Z``, ``0-9`` and ``_``, not starting with a digit, and a
  name starting with ``_`` is a trusted field journald sets itself (it drops ours).  Other names
  are made valid: upper-cased, every other character -> ``_``, ``NRD_`` put in front of a leading
  digit or ``_`` (an empty name becomes ``NRD_``), cut at 64;
* ``PRIORITY`` is the syslog(3) level 0 (emerg) .. 7 (debug); ``SYSLOG_IDENTIFIER`` names us.

A datagram is capped at :data:`MAX_DATAGRAM_BYTES` (200 kB, under Linux's default socket send
buffer, 208 KiB): a longer entry has its ``MESSAGE`` cut (then, if still too long, the longest
other values) on a UTF-8 boundary and gets ``NRD_TRUNCATED=<original size in bytes>``, rather than
being lost to EMSGSIZE.  The protocol's other way for big entries (a sealed memfd passed with
SCM_RIGHTS) is not used.  Sending never raises; failures are counted.
"""

from __future__ import annotations

import json
import numbers
import os
import re
import socket
import struct
from typing import Any, Mapping, Optional

from nrd.records.flightlog import json_safe
from nrd.service.dgram import UnixDatagramSender

__all__ = [
    "PRIORITY",
    "MAX_DATAGRAM_BYTES",
    "JournalWriter",
    "encode_fields",
    "event_fields",
    "event_priority",
    "field_name",
]

#: syslog(3) levels, the journal's PRIORITY field
PRIORITY = {"emerg": 0, "alert": 1, "crit": 2, "err": 3, "warning": 4, "notice": 5, "info": 6, "debug": 7}

MAX_DATAGRAM_BYTES = 200_000

_BAD_NAME_CHARS = re.compile(r"[^A-Z0-9_]")
_MAX_NAME = 64


def field_name(name: str) -> str:
    """``name`` as a valid, non-trusted journal field name (rules in the module docstring)."""
    out = _BAD_NAME_CHARS.sub("_", str(name).upper())
    if not out or out[0] == "_" or out[0].isdigit():
        out = "NRD_" + out
    return out[:_MAX_NAME]


def _bytes(value: Any) -> bytes:
    """A field value as bytes: bytes as they are, floats by repr, anything else by str(), UTF-8."""
    if isinstance(value, (bytes, bytearray, memoryview)):
        return bytes(value)
    if isinstance(value, float):
        value = repr(float(value))  # float(): a numpy float's repr is "np.float64(...)"
    text = value if isinstance(value, str) else str(value)
    try:
        return text.encode("utf-8", "surrogateescape")  # undecodable file-name bytes come back as they were
    except UnicodeEncodeError:
        return text.encode("utf-8", "replace")


def _field(name: str, value: bytes) -> bytes:
    key = name.encode("ascii")
    if b"\n" in value:
        return key + b"\n" + struct.pack("<Q", len(value)) + value + b"\n"
    return key + b"=" + value + b"\n"


def _encode(fields: Mapping[str, bytes]) -> bytes:
    return b"".join(_field(k, v) for k, v in fields.items())


def encode_fields(fields: Mapping[str, object]) -> bytes:
    """The datagram for ``fields`` (names made valid, values as in :meth:`JournalWriter.send`)."""
    return _encode({field_name(k): _bytes(v) for k, v in fields.items()})


def _prefix(data: bytes, size: int) -> bytes:
    """The first ``size`` bytes of ``data`` (>= 0), backed off so no UTF-8 character is split."""
    if size >= len(data):
        return data
    end = max(size, 0)
    while end > 0 and (data[end] & 0xC0) == 0x80:
        end -= 1
    return data[:end]


def _fit(fields: dict[str, bytes], limit: int = MAX_DATAGRAM_BYTES) -> bytes:
    """The datagram for ``fields``, cut to ``limit`` bytes as the module docstring says."""
    payload = _encode(fields)
    if len(payload) <= limit:
        return payload
    fields = dict(fields)
    fields["NRD_TRUNCATED"] = str(len(payload)).encode()
    order = ["MESSAGE"] if "MESSAGE" in fields else []
    order += sorted((k for k in fields if k != "MESSAGE"), key=lambda k: -len(fields[k]))
    for key in order:
        over = len(_encode(fields)) - limit
        if over <= 0:
            break
        fields[key] = _prefix(fields[key], len(fields[key]) - over)
    return _encode(fields)


def _event_value(value: Any) -> str:
    """An events.jsonl value as journal text: strings as they are, containers as JSON, scalars as JSON does."""
    if isinstance(value, str):
        return value
    if value is None or isinstance(value, bool):
        return json.dumps(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    safe = json_safe(value)
    if isinstance(safe, str):
        return safe
    return json.dumps(safe, allow_nan=False, ensure_ascii=False, separators=(",", ":"))


def event_fields(kind: str, fields: Mapping[str, object]) -> dict[str, str]:
    """An nrd event (events.jsonl ``kind`` + fields) as journal fields.

    ``{"NRD_EVENT": kind, "NRD_<NAME>": value, ...}``: names through :func:`field_name`,
    strings as they are, nested dicts and lists as compact JSON, numbers as in events.jsonl
    (floats by repr, NaN as ``nan``).  ``NRD_EVENT`` is always ``kind``, also if a field is named
    ``event``.
    """
    out = {field_name("NRD_" + str(name)): _event_value(value) for name, value in fields.items()}
    out["NRD_EVENT"] = str(kind)
    return out


def event_priority(kind: str, fields: Mapping[str, object]) -> int:
    """The PRIORITY of an nrd event: a guard that force-disarms -> crit (2); guard, refused, error, abort and the
    service's refusals (start_refused, refusing), a disarm in the air -> warning (4); else info (6)."""
    if kind == "guard" and fields.get("action") == "force_disarm":
        return PRIORITY["crit"]
    if kind in ("guard", "refused", "error", "abort", "start_refused", "refusing", "disarmed_in_air"):
        return PRIORITY["warning"]
    return PRIORITY["info"]


def _priority(priority: Any) -> int:
    if isinstance(priority, str):
        return PRIORITY.get(priority.lower(), PRIORITY["info"])
    try:
        return min(7, max(0, int(priority)))
    except (TypeError, ValueError, OverflowError):
        return PRIORITY["info"]


class JournalWriter(UnixDatagramSender):
    """Entries sent to journald's native socket; see the module docstring.

    ``enabled=None``: on iff ``env`` (default ``os.environ``) has ``JOURNAL_STREAM`` (systemd
    connected our stderr to the journal, systemd.exec(7)) and ``socket_path`` exists.  The
    socket (AF_UNIX, SOCK_DGRAM, non-blocking) is opened at the first send.  ``sent`` and
    ``errors`` count datagrams sent and sends that failed.
    """

    def __init__(self, socket_path: str = "/run/systemd/journal/socket", *, identifier: str = "nrd",
                 env: Optional[Mapping[str, str]] = None, enabled: Optional[bool] = None):
        env = os.environ if env is None else env
        self.socket_path = socket_path
        self.identifier = identifier
        if enabled is None:
            enabled = bool(env.get("JOURNAL_STREAM")) and os.path.exists(socket_path)
        self.enabled: bool = bool(enabled)
        self.errors: int = 0
        self.sent: int = 0
        self._sock: Optional[socket.socket] = None

    def send(self, message: str, priority: int = PRIORITY["info"], **fields: object) -> bool:
        """Send one entry: ``MESSAGE``, ``PRIORITY``, ``SYSLOG_IDENTIFIER``, then ``fields``
        (a field of the same name replaces these).  True iff the datagram was sent."""
        if not self.enabled:
            return False
        try:
            entry = {"MESSAGE": _bytes(message), "PRIORITY": str(_priority(priority)).encode(),
                     "SYSLOG_IDENTIFIER": _bytes(self.identifier)}
            entry.update({field_name(k): _bytes(v) for k, v in fields.items()})
            payload = _fit(entry)
            self._socket().sendto(payload, self.socket_path)
        except Exception:  # OSError, or a value whose str() raises: logging must never take the service down
            self.errors += 1
            return False
        self.sent += 1
        return True

