"""Service readiness, status and watchdog for systemd: the sd_notify(3) datagram protocol.

The rules implemented (sd_notify(3), sd_watchdog_enabled(3)):

* the address is ``$NOTIFY_SOCKET``: an AF_UNIX path when it starts with ``/``, a Linux abstract
  socket when it starts with ``@`` (the ``@`` stands for the leading NUL byte); unset, empty or
  any other form (e.g. ``vsock:``) -> notifications are disabled and every call is a no-op;
* a notification is one datagram of newline-separated ``VARIABLE=value`` assignments (``READY=1``,
  ``STATUS=...``, ``STOPPING=1``, ``WATCHDOG=1``, ``ERRNO=...``), UTF-8;
* ``$WATCHDOG_USEC`` is the watchdog timeout; it applies to us only if ``$WATCHDOG_PID`` is unset
  or is our PID, and ``WATCHDOG=1`` should be sent at about half the timeout.

systemd ignores a datagram holding a NUL byte or longer than its buffer (PIPE_BUF, 4096 bytes;
manager_dispatch_notify_fd in src/core/manager.c), so a newline or NUL inside a value becomes a
space (one assignment stays one line) and a longer datagram is cut, on a UTF-8 boundary, at
4096 bytes; the status text is always the last assignment so only it is shortened.

Hand-written on purpose: it is a ten-line protocol, the ``python-systemd`` binding needs the
libsystemd headers and a C build on the Pi, and the ``sdnotify`` PyPI package is unmaintained
since 2017.  Sending never raises: a missing socket, a closed receiver or a full queue is
counted in :attr:`SystemdNotifier.errors`.
"""

from __future__ import annotations

import os
import socket
from typing import Mapping, Optional

from nrd.service.dgram import UnixDatagramSender

__all__ = ["SystemdNotifier", "MAX_DATAGRAM_BYTES"]

#: systemd's notification buffer (NOTIFY_BUFFER_MAX = PIPE_BUF); a longer datagram is ignored
MAX_DATAGRAM_BYTES = 4096


def _address(path: Optional[str]) -> Optional[bytes]:
    """The sendto() address for a ``$NOTIFY_SOCKET`` value, None if it is not an AF_UNIX one."""
    if not path:
        return None
    if path.startswith("@") and len(path) > 1:
        return b"\0" + os.fsencode(path[1:])
    if path.startswith("/"):
        return os.fsencode(path)
    return None


def _watchdog_interval(env: Mapping[str, str], pid: int) -> Optional[float]:
    """Half of ``$WATCHDOG_USEC`` in seconds if the watchdog is ours (sd_watchdog_enabled(3)), else None."""
    try:
        usec = int(env.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    if usec <= 0:
        return None
    owner = env.get("WATCHDOG_PID")
    if owner is not None:
        try:
            if int(owner) != pid:
                return None
        except ValueError:
            return None
    return usec / 1e6 / 2.0


def _clean(assignment: str) -> str:
    """One assignment as one line: newline and NUL (systemd drops such a datagram) become spaces."""
    return assignment.replace("\n", " ").replace("\0", " ")


def _cut(data: bytes, limit: int) -> bytes:
    """``data`` shortened to at most ``limit`` bytes without splitting a UTF-8 character."""
    if len(data) <= limit:
        return data
    end = limit
    while end > 0 and (data[end] & 0xC0) == 0x80:  # data[end] starts the dropped part: back off continuations
        end -= 1
    return data[:end]


class SystemdNotifier(UnixDatagramSender):
    """Notifications to the service manager over ``$NOTIFY_SOCKET``; see the module docstring.

    ``socket_path`` overrides ``env["NOTIFY_SOCKET"]`` (``env`` defaults to ``os.environ``);
    ``pid`` (default ``os.getpid()``) is compared with ``$WATCHDOG_PID``.  Every method returns
    True iff a datagram was sent.  The socket (AF_UNIX, SOCK_DGRAM, non-blocking) is opened at the
    first send; :meth:`close` closes it and a later send opens it again.
    """

    def __init__(self, socket_path: Optional[str] = None, *, env: Optional[Mapping[str, str]] = None,
                 pid: Optional[int] = None):
        env = os.environ if env is None else env
        path = env.get("NOTIFY_SOCKET") if socket_path is None else socket_path
        self._address = _address(path)
        self.enabled: bool = self._address is not None
        self.watchdog_interval_s: Optional[float] = (
            _watchdog_interval(env, os.getpid() if pid is None else pid) if self.enabled else None)
        self.errors: int = 0
        self._sock: Optional[socket.socket] = None
        self._last_status: Optional[str] = None
        self._last_watchdog: Optional[float] = None

    def send(self, *assignments: str) -> bool:
        """Send ``assignments`` (``"VARIABLE=value"``) as one datagram, one a line."""
        if not self.enabled or not assignments:
            return False
        data = _cut("\n".join(_clean(str(a)) for a in assignments).encode("utf-8", "replace"),
                    MAX_DATAGRAM_BYTES)
        try:
            self._socket().sendto(data, self._address)
        except OSError:
            self.errors += 1
            return False
        return True

    def _send_with_status(self, first: list[str], status: Optional[str]) -> bool:
        if status is None:
            return self.send(*first)
        text = _clean(status)
        sent = self.send(*first, "STATUS=" + text)
        if sent:
            self._last_status = text
        return sent

    def ready(self, status: Optional[str] = None) -> bool:
        """``READY=1``: start-up is finished (Type=notify units become active)."""
        return self._send_with_status(["READY=1"], status)

    def status(self, text: str) -> bool:
        """``STATUS=text``, unless it equals the last status sent (then nothing is sent)."""
        if _clean(text) == self._last_status:
            return False
        return self._send_with_status([], text)

    def watchdog(self, now_s: float) -> bool:
        """``WATCHDOG=1`` if the watchdog is ours and ``watchdog_interval_s`` passed since the last try.

        ``now_s`` is any monotonic clock in seconds; the first call sends.  A failed send also
        restarts the interval, so a vanished manager costs one try per interval, not one per call.
        """
        if self.watchdog_interval_s is None:
            return False
        if self._last_watchdog is not None and now_s - self._last_watchdog < self.watchdog_interval_s:
            return False
        self._last_watchdog = now_s
        return self.send("WATCHDOG=1")

    def stopping(self, status: Optional[str] = None) -> bool:
        """``STOPPING=1``: the service is shutting down."""
        return self._send_with_status(["STOPPING=1"], status)

    def errno_status(self, text: str, errno_: int) -> bool:
        """``ERRNO=errno_`` (an errno-style failure code, e.g. 2 for ENOENT) with ``STATUS=text``."""
        return self._send_with_status([f"ERRNO={int(errno_)}"], text)

