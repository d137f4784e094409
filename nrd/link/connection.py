"""Connection strings (pymavlink style) parsed into a frozen :class:`ConnectionSpec`.

Accepted forms (scheme case-insensitive):

* ``udpin:HOST:PORT`` -- listen on HOST:PORT and reply to the last sender.  PX4
  SITL's offboard-API link sends from UDP 14580 to 14540, so the companion
  default is ``udpin:0.0.0.0:14540`` (:data:`DEFAULT_CONNECTION`).  PORT 0 binds
  an ephemeral port (tests).
* ``udp:HOST:PORT`` -- alias of ``udpin`` (pymavlink's meaning).
* ``udpout:HOST:PORT`` -- send to HOST:PORT from an ephemeral local port.
* ``DEVICE:BAUD`` or ``DEVICE,BAUD`` -- serial port; DEVICE is an absolute path
  (``/dev/ttyAMA0``, ``/dev/serial/by-id/...``; the baud follows the *last*
  ``:``/``,`` so by-path names containing ``:`` work); BAUD must be one of the
  standard termios rates :data:`STANDARD_BAUDS`.
* ``pty`` -- create a pseudo-terminal pair and serve its master end; the slave
  path is then opened by the other side as a serial device (tests, sitl_mock).

HOST is a dotted-quad IPv4 address or an RFC 1123 host name (IPv6 is not
supported).  :meth:`ConnectionSpec.format` writes the canonical form, and
``parse_connection(spec.format()) == spec`` for every valid spec.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from typing import Literal, Optional

__all__ = ["ConnectionSpec", "parse_connection", "DEFAULT_CONNECTION", "STANDARD_BAUDS", "EXAMPLES"]

#: Default companion link: PX4 SITL's offboard-API MAVLink instance sends to 14540.
DEFAULT_CONNECTION = "udpin:0.0.0.0:14540"

#: Standard termios rates (POSIX B50..B38400 plus the Linux extensions up to B4000000).
STANDARD_BAUDS: tuple[int, ...] = (
    50, 75, 110, 134, 150, 200, 300, 600, 1200, 1800, 2400, 4800, 9600, 19200, 38400,
    57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1152000, 1500000,
    2000000, 2500000, 3000000, 3500000, 4000000,
)

EXAMPLES = (
    "udpin:0.0.0.0:14540",
    "udp:127.0.0.1:14540",
    "udpout:127.0.0.1:14580",
    "/dev/ttyAMA0:921600",
    "/dev/ttyUSB0,57600",
    "pty",
)

Kind = Literal["udpin", "udpout", "serial", "pty"]

_IPV4_LIKE = re.compile(r"[0-9.]+")
_LABEL = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?")
_DIGITS = re.compile(r"[0-9]{1,10}")
_BAD_DEVICE_CHARS = re.compile(r"[\s\x00-\x1f\x7f,]")


def _fail(text: str, problem: str, *, what: str = "connection string") -> ValueError:
    shown = text if what != "connection string" else repr(text)
    return ValueError(f"{what} {shown}: {problem}. Valid examples: {', '.join(EXAMPLES)}")


def _host_problem(host: str) -> Optional[str]:
    """Why ``host`` is not a dotted-quad IPv4 address or RFC 1123 host name (None if it is)."""
    if not host:
        return "the host is empty"
    if _IPV4_LIKE.fullmatch(host):
        parts = host.split(".")
        if len(parts) != 4 or not all(p and len(p) <= 3 and int(p) <= 255 for p in parts):
            return f"host {host!r} is not a valid IPv4 address (four numbers 0..255 separated by dots)"
        return None
    if len(host) > 253:
        return "the host name is longer than 253 characters"
    labels = host[:-1].split(".") if host.endswith(".") else host.split(".")
    if not all(_LABEL.fullmatch(lbl) for lbl in labels):
        return (
            f"host {host!r} is neither an IPv4 address nor a host name "
            "(letters, digits and '-' in dot-separated labels; IPv6 is not supported)"
        )
    return None


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed MAVLink connection: UDP listen/send, serial device + baud, or a PTY."""

    kind: Kind
    host: Optional[str] = None
    port: Optional[int] = None
    device: Optional[str] = None
    baud: Optional[int] = None

    def __post_init__(self) -> None:
        text = repr(self)
        fail = functools.partial(_fail, what="connection")
        if self.kind in ("udpin", "udpout"):
            problem = _host_problem(self.host) if isinstance(self.host, str) else "the host must be a string"
            if problem:
                raise fail(text, problem)
            lo = 0 if self.kind == "udpin" else 1
            if not isinstance(self.port, int) or isinstance(self.port, bool) or not lo <= self.port <= 65535:
                raise fail(text, f"port must be an integer {lo}..65535, got {self.port!r}")
            if self.device is not None or self.baud is not None:
                raise fail(text, "a UDP connection has no device or baud")
        elif self.kind == "serial":
            if not isinstance(self.device, str) or not self.device.startswith("/") or len(self.device) < 2:
                raise fail(text, f"the serial device must be an absolute path such as /dev/ttyUSB0, got {self.device!r}")
            if _BAD_DEVICE_CHARS.search(self.device):
                raise fail(text, "the serial device path contains whitespace, ',' or control characters")
            if self.baud not in STANDARD_BAUDS or isinstance(self.baud, bool):
                raise fail(text, f"baud {self.baud!r} is not a standard rate; use one of {', '.join(map(str, STANDARD_BAUDS))}")
            if self.host is not None or self.port is not None:
                raise fail(text, "a serial connection has no host or port")
        elif self.kind == "pty":
            if any(v is not None for v in (self.host, self.port, self.device, self.baud)):
                raise fail(text, "'pty' takes no host, port, device or baud")
        else:
            raise fail(text, f"unknown kind {self.kind!r}; one of udpin, udpout, serial, pty")

    def format(self) -> str:
        """Canonical connection string (``udp:`` becomes ``udpin:``, ``,BAUD`` becomes ``:BAUD``)."""
        if self.kind in ("udpin", "udpout"):
            return f"{self.kind}:{self.host}:{self.port}"
        if self.kind == "serial":
            return f"{self.device}:{self.baud}"
        return "pty"

    def __str__(self) -> str:
        return self.format()


def _parse_int(text: str, field_text: str, what: str) -> int:
    if not _DIGITS.fullmatch(field_text):
        raise _fail(text, f"{what} {field_text!r} is not a decimal number")
    return int(field_text)


def parse_connection(text: str) -> ConnectionSpec:
    """Parse a connection string (see the module docstring); ValueError on anything malformed."""
    if not isinstance(text, str):
        raise ValueError(f"connection string must be text, got {type(text).__name__}. Valid examples: {', '.join(EXAMPLES)}")
    s = text.strip()
    if not s:
        raise _fail(text, "it is empty")
    low = s.lower()
    if low == "pty":
        return ConnectionSpec("pty")
    scheme, sep, rest = s.partition(":")
    scheme_l = scheme.lower()
    if sep and scheme_l in ("udpin", "udp", "udpout"):
        kind: Kind = "udpout" if scheme_l == "udpout" else "udpin"
        host, sep2, port_text = rest.rpartition(":")
        if not sep2:
            raise _fail(text, f"{scheme_l} needs HOST:PORT after '{scheme}:'")
        port = _parse_int(text, port_text, "port")
        problem = _host_problem(host)
        if problem:
            raise _fail(text, problem)
        lo = 0 if kind == "udpin" else 1
        if not lo <= port <= 65535:
            raise _fail(text, f"port {port} is out of range {lo}..65535")
        return ConnectionSpec(kind, host=host, port=port)
    if s.startswith("/"):
        cut = max(s.rfind(":"), s.rfind(","))
        if cut < 0:
            raise _fail(text, "a serial connection needs a baud rate after ':' or ',' (e.g. /dev/ttyUSB0:57600)")
        device, baud_text = s[:cut], s[cut + 1 :]
        baud = _parse_int(text, baud_text, "baud")
        if baud not in STANDARD_BAUDS:
            raise _fail(text, f"baud {baud} is not a standard rate; use one of {', '.join(map(str, STANDARD_BAUDS))}")
        if len(device) < 2:
            raise _fail(text, "the serial device path is empty")
        if _BAD_DEVICE_CHARS.search(device):
            raise _fail(text, "the serial device path contains whitespace, ',' or control characters")
        return ConnectionSpec("serial", device=device, baud=baud)
    if sep and scheme_l in ("tcp", "tcpin", "udpbcast", "mcast", "ws", "wsserver"):
        raise _fail(text, f"scheme {scheme_l!r} is not supported; use udpin, udpout, a serial device or pty")
    raise _fail(text, "expected udpin:HOST:PORT, udp:HOST:PORT, udpout:HOST:PORT, /dev/DEVICE:BAUD or pty")
